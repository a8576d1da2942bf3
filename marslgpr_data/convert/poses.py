"""Reference poses: the RTAB-Map pose file (TUM format), a pose topic, or positions only (a
total station), tidied into increasing stamps."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import DataError
from .raw import Rows
from .timeline import in_time_order

TUM_COLUMNS = "stamp x y z qx qy qz qw"


@dataclass(frozen=True)
class Poses:
    stamps: np.ndarray
    position: np.ndarray
    orientation: np.ndarray | None
    """Unit quaternions x y z w; None for a reference of positions only."""
    counts: dict[str, int]


def tidy_poses(rows: Rows, source: str) -> Poses:
    """Sorted poses with repeated stamps dropped (counted); ``DataError`` for what cannot be aligned."""
    given = len(rows)
    width = rows.values.shape[1]
    ordered = in_time_order(rows.stamps, rows.values, width)
    stamps, table = ordered.stamps, ordered.values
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
    orientation = None
    if width == 7:
        quat = table[:, 3:7]
        norm = np.linalg.norm(quat, axis=1)
        if np.any(norm < 1e-9):
            raise DataError(f"{source}: a reference pose has a zero quaternion; fix or remove it")
        orientation = quat / norm[:, None]
    counts = {
        "reference_poses": int(stamps.size),
        "reference_out_of_order": ordered.out_of_order,
        "reference_duplicates": ordered.duplicates,
        "reference_conflicting_duplicates": ordered.conflicts,
    }
    return Poses(stamps, table[:, :3], orientation, counts)


def read_tum(path: Path) -> Rows:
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
    return Rows(table[:, 0], table[:, 1:])
