"""A summary of one converted sequence file: what ``marslgpr-data info`` prints.

``summarize`` returns data; ``FileSummary.to_dict`` is the same as plain JSON-ready values
(what ``info --json`` prints). Formatting it for people is the command line's job.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from datetime import UTC, datetime, timedelta
from pathlib import Path
from typing import Any

import numpy as np

from .attributes import Provenance
from .schema import SequenceFile

STREAMS = ("gpr", "gpr/raw", "gpr/messages", "imu", "wheels", "odom", "reference")


def utc_time(stamp: float) -> str | None:
    """Seconds since the Unix epoch as ISO 8601 UTC to the millisecond (``2024-01-12T17:01:44.123Z``);
    None for NaN (an empty stream)."""
    if not math.isfinite(stamp):
        return None
    ms = round(stamp * 1000)  # rounded as the epoch column prints it, not truncated
    moment = datetime.fromtimestamp(ms // 1000, UTC) + timedelta(milliseconds=ms % 1000)
    return moment.isoformat(timespec="milliseconds").replace("+00:00", "Z")


def _number(value: float) -> float | None:
    """NaN, which JSON has no spelling for, as None."""
    return value if math.isfinite(value) else None


@dataclass(frozen=True)
class StreamSummary:
    name: str
    count: int
    start: float
    """First stamp, seconds since the Unix epoch (NaN if the stream is empty)."""
    end: float

    @property
    def rate_hz(self) -> float:
        span = self.end - self.start
        return (self.count - 1) / span if self.count > 1 and span > 0 else float("nan")

    @property
    def span_s(self) -> float:
        return self.end - self.start

    def to_dict(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "count": self.count,
            "start": _number(self.start),
            "start_utc": utc_time(self.start),
            "end": _number(self.end),
            "end_utc": utc_time(self.end),
            "span_s": _number(self.span_s),
            "rate_hz": _number(self.rate_hz),
        }


@dataclass(frozen=True)
class FileSummary:
    path: Path
    sequence: str
    attrs: dict[str, Any]
    provenance: Provenance
    """The attributes typed: sources (where they are now: ``location(source_root)``), parameters, counts."""
    streams: list[StreamSummary]
    coverage: float
    """Share of GPR traces the reference covers."""
    keeps_raw: bool

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON values: the path as a string, NaN as None, every attribute as decoded."""
        return {
            "path": str(self.path),
            "sequence": self.sequence,
            "coverage": self.coverage,
            "keeps_raw": self.keeps_raw,
            "streams": [s.to_dict() for s in self.streams],
            "attrs": self.attrs,
        }


def summarize(path: str | Path) -> FileSummary:
    """What the file holds; ``DataError`` if any part of it that is read is corrupt."""
    with SequenceFile(path) as f:
        attrs = f.attrs
        made = f.provenance  # refuses attributes that are not what the converter writes (no checksum on strings)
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
            provenance=made,
            streams=streams,
            coverage=float(valid.mean()) if valid.size else 0.0,
            keeps_raw=f.has("gpr/raw/traces"),
        )
