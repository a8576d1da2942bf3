"""Dataset manifests: what a dataset is, its sequences and splits, and every file with its
size and sha256 (or, where only that is published, its rounded size), and where to fetch it
when it has no common base URL. One JSON file per dataset in ``manifests/``; format
documented in ``docs/download.md``. What is not known is left ``null`` and the downloader says so.

Every layer reads manifests (convert for a sequence's split, datasets for splits, synth and
``manifest build`` to write one, download for what to fetch), so this module imports nothing
but the package's base (errors, resources, checksums, atomic).
"""

from __future__ import annotations

import json
import math
import re
from collections.abc import Callable
from dataclasses import dataclass, field
from decimal import Decimal
from pathlib import Path, PurePosixPath
from typing import Any

from ..atomic import write_atomically
from ..checksums import sha256
from ..errors import ConfigError, DataError
from ..resources import manifests_dir

MANIFEST_FORMAT_VERSION = 1
MANIFEST_NAME = "manifest.json"
"""The name of a directory's manifest: what synth and ``manifest build`` write, what a mirror
publishes at its root, what ``convert`` looks for around its source."""
MAX_MANIFEST_BYTES = 16 << 20
"""The most JSON a manifest may be (a file's entry takes about 150 bytes): a bound on time and memory."""
MAX_ENTRIES = 100_000
"""The most files (and the most sequences) a manifest may list."""
FILE_KINDS = ("bag", "bag-metadata", "poses", "truth", "archive", "other")
SPLITS = ("train", "test")
"""The splits a sequence can belong to (or none: ``null``)."""

ARCHIVE_SUFFIXES = (".zip", ".tar.gz", ".tgz")
"""Files of kind ``archive``: the formats ``download`` unpacks."""
SIZE_UNITS = {"kB": 1, "MB": 2, "GB": 3}
"""Units of a published size, with their power: ``MB`` is 1000**2 or 1024**2 bytes, whichever the publisher meant."""


def file_kind(path: PurePosixPath | Path) -> str:
    """The manifest kind of a file, from its name."""
    name = path.name
    if name.endswith(("_poses.txt", ".tum")):
        return "poses"
    if name.endswith("_truth.npz"):
        return "truth"
    if name == "metadata.yaml":
        return "bag-metadata"
    if path.suffix in (".bag", ".mcap", ".db3"):
        return "bag"
    if name.endswith(ARCHIVE_SUFFIXES):
        return "archive"
    return "other"


@dataclass(frozen=True)
class PublishedSize:
    """A size as its publisher printed it, rounded (``596.4 MB``), for a file whose byte count is not published."""

    value: Decimal
    unit: str
    """A key of ``SIZE_UNITS``."""
    rounded_to: Decimal
    """The rounding step, in ``unit`` (0.1: one decimal shown)."""

    def __str__(self) -> str:
        return f"{self.value} {self.unit}"

    def ranges(self) -> list[tuple[int, int]]:
        """The byte counts it can stand for: one step either way (whether the publisher rounded
        up, down or to the nearest), under each reading of the unit (powers of 1000 and of 1024)."""
        power = SIZE_UNITS[self.unit]
        low, high = self.value - self.rounded_to, self.value + self.rounded_to
        return [(max(0, math.floor(low * base**power)), math.ceil(high * base**power)) for base in (1000, 1024)]

    def matches(self, size: int) -> bool:
        return any(low <= size <= high for low, high in self.ranges())

    def explained(self) -> str:
        """The size and how it is compared, in words."""
        power = SIZE_UNITS[self.unit]
        return (
            f"{self} (within {self.rounded_to} {self.unit} either way, "
            f"1 {self.unit} read as {1000**power} or {1024**power} bytes)"
        )

    @property
    def most(self) -> int:
        return max(high for _, high in self.ranges())

    @property
    def about(self) -> int:
        """The byte count it stands for under the decimal reading: for totals and progress, never for checks."""
        return int(self.value * 1000 ** SIZE_UNITS[self.unit])

    def to_json(self) -> dict[str, Any]:
        return {"value": float(self.value), "unit": self.unit, "rounded_to": float(self.rounded_to)}


@dataclass(frozen=True)
class FileEntry:
    path: str
    """Relative POSIX path below the destination (and below each mirror's base URL)."""
    size: int | None
    sha256: str | None
    kind: str
    url: str | None = None
    """Where this file is fetched from, before any mirror: for a file with no common base URL (on Google Drive)."""
    page: str | None = None
    """A web page where a person can get the file in a browser (named when a download needs one)."""
    published_size: PublishedSize | None = None
    """The publisher's rounded size, where the exact ``size`` is not known."""

    @property
    def pinned(self) -> bool:
        """Its size and sha256 are known: it is verified exactly."""
        return self.size is not None and self.sha256 is not None

    @property
    def crc_checked(self) -> bool:
        """Without a sha256 it is still verifiable: a zip archive (each member carries a CRC) of a
        known or published size."""
        has_size = self.size is not None or self.published_size is not None
        return self.sha256 is None and self.kind == "archive" and self.path.lower().endswith(".zip") and has_size

    def size_fits(self, size: int | None) -> bool:
        """``size`` is this file's: its exact size, or one its published size can stand for."""
        if size is None:
            return False
        if self.size is not None:
            return size == self.size
        return self.published_size is not None and self.published_size.matches(size)

    @property
    def size_at_most(self) -> int:
        """The most bytes it may have (0 if no size is known at all)."""
        if self.size is not None:
            return self.size
        return self.published_size.most if self.published_size else 0

    @property
    def size_about(self) -> int:
        """Its size, or about it (the published size): for totals and progress bars."""
        if self.size is not None:
            return self.size
        return self.published_size.about if self.published_size else 0

    @classmethod
    def describe(cls, path: Path, root: Path, on_bytes: Callable[[int], None] | None = None) -> FileEntry:
        """The entry of a file on disk below ``root``: its size, sha256 and kind (the one way
        synth and ``manifest build`` list a file). ``on_bytes`` is told the bytes hashed."""
        try:
            size = path.stat().st_size
            return cls(path.relative_to(root).as_posix(), size, sha256(path, on_bytes=on_bytes), file_kind(path))
        except OSError as exc:
            raise DataError(f"{path}: cannot read ({exc.strerror or exc}); fix its permissions or remove it") from None


@dataclass(frozen=True)
class SequenceEntry:
    name: str
    split: str | None
    files: tuple[FileEntry, ...]
    info: dict[str, Any] = field(default_factory=dict)
    """Any other fields of the sequence (``synthetic``: how synth made it): kept, never interpreted."""

    @property
    def site(self) -> str | None:
        """Where it was recorded, when the manifest says: ``site`` (CMU-GPR's ``gates_g``,
        ``nsh_b``), or the terrain synth drove it on."""
        site = self.info.get("site")
        if site is None and isinstance(self.info.get("synthetic"), dict):
            site = self.info["synthetic"].get("site")
        return str(site) if site is not None else None


@dataclass(frozen=True)
class Manifest:
    dataset: str
    sequences: tuple[SequenceEntry, ...]
    mirrors: tuple[str, ...] = ()
    info: dict[str, Any] = field(default_factory=dict)
    """Title, citation, licence, home page, release, notes: shown, never interpreted."""
    source: str = ""

    def sequence(self, name: str) -> SequenceEntry:
        for seq in self.sequences:
            if seq.name == name:
                return seq
        raise ConfigError(f"{self.source}: no sequence {name!r}; it lists {', '.join(s.name for s in self.sequences)}")

    def select(self, names: list[str] | None = None, split: str | None = None) -> list[SequenceEntry]:
        chosen = [self.sequence(n) for n in names] if names else list(self.sequences)
        if split is not None:
            chosen = [s for s in chosen if s.split == split]
        return chosen


STATE_DIR = ".marslgpr-download"
"""The downloader's own state inside a destination; no manifest path may point into it."""


def safe_relative(path: str, source: str) -> str:
    """Refuse paths that are absolute, climb out of the destination, name the destination
    itself or the downloader's state, carry a drive letter or a NUL byte."""
    pure = PurePosixPath(path)
    bad = (
        not path
        or not pure.parts
        or pure.is_absolute()
        or "\\" in path
        or "\0" in path
        or ".." in pure.parts
        or path.startswith("~")
        or re.match(r"^[A-Za-z]:", path) is not None
        or pure.parts[0] == STATE_DIR
    )
    if bad:
        raise ConfigError(f"{source}: refusing file path {path!r}: it must be relative and stay inside the destination")
    return pure.as_posix()


def _require(cond: bool, source: str, what: str) -> None:
    if not cond:
        raise ConfigError(f"{source}: {what}; see docs/download.md for the manifest format")


def _require_few(sequences: list[Any], source: str) -> None:
    """Count before validating anything: a huge manifest is refused at once."""
    files = sum(len(s["files"]) for s in sequences if isinstance(s, dict) and isinstance(s.get("files"), list))
    for count, what in ((len(sequences), "sequences"), (files, "files")):
        if count > MAX_ENTRIES:
            raise ConfigError(
                f"{source}: lists more than {MAX_ENTRIES} {what} ({count}), the most a manifest may; "
                "split the dataset into several manifests"
            )


def _web_address(value: Any, source: str, what: str) -> str | None:
    _require(
        value is None or (isinstance(value, str) and value.startswith(("http://", "https://"))),
        source,
        f"{what} must be an http(s) URL or null",
    )
    return value


def _number(value: Any) -> Decimal | None:
    """A JSON number as the decimal it was written as (596.4, not 596.39999...); None if it is none."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        return None
    return Decimal(str(value))


def _published_size(raw: Any, source: str, path: str) -> PublishedSize | None:
    if raw is None:
        return None
    what = f"{path}: published_size must be {{'value': N, 'unit': {'|'.join(SIZE_UNITS)}, 'rounded_to': STEP}} or null"
    _require(isinstance(raw, dict), source, what)
    value, step, unit = _number(raw.get("value")), _number(raw.get("rounded_to")), raw.get("unit")
    _require(value is not None and value > 0 and step is not None and step > 0 and unit in SIZE_UNITS, source, what)
    assert value is not None and step is not None
    return PublishedSize(value, unit, step)


def parse_manifest(raw: Any, source: str) -> Manifest:
    _require(isinstance(raw, dict), source, "a manifest is a JSON object")
    _require(
        raw.get("format_version") == MANIFEST_FORMAT_VERSION,
        source,
        f"format_version must be {MANIFEST_FORMAT_VERSION}, got {raw.get('format_version')!r}",
    )
    dataset = raw.get("dataset")
    _require(isinstance(dataset, str) and bool(dataset), source, "'dataset' must name the dataset")
    mirrors = raw.get("mirrors", [])
    _require(
        isinstance(mirrors, list) and all(isinstance(m, str) for m in mirrors), source, "'mirrors' is a list of URLs"
    )
    sequences_raw = raw.get("sequences")
    _require(isinstance(sequences_raw, list), source, "'sequences' must be a list")
    _require_few(sequences_raw, source)
    sequences, names, paths = [], set(), set()
    for i, seq in enumerate(sequences_raw):
        where = f"sequence #{i}"
        _require(isinstance(seq, dict) and isinstance(seq.get("name"), str), source, f"{where} needs a 'name'")
        name = seq["name"]
        _require(name not in names, source, f"sequence {name!r} is listed twice")
        names.add(name)
        split = seq.get("split")
        _require(
            split is None or split in SPLITS, source, f"sequence {name!r}: split must be {', '.join(SPLITS)} or null"
        )
        files_raw = seq.get("files", [])
        _require(isinstance(files_raw, list), source, f"sequence {name!r}: 'files' must be a list")
        files = []
        for entry in files_raw:
            _require(
                isinstance(entry, dict) and isinstance(entry.get("path"), str),
                source,
                f"sequence {name!r}: a file needs a 'path'",
            )
            path = safe_relative(entry["path"], source)
            _require(path not in paths, source, f"file {path!r} is listed twice")
            paths.add(path)
            size, digest, kind = entry.get("size"), entry.get("sha256"), entry.get("kind", "other")
            _require(
                size is None or (isinstance(size, int) and not isinstance(size, bool) and size >= 0),
                source,
                f"{path}: size must be a byte count or null",
            )
            _require(
                digest is None
                or (isinstance(digest, str) and len(digest) == 64 and all(c in "0123456789abcdef" for c in digest)),
                source,
                f"{path}: sha256 must be 64 lowercase hex digits or null",
            )
            _require(kind in FILE_KINDS, source, f"{path}: kind must be one of {', '.join(FILE_KINDS)}")
            url, page = (_web_address(entry.get(key), source, f"{path}: {key}") for key in ("url", "page"))
            published = _published_size(entry.get("published_size"), source, path)
            files.append(FileEntry(path, size, digest, kind, url, page, published))
        extra = {k: v for k, v in seq.items() if k not in ("name", "split", "files")}
        sequences.append(SequenceEntry(name, split, tuple(files), extra))
    folders = {str(parent) for path in paths for parent in PurePosixPath(path).parents}
    clash = sorted(paths & folders)
    _require(
        not clash, source, f"{clash[0] if clash else ''} is listed as a file and is also a directory of other files"
    )
    info = {k: v for k, v in raw.items() if k not in {"format_version", "dataset", "mirrors", "sequences"}}
    return Manifest(dataset, tuple(sequences), tuple(m.rstrip("/") for m in mirrors), info, source)


def load_manifest(name_or_path: str | Path) -> Manifest:
    """A shipped manifest by dataset name (``marslgpr``, ``cmu-gpr``) or a manifest file."""
    path = Path(name_or_path)
    if not path.suffix and not path.exists():
        path = manifests_dir() / f"{name_or_path}.json"
        if not path.is_file():
            shipped = sorted(p.stem for p in manifests_dir().glob("*.json"))
            raise ConfigError(
                f"unknown dataset {name_or_path!r}; shipped: {', '.join(shipped)}, or give a manifest file"
            )
    try:
        with path.open("rb") as f:
            data = f.read(MAX_MANIFEST_BYTES + 1)
    except FileNotFoundError:
        raise ConfigError(f"{path}: manifest not found") from None
    except OSError as exc:
        raise ConfigError(f"{path}: not a readable JSON manifest ({type(exc).__name__}: {str(exc)[:100]})") from None
    return manifest_from_bytes(data, str(path))


def manifest_too_large(source: str) -> ConfigError:
    return ConfigError(
        f"{source}: larger than {MAX_MANIFEST_BYTES >> 20} MiB, the most a manifest may be; "
        "split the dataset into several manifests"
    )


def manifest_from_bytes(data: bytes, source: str) -> Manifest:
    """Parse a manifest's JSON, from a file or a mirror: the one way both are read.

    ``data`` is at most ``MAX_MANIFEST_BYTES + 1`` bytes, read so by the caller: one byte more
    than allowed is enough to refuse it.
    """
    if len(data) > MAX_MANIFEST_BYTES:
        raise manifest_too_large(source)
    try:
        raw = json.loads(data.decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError, RecursionError) as exc:
        raise ConfigError(f"{source}: not a readable JSON manifest ({type(exc).__name__}: {str(exc)[:100]})") from None
    return parse_manifest(raw, source)


def manifest_to_json(manifest: Manifest) -> dict[str, Any]:
    return {
        "format_version": MANIFEST_FORMAT_VERSION,
        "dataset": manifest.dataset,
        **manifest.info,
        "mirrors": list(manifest.mirrors),
        "sequences": [
            {
                "name": s.name,
                "split": s.split,
                "files": [_file_json(f) for f in s.files],
                **s.info,
            }
            for s in manifest.sequences
        ],
    }


def _file_json(entry: FileEntry) -> dict[str, Any]:
    """A file's fields; the optional ones (``url``, ``page``, ``published_size``) only where set."""
    written: dict[str, Any] = {"path": entry.path, "size": entry.size, "sha256": entry.sha256, "kind": entry.kind}
    optional = {
        "url": entry.url,
        "page": entry.page,
        "published_size": entry.published_size.to_json() if entry.published_size else None,
    }
    return written | {k: v for k, v in optional.items() if v is not None}


def write_manifest(manifest: Manifest, path: Path) -> None:
    """Write ``manifest`` as JSON, atomically: the one writer of manifest files."""
    write_atomically(path, (json.dumps(manifest_to_json(manifest), indent=2) + "\n").encode())
