"""The root attributes of a sequence file: how it was made, and what a stranger needs to read it.

This module owns them as ``schema`` owns the datasets. The converter builds a ``Provenance``
and ``sequence_image`` writes it; every reader (``convert``'s skip check, ``validate``,
``info``, the loaders, the baselines) gets it back typed from ``SequenceFile.provenance``,
refused as a ``DataError`` when an attribute is not what the converter writes (HDF5 keeps
strings without a checksum). Source paths are stored relative to ``source_root``, recorded
once, so a file says where its bags were without spelling this machine's paths in each.
"""

from __future__ import annotations

import functools
import json
import os
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..checksums import sha256
from ..errors import ConfigError, DataError
from ..platform import Platform
from ..sensors import GPRSensor

FORMAT_DOCUMENT = "docs/format.md of the marslgpr-data toolkit"
PAPER = "MarsLGPR: Mars Rover Localization with Ground Penetrating Radar (https://umfieldrobotics.github.io/marslgpr/)"

ROOT_ATTRIBUTES: dict[str, str] = {
    "format_version": "version of this file layout; readers refuse versions they do not know",
    "title": "one line: which sequence of which dataset",
    "description": "what the file holds, in a paragraph",
    "format_document": "where the layout is documented",
    "paper": "the paper the dataset belongs to",
    "dataset": "the dataset the sequence belongs to (from its manifest)",
    "split": "train, test, or empty: the split its manifest gives",
    "sequence": "the sequence name",
    "toolkit_version": "marslgpr-data version that converted it",
    "created": "when it was converted, ISO 8601 UTC",
    "source_format": "the raw format read: ros1, ros2-mcap, ros2-sqlite, mcap, cmu-gpr, cmu-gpr-zip",
    "source_root": "absolute directory the source paths are relative to, on the converting machine",
    "sources": "JSON list: each source file's path (relative to source_root), size, mtime_ns, sha256 or null, "
    "and partial (true: a bag file read only in part, identified by read_digest)",
    "parameters": "JSON: every conversion parameter, the platform's geometry and sensor constants included",
    "topics": "JSON: the rig's description as given: the topic of each role, its sensors, the reference pose file",
    "gpr": "JSON: the GPR description the conversion used, with what it measured from the data (listed in measured)",
    "streams": "JSON list: the stream groups it holds (gpr, reference; imu, wheels, odom when the log had them)",
    "heading_source": "what aligned/yaw comes from: reference (its orientation), imu (IMU yaw in the reference "
    "frame) or track (the direction of travel)",
    "checksums": "whether every source was hashed whole (--checksums); without it only the files read whole "
    "are, and a bag file has the sha256 its download verified, if any",
    "reader": "how the bag was read: index (only the wanted records, through its own index), library (rosbags' "
    "reader, with why when the index could not be used), or csv",
    "read_digest": "what the conversion read of the bag: the sha256 of the sha256 of the messages' topics and types, "
    "log times, lengths and bytes, in order (bags.reader.ReadDigest); empty for CSV logs",
    "counts": "JSON: messages, traces and samples seen, kept and dropped",
    "warnings": "JSON list: what the conversion noticed (messages lost, stamps out of order, masked traces)",
    "history": "JSON list: what was done to the file since (upgrades to a newer format version), one line each",
}
"""Every root attribute the converter writes, and what it means (``docs/format.md`` has the same table)."""

GROUP_DESCRIPTIONS: dict[str, str] = {
    "gpr": "cleaned, stacked GPR traces, one row per stacked trace",
    "gpr/raw": "every raw trace as recorded, with why it was kept or dropped",
    "gpr/messages": "one row per GPR message: its stamp and how many traces it carried",
    "imu": "IMU samples (orientation, gyroscope, accelerometer)",
    "wheels": "wheel encoder samples and the differential-drive values derived from them",
    "odom": "the wheel odometry the rover's controller published",
    "reference": "the reference poses as given (RTAB-Map or a total station, map frame)",
    "aligned": "the reference and the encoders interpolated onto every GPR stamp",
}


TOUCHED = "its modification time changed and no sha256 was recorded to compare"
Reread = Callable[[], str]
"""The read digest of a conversion's bag as it is now (``convert.identity``): read again through
its index, only the wanted records."""


@dataclass(frozen=True)
class Source:
    """One file a conversion read: its path (relative to the source root), size, time, sha256,
    and whether it was read only in part (a bag file: what was read is ``Provenance.read_digest``)."""

    path: str
    size: int
    mtime_ns: int
    sha256: str | None = None
    partial: bool = False

    @classmethod
    def of(cls, path: Path, root: Path, digest: str | None = None, partial: bool = False) -> Source:
        stat = path.stat()
        return cls(os.path.relpath(path.resolve(), root), stat.st_size, stat.st_mtime_ns, digest, partial)

    def to_dict(self) -> dict[str, Any]:
        out = {"path": self.path, "size": self.size, "mtime_ns": self.mtime_ns, "sha256": self.sha256}
        return {**out, "partial": True} if self.partial else out

    def location(self, root: str) -> Path:
        """Where it was; files written before ``source_root`` existed hold absolute paths."""
        return Path(root) / self.path

    def change(self, root: str, deep: bool, reread_same: Callable[[], bool] | None = None) -> str | None:
        """How the file at its location differs from the record, or None if it does not.

        A different size is a change. A different modification time alone is not, when the
        file's identity is unchanged (``touch``, a copy that kept the bytes): a bag file read in
        part still holds what was read (``reread_same``: the wanted records read again through
        the index, to the recorded ``read_digest``), any other file hashes to its recorded
        sha256. So ``validate`` and a re-run of ``convert`` agree. Without either a changed time
        cannot be told from an edit and is reported (``TOUCHED``). ``deep`` also hashes the
        files whose size and time did not change, where a sha256 was recorded.
        """
        path = self.location(root)
        stat = path.stat()
        if stat.st_size != self.size:
            return f"its size changed ({self.size} -> {stat.st_size} bytes)"
        touched = stat.st_mtime_ns != self.mtime_ns
        if touched and self.partial and reread_same is not None:
            if not reread_same():
                return "the records the conversion read changed (read_digest)"
            touched = False
        if self.sha256 is None:
            return TOUCHED if touched else None
        if (touched or deep) and sha256(path) != self.sha256:
            return "its content changed (sha256)"
        return None


@dataclass(frozen=True)
class Provenance:
    """How one sequence file was made: everything the converter records at the root."""

    dataset: str
    split: str | None
    sequence: str
    toolkit_version: str
    created: str
    source_format: str
    source_root: str
    sources: tuple[Source, ...]
    parameters: dict[str, Any]
    topics: dict[str, Any]
    checksums: bool
    reader: str = ""
    read_digest: str | None = None
    gpr: dict[str, Any] = field(default_factory=dict)
    streams: tuple[str, ...] = ()
    heading_source: str = "reference"
    counts: dict[str, int] = field(default_factory=dict)
    warnings: tuple[str, ...] = ()
    history: tuple[str, ...] = ()

    @staticmethod
    def root_of(files: Sequence[Path]) -> Path:
        """The directory all ``files`` lie below: the source root recorded once."""
        resolved = [str(p.resolve()) for p in files]
        if not resolved:
            return Path("/")
        common = Path(os.path.commonpath(resolved))
        return common.parent if len(resolved) == 1 or common.is_file() else common

    @property
    def platform(self) -> Platform:
        """The platform the file was converted with (its geometry and sensor constants)."""
        try:
            return Platform.from_dict(self.parameters.get("platform", {}))
        except ConfigError as exc:
            raise DataError(f"attribute parameters is corrupt ({exc}); convert the sequence again") from None

    @property
    def sensor(self) -> GPRSensor:
        """The GPR description the file was converted with (trace length, sample interval, ...)."""
        try:
            return GPRSensor.from_dict({k: v for k, v in self.gpr.items() if k != "measured"}, "attribute gpr")
        except ConfigError as exc:
            raise DataError(f"{exc}; the attribute is corrupt: convert the sequence again") from None

    def to_attrs(self) -> dict[str, Any]:
        """The root attributes, self-describing ones included (JSON-able values)."""
        gpr = self.gpr
        others = [name for name in ("imu", "wheels", "odom") if name in self.streams]
        return {
            "title": f"{self.dataset} sequence {self.sequence}",
            "description": (
                f"One sequence of the {self.dataset} dataset converted from {self.source_format} logs by "
                f"marslgpr-data {self.toolkit_version}: GPR traces ({gpr.get('samples', '?')} samples "
                f"every {gpr.get('sample_interval_ns', '?')} ns, in mV, cleaned and stacked), "
                f"{', '.join(others) or 'no other sensor streams'} and reference poses, the poses interpolated "
                "onto every GPR stamp (aligned/). Each group and dataset has a description and units "
                "attribute; stamps are seconds since the Unix epoch."
            ),
            "format_document": FORMAT_DOCUMENT,
            "paper": PAPER,
            "dataset": self.dataset,
            "split": self.split or "",
            "sequence": self.sequence,
            "toolkit_version": self.toolkit_version,
            "created": self.created,
            "source_format": str(self.source_format),
            "source_root": self.source_root,
            "sources": [s.to_dict() for s in self.sources],
            "parameters": self.parameters,
            "topics": self.topics,
            "checksums": self.checksums,
            "reader": self.reader,
            "read_digest": self.read_digest or "",
            "gpr": self.gpr,
            "streams": list(self.streams),
            "heading_source": self.heading_source,
            "counts": self.counts,
            "warnings": list(self.warnings),
            "history": list(self.history),
        }

    @classmethod
    def from_attrs(cls, attrs: Mapping[str, Any], where: str | Path) -> Provenance:
        """The provenance of a file's decoded root attributes; ``DataError`` naming the first bad one."""

        def get(key: str, kind: type | tuple[type, ...], default: Any = None) -> Any:
            value = attrs.get(key, default)
            if not isinstance(value, kind):
                state = "missing" if key not in attrs else "corrupt"
                raise DataError(f"{where}: attribute {key} is {state}; convert the sequence again")
            return value

        raw_sources = get("sources", list)
        try:
            sources = tuple(
                Source(str(s["path"]), int(s["size"]), int(s["mtime_ns"]), s.get("sha256"), bool(s.get("partial")))
                for s in raw_sources
            )
        except (KeyError, TypeError, ValueError, AttributeError):
            raise DataError(f"{where}: attribute sources is corrupt; convert the sequence again") from None
        warnings = get("warnings", list, [])
        counts = get("counts", dict, {})
        return cls(
            dataset=get("dataset", str),
            split=get("split", str, "") or None,
            sequence=get("sequence", str),
            toolkit_version=str(get("toolkit_version", str, "")),
            created=str(get("created", str, "")),
            source_format=get("source_format", str, ""),
            source_root=get("source_root", str, ""),  # absent: written before it existed, paths absolute
            sources=sources,
            parameters=get("parameters", dict),
            topics=get("topics", dict),
            checksums=bool(get("checksums", (bool, int), False)),
            reader=get("reader", str, ""),  # absent: written before there were two read paths
            read_digest=get("read_digest", str, "") or None,
            gpr=get("gpr", dict),
            streams=tuple(str(s) for s in get("streams", list)),
            heading_source=get("heading_source", str),
            counts=counts,
            warnings=tuple(str(w) for w in warnings),
            history=tuple(str(h) for h in get("history", list, [])),
        )

    def _reread_same(self, reread: Reread | None) -> Callable[[], bool] | None:
        """Whether the bag still holds the records read (asked once, however many files).
        None for a file made with ``checksums``: its every source is compared by sha256."""
        if reread is None or self.read_digest is None or self.checksums:
            return None
        return functools.cache(lambda: reread() == self.read_digest)

    def source_changes(self, deep: bool = False, reread: Reread | None = None) -> list[tuple[Path, str]]:
        """(location, how) of each source that changed since conversion, or cannot be read; moved
        or deleted ones are skipped (nothing to compare with). ``reread``: see ``Source.change``."""
        changes = []
        same = self._reread_same(reread)
        for source in self.sources:
            path = source.location(self.source_root)
            if not path.exists():
                continue
            try:
                how = source.change(self.source_root, deep, same)
            except OSError as exc:
                how = f"it cannot be read ({exc.strerror or exc})"
            except DataError as exc:
                how = f"it cannot be read again ({exc})"
            if how is not None:
                changes.append((path, how))
        return changes

    def differences(self, other: Provenance, reread: Reread | None = None) -> list[str]:
        """What makes ``other`` (a conversion about to run) a different conversion from this one:
        empty if converting again would give the same file. A source whose only change is its
        modification time is compared by its identity (see ``Source.change``).

        A file made with ``checksums`` is not made again for a run without: it holds more."""
        found = [
            name
            for name, mine, theirs in (
                ("parameters", _json(self.parameters), _json(other.parameters)),
                ("topics", _json(self.topics), _json(other.topics)),
                ("source format", str(self.source_format), str(other.source_format)),
                ("checksums", self.checksums or not other.checksums, True),
                ("dataset", self.dataset, other.dataset),
                ("split", self.split, other.split),
            )
            if mine != theirs
        ]
        mine_sources = [s.location(self.source_root) for s in self.sources]
        theirs_sources = [s.location(other.source_root) for s in other.sources]
        if mine_sources != theirs_sources:
            found.append("source files")
        if found:  # already a different conversion: no source need be read to say so
            return found
        same = self._reread_same(reread)
        for recorded, now in zip(self.sources, other.sources, strict=True):
            if recorded.size != now.size or recorded.mtime_ns != now.mtime_ns:
                try:
                    changed = recorded.change(self.source_root, False, same) is not None
                except (OSError, DataError):
                    changed = True
                if changed:
                    found.append(f"source {now.path}")
        return found


def _json(value: Any) -> Any:
    """``value`` as it reads back from the file (tuples become lists, keys strings)."""
    return json.loads(json.dumps(value))
