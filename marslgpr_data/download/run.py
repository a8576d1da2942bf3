"""``download``: fetch a dataset's files from its mirrors into a destination, safely.

Plan (what is wanted, what is there), check space, take the destination's lock, fetch in
parallel with progress, verify, extract archives, and report every file's outcome.
"""

from __future__ import annotations

import json
import queue
import shutil
import threading
import time
from collections.abc import Callable
from contextlib import AbstractContextManager
from dataclasses import dataclass, field
from enum import StrEnum
from pathlib import Path
from urllib.parse import quote

import requests
import urllib3

from .. import __version__, interrupt
from ..atomic import directory_lock, remove_orphans, write_atomically
from ..catalogue.manifest import (
    MAX_MANIFEST_BYTES,
    SPLITS,
    STATE_DIR,
    FileEntry,
    Manifest,
    load_manifest,
    manifest_from_bytes,
)
from ..checksums import Cancelled, sha256
from ..errors import DataError, MarsLGPRError, OutputError, ParameterError, UsageError
from ..resources import manifests_dir
from .archives import Guard, extract_archive
from .fetch import CHUNK, RetryPolicy, Transfers, fetch, part_path

GRACE_S = 1.0
"""After Ctrl-C, how long the files in flight get to stop and close their ``.part``."""


class FileStatus(StrEnum):
    """What became of a file in a download or a verification."""

    DOWNLOADED = "downloaded"
    RESUMED = "resumed"
    SKIPPED = "skipped"
    """Present and verified: not fetched again."""
    FAILED = "failed"
    MISSING = "missing"
    CORRUPT = "corrupt"
    OK = "ok"
    """Verified on disk (``verify``)."""
    UNPUBLISHED = "unpublished"
    """The manifest does not list what it takes to fetch it (a URL, a size, a sha256)."""


FAILURES = frozenset({FileStatus.FAILED, FileStatus.MISSING, FileStatus.CORRUPT, FileStatus.UNPUBLISHED})


class DiskState(StrEnum):
    """What ``check_on_disk`` finds of a listed file."""

    OK = "ok"
    """Present, with the listed size and sha256."""
    MISSING = "missing"
    PARTIAL = "partial"
    """Not there, but a ``.part`` of an interrupted download is."""
    CORRUPT = "corrupt"
    UNVERIFIED = "unverified"
    """Of the listed size, not hashed (a dry run)."""


@dataclass(frozen=True)
class FileTask:
    sequence: str
    entry: FileEntry
    target: Path


@dataclass
class FileOutcome:
    path: str
    status: FileStatus
    message: str = ""
    size: int = 0


@dataclass
class Plan:
    manifest: Manifest
    base_urls: list[str]
    tasks: list[FileTask]
    unpublished: list[FileOutcome]

    @property
    def total_bytes(self) -> int:
        return sum(t.entry.size or 0 for t in self.tasks)


@dataclass
class Summary:
    outcomes: list[FileOutcome] = field(default_factory=list)

    def count(self, *statuses: FileStatus | str) -> int:
        return sum(o.status in statuses for o in self.outcomes)

    @property
    def failed(self) -> list[FileOutcome]:
        return [o for o in self.outcomes if o.status in FAILURES]


def _session() -> requests.Session:
    session = requests.Session()
    session.headers["User-Agent"] = f"marslgpr-data/{__version__}"
    return session


# A mirror "URL" that is no URL: a wrong argument (exit 2), not a network failure (exit 1).
_BAD_URL = (requests.exceptions.MissingSchema, requests.exceptions.InvalidSchema, requests.exceptions.InvalidURL)


def mirror_manifest(url: str) -> Manifest:
    """The manifest a mirror publishes at ``URL/manifest.json``."""
    where = url.rstrip("/") + "/manifest.json"
    try:
        with _session().get(where, timeout=30, stream=True) as response:
            if 400 <= response.status_code < 500:  # the URL names no mirror: a wrong argument
                raise UsageError(
                    f"{where}: HTTP {response.status_code}; a mirror must publish manifest.json at its root"
                )
            if response.status_code != 200:
                raise DataError(f"{where}: HTTP {response.status_code}; the mirror fails now, try again later")
            data = _read_at_most(response, MAX_MANIFEST_BYTES + 1)
    except _BAD_URL as exc:
        raise UsageError(f"{url}: not a mirror URL ({type(exc).__name__}); give http(s)://HOST/PATH") from None
    except (requests.RequestException, urllib3.exceptions.HTTPError) as exc:
        raise DataError(
            f"cannot reach the mirror {where} ({type(exc).__name__}); check the URL and the network"
        ) from None
    manifest = manifest_from_bytes(data, where)
    if not manifest.mirrors:
        manifest = Manifest(manifest.dataset, manifest.sequences, (url.rstrip("/"),), manifest.info, where)
    return manifest


def _read_at_most(response: requests.Response, limit: int) -> bytes:
    """The body, or its first ``limit`` bytes: never more is read, whatever the server sends."""
    data = bytearray()
    while len(data) < limit:
        chunk = response.raw.read(min(CHUNK, limit - len(data)), decode_content=True)
        if not chunk:
            break
        data += chunk
    return bytes(data)


def plan(
    dataset: str | Path | None,
    dest: Path,
    *,
    mirror: str | None = None,
    sequences: list[str] | None = None,
    split: str | None = None,
    need_urls: bool = True,
) -> Plan:
    if dataset is None and mirror is None:
        raise ParameterError("dataset", "must be given (marslgpr, cmu-gpr or a manifest file) unless a mirror is")
    if split is not None and split not in SPLITS:
        raise ParameterError("split", f"must be {' or '.join(SPLITS)}, not {split!r}")
    manifest = _named_manifest(dataset) if dataset is not None else None
    if mirror is not None:
        served = mirror_manifest(mirror)
        if manifest is not None and served.dataset != manifest.dataset:
            raise UsageError(f"the mirror {mirror} serves {served.dataset!r}, not {manifest.dataset!r}")
        manifest = served
    assert manifest is not None
    unknown = [n for n in sequences or [] if n not in {s.name for s in manifest.sequences}]
    if unknown:
        raise ParameterError(
            "sequences",
            f"must be among those {manifest.source} lists ({', '.join(s.name for s in manifest.sequences)}), "
            f"not {', '.join(map(repr, unknown))}",
        )
    chosen = manifest.select(sequences, split)
    if not chosen:
        raise UsageError(f"{manifest.source}: no sequence matches (split {split})")
    tasks, unpublished = [], []
    for seq in chosen:
        if not seq.files:
            unpublished.append(FileOutcome(seq.name, FileStatus.UNPUBLISHED, _not_listed(manifest)))
            continue
        for entry in seq.files:
            if not entry.known:
                why = f"its size or sha256 is not in the {manifest.dataset} manifest, so it cannot be verified"
                unpublished.append(FileOutcome(entry.path, FileStatus.UNPUBLISHED, why))
            else:
                tasks.append(FileTask(seq.name, entry, dest / entry.path))
    if tasks and need_urls and not manifest.mirrors:
        why = f"the {manifest.dataset} manifest lists no mirror URL; give a mirror (--mirror URL)"
        unpublished += [FileOutcome(t.entry.path, FileStatus.UNPUBLISHED, why) for t in tasks]
        tasks = []
    return Plan(manifest, list(manifest.mirrors), tasks, unpublished)


def _not_listed(manifest: Manifest) -> str:
    """Why a sequence whose manifest lists no files cannot be fetched, and what to do instead.

    The shipped manifests list sequences whose files are not recorded (CMU-GPR's are published
    by its authors, MarsLGPR's not at all): the data may exist, only not here (docs/download.md).
    """
    homepage = manifest.info.get("homepage")
    where = f"; the dataset's home page: {homepage}" if isinstance(homepage, str) and homepage else ""
    return (
        f"its files are not listed in the {manifest.dataset} manifest (no mirror URLs, sizes "
        "or sha256), so they cannot be fetched from here; give a mirror that has them (--mirror URL) or a "
        f"manifest file that lists them (--dataset FILE), see docs/download.md{where}"
    )


def _named_manifest(dataset: str | Path) -> Manifest:
    """A shipped dataset's manifest or a manifest file; a name that is neither is a bad argument."""
    path = Path(dataset)
    shipped = manifests_dir() / f"{dataset}.json"
    if not path.exists() and (path.suffix or not shipped.is_file()):
        names = sorted(p.stem for p in manifests_dir().glob("*.json"))
        raise ParameterError(
            "dataset", f"must be a shipped dataset ({', '.join(names)}) or a manifest file, not {str(dataset)!r}"
        )
    return load_manifest(dataset)


class VerifiedRecord:
    """Files verified before: (size, mtime) still equal means no need to hash them again."""

    def __init__(self, dest: Path) -> None:
        self.path = dest / STATE_DIR / "verified.json"
        self._lock = threading.Lock()
        try:
            self._data: dict[str, dict] = json.loads(self.path.read_text())
        except (OSError, json.JSONDecodeError):
            self._data = {}

    def is_verified(self, task: FileTask) -> bool:
        try:
            stat = task.target.stat()
        except OSError:
            return False
        seen = self._data.get(task.entry.path)
        return bool(seen) and seen == {"size": stat.st_size, "mtime_ns": stat.st_mtime_ns, "sha256": task.entry.sha256}

    def add(self, task: FileTask) -> None:
        stat = task.target.stat()
        with self._lock:
            self._data[task.entry.path] = {
                "size": stat.st_size,
                "mtime_ns": stat.st_mtime_ns,
                "sha256": task.entry.sha256,
            }
            self.path.parent.mkdir(parents=True, exist_ok=True)
            write_atomically(self.path, json.dumps(self._data, indent=1).encode())


def check_on_disk(
    task: FileTask,
    record: VerifiedRecord | None,
    verify: bool = True,
    on_bytes: Callable[[int], None] | None = None,
) -> DiskState:
    """OK (present and verified), MISSING, PARTIAL or CORRUPT. ``record`` spares hashing a file
    verified before and remembers new verdicts; without it every file is hashed and nothing is
    written. With ``verify=False`` (a dry run) nothing is hashed either, and a file of the right
    size is UNVERIFIED. ``on_bytes`` is told the bytes hashed."""
    if record is not None and record.is_verified(task):
        return DiskState.OK
    if not task.target.is_file():
        return DiskState.PARTIAL if part_path(task.target).is_file() else DiskState.MISSING
    if task.target.stat().st_size != task.entry.size:
        return DiskState.CORRUPT
    if not verify:
        return DiskState.UNVERIFIED
    if sha256(task.target, on_bytes=on_bytes) == task.entry.sha256:
        if record is not None:
            record.add(task)
        return DiskState.OK
    return DiskState.CORRUPT


def destination_lock(dest: Path) -> AbstractContextManager[None]:
    """One download at a time into ``dest`` (``BusyError`` for a second)."""
    (dest / STATE_DIR).mkdir(parents=True, exist_ok=True)
    return directory_lock(dest, f"{STATE_DIR}/lock", "download")


def remove_orphans_below(dest: Path, manifest: Manifest) -> list[Path]:
    """Remove the unfinished temporary files (``atomic.partial_path``) of runs that died, in
    every directory a download into ``dest`` writes them to: beside each file the manifest
    lists (its ``NAME.part.json``) and in the downloader's state. Those of a live process stay."""
    state = dest / STATE_DIR
    folders = {dest, state}
    for entry in (f for seq in manifest.sequences for f in seq.files):
        folders.add((dest / entry.path).parent)
        if entry.kind == "archive":
            folders.add(_marker_path(dest, entry).parent)
    return [path for folder in sorted(folders) for path in remove_orphans(folder)]


def _marker_path(dest: Path, entry: FileEntry) -> Path:
    """Where an archive's unpacking is recorded."""
    return dest / STATE_DIR / "extracted" / (entry.path + ".done")


def _needed_bytes(tasks: list[FileTask]) -> int:
    needed = 0
    for task in tasks:
        part = part_path(task.target)
        have = part.stat().st_size if part.is_file() else 0
        size = task.entry.size or 0
        needed += max(0, size - have) * (2 if task.entry.kind == "archive" else 1)  # archives unpack too
    return needed


def _read_marker(path: Path) -> dict:
    try:
        marker = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError):
        return {}
    return marker if isinstance(marker, dict) else {}


def _write_marker(path: Path, sha: str | None, files: set[str], complete: bool) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    write_atomically(path, json.dumps({"sha256": sha, "complete": complete, "files": sorted(files)}).encode())


def _extract(task: FileTask, dest: Path, listed: frozenset[Path], stop: threading.Event | None = None) -> None:
    """Unpack a verified archive once per version of it.

    Its marker keeps the version and every file the archive unpacked, written before the first
    is moved into place: a later version (or a run after a crash mid-way) may replace those
    files, never one the manifest lists or one the archive did not bring.
    """
    marker = _marker_path(dest, task.entry)
    previous = _read_marker(marker)
    if previous.get("complete") and previous.get("sha256") == task.entry.sha256:
        return
    owned = {str(p) for p in previous.get("files", []) if isinstance(p, str)}

    def relative(paths: list[Path]) -> set[str]:
        return {p.relative_to(dest).as_posix() for p in paths}

    guard = Guard(
        protected=listed,
        owned=frozenset(dest / p for p in owned),
        before_move=lambda paths: _write_marker(marker, task.entry.sha256, owned | relative(paths), False),
        stop=stop,
    )
    extracted = extract_archive(task.target, task.target.parent, guard)
    _write_marker(marker, task.entry.sha256, owned | relative(extracted), True)


OnStart = Callable[[Plan, int], None]
OnBytes = Callable[[FileTask, int], None]
OnOutcome = Callable[[FileTask | None, FileOutcome], None]


def download(
    dataset: str | Path | None,
    dest: str | Path,
    *,
    mirror: str | None = None,
    sequences: list[str] | None = None,
    split: str | None = None,
    jobs: int = 4,
    policy: RetryPolicy | None = None,
    on_start: OnStart | None = None,
    on_bytes: OnBytes | None = None,
    on_outcome: OnOutcome | None = None,
) -> Summary:
    """Fetch what is missing; return every file's outcome (failures are in it, not raised)."""
    dest = Path(dest)
    if jobs < 1:
        raise ParameterError("jobs", f"must be at least 1, not {jobs}")
    if dest.exists() and not dest.is_dir():
        raise ParameterError("dest", f"must be a directory, not the file {str(dest)!r}")
    the_plan = plan(dataset, dest, mirror=mirror, sequences=sequences, split=split)
    policy = policy or RetryPolicy()
    summary = Summary()

    def report(task: FileTask | None, outcome: FileOutcome) -> None:
        summary.outcomes.append(outcome)
        if on_outcome is not None:
            on_outcome(task, outcome)

    for outcome in the_plan.unpublished:
        report(None, outcome)
    if not the_plan.tasks:
        return summary
    try:
        dest.mkdir(parents=True, exist_ok=True)
        with destination_lock(dest):
            _fetch_all(the_plan, dest, jobs, policy, report, on_start, on_bytes)
    except OSError as exc:
        raise OutputError(
            f"{exc.filename or dest}: cannot write ({exc.strerror or exc}); pick a writable --dest"
        ) from None
    return summary


def _fetch_all(
    the_plan: Plan,
    dest: Path,
    jobs: int,
    policy: RetryPolicy,
    report: OnOutcome,
    on_start: OnStart | None,
    on_bytes: OnBytes | None,
) -> None:
    """Under the destination's lock: sweep what dead runs left, skip what is verified, check
    space, fetch the rest."""
    remove_orphans_below(dest, the_plan.manifest)
    record = VerifiedRecord(dest)
    listed = frozenset(dest / f.path for s in the_plan.manifest.sequences for f in s.files)
    todo = []
    for task in the_plan.tasks:
        state = check_on_disk(task, record)
        if state is DiskState.OK:
            try:
                if task.entry.kind == "archive":  # unpacked once per version, even if fetched before
                    _extract(task, dest, listed)
            except (MarsLGPRError, OSError) as exc:
                report(task, FileOutcome(task.entry.path, FileStatus.FAILED, str(exc)))
            else:
                skipped = FileOutcome(task.entry.path, FileStatus.SKIPPED, "present and verified", task.entry.size or 0)
                report(task, skipped)
        else:
            if state is DiskState.CORRUPT:
                task.target.unlink()
            todo.append(task)
    needed = _needed_bytes(todo)
    free = shutil.disk_usage(dest).free
    if needed > free:  # the system's shortage, not a wrong argument: exit 1
        raise OutputError(
            f"{dest}: {needed / 1e9:.2f} GB still to fetch but {free / 1e9:.2f} GB free; "
            "free space or pick another destination"
        )
    if on_start is not None:
        on_start(the_plan, needed)
    session = _session()
    urls_of = {t.entry.path: [f"{base}/{quote(t.entry.path)}" for base in the_plan.base_urls] for t in todo}
    transfers = Transfers()

    def fetch_one(task: FileTask) -> FileOutcome:
        progress = (lambda n: on_bytes(task, n)) if on_bytes else (lambda n: None)
        try:
            offset = fetch(session, urls_of[task.entry.path], task.entry, task.target, policy, progress, transfers)
            record.add(task)
            if task.entry.kind == "archive":
                _extract(task, dest, listed, transfers.cancelled)
        except MarsLGPRError as exc:
            return FileOutcome(task.entry.path, FileStatus.FAILED, str(exc))
        except (OSError, requests.RequestException) as exc:
            return FileOutcome(task.entry.path, FileStatus.FAILED, f"{type(exc).__name__}: {exc}")
        size = task.entry.size or 0
        if offset:
            return FileOutcome(task.entry.path, FileStatus.RESUMED, f"from byte {offset} of {size}", size)
        return FileOutcome(task.entry.path, FileStatus.DOWNLOADED, size=size)

    _run_parallel(todo, jobs, fetch_one, report, transfers)


Result = tuple[FileTask, FileOutcome | BaseException]


def _run_parallel(
    tasks: list[FileTask],
    jobs: int,
    work: Callable[[FileTask], FileOutcome],
    report: OnOutcome,
    transfers: Transfers,
) -> None:
    """Run ``work`` on every task in ``jobs`` threads and report each outcome as it comes.

    On Ctrl-C (or any error here) the transfers are cancelled, no new file starts, and the
    threads get ``GRACE_S`` to stop and close their files. They are daemon threads: one stuck
    connecting to a silent server cannot hold the process, and it writes nothing once it wakes.
    """
    pending: queue.SimpleQueue[FileTask] = queue.SimpleQueue()
    for task in tasks:
        pending.put(task)
    results: queue.SimpleQueue[Result] = queue.SimpleQueue()

    def worker() -> None:
        while not transfers.cancelled.is_set():
            try:
                task = pending.get_nowait()
            except queue.Empty:
                return
            try:
                results.put((task, work(task)))
            except Cancelled:
                return
            except BaseException as exc:  # a bug: raised in the main thread, as a pool's future would
                results.put((task, exc))
                return

    threads = [threading.Thread(target=worker, name=f"download-{i}", daemon=True) for i in range(min(jobs, len(tasks)))]
    try:
        for thread in threads:
            thread.start()
        for _ in tasks:
            task, outcome = _next_result(results)
            if isinstance(outcome, BaseException):
                raise outcome
            report(task, outcome)
    except BaseException:
        transfers.cancel()
        deadline = time.monotonic() + GRACE_S
        for thread in threads:
            if thread.ident is not None:  # started
                thread.join(max(0.0, deadline - time.monotonic()))
        raise


def _next_result(results: queue.SimpleQueue[Result]) -> Result:
    while True:
        try:
            return results.get(timeout=0.2)
        except queue.Empty:
            interrupt.checkpoint()  # a Ctrl-C whose KeyboardInterrupt was swallowed somewhere


def _size_on_disk(path: Path) -> int | None:
    try:
        return path.stat().st_size if path.is_file() else None
    except OSError:
        return None


def verify(
    dataset: str | Path | None,
    dest: str | Path,
    *,
    on_start: Callable[[int], None] | None = None,
    on_bytes: Callable[[int], None] | None = None,
    **select: object,
) -> Summary:
    """Re-check every listed file on disk (size and sha256), fetching and writing nothing.

    ``on_start`` is told the bytes there are to hash, ``on_bytes`` the bytes hashed as they are.
    """
    dest = Path(dest)
    if not dest.is_dir():
        raise ParameterError("dest", f"must be a directory to verify, not {str(dest)!r} (no such directory)")
    the_plan = plan(dataset, dest, need_urls=False, **select)  # type: ignore[arg-type]
    summary = Summary(list(the_plan.unpublished))
    if on_start is not None:
        on_start(sum(t.entry.size or 0 for t in the_plan.tasks if _size_on_disk(t.target) == t.entry.size))
    verdicts = {
        DiskState.MISSING: (FileStatus.MISSING, "not on disk"),
        DiskState.PARTIAL: (FileStatus.MISSING, "not on disk (a download was interrupted)"),
        DiskState.CORRUPT: (FileStatus.CORRUPT, "size or sha256 differs from the manifest"),
        DiskState.OK: (FileStatus.OK, ""),
    }
    for task in the_plan.tasks:
        status, why = verdicts[check_on_disk(task, None, on_bytes=on_bytes)]
        summary.outcomes.append(FileOutcome(task.entry.path, status, why, task.entry.size or 0))
    return summary
