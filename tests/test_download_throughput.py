"""The fetcher's pipeline (receive, hash and write on three threads, ``BUFFERS`` buffers going
round) against the real HTTP server of the tests on 127.0.0.1, with files larger than all its
buffers together: every byte and the sha256 arrive exactly, a resume hashes the prefix, a stop
ends both threads, and a failing disk neither hangs the reader nor leaves a file in place."""

from __future__ import annotations

import gzip
import hashlib
import os
import threading
import time
from http.server import BaseHTTPRequestHandler
from pathlib import Path

import pytest

from marslgpr_data.catalogue.manifest import FileEntry
from marslgpr_data.checksums import Cancelled
from marslgpr_data.download import fetch, transfer
from marslgpr_data.errors import DataError, OutputError

from .httpserver import Faults, FileServer, LocalServer

REL = "seq/big.bin"
SIZE = 2 * transfer.BUFFERS * transfer.BUFFER + 12_345
"""Twice what all buffers hold, and no whole number of buffers."""
POLICY = fetch.RetryPolicy(attempts=1, backoff_s=0.0, timeout_s=5.0)


@pytest.fixture(scope="module")
def data() -> bytes:
    return os.urandom(SIZE)


@pytest.fixture(scope="module")
def running_server(data: bytes, tmp_path_factory: pytest.TempPathFactory):  # type: ignore[no-untyped-def]
    site = tmp_path_factory.mktemp("site")
    (site / REL).parent.mkdir(parents=True)
    (site / REL).write_bytes(data)
    with FileServer(site) as srv:
        yield srv


@pytest.fixture
def server(running_server: FileServer) -> FileServer:
    """The module's server, with no faults and an empty log."""
    running_server.faults = Faults()
    running_server.log.clear()
    return running_server


def _entry(data: bytes, rel: str = REL) -> FileEntry:
    return FileEntry(rel, len(data), hashlib.sha256(data).hexdigest(), "bag")


def _pipeline_threads() -> list[threading.Thread]:
    return [t for t in threading.enumerate() if t.name in ("fetch-hash", "fetch-write")]


def _fetch(url: str, entry: FileEntry, target: Path) -> fetch.Received:
    return fetch.fetch(fetch.new_session(), [url], entry, target, POLICY, lambda n: None)


def test_a_file_larger_than_all_buffers_arrives_exactly(server: FileServer, data: bytes, tmp_path: Path) -> None:
    target, seen = tmp_path / "dest" / REL, []
    entry = _entry(data)
    got = fetch.fetch(fetch.new_session(), [f"{server.url}/{REL}"], entry, target, POLICY, seen.append)
    assert target.read_bytes() == data
    assert got == fetch.Received(0, SIZE, entry.sha256)
    assert seen[0] == 0 and seen[-1] == SIZE and seen == sorted(seen) and len(seen) > 2
    assert not fetch.part_path(target).exists() and not fetch.meta_path(target).exists()
    assert not _pipeline_threads()


def test_a_clean_cut_keeps_every_byte_and_the_resume_hashes_the_prefix(
    server: FileServer, data: bytes, tmp_path: Path
) -> None:
    target, entry = tmp_path / "dest" / REL, _entry(data)
    cut = transfer.BUFFERS * transfer.BUFFER + 777  # more than the buffers hold: some were used twice
    server.faults.drop_after[REL] = cut
    with pytest.raises(DataError, match="connection closed after"):
        _fetch(f"{server.url}/{REL}", entry, target)
    part = fetch.part_path(target)
    assert part.read_bytes() == data[:cut], "every byte that arrived is in the .part, in order"
    assert not target.exists() and not _pipeline_threads()
    got = _fetch(f"{server.url}/{REL}", entry, target)
    assert got == fetch.Received(cut, SIZE, entry.sha256), "the sha256 covers the prefix on disk too"
    assert target.read_bytes() == data
    last = server.requests_for(REL)[-1]
    assert last.status == 206 and last.range == f"bytes={cut}-" and last.sent == SIZE - cut


def test_a_wrong_byte_past_the_buffers_fails_the_sha256_and_nothing_is_kept(
    server: FileServer, data: bytes, tmp_path: Path
) -> None:
    target = tmp_path / "dest" / REL
    changed = bytearray(data)
    changed[-5] ^= 0x01  # in the last buffer, after every buffer went round at least once
    with pytest.raises(DataError, match="sha256"):
        _fetch(f"{server.url}/{REL}", _entry(bytes(changed)), target)
    assert not target.exists() and not fetch.part_path(target).exists()


def test_a_stop_mid_transfer_ends_both_threads_and_keeps_only_the_part(
    server: FileServer, data: bytes, tmp_path: Path
) -> None:
    server.faults.chunk_delay_s = 0.002  # about 30 MB/s: the file takes about a second
    target, entry, transfers = tmp_path / "dest" / REL, _entry(data), fetch.Transfers()
    part, outcome = fetch.part_path(target), []

    def run() -> None:
        try:
            fetch.fetch(fetch.new_session(), [f"{server.url}/{REL}"], entry, target, POLICY, lambda n: None, transfers)
        except BaseException as exc:
            outcome.append(exc)

    thread = threading.Thread(target=run)
    thread.start()
    deadline = time.monotonic() + 10
    while not (part.exists() and part.stat().st_size >= transfer.BUFFER) and thread.is_alive():
        assert time.monotonic() < deadline
        time.sleep(0.01)
    assert _pipeline_threads(), "the hashing and writing threads run during the transfer"
    stopped = time.monotonic()
    transfers.cancel()
    thread.join(5)
    assert not thread.is_alive() and time.monotonic() - stopped < 1.0
    assert [type(e) for e in outcome] == [Cancelled]
    assert not _pipeline_threads(), "no hashing or writing thread is left running"
    kept = part.read_bytes()
    assert 0 < len(kept) < SIZE and kept == data[: len(kept)]
    assert sorted(p.name for p in target.parent.iterdir()) == [part.name, fetch.meta_path(target).name]


@pytest.mark.parametrize("buffers", [1, transfer.BUFFERS])
def test_a_failing_disk_stops_the_reader_without_a_hang(
    server: FileServer, data: bytes, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, buffers: int
) -> None:
    """The ``.part`` is /dev/full: every write fails (ENOSPC) while the body, larger than all
    buffers, still comes. The failed pieces' buffers must still go round: with one buffer,
    the reader waits for it right after the first piece, and would wait forever."""
    if not Path("/dev/full").exists():
        pytest.skip("no /dev/full here")
    monkeypatch.setattr(transfer, "BUFFERS", buffers)
    target = tmp_path / "dest" / REL
    target.parent.mkdir(parents=True)
    fetch.part_path(target).symlink_to("/dev/full")
    outcome: list[BaseException] = []

    def run() -> None:
        try:
            _fetch(f"{server.url}/{REL}", _entry(data), target)
        except BaseException as exc:
            outcome.append(exc)

    thread = threading.Thread(target=run, daemon=True)
    thread.start()
    thread.join(10)
    assert not thread.is_alive(), "the reader hangs after the disk failed"
    assert [type(e) for e in outcome] == [OutputError]
    assert "cannot write (No space left on device)" in str(outcome[0])
    assert not target.exists() and not _pipeline_threads()


class GzipServer(LocalServer):
    """Answers with the body gzipped (although identity was asked for) and no Content-Length."""

    def __init__(self, data: bytes) -> None:
        self.body = gzip.compress(data, compresslevel=0)  # stored blocks: quick, and gzip all the same
        self.start_server()

    def handle(self, h: BaseHTTPRequestHandler) -> None:
        h.send_response(200)
        h.send_header("Content-Encoding", "gzip")
        h.send_header("ETag", '"gz"')
        h.close_connection = True
        h.end_headers()
        h.wfile.write(self.body)


def test_a_body_encoded_anyway_is_decoded(data: bytes, tmp_path: Path) -> None:
    target, entry = tmp_path / "dest" / REL, _entry(data)
    with GzipServer(data) as srv:
        got = _fetch(f"{srv.url}/{REL}", entry, target)
    assert got.sha256 == entry.sha256 and target.read_bytes() == data


def test_the_connection_is_kept_for_the_next_file(tmp_path: Path) -> None:
    """The body is read under urllib3 (from http.client), so urllib3 must still get the
    connection back at its end: over HTTP/1.1, three files come over one connection."""
    files = {f"seq/f{i}.bin": os.urandom(200_000 + i) for i in range(3)}
    for rel, content in files.items():
        (tmp_path / "site" / rel).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / "site" / rel).write_bytes(content)
    with FileServer(tmp_path / "site") as srv, fetch.new_session() as session:
        srv.httpd.RequestHandlerClass.protocol_version = "HTTP/1.1"  # keep-alive
        peers: list[int] = []
        serve = srv.handle

        def handle(h: BaseHTTPRequestHandler) -> None:
            peers.append(h.client_address[1])
            serve(h)

        srv.handle = handle  # type: ignore[method-assign]
        for rel, content in files.items():
            target = tmp_path / "dest" / rel
            fetch.fetch(session, [f"{srv.url}/{rel}"], _entry(content, rel), target, POLICY, lambda n: None)
            assert target.read_bytes() == content
    assert len(peers) == 3 and len(set(peers)) == 1
