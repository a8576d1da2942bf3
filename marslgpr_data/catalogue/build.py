"""``manifest build``: describe a directory of files as a manifest, for whoever hosts a mirror."""

from __future__ import annotations

import os
import warnings
from collections.abc import Callable
from pathlib import Path

from ..errors import DataError, UsageError
from .manifest import MANIFEST_NAME, FileEntry, Manifest, SequenceEntry, load_manifest, manifest_to_json, parse_manifest

SKIP = {MANIFEST_NAME}


def build_manifest(
    directory: Path,
    base_url: str | None,
    dataset: str | None = None,
    on_warning: Callable[[str], None] | None = None,
    on_bytes: Callable[[int], None] | None = None,
) -> Manifest:
    """A manifest of every file below ``directory``: one sequence per top-level directory
    (or per loose file). The splits, the descriptive fields (``generator``, ``topics``, ...)
    and each sequence's own fields (``synthetic``) of an existing ``manifest.json`` there are
    kept. ``on_bytes`` is told the bytes hashed as they are (see ``published_bytes`` for the total).

    Symbolic links: one to a file inside ``directory`` is listed like that file; a dangling
    one, or one to a directory (never followed), is skipped with a warning (``on_warning``, or
    ``warnings.warn``); one that leads outside ``directory`` is refused (``DataError``), since
    a mirror serving it would publish a file that is not part of the dataset.
    """
    if not directory.is_dir():
        raise UsageError(f"{directory}: not a directory")
    warn = on_warning or (lambda message: warnings.warn(message, stacklevel=3))
    path = directory / MANIFEST_NAME
    previous = load_manifest(path) if path.is_file() else None
    before = {s.name: s for s in previous.sequences} if previous else {}
    sequences = []
    for name, paths in _groups(directory, warn).items():
        old = before.get(name)
        files = tuple(FileEntry.describe(p, directory, on_bytes) for p in paths)
        sequences.append(SequenceEntry(name, old.split if old else None, files, old.info if old else {}))
    mirrors = (base_url.rstrip("/"),) if base_url else (previous.mirrors if previous else ())
    built = Manifest(
        dataset or (previous.dataset if previous else directory.name),
        tuple(sequences),
        mirrors,
        previous.info if previous else {},
        str(path),
    )
    return parse_manifest(manifest_to_json(built), str(path))  # the same checks as any manifest


def published_bytes(directory: Path) -> int:
    """How many bytes ``build_manifest`` will hash (links skipped silently here)."""
    return sum(p.stat().st_size for paths in _groups(directory, lambda _: None).values() for p in paths)


def _groups(directory: Path, warn: Callable[[str], None]) -> dict[str, list[Path]]:
    groups: dict[str, list[Path]] = {}
    for path in _published_files(directory, warn):
        rel = path.relative_to(directory)
        key = rel.parts[0] if len(rel.parts) > 1 else path.stem
        groups.setdefault(key, []).append(path)
    return dict(sorted(groups.items()))


def _published_files(directory: Path, warn: Callable[[str], None]) -> list[Path]:
    """The files below ``directory`` a manifest lists, in order: no hidden file, no download
    state, no manifest.json at the top; links checked (see ``build_manifest``)."""
    inside = directory.resolve()
    found = []
    for root, dirs, files in os.walk(directory):
        dirs[:] = sorted(d for d in dirs if not d.startswith("."))
        for name in [d for d in dirs if os.path.islink(os.path.join(root, d))]:
            _check_link(Path(root) / name, directory, inside)
            warn(f"{(Path(root) / name).relative_to(directory)}: a link to a directory, not followed; skipped")
            dirs.remove(name)
        for name in sorted(files):
            path = Path(root) / name
            rel = path.relative_to(directory)
            if (
                name.startswith(".")
                or name.endswith((".part", ".part.json"))
                or (rel.parent == Path(".") and name in SKIP)
            ):
                continue
            if path.is_symlink():
                if not path.exists():
                    warn(f"{rel}: a dangling link (to {os.readlink(path)}); skipped")
                    continue
                _check_link(path, directory, inside)
            found.append(path)
    return found


def _check_link(link: Path, directory: Path, inside: Path) -> None:
    """Refuse a link whose target (resolved, as far as it exists) is outside ``directory``."""
    target = link.resolve()
    if target != inside and inside not in target.parents:
        raise DataError(f"{link}: refusing a link to {target}, outside {directory}; copy it in or remove the link")
