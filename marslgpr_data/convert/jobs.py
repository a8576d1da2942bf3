"""What a conversion is asked to do and what came of it: plain data, cheap to import and pickle."""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from datetime import UTC, datetime
from enum import StrEnum
from pathlib import Path
from typing import Any

from .. import __version__
from ..bags.formats import FILE_SUFFIXES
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
    checksums: bool = False
    """Hash every byte of every source, a bag's images included, and read the bag by the
    library's path, which checks each chunk's CRC where the format has one. Without it a bag is
    read through its index where it can be, and identified by its size, time, the digest of the
    records read and the sha256 ``download`` verified (see ``sequence._SourceHasher``)."""
    allow_partial: bool = False
    """Convert what can be read of a damaged bag (messages lost are recorded as warnings)."""
    reader: str = "auto"
    """How to read a bag (``bags.reader.READERS``): ``auto``, or ``library`` to force rosbags'
    reader. Either gives the same file; ``checksums`` implies ``library``."""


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
    reader: str = ""
    """How the log was read (``RawStreams.reader``): ``index``, ``library`` (and why), ``csv``."""


def recorded_parameters(job: ConvertJob) -> dict[str, Any]:
    """The parameters as the file records them: an override equal to the rig's own value is
    recorded as none (so asking for the description's stack is the same conversion)."""
    bound, stack = job.topics.gpr.overriding(job.params.gpr_bound_mv, job.params.stack)
    return replace(job.params, gpr_bound_mv=bound, stack=stack).to_dict()


def provenance(job: ConvertJob) -> Provenance:
    """What a file converted by ``job`` records of its making, before the conversion's own
    counts, warnings and source sha256: sources (size, time, read in part or whole),
    parameters, topics."""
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
        sources=tuple(Source.of(p, root, partial=read_in_part(p)) for p in files),
        parameters=recorded_parameters(job),
        topics=job.topics.to_dict(),
        checksums=job.checksums,
    )


def read_in_part(path: Path) -> bool:
    """A bag's storage file: read only where the wanted messages are, never hashed by default."""
    return path.suffix in FILE_SUFFIXES
