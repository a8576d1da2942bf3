"""``download``: run a plan's transfers into a destination, safely.

Take the destination's lock, sweep what dead runs left, skip what is verified, check space,
fetch the rest in parallel with progress, extract archives once per version, and report
every file's outcome in a ``Summary``.
"""

from __future__ import annotations

import json
import queue
import threading
import time
from collections.abc import Callable
from contextlib import AbstractContextManager
from pathlib import Path

import requests

from .. import interrupt
from ..atomic import directory_lock, remove_orphans, write_atomically
from ..catalogue.manifest import STATE_DIR, FileEntry, Manifest
from ..checksums import Cancelled
from ..errors import DataError, MarsLGPRError, OutputError, ParameterError
from .archives import Guard, UnreadableArchive, extract_archive
from .fetch import RetryPolicy, Transfers, fetch, new_session
from .outcomes import FileOutcome, FileStatus, Summary
from .pages import NotTheFileError
from .planning import FileTask, Plan, check_space, plan, urls_of
from .verification import DiskState, VerifiedRecord, check_on_disk

GRACE_S = 1.0
"""After Ctrl-C, how long the files in flight get to stop and close their ``.part``."""
CRC_ONLY = "checked by size and CRC only (no sha256 is published)"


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


def _read_marker(path: Path) -> dict:
    try:
        marker = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError):
        return {}
    return marker if isinstance(marker, dict) else {}


def _write_marker(path: Path, sha: str | None, files: set[str], complete: bool) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    write_atomically(path, json.dumps({"sha256": sha, "complete": complete, "files": sorted(files)}).encode())


def _extract(
    task: FileTask, dest: Path, listed: frozenset[Path], version: str | None, stop: threading.Event | None = None
) -> None:
    """Unpack a verified archive once per ``version`` of it (its sha256).

    Its marker keeps the version and every file the archive unpacked, written before the first
    is moved into place: a later version (or a run after a crash mid-way) may replace those
    files, never one the manifest lists or one the archive did not bring.
    """
    marker = _marker_path(dest, task.entry)
    previous = _read_marker(marker)
    if version is not None and previous.get("complete") and previous.get("sha256") == version:
        return
    owned = {str(p) for p in previous.get("files", []) if isinstance(p, str)}

    def relative(paths: list[Path]) -> set[str]:
        return {p.relative_to(dest).as_posix() for p in paths}

    guard = Guard(
        protected=listed,
        owned=frozenset(dest / p for p in owned),
        before_move=lambda paths: _write_marker(marker, version, owned | relative(paths), False),
        stop=stop,
    )
    extracted = extract_archive(task.target, task.target.parent, guard)
    _write_marker(marker, version, owned | relative(extracted), True)


def _unpack(
    task: FileTask,
    dest: Path,
    listed: frozenset[Path],
    record: VerifiedRecord,
    version: str | None,
    stop: threading.Event | None = None,
) -> None:
    """Unpack an archive in place (a no-op for another file). An unpinned archive whose bytes
    are bad (a member failing its CRC) is deleted, since no sha256 vouches for it: the next
    run fetches it again. A pinned one is kept: it is the published archive."""
    if task.entry.kind != "archive":
        return
    try:
        _extract(task, dest, listed, version, stop)
    except UnreadableArchive as exc:
        if task.entry.sha256 is not None:
            raise DataError(f"{exc}; it has the listed sha256, so the published archive is broken: report it") from None
        record.forget(task)
        task.target.unlink(missing_ok=True)
        raise DataError(f"{exc}; the archive was deleted: run download again to fetch it afresh") from None


def _page_advice(task: FileTask, exc: NotTheFileError) -> str:
    """What to do about a page that is not the file: one line naming the sequence, the file and the way out."""
    by_hand = (
        f"open {task.entry.page or task.entry.url or exc.url} in a browser, save the file as {task.target} "
        "and run download again, which then verifies it"
    )
    todo = {
        "quota": f"wait a day and run download again, or {by_hand}",
        "permission": f"{by_hand} (signed in to an account the file is shared with)",
    }.get(exc.kind, by_hand)
    return f"sequence {task.sequence}: {exc}; nothing of it was kept; {todo}"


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
            f"{exc.filename or dest}: cannot write ({exc.strerror or exc}); pick a writable destination (dest, --dest)"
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
            crc_only = task.entry.sha256 is None
            try:  # unpacked once per version, even if fetched before
                _unpack(task, dest, listed, record, task.entry.sha256 or record.digest(task))
            except (MarsLGPRError, OSError) as exc:
                report(task, FileOutcome(task.entry.path, FileStatus.FAILED, str(exc)))
            else:
                why = f"present; {CRC_ONLY}" if crc_only else "present and verified"
                size = task.target.stat().st_size
                report(task, FileOutcome(task.entry.path, FileStatus.SKIPPED, why, size, crc_only))
        else:
            if state is DiskState.CORRUPT:
                task.target.unlink()
            todo.append(task)
    needed = check_space(dest, todo)
    if on_start is not None:
        on_start(the_plan, needed)
    session = new_session()
    transfers = Transfers()

    def fetch_one(task: FileTask) -> FileOutcome:
        progress = (lambda n: on_bytes(task, n)) if on_bytes else (lambda n: None)
        urls = urls_of(task, the_plan.base_urls)
        try:
            got = fetch(session, urls, task.entry, task.target, policy, progress, transfers)
            _unpack(task, dest, listed, record, got.sha256, transfers.cancelled)
            record.add(task, got.sha256)
        except NotTheFileError as exc:
            return FileOutcome(task.entry.path, FileStatus.FAILED, _page_advice(task, exc))
        except MarsLGPRError as exc:
            return FileOutcome(task.entry.path, FileStatus.FAILED, str(exc))
        except (OSError, requests.RequestException) as exc:
            return FileOutcome(task.entry.path, FileStatus.FAILED, f"{type(exc).__name__}: {exc}")
        crc_only = task.entry.sha256 is None
        notes = [f"from byte {got.offset} of {got.size}"] if got.offset else []
        notes += [CRC_ONLY] if crc_only else []
        status = FileStatus.RESUMED if got.offset else FileStatus.DOWNLOADED
        return FileOutcome(task.entry.path, status, "; ".join(notes), got.size, crc_only)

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
