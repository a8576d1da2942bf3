"""What a conversion is asked to do and what came of it: plain data, cheap to import and pickle."""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from datetime import UTC, datetime
from enum import StrEnum
from pathlib import Path
from typing import Any

from .. import __version__
from ..h5.attributes import Provenance, Source
from ..topics import TopicMap
from .params import ConvertParams
from .raw import LogSource


@dataclass(frozen=True)
class ConvertJob:
    """Everything a worker needs to convert one sequence; paths only, no data."""

    name: str
    source: LogSource
    """The sequence's log (``ros.RosSource``, ``cmu.CmuGprSource``): what is read, and how."""
    output: Path
    params: ConvertParams
    topics: TopicMap
    """The rig's description: topics of the roles, and the sensors."""
    dataset: str = "marslgpr"
    split: str | None = None
    """train, test or None: from the manifest that lists the sequence (see ``catalogue``)."""
    checksums: bool = True
    """Record each source's sha256 (reads every byte of the log: a bag's images included)."""
    allow_partial: bool = False
    """Convert what can be read of a damaged bag (messages lost are recorded as warnings)."""


class ConvertStatus(StrEnum):
    CONVERTED = "converted"
    SKIPPED = "skipped"
    """An up-to-date output exists (same sources, source format, parameters and rig description)."""
    FAILED = "failed"
    """Nothing was written; ``ConvertResult.message`` says why."""


@dataclass
class ConvertResult:
    name: str
    status: ConvertStatus
    output: Path
    message: str = ""
    counts: dict[str, int] = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)
    seconds: float = 0.0


def recorded_parameters(job: ConvertJob) -> dict[str, Any]:
    """The parameters as the file records them: an override equal to the rig's own value is
    recorded as none (so asking for the description's stack is the same conversion)."""
    bound, stack = job.topics.gpr.overriding(job.params.gpr_bound_mv, job.params.stack)
    return replace(job.params, gpr_bound_mv=bound, stack=stack).to_dict()


def provenance(job: ConvertJob) -> Provenance:
    """What a file converted by ``job`` records of its making, before the conversion's own
    counts, warnings and source sha256: sources (size, time), parameters, topics."""
    files = job.source.files()
    root = Provenance.root_of(files)
    return Provenance(
        dataset=job.dataset,
        split=job.split,
        sequence=job.name,
        toolkit_version=__version__,
        created=datetime.now(UTC).isoformat(timespec="seconds"),
        source_format=str(job.source.format),
        source_root=str(root),
        sources=tuple(Source.of(p, root) for p in files),
        parameters=recorded_parameters(job),
        topics=job.topics.to_dict(),
        checksums=job.checksums,
    )
