"""Read the wanted messages of a ROS1 bag (format 2.0) through its own index.

The bag ends in an index section: a connection record per topic and a chunk-info record per
chunk, which says how many messages of each connection the chunk holds. After every chunk come
its index-data records: for each connection, each message's time and offset in the chunk's
(uncompressed) data. So a chunk with no wanted message is never touched, and of one that has
some only the chunk's header, its index records and the wanted message records are read. A
compressed chunk (lz4, bz2) is read once, whole, and decompressed.

Every record read is checked against the index (its op code, connection and time) and the
index against the chunk infos (the counts); a mismatch is ``IndexUnusable``, never a wrong message.
"""

from __future__ import annotations

import bz2
import itertools
import struct
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from functools import cache

import numpy as np
from lz4.frame import decompress as lz4_decompress
from rosbags.rosbag1.reader import normalize as normalize_topic
from rosbags.typesys.msg import normalize_msgtype

from .indexed import (
    IndexedConnection,
    IndexReader,
    IndexUnusable,
    Message,
    in_time_order,
    read_merged,
    read_records,
)

MAGIC = b"#ROSBAG V2.0\n"
OP_MESSAGE, OP_BAG_HEADER, OP_INDEX_DATA, OP_CHUNK, OP_CHUNK_INFO, OP_CONNECTION = 2, 3, 4, 5, 6, 7
_HEAD = 256
"""Bytes read at a chunk's start to get its header (the fields op, compression and size)."""
DECOMPRESSORS: dict[str, Callable[[bytes], bytes]] = {
    "none": lambda data: data,
    "lz4": lz4_decompress,
    "bz2": bz2.decompress,
}
_U32 = struct.Struct("<I")
_INDEX_ENTRY = struct.Struct("<III")
_ENTRY_DTYPE = np.dtype([("sec", "<u4"), ("nsec", "<u4"), ("offset", "<u4")])
RUN = 4096
"""Wanted messages of consecutive uncompressed chunks found, read and checked together."""


def _fields(header: bytes | memoryview) -> dict[str, bytes]:
    """The ``name=value`` fields of a record header."""
    fields: dict[str, bytes] = {}
    at, end = 0, len(header)
    while at < end:
        if at + 4 > end:
            raise IndexUnusable("a record header is cut short")
        (size,) = _U32.unpack_from(header, at)
        field = bytes(header[at + 4 : at + 4 + size])
        name, sep, value = field.partition(b"=")
        if not sep or at + 4 + size > end:
            raise IndexUnusable("a record header field is damaged")
        fields[name.decode("ascii", "replace")] = value
        at += 4 + size
    return fields


def _u32(fields: dict[str, bytes], name: str) -> int:
    value = fields.get(name, b"")
    if len(value) != 4:
        raise IndexUnusable(f"a record lacks its {name} field")
    return _U32.unpack(value)[0]


def _u64(fields: dict[str, bytes], name: str) -> int:
    value = fields.get(name, b"")
    if len(value) != 8:
        raise IndexUnusable(f"a record lacks its {name} field")
    return int.from_bytes(value, "little")


def _time(fields: dict[str, bytes], name: str) -> int:
    value = fields.get(name, b"")
    if len(value) != 8:
        raise IndexUnusable(f"a record lacks its {name} field")
    sec, nsec = struct.unpack("<II", value)
    return sec * 1_000_000_000 + nsec


def _record(buffer: bytes | memoryview, at: int) -> tuple[dict[str, bytes], int, int]:
    """(header fields, data start, data end) of the record at ``at`` in ``buffer``."""
    if at + 4 > len(buffer):
        raise IndexUnusable("a record is cut short")
    (head,) = _U32.unpack_from(buffer, at)
    data_len_at = at + 4 + head
    if data_len_at + 4 > len(buffer):
        raise IndexUnusable("a record is cut short")
    fields = _fields(memoryview(buffer)[at + 4 : data_len_at])
    (size,) = _U32.unpack_from(buffer, data_len_at)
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


def _usual_chunk_info(index: bytes, at: int) -> tuple[int, int, int, int] | None:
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
class _ChunkInfo:
    position: int
    start_ns: int
    counts: dict[int, int]


class Ros1IndexReader(IndexReader):
    """The connections of one ROS1 bag, and its wanted messages read through its index."""

    def _open(self) -> None:
        start = self.file.read(0, min(self.file.size, 8192))  # the header record is padded to 4 KiB
        if not start.startswith(MAGIC):
            raise IndexUnusable("not a ROS1 bag of format 2.0")
        fields, _, _ = _record(start, len(MAGIC))
        if fields.get("op") != bytes([OP_BAG_HEADER]):
            raise IndexUnusable("the bag header is damaged")
        index_pos = _u64(fields, "index_pos")
        if index_pos == 0:
            raise IndexUnusable("the bag is not indexed")
        if fields.get("encryptor"):
            raise IndexUnusable("the bag is encrypted")
        n_connections, n_chunks = _u32(fields, "conn_count"), _u32(fields, "chunk_count")
        index = self.file.read(index_pos, self.file.size - index_pos)
        at = 0
        connections: dict[int, IndexedConnection] = {}
        for _ in range(n_connections):
            head, data_start, data_end = _record(index, at)
            if head.get("op") != bytes([OP_CONNECTION]):
                raise IndexUnusable("the index's connection records are damaged")
            body = _fields(memoryview(index)[data_start:data_end])
            try:
                topic = head["topic"].decode()
                msgtype = body["type"].decode()
                definition = body["message_definition"].decode()
            except (KeyError, UnicodeDecodeError):
                raise IndexUnusable("a connection record is damaged") from None
            cid = _u32(head, "conn")
            connections[cid] = IndexedConnection(
                cid, normalize_topic(topic), normalize_msgtype(msgtype), "msg", definition, 0, False
            )
            at = data_end
        chunks: list[_ChunkInfo] = []
        for _ in range(n_chunks):
            usual = _usual_chunk_info(index, at)
            if usual is not None:
                position, start_ns, n, data_start = usual
                data_end = data_start + 8 * n
            else:  # another writer's order of the fields: parsed
                head, data_start, data_end = _record(index, at)
                if head.get("op") != bytes([OP_CHUNK_INFO]) or _u32(head, "ver") != 1:
                    raise IndexUnusable("the index's chunk records are damaged or of an unknown version")
                position, start_ns, n = _u64(head, "chunk_pos"), _time(head, "start_time"), _u32(head, "count")
                if data_end - data_start != 8 * n:
                    raise IndexUnusable("a chunk record is damaged")
            if data_end > len(index):
                raise IndexUnusable("a chunk record is cut short")
            pairs = struct.unpack_from(f"<{2 * n}I", index, data_start)
            counts = dict(zip(pairs[::2], pairs[1::2], strict=True))
            chunks.append(_ChunkInfo(position, start_ns if n else 0, counts))
            at = data_end
        totals = dict.fromkeys(connections, 0)
        for chunk in chunks:
            for cid, count in chunk.counts.items():
                if cid not in totals:
                    raise IndexUnusable(f"a chunk record names connection {cid}, which the bag does not declare")
                totals[cid] += count
        self.connections = [
            IndexedConnection(c.id, c.topic, c.msgtype, c.definition_format, c.definition, totals[c.id], False)
            for c in connections.values()
        ]
        self._chunks = chunks

    def batches(self, wanted: Sequence[int]) -> Iterator[list[Message]]:
        """Ties in time as rosbags breaks them: by the connection's place in ``wanted``, then by
        chunk, then by the message's place in the chunk's index."""
        rank = {cid: i for i, cid in enumerate(dict.fromkeys(wanted))}
        order = sorted(
            ((c.start_ns, i, c) for i, c in enumerate(self._chunks) if rank.keys() & c.counts.keys()),
            key=lambda c: c[0],
        )
        following = {order[i][1]: order[i + 1][2] for i in range(len(order) - 1)}
        runs: list[tuple[int, list[tuple[int, _ChunkInfo]]]] = []  # consecutive chunks in time order
        held = 0
        for start_ns, seq, chunk in order:
            if not runs or held >= RUN:
                runs.append((start_ns, []))
                held = 0
            runs[-1][1].append((seq, chunk))
            held += sum(chunk.counts.get(cid, 0) for cid in rank)

        def read(run: list[tuple[int, _ChunkInfo]]) -> list[Message]:
            first, last = run[0][1].position, run[-1][1].position
            where = f"the chunk at {first}" if len(run) == 1 else f"one of {len(run)} chunks, {first} to {last} in time"
            try:
                heads = [self._chunk_head(c) for _, c in run]
                if all(head[0] == "none" for head in heads):
                    return self._uncompressed_messages(run, heads, rank)
                out: list[Message] = []
                for (seq, chunk), head in zip(run, heads, strict=True):
                    where = f"the chunk at {chunk.position}"
                    out += self._chunk_messages(chunk, head, seq, rank, following.get(seq))
                return out
            except IndexUnusable:
                raise
            except Exception as exc:  # a damaged chunk fails in a decompressor, in any way
                why = f"{type(exc).__name__}: {exc}"
                raise IndexUnusable(f"{where} cannot be read ({why})") from None

        yield from in_time_order(runs, read)

    def _chunk_head(self, chunk: _ChunkInfo) -> tuple[str, int, int, int]:
        """(compression, uncompressed size, stored size, where its data starts) of a chunk."""
        head = self.file.read(chunk.position, min(_HEAD, self.file.size - chunk.position))
        (header_len,) = _U32.unpack_from(head, 0) if len(head) >= 4 else (0,)
        if header_len + 8 > len(head):
            head = self.file.read(chunk.position, header_len + 8)
        fields = _fields(head[4 : 4 + header_len])
        if fields.get("op") != bytes([OP_CHUNK]):
            raise IndexUnusable(f"no chunk where the index says one starts ({chunk.position})")
        compression = fields.get("compression", b"").decode("ascii", "replace")
        if compression not in DECOMPRESSORS:
            raise IndexUnusable(f"a chunk is compressed with {compression!r}, which the fast reader does not know")
        uncompressed = _u32(fields, "size")
        (stored,) = _U32.unpack_from(head, 4 + header_len)
        if compression == "none" and stored != uncompressed:
            raise IndexUnusable("an uncompressed chunk's size fields disagree")
        return compression, uncompressed, stored, chunk.position + 8 + header_len

    def _chunk_messages(
        self,
        chunk: _ChunkInfo,
        head: tuple[str, int, int, int],
        seq: int,
        rank: dict[int, int],
        following: _ChunkInfo | None,
    ) -> list[Message]:
        """The wanted messages of one chunk, a record at a time (a compressed chunk, decompressed)."""
        compression, uncompressed, stored, data_start = head
        data_end = data_start + stored
        index_size = min(_index_size(chunk), self.file.size - data_end)
        if compression == "none":
            entries = _index_entries(chunk, self.file.read(data_end, index_size))
        else:  # the chunk and its index records, which follow it, in one read
            self.file.read_through()
            block = self.file.read(data_start, stored + index_size)
            entries = _index_entries(chunk, memoryview(block)[stored:])
        if any(offset >= uncompressed for _, _, offset in entries):
            raise IndexUnusable("a chunk's index points past the chunk's end")
        mine = [(t, cid, offset, i) for i, (cid, t, offset) in enumerate(entries) if cid in rank]
        ends = sorted({*(offset for _, _, offset in entries), uncompressed})
        stop = dict(itertools.pairwise(ends))  # a record runs to where the next one (or the chunk) begins
        if compression == "none":
            offsets = (offset for _, _, offset in entries)
            buffers = read_records(self.file, data_start, uncompressed, offsets, [o for _, _, o, _ in mine])
        else:
            if following is not None:  # read ahead the next chunk (about this one's size) while decompressing
                self.file.will_need(following.position, data_end + index_size - chunk.position)
            data = DECOMPRESSORS[compression](memoryview(block)[:stored])
            # Held until the next chunk's is made: freeing a chunk-sized buffer first lets malloc
            # give the pages back, and faulting them in again costs more than decompressing.
            self._last_chunk = data
            if len(data) != uncompressed:
                raise IndexUnusable("a chunk does not decompress to its declared size")
            buffers = {o: (data, 0) for _, _, o, _ in mine}
        if mine and min(m[0] for m in mine) < chunk.start_ns:
            raise IndexUnusable("a chunk holds messages before the start time the index gives it")
        key = seq << 32
        return [
            (t, rank[cid], key | i, cid, _message(*_record_extent(buffers[offset], stop[offset]), offset, cid, t))
            for t, cid, offset, i in mine
        ]

    def _uncompressed_messages(
        self, run: list[tuple[int, _ChunkInfo]], heads: list[tuple[str, int, int, int]], rank: dict[int, int]
    ) -> list[Message]:
        """The wanted messages of a run of uncompressed chunks, in order, their records found,
        read and checked together: numpy's cost a call is then small beside Python's a message.
        The same reads and checks as ``_chunk_messages``; a record the quick check does not
        recognise (another writer's field order) is parsed alone."""
        spans: list[bytes] = []
        span_cids: list[int] = []
        span_chunks: list[int] = []
        for w, ((_, chunk), (_, _, stored, data_start)) in enumerate(zip(run, heads, strict=True)):
            data_end = data_start + stored
            block = self.file.read(data_end, min(_index_size(chunk), self.file.size - data_end))
            for cid, start, end in _index_spans(chunk, block):
                spans.append(block[start:end])
                span_cids.append(cid)
                span_chunks.append(w)
        entries = np.frombuffer(b"".join(spans), dtype=_ENTRY_DTYPE)
        per_span = np.array([len(s) // 12 for s in spans], dtype=np.int64)
        cid = np.repeat(np.array(span_cids, dtype=np.int64), per_span)
        where = np.repeat(np.array(span_chunks, dtype=np.int64), per_span)  # the chunk's place in the run
        per_chunk = np.bincount(where, minlength=len(run))
        number = np.arange(len(entries)) - np.repeat(np.cumsum(per_chunk) - per_chunk, per_chunk)
        offset = entries["offset"].astype(np.int64)
        sizes = np.array([head[1] for head in heads], dtype=np.int64)
        if (offset >= sizes[where]).any():
            raise IndexUnusable("a chunk's index points past the chunk's end")
        # A record runs to where the next record of its chunk (or the chunk) begins.
        keys = np.unique(np.concatenate([where << 32 | offset, np.arange(len(run)) << 32 | sizes]))
        ids = np.array(sorted(rank), dtype=np.int64)
        mine = np.isin(cid, ids)
        cid, where, number, offset = cid[mine], where[mine], number[mine], offset[mine]
        time_ns = entries["sec"][mine].astype(np.int64) * 1_000_000_000 + entries["nsec"][mine]
        starts = np.array([c.start_ns for _, c in run], dtype=np.int64)
        if (time_ns < starts[where]).any():
            raise IndexUnusable("a chunk holds messages before the start time the index gives it")
        extent = (keys[np.searchsorted(keys, where << 32 | offset, side="right")] & 0xFFFFFFFF) - offset
        lo = np.array([head[3] for head in heads], dtype=np.int64)[where] + offset
        buffer, at = read_merged(self.file, lo, lo + extent, where)
        # The usual records (the rosbags library's field order, or the C++ writer's): 34 bytes,
        # then the time and the data's length.
        heads_at = at[:, None] + np.arange(46)
        quick = extent >= 46
        record = np.frombuffer(buffer, dtype=np.uint8)[np.where(quick[:, None], heads_at, 0)]
        row = np.searchsorted(ids, cid)
        known = np.zeros(len(cid), dtype=bool)
        for layout in (0, 1):
            expected = np.frombuffer(b"".join(_message_header_starts(int(c))[layout] for c in ids), dtype=np.uint8)
            known |= (record[:, :34] == expected.reshape(len(ids), 34)[row]).all(axis=1)
        quick &= known
        sec, nsec, size = record[:, 34:46].copy().view("<u4").T.astype(np.int64)
        quick &= (sec * 1_000_000_000 + nsec == time_ns) & (46 + size <= extent)
        data = [
            buffer[a + 46 : a + 46 + n] if ok else _message(buffer[a : a + e], 0, 0, c, t)
            for a, n, ok, e, c, t in zip(
                at.tolist(), size.tolist(), quick.tolist(), extent.tolist(), cid.tolist(), time_ns.tolist(), strict=True
            )
        ]
        seqs = np.array([seq for seq, _ in run], dtype=np.int64)
        key = seqs[where] << 32 | number
        by_rank = np.array([rank[c] for c in ids.tolist()], dtype=np.int64)[row]
        order = np.lexsort((key, by_rank, time_ns))
        return list(
            zip(
                time_ns[order].tolist(),
                by_rank[order].tolist(),
                key[order].tolist(),
                cid[order].tolist(),
                [data[i] for i in order.tolist()],
                strict=True,
            )
        )


def _record_extent(read: tuple[bytes, int], stop: int) -> tuple[memoryview, int]:
    """(a buffer read, the chunk offset where it begins) cut at ``stop``: where the record ends."""
    buffer, base = read
    return memoryview(buffer)[: stop - base], base


def _index_size(chunk: _ChunkInfo) -> int:
    """The bytes of a chunk's index-data records: each a 47-byte header (op, ver, conn, count),
    two lengths and 12 bytes a message (rosbag writes no other header)."""
    return sum(55 + 12 * n for n in chunk.counts.values())


def _index_spans(chunk: _ChunkInfo, block: bytes | memoryview) -> list[tuple[int, int, int]]:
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
            (cid,), (count,) = _U32.unpack_from(block, at_conn), _U32.unpack_from(block, at_count)
            start = pos + 55
            end = start + _U32.unpack_from(block, pos + 51)[0]
            if end > len(block):
                raise IndexUnusable("a chunk's index records are cut short")
        else:  # another writer's order of the fields: parsed
            fields, start, end = _record(block, pos)
            if fields.get("op") != bytes([OP_INDEX_DATA]) or _u32(fields, "ver") != 1:
                raise IndexUnusable("a chunk's index records are damaged")
            cid, count = _u32(fields, "conn"), _u32(fields, "count")
        if chunk.counts.get(cid) != count or end - start != 12 * count:
            raise IndexUnusable("a chunk's index records disagree with the bag's index")
        spans.append((cid, start, end))
        pos = end
    return spans


def _index_entries(chunk: _ChunkInfo, block: bytes | memoryview) -> list[tuple[int, int, int]]:
    """``(connection, time, offset)`` of every message of the chunk, from its index records."""
    return [
        (cid, sec * 1_000_000_000 + nsec, offset)
        for cid, start, end in _index_spans(chunk, block)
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
def _message_header_starts(cid: int) -> tuple[bytes, bytes]:
    """What a message record of connection ``cid`` starts with: the header's length (38), then
    its op and conn fields as the rosbags library orders them, or conn and op as ROS's C++
    writer does (sorted by name); the time field follows either way, at byte 34."""
    op, conn = b"\x04\x00\x00\x00op=\x02", b"\x09\x00\x00\x00conn=" + _U32.pack(cid)
    return b"\x26\x00\x00\x00" + op + conn + _TIME_FIELD, b"\x26\x00\x00\x00" + conn + op + _TIME_FIELD


def _message(buffer: bytes | memoryview, base: int, offset: int, cid: int, time_ns: int) -> bytes:
    """The data of the message record at ``offset`` in the chunk, which is at ``offset - base``
    in ``buffer`` (which ends where the record's extent does), checked against the index entry."""
    at = offset - base
    if bytes(buffer[at : at + 34]) in _message_header_starts(cid) and at + 46 <= len(buffer):  # the usual record
        sec, nsec, size = _TIME_SIZE.unpack_from(buffer, at + 34)
        end = at + 46 + size
        if sec * 1_000_000_000 + nsec == time_ns and end <= len(buffer):
            return bytes(buffer[at + 46 : end])  # a copy: a view would hold the chunk
    fields, start, end = _record(buffer, at)
    if fields.get("op") == bytes([OP_CONNECTION]):  # some writers put the connection record first
        fields, start, end = _record(buffer, end)
    if fields.get("op") != bytes([OP_MESSAGE]) or _u32(fields, "conn") != cid or _time(fields, "time") != time_ns:
        raise IndexUnusable("a message record is not the one the index names")
    return bytes(buffer[start:end])
