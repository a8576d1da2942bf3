"""The root attributes of a sequence file: how it was made, and what a stranger needs to read it.

This module owns them as ``schema`` owns the datasets. The converter builds a ``Provenance``
and ``sequence_image`` writes it; every reader (``convert``'s skip check, ``validate``,
``info``, the loaders, the baselines) gets it back typed from ``SequenceFile.provenance``,
refused as a ``DataError`` when an attribute is not what the converter writes (HDF5 keeps
strings without a checksum). Source paths are stored relative to ``source_root``, recorded
once, so a file says where its bags were without spelling this machine's paths in each.
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping, Sequence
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
    "sources": "JSON list: each source file's path (relative to source_root), size, mtime_ns, sha256 or null",
    "parameters": "JSON: every conversion parameter, the platform's geometry and sensor constants included",
    "topics": "JSON: the rig's description as given: the topic of each role, its sensors, the reference pose file",
    "gpr": "JSON: the GPR description the conversion used, with what it measured from the data (listed in measured)",
    "streams": "JSON list: the stream groups it holds (gpr, reference; imu, wheels, odom when the log had them)",
    "heading_source": "what aligned/yaw comes from: reference (its orientation), imu (IMU yaw in the reference "
    "frame) or track (the direction of travel)",
    "checksums": "whether each source's sha256 was recorded",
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


@dataclass(frozen=True)
class Source:
    """One file a conversion read: its path (relative to the source root), size, time, sha256."""

    path: str
    size: int
    mtime_ns: int
    sha256: str | None = None

    @classmethod
    def of(cls, path: Path, root: Path, digest: str | None = None) -> Source:
        stat = path.stat()
        return cls(os.path.relpath(path.resolve(), root), stat.st_size, stat.st_mtime_ns, digest)

    def to_dict(self) -> dict[str, Any]:
        return {"path": self.path, "size": self.size, "mtime_ns": self.mtime_ns, "sha256": self.sha256}

    def location(self, root: str) -> Path:
        """Where it was; files written before ``source_root`` existed hold absolute paths."""
        return Path(root) / self.path

    def change(self, root: str, deep: bool) -> str | None:
        """How the file at its location differs from the record, or None if it does not.

        A different size is a change. A different modification time alone is not, when the
        content hashes to the recorded sha256 (``touch``, a copy that kept the bytes): such a
        file is hashed whenever a sha256 was recorded, so ``validate`` and a re-run of
        ``convert`` agree. Without a recorded sha256 a changed time cannot be told apart from
        an edit and is reported. ``deep`` also hashes files whose size and time did not change.
        """
        path = self.location(root)
        stat = path.stat()
        if stat.st_size != self.size:
            return f"its size changed ({self.size} -> {stat.st_size} bytes)"
        touched = stat.st_mtime_ns != self.mtime_ns
        if self.sha256 is None:
            return "its modification time changed and no sha256 was recorded to compare" if touched else None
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
                Source(str(s["path"]), int(s["size"]), int(s["mtime_ns"]), s.get("sha256")) for s in raw_sources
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
            gpr=get("gpr", dict),
            streams=tuple(str(s) for s in get("streams", list)),
            heading_source=get("heading_source", str),
            counts=counts,
            warnings=tuple(str(w) for w in warnings),
            history=tuple(str(h) for h in get("history", list, [])),
        )

    def source_changes(self, deep: bool = False) -> list[tuple[Path, str]]:
        """(location, how) of each source that changed since conversion, or cannot be read; moved
        or deleted ones are skipped (nothing to compare with)."""
        changes = []
        for source in self.sources:
            path = source.location(self.source_root)
            if not path.exists():
                continue
            try:
                how = source.change(self.source_root, deep)
            except OSError as exc:
                how = f"it cannot be read ({exc.strerror or exc})"
            if how is not None:
                changes.append((path, how))
        return changes

    def differences(self, other: Provenance, hash_touched: bool = False) -> list[str]:
        """What makes ``other`` (a conversion about to run) a different conversion from this one:
        empty if converting again would give the same file. ``hash_touched``: a source whose only
        change is its modification time is compared by sha256 (when one was recorded)."""
        found = [
            name
            for name, mine, theirs in (
                ("parameters", _json(self.parameters), _json(other.parameters)),
                ("topics", _json(self.topics), _json(other.topics)),
                ("source format", str(self.source_format), str(other.source_format)),
                ("checksums", self.checksums, other.checksums),
                ("dataset", self.dataset, other.dataset),
                ("split", self.split, other.split),
            )
            if mine != theirs
        ]
        mine_sources = [s.location(self.source_root) for s in self.sources]
        theirs_sources = [s.location(other.source_root) for s in other.sources]
        if mine_sources != theirs_sources:
            found.append("source files")
            return found
        for recorded, now in zip(self.sources, other.sources, strict=True):
            if recorded.size != now.size:
                found.append(f"source {now.path}")
            elif recorded.mtime_ns != now.mtime_ns:
                same = hash_touched and recorded.sha256 is not None
                same = same and sha256(recorded.location(self.source_root)) == recorded.sha256
                if not same:
                    found.append(f"source {now.path}")
        return found


def _json(value: Any) -> Any:
    """``value`` as it reads back from the file (tuples become lists, keys strings)."""
    return json.loads(json.dumps(value))
