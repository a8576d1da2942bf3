"""Write a simulated sequence to disk: its bags, its reference pose file and its truth."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from contextlib import ExitStack
from pathlib import Path

import numpy as np

from ..bags import BagFormat, BagWriter, serialize
from ..topics import TopicMap
from .messages import MessageBuilder
from .sequence import Record, SyntheticSequence

ProgressCallback = Callable[[int], None]
"""Called with the number of messages written since the last call."""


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
            writer = stack.enter_context(BagWriter(path, fmt))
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
