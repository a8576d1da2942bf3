"""A resume must check the validator itself: a server that ignores ``If-Range``.

``tests/httpserver.py`` honours ``If-Range``, so a file changed on the server never reaches the
client's own check there. The server here does what some CDNs and hand-written servers do: it
answers every ``Range`` request with 206 from the asked offset, whatever ``If-Range`` says. The
file changes (new bytes of the same size, a new ETag and Last-Modified) between an interrupted
download and its resume; the client must notice from the 206's validator that its ``.part`` is
a prefix of another file, start over, and end with the new file, never with the old prefix
spliced onto the new tail.
"""

from __future__ import annotations

import email.utils
import hashlib
import os
from dataclasses import dataclass, field
from http.server import BaseHTTPRequestHandler
from pathlib import Path
from urllib.parse import unquote

import pytest

from marslgpr_data.catalogue import build_manifest, load_manifest, write_manifest
from marslgpr_data.checksums import sha256
from marslgpr_data.download import RetryPolicy, download

from .httpserver import LocalServer

FAST = RetryPolicy(attempts=3, backoff_s=0.01, timeout_s=5.0)
REL = "seq/data.bin"
SIZE = 1_000_000


@dataclass
class Seen:
    path: str
    status: int
    range: str | None
    if_range: str | None
    sent: int = 0


@dataclass
class Version:
    data: bytes
    manifest: bytes
    etag: str | None
    last_modified: str | None


@dataclass
class RangeIgnoringServer(LocalServer):
    """Serves ``manifest.json`` and one file of the current ``version``; ``Range`` always wins."""

    version: Version
    drop_after: int | None = None
    """Cut the connection of the next request for the file after this many bytes (once)."""
    log: list[Seen] = field(default_factory=list)

    def __post_init__(self) -> None:
        self.start_server()

    def for_file(self) -> list[Seen]:
        return [s for s in self.log if s.path == REL]

    def handle(self, h: BaseHTTPRequestHandler) -> None:
        rel = unquote(h.path.lstrip("/"))
        v = self.version
        if rel == "manifest.json":
            body, status, start = v.manifest, 200, 0
        elif rel == REL:
            wanted = h.headers.get("Range") or ""
            start = int(wanted[len("bytes=") : -1]) if wanted.startswith("bytes=") and wanted.endswith("-") else 0
            status = 206 if wanted else 200  # If-Range is never looked at
            body = v.data[start:]
        else:
            h.send_response(404)
            h.send_header("Content-Length", "0")
            h.end_headers()
            return
        h.send_response(status)
        h.send_header("Content-Length", str(len(body)))
        if rel == REL:
            if v.etag:
                h.send_header("ETag", v.etag)
            if v.last_modified:
                h.send_header("Last-Modified", v.last_modified)
            h.send_header("Accept-Ranges", "bytes")
            if status == 206:
                h.send_header("Content-Range", f"bytes {start}-{len(v.data) - 1}/{len(v.data)}")
        seen = Seen(rel, status, h.headers.get("Range"), h.headers.get("If-Range"))
        self.log.append(seen)
        limit = None
        if rel == REL:
            limit, self.drop_after = self.drop_after, None
        h.end_headers()
        try:
            if limit is not None:
                h.wfile.write(body[:limit])
                h.wfile.flush()
                seen.sent = limit
                h.close_connection = True
                h.connection.shutdown(2)
                return
            h.wfile.write(body)
            seen.sent = len(body)
        except (BrokenPipeError, ConnectionResetError, OSError):
            pass


def _version(site: Path, tmp: Path, data: bytes, n: int, validators: str) -> Version:
    """Publish ``data`` as the n-th version of the file: its manifest and its validators."""
    (site / REL).parent.mkdir(parents=True, exist_ok=True)
    (site / REL).write_bytes(data)
    path = tmp / f"manifest-{n}.json"
    write_manifest(build_manifest(site, None, "validator"), path)
    etag = f'"{hashlib.sha256(data).hexdigest()[:16]}"' if validators in ("etag", "both") else None
    hour = 1_700_000_000 + 3600 * n
    modified = email.utils.formatdate(hour, usegmt=True) if validators in ("last-modified", "both") else None
    return Version(data, path.read_bytes(), etag, modified)


@pytest.mark.parametrize("validators", ["etag", "last-modified", "both"])
def test_a_206_with_another_validator_restarts_instead_of_splicing(tmp_path: Path, validators: str) -> None:
    site, dest = tmp_path / "site", tmp_path / "dest"
    old, new = os.urandom(SIZE), os.urandom(SIZE)
    first = _version(site, tmp_path, old, 1, validators)
    with RangeIgnoringServer(first, drop_after=400_000) as srv:
        summary = download(None, dest, mirror=srv.url, policy=RetryPolicy(attempts=1, backoff_s=0.0))
        assert [o.path for o in summary.failed] == [REL]
        part = dest / f"{REL}.part"
        have = part.stat().st_size
        assert 0 < have <= 400_000
        assert part.read_bytes() == old[:have]
        assert (dest / f"{REL}.part.json").is_file()

        # The mirror now holds another file of the same size, under new validators.
        second = _version(site, tmp_path, new, 2, validators)
        assert (second.etag, second.last_modified) != (first.etag, first.last_modified)
        srv.version = second
        before = len(srv.for_file())
        summary = download(None, dest, mirror=srv.url, policy=FAST)

    assert not summary.failed, [o.message for o in summary.failed]
    assert [o.status for o in summary.outcomes] == ["downloaded"]  # not "resumed"
    assert (dest / REL).read_bytes() == new
    entry = next(f for s in load_manifest(tmp_path / "manifest-2.json").sequences for f in s.files)
    assert entry.path == REL and sha256(dest / REL) == entry.sha256 == hashlib.sha256(new).hexdigest()
    assert not list(dest.rglob("*.part")) and not list(dest.rglob("*.part.json"))
    resume, *rest = srv.for_file()[before:]
    # The client asked for the rest under the old validator; the server sent the new file's tail anyway ...
    assert resume.range == f"bytes={have}-" and resume.status == 206
    assert resume.if_range == (first.etag or first.last_modified)
    # ... and the client dropped it and fetched the whole new file.
    assert [(r.status, r.range, r.sent) for r in rest] == [(200, None, SIZE)]
