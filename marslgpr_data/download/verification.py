"""Whether the listed files are on disk and intact: ``check_on_disk``, the record of files
verified before, and ``verify``, which re-checks every file and fetches nothing.

A file with a listed sha256 is verified exactly. A zip whose sha256 is not published is
checked by its size (the published one, to its rounding) and every member's CRC-32 only; the
record keeps the sha256 of what was received, which ``manifest pin`` writes into a manifest.
"""

from __future__ import annotations

import json
import threading
from collections.abc import Callable
from enum import StrEnum
from pathlib import Path

from ..atomic import write_atomically
from ..catalogue.verified import EXACT as SHA256
from ..catalogue.verified import SIZE_AND_CRC, record_path
from ..checksums import sha256
from ..errors import DataError, ParameterError
from .archives import check_zip
from .fetch import part_path, size_wanted
from .outcomes import FileOutcome, FileStatus, Summary
from .planning import FileTask, plan


class DiskState(StrEnum):
    """What ``check_on_disk`` finds of a listed file."""

    OK = "ok"
    """Present and intact: the listed size and sha256 (or, unpinned, the published size and every member's CRC)."""
    MISSING = "missing"
    PARTIAL = "partial"
    """Not there, but a ``.part`` of an interrupted download is."""
    CORRUPT = "corrupt"
    UNVERIFIED = "unverified"
    """Of the listed size, not hashed (a dry run)."""


class VerifiedRecord:
    """Files verified before, with the sha256 of what was received and how it was checked:
    (size, mtime) still equal means no need to check them again."""

    def __init__(self, dest: Path) -> None:
        self.path = record_path(dest)
        self._lock = threading.Lock()
        try:
            data = json.loads(self.path.read_text())
        except (OSError, UnicodeDecodeError, json.JSONDecodeError):
            data = {}
        self._data: dict[str, dict] = data if isinstance(data, dict) else {}

    def seen(self, task: FileTask) -> dict | None:
        """What was recorded of the file, if the file on disk is still the one recorded."""
        try:
            stat = task.target.stat()
        except OSError:
            return None
        seen = self._data.get(task.entry.path)
        if not isinstance(seen, dict) or (seen.get("size"), seen.get("mtime_ns")) != (stat.st_size, stat.st_mtime_ns):
            return None
        return seen

    def is_verified(self, task: FileTask) -> bool:
        seen = self.seen(task)
        if seen is None or not task.entry.size_fits(seen["size"]):
            return False
        if task.entry.sha256 is not None:
            return seen.get("sha256") == task.entry.sha256
        return task.entry.crc_checked and seen.get("checked") == SIZE_AND_CRC

    def digest(self, task: FileTask) -> str | None:
        """The recorded sha256 of the file on disk, if it is still the one recorded."""
        seen = self.seen(task)
        return seen.get("sha256") if seen else None

    def add(self, task: FileTask, digest: str) -> None:
        """Record the file on disk, of sha256 ``digest``, as checked (exactly if the manifest lists a sha256)."""
        stat = task.target.stat()
        checked = SHA256 if task.entry.sha256 is not None else SIZE_AND_CRC
        with self._lock:
            self._data[task.entry.path] = {
                "size": stat.st_size,
                "mtime_ns": stat.st_mtime_ns,
                "sha256": digest,
                "checked": checked,
            }
            self._write()

    def forget(self, task: FileTask) -> None:
        with self._lock:
            if self._data.pop(task.entry.path, None) is not None:
                self._write()

    def _write(self) -> None:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        write_atomically(self.path, json.dumps(self._data, indent=1).encode())


def check_on_disk(
    task: FileTask,
    record: VerifiedRecord | None,
    verify: bool = True,
    on_bytes: Callable[[int], None] | None = None,
) -> DiskState:
    """OK (present and verified), MISSING, PARTIAL or CORRUPT. ``record`` spares checking a file
    verified before and remembers new verdicts; without it every file is checked and nothing is
    written. With ``verify=False`` (a dry run) nothing is read either, and a file of the right
    size is UNVERIFIED. ``on_bytes`` is told the bytes read."""
    if record is not None and record.is_verified(task):
        return DiskState.OK
    if not task.target.is_file():
        return DiskState.PARTIAL if part_path(task.target).is_file() else DiskState.MISSING
    if not task.entry.size_fits(task.target.stat().st_size):
        return DiskState.CORRUPT
    if not verify:
        return DiskState.UNVERIFIED
    if task.entry.sha256 is None:
        return _check_crcs(task, record, on_bytes)
    digest = sha256(task.target, on_bytes=on_bytes)
    if digest == task.entry.sha256:
        if record is not None:
            record.add(task, digest)
        return DiskState.OK
    return DiskState.CORRUPT


def _check_crcs(task: FileTask, record: VerifiedRecord | None, on_bytes: Callable[[int], None] | None) -> DiskState:
    """An unpinned zip of the right size: OK if every member's CRC-32 holds (recorded with the sha256 of it)."""
    try:
        check_zip(task.target)
    except DataError:
        return DiskState.CORRUPT
    finally:
        if on_bytes is not None:
            on_bytes(task.target.stat().st_size)
    if record is not None:
        record.add(task, sha256(task.target))
    return DiskState.OK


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
    """Re-check every listed file on disk (size and sha256; an unpinned zip: size and CRCs),
    fetching and writing nothing.

    ``on_start`` is told the bytes there are to read, ``on_bytes`` the bytes read as they are.
    """
    dest = Path(dest)
    if not dest.is_dir():
        raise ParameterError("dest", f"must be a directory to verify, not {str(dest)!r} (no such directory)")
    the_plan = plan(dataset, dest, need_urls=False, **select)  # type: ignore[arg-type]
    summary = Summary(list(the_plan.unpublished))
    if on_start is not None:
        sizes = [_size_on_disk(t.target) for t in the_plan.tasks]
        on_start(sum(n or 0 for t, n in zip(the_plan.tasks, sizes, strict=True) if t.entry.size_fits(n)))
    verdicts = {
        DiskState.MISSING: (FileStatus.MISSING, "not on disk"),
        DiskState.PARTIAL: (FileStatus.MISSING, "not on disk (a download was interrupted)"),
        DiskState.CORRUPT: (FileStatus.CORRUPT, "size or sha256 differs from the manifest"),
        DiskState.OK: (FileStatus.OK, ""),
    }
    for task in the_plan.tasks:
        status, why = verdicts[check_on_disk(task, None, on_bytes=on_bytes)]
        crc_only = task.entry.sha256 is None
        if crc_only and status is FileStatus.CORRUPT:
            why = f"its size is not {size_wanted(task.entry)} or a zip member fails its CRC-32"
        size = _size_on_disk(task.target) or task.entry.size_about
        summary.outcomes.append(FileOutcome(task.entry.path, status, why, size, crc_only=crc_only))
    return summary
