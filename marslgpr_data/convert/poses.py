"""Reference poses: the RTAB-Map pose file (TUM format), or the same poses from a topic."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import DataError
from .timeline import header_seconds, in_time_order

TUM_COLUMNS = "stamp x y z qx qy qz qw"


@dataclass(frozen=True)
class Poses:
    stamps: np.ndarray
    position: np.ndarray
    orientation: np.ndarray
    counts: dict[str, int]


def _tidy(stamps: np.ndarray, table: np.ndarray, source: str) -> Poses:
    given = stamps.size
    rows = in_time_order(stamps, table, 7)
    stamps, table = rows.stamps, rows.values
    quat = table[:, 3:7]
    norm = np.linalg.norm(quat, axis=1)
    if stamps.size == 0:
        raise DataError(f"{source}: no reference poses; check the pose file or topic")
    if stamps.size == 1:
        what = "one reference pose" if given == 1 else f"{given} reference poses, all at the same stamp"
        raise DataError(
            f"{source}: {what} ({stamps[0]:.3f} s); aligning onto the GPR stamps needs poses at two or more "
            "distinct times: is it the whole pose file?"
        )
    if not np.isfinite(stamps).all() or not np.isfinite(table).all():
        raise DataError(f"{source}: a reference pose is not finite (NaN or inf); fix or remove it")
    if np.any(norm < 1e-9):
        raise DataError(f"{source}: a reference pose has a zero quaternion; fix or remove it")
    counts = {
        "reference_poses": int(stamps.size),
        "reference_out_of_order": rows.out_of_order,
        "reference_duplicates": rows.duplicates,
        "reference_conflicting_duplicates": rows.conflicts,
    }
    return Poses(stamps, table[:, :3], quat / norm[:, None], counts)


def read_tum(path: Path) -> Poses:
    """Read ``stamp x y z qx qy qz qw`` lines; ``#`` comments and blank lines are skipped."""
    rows: list[list[float]] = []
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise DataError(f"{path}: reference pose file not found") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise DataError(f"{path}: cannot read the reference pose file ({exc})") from None
    for number, line in enumerate(text.splitlines(), start=1):
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        fields = line.replace(",", " ").split()
        try:
            values = [float(v) for v in fields]
        except ValueError:
            values = []
        if len(values) != 8 or not np.all(np.isfinite(values)):
            raise DataError(
                f"{path}:{number}: not a pose line '{TUM_COLUMNS}' ({line[:60]!r}); fix or remove that line"
            )
        rows.append(values)
    table = np.array(rows, dtype=np.float64).reshape(-1, 8)
    return _tidy(table[:, 0], table[:, 1:], str(path))


@dataclass
class PoseStream:
    """Reference poses from a ``nav_msgs/Odometry`` or ``geometry_msgs/PoseStamped`` topic."""

    source: str = ""
    stamps: list[float] = field(default_factory=list)
    values: list[tuple[float, ...]] = field(default_factory=list)

    def add(self, msg: object) -> None:
        pose = msg.pose  # type: ignore[attr-defined]
        pose = getattr(pose, "pose", pose)  # Odometry: PoseWithCovariance; PoseStamped: Pose
        p, q = pose.position, pose.orientation
        self.stamps.append(header_seconds(msg))
        self.values.append((p.x, p.y, p.z, q.x, q.y, q.z, q.w))

    def finish(self) -> Poses:
        table = np.array(self.values, dtype=np.float64).reshape(-1, 7)
        return _tidy(np.array(self.stamps, dtype=np.float64), table, self.source)
