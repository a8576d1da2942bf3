"""Convert one sequence: stream its bag once, clean and align, write one verified HDF5 file."""

from __future__ import annotations

import os
import time
from concurrent.futures import ThreadPoolExecutor
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np

from .. import __version__
from ..bags.reader import BagReader
from ..checksums import sha256
from ..errors import DataError, MarsLGPRError, OutputError
from ..h5 import write_sequence
from ..h5.validate import validate_file, write_checksum
from ..topics import REQUIRED_ROLES
from .align import align
from .gpr import clean_gpr
from .jobs import ConvertJob, ConvertResult, Progress, fingerprint, source_files
from .poses import Poses, PoseStream, read_tum
from .streams import ImuStream, OdomStream, WheelStream
from .timeline import header_seconds


def _read_bag(job: ConvertJob, progress: Progress | None) -> dict[str, Any]:
    topics = job.topics
    wanted = {name: role for name, role in topics.roles.items() if name in REQUIRED_ROLES}
    with BagReader(list(job.bag.paths)) as reader:
        available = reader.topics
        for name, role in wanted.items():
            if role.topic not in available and not role.optional:
                have = ", ".join(sorted(available)) or "none"
                raise DataError(
                    f"{reader.name}: no topic {role.topic} for role '{name}'; the bag has {have}. "
                    "Pass a --topics file that maps the roles to this bag's topics"
                )
        by_topic: dict[str, list[str]] = {}
        for name, role in wanted.items():
            if role.topic in available:
                by_topic.setdefault(role.topic, []).append(name)
        reference_topic = topics.reference_topic
        if reference_topic is not None:
            if reference_topic not in available:
                raise DataError(
                    f"{reader.name}: no reference pose topic {reference_topic}; "
                    f"the bag has {', '.join(sorted(available))}"
                )
            by_topic.setdefault(reference_topic, []).append("reference")
        total = sum(available[t].count for t in by_topic)
        gpr_stamps: list[float] = []
        gpr_payloads: list[np.ndarray] = []
        imu, odom = ImuStream(), OdomStream()
        wheels = WheelStream(
            topics.wheel_joints(), str(topics.role("wheels").options.get("units", "radians")), source=reader.name
        )
        reference = PoseStream(source=f"{reader.name} topic {reference_topic}")
        sinks = {"imu": imu.add, "wheels": wheels.add, "odom": odom.add, "reference": reference.add}
        done = 0
        for topic, _, msg in reader.messages(list(by_topic)):
            for role in by_topic[topic]:
                if role == "gpr":
                    gpr_stamps.append(header_seconds(msg))
                    # A copy: the deserialized array is a view that would keep the read buffer alive.
                    gpr_payloads.append(np.array(msg.trace, dtype=np.float32))  # type: ignore[attr-defined]
                else:
                    sinks[role](msg)
            done += 1
            if progress is not None and done % 5000 == 0:
                progress(done, total)
        if progress is not None:
            progress(done, total)
    return {
        "gpr_stamps": np.array(gpr_stamps, dtype=np.float64),
        "gpr_payloads": gpr_payloads,
        "imu": imu,
        "wheels": wheels,
        "odom": odom,
        "reference": reference if reference_topic is not None else None,
        "source": reader.name,
    }


def convert_sequence(job: ConvertJob, progress: Progress | None = None) -> ConvertResult:
    """Convert ``job`` into ``job.output``; raise a ``MarsLGPRError`` on bad input.

    The file is written under a temporary name in the destination directory, read back and
    checked, given its ``.sha256`` file, then renamed into place: an interrupted run never
    leaves a file that looks complete.
    """
    start = time.perf_counter()
    params = job.params
    files = source_files(job)
    sources = fingerprint(files)
    with ThreadPoolExecutor(max_workers=1) as hasher:
        # Hashing overlaps with reading; without checksums only size and time are recorded.
        digests = hasher.submit(lambda: [sha256(p) if job.checksums else None for p in files])
        raw = _read_bag(job, progress)
        warnings: list[str] = []

        stamps = raw["gpr_stamps"]
        if stamps.size == 0:
            raise DataError(f"{raw['source']}: no GPR messages on {job.topics.role('gpr').topic}; nothing to convert")
        gpr = clean_gpr(stamps, raw["gpr_payloads"], params)
        if gpr.stamps.size == 0:
            raise DataError(f"{raw['source']}: none of the {stamps.size} GPR messages holds a usable trace")
        counts = dict(gpr.counts)
        if gpr.counts["gpr_wrong_length_messages"]:
            warnings.append(f"{gpr.counts['gpr_wrong_length_messages']} GPR messages of the wrong length dropped")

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
        for stream in (raw["imu"], raw["odom"]):
            part, part_counts = stream.finish()
            arrays.update(part)
            counts.update(part_counts)
        part, part_counts = raw["wheels"].finish(params.platform)
        arrays.update(part)
        counts.update(part_counts)

        poses = _reference(job, raw)
        counts.update(poses.counts)
        aligned = align(poses.stamps, poses.position, poses.orientation, gpr.stamps, params.max_reference_gap_s)
        if not aligned["aligned/valid"].any():
            raise DataError(
                f"{job.pose_file or raw['source']}: the reference poses "
                f"({poses.stamps[0]:.1f} to {poses.stamps[-1]:.1f} s) "
                f"do not overlap the GPR data ({gpr.stamps[0]:.1f} to {gpr.stamps[-1]:.1f} s); "
                "is it the pose file of this sequence?"
            )
        arrays.update(aligned)
        arrays["reference/stamps"] = poses.stamps
        arrays["reference/position"] = poses.position
        arrays["reference/orientation"] = poses.orientation
        arrays["aligned/wheel_distance"] = _wheel_distance(arrays, gpr.stamps)
        counts["aligned_masked"] = int((~aligned["aligned/valid"]).sum())
        for key in (
            "gpr_out_of_order",
            "imu_out_of_order",
            "wheel_out_of_order",
            "odom_out_of_order",
            "reference_out_of_order",
        ):
            if counts.get(key):
                warnings.append(f"{counts[key]} {key.split('_out')[0]} stamps out of order (sorted)")
        if counts["aligned_masked"]:
            warnings.append(f"{counts['aligned_masked']} GPR traces outside the reference poses (masked)")

        for source, digest in zip(sources, digests.result(), strict=True):
            source["sha256"] = digest
    attrs = {
        "dataset": job.dataset,
        "split": job.split or "",
        "sequence": job.name,
        "toolkit_version": __version__,
        "created": datetime.now(UTC).isoformat(timespec="seconds"),
        "source_format": job.bag.format,
        "sources": sources,
        "parameters": params.to_dict(),
        "topics": job.topics.to_dict(),
        "checksums": job.checksums,
        "counts": counts,
        "warnings": warnings,
    }
    _write_atomically(job.output, arrays, attrs)
    return ConvertResult(
        job.name, "converted", job.output, counts=counts, warnings=warnings, seconds=time.perf_counter() - start
    )


def _reference(job: ConvertJob, raw: dict[str, Any]) -> Poses:
    if raw["reference"] is not None:
        return raw["reference"].finish()
    if job.pose_file is None:
        expected = job.topics.reference_path(job.name)
        raise DataError(
            f"{raw['source']}: no reference pose file {expected} found beside the bag; "
            "put it there or name a reference topic in a --topics file"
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


def _write_atomically(output: Path, arrays: dict[str, np.ndarray], attrs: dict[str, Any]) -> None:
    tmp = output.with_name(f".{output.name}.{os.getpid()}.partial")
    try:
        output.parent.mkdir(parents=True, exist_ok=True)
        write_sequence(tmp, arrays, attrs)
        problems = validate_file(tmp, check_sources=False, with_sidecar=False)
        if problems:
            raise OutputError(
                f"{output}: the written file failed its own check ({problems[0]}); nothing was kept. "
                "If the destination disk is sound, please report this with the source bag"
            )
        write_checksum(tmp, output)
        os.replace(tmp, output)
    except MarsLGPRError:
        tmp.unlink(missing_ok=True)
        raise
    except OSError as exc:
        tmp.unlink(missing_ok=True)
        raise OutputError(
            f"{output}: cannot write ({exc.strerror or exc}); check the destination (space, permissions)"
        ) from exc
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
