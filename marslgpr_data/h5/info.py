"""A summary of one converted sequence file: what ``marslgpr-data info`` prints."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .schema import SequenceFile

STREAMS = ("gpr", "gpr/raw", "gpr/messages", "imu", "wheels", "odom", "reference")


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


def summarize(path: str | Path) -> FileSummary:
    with SequenceFile(path) as f:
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
            attrs=f.attrs,
            streams=streams,
            coverage=float(valid.mean()) if valid.size else 0.0,
            keeps_raw=f.has("gpr/raw/traces"),
        )
