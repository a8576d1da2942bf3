"""``download``: fetch a dataset's files from its mirrors into a destination, safely.

Plan (what is wanted, what is there), check space, take the destination's lock, fetch in
parallel with progress, verify, extract archives, and report every file's outcome.
"""

from __future__ import annotations

import fcntl
import json
import os
import shutil
import threading
import zipfile
from collections.abc import Callable, Iterator
from concurrent.futures import ThreadPoolExecutor, as_completed
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from urllib.parse import quote

import requests

from .. import __version__
from ..checksums import sha256
from ..errors import ConfigError, DataError, MarsLGPRError, OutputError, UsageError
from .archives import extract_zip
from .fetch import RetryPolicy, fetch, part_path
from .manifest import STATE_DIR, FileEntry, Manifest, load_manifest, parse_manifest


@dataclass(frozen=True)
class FileTask:
    sequence: str
    entry: FileEntry
    target: Path


@dataclass
class FileOutcome:
    path: str
    status: str  # downloaded, resumed, skipped, failed, missing, corrupt, ok, unpublished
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

    def count(self, *statuses: str) -> int:
        return sum(o.status in statuses for o in self.outcomes)

    @property
    def failed(self) -> list[FileOutcome]:
        return [o for o in self.outcomes if o.status in ("failed", "missing", "corrupt", "unpublished")]


def _session() -> requests.Session:
    session = requests.Session()
    session.headers["User-Agent"] = f"marslgpr-data/{__version__}"
    return session


def mirror_manifest(url: str) -> Manifest:
    """The manifest a mirror publishes at ``URL/manifest.json``."""
    session = _session()
    where = url.rstrip("/") + "/manifest.json"
    try:
        response = session.get(where, timeout=30)
    except requests.RequestException as exc:
        raise UsageError(f"cannot reach the mirror {where} ({type(exc).__name__}); check the URL") from None
    if response.status_code != 200:
        raise UsageError(f"{where}: HTTP {response.status_code}; a mirror must publish manifest.json at its root")
    try:
        raw = response.json()
    except ValueError:
        raise ConfigError(f"{where}: not a JSON manifest") from None
    manifest = parse_manifest(raw, where)
    if not manifest.mirrors:
        manifest = Manifest(manifest.dataset, manifest.sequences, (url.rstrip("/"),), manifest.info, where)
    return manifest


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
        raise UsageError("give --dataset (marslgpr, cmu-gpr or a manifest file) or --mirror URL")
    manifest = load_manifest(dataset) if dataset is not None else None
    if mirror is not None:
        served = mirror_manifest(mirror)
        if manifest is not None and served.dataset != manifest.dataset:
            raise UsageError(f"the mirror {mirror} serves {served.dataset!r}, not {manifest.dataset!r}")
        manifest = served
    assert manifest is not None
    if split is not None and split not in ("train", "test"):
        raise UsageError(f"--split must be train or test, not {split!r}")
    chosen = manifest.select(sequences, split)
    if not chosen:
        raise UsageError(f"{manifest.source}: no sequence matches (split {split})")
    tasks, unpublished = [], []
    for seq in chosen:
        if not seq.files:
            why = f"{manifest.dataset}: no files of {seq.name} are published yet (docs/download.md; or use --mirror)"
            unpublished.append(FileOutcome(seq.name, "unpublished", why))
            continue
        for entry in seq.files:
            if not entry.known:
                unpublished.append(FileOutcome(entry.path, "unpublished", "its size or sha256 is not published yet"))
            else:
                tasks.append(FileTask(seq.name, entry, dest / entry.path))
    if tasks and need_urls and not manifest.mirrors:
        unpublished += [
            FileOutcome(t.entry.path, "unpublished", "no mirror URL is published yet; use --mirror") for t in tasks
        ]
        tasks = []
    return Plan(manifest, list(manifest.mirrors), tasks, unpublished)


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
            tmp = self.path.with_suffix(".tmp")
            tmp.write_text(json.dumps(self._data, indent=1))
            os.replace(tmp, self.path)


def check_on_disk(task: FileTask, record: VerifiedRecord | None, verify: bool = True) -> str:
    """'ok' (present and verified), 'missing', 'partial' or 'corrupt'. ``record`` spares hashing
    a file verified before and remembers new verdicts; without it every file is hashed and
    nothing is written. With ``verify=False`` (a dry run) nothing is hashed either, and a
    file of the right size is 'unverified'."""
    if record is not None and record.is_verified(task):
        return "ok"
    if not task.target.is_file():
        return "partial" if part_path(task.target).is_file() else "missing"
    if task.target.stat().st_size != task.entry.size:
        return "corrupt"
    if not verify:
        return "unverified"
    if sha256(task.target) == task.entry.sha256:
        if record is not None:
            record.add(task)
        return "ok"
    return "corrupt"


@contextmanager
def destination_lock(dest: Path) -> Iterator[None]:
    state = dest / STATE_DIR
    state.mkdir(parents=True, exist_ok=True)
    lock_path = state / "lock"
    with lock_path.open("a+") as handle:
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            handle.seek(0)
            holder = handle.read().strip() or "?"
            raise UsageError(
                f"{dest}: another marslgpr-data download (pid {holder}) is writing here; wait or pick another --dest"
            ) from None
        handle.seek(0)
        handle.truncate()
        handle.write(str(os.getpid()))
        handle.flush()
        try:
            yield
        finally:
            fcntl.flock(handle, fcntl.LOCK_UN)


def _needed_bytes(tasks: list[FileTask]) -> int:
    needed = 0
    for task in tasks:
        part = part_path(task.target)
        have = part.stat().st_size if part.is_file() else 0
        size = task.entry.size or 0
        needed += max(0, size - have) * (2 if task.entry.kind == "archive" else 1)  # archives unpack too
    return needed


def _extract(task: FileTask, dest: Path) -> None:
    """Unpack a verified archive once per version of it (the marker holds its sha256)."""
    done = dest / STATE_DIR / "extracted" / (task.entry.path + ".done")
    if done.is_file() and done.read_text().strip() == task.entry.sha256:
        return
    extract_zip(task.target, task.target.parent)
    done.parent.mkdir(parents=True, exist_ok=True)
    done.write_text(task.entry.sha256 or "")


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
        raise UsageError(f"--jobs must be at least 1, not {jobs}")
    if dest.exists() and not dest.is_dir():
        raise UsageError(f"{dest}: is a file; --dest must be a directory")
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
    """Under the destination's lock: skip what is verified, check space, fetch the rest."""
    record = VerifiedRecord(dest)
    todo = []
    for task in the_plan.tasks:
        state = check_on_disk(task, record)
        if state == "ok":
            try:
                if task.entry.kind == "archive":  # unpacked once per version, even if fetched before
                    _extract(task, dest)
            except (DataError, OSError) as exc:
                report(task, FileOutcome(task.entry.path, "failed", str(exc)))
            else:
                report(task, FileOutcome(task.entry.path, "skipped", "present and verified", task.entry.size or 0))
        else:
            if state == "corrupt":
                task.target.unlink()
            todo.append(task)
    needed = _needed_bytes(todo)
    free = shutil.disk_usage(dest).free
    if needed > free:
        raise UsageError(
            f"{dest}: {needed / 1e9:.2f} GB still to fetch but {free / 1e9:.2f} GB free; "
            "free space or pick another --dest"
        )
    if on_start is not None:
        on_start(the_plan, needed)
    session = _session()
    urls_of = {t.entry.path: [f"{base}/{quote(t.entry.path)}" for base in the_plan.base_urls] for t in todo}

    def fetch_one(task: FileTask) -> FileOutcome:
        progress = (lambda n: on_bytes(task, n)) if on_bytes else (lambda n: None)
        try:
            how = fetch(session, urls_of[task.entry.path], task.entry, task.target, policy, progress)
            record.add(task)
            if task.entry.kind == "archive":
                _extract(task, dest)
        except MarsLGPRError as exc:
            return FileOutcome(task.entry.path, "failed", str(exc))
        except (OSError, requests.RequestException, zipfile.BadZipFile, RuntimeError, NotImplementedError) as exc:
            return FileOutcome(task.entry.path, "failed", f"{type(exc).__name__}: {exc}")
        return FileOutcome(task.entry.path, "resumed" if how == "resumed" else "downloaded", size=task.entry.size or 0)

    with ThreadPoolExecutor(max_workers=jobs) as pool:
        futures = {pool.submit(fetch_one, task): task for task in todo}
        for future in as_completed(futures):
            report(futures[future], future.result())


def verify(dataset: str | Path | None, dest: str | Path, **select: object) -> Summary:
    """Re-check every listed file on disk (size and sha256), fetching and writing nothing."""
    dest = Path(dest)
    the_plan = plan(dataset, dest, need_urls=False, **select)  # type: ignore[arg-type]
    summary = Summary(list(the_plan.unpublished))
    why = {
        "missing": "not on disk",
        "partial": "not on disk (a download was interrupted)",
        "corrupt": "size or sha256 differs from the manifest",
        "ok": "",
    }
    for task in the_plan.tasks:
        state = check_on_disk(task, None)
        status = "missing" if state == "partial" else state
        summary.outcomes.append(FileOutcome(task.entry.path, status, why[state], task.entry.size or 0))
    return summary
