"""The records of a ROS1 bag (format 2.0), and the two layouts its writers give them.

A record is a header (``name=value`` fields, each after its length) and data, each after its
length. ``parse_record`` reads any record field by field. The rosbags library and ROS's C++
writer (``rosbag record``, which keeps the fields in a ``std::map``, so sorted by name) each
write a record of a kind with its fields in one order and of one size, so the reader can
check a record's first bytes against that layout and take its values from fixed places
(``usual_chunk_info``, ``index_spans``, ``message_header_starts``); a record in any other
order is parsed. Whatever does not agree with the bag's index is ``IndexUnusable``.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass
from functools import cache

import numpy as np

from .indexed import IndexUnusable

MAGIC = b"#ROSBAG V2.0\n"
OP_MESSAGE, OP_BAG_HEADER, OP_INDEX_DATA, OP_CHUNK, OP_CHUNK_INFO, OP_CONNECTION = 2, 3, 4, 5, 6, 7
U32 = struct.Struct("<I")
_INDEX_ENTRY = struct.Struct("<III")
ENTRY_DTYPE = np.dtype([("sec", "<u4"), ("nsec", "<u4"), ("offset", "<u4")])


def header_fields(header: bytes | memoryview) -> dict[str, bytes]:
    """The ``name=value`` fields of a record header."""
    fields: dict[str, bytes] = {}
    at, end = 0, len(header)
    while at < end:
        if at + 4 > end:
            raise IndexUnusable("a record header is cut short")
        (size,) = U32.unpack_from(header, at)
        field = bytes(header[at + 4 : at + 4 + size])
        name, sep, value = field.partition(b"=")
        if not sep or at + 4 + size > end:
            raise IndexUnusable("a record header field is damaged")
        fields[name.decode("ascii", "replace")] = value
        at += 4 + size
    return fields


def field_u32(fields: dict[str, bytes], name: str) -> int:
    value = fields.get(name, b"")
    if len(value) != 4:
        raise IndexUnusable(f"a record lacks its {name} field")
    return U32.unpack(value)[0]


def field_u64(fields: dict[str, bytes], name: str) -> int:
    value = fields.get(name, b"")
    if len(value) != 8:
        raise IndexUnusable(f"a record lacks its {name} field")
    return int.from_bytes(value, "little")


def field_time(fields: dict[str, bytes], name: str) -> int:
    value = fields.get(name, b"")
    if len(value) != 8:
        raise IndexUnusable(f"a record lacks its {name} field")
    sec, nsec = struct.unpack("<II", value)
    return sec * 1_000_000_000 + nsec


def parse_record(buffer: bytes | memoryview, at: int) -> tuple[dict[str, bytes], int, int]:
    """(header fields, data start, data end) of the record at ``at`` in ``buffer``."""
    if at + 4 > len(buffer):
        raise IndexUnusable("a record is cut short")
    (head,) = U32.unpack_from(buffer, at)
    data_len_at = at + 4 + head
    if data_len_at + 4 > len(buffer):
        raise IndexUnusable("a record is cut short")
    fields = header_fields(memoryview(buffer)[at + 4 : data_len_at])
    (size,) = U32.unpack_from(buffer, data_len_at)
    start = data_len_at + 4
    if start + size > len(buffer):
        raise IndexUnusable("a record's data is cut short")
    return fields, start, start + size


_CHUNK_INFO = struct.Struct("<I12s12s10sQ15sII13s8s10sII")
"""A chunk-info record as the rosbags library writes it: the header's length (100); its fields
op, ver, chunk_pos, start_time, end_time and count, each a length, ``name=`` and the value; the
data's length."""
_CHUNK_INFO_NAMES = (
    100,
    b"\x04\x00\x00\x00op=\x06\x08\x00\x00\x00",
    b"ver=\x01\x00\x00\x00\x12\x00\x00\x00",
    b"chunk_pos=",
    b"\x13\x00\x00\x00start_time=",
    b"\x11\x00\x00\x00end_time=",
    b"\x0a\x00\x00\x00count=",
)
_CHUNK_INFO_SORTED = struct.Struct("<I14sQ10sI13s8s8s15sII12sI")
"""The same as ROS's C++ writer (``rosbag record``) writes it, its fields sorted by name:
chunk_pos, count, end_time, op, start_time, ver."""
_CHUNK_INFO_SORTED_NAMES = (
    100,
    b"\x12\x00\x00\x00chunk_pos=",
    b"\x0a\x00\x00\x00count=",
    b"\x11\x00\x00\x00end_time=",
    b"\x04\x00\x00\x00op=\x06",
    b"\x13\x00\x00\x00start_time=",
    b"\x08\x00\x00\x00ver=\x01\x00\x00\x00",
)


def usual_chunk_info(index: bytes, at: int) -> tuple[int, int, int, int] | None:
    """(chunk position, start time, connections, where the data starts) of the chunk-info
    record at ``at``, if it is laid out as the rosbags library or ROS's C++ writer lays it out;
    else None (parse it field by field)."""
    if at + _CHUNK_INFO.size > len(index):
        return None
    size, op_ver, ver_pos, pos, position, start, sec, nsec, end, _, count, n, data_len = _CHUNK_INFO.unpack_from(
        index, at
    )
    if (size, op_ver, ver_pos, pos, start, end, count) == _CHUNK_INFO_NAMES and data_len == 8 * n:
        return position, sec * 1_000_000_000 + nsec, n, at + _CHUNK_INFO.size
    size, pos, position, count, n, end, _, op, start, sec, nsec, ver, data_len = _CHUNK_INFO_SORTED.unpack_from(
        index, at
    )
    if (size, pos, count, end, op, start, ver) == _CHUNK_INFO_SORTED_NAMES and data_len == 8 * n:
        return position, sec * 1_000_000_000 + nsec, n, at + _CHUNK_INFO_SORTED.size
    return None


@dataclass(frozen=True)
class ChunkInfo:
    """A chunk as its chunk-info record gives it: where it starts in the bag, the time of its
    first message, and how many messages of each connection it holds."""

    position: int
    start_ns: int
    counts: dict[int, int]


def record_extent(read: tuple[bytes, int], stop: int) -> tuple[memoryview, int]:
    """(a buffer read, the chunk offset where it begins) cut at ``stop``: where the record ends."""
    buffer, base = read
    return memoryview(buffer)[: stop - base], base


def index_size(chunk: ChunkInfo) -> int:
    """The bytes of a chunk's index-data records: each a 47-byte header (op, ver, conn, count),
    two lengths and 12 bytes a message (rosbag writes no other header)."""
    return sum(55 + 12 * n for n in chunk.counts.values())


def index_spans(chunk: ChunkInfo, block: bytes | memoryview) -> list[tuple[int, int, int]]:
    """``(connection, start, end)`` in ``block`` of each of a chunk's index-data records' entries
    (12 bytes a message: sec, nsec, offset), checked against the chunk's counts."""
    spans: list[tuple[int, int, int]] = []
    pos = 0
    for _ in chunk.counts:
        if pos + 55 > len(block):
            raise IndexUnusable("a chunk's index records are cut short")
        # A 47-byte header as the rosbags library writes it (op, ver, conn, count) or as ROS's C++
        # writer does (sorted by name: conn, count, op, ver), then the data's length.
        if block[pos : pos + 33] == _INDEX_HEAD and block[pos + 37 : pos + 47] == _COUNT_FIELD:
            at_conn, at_count = pos + 33, pos + 47
        elif (
            block[pos : pos + 13] == _INDEX_HEAD_SORTED
            and block[pos + 17 : pos + 27] == _COUNT_FIELD
            and block[pos + 31 : pos + 51] == _INDEX_TAIL_SORTED
        ):
            at_conn, at_count = pos + 13, pos + 27
        else:
            at_conn = at_count = None
        if at_conn is not None:
            (cid,), (count,) = U32.unpack_from(block, at_conn), U32.unpack_from(block, at_count)
            start = pos + 55
            end = start + U32.unpack_from(block, pos + 51)[0]
            if end > len(block):
                raise IndexUnusable("a chunk's index records are cut short")
        else:  # another writer's order of the fields: parsed
            fields, start, end = parse_record(block, pos)
            if fields.get("op") != bytes([OP_INDEX_DATA]) or field_u32(fields, "ver") != 1:
                raise IndexUnusable("a chunk's index records are damaged")
            cid, count = field_u32(fields, "conn"), field_u32(fields, "count")
        if chunk.counts.get(cid) != count or end - start != 12 * count:
            raise IndexUnusable("a chunk's index records disagree with the bag's index")
        spans.append((cid, start, end))
        pos = end
    return spans


def index_entries(chunk: ChunkInfo, block: bytes | memoryview) -> list[tuple[int, int, int]]:
    """``(connection, time, offset)`` of every message of the chunk, from its index records."""
    return [
        (cid, sec * 1_000_000_000 + nsec, offset)
        for cid, start, end in index_spans(chunk, block)
        for sec, nsec, offset in _INDEX_ENTRY.iter_unpack(block[start:end])
    ]


_INDEX_HEAD = b"\x2f\x00\x00\x00\x04\x00\x00\x00op=\x04\x08\x00\x00\x00ver=\x01\x00\x00\x00\x09\x00\x00\x00conn="
_COUNT_FIELD = b"\x0a\x00\x00\x00count="
_INDEX_HEAD_SORTED = b"\x2f\x00\x00\x00\x09\x00\x00\x00conn="
_INDEX_TAIL_SORTED = b"\x04\x00\x00\x00op=\x04\x08\x00\x00\x00ver=\x01\x00\x00\x00"
_TIME_FIELD = b"\x0d\x00\x00\x00time="
_TIME_SIZE = struct.Struct("<III")
"""A message record's time (sec, nsec) and data length, after the header's other fields."""


@cache
def message_header_starts(cid: int) -> tuple[bytes, bytes]:
    """What a message record of connection ``cid`` starts with: the header's length (38), then
    its op and conn fields as the rosbags library orders them, or conn and op as ROS's C++
    writer does (sorted by name); the time field follows either way, at byte 34."""
    op, conn = b"\x04\x00\x00\x00op=\x02", b"\x09\x00\x00\x00conn=" + U32.pack(cid)
    return b"\x26\x00\x00\x00" + op + conn + _TIME_FIELD, b"\x26\x00\x00\x00" + conn + op + _TIME_FIELD


def message_data(buffer: bytes | memoryview, base: int, offset: int, cid: int, time_ns: int) -> bytes:
    """The data of the message record at ``offset`` in the chunk, which is at ``offset - base``
    in ``buffer`` (which ends where the record's extent does), checked against the index entry."""
    at = offset - base
    if bytes(buffer[at : at + 34]) in message_header_starts(cid) and at + 46 <= len(buffer):  # the usual record
        sec, nsec, size = _TIME_SIZE.unpack_from(buffer, at + 34)
        end = at + 46 + size
        if sec * 1_000_000_000 + nsec == time_ns and end <= len(buffer):
            return bytes(buffer[at + 46 : end])  # a copy: a view would hold the chunk
    fields, start, end = parse_record(buffer, at)
    if fields.get("op") == bytes([OP_CONNECTION]):  # some writers put the connection record first
        fields, start, end = parse_record(buffer, end)
    if fields.get("op") != bytes([OP_MESSAGE]) or field_u32(fields, "conn") != cid:
        raise IndexUnusable("a message record is not the one the index names")
    if field_time(fields, "time") != time_ns:
        raise IndexUnusable("a message record is not the one the index names")
    return bytes(buffer[start:end])
