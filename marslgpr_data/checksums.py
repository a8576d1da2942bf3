"""File checksums: the one sha256 helper of the toolkit (synthetic manifests, sources, outputs)."""

from __future__ import annotations

import hashlib
from pathlib import Path

_BLOCK = 1 << 22


def sha256_state(path: Path) -> tuple[hashlib._Hash, int]:
    """A sha256 hasher fed with the whole file, and the file's size (to go on hashing appended bytes)."""
    digest = hashlib.sha256()
    size = 0
    with Path(path).open("rb") as f:
        while chunk := f.read(_BLOCK):  # 4 MiB blocks: hashlib releases the GIL on large blocks
            digest.update(chunk)
            size += len(chunk)
    return digest, size


def sha256(path: Path) -> str:
    """Hex sha256 of a file."""
    return sha256_state(path)[0].hexdigest()
