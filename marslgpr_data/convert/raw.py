"""The seam between a log format and the pipeline: what a source yields for one sequence.

A source (``ros.RosSource`` for ROS bags, ``cmu.CmuGprSource`` for CMU-GPR CSV folders) reads
one sequence's log and returns ``RawStreams``: plain arrays in the log's own order and units,
nothing cleaned. Cleaning, alignment, the HDF5 writer, planning, skipping, the process pool
and Dask run on any source. A source is a small frozen dataclass of paths: a ``ConvertJob``
holding one pickles to a worker process or a Dask task.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Protocol

import numpy as np

if TYPE_CHECKING:
    from ..topics import TopicMap

Progress = Callable[[int, int], None]
"""Called with (records read so far, records in total)."""

IMU_COLUMNS = ("qx", "qy", "qz", "qw", "wx", "wy", "wz", "ax", "ay", "az")
ODOM_COLUMNS = ("x", "y", "z", "qx", "qy", "qz", "qw", "v", "omega")
POSE_COLUMNS = ("x", "y", "z", "qx", "qy", "qz", "qw")
"""A reference without orientation has only the first three."""


@dataclass(frozen=True)
class Rows:
    """One stream as the log holds it: a stamp (s) and a row of values per record, unsorted."""

    stamps: np.ndarray
    values: np.ndarray

    @classmethod
    def of(cls, stamps: list[float] | np.ndarray, values: list | np.ndarray, width: int) -> Rows:
        stamp_array = np.asarray(stamps, dtype=np.float64)
        return cls(stamp_array, np.asarray(values, dtype=np.float64).reshape(stamp_array.size, width))

    def __len__(self) -> int:
        return int(self.stamps.size)


@dataclass
class RawStreams:
    """Everything one pass over a sequence's log gives, before cleaning."""

    source: str
    """The log, as messages name it."""
    gpr_stamps: np.ndarray
    gpr_payloads: list[np.ndarray]
    """The samples of each GPR message (or CSV row), flat, in the sensor's units."""
    imu: Rows | None = None
    wheels: Rows | None = None
    """One column per joint of the wheel description (left side first), or one distance."""
    odom: Rows | None = None
    reference: Rows | None = None
    reference_source: str = ""
    """Where the reference came from (a pose file, a topic of the bag), as messages name it."""
    warnings: list[str] = field(default_factory=list)
    """What reading noticed: messages lost (only with ``allow_partial``), roles the log lacks."""
    counts: dict[str, int] = field(default_factory=dict)
    reader: str = ""
    """How the log was read: ``index`` or ``library`` for a bag (``bags.reader``), ``csv``."""
    read_digest: str | None = None
    """The sha256 of what the conversion read of a bag: every wanted message, in order."""


class LogSource(Protocol):
    """One sequence's log in one format."""

    @property
    def format(self) -> str: ...

    def files(self) -> list[Path]:
        """Every file the conversion reads (recorded, with size, time and sha256, in the output)."""
        ...

    def describe(self) -> str:
        """A few words for messages: ``the ros1 bag /x/a.bag and the poses /x/a_poses.txt``."""
        ...

    def read(
        self, topics: TopicMap, allow_partial: bool, progress: Progress | None, reader: str = "auto"
    ) -> RawStreams:
        """The sequence's streams; ``reader`` picks a bag's read path (``bags.reader.READERS``)."""
        ...
