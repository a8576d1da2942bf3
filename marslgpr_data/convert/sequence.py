"""Convert one sequence: read its log once (any source), clean and align, write one verified HDF5 file."""

from __future__ import annotations

import threading
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import replace
from pathlib import Path

import numpy as np

from ..bags.reader import LIBRARY
from ..catalogue.verified import downloaded_sha256
from ..checksums import sha256
from ..errors import DataError
from ..h5.schema import STREAMS
from ..h5.writer import write_sequence_file
from ..sensors import GPRSensor
from ..words import plural
from .align import align, reference_heading
from .gpr import EMPTY, WRONG_LENGTH, GPRResult, clean_gpr, measured_sensor
from .jobs import ConvertJob, ConvertResult, ConvertStatus, provenance, read_in_part
from .poses import tidy_poses
from .raw import Progress, RawStreams
from .streams import imu_arrays, odom_arrays, wheel_arrays


class _SourceHasher:
    """The sha256 of the sources, computed in a thread while the log is read.

    Every file with ``checksums``; without, only the files read whole anyway (a pose file, a
    rosbag2 ``metadata.yaml``, CSV files), while a bag's storage file gets the sha256
    ``download`` verified for it, if any, at no cost (``catalogue.verified``). Leaving the block
    early (an error, Ctrl-C) stops the hashing within one block instead of waiting for the rest
    of a bag that may be gigabytes of images.
    """

    def __init__(self, files: list[Path], checksums: bool) -> None:
        self._files, self._checksums = files, checksums
        self._stop = threading.Event()
        self._pool = ThreadPoolExecutor(max_workers=1)

    def __enter__(self) -> _SourceHasher:
        self._future = self._pool.submit(self._hash_all)
        return self

    def _hash_all(self) -> list[str | None]:
        return [self._identify(p) for p in self._files]

    def _identify(self, path: Path) -> str | None:
        if self._checksums or not read_in_part(path):
            return sha256(path, self._stop)
        return downloaded_sha256(path)

    def result(self) -> list[str | None]:
        return self._future.result()

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._pool.shutdown(wait=True)


def convert_sequence(job: ConvertJob, progress: Progress | None = None) -> ConvertResult:
    """Convert ``job`` into ``job.output``; raise a ``MarsLGPRError`` on bad input.

    The file is written under a temporary name in the destination directory, read back and
    checked, given its ``.sha256`` file, then renamed into place: an interrupted run never
    leaves a file that looks complete.
    """
    start = time.perf_counter()
    before = provenance(job)  # sizes and times as they were when reading began
    with _SourceHasher(job.source.files(), job.checksums) as hasher:
        # Hashing overlaps with reading; without checksums only size and time are recorded.
        reader = LIBRARY if job.checksums else job.reader  # the library's path checks chunk CRCs
        raw = job.source.read(job.topics, job.allow_partial, progress, reader)
        sensor, measured = _sensor(job, raw)
        gpr = _clean_gpr(raw, sensor, job.params.stack_gap_factor)
        arrays, counts = _sensor_arrays(job, raw, gpr)
        heading = _align_reference(job, raw, gpr, arrays, counts)
        digests = hasher.result()
    warnings = [*raw.warnings, *_warnings(counts)]
    sources = tuple(replace(s, sha256=d) for s, d in zip(before.sources, digests, strict=True))
    streams = tuple(g for g in STREAMS if f"{g}/stamps" in arrays)
    made = replace(
        before,
        sources=sources,
        reader=raw.reader,
        read_digest=raw.read_digest,
        gpr={**sensor.to_dict(), "measured": measured},
        streams=streams,
        heading_source=heading,
        counts=counts,
        warnings=tuple(warnings),
    )
    write_sequence_file(job.name, job.output, arrays, made)
    return ConvertResult(
        job.name,
        ConvertStatus.CONVERTED,
        job.output,
        counts=counts,
        warnings=warnings,
        seconds=time.perf_counter() - start,
        reader=raw.reader,
    )


def _sensor(job: ConvertJob, raw: RawStreams) -> tuple[GPRSensor, list[str]]:
    """The GPR description this conversion uses (the user's overrides in place, the rest
    measured from the data), and which of its values were measured."""
    described = job.params.sensor(job.topics.gpr)
    if raw.gpr_stamps.size == 0:
        where = job.topics.role("gpr").topic or "its GPR file"
        raise DataError(f"{raw.source}: no GPR messages on {where}; nothing to convert")
    sensor = measured_sensor(described, raw.gpr_stamps, raw.gpr_payloads, raw.source)
    measured = [k for k in ("samples", "trigger_period_s") if getattr(described, k) is None]
    return sensor, measured


def _clean_gpr(raw: RawStreams, sensor: GPRSensor, stack_gap_factor: float) -> GPRResult:
    gpr = clean_gpr(raw.gpr_stamps, raw.gpr_payloads, sensor, stack_gap_factor)
    if gpr.stamps.size == 0:
        raise DataError(
            f"{raw.source}: none of the {raw.gpr_stamps.size} GPR messages holds a usable trace "
            f"({_why_none(raw, gpr, sensor)})"
        )
    return gpr


def _why_none(raw: RawStreams, gpr: GPRResult, sensor: GPRSensor) -> str:
    status, n = gpr.message_status, gpr.counts
    if (status == WRONG_LENGTH).any():
        sizes = sorted({p.size for p in raw.gpr_payloads if p.size and p.size != sensor.samples})[:3]
        return (
            f"{plural(int((status == WRONG_LENGTH).sum()), 'message')} of {', '.join(map(str, sizes))} values, "
            f"where the description says samples = {sensor.samples}"
            + (" (interleaved: a multiple of it)" if sensor.interleaved else "")
            + "; set samples in [roles.gpr] of the topics file"
        )
    if (status == EMPTY).all():
        return "every message is empty"
    return (
        f"{plural(n['gpr_out_of_range_traces'], 'trace')} beyond +-{sensor.bound_mv:g} mV, "
        f"{plural(n['gpr_not_finite_traces'], 'trace')} not finite: check units and scale in [roles.gpr]"
    )


def _sensor_arrays(job: ConvertJob, raw: RawStreams, gpr: GPRResult) -> tuple[dict[str, np.ndarray], dict[str, int]]:
    """The GPR, IMU, odometry and wheel datasets (the streams the log has), and the counts."""
    arrays: dict[str, np.ndarray] = {
        "gpr/stamps": gpr.stamps,
        "gpr/traces": gpr.traces,
        "gpr/stack_count": gpr.stack_count,
        "gpr/raw/stamps": gpr.raw_stamps,
        "gpr/raw/reason": gpr.raw_reason,
        "gpr/raw/stack": gpr.raw_stack,
        "gpr/raw/message": gpr.raw_message,
        "gpr/messages/stamps": gpr.message_stamps,
        "gpr/messages/n_traces": gpr.message_n_traces,
        "gpr/messages/status": gpr.message_status,
    }
    if job.params.keep_raw:
        arrays["gpr/raw/traces"] = gpr.raw_traces
    counts = {**raw.counts, **gpr.counts}
    parts = []
    if raw.imu is not None:
        parts.append(imu_arrays(raw.imu))
    if raw.odom is not None:
        parts.append(odom_arrays(raw.odom))
    if raw.wheels is not None and job.topics.wheels is not None:
        parts.append(wheel_arrays(raw.wheels, job.topics.wheels, job.params.platform))
    for part, part_counts in parts:
        arrays.update(part)
        counts.update(part_counts)
    return arrays, counts


def _align_reference(
    job: ConvertJob, raw: RawStreams, gpr: GPRResult, arrays: dict[str, np.ndarray], counts: dict[str, int]
) -> str:
    """Add the reference poses, and the reference and the encoders at every GPR stamp, to
    ``arrays``; return where the heading comes from (``reference``, ``imu`` or ``track``)."""
    assert raw.reference is not None, "every source yields a reference or raises"
    source = raw.reference_source or raw.source
    poses = tidy_poses(raw.reference, source)
    counts.update(poses.counts)
    heading, heading_source = None, "reference"
    if poses.orientation is None:
        imu = (arrays["imu/stamps"], arrays["imu/yaw"]) if "imu/stamps" in arrays else None
        wheels = None
        if "wheels/stamps" in arrays:
            wheels = (arrays["wheels/stamps"], arrays["wheels/distance"].mean(axis=1))
        heading, heading_source = reference_heading(poses.stamps, poses.position, imu, wheels)
    aligned = align(
        poses.stamps, poses.position, poses.orientation, gpr.stamps, job.params.max_reference_gap_s, heading
    )
    if not aligned["aligned/valid"].any():
        raise DataError(
            f"{source}: the reference poses "
            f"({poses.stamps[0]:.1f} to {poses.stamps[-1]:.1f} s) "
            f"do not overlap the GPR data ({gpr.stamps[0]:.1f} to {gpr.stamps[-1]:.1f} s); "
            "is it the pose file of this sequence?"
        )
    counts["aligned_masked"] = int((~aligned["aligned/valid"]).sum())
    arrays.update(aligned)
    arrays["reference/stamps"] = poses.stamps
    arrays["reference/position"] = poses.position
    if poses.orientation is not None:
        arrays["reference/orientation"] = poses.orientation
    arrays["aligned/wheel_distance"] = _wheel_distance(arrays, gpr.stamps)
    return heading_source


def _warnings(counts: dict[str, int]) -> list[str]:
    """What the counts say a user should know, in words."""
    out = []
    if counts.get("gpr_wrong_length_messages"):
        out.append(f"{plural(counts['gpr_wrong_length_messages'], 'GPR message')} of the wrong length dropped")
    for stream in ("gpr", "imu", "wheel", "odom", "reference"):
        if counts.get(f"{stream}_out_of_order"):
            out.append(f"{plural(counts[f'{stream}_out_of_order'], f'{stream} stamp')} out of order (sorted)")
    if counts.get("reference_conflicting_duplicates"):
        out.append(
            f"{plural(counts['reference_conflicting_duplicates'], 'reference stamp')} repeated with a different pose "
            "(the first pose of each stamp kept)"
        )
    if counts.get("aligned_masked"):
        out.append(f"{plural(counts['aligned_masked'], 'GPR trace')} outside the reference poses (masked)")
    return out


def _wheel_distance(arrays: dict[str, np.ndarray], stamps: np.ndarray) -> np.ndarray:
    out = np.full(stamps.size, np.nan)
    wheel_stamps = arrays.get("wheels/stamps")
    if wheel_stamps is None or wheel_stamps.size < 2:
        return out
    along = arrays["wheels/distance"].mean(axis=1)
    inside = (stamps >= wheel_stamps[0]) & (stamps <= wheel_stamps[-1])
    out[inside] = np.interp(stamps[inside], wheel_stamps, along)
    return out
