"""``manifest pin``: a manifest with the exact size and sha256 of what was downloaded, so that
later downloads of files whose sha256 is not published are verified exactly.

The sizes and digests come from the destination's record (``verification.VerifiedRecord``),
kept for every file the downloader checked; a file changed on disk since is not pinned.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path

from ..catalogue.manifest import Manifest, SequenceEntry, write_manifest
from ..errors import DataError, OutputError, ParameterError
from ..resources import manifests_dir
from .planning import FileTask, named_manifest
from .verification import VerifiedRecord


@dataclass
class Pinned:
    manifest: Manifest
    pinned: list[str]
    """The files given their exact size and sha256 here."""
    left: list[tuple[str, str]]
    """(file, why) of the files still without a sha256."""


def pin(dataset: str | Path, dest: str | Path, out: str | Path) -> Pinned:
    """Write to ``out`` the manifest of ``dataset`` with the size and sha256 recorded in ``dest``
    for each file that lacked them; ``DataError`` if there is none to pin."""
    dest, out = Path(dest), Path(out)
    if not dest.is_dir():
        raise ParameterError("dest", f"must be the directory downloaded into, not {str(dest)!r} (no such directory)")
    manifest = named_manifest(dataset)
    _refuse_to_overwrite(out, manifest)
    record = VerifiedRecord(dest)
    pinned: list[str] = []
    left: list[tuple[str, str]] = []
    sequences = []
    for seq in manifest.sequences:
        files = []
        for entry in seq.files:
            seen = record.seen(FileTask(seq.name, entry, dest / entry.path))
            if entry.sha256 is None and seen is not None and entry.size_fits(seen["size"]) and seen.get("sha256"):
                entry = dataclasses.replace(entry, size=seen["size"], sha256=seen["sha256"])
                pinned.append(entry.path)
            elif entry.sha256 is None:
                left.append((entry.path, _why_not(dest / entry.path)))
            files.append(entry)
        sequences.append(SequenceEntry(seq.name, seq.split, tuple(files), seq.info))
    if not pinned:
        raise DataError(f"{dest}: holds no checked file of {manifest.source} to pin; download them first")
    result = Manifest(manifest.dataset, tuple(sequences), manifest.mirrors, manifest.info, str(out))
    try:
        write_manifest(result, out)
    except OSError as exc:
        raise OutputError(f"{out}: cannot write ({exc.strerror or exc}); pick another file (out, --out)") from None
    return Pinned(result, pinned, left)


def _why_not(target: Path) -> str:
    if not target.exists():
        return "not downloaded"
    return "changed since it was checked (or never checked); run download first"


def _refuse_to_overwrite(out: Path, manifest: Manifest) -> None:
    """A pinned manifest is a new file: never the manifest it was made from, never a shipped one."""
    where = out.resolve()
    if where.is_dir():
        raise ParameterError("out", f"must be a manifest file to write, not the directory {str(out)!r}")
    if where == Path(manifest.source).resolve() or where.parent == manifests_dir().resolve():
        raise ParameterError("out", f"must be a new file, not {str(out)!r}: the shipped or the source manifest")
