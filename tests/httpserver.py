"""Real HTTP servers on 127.0.0.1 for the download tests: a file server with fault injection, and one that
answers like Google Drive (confirmation pages, quota and permission pages)."""

from __future__ import annotations

import email.utils
import hashlib
import re
import threading
import time
from dataclasses import dataclass, field
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path
from typing import Any, Self
from urllib.parse import parse_qsl, unquote, urlsplit


def send_body(h: Any, body: bytes, entry: Any, limit: int | None, delay_s: float = 0.0) -> None:
    """Send ``body`` in 64 KiB pieces, counting them in ``entry.sent``; after ``limit`` bytes the
    connection is cut (an interrupted transfer). A client that hangs up is not an error."""
    try:
        for i in range(0, len(body), 65536):
            piece = body[i : i + 65536]
            if limit is not None and entry.sent + len(piece) > limit:
                piece = piece[: limit - entry.sent]
                entry.sent += len(piece)
                h.wfile.write(piece)
                h.wfile.flush()
                h.close_connection = True
                h.connection.shutdown(2)
                return
            entry.sent += len(piece)
            h.wfile.write(piece)
            if delay_s:
                time.sleep(delay_s)
    except (BrokenPipeError, ConnectionResetError, OSError):
        pass


@dataclass
class Faults:
    ignore_range: bool = False
    drop_after: dict[str, int] = field(default_factory=dict)
    """Path -> bytes after which the connection is cut (once)."""
    corrupt: set[str] = field(default_factory=set)
    fail_first: dict[str, int] = field(default_factory=dict)
    """Path -> how many requests answer 500 before it works."""
    missing: set[str] = field(default_factory=set)
    refuse_range: set[str] = field(default_factory=set)
    """Paths that answer 416 to any Range request."""
    chunk_delay_s: float = 0.0
    stall_s: float = 0.0
    stall_for: dict[str, float] = field(default_factory=dict)
    """Path -> seconds of silence after the headers (``stall_s`` applies to every path)."""
    no_length: set[str] = field(default_factory=set)
    """Paths answered without Content-Length: the body ends when the connection closes."""


@dataclass
class Request:
    path: str
    status: int
    range: str | None
    sent: int


class LocalServer:
    """A real HTTP server on 127.0.0.1, serving from a thread while in a ``with`` block;
    subclasses answer each GET in ``handle``."""

    def start_server(self) -> None:
        server = self

        class Handler(BaseHTTPRequestHandler):
            def log_message(self, *args: object) -> None:
                pass

            def do_GET(self) -> None:
                server.handle(self)

        self.httpd = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        self.httpd.daemon_threads = True
        self.thread = threading.Thread(target=self.httpd.serve_forever, daemon=True)

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self.httpd.server_address[1]}"

    def __enter__(self) -> Self:
        self.thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.httpd.shutdown()
        self.httpd.server_close()

    def handle(self, h: BaseHTTPRequestHandler) -> None:
        raise NotImplementedError


class FileServer(LocalServer):
    def __init__(self, root: Path) -> None:
        self.root = root
        self.faults = Faults()
        self.log: list[Request] = []
        self.start_server()

    def requests_for(self, rel: str) -> list[Request]:
        return [r for r in self.log if r.path == rel]

    def handle(self, h: BaseHTTPRequestHandler) -> None:
        rel = unquote(h.path.lstrip("/"))
        f = self.faults
        path = self.root / rel
        if rel in f.missing or not path.is_file():
            return self._reply(h, rel, 404, b"not found")
        if f.fail_first.get(rel, 0) > 0:
            f.fail_first[rel] -= 1
            return self._reply(h, rel, 500, b"try again")
        if rel in f.refuse_range and h.headers.get("Range"):
            return self._reply(h, rel, 416, b"range not satisfiable")
        data = path.read_bytes()
        if rel in f.corrupt:
            data = bytes([data[0] ^ 0xFF]) + data[1:]
        stat = path.stat()
        etag = f'"{stat.st_size}-{stat.st_mtime_ns}"'
        modified = email.utils.formatdate(stat.st_mtime, usegmt=True)
        start = 0
        wanted = h.headers.get("Range")
        if_range = h.headers.get("If-Range")
        match = re.fullmatch(r"bytes=(\d+)-", wanted or "")
        status = 200
        if match and not f.ignore_range and (not if_range or if_range in (etag, modified)):
            start = int(match.group(1))
            status = 206
        body = data[start:]
        h.send_response(status)
        if rel in f.no_length:
            h.close_connection = True
        else:
            h.send_header("Content-Length", str(len(body)))
        h.send_header("ETag", etag)
        h.send_header("Last-Modified", modified)
        h.send_header("Accept-Ranges", "bytes")
        if status == 206:
            h.send_header("Content-Range", f"bytes {start}-{len(data) - 1}/{len(data)}")
        # Logged before any byte goes out, and counted before each write: a client that has
        # the bytes can always find them in the log (no race with the test that reads it).
        entry = Request(rel, status, wanted, 0)
        self.log.append(entry)
        limit = f.drop_after.pop(rel, None)
        h.end_headers()
        stall = f.stall_for.get(rel, f.stall_s)
        if stall:
            time.sleep(stall)
        send_body(h, body, entry, limit, f.chunk_delay_s)

    def _reply(self, h: BaseHTTPRequestHandler, rel: str, status: int, body: bytes) -> None:
        self.log.append(Request(rel, status, h.headers.get("Range"), len(body)))
        h.send_response(status)
        h.send_header("Content-Length", str(len(body)))
        h.end_headers()
        h.wfile.write(body)


DRIVE_PAGES = {
    "quota": (
        "<html><head><title>Google Drive - Quota exceeded</title></head><body>"
        '<p class="uc-error-caption">Sorry, you can&#39;t view or download this file at this time.</p>'
        '<p class="uc-error-subcaption">Too many users have viewed or downloaded this file recently. Please try '
        "accessing the file again later. If the file you are trying to access is particularly large or is shared "
        "with many people, it may take up to 24 hours to be able to view or download the file.</p></body></html>"
    ),
    "permission": (
        "<html><head><title>Google Drive - You need access</title></head><body><h1>You need access</h1>"
        "<p>Request access, or switch to an account with access.</p>"
        '<form action="/request-access" method="post"><input type="hidden" name="id" value="x">'
        '<input type="submit" value="Request access"></form></body></html>'
    ),
    "other": "<html><head><title>Wi-Fi login</title></head><body><p>Accept the terms to go on.</p></body></html>",
}
"""Pages a Drive link may answer instead of the file (the wording of Google Drive's own)."""


@dataclass
class DriveRequest:
    endpoint: str
    """``uc`` (the download link) or ``download`` (where a confirmation leads)."""
    file_id: str
    status: int
    range: str | None
    sent: int
    page: bool
    """Answered with a web page, not the file."""


class DriveServer(LocalServer):
    """Answers like Google Drive, on 127.0.0.1: ``/uc?export=download&id=ID`` gives a small file
    at once (or after a ``redirect`` to ``/download``); a file over ``large_over`` bytes first
    gets the virus-scan warning page, of one ``variant``:

    - ``form``: a ``download-form`` (GET to ``/download`` with ``id``, ``export``, ``confirm``,
      ``uuid``), as Drive does now;
    - ``link``: a link to ``/uc?export=download&confirm=TOKEN&id=ID``, as Drive did before;
    - ``cookie``: only a ``download_warning_*=TOKEN`` cookie, which the confirmation must carry.

    ``pages`` answers a page instead (``DRIVE_PAGES``); ``ranges=False`` answers every Range
    request with the whole file (200); ``drop_after`` cuts the file's next transfer (once);
    ``no_length`` leaves ``Content-Length`` out.
    """

    def __init__(self, files: dict[str, bytes], *, large_over: int = 500_000, variant: str = "form") -> None:
        self.files = files
        self.large_over = large_over
        self.variant = variant
        self.redirect: int | None = None
        self.ranges = True
        self.pages: dict[str, str] = {}
        self.drop_after: dict[str, int] = {}
        self.no_length: set[str] = set()
        self.uuid = "3f1c2a9e-0b7d-4e55-9d1a-5c6e7f8a9b0c"
        self.log: list[DriveRequest] = []
        self.start_server()

    def link(self, file_id: str) -> str:
        return f"{self.url}/uc?export=download&id={file_id}"

    def token(self, file_id: str) -> str:
        return f"tok{len(file_id)}{file_id[::-1][:6]}"

    def requests_for(self, file_id: str) -> list[DriveRequest]:
        return [r for r in self.log if r.file_id == file_id]

    def handle(self, h: BaseHTTPRequestHandler) -> None:
        parts = urlsplit(h.path)
        query = dict(parse_qsl(parts.query))
        endpoint, file_id = parts.path.strip("/"), query.get("id", "")
        if file_id in self.pages:
            return self._page(h, endpoint, file_id, DRIVE_PAGES[self.pages[file_id]])
        if file_id not in self.files or endpoint not in ("uc", "download"):
            return self._page(h, endpoint, file_id, "<html><title>Not Found</title></html>", status=404)
        large = len(self.files[file_id]) > self.large_over
        if endpoint == "uc" and not large and self.redirect:
            self.log.append(DriveRequest(endpoint, file_id, self.redirect, h.headers.get("Range"), 0, False))
            h.send_response(self.redirect)
            h.send_header("Location", f"{self.url}/download?id={file_id}&export=download")
            h.send_header("Content-Length", "0")
            h.end_headers()
            return None
        if large and not self._confirmed(h, endpoint, file_id, query):
            return self._warning(h, endpoint, file_id)
        return self._file(h, endpoint, file_id)

    def _confirmed(self, h: BaseHTTPRequestHandler, endpoint: str, file_id: str, query: dict[str, str]) -> bool:
        if self.variant == "form":
            return endpoint == "download" and query.get("confirm") == "t" and query.get("uuid") == self.uuid
        token = self.token(file_id)
        cookie = f"download_warning_4711_{file_id}={token}"
        cookie_ok = self.variant != "cookie" or cookie in (h.headers["Cookie"] or "")
        return endpoint == "uc" and query.get("confirm") == token and cookie_ok

    def _warning(self, h: BaseHTTPRequestHandler, endpoint: str, file_id: str) -> None:
        token = self.token(file_id)
        if self.variant == "form":
            offer = (
                f'<form id="download-form" action="{self.url}/download" method="get">'
                '<input type="submit" id="uc-download-link" value="Download anyway"/>'
                f'<input type="hidden" name="id" value="{file_id}"><input type="hidden" name="export" value="download">'
                f'<input type="hidden" name="confirm" value="t"><input type="hidden" name="uuid" value="{self.uuid}">'
                "</form>"
            )
        elif self.variant == "link":
            href = f"/uc?export=download&amp;confirm={token}&amp;id={file_id}"
            offer = f'<a id="uc-download-link" href="{href}">Download anyway</a>'
        else:
            offer = ""
        page = (
            "<!DOCTYPE html><html><head><title>Google Drive - Virus scan warning</title>"
            '<meta http-equiv="content-type" content="text/html; charset=utf-8"/></head><body>'
            '<a href="https://accounts.google.com/ServiceLogin">Sign in</a>'
            '<p class="uc-warning-caption">Google Drive can\'t scan this file for viruses.</p>'
            f'<p class="uc-warning-subcaption">{file_id}.zip is too large for Google to scan for viruses. '
            f"Would you still like to download this file?</p>{offer}</body></html>"
        )
        cookie = f"download_warning_4711_{file_id}={token}; Path=/" if self.variant == "cookie" else None
        self._page(h, endpoint, file_id, page, cookie=cookie)

    def _page(
        self,
        h: BaseHTTPRequestHandler,
        endpoint: str,
        file_id: str,
        page: str,
        status: int = 200,
        cookie: str | None = None,
    ) -> None:
        body = page.encode()
        self.log.append(DriveRequest(endpoint, file_id, status, h.headers.get("Range"), len(body), True))
        h.send_response(status)
        h.send_header("Content-Type", "text/html; charset=utf-8")
        h.send_header("Content-Length", str(len(body)))
        if cookie:
            h.send_header("Set-Cookie", cookie)
        h.end_headers()
        h.wfile.write(body)

    def _file(self, h: BaseHTTPRequestHandler, endpoint: str, file_id: str) -> None:
        data = self.files[file_id]
        etag = f'"{hashlib.sha256(data).hexdigest()[:16]}"'
        match = re.fullmatch(r"bytes=(\d+)-", h.headers.get("Range") or "")
        honour = match and self.ranges and h.headers.get("If-Range") in (None, etag)
        start = int(match.group(1)) if honour and match else 0
        status = 206 if honour else 200
        body = data[start:]
        h.send_response(status)
        h.send_header("Content-Type", "application/zip")
        h.send_header("Content-Disposition", f'attachment; filename="{file_id}.zip"')
        h.send_header("ETag", etag)
        if file_id in self.no_length:
            h.close_connection = True
        else:
            h.send_header("Content-Length", str(len(body)))
        if status == 206:
            h.send_header("Content-Range", f"bytes {start}-{len(data) - 1}/{len(data)}")
        entry = DriveRequest(endpoint, file_id, status, h.headers.get("Range"), 0, False)
        self.log.append(entry)
        h.end_headers()
        limit = self.drop_after.pop(file_id, None)
        send_body(h, body, entry, limit)
