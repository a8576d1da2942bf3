"""File checksums: the one sha256 helper of the toolkit (synthetic manifests, sources, outputs)."""

from __future__ import annotations

import hashlib
from pathlib import Path

_BLOCK = 1 << 22


def sha256(path: Path) -> str:
    """Hex sha256 of a file, read in 4 MiB blocks (hashlib releases the GIL on large blocks)."""
    digest = hashlib.sha256()
    with Path(path).open("rb") as f:
        while chunk := f.read(_BLOCK):
            digest.update(chunk)
    return digest.hexdigest()
