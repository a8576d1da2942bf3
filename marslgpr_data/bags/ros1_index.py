"""Read the wanted messages of a ROS1 bag (format 2.0) through its own index.

The bag ends in an index section: a connection record per topic and a chunk-info record per
chunk, which says how many messages of each connection the chunk holds. After every chunk come
its index-data records: for each connection, each message's time and offset in the chunk's
(uncompressed) data. So a chunk with no wanted message is never touched, and of one that has
some only the chunk's header, its index records and the wanted message records are read. A
compressed chunk (lz4, bz2) is read once, whole, and decompressed.

Every record read is checked against the index (its op code, connection and time) and the
index against the chunk infos (the counts); a mismatch is ``IndexUnusable``, never a wrong message.
The records' layouts, and the parser for a record laid out any other way, live in ``ros1_records``.
"""

from __future__ import annotations

import bz2
import itertools
import struct
from collections.abc import Callable, Iterator, Sequence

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
from .ros1_records import (
    ENTRY_DTYPE,
    MAGIC,
    OP_BAG_HEADER,
    OP_CHUNK,
    OP_CHUNK_INFO,
    OP_CONNECTION,
    U32,
    ChunkInfo,
    field_time,
    field_u32,
    field_u64,
    header_fields,
    index_entries,
    index_size,
    index_spans,
    message_data,
    message_header_starts,
    parse_record,
    record_extent,
    usual_chunk_info,
)

_HEAD = 256
"""Bytes read at a chunk's start to get its header (the fields op, compression and size)."""
DECOMPRESSORS: dict[str, Callable[[bytes], bytes]] = {
    "none": lambda data: data,
    "lz4": lz4_decompress,
    "bz2": bz2.decompress,
}
RUN = 4096
"""Wanted messages of consecutive uncompressed chunks found, read and checked together."""


class Ros1IndexReader(IndexReader):
    """The connections of one ROS1 bag, and its wanted messages read through its index."""

    def _open(self) -> None:
        start = self.file.read(0, min(self.file.size, 8192))  # the header record is padded to 4 KiB
        if not start.startswith(MAGIC):
            raise IndexUnusable("not a ROS1 bag of format 2.0")
        fields, _, _ = parse_record(start, len(MAGIC))
        if fields.get("op") != bytes([OP_BAG_HEADER]):
            raise IndexUnusable("the bag header is damaged")
        index_pos = field_u64(fields, "index_pos")
        if index_pos == 0:
            raise IndexUnusable("the bag is not indexed")
        if fields.get("encryptor"):
            raise IndexUnusable("the bag is encrypted")
        n_connections, n_chunks = field_u32(fields, "conn_count"), field_u32(fields, "chunk_count")
        index = self.file.read(index_pos, self.file.size - index_pos)
        at = 0
        connections: dict[int, IndexedConnection] = {}
        for _ in range(n_connections):
            head, data_start, data_end = parse_record(index, at)
            if head.get("op") != bytes([OP_CONNECTION]):
                raise IndexUnusable("the index's connection records are damaged")
            body = header_fields(memoryview(index)[data_start:data_end])
            try:
                topic = head["topic"].decode()
                msgtype = body["type"].decode()
                definition = body["message_definition"].decode()
            except (KeyError, UnicodeDecodeError):
                raise IndexUnusable("a connection record is damaged") from None
            cid = field_u32(head, "conn")
            connections[cid] = IndexedConnection(
                cid, normalize_topic(topic), normalize_msgtype(msgtype), "msg", definition, 0, False
            )
            at = data_end
        chunks: list[ChunkInfo] = []
        for _ in range(n_chunks):
            usual = usual_chunk_info(index, at)
            if usual is not None:
                position, start_ns, n, data_start = usual
                data_end = data_start + 8 * n
            else:  # another writer's order of the fields: parsed
                head, data_start, data_end = parse_record(index, at)
                if head.get("op") != bytes([OP_CHUNK_INFO]) or field_u32(head, "ver") != 1:
                    raise IndexUnusable("the index's chunk records are damaged or of an unknown version")
                position, start_ns, n = (
                    field_u64(head, "chunk_pos"),
                    field_time(head, "start_time"),
                    field_u32(head, "count"),
                )
                if data_end - data_start != 8 * n:
                    raise IndexUnusable("a chunk record is damaged")
            if data_end > len(index):
                raise IndexUnusable("a chunk record is cut short")
            pairs = struct.unpack_from(f"<{2 * n}I", index, data_start)
            counts = dict(zip(pairs[::2], pairs[1::2], strict=True))
            chunks.append(ChunkInfo(position, start_ns if n else 0, counts))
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
        runs: list[tuple[int, list[tuple[int, ChunkInfo]]]] = []  # consecutive chunks in time order
        held = 0
        for start_ns, seq, chunk in order:
            if not runs or held >= RUN:
                runs.append((start_ns, []))
                held = 0
            runs[-1][1].append((seq, chunk))
            held += sum(chunk.counts.get(cid, 0) for cid in rank)

        def read(run: list[tuple[int, ChunkInfo]]) -> list[Message]:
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

    def _chunk_head(self, chunk: ChunkInfo) -> tuple[str, int, int, int]:
        """(compression, uncompressed size, stored size, where its data starts) of a chunk."""
        head = self.file.read(chunk.position, min(_HEAD, self.file.size - chunk.position))
        (header_len,) = U32.unpack_from(head, 0) if len(head) >= 4 else (0,)
        if header_len + 8 > len(head):
            head = self.file.read(chunk.position, header_len + 8)
        fields = header_fields(head[4 : 4 + header_len])
        if fields.get("op") != bytes([OP_CHUNK]):
            raise IndexUnusable(f"no chunk where the index says one starts ({chunk.position})")
        compression = fields.get("compression", b"").decode("ascii", "replace")
        if compression not in DECOMPRESSORS:
            raise IndexUnusable(f"a chunk is compressed with {compression!r}, which the fast reader does not know")
        uncompressed = field_u32(fields, "size")
        (stored,) = U32.unpack_from(head, 4 + header_len)
        if compression == "none" and stored != uncompressed:
            raise IndexUnusable("an uncompressed chunk's size fields disagree")
        return compression, uncompressed, stored, chunk.position + 8 + header_len

    def _chunk_messages(
        self,
        chunk: ChunkInfo,
        head: tuple[str, int, int, int],
        seq: int,
        rank: dict[int, int],
        following: ChunkInfo | None,
    ) -> list[Message]:
        """The wanted messages of one chunk, a record at a time (a compressed chunk, decompressed)."""
        compression, uncompressed, stored, data_start = head
        data_end = data_start + stored
        index_bytes = min(index_size(chunk), self.file.size - data_end)
        if compression == "none":
            entries = index_entries(chunk, self.file.read(data_end, index_bytes))
        else:  # the chunk and its index records, which follow it, in one read
            self.file.read_through()
            block = self.file.read(data_start, stored + index_bytes)
            entries = index_entries(chunk, memoryview(block)[stored:])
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
                self.file.will_need(following.position, data_end + index_bytes - chunk.position)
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
            (t, rank[cid], key | i, cid, message_data(*record_extent(buffers[offset], stop[offset]), offset, cid, t))
            for t, cid, offset, i in mine
        ]

    def _uncompressed_messages(
        self, run: list[tuple[int, ChunkInfo]], heads: list[tuple[str, int, int, int]], rank: dict[int, int]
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
            block = self.file.read(data_end, min(index_size(chunk), self.file.size - data_end))
            for cid, start, end in index_spans(chunk, block):
                spans.append(block[start:end])
                span_cids.append(cid)
                span_chunks.append(w)
        entries = np.frombuffer(b"".join(spans), dtype=ENTRY_DTYPE)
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
            expected = np.frombuffer(b"".join(message_header_starts(int(c))[layout] for c in ids), dtype=np.uint8)
            known |= (record[:, :34] == expected.reshape(len(ids), 34)[row]).all(axis=1)
        quick &= known
        sec, nsec, size = record[:, 34:46].copy().view("<u4").T.astype(np.int64)
        quick &= (sec * 1_000_000_000 + nsec == time_ns) & (46 + size <= extent)
        data = [
            buffer[a + 46 : a + 46 + n] if ok else message_data(buffer[a : a + e], 0, 0, c, t)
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
