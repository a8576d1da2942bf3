"""The synthetic world as the CMU-GPR dataset ships a sequence: CSV files, and their zip.

Per sequence, beside the bags (``docs/synthetic.md``)::

    <seq>/cmu-gpr/gpr_meas.csv         t, then one int16 amplitude per sample: round(mV / 50 * 32767), +-32767
    <seq>/cmu-gpr/imu_meas.csv         t, ax, ay, az, gx, gy, gz, w, x, y, z: every IMU message of the bags
    <seq>/cmu-gpr/we_odom_meas.csv     t, dist_x: the encoders' signed distance, as convert derives it
    <seq>/cmu-gpr/ts_meas.csv          t, px, py, pz: the reference poses' positions (the TUM file's)
    <seq>/<seq>-cmu-gpr.zip            the same four files under <seq>-cmu-gpr/

Stamps are printed to the nanosecond from the integer stamps of the bags, so no precision is
lost against them; other values are printed in full (Python's shortest round-trip form).
"""

from __future__ import annotations

import shutil
import zipfile
from collections.abc import Callable
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path

import numpy as np

from ..bags.cmu_gpr import CMU_GPR_FILES, COLUMNS, mv_to_counts
from ..interrupt import checkpoint
from .sequence import SyntheticSequence

ProgressCallback = Callable[[int], None]
"""Called with the number of rows written since the last call."""

CMU_GPR_DIR = "cmu-gpr"
"""The folder of a sequence's CMU-GPR files, beside ``ros1/`` and the others."""
HUSKY_WHEELS = ("front_left", "rear_left", "front_right", "rear_right")
"""The simulated wheels, left side first, as ``sequence.py`` publishes their joints."""
ROWS_PER_CHUNK = 2000
"""Rows formatted and written at a time (and between two progress reports)."""


def cmu_gpr_dir(sequence_dir: Path) -> Path:
    return sequence_dir / CMU_GPR_DIR


def cmu_gpr_zip(sequence_dir: Path, sequence: str) -> Path:
    """``<seq>/<seq>-cmu-gpr.zip``: named like the dataset's own ``<unix_s>-0-<site>-cmu-gpr.zip``."""
    return sequence_dir / f"{sequence}-cmu-gpr.zip"


@dataclass(frozen=True, eq=False)
class CmuGprTables:
    """What the four CSV files hold, from one simulated sequence."""

    gpr_stamps_ns: np.ndarray
    """(N,) int64: the stamp the converter gives each raw trace of the bags."""
    gpr_counts: np.ndarray
    """(N, S) int16."""
    imu_stamps_ns: np.ndarray
    imu: np.ndarray
    """(M, 10) float64: ax ay az gx gy gz w x y z."""
    wheel_stamps_ns: np.ndarray
    wheel_distance: np.ndarray
    """(K,) metres since the first joint sample."""
    ts_stamps: np.ndarray
    """(L,) float64 epoch seconds, as the TUM pose file writes them."""
    ts_position: np.ndarray
    """(L, 3) metres."""

    @property
    def rows(self) -> int:
        return self.gpr_stamps_ns.size + self.imu_stamps_ns.size + self.wheel_stamps_ns.size + self.ts_stamps.size


def trace_stamps_ns(message_ns: np.ndarray, offsets: np.ndarray, period_ns: int) -> tuple[np.ndarray, np.ndarray]:
    """The converter's stamps of raw traces (``convert.gpr.split_messages``), in integer nanoseconds.

    Message i carries traces ``offsets[i]:offsets[i + 1]``. Messages are taken in stamp order
    (stable); a message of n traces is stamped at receipt of its last one, so trace j gets
    ``stamp - (n - 1 - j) * period``, held at the previous trace's stamp if that would go back.
    Returns the stamps and, for each, the index of its trace (into ``offsets``' numbering).
    """
    order = np.argsort(message_ns, kind="stable")
    n = np.diff(offsets)[order].astype(np.int64)
    message = np.repeat(order, n)
    position = np.arange(message.size) - np.repeat(np.cumsum(n) - n, n)
    back = (np.repeat(n, n) - 1 - position) * np.int64(period_ns)
    stamps = message_ns[message].astype(np.int64) - back
    if stamps.size:
        stamps = np.maximum.accumulate(stamps)
    return stamps, offsets[:-1][message] + position


def wheel_distance(positions: np.ndarray, wheel_radius: float) -> np.ndarray:
    """Signed along-track distance from joint angles (K, 4; left side first), as the converter
    derives ``wheels/distance`` and then its mean: per side the mean of its wheels, then the mean
    of the two sides, relative to the first sample."""
    metres = positions * wheel_radius
    metres = metres - metres[:1]
    sides = np.column_stack([metres[:, 0:2].mean(axis=1), metres[:, 2:4].mean(axis=1)])
    return sides.mean(axis=1)


def cmu_gpr_tables(sequence: SyntheticSequence) -> CmuGprTables:
    """The CSV tables of ``sequence``: the same data as its bags and its pose file."""
    gpr = sequence.gpr
    period_s = sequence.config.gpr.trigger_period_s
    if period_s is None:  # a description without one: the simulated trigger's spacing
        period_s = float(np.median(np.diff(sequence.gpr_acquired)))
    stamps, rows = trace_stamps_ns(sequence.ns(gpr.stamps), gpr.offsets, round(period_s * 1e9))

    imu, k = sequence.imu, sequence.imu_order
    q = imu["orientation"][k]
    imu_table = np.column_stack([imu["linear_acceleration"][k], imu["angular_velocity"][k], q[:, [3, 0, 1, 2]]])

    traj = sequence.trajectory
    positions = np.column_stack([np.interp(sequence.joint_times, traj.t, sequence.wheels[w]) for w in HUSKY_WHEELS])

    ref = sequence.reference
    return CmuGprTables(
        gpr_stamps_ns=stamps,
        gpr_counts=mv_to_counts(gpr.traces[rows]),
        imu_stamps_ns=sequence.ns(imu["stamp"])[k],
        imu=imu_table,
        wheel_stamps_ns=sequence.ns(sequence.joint_times),
        wheel_distance=wheel_distance(positions, sequence.config.platform.wheel_radius),
        ts_stamps=sequence.start_ns / 1e9 + ref["stamp"],
        ts_position=ref["position"],
    )


def cmu_gpr_rows(sequence: SyntheticSequence) -> dict[str, int]:
    """The rows ``write_cmu_gpr`` writes per stream (its progress counts their sum), without building them."""
    return {
        "gpr": int(sequence.gpr.counts.sum()),
        "imu": int(sequence.imu_order.size),
        "wheels": int(sequence.joint_times.size),
        "total_station": int(sequence.reference["stamp"].size),
    }


def _nanoseconds(stamps_ns: np.ndarray) -> list[str]:
    """Integer epoch nanoseconds as seconds with nine decimals, exactly."""
    seconds, fraction = np.divmod(np.asarray(stamps_ns, dtype=np.int64), 1_000_000_000)
    return [f"{s}.{f:09d}" for s, f in zip(seconds.tolist(), fraction.tolist(), strict=True)]


def _write_table(
    path: Path,
    header: str,
    stamps: list[str],
    table: np.ndarray,
    cell: Callable[[object], str],
    progress: ProgressCallback | None,
) -> None:
    with path.open("w", encoding="ascii", newline="\n") as f:
        f.write(header + "\n")
        for start in range(0, len(stamps), ROWS_PER_CHUNK):
            checkpoint()
            rows = table[start : start + ROWS_PER_CHUNK].tolist()
            chunk = stamps[start : start + ROWS_PER_CHUNK]
            f.write("".join(f"{t},{','.join(map(cell, row))}\n" for t, row in zip(chunk, rows, strict=True)))
            if progress is not None:
                progress(len(chunk))


def _write_zip(files: list[Path], archive: Path, inner: str, stamp_ns: int) -> None:
    """A deflated zip of ``files`` under ``inner/``, the same bytes for the same sequence (member
    times are the sequence's start, UTC)."""
    when = datetime.fromtimestamp(stamp_ns // 1_000_000_000, UTC).timetuple()[:6]
    with zipfile.ZipFile(archive, "x", zipfile.ZIP_DEFLATED) as z:
        for path in files:
            info = zipfile.ZipInfo(f"{inner}/{path.name}", date_time=max(when, (1980, 1, 1, 0, 0, 0)))
            info.compress_type = zipfile.ZIP_DEFLATED
            info.external_attr = 0o644 << 16
            size = path.stat().st_size
            with path.open("rb") as src, z.open(info, "w", force_zip64=size >= zipfile.ZIP64_LIMIT) as dst:
                shutil.copyfileobj(src, dst, 1 << 20)


def write_cmu_gpr(
    sequence: SyntheticSequence, sequence_dir: Path, progress: ProgressCallback | None = None
) -> list[Path]:
    """Write the four CSV files into ``<seq>/cmu-gpr/`` and their zip beside; the paths written.

    ``progress`` is told the rows written as they are (``cmu_gpr_row_count`` in all).
    """
    t = cmu_gpr_tables(sequence)
    folder = cmu_gpr_dir(sequence_dir)
    folder.mkdir(parents=True)
    samples = t.gpr_counts.shape[1]
    names = {stream: files[0] for stream, files in CMU_GPR_FILES.items()}
    files = [folder / names[stream] for stream in ("gpr", "imu", "wheels", "total_station")]
    gpr_header = ",".join(["t", *(f"s{i}" for i in range(samples))])
    _write_table(files[0], gpr_header, _nanoseconds(t.gpr_stamps_ns), t.gpr_counts, str, progress)
    _write_table(files[1], ",".join(COLUMNS["imu"]), _nanoseconds(t.imu_stamps_ns), t.imu, repr, progress)
    wheels = t.wheel_distance[:, None]
    _write_table(files[2], ",".join(COLUMNS["wheels"]), _nanoseconds(t.wheel_stamps_ns), wheels, repr, progress)
    ts_stamps = [f"{s:.9f}" for s in t.ts_stamps.tolist()]  # as write_reference prints the TUM file
    _write_table(files[3], ",".join(COLUMNS["total_station"]), ts_stamps, t.ts_position, "{:.6f}".format, progress)
    archive = cmu_gpr_zip(sequence_dir, sequence.name)
    _write_zip(files, archive, archive.stem, sequence.start_ns)
    return [*files, archive]
