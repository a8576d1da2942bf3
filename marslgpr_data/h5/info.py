"""A summary of one converted sequence file: what ``marslgpr-data info`` prints."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import DataError
from .schema import SequenceFile

STREAMS = ("gpr", "gpr/raw", "gpr/messages", "imu", "wheels", "odom", "reference")
PROVENANCE = {"counts": dict, "parameters": dict, "warnings": list, "sources": list}
"""The JSON attributes ``info`` prints, and what each decodes to."""


@dataclass(frozen=True)
class StreamSummary:
    name: str
    count: int
    start: float
    end: float

    @property
    def rate_hz(self) -> float:
        span = self.end - self.start
        return (self.count - 1) / span if self.count > 1 and span > 0 else float("nan")


@dataclass(frozen=True)
class FileSummary:
    path: Path
    sequence: str
    attrs: dict[str, Any]
    streams: list[StreamSummary]
    coverage: float
    """Share of GPR traces the reference covers."""
    keeps_raw: bool


def _check_provenance(path: str | Path, attrs: dict[str, Any]) -> None:
    """Refuse attributes that are not what the converter writes: strings have no checksum in HDF5."""
    bad = [key for key, kind in PROVENANCE.items() if key in attrs and not isinstance(attrs[key], kind)]
    sources = attrs.get("sources", [])
    if not bad and not all(isinstance(s, dict) and "path" in s and isinstance(s.get("size"), int) for s in sources):
        bad.append("sources")
    if bad:
        raise DataError(f"{path}: attribute {bad[0]} is corrupt; convert the sequence again")


def summarize(path: str | Path) -> FileSummary:
    """What the file holds; ``DataError`` if any part of it that is read is corrupt."""
    with SequenceFile(path) as f:
        attrs = f.attrs
        _check_provenance(path, attrs)
        streams = []
        for name in STREAMS:
            stamps = f.read(f"{name}/stamps") if f.has(f"{name}/stamps") else np.empty(0)
            if stamps.size:
                streams.append(StreamSummary(name, int(stamps.size), float(stamps[0]), float(stamps[-1])))
            else:
                streams.append(StreamSummary(name, 0, float("nan"), float("nan")))
        valid = f.read("aligned/valid")
        return FileSummary(
            path=Path(path),
            sequence=f.sequence,
            attrs=attrs,
            streams=streams,
            coverage=float(valid.mean()) if valid.size else 0.0,
            keeps_raw=f.has("gpr/raw/traces"),
        )
