"""``manifest build``: describe a directory of files as a manifest, for whoever hosts a mirror."""

from __future__ import annotations

import json
import os
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import Any

from ..atomic import write_atomically
from ..checksums import sha256
from ..errors import DataError, UsageError
from .manifest import MANIFEST_FORMAT_VERSION, Manifest, file_kind, load_manifest, manifest_to_json, parse_manifest

SKIP = {"manifest.json"}


def build_manifest(
    directory: Path, base_url: str | None, dataset: str | None = None, on_warning: Callable[[str], None] | None = None
) -> Manifest:
    """A manifest of every file below ``directory``: one sequence per top-level directory
    (or per loose file). Splits and descriptive fields of an existing ``manifest.json`` there
    are kept.

    Symbolic links: one to a file inside ``directory`` is listed like that file; a dangling
    one, or one to a directory (never followed), is skipped with a warning (``on_warning``, or
    ``warnings.warn``); one that leads outside ``directory`` is refused (``DataError``), since
    a mirror serving it would publish a file that is not part of the dataset.
    """
    if not directory.is_dir():
        raise UsageError(f"{directory}: not a directory")
    warn = on_warning or (lambda message: warnings.warn(message, stacklevel=3))
    previous = load_manifest(directory / "manifest.json") if (directory / "manifest.json").is_file() else None
    splits = {s.name: s.split for s in previous.sequences} if previous else {}
    groups: dict[str, list[Path]] = {}
    for path in _published_files(directory, warn):
        rel = path.relative_to(directory)
        key = rel.parts[0] if len(rel.parts) > 1 else path.stem
        groups.setdefault(key, []).append(path)
    sequences: list[dict[str, Any]] = []
    for name in sorted(groups):
        files = [_describe(p, directory) for p in groups[name]]
        sequences.append({"name": name, "split": splits.get(name), "files": files})
    info = previous.info if previous else {}
    raw = {
        "format_version": MANIFEST_FORMAT_VERSION,
        "dataset": dataset or (previous.dataset if previous else directory.name),
        **{k: v for k, v in info.items() if k not in ("generator",)},
        "mirrors": [base_url.rstrip("/")] if base_url else list(previous.mirrors if previous else []),
        "sequences": sequences,
    }
    return parse_manifest(raw, str(directory / "manifest.json"))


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


def _describe(path: Path, directory: Path) -> dict[str, Any]:
    try:
        return {
            "path": path.relative_to(directory).as_posix(),
            "size": path.stat().st_size,
            "sha256": sha256(path),
            "kind": file_kind(path),
        }
    except OSError as exc:
        raise DataError(f"{path}: cannot read ({exc.strerror or exc}); fix its permissions or remove it") from None


def write_manifest(manifest: Manifest, path: Path) -> None:
    write_atomically(path, (json.dumps(manifest_to_json(manifest), indent=2) + "\n").encode())
