"""Fetch one file over HTTP(S): resumable, verified, retried, never left half-good.

Bytes stream into ``NAME.part``; its validator (ETag or Last-Modified, and the size) is kept
in ``NAME.part.json``. A later run resumes with a ``Range`` request only if the server answers
206 with the matching ``Content-Range`` and the same validator; otherwise the file restarts
cleanly. A confirmation page on the way (Google Drive's, see ``pages``) is passed; any other
page is reported, and no page is ever written to the ``.part``. The finished file's size and
sha256 are checked before it is renamed into place (as pooch does); one of a file whose
sha256 is not published, its size against the published one. A file that fails the check is
deleted, never kept. The body is received, hashed and written at once, on three threads
(``transfer``).
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import re
import socket
import threading
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

import requests
import urllib3

from .. import __version__
from ..atomic import write_atomically
from ..catalogue.manifest import FileEntry
from ..checksums import Cancelled, sha256_state
from ..errors import DataError, OutputError
from .pages import MAX_PAGE_BYTES, NotTheFileError, is_page, next_url
from .transfer import CHUNK, ConnectionLost, Pipeline, body_reader, receive

MAX_PAGES = 3
"""Confirmation pages passed on the way to one file, at most (Drive shows one)."""
_CONTENT_RANGE = re.compile(r"bytes (\d+)-(\d+)/(\d+|\*)")


class RetryableError(Exception):
    """A connection error, a time-out or a 5xx: worth another try."""


class NotFoundError(Exception):
    """404 (or another 4xx): this mirror does not have the file."""


class Transfers:
    """The responses being read now, so that an interrupt can stop them from the main thread.

    Setting ``cancelled`` alone would wait for the next chunk, which a stalled server may not
    send for the whole read time-out; ``cancel`` also shuts the sockets down, which wakes the
    threads blocked reading them.
    """

    def __init__(self) -> None:
        self.cancelled = threading.Event()
        self._lock = threading.Lock()
        self._open: set[requests.Response] = set()

    def check(self) -> None:
        if self.cancelled.is_set():
            raise Cancelled

    @contextlib.contextmanager
    def track(self, response: requests.Response) -> Iterator[None]:
        with self._lock:
            self._open.add(response)
        try:
            self.check()  # after registering: a cancel either sees this response or is seen here
            yield
        finally:
            with self._lock:
                self._open.discard(response)

    def cancel(self) -> None:
        self.cancelled.set()
        with self._lock:
            for response in self._open:
                _shut_down(response)


def _shut_down(response: requests.Response) -> None:
    """Wake a thread blocked reading ``response``: its next read ends at once."""
    connection = getattr(response.raw, "connection", None)
    sock = getattr(connection, "sock", None)
    if sock is None:
        return
    with contextlib.suppress(OSError):  # already closed
        # The plain socket's shutdown, also for TLS: SSLSocket.shutdown would unwrap under the reader.
        socket.socket.shutdown(sock, socket.SHUT_RDWR)


def new_session() -> requests.Session:
    """An HTTP session whose ``User-Agent`` names this package and its version."""
    session = requests.Session()
    session.headers["User-Agent"] = f"marslgpr-data/{__version__}"
    return session


@dataclass(frozen=True)
class RetryPolicy:
    attempts: int = 4
    backoff_s: float = 0.5
    timeout_s: float = 30.0


def _validator(response: requests.Response) -> dict[str, str | None]:
    return {"etag": response.headers.get("ETag"), "last_modified": response.headers.get("Last-Modified")}


def _same_validator(saved: dict, response: requests.Response) -> bool:
    now = _validator(response)
    if saved.get("etag") and now["etag"]:
        return saved["etag"] == now["etag"]
    if saved.get("last_modified") and now["last_modified"]:
        return saved["last_modified"] == now["last_modified"]
    return False  # no validator to trust: restart


def _check(response: requests.Response, url: str) -> None:
    if response.status_code >= 500:
        raise RetryableError(f"{url}: HTTP {response.status_code}")
    if response.status_code >= 400:
        raise NotFoundError(f"{url}: HTTP {response.status_code}")


def _load_meta(meta: Path, part: Path) -> dict | None:
    """The saved validator of a partial file, or None if there is none to trust."""
    if not (meta.is_file() and part.is_file()):
        return None
    try:
        saved = json.loads(meta.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError):
        return None
    return saved if isinstance(saved, dict) and (saved.get("etag") or saved.get("last_modified")) else None


def _start_over(part: Path, meta: Path) -> None:
    part.unlink(missing_ok=True)
    meta.unlink(missing_ok=True)


def _save_meta(meta: Path, content: dict) -> None:
    write_atomically(meta, json.dumps(content).encode())


def part_path(target: Path) -> Path:
    """Where a file's bytes gather until it is verified."""
    return target.with_name(target.name + ".part")


def meta_path(target: Path) -> Path:
    """Where the validator of a file's ``.part`` is kept."""
    return target.with_name(target.name + ".part.json")


@dataclass(frozen=True)
class Received:
    """A file fetched and in place: the byte it was resumed at (0: fetched from its start), its size and sha256."""

    offset: int
    size: int
    sha256: str


def fetch_once(
    session: requests.Session,
    url: str,
    entry: FileEntry,
    target: Path,
    policy: RetryPolicy,
    on_bytes: Callable[[int], None],
    transfers: Transfers | None = None,
) -> Received:
    """One attempt at ``url``. Raises on failure, ``Cancelled`` once ``transfers`` is cancelled.

    ``on_bytes`` is called with the bytes of this file on disk so far (it may go back to 0
    when a download restarts).
    """
    transfers = transfers or Transfers()
    part, meta = part_path(target), meta_path(target)
    saved = _load_meta(meta, part)  # without a validator a partial file cannot be trusted
    offset = part.stat().st_size if saved is not None else 0
    if saved is None or not 0 < offset < _int_or_zero(entry.size if entry.size is not None else saved.get("size")):
        saved, offset = None, 0
    response = _open(session, url, entry, policy, transfers, saved, offset)
    if saved is not None and _is_no_prefix(response, saved, offset, entry.size):
        response.close()  # a second request asks for no range, so this happens once at most
        _start_over(part, meta)
        saved, offset = None, 0
        response = _open(session, url, entry, policy, transfers, None, 0)
    with response, transfers.track(response):
        _check(response, url)
        resumed = saved is not None and response.status_code == 206
        if not resumed and response.status_code != 200:
            raise RetryableError(f"{url}: unexpected HTTP {response.status_code}")
        expected = _expected_size(response, url, entry, part, meta)
        if resumed:
            digest, written = sha256_state(part, transfers.cancelled)  # the bytes there, to append to
        else:
            digest, written = _begin_fresh(response, url, expected, meta)
        mode = "ab" if resumed else "wb"
        written = _stream(response, url, part, mode, digest, written, entry.size_at_most, on_bytes, transfers)
    on_bytes(written)
    transfers.check()  # a cut connection may end the body early: that is no failure to retry
    _put_in_place(url, entry, target, written, digest, expected)
    return Received(offset if resumed else 0, written, digest.hexdigest())


def _int_or_zero(value: object) -> int:
    return value if isinstance(value, int) and not isinstance(value, bool) else 0


def _expected_size(response: requests.Response, url: str, entry: FileEntry, part: Path, meta: Path) -> int | None:
    """The size the body should complete: the listed one, else the one the server announces.
    An announced size that is not the file's is refused before a byte is read (nothing kept)."""
    announced = _announced_size(response)
    if announced is not None and not entry.size_fits(announced):
        _start_over(part, meta)
        raise DataError(f"{url}: the server announces {announced} bytes, not {size_wanted(entry)}; nothing was kept")
    return entry.size if entry.size is not None else announced


def _announced_size(response: requests.Response) -> int | None:
    """The whole file's size as the answer gives it: a 206's ``Content-Range`` total, a 200's ``Content-Length``."""
    if response.status_code == 206:
        match = _CONTENT_RANGE.fullmatch(response.headers.get("Content-Range", ""))
        return int(match.group(3)) if match and match.group(3) != "*" else None
    length = response.headers.get("Content-Length", "")
    return int(length) if length.isdigit() else None


def _open(
    session: requests.Session,
    url: str,
    entry: FileEntry,
    policy: RetryPolicy,
    transfers: Transfers,
    saved: dict | None,
    offset: int,
) -> requests.Response:
    """The answer that carries the file: redirects followed, confirmation pages passed (each
    request asking for the same range), ``NotTheFileError`` for a page that is not the file."""
    response = _request(session, url, policy, transfers, saved, offset)
    for _ in range(MAX_PAGES):
        if not is_page(response, entry.path):
            return response
        with response, transfers.track(response):
            body = read_at_most(response, MAX_PAGE_BYTES)
        url = next_url(response, body)
        response = _request(session, url, policy, transfers, saved, offset)
    response.close()
    raise NotTheFileError(url, "page", f"{MAX_PAGES} confirmation pages in a row")


def read_at_most(response: requests.Response, limit: int) -> bytes:
    """The body, or its first ``limit`` bytes: never more is read, whatever the server sends."""
    data = bytearray()
    while len(data) < limit:
        chunk = response.raw.read(min(CHUNK, limit - len(data)), decode_content=True)
        if not chunk:
            break
        data += chunk
    return bytes(data)


def _request(
    session: requests.Session,
    url: str,
    policy: RetryPolicy,
    transfers: Transfers,
    saved: dict | None,
    offset: int,
) -> requests.Response:
    """GET ``url``, for the bytes from ``offset`` on if ``saved`` holds the validator of those before."""
    # Identity encoding: ranges and sizes then count the file's own bytes.
    headers = {"Accept-Encoding": "identity"}
    if saved is not None:
        headers["Range"] = f"bytes={offset}-"
        headers["If-Range"] = saved.get("etag") or saved.get("last_modified")
    try:
        return session.get(url, headers=headers, stream=True, timeout=policy.timeout_s)
    except (requests.ConnectionError, requests.Timeout) as exc:
        transfers.check()
        kind = "Timeout" if isinstance(exc, requests.Timeout) else "ConnectionError"
        raise RetryableError(f"{url}: {kind} ({str(exc).rsplit(':', 1)[-1].strip(' )')[:80]})") from None
    except requests.RequestException as exc:  # a malformed URL, a redirect loop: another try won't help
        raise NotFoundError(f"{url}: {type(exc).__name__} ({str(exc)[:80]})") from None


def _is_no_prefix(response: requests.Response, saved: dict, offset: int, size: int | None) -> bool:
    """The answer to a range request says the ``.part`` is no prefix of this file: a 416, or a
    206 whose range, total or validator is not the one asked for (a 200 is a whole file, fine).
    ``size`` is the listed size, if the manifest knows it."""
    if response.status_code == 416:
        return True
    if response.status_code != 206:
        return False
    match = _CONTENT_RANGE.fullmatch(response.headers.get("Content-Range", ""))
    continues = bool(
        match
        and int(match.group(1)) == offset
        and match.group(3) != "*"
        and int(match.group(3)) == saved.get("size")
        and (size is None or saved.get("size") == size)
        and _same_validator(saved, response)
    )
    return not continues


def _begin_fresh(response: requests.Response, url: str, size: int | None, meta: Path) -> tuple[hashlib._Hash, int]:
    """Record the validator (and the whole ``size``) of a body that starts the file; an empty digest to feed it."""
    try:
        _save_meta(meta, {**_validator(response), "size": size, "url": url})
    except OSError as exc:
        raise OutputError(f"{meta}: cannot write ({exc.strerror or exc}); check the destination") from None
    return hashlib.sha256(), 0


def _put_in_place(
    url: str, entry: FileEntry, target: Path, written: int, digest: hashlib._Hash, expected: int | None
) -> None:
    """Rename the ``.part`` to ``target`` if it is ``entry``'s file; delete it if not.

    ``expected`` is the size the file should have (listed, or announced by the server): fewer
    bytes mean the connection closed early, and the ``.part`` is kept to resume."""
    part, meta = part_path(target), meta_path(target)
    if expected is not None and written < expected:
        raise RetryableError(f"{url}: connection closed after {written} of {expected} bytes")
    if entry.pinned and (written != entry.size or digest.hexdigest() != entry.sha256):
        _start_over(part, meta)
        raise DataError(
            f"{url}: got {written} bytes with sha256 {digest.hexdigest()[:12]}..., expected {entry.size} bytes "
            f"with {entry.sha256[:12] if entry.sha256 else '?'}...; the file was not kept (a bad mirror?)"
        )
    if not entry.size_fits(written):
        _start_over(part, meta)
        raise DataError(f"{url}: got {written} bytes, not {size_wanted(entry)}; the file was not kept")
    os.replace(part, target)
    meta.unlink(missing_ok=True)


def size_wanted(entry: FileEntry) -> str:
    """The size a file must have, in words, as a size check compares it."""
    if entry.size is not None or entry.published_size is None:
        return f"the listed {entry.size} bytes"
    return f"the published {entry.published_size.explained()}"


def _stream(
    response: requests.Response,
    url: str,
    part: Path,
    mode: str,
    digest: hashlib._Hash,
    written: int,
    most: int,
    on_bytes: Callable[[int], None],
    transfers: Transfers,
) -> int:
    """Append the body to ``part`` (and to ``digest``); the bytes of the file on disk after.
    Past ``most`` bytes (the most the file may have) the body is left unread."""
    on_bytes(written)
    pipe = Pipeline(digest, written)
    try:
        with part.open(mode) as out, pipe.running(out):
            receive(body_reader(response), pipe, most, on_bytes, transfers.check)
    except Cancelled:
        raise
    except urllib3.exceptions.DecodeError as exc:
        raise RetryableError(f"{url}: the server sent an undecodable body ({type(exc).__name__})") from None
    except ConnectionLost as exc:
        transfers.check()  # the main thread shut the socket down
        raise RetryableError(f"{url}: connection lost after {pipe.written} bytes ({exc})") from None
    except OSError as exc:
        transfers.check()
        raise OutputError(
            f"{part}: cannot write ({exc.strerror or exc}); free space on the destination and run again to resume"
        ) from None
    return pipe.written


def fetch(
    session: requests.Session,
    urls: list[str],
    entry: FileEntry,
    target: Path,
    policy: RetryPolicy,
    on_bytes: Callable[[int], None],
    transfers: Transfers | None = None,
) -> Received:
    """Fetch from the first URL that works: retry connection errors and 5xx with backoff,
    move on after a 404 or a page that is not the file; a checksum mismatch is final (never
    retried forever). Once ``transfers`` is cancelled, stop (``Cancelled``) and try nothing
    more. If every URL failed and one answered a page, that page's ``NotTheFileError`` is
    raised (it says most), else a ``DataError``."""
    transfers = transfers or Transfers()
    target.parent.mkdir(parents=True, exist_ok=True)
    reasons: list[Exception] = []
    for url in urls:
        for attempt in range(policy.attempts):
            transfers.check()
            try:
                return fetch_once(session, url, entry, target, policy, on_bytes, transfers)
            except (NotFoundError, NotTheFileError) as exc:
                reasons.append(exc)
                break
            except RetryableError as exc:
                reasons.append(exc)
                if attempt + 1 < policy.attempts and transfers.cancelled.wait(policy.backoff_s * 2**attempt):
                    raise Cancelled from None
    pages = [r for r in reasons if isinstance(r, NotTheFileError)]
    if pages:
        raise pages[-1]
    raise DataError(f"{entry.path}: every mirror failed ({'; '.join(map(str, reasons[-3:]))})")
