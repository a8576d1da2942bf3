"""Move a response body to disk at the speed of the network: received, hashed and written at
once, each on a thread of its own (hashlib and file writes release the GIL).

A few large buffers go round (read into straight from the socket, hashed, written, free
again): nothing is copied or allocated per read, the memory is bounded, and a failure to hash
or write stops the transfer at the reader's next buffer without ever leaving it waiting.
"""

from __future__ import annotations

import contextlib
import hashlib
import http.client
import queue
import threading
import time
from collections.abc import Callable, Iterator
from typing import BinaryIO

import requests
import urllib3

CHUNK = 1 << 16
"""Bytes of a page read at once, and of the first read of a body."""
BUFFER = 1 << 20
"""Bytes of a body read at once, at most: enough that Python's cost per read is small, and few
enough to stay in the processor's cache from the socket to the disk (4 MiB cost more kernel time)."""
BUFFERS = 8
"""Buffers of one file between receiving, hashing and writing: at most 8 MiB of memory."""
READ_S = 0.2
"""A read of the body should take about this long: shorter reads grow (to ``BUFFER``), longer
ones shrink, so a slow server's bytes still reach the ``.part`` (and the progress) promptly."""
REPORT_EVERY = 1 << 22
"""Progress is reported every 4 MiB: per chunk, a progress display would cost more than the copy."""


class ConnectionLost(Exception):
    """Reading the body failed (a time-out, a reset): no failure to write, though both may be an ``OSError``."""


def body_reader(response: requests.Response) -> Callable[[memoryview], int]:
    """What fills a buffer with the next bytes of the body (0 at its end): http.client's
    ``readinto`` under urllib3's response, which copies nothing on the way, where it can."""
    encoded = response.headers.get("Content-Encoding", "identity").strip().lower() not in ("", "identity")
    readinto = getattr(getattr(response.raw, "_fp", None), "readinto", None)
    if readinto is not None and not encoded:

        def read_plain(buffer: memoryview) -> int:
            n = readinto(buffer)
            if not n:  # the end: urllib3, which read none of it, hands the connection back for the next file
                response.raw.read()
            return n

        return read_plain

    def read_decoded(buffer: memoryview) -> int:  # identity was asked for; a server that encodes anyway is decoded
        data = response.raw.read(len(buffer), decode_content=True)
        buffer[: len(data)] = data
        return len(data)

    return read_decoded


def receive(
    read: Callable[[memoryview], int],
    pipe: Pipeline,
    most: int,
    on_bytes: Callable[[int], None],
    check: Callable[[], None],
) -> None:
    """Read the body into ``pipe``'s buffers until it ends or passes ``most`` bytes; report
    progress. ``check`` raises once the transfers are cancelled (``fetch.Transfers.check``)."""
    received = reported = pipe.written
    size = CHUNK
    while received <= most:
        check()
        buffer = memoryview(pipe.free_buffer())
        started = time.monotonic()
        try:  # at most one byte past ``most``: enough to know the body is too long
            n = read(buffer[: min(size, most + 1 - received)])
        except urllib3.exceptions.DecodeError:
            raise
        except (OSError, http.client.HTTPException, urllib3.exceptions.HTTPError) as exc:
            raise ConnectionLost(_why(exc)) from None
        if not n:
            return
        pipe.put(buffer[:n])
        received += n
        took = time.monotonic() - started
        if took < READ_S / 2:
            size = min(size * 2, BUFFER)
        elif took > READ_S:
            size = max(size // 2, CHUNK)
        if pipe.written - reported >= REPORT_EVERY:
            reported = pipe.written
            on_bytes(reported)


def _why(exc: BaseException) -> str:
    if isinstance(exc, TimeoutError | urllib3.exceptions.TimeoutError):
        return "Read timed out."
    return str(exc).rsplit(":", 1)[-1].strip(" )'\"") or type(exc).__name__


class Pipeline:
    """Hash, then write, the pieces the reader puts in, each on a thread of its own beside it.

    hashlib and file writes release the GIL, so receiving, hashing and writing run at once.
    ``BUFFERS`` buffers go round (read into, hashed, written, free again): nothing is copied or
    allocated per read, and the memory is bounded. Leaving ``running`` waits for both threads,
    so nothing is written to the ``.part`` after it (a retry may open it again).
    """

    def __init__(self, digest: hashlib._Hash, written: int) -> None:
        self.written = written
        """The bytes in the file so far, as the writing thread has written them."""
        self.error: BaseException | None = None
        """What hashing or writing raised (a full disk): the reader raises it for its next buffer."""
        self._digest = digest
        self._free: queue.SimpleQueue[bytearray] = queue.SimpleQueue()
        self._to_hash: queue.SimpleQueue[memoryview | None] = queue.SimpleQueue()
        self._to_write: queue.SimpleQueue[memoryview | None] = queue.SimpleQueue()
        for _ in range(BUFFERS):
            self._free.put(bytearray(BUFFER))  # zero pages until touched: a small file costs little

    def free_buffer(self) -> bytearray:
        """A buffer to read into, once one is free."""
        buffer = self._free.get()
        if self.error is not None:
            raise self.error
        return buffer

    def put(self, piece: memoryview) -> None:
        """Hash and write ``piece`` (of a buffer from ``free_buffer``), after those put before."""
        self._to_hash.put(piece)

    @contextlib.contextmanager
    def running(self, out: BinaryIO) -> Iterator[None]:
        def write(piece: memoryview) -> None:
            out.write(piece)
            self.written += piece.nbytes

        stages = [
            threading.Thread(target=self._stage, args=args, name=name, daemon=True)
            for name, args in (
                ("fetch-hash", (self._to_hash, self._digest.update, self._to_write.put)),
                ("fetch-write", (self._to_write, write, self._recycle)),
            )
        ]
        try:
            for stage in stages:
                stage.start()
            yield
        finally:
            self._to_hash.put(None)  # passed on from stage to stage: each ends
            for stage in stages:
                if stage.ident is not None:  # started
                    stage.join()
        if self.error is not None:
            raise self.error

    def _recycle(self, piece: memoryview | None) -> None:
        if piece is not None:
            self._free.put(piece.obj)  # the buffer the piece is of

    def _stage(
        self,
        pieces: queue.SimpleQueue[memoryview | None],
        work: Callable[[memoryview], object],
        then: Callable[[memoryview | None], None],
    ) -> None:
        """Do ``work`` to each piece, then pass it on; after a failure, only pass it on: the
        buffers still go round, so the reader never waits for one that will not come."""
        while True:
            piece = pieces.get()
            if piece is None:
                then(None)
                return
            if self.error is None:
                try:
                    work(piece)
                except BaseException as exc:
                    self.error = exc
            then(piece)
