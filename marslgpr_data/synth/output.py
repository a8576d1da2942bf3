"""Write a simulated sequence to disk: its bags, its reference pose file and its truth.

What synth can write is an ``OutputFormat``: one of the ROS bag formats (``BagFormat``, the
formats the converter's bag reader reads) or a CSV layout of another dataset (``CsvFormat``:
CMU-GPR's, written by ``cmu.py``).
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Sequence
from contextlib import ExitStack
from enum import StrEnum
from pathlib import Path
from typing import TypeAlias

import numpy as np

from ..bags import BagFormat, BagWriter, serialize
from ..errors import ParameterError
from ..topics import TopicMap
from .messages import MessageBuilder
from .sequence import Record, SyntheticSequence

ProgressCallback = Callable[[int], None]
"""Called with the number of messages (or CSV rows) written since the last call."""


class CsvFormat(StrEnum):
    """A dataset's CSV layout synth writes beside (or instead of) the bags."""

    CMU_GPR = "cmu-gpr"


OutputFormat: TypeAlias = BagFormat | CsvFormat
"""What synth can write: a ROS bag format, or a CSV layout."""
ALL_BAG_FORMATS = "all"
"""The name that stands for the three ROS bag formats (not the CSV layouts)."""
OUTPUT_FORMAT_NAMES: tuple[str, ...] = (*BagFormat, *CsvFormat, ALL_BAG_FORMATS)


def parse_formats(formats: str | Iterable[str]) -> list[OutputFormat]:
    """Output formats from names: each may be a comma-separated list (``"ros1,cmu-gpr"``), and
    ``all`` is the three bag formats. Repeats are dropped, the first order kept; an unknown or
    empty name is a ``ParameterError`` of ``formats``."""
    names = [formats] if isinstance(formats, str) else list(formats)
    choices = (
        f"choose from {', '.join(OUTPUT_FORMAT_NAMES)} "
        "(several comma-separated, like ros1,cmu-gpr; all is the three bag formats)"
    )
    parsed: list[OutputFormat] = []
    for name in (part.strip() for value in names for part in str(value).split(",")):
        if name == ALL_BAG_FORMATS:
            parsed.extend(BagFormat)
        elif name in {f.value for f in BagFormat}:
            parsed.append(BagFormat(name))
        elif name in {f.value for f in CsvFormat}:
            parsed.append(CsvFormat(name))
        elif not name:
            raise ParameterError("formats", f"holds an empty name (a stray comma?) in {names!r}; {choices}")
        else:
            raise ParameterError("formats", f"holds {name!r}, not a format: {choices}")
    if not parsed:
        raise ParameterError("formats", f"must name at least one format: {', '.join(OUTPUT_FORMAT_NAMES)}")
    return list(dict.fromkeys(parsed))


def bag_formats(formats: Iterable[OutputFormat]) -> list[BagFormat]:
    return [f for f in formats if isinstance(f, BagFormat)]


def _build(builder: MessageBuilder, record: Record) -> object:
    f = record.fields
    match record.role:
        case "gpr":
            return builder.gpr_trace(record.stamp_ns, record.seq, *f)
        case "imu":
            return builder.imu(record.stamp_ns, record.seq, *f)
        case "wheels":
            return builder.joint_state(record.stamp_ns, record.seq, *f)
        case "odom":
            return builder.odometry(record.stamp_ns, record.seq, *f)
        case "camera_rgb" | "camera_depth":
            return builder.image(record.stamp_ns, record.seq, *f)
    raise ValueError(f"no message builder for role {record.role!r}")


def write_bags(
    sequence: SyntheticSequence,
    sequence_dir: Path,
    formats: Sequence[BagFormat],
    topics: TopicMap,
    progress: ProgressCallback | None = None,
) -> list[Path]:
    """Write every message of ``sequence`` into one bag per format, in a single pass.

    Each message is built and serialized once per ROS version, then written to every bag of
    that version (MCAP and SQLite storage share the CDR bytes).
    """
    roles = list(sequence.message_counts())
    builders = {v: MessageBuilder(v) for v in sorted({f.ros_version for f in formats})}
    paths = [fmt.bag_path(sequence_dir, sequence.name) for fmt in formats]
    with ExitStack() as stack:
        writers: dict[int, list[BagWriter]] = {v: [] for v in builders}
        for fmt, path in zip(formats, paths, strict=True):
            writer = stack.enter_context(BagWriter(path, fmt, sequence.config.compress))
            for role in roles:
                spec = topics.role(role)
                writer.add_topic(spec.topic, spec.msgtype)
            writers[fmt.ros_version].append(writer)
        topic_of = {role: topics.role(role).topic for role in roles}
        msgtype_of = {role: topics.role(role).msgtype for role in roles}
        pending = 0
        for record in sequence.records(topics):
            for version, builder in builders.items():
                data = serialize(_build(builder, record), msgtype_of[record.role], version)
                for writer in writers[version]:
                    writer.write(topic_of[record.role], record.log_ns, data)
            pending += 1
            if progress is not None and pending >= 2000:
                progress(pending)
                pending = 0
        if progress is not None and pending:
            progress(pending)
    return paths


def write_reference(sequence: SyntheticSequence, path: Path) -> None:
    """The RTAB-Map pose file in TUM format: ``stamp x y z qx qy qz qw``, one pose a line."""
    ref = sequence.reference
    stamps = sequence.start_ns / 1e9 + ref["stamp"]
    table = np.column_stack([stamps, ref["position"], ref["orientation"]])
    header = (
        f"# RTAB-Map optimised poses of base_link in the map frame, sequence {sequence.name}\n"
        "# timestamp x y z qx qy qz qw"
    )
    np.savetxt(path, table, fmt=["%.9f"] + ["%.6f"] * 7, header=header, comments="")


def write_truth(sequence: SyntheticSequence, path: Path) -> None:
    np.savez_compressed(path, **sequence.truth())
