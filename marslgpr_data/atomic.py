"""Outputs that are complete or absent: write under a temporary name, then rename into place.

Every unfinished output of the toolkit is named ``.NAME.PID.partial`` beside its target, so a
later run can tell an orphan (its process is gone: a ``kill -9``, a power cut) from one that is
still being written, and remove it. A directory lock keeps two runs out of one destination.
"""

from __future__ import annotations

import contextlib
import os
import re
from collections.abc import Iterator
from pathlib import Path

from .errors import BusyError, OutputError, UsageError

_PARTIAL = re.compile(r"^\.(?P<name>.+)\.(?P<pid>\d+)\.partial$")


def partial_path(target: Path, pid: int | None = None) -> Path:
    """Where ``target`` is written before it is complete."""
    return target.with_name(f".{target.name}.{os.getpid() if pid is None else pid}.partial")


def pid_alive(pid: int) -> bool:
    if os.name == "nt":  # os.kill(pid, 0) would terminate the process there
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # somebody else's process
        return True
    return True


def partials(directory: Path) -> list[tuple[Path, int]]:
    """Unfinished outputs in ``directory`` with the pid that wrote each."""
    found = []
    with contextlib.suppress(OSError):
        for entry in directory.iterdir():
            match = _PARTIAL.match(entry.name)
            if match:
                found.append((entry, int(match["pid"])))
    return found


def remove_orphans(directory: Path) -> list[Path]:
    """Remove the unfinished outputs whose process is gone; return what was removed."""
    removed = []
    for path, pid in partials(directory):
        if not pid_alive(pid):
            path.unlink(missing_ok=True)
            removed.append(path)
    return removed


def fsync_directory(directory: Path) -> None:
    """Make a rename in ``directory`` durable (a no-op where directories cannot be opened)."""
    try:
        fd = os.open(directory, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def write_file(path: Path, data: bytes | memoryview) -> None:
    """Write ``data`` to ``path`` and flush it to disk; raise ``OSError`` (never half-succeed)."""
    with path.open("wb") as f:
        f.write(data)
        f.flush()
        os.fsync(f.fileno())


def write_atomically(target: Path, data: bytes | memoryview) -> None:
    """``target`` holds ``data`` afterwards, or is as it was: an ``OSError`` leaves no partial file."""
    tmp = partial_path(target)
    try:
        write_file(tmp, data)
        os.replace(tmp, target)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    fsync_directory(target.parent)


def write_text(path: Path, text: str) -> Path:
    """``write_atomically`` for a text output (its directory made): whole or absent, an
    ``OutputError`` naming it where it cannot be written; its path."""
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        write_atomically(path, text.encode())
    except OSError as exc:
        raise OutputError(f"{path}: cannot write ({exc.strerror or exc})") from None
    return path


@contextlib.contextmanager
def directory_lock(directory: Path, name: str, what: str) -> Iterator[None]:
    """Hold ``directory/name`` locked while the block runs; ``BusyError`` if another process holds it.

    ``what`` names the command in the message (``convert``, ``download``). The lock is an
    ``flock``: the kernel releases it when the holder dies, however it dies.
    """
    try:
        import fcntl  # POSIX; imported here so that readers of the files never need it
    except ImportError:
        raise UsageError(f"{directory}: writing a destination needs a POSIX system (Linux or macOS)") from None

    lock_path = directory / name
    with lock_path.open("a+") as handle:
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            handle.seek(0)
            holder = handle.read().strip() or "?"
            raise BusyError(
                f"{directory}: another marslgpr-data {what} (pid {holder}) is writing here; "
                "wait for it to finish or pick another destination"
            ) from None
        handle.seek(0)
        handle.truncate()
        handle.write(str(os.getpid()))
        handle.flush()
        try:
            yield
        finally:
            fcntl.flock(handle, fcntl.LOCK_UN)
