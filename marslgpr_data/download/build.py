"""``manifest build``: describe a directory of files as a manifest, for whoever hosts a mirror."""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

from ..checksums import sha256
from ..errors import UsageError
from .manifest import MANIFEST_FORMAT_VERSION, Manifest, file_kind, load_manifest, manifest_to_json, parse_manifest

SKIP = {"manifest.json"}


def build_manifest(directory: Path, base_url: str | None, dataset: str | None = None) -> Manifest:
    """A manifest of every file below ``directory``: one sequence per top-level directory
    (or per loose file). Splits and descriptive fields of an existing ``manifest.json`` there
    are kept."""
    if not directory.is_dir():
        raise UsageError(f"{directory}: not a directory")
    previous = load_manifest(directory / "manifest.json") if (directory / "manifest.json").is_file() else None
    splits = {s.name: s.split for s in previous.sequences} if previous else {}
    groups: dict[str, list[Path]] = {}
    for root, dirs, files in os.walk(directory):
        dirs[:] = sorted(d for d in dirs if not d.startswith("."))
        for name in sorted(files):
            path = Path(root) / name
            rel = path.relative_to(directory)
            if (
                name.startswith(".")
                or name.endswith((".part", ".part.json"))
                or (rel.parent == Path(".") and name in SKIP)
            ):
                continue
            key = rel.parts[0] if len(rel.parts) > 1 else path.stem
            groups.setdefault(key, []).append(path)
    sequences: list[dict[str, Any]] = []
    for name in sorted(groups):
        files = [
            {
                "path": p.relative_to(directory).as_posix(),
                "size": p.stat().st_size,
                "sha256": sha256(p),
                "kind": file_kind(p),
            }
            for p in groups[name]
        ]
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


def write_manifest(manifest: Manifest, path: Path) -> None:
    tmp = path.with_name(f".{path.name}.partial")
    tmp.write_text(json.dumps(manifest_to_json(manifest), indent=2) + "\n", encoding="utf-8")
    os.replace(tmp, path)
