"""Helpers for the tests: reading what the synthetic world wrote."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np


def load_truth(root: Path, name: str) -> dict[str, np.ndarray]:
    with np.load(root / name / f"{name}_truth.npz") as data:
        return {k: data[k] for k in data.files}


def load_manifest(root: Path) -> dict:
    return json.loads((root / "manifest.json").read_text())


def rewrite_ros1(src: Path, dst: Path, edit) -> None:  # type: ignore[no-untyped-def]
    """Copy a ROS1 bag message by message; ``edit(topic, msg)`` returns the message to write or None."""
    from rosbags.rosbag1 import Reader, Writer

    from marslgpr_data.bags.types import typestore

    store = typestore(1)
    dst.parent.mkdir(parents=True, exist_ok=True)
    with Reader(src) as reader, Writer(dst) as writer:
        connections = {c.id: writer.add_connection(c.topic, c.msgtype, typestore=store) for c in reader.connections}
        for connection, timestamp, raw in reader.messages():
            msg = edit(connection.topic, store.deserialize_ros1(raw, connection.msgtype))
            if msg is not None:
                writer.write(connections[connection.id], timestamp, store.serialize_ros1(msg, connection.msgtype))


def strip_mcap_summary(src: Path, dst: Path) -> None:
    """Write ``src`` again without its summary section, as a recorder that died would leave it."""
    import mcap.records as records
    from mcap.data_stream import RecordBuilder
    from mcap.stream_reader import StreamReader

    magic = b"\x89MCAP0\r\n"
    builder = RecordBuilder()
    with src.open("rb") as f:
        for record in StreamReader(f, skip_magic=False).records:
            if isinstance(record, records.MessageIndex):
                continue
            record.write(builder)
            if isinstance(record, records.DataEnd):
                break
    records.Footer(summary_start=0, summary_offset_start=0, summary_crc=0).write(builder)
    dst.write_bytes(magic + builder.end() + magic)


def unindex_ros1(path: Path) -> None:
    """Make a ROS1 bag look like an interrupted recording: no index, index_pos = 0."""
    data = bytearray(path.read_bytes())
    key = b"index_pos="
    at = data.index(key) + len(key)
    index_pos = int.from_bytes(data[at : at + 8], "little")
    data[at : at + 8] = bytes(8)
    path.write_bytes(bytes(data[:index_pos]))
