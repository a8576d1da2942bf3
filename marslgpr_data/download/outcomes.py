"""What became of each file in a download or a verification: its status, its outcome, the summary."""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import StrEnum


class FileStatus(StrEnum):
    """What became of a file in a download or a verification."""

    DOWNLOADED = "downloaded"
    RESUMED = "resumed"
    SKIPPED = "skipped"
    """Present and verified: not fetched again."""
    FAILED = "failed"
    MISSING = "missing"
    CORRUPT = "corrupt"
    OK = "ok"
    """Verified on disk (``verify``)."""
    UNPUBLISHED = "unpublished"
    """The manifest does not list what it takes to fetch it (a URL, a size, a sha256)."""


FAILURES = frozenset({FileStatus.FAILED, FileStatus.MISSING, FileStatus.CORRUPT, FileStatus.UNPUBLISHED})


@dataclass
class FileOutcome:
    path: str
    status: FileStatus
    message: str = ""
    size: int = 0
    crc_only: bool = False
    """Checked by its size and its zip members' CRCs only: no sha256 is published for it."""


@dataclass
class Summary:
    outcomes: list[FileOutcome] = field(default_factory=list)

    def count(self, *statuses: FileStatus | str) -> int:
        return sum(o.status in statuses for o in self.outcomes)

    @property
    def failed(self) -> list[FileOutcome]:
        return [o for o in self.outcomes if o.status in FAILURES]

    @property
    def crc_only(self) -> list[FileOutcome]:
        """The files accepted without a sha256 (by size and CRC only)."""
        return [o for o in self.outcomes if o.crc_only and o.status not in FAILURES]
