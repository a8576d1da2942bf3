"""File checksums: the one sha256 helper of the toolkit (synthetic manifests, sources, outputs)."""

from __future__ import annotations

import hashlib
import threading
from collections.abc import Callable
from pathlib import Path

_BLOCK = 1 << 22


class Cancelled(Exception):
    """Work stopped because it was asked to (a ``stop`` event set, a run interrupted), not because it failed.

    The one such exception of the toolkit: hashing raises it here, and the downloader (fetching,
    unpacking) raises the same class.
    """


def sha256_state(
    path: Path, stop: threading.Event | None = None, on_bytes: Callable[[int], None] | None = None
) -> tuple[hashlib._Hash, int]:
    """A sha256 hasher fed with the whole file, and the file's size (to go on hashing appended bytes).

    ``stop``, when set from another thread, ends the hashing within one block (``Cancelled``);
    ``on_bytes`` is told the size of each block hashed (for a progress bar).
    """
    digest = hashlib.sha256()
    size = 0
    with Path(path).open("rb") as f:
        while chunk := f.read(_BLOCK):  # 4 MiB blocks: hashlib releases the GIL on large blocks
            if stop is not None and stop.is_set():
                raise Cancelled(str(path))
            digest.update(chunk)
            size += len(chunk)
            if on_bytes is not None:
                on_bytes(len(chunk))
    return digest, size


def sha256(path: Path, stop: threading.Event | None = None, on_bytes: Callable[[int], None] | None = None) -> str:
    """Hex sha256 of a file."""
    return sha256_state(path, stop, on_bytes)[0].hexdigest()
