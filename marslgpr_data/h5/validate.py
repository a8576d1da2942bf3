"""Check converted files: schema, dataset checksums, stamps, the file's sha256, the sources."""

from __future__ import annotations

import json
import os
from pathlib import Path

import h5py
import numpy as np

from ..checksums import sha256
from .schema import FORMAT_VERSION, SCHEMA, _plain

STRICT_STAMPS = ("imu/stamps", "wheels/stamps", "odom/stamps", "reference/stamps")
"""Streams whose duplicate stamps the converter removed: strictly increasing."""


def sidecar(path: Path) -> Path:
    return path.with_name(path.name + ".sha256")


def write_checksum(written: Path, final: Path) -> None:
    """Write ``final``'s ``.sha256`` file (sha256sum format) for the bytes now at ``written``."""
    target = sidecar(final)
    tmp = target.with_name(f".{target.name}.{os.getpid()}.partial")
    with tmp.open("w", encoding="utf-8") as f:
        f.write(f"{sha256(written)}  {final.name}\n")
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, target)


def check_sidecar(path: Path) -> list[str]:
    checksum = sidecar(path)
    if not checksum.is_file():
        return [f"{path}: no {checksum.name}: the conversion did not finish; convert it again"]
    try:
        expected = checksum.read_text(encoding="utf-8").split()[0]
    except (OSError, UnicodeDecodeError, IndexError):
        return [f"{path}: {checksum.name} is empty or unreadable: the conversion did not finish; convert it again"]
    if sha256(path) != expected:
        return [f"{path}: sha256 differs from {checksum.name}: the file changed or is corrupt; convert it again"]
    return []


def _check_sources(path: Path, sources: list[dict], deep: bool) -> list[str]:
    problems = []
    for source in sources:
        src = Path(source["path"])
        if not src.exists():
            continue  # moved or not kept: nothing to compare against (reported by `info`)
        stat = src.stat()
        changed = stat.st_size != source["size"] or stat.st_mtime_ns != source["mtime_ns"]
        if deep and not changed and source.get("sha256"):  # converted with --no-checksums: nothing to compare
            changed = sha256(src) != source["sha256"]
        if changed:
            problems.append(f"{path}: source {src} changed since conversion; convert it again")
    return problems


def validate_file(
    path: Path, *, check_sources: bool = True, with_sidecar: bool = True, deep: bool = False
) -> list[str]:
    """Problems found in one sequence file (an empty list means it is valid).

    Reads every dataset, so each chunk's fletcher32 checksum is verified; checks dtypes, shapes
    and row counts against the schema, that stamps are finite and increasing, the file against
    its ``.sha256``, and (``check_sources``) that the sources still match their recorded size
    and time (``deep``: their sha256 too).
    """
    path = Path(path)
    problems: list[str] = []
    if with_sidecar:
        problems += check_sidecar(path)
    try:
        with h5py.File(path, "r") as f:
            version = f.attrs.get("format_version")
            if version != FORMAT_VERSION:
                return [
                    *problems,
                    f"{path}: format version {_plain(version)}, expected {FORMAT_VERSION}; convert it again",
                ]
            lengths: dict[str, int] = {}
            for name, spec in SCHEMA.items():
                if name not in f:
                    if not spec.optional:
                        problems.append(f"{path}: dataset {name} missing")
                    continue
                data = f[name][()]
                if data.dtype != np.dtype(spec.dtype) or data.shape[1:] != spec.tail:
                    problems.append(
                        f"{path}: {name} is {data.dtype}{data.shape}, expected {spec.dtype}(N, {spec.tail})"
                    )
                lengths[name] = data.shape[0]
                if spec.stamps is None:
                    finite = np.isfinite(data).all()
                    steps = np.diff(data)
                    increasing = (steps > 0).all() if name in STRICT_STAMPS else (steps >= 0).all()
                    if not (finite and increasing):
                        problems.append(f"{path}: {name} is not finite and increasing")
            for name, spec in SCHEMA.items():
                if spec.stamps and name in lengths and lengths.get(spec.stamps) != lengths[name]:
                    problems.append(
                        f"{path}: {name} has {lengths[name]} rows, {spec.stamps} has {lengths.get(spec.stamps)}"
                    )
            sources = f.attrs.get("sources")
    except OSError as exc:
        return [*problems, f"{path}: unreadable or corrupt ({exc}); convert it again"]
    if check_sources and isinstance(sources, str):
        try:
            recorded = json.loads(sources)
        except json.JSONDecodeError:
            return [*problems, f"{path}: its 'sources' attribute is corrupt; convert it again"]
        problems += _check_sources(path, recorded, deep)
    return problems
