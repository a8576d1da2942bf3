"""``upgrade``: rewrite sequence files of an older format version as the current one, in place.

Users delete their raw bags once converted, so an upgrade never needs them: it reads what the
file holds (``versions`` turns its record into today's), writes it through the one safe path
(``writer.write_sequence_file``: a temporary file, read back and checked, renamed, a new
``.sha256``), and adds a line to the file's ``history``. A file is refused, untouched, when it
is not intact: its ``.sha256`` does not match, or a dataset fails its checks. One without a
``.sha256`` is upgraded when every dataset passes (an upgrade killed mid-way leaves one).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from datetime import UTC, datetime
from enum import StrEnum
from pathlib import Path

from .. import __version__
from ..atomic import directory_lock
from ..errors import DataError
from .schema import FORMAT_VERSION, SequenceFile
from .validate import check_sidecar, sidecar, validate_file
from .writer import DESTINATION_LOCK, write_sequence_file


class UpgradeStatus(StrEnum):
    UPGRADED = "upgraded"
    CURRENT = "current"
    """Already the current version: left as it is."""
    REFUSED = "refused"
    """Not intact, or not readable: left as it is; ``UpgradeResult.reason`` says why."""


@dataclass(frozen=True)
class UpgradeResult:
    path: Path
    status: UpgradeStatus
    version: int | None = None
    """The version the file had."""
    reason: str = ""


def upgrade_file(path: Path, dry_run: bool = False) -> UpgradeResult:
    """Upgrade one file (``dry_run``: only say what would be done); never raises for a bad file."""
    try:
        with SequenceFile(path) as f:
            version = f.format_version
    except DataError as exc:
        return UpgradeResult(path, UpgradeStatus.REFUSED, None, str(exc))
    if version == FORMAT_VERSION:
        return UpgradeResult(path, UpgradeStatus.CURRENT, version)
    # A file without its .sha256 is accepted when every check passes: the writer removes the old
    # .sha256 before renaming the new file into place, so an upgrade killed there leaves one.
    sidecar_problems = [] if not sidecar(path).exists() else check_sidecar(path)
    problems = sidecar_problems or validate_file(path, check_sources=False, with_sidecar=False)
    if problems:
        return UpgradeResult(path, UpgradeStatus.REFUSED, version, f"{problems[0]} (nothing was changed)")
    note = "" if sidecar(path).exists() else f"it had no {sidecar(path).name}; every dataset checked"
    if dry_run:
        return UpgradeResult(path, UpgradeStatus.UPGRADED, version, note or "would be upgraded (dry run)")
    try:
        with SequenceFile(path) as f:
            made = f.provenance
            arrays = {name: f.read(name) for name in f.datasets()}
    except DataError as exc:
        return UpgradeResult(path, UpgradeStatus.REFUSED, version, str(exc))
    when = datetime.now(UTC).isoformat(timespec="seconds")
    line = f"{when}: upgraded from format version {version} to {FORMAT_VERSION} by marslgpr-data {__version__}"
    write_sequence_file(made.sequence, path, arrays, replace(made, history=(*made.history, line)))
    return UpgradeResult(path, UpgradeStatus.UPGRADED, version, note)


def upgrade(paths: list[Path], dry_run: bool = False, on_result=None) -> list[UpgradeResult]:  # type: ignore[no-untyped-def]
    """Upgrade every file of ``paths``, holding each directory's lock (no ``convert`` writes
    there meanwhile: ``BusyError`` if one does)."""
    results = []
    for directory in dict.fromkeys(p.parent for p in paths):
        with directory_lock(directory, DESTINATION_LOCK, "upgrade"):
            for path in (p for p in paths if p.parent == directory):
                result = upgrade_file(path, dry_run)
                results.append(result)
                if on_result is not None:
                    on_result(result)
    return results
