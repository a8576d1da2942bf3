"""Whether the listed files are on disk and intact: ``check_on_disk``, the record of files
verified before, and ``verify``, which re-checks every file and fetches nothing."""

from __future__ import annotations

import json
import threading
from collections.abc import Callable
from enum import StrEnum
from pathlib import Path

from ..atomic import write_atomically
from ..catalogue.manifest import STATE_DIR
from ..checksums import sha256
from ..errors import ParameterError
from .fetch import part_path
from .outcomes import FileOutcome, FileStatus, Summary
from .planning import FileTask, plan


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
