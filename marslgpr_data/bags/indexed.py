"""What the index-driven readers share: positioned reads, the reads merged, the typestore of
the bag's own definitions, and the one way they give up.

A ROS1 bag or an MCAP file says in its index where every message record lies. The readers of
``ros1_index`` and ``mcap_index`` read only the records of the wanted connections (and, for a
compressed chunk, the chunk once, whole), with unbuffered ``pread`` so that the bytes read are
the bytes asked for. Anything they do not recognise, and any record that is not what the index
says it is, raises ``IndexUnusable`` before a wrong message is given: the caller then reads the
bag through the library instead (``reader.BagReader``).
"""

from __future__ import annotations

import bisect
import heapq
import itertools
import os
import threading
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import TypeVar

import numpy as np
from rosbags.typesys import Stores, get_types_from_idl, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore

MERGE_GAP = 4096
"""Two wanted byte ranges closer than this are read as one (a seek costs more than 4 KiB)."""


class IndexUnusable(Exception):
    """The bag's index cannot be used to read it (absent, of an unknown kind, or not matching
    the records): read the bag with the library instead. The message says why."""


@dataclass(frozen=True)
class IndexedConnection:
    """A topic's connection (ROS1) or channel (MCAP) as its bag's index describes it."""

    id: int
    topic: str
    msgtype: str
    definition_format: str
    """``msg`` (ROS1 and ros2msg text) or ``idl``."""
    definition: str
    count: int
    cdr: bool


class RandomFile:
    """A file read only by ``pread``, with the kernel's read-ahead off (``POSIX_FADV_RANDOM``):
    what is read is what was asked for, until ``read_through`` says the file will be read nearly
    whole. Counts the bytes it read."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.fd = os.open(path, os.O_RDONLY)
        self.size = os.fstat(self.fd).st_size
        self.bytes_read = 0
        self._count = threading.Lock()
        self._sequential = False
        if hasattr(os, "posix_fadvise"):
            os.posix_fadvise(self.fd, 0, 0, os.POSIX_FADV_RANDOM)

    def read(self, offset: int, size: int) -> bytes:
        """Exactly ``size`` bytes at ``offset``; ``IndexUnusable`` if the file ends before."""
        if offset < 0 or size < 0 or offset + size > self.size:
            raise IndexUnusable(f"the index points past the end of the file ({offset} + {size} > {self.size} bytes)")
        data = os.pread(self.fd, size, offset)
        while len(data) < size:  # a short read is legal for pread; EOF was excluded above
            more = os.pread(self.fd, size - len(data), offset + len(data))
            if not more:
                raise IndexUnusable(f"the file ended while reading {size} bytes at {offset}")
            data += more
        with self._count:  # read from worker threads too (mcap_index)
            self.bytes_read += size
        return data

    def read_through(self) -> None:
        """The file will be read nearly whole (its chunks are compressed): let the kernel read ahead."""
        if hasattr(os, "posix_fadvise") and not self._sequential:
            os.posix_fadvise(self.fd, 0, 0, os.POSIX_FADV_SEQUENTIAL)
            self._sequential = True

    def will_need(self, offset: int, size: int) -> None:
        """Ask the kernel to start reading a range now (a chunk to be read whole next)."""
        if hasattr(os, "posix_fadvise") and 0 <= offset < self.size:
            os.posix_fadvise(self.fd, offset, min(size, self.size - offset), os.POSIX_FADV_WILLNEED)

    def close(self) -> None:
        os.close(self.fd)


class IndexReader:
    """One bag file read through its index: its ``connections``, and their messages in order.
    A subclass reads the index in ``_open`` and gives a chunk's messages in ``batches``."""

    connections: list[IndexedConnection]

    def __init__(self, path: Path) -> None:
        self.path = Path(path)
        self.file = RandomFile(self.path)
        try:
            self._open()
        except BaseException:
            self.file.close()
            raise

    def _open(self) -> None:
        raise NotImplementedError

    def close(self) -> None:
        self.file.close()

    @property
    def bytes_read(self) -> int:
        return self.file.bytes_read

    def batches(self, wanted: Sequence[int]) -> Iterator[list[Message]]:
        """The messages of the ``wanted`` connections (in this order of preference for ties),
        in log-time order, as lists of ``Message``."""
        raise NotImplementedError

    def messages(self, wanted: Sequence[int]) -> Iterator[tuple[int, int, bytes]]:
        """``(connection id, log time ns, serialized message)`` of ``batches``, one by one."""
        return flatten(self.batches(wanted))


def merged(ranges: Iterable[tuple[int, int]], gap: int = MERGE_GAP) -> Iterator[tuple[int, int, list[int]]]:
    """``(start, stop)`` ranges, sorted, merged where they are less than ``gap`` apart: yields
    ``(start, stop, indexes)`` of each read and which input ranges it covers."""
    order = sorted(range(len(ranges := list(ranges))), key=lambda i: ranges[i])
    current: list[int] = []
    start = stop = 0
    for i in order:
        lo, hi = ranges[i]
        if current and lo - stop < gap:
            stop = max(stop, hi)
            current.append(i)
            continue
        if current:
            yield start, stop, current
        start, stop, current = lo, hi, [i]
    if current:
        yield start, stop, current


def read_records(
    file: RandomFile, start: int, size: int, offsets: Iterable[int], wanted: Sequence[int]
) -> dict[int, tuple[bytes, int]]:
    """The wanted records of an uncompressed chunk whose records begin at ``start`` in ``file``
    and span ``size`` bytes. A record runs to where the next of ``offsets`` (every record's,
    from the chunk's index) begins; records less than ``MERGE_GAP`` apart are read at once.
    Maps each ``wanted`` offset to (the bytes read, the offset in the chunk where they begin)."""
    ends = sorted({*offsets, size})
    extent = dict(itertools.pairwise(ends))
    ranges = [(start + o, start + extent[o]) for o in wanted]
    buffers: dict[int, tuple[bytes, int]] = {}
    for lo, hi, covered in merged(ranges):
        data = file.read(lo, hi - lo)
        for i in covered:
            buffers[wanted[i]] = (data, lo - start)
    return buffers


def read_merged(file: RandomFile, lo: np.ndarray, hi: np.ndarray, of: np.ndarray) -> tuple[bytes, np.ndarray]:
    """The byte ranges ``[lo, hi)`` of ``file`` as one buffer, and where each range begins in
    it: ``read_records``' reads (ranges of one chunk, ``of``, less than ``MERGE_GAP`` apart read
    at once), found with numpy for many ranges, of many chunks, at a time."""
    if not len(lo):
        return b"", np.zeros(0, dtype=np.int64)
    order = np.lexsort((hi, lo))
    lo_sorted, of_sorted = lo[order], of[order]
    stop = np.maximum.accumulate(hi[order])
    new = np.ones(len(order), dtype=bool)
    new[1:] = (lo_sorted[1:] - stop[:-1] >= MERGE_GAP) | (of_sorted[1:] != of_sorted[:-1])
    first = np.flatnonzero(new)
    read_lo, read_hi = lo_sorted[first], stop[np.append(first[1:] - 1, len(order) - 1)]
    parts = [file.read(a, b - a) for a, b in zip(read_lo.tolist(), read_hi.tolist(), strict=True)]
    base = np.cumsum(read_hi - read_lo) - (read_hi - read_lo)
    group = np.cumsum(new) - 1
    at = np.empty(len(order), dtype=np.int64)
    at[order] = base[group] + lo_sorted - read_lo[group]
    return b"".join(parts), at


Chunk = TypeVar("Chunk")
Message = tuple[int, int, int, int, bytes]
"""(log time ns, two keys that break ties as rosbags does, connection id, serialized message)."""


def in_time_order(chunks: list[tuple[int, Chunk]], read: Callable[[Chunk], list[Message]]) -> Iterator[list[Message]]:
    """The messages of ``chunks`` (each with the earliest log time it holds) in log-time order,
    ties by the readers' two keys (rosbags' order), a batch at a time.

    Chunks are read in order of their start and a message is given once no chunk still to be
    read can hold an earlier one, so only the chunks that overlap in time are held at once.
    """
    pending: list[Message] = []  # sorted; chunks of a bag rarely overlap, so mostly one chunk's
    for start_ns, chunk in sorted(chunks, key=lambda c: c[0]):
        ready = bisect.bisect_left(pending, (start_ns,))
        if ready:
            yield pending[:ready]
        messages = sorted(read(chunk))
        pending = list(heapq.merge(pending[ready:], messages)) if ready < len(pending) else messages
    if pending:
        yield pending


def flatten(batches: Iterator[list[Message]]) -> Iterator[tuple[int, int, bytes]]:
    """``(connection id, log time, data)`` of each message of ``batches``."""
    for batch in batches:
        for t, _, _, cid, data in batch:
            yield cid, t, data


def typestore_of(connections: Iterable[IndexedConnection]) -> Typestore:
    """A typestore of the definitions the bag embeds for ``connections`` (as rosbags' AnyReader
    builds it). The same definitions give the same store, whose compiled (de)serializers are
    then reused from one bag to the next."""
    return _typestore(frozenset((c.msgtype, c.definition_format, c.definition) for c in connections))


@lru_cache(maxsize=16)
def _typestore(definitions: frozenset[tuple[str, str, str]]) -> Typestore:
    types: dict = {}
    separator = "=" * 80 + "\n"
    for msgtype, definition_format, definition in sorted(definitions):
        try:
            if definition_format == "msg":
                types.update(get_types_from_msg(definition, msgtype))
            elif definition.startswith(f"{separator}IDL: "):
                for part in definition.split(separator)[1:]:
                    types.update(get_types_from_idl(part.split("\n", 1)[1]))
            else:
                types.update(get_types_from_idl(definition))
        except Exception as exc:  # a damaged definition fails in the parser, in any way
            raise IndexUnusable(f"the definition of {msgtype} cannot be parsed ({exc})") from None
    store = get_typestore(Stores.EMPTY)
    store.register(types)
    return store
