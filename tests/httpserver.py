"""A real HTTP file server on 127.0.0.1 with fault injection, for the download tests."""

from __future__ import annotations

import email.utils
import re
import threading
import time
from dataclasses import dataclass, field
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path
from typing import Self
from urllib.parse import unquote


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
                    break
                entry.sent += len(piece)
                h.wfile.write(piece)
                if f.chunk_delay_s:
                    time.sleep(f.chunk_delay_s)
        except (BrokenPipeError, ConnectionResetError, OSError):
            pass

    def _reply(self, h: BaseHTTPRequestHandler, rel: str, status: int, body: bytes) -> None:
        self.log.append(Request(rel, status, h.headers.get("Range"), len(body)))
        h.send_response(status)
        h.send_header("Content-Length", str(len(body)))
        h.end_headers()
        h.wfile.write(body)
