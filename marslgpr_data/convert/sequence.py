"""Convert one sequence: stream its bag once, clean and align, write one verified HDF5 file."""

from __future__ import annotations

import hashlib
import os
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from .. import interrupt
from ..atomic import fsync_directory, partial_path, write_file
from ..bags.reader import BagReader
from ..checksums import sha256
from ..errors import DataError, OutputError
from ..h5.attributes import Provenance
from ..h5.schema import sequence_image
from ..h5.validate import sidecar, validate_file, write_checksum
from ..topics import REQUIRED_ROLES, TopicMap
from ..words import plural
from .align import align
from .gpr import GPRResult, clean_gpr
from .jobs import ConvertJob, ConvertResult, ConvertStatus, Progress, provenance, source_files
from .params import ConvertParams
from .poses import Poses, PoseStream, read_tum
from .streams import ImuStream, OdomStream, WheelStream
from .timeline import header_seconds


@dataclass
class RawStreams:
    """What one pass over a bag gives: the streams of each role, before cleaning."""

    source: str
    gpr_stamps: np.ndarray
    gpr_payloads: list[np.ndarray]
    imu: ImuStream
    wheels: WheelStream
    odom: OdomStream
    reference: PoseStream | None
    warnings: list[str] = field(default_factory=list)
    """Messages the container declares but that could not be read (only with ``allow_partial``)."""


def _check_counts(
    source: str, declared: dict[str, int], read: dict[str, int], roles: dict[str, list[str]], allow_partial: bool
) -> list[str]:
    """Compare what was read with what the container declares (index, summary or metadata.yaml).

    A damaged chunk or a truncated file can make a reader stop early or skip records without
    an error; a count that does not match is then the only sign of lost messages.
    """
    lost = [
        f"{'/'.join(roles[topic])} ({topic}): read {read.get(topic, 0)} of the {count} messages the bag declares"
        for topic, count in declared.items()
        if read.get(topic, 0) != count
    ]
    if lost and not allow_partial:
        raise DataError(
            f"{source}: {'; '.join(lost)}; the bag is damaged: download it again, "
            "or convert with allow_partial (--allow-partial) to keep what can be read (recorded as a warning)"
        )
    return lost


def _roles_by_topic(reader: BagReader, topics: TopicMap) -> dict[str, list[str]]:
    """The roles each wanted topic of the bag serves; ``DataError`` for a required one it lacks."""
    available = reader.topics
    wanted = {name: role for name, role in topics.roles.items() if name in REQUIRED_ROLES}
    for name, role in wanted.items():
        if role.topic not in available and not role.optional:
            have = ", ".join(sorted(available)) or "none"
            raise DataError(
                f"{reader.name}: no topic {role.topic} for role '{name}'; the bag has {have}. "
                "Give a topics file (topics=, --topics) that maps the roles to this bag's topics"
            )
    by_topic: dict[str, list[str]] = {}
    for name, role in wanted.items():
        if role.topic in available:
            by_topic.setdefault(role.topic, []).append(name)
    if topics.reference_topic is not None:
        if topics.reference_topic not in available:
            raise DataError(
                f"{reader.name}: no reference pose topic {topics.reference_topic}; "
                f"the bag has {', '.join(sorted(available))}"
            )
        by_topic.setdefault(topics.reference_topic, []).append("reference")
    return by_topic


def _read_bag(job: ConvertJob, progress: Progress | None) -> RawStreams:
    """One pass over the bag: every message of the wanted topics into its role's stream."""
    topics = job.topics
    with BagReader(list(job.bag.paths)) as reader:
        available = reader.topics
        by_topic = _roles_by_topic(reader, topics)
        reference_topic = topics.reference_topic
        declared = {t: available[t].count for t in by_topic}
        total = sum(declared.values())
        gpr_stamps: list[float] = []
        gpr_payloads: list[np.ndarray] = []
        imu, odom = ImuStream(), OdomStream()
        wheels = WheelStream(
            topics.wheel_joints(), str(topics.role("wheels").options.get("units", "radians")), source=reader.name
        )
        reference = PoseStream(source=f"{reader.name} topic {reference_topic}")
        sinks = {"imu": imu.add, "wheels": wheels.add, "odom": odom.add, "reference": reference.add}
        read: dict[str, int] = dict.fromkeys(by_topic, 0)
        done = 0
        for topic, _, msg in reader.messages(list(by_topic)):
            read[topic] += 1
            for role in by_topic[topic]:
                if role == "gpr":
                    gpr_stamps.append(header_seconds(msg))
                    # A copy: the deserialized array is a view that would keep the read buffer alive.
                    gpr_payloads.append(np.array(msg.trace, dtype=np.float32))  # type: ignore[attr-defined]
                else:
                    sinks[role](msg)
            done += 1
            if done % 5000 == 0:
                interrupt.checkpoint()
                if progress is not None:
                    progress(done, total)
        if progress is not None:
            progress(done, total)
        lost = _check_counts(reader.name, declared, read, by_topic, job.allow_partial)
    return RawStreams(
        source=reader.name,
        gpr_stamps=np.array(gpr_stamps, dtype=np.float64),
        gpr_payloads=gpr_payloads,
        imu=imu,
        wheels=wheels,
        odom=odom,
        reference=reference if reference_topic is not None else None,
        warnings=lost,
    )


class _SourceHasher:
    """The sha256 of every source, computed in a thread while the bag is read.

    Leaving the block early (an error, Ctrl-C) stops the hashing within one block instead of
    waiting for the rest of a bag that may be gigabytes of images.
    """

    def __init__(self, files: list[Path], enabled: bool) -> None:
        self._files, self._enabled = files, enabled
        self._stop = threading.Event()
        self._pool = ThreadPoolExecutor(max_workers=1)

    def __enter__(self) -> _SourceHasher:
        self._future = self._pool.submit(self._hash_all)
        return self

    def _hash_all(self) -> list[str | None]:
        return [sha256(p, self._stop) if self._enabled else None for p in self._files]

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
    with _SourceHasher(source_files(job), job.checksums) as hasher:
        # Hashing overlaps with reading; without checksums only size and time are recorded.
        raw = _read_bag(job, progress)
        gpr = _clean_gpr(job, raw)
        arrays, counts = _sensor_arrays(job.params, raw, gpr)
        arrays.update(_aligned_arrays(job, raw, gpr, arrays, counts))
        digests = hasher.result()
    warnings = [*raw.warnings, *_warnings(counts)]
    sources = tuple(replace(s, sha256=d) for s, d in zip(before.sources, digests, strict=True))
    made = replace(before, sources=sources, counts=counts, warnings=tuple(warnings))
    _write_atomically(job.name, job.output, arrays, made)
    return ConvertResult(
        job.name,
        ConvertStatus.CONVERTED,
        job.output,
        counts=counts,
        warnings=warnings,
        seconds=time.perf_counter() - start,
    )


def _clean_gpr(job: ConvertJob, raw: RawStreams) -> GPRResult:
    if raw.gpr_stamps.size == 0:
        raise DataError(f"{raw.source}: no GPR messages on {job.topics.role('gpr').topic}; nothing to convert")
    gpr = clean_gpr(raw.gpr_stamps, raw.gpr_payloads, job.params)
    if gpr.stamps.size == 0:
        raise DataError(f"{raw.source}: none of the {raw.gpr_stamps.size} GPR messages holds a usable trace")
    return gpr


def _sensor_arrays(
    params: ConvertParams, raw: RawStreams, gpr: GPRResult
) -> tuple[dict[str, np.ndarray], dict[str, int]]:
    """The GPR, IMU, odometry and wheel datasets, and what was counted making them."""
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
    if params.keep_raw:
        arrays["gpr/raw/traces"] = gpr.raw_traces
    counts = dict(gpr.counts)
    for part, part_counts in (raw.imu.finish(), raw.odom.finish(), raw.wheels.finish(params.platform)):
        arrays.update(part)
        counts.update(part_counts)
    return arrays, counts


def _aligned_arrays(
    job: ConvertJob, raw: RawStreams, gpr: GPRResult, arrays: dict[str, np.ndarray], counts: dict[str, int]
) -> dict[str, np.ndarray]:
    """The reference poses, and the reference and the encoders at every GPR stamp."""
    poses = _reference(job, raw)
    counts.update(poses.counts)
    aligned = align(poses.stamps, poses.position, poses.orientation, gpr.stamps, job.params.max_reference_gap_s)
    if not aligned["aligned/valid"].any():
        raise DataError(
            f"{job.pose_file or raw.source}: the reference poses "
            f"({poses.stamps[0]:.1f} to {poses.stamps[-1]:.1f} s) "
            f"do not overlap the GPR data ({gpr.stamps[0]:.1f} to {gpr.stamps[-1]:.1f} s); "
            "is it the pose file of this sequence?"
        )
    counts["aligned_masked"] = int((~aligned["aligned/valid"]).sum())
    return {
        **aligned,
        "reference/stamps": poses.stamps,
        "reference/position": poses.position,
        "reference/orientation": poses.orientation,
        "aligned/wheel_distance": _wheel_distance(arrays, gpr.stamps),
    }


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


def _reference(job: ConvertJob, raw: RawStreams) -> Poses:
    if raw.reference is not None:
        return raw.reference.finish()
    if job.pose_file is None:
        expected = job.topics.reference_path(job.name)
        raise DataError(
            f"{raw.source}: no reference pose file {expected} found beside the bag; "
            "put it there or name a reference topic in a topics file (topics=, --topics)"
        )
    return read_tum(job.pose_file)


def _wheel_distance(arrays: dict[str, np.ndarray], stamps: np.ndarray) -> np.ndarray:
    wheel_stamps = arrays["wheels/stamps"]
    out = np.full(stamps.size, np.nan)
    if wheel_stamps.size < 2:
        return out
    along = arrays["wheels/distance"].mean(axis=1)
    inside = (stamps >= wheel_stamps[0]) & (stamps <= wheel_stamps[-1])
    out[inside] = np.interp(stamps[inside], wheel_stamps, along)
    return out


def _write_atomically(name: str, output: Path, arrays: dict[str, np.ndarray], made: Provenance) -> None:
    """Write, read back and check, rename into place, give the ``.sha256``; or leave nothing.

    The old ``.sha256`` goes first and the new one comes last: wherever a kill lands, a file
    and a ``.sha256`` beside it always belong together, and a file without one reads as an
    unfinished conversion (``validate`` says so, ``convert`` does it again).
    """
    tmp = partial_path(output)
    renamed = False
    try:
        image = sequence_image(arrays, made)
        digest = hashlib.sha256(image).hexdigest()
        output.parent.mkdir(parents=True, exist_ok=True)
        write_file(tmp, image)
        del image
        problems = validate_file(tmp, check_sources=False, with_sidecar=False)
        if problems:
            raise OutputError(
                f"{name}: the written file {output} failed its own check ({problems[0]}); nothing was kept. "
                "If the destination disk is sound, please report this with the source bag"
            )
        sidecar(output).unlink(missing_ok=True)
        os.replace(tmp, output)
        renamed = True
        write_checksum(output, digest)
        fsync_directory(output.parent)
    except OSError as exc:
        tmp.unlink(missing_ok=True)
        if renamed:  # no .sha256 could be written: the new file is not kept either
            output.unlink(missing_ok=True)
        raise OutputError(
            f"{name}: cannot write {output} ({exc.strerror or exc}); "
            "free space on the destination (or fix its permissions) and run again"
        ) from exc
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
