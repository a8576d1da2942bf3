"""Check converted files: schema, dataset checksums, stamps, the file's sha256, the sources."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np

from ..atomic import write_atomically
from ..checksums import sha256
from ..errors import DataError
from .attributes import Provenance, Reread
from .schema import OPTIONAL_GROUPS, SCHEMA, SequenceFile, missing_datasets, shape_of

STRICT_STAMPS = ("imu/stamps", "wheels/stamps", "odom/stamps", "reference/stamps")
"""Streams whose duplicate stamps the converter removed: strictly increasing."""


def sidecar(path: Path) -> Path:
    return path.with_name(path.name + ".sha256")


def write_checksum(path: Path, digest: str) -> None:
    """Write ``path``'s ``.sha256`` file (sha256sum format) holding ``digest``, the sha256 of its bytes."""
    write_atomically(sidecar(path), f"{digest}  {path.name}\n".encode())


def check_sidecar(path: Path, on_bytes: Callable[[int], None] | None = None) -> list[str]:
    checksum = sidecar(path)
    if not checksum.is_file():
        return [f"{path}: no {checksum.name}: the conversion did not finish; convert it again"]
    try:
        expected = checksum.read_text(encoding="utf-8").split()[0]
    except (OSError, UnicodeDecodeError, IndexError):
        return [f"{path}: {checksum.name} is empty or unreadable: the conversion did not finish; convert it again"]
    try:
        actual = sha256(path, on_bytes=on_bytes)
    except OSError as exc:
        return [f"{path}: cannot be read ({exc.strerror or exc}); check it, or convert it again"]
    if actual != expected:
        return [f"{path}: sha256 differs from {checksum.name}: the file changed or is corrupt; convert it again"]
    return []


RereadOf = Callable[[Provenance, Path], Reread | None]
"""How to read a file's bag again for its ``read_digest`` (``convert.identity.recorded_rereader``)."""


def _check_sources(path: Path, provenance: Provenance, deep: bool, reread_of: RereadOf | None) -> list[str]:
    """Each source against its record (see ``attributes.Source.change``); moved ones are skipped."""
    try:
        reread = reread_of(provenance, path) if reread_of is not None else None
    except DataError as exc:
        return [str(exc)]
    return [
        f"{path}: source {src}: {how} since conversion; check it, or convert the sequence again"
        for src, how in provenance.source_changes(deep, reread)
    ]


def _increasing(stamps: np.ndarray, strict: bool) -> bool:
    steps = np.diff(stamps)
    return bool(np.isfinite(stamps).all() and ((steps > 0).all() if strict else (steps >= 0).all()))


def _check_datasets(f: SequenceFile, made: Provenance) -> list[str]:
    """Every dataset against the schema: dtype, shape, rows matching its stamps, stamps finite
    and increasing; the stream groups against the file's ``streams``; the trace length against
    its GPR description."""
    problems: list[str] = []
    lengths: dict[str, int] = {}
    present = f.datasets()
    problems += [f"{f.path}: dataset {name} missing" for name in missing_datasets(present)]
    groups = {name.split("/", 1)[0] for name in present}
    for group in OPTIONAL_GROUPS:
        if (group in groups) != (group in made.streams):
            held = "holds" if group in groups else "lacks"
            problems.append(f"{f.path}: {held} the {group} group, but its streams attribute says {list(made.streams)}")
    dims = {"samples": made.gpr.get("samples", -1), "joints": -1}
    if f.has("wheels/position"):
        dims["joints"] = f.length_of_row("wheels/position")
    for name in present:
        spec = SCHEMA[name]
        data = f.read(name)  # every chunk: each one's fletcher32 is verified
        lengths[name] = data.shape[0] if data.ndim else 0
        tail = shape_of(spec, dims)
        if data.dtype != np.dtype(spec.dtype) or data.ndim != 1 + len(tail) or data.shape[1:] != tail:
            problems.append(f"{f.path}: {name} is {data.dtype}{data.shape}, expected {spec.dtype}(N, {tail})")
        elif spec.stamps is None and not _increasing(data, strict=name in STRICT_STAMPS):
            problems.append(f"{f.path}: {name} is not finite and increasing")
    for name, spec in SCHEMA.items():
        if spec.stamps and name in lengths and lengths.get(spec.stamps) != lengths[name]:
            problems.append(f"{f.path}: {name} has {lengths[name]} rows, {spec.stamps} has {lengths.get(spec.stamps)}")
    return problems


def validate_file(
    path: Path,
    *,
    check_sources: bool = True,
    with_sidecar: bool = True,
    deep: bool = False,
    on_bytes: Callable[[int], None] | None = None,
    reread_of: RereadOf | None = None,
) -> list[str]:
    """Problems found in one sequence file (an empty list means it is valid); never raises for a damaged file.

    Reads every dataset, so each chunk's fletcher32 checksum is verified, and every attribute;
    checks dtypes, shapes and row counts against the schema, that stamps are finite and
    increasing, the file against its ``.sha256`` (``on_bytes`` is told the bytes hashed), and
    (``check_sources``) that the sources still match their record (see ``Source.change``;
    ``deep`` hashes every source that has a recorded sha256; ``reread_of`` reads a touched bag's
    wanted records again to compare them with the file's ``read_digest``). A file HDF5 cannot read (a header
    failing its checksum, a chunk failing fletcher32) is one problem, not an exception.
    """
    path = Path(path)
    problems = check_sidecar(path, on_bytes) if with_sidecar else []
    try:
        with SequenceFile(path) as f:
            made = f.provenance  # decodes every attribute: a corrupt one is a problem too
            problems += _check_datasets(f, made)
    except DataError as exc:
        return [*problems, str(exc)]
    if check_sources:
        problems += _check_sources(path, made, deep, reread_of)
    return problems
