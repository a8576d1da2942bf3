"""The record ``download`` keeps of the files it verified, read by whoever needs a file's sha256
without hashing it again (``convert`` records it as the source's sha256, free).

``<dest>/.marslgpr-download/verified.json`` maps each file's manifest path to its size, modification
time, sha256 and how it was checked: ``sha256`` (against the manifest's) or ``size+crc`` (a zip
whose sha256 is not published). A size or time that differs from the record means the file
changed since, and the record says nothing of it.
"""

from __future__ import annotations

import json
from pathlib import Path

from .manifest import STATE_DIR

VERIFIED_RECORD = "verified.json"
EXACT = "sha256"
"""How a file was checked: against the sha256 its manifest lists."""
SIZE_AND_CRC = "size+crc"
"""How a file was checked: by its size and its zip members' CRCs only."""


def record_path(dest: Path) -> Path:
    return dest / STATE_DIR / VERIFIED_RECORD


def downloaded_sha256(path: Path) -> str | None:
    """The sha256 ``download`` verified against a manifest for the file at ``path``, if the
    file came through it (a record in a directory above) and is still the file it verified."""
    resolved = Path(path).resolve()
    for dest in resolved.parents:
        record = record_path(dest)
        if not record.is_file():
            continue
        try:
            entry = json.loads(record.read_text()).get(resolved.relative_to(dest).as_posix())
            stat = resolved.stat()
        except (OSError, UnicodeDecodeError, json.JSONDecodeError, AttributeError):
            return None
        if not isinstance(entry, dict) or entry.get("checked") != EXACT:
            return None
        if (entry.get("size"), entry.get("mtime_ns")) != (stat.st_size, stat.st_mtime_ns):
            return None
        digest = entry.get("sha256")
        return digest if isinstance(digest, str) else None
    return None
