"""Read the wanted messages of an MCAP file (standalone, or a rosbag2 bag's storage) through its
summary's chunk indexes and the message indexes after each chunk.

The summary lists every chunk with its position, compression and the offset of each channel's
message index; a message index gives each message's log time and offset in the chunk's
(uncompressed) records. So a chunk with no wanted message is never touched, and of an
uncompressed one only its message indexes and the wanted message records are read. A
compressed chunk (zstd, lz4) is read once, whole, decompressed and checked against its CRC.

The records are parsed with the ``mcap`` package's record classes; every message record read
is checked against its index entry (op code, channel, log time), the summary against its CRC,
and the indexes against the summary's statistics. A mismatch is ``IndexUnusable``.

What this reader does not prove: it never reads the rest of an uncompressed chunk, so it cannot
check that chunk's CRC (which covers the whole chunk). ``--checksums`` reads every byte through
the library's reader, which does.
"""

from __future__ import annotations

import io
import struct
import zlib
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import Future, ThreadPoolExecutor

import lz4.frame
import zstandard
from mcap.exceptions import McapError
from mcap.records import Channel, ChunkIndex, Footer, Schema, Statistics
from mcap.stream_reader import MAGIC_SIZE, StreamReader

from .indexed import IndexedConnection, IndexReader, IndexUnusable, Message, in_time_order, read_records

MAGIC = b"\x89MCAP0\r\n"
_FOOTER_RECORD = struct.Struct("<BQQQI")
"""Footer record: opcode, length, summary start, summary offset start, summary CRC."""
_FOOTER = _FOOTER_RECORD.size
OP_MESSAGE = 0x05
OP_CHUNK = 0x06
OP_MESSAGE_INDEX = 0x07
_MESSAGE_HEAD = struct.Struct("<BQHIQQ")
"""Message record: opcode, length, channel id, sequence, log time, publish time."""
_INDEX_HEAD = struct.Struct("<BQHI")
AHEAD = 2
"""Compressed chunks read and decompressed ahead, on as many threads: this machine's two cores."""


def _zstd_into(data: memoryview, out: memoryview) -> int:
    """Decompress a zstd frame into ``out``; the bytes written (one past ``out`` means too many)."""
    with zstandard.ZstdDecompressor().stream_reader(data) as reader:  # one each: a thread each
        got = 0
        while got < len(out) and (n := reader.readinto(out[got:])):
            got += n
        return got + bool(reader.read(1))


def _lz4_into(data: memoryview, out: memoryview) -> int:
    records = lz4.frame.decompress(data)
    out[: min(len(out), len(records))] = records[: len(out)]
    return len(records)


DECOMPRESSORS: dict[str, Callable[[memoryview, memoryview], int]] = {"zstd": _zstd_into, "lz4": _lz4_into}
"""How each chunk compression MCAP allows is decompressed into a buffer: the bytes it made."""


def _records_start(chunk: ChunkIndex) -> int:
    """Where a chunk's records begin: after opcode, length, start and end times, uncompressed
    size, CRC, the compression string and the records' length."""
    return chunk.chunk_start_offset + 1 + 8 + 8 + 8 + 8 + 4 + 4 + len(chunk.compression.encode()) + 8


class McapIndexReader(IndexReader):
    """The channels of one MCAP file, and its wanted messages read through its indexes."""

    def _open(self) -> None:
        try:
            self._read_summary()
        except (McapError, struct.error, ValueError, KeyError, EOFError) as exc:
            raise IndexUnusable(f"the summary cannot be read ({exc})") from None

    def _read_summary(self) -> None:
        file = self.file
        if file.size < 2 * MAGIC_SIZE + _FOOTER or file.read(0, MAGIC_SIZE) != MAGIC:
            raise IndexUnusable("not an MCAP file, or cut short")
        tail = file.read(file.size - MAGIC_SIZE - _FOOTER, _FOOTER + MAGIC_SIZE)
        op, length, summary_start, _, summary_crc = _FOOTER_RECORD.unpack_from(tail)
        if tail[-MAGIC_SIZE:] != MAGIC or op != 0x02 or length != _FOOTER - 9:
            raise IndexUnusable("the file has no footer (was the recording interrupted?)")
        if not 0 < summary_start <= file.size - MAGIC_SIZE - _FOOTER:
            raise IndexUnusable("the file has no summary")
        # The summary section and the footer; its CRC covers both, up to the CRC field.
        summary = file.read(summary_start, file.size - MAGIC_SIZE - summary_start)
        if summary_crc and zlib.crc32(summary[:-4]) != summary_crc:
            raise IndexUnusable("the summary fails its CRC")
        schemas: dict[int, Schema] = {}
        channels: dict[int, Channel] = {}
        chunks: list[ChunkIndex] = []
        statistics: Statistics | None = None
        for record in StreamReader(io.BytesIO(summary), skip_magic=True).records:
            if isinstance(record, Schema):
                schemas[record.id] = record
            elif isinstance(record, Channel):
                channels[record.id] = record
            elif isinstance(record, ChunkIndex):
                chunks.append(record)
            elif isinstance(record, Statistics):
                statistics = record
            elif isinstance(record, Footer):
                break
        if not chunks or statistics is None:
            raise IndexUnusable("the summary lists no chunks or no statistics")
        if any(c.message_index_length == 0 for c in chunks):
            raise IndexUnusable("a chunk has no message index")
        indexed = {cid for c in chunks for cid in c.message_index_offsets}
        if not channels or not indexed <= channels.keys():  # rosbags then scans the data section
            raise IndexUnusable("the summary does not define every channel the chunks hold")
        if not indexed <= statistics.channel_message_counts.keys():
            raise IndexUnusable("the summary's statistics do not count every channel")
        self.connections = []
        for channel in channels.values():
            schema = schemas.get(channel.schema_id)
            if schema is None or schema.encoding not in ("ros2msg", "ros2idl", "ros1msg"):
                continue  # not a ROS message: never wanted
            self.connections.append(
                IndexedConnection(
                    channel.id,
                    channel.topic,
                    schema.name,
                    "idl" if schema.encoding == "ros2idl" else "msg",
                    schema.data.decode(errors="replace"),
                    statistics.channel_message_counts.get(channel.id, 0),
                    channel.message_encoding == "cdr",
                )
            )
        self._chunks = chunks

    def batches(self, wanted: Sequence[int]) -> Iterator[list[Message]]:
        """Ties in time as rosbags breaks them: by chunk position, then by record offset.

        Compressed chunks are read, decompressed and checked against their CRC ``AHEAD`` at a
        time on worker threads (zstd, lz4 and crc32 release the GIL) while the messages of the
        one before are taken out: on two cores the decompression is most of the time.
        """
        chosen = set(wanted)
        chunks = [(c.message_start_time, c) for c in self._chunks if chosen & c.message_index_offsets.keys()]
        order = [c for _, c in sorted(chunks, key=lambda c: c[0])]  # as in_time_order reads them
        place = {id(c): i for i, c in enumerate(order)}
        counted = dict.fromkeys(chosen, 0)
        pool = ThreadPoolExecutor(max_workers=AHEAD, thread_name_prefix="mcap-unpack")
        ahead: dict[int, tuple[Future[memoryview], bytearray]] = {}
        # Buffers the chunks decompress into, used again and again: a new chunk-sized buffer
        # each time costs its pages' faults, about as much as decompressing.
        size = max((c.uncompressed_size for c in order if c.compression), default=0)
        free = [bytearray(size) for _ in range(AHEAD + 1)]

        def read(chunk: ChunkIndex) -> list[Message]:
            i = place[id(chunk)]
            for j in range(i, min(i + AHEAD + 1, len(order))):
                if order[j].compression and j not in ahead:
                    buffer = free.pop()  # at most AHEAD + 1 are out: one is always free
                    ahead[j] = (pool.submit(self._unpack, order[j], buffer), buffer)
            job = ahead.pop(i, None)
            try:
                records = job[0].result() if job is not None else None
                out = self._chunk_messages(chunk, chosen, records)
            except IndexUnusable:
                raise
            except Exception as exc:  # a damaged chunk fails in a decompressor, in any way
                why = f"{type(exc).__name__}: {exc}"
                raise IndexUnusable(f"the chunk at {chunk.chunk_start_offset} cannot be read ({why})") from None
            finally:
                if job is not None:
                    free.append(job[1])
            for message in out:
                counted[message[3]] += 1
            return out

        try:
            yield from in_time_order(chunks, read)
        finally:  # an error, or a reader that stops early: no thread goes on reading
            pool.shutdown(wait=True, cancel_futures=True)
        declared = {c.id: c.count for c in self.connections if c.id in chosen}
        if counted != declared:
            raise IndexUnusable("the message indexes do not hold as many messages as the statistics declare")

    def _unpack(self, chunk: ChunkIndex, buffer: bytearray) -> memoryview:
        """A compressed chunk's records, decompressed into ``buffer``: read whole, checked
        against its size and CRC."""
        if chunk.compression not in DECOMPRESSORS:
            raise IndexUnusable(f"a chunk is compressed with {chunk.compression!r}, unknown to the fast reader")
        self.file.read_through()
        block = self.file.read(chunk.chunk_start_offset, chunk.chunk_length)
        if block[0] != OP_CHUNK or int.from_bytes(block[1:9], "little") != chunk.chunk_length - 9:
            raise IndexUnusable("no chunk where the summary says one starts")
        at = _records_start(chunk) - chunk.chunk_start_offset
        stored = memoryview(block)[at : at + chunk.compressed_size]
        records = memoryview(buffer)[: chunk.uncompressed_size]
        got = DECOMPRESSORS[chunk.compression](stored, records)
        (crc,) = struct.unpack_from("<I", block, 1 + 8 + 8 + 8 + 8)  # after opcode, length, times, size
        if got != chunk.uncompressed_size or (crc and zlib.crc32(records) != crc):
            raise IndexUnusable("a compressed chunk fails its size or CRC check")
        return records

    def _chunk_messages(self, chunk: ChunkIndex, wanted: set[int], records: memoryview | None) -> list[Message]:
        """The wanted messages of ``chunk``, from its ``records`` (``_unpack``'s, for a compressed
        chunk) or, uncompressed, read through its message indexes."""
        if chunk.compression and records is None:
            raise IndexUnusable("a compressed chunk was not decompressed")
        index_start = chunk.chunk_start_offset + chunk.chunk_length
        indexes = memoryview(self.file.read(index_start, chunk.message_index_length))
        entries = _index_entries(indexes, index_start, chunk)
        if any(offset >= chunk.uncompressed_size for _, _, offset in entries):
            raise IndexUnusable("a message index points past its chunk's end")
        mine = [(t, cid, offset) for cid, t, offset in entries if cid in wanted]
        buffers: dict[int, tuple[bytes | memoryview, int]]
        if records is not None:
            buffers = {o: (records, 0) for _, _, o in mine}
        else:
            offsets = (offset for _, _, offset in entries)
            start, size = _records_start(chunk), chunk.uncompressed_size
            buffers = read_records(self.file, start, size, offsets, [o for _, _, o in mine])
        out = []
        for t, cid, offset in mine:
            buffer, base = buffers[offset]
            out.append((t, chunk.chunk_start_offset, offset, cid, _message(buffer, offset - base, cid, t)))
        if out and min(out)[0] < chunk.message_start_time:
            raise IndexUnusable("a chunk holds messages before the start time its index gives it")
        return out


def _index_entries(block: memoryview, at: int, chunk: ChunkIndex) -> list[tuple[int, int, int]]:
    """``(channel, log time, offset)`` of every message of the chunk, from its message indexes."""
    entries: list[tuple[int, int, int]] = []
    for cid, offset in chunk.message_index_offsets.items():
        pos = offset - at
        if pos < 0 or pos + _INDEX_HEAD.size > len(block):
            raise IndexUnusable("a message index lies outside its chunk's index block")
        op, length, channel, size = _INDEX_HEAD.unpack_from(block, pos)
        end = pos + _INDEX_HEAD.size + size
        if op != OP_MESSAGE_INDEX or channel != cid or size % 16 or length != 2 + 4 + size or end > len(block):
            raise IndexUnusable("a message index is damaged")
        pairs = struct.unpack_from(f"<{size // 8}Q", block, pos + _INDEX_HEAD.size)
        entries.extend((cid, pairs[i], pairs[i + 1]) for i in range(0, len(pairs), 2))
    return entries


def _message(buffer: bytes | memoryview, at: int, cid: int, time_ns: int) -> bytes:
    """The data of the message record at ``at``, checked against its index entry."""
    if at < 0 or at + _MESSAGE_HEAD.size > len(buffer):
        raise IndexUnusable("a message record lies outside its chunk")
    op, length, channel, _, log_time, _ = _MESSAGE_HEAD.unpack_from(buffer, at)
    end = at + 9 + length
    if op != OP_MESSAGE or channel != cid or log_time != time_ns or length < 22 or end > len(buffer):
        raise IndexUnusable("a message record is not the one the index names")
    return bytes(buffer[at + _MESSAGE_HEAD.size : end])
