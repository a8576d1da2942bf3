"""Find the sequences under a source path, and the logs each one has in which formats.

A sequence is a directory holding something named after it (``<name>/ros1/<name>.bag``,
``<name>/<name>_poses.txt``, a ROS2 bag directory ``<name>/`` with ``metadata.yaml``, ...), or a
loose bag file (``<name>.bag``, split ``<name>_0.bag`` ``<name>_1.bag``, ``<name>.mcap``), or a
CMU-GPR folder (one holding ``gpr_meas.csv``) or archive (a ``.zip`` holding one). A CMU-GPR
folder or archive named like the dataset's archives (``...-cmu-gpr``) belongs to the directory
it lies in (``A.0/1613063428-0-gates_g-cmu-gpr.zip`` is sequence ``A.0``). SRC is either one
sequence or a directory of them.

When a sequence is present in several formats it is converted once, from the first format of
``SOURCE_PREFERENCE`` it has (or the one ``fmt`` names).
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field, replace
from pathlib import Path

from ..bags.cmu_gpr import CMU_GPR_FILES, find_cmu_gpr
from ..bags.formats import CMU_GPR, CMU_GPR_ZIP, FILE_SUFFIXES, FORMAT_PREFERENCE, SOURCE_PREFERENCE, ros2_storage
from ..errors import DataError, UsageError
from ..topics import TopicMap
from .cmu import CmuGprSource
from .raw import LogSource
from .ros import RosSource

FORMAT_DIRS = {*FORMAT_PREFERENCE, "ros2", "bags", "bag", CMU_GPR}
"""Directory names that say how a sequence is stored, never which sequence it is."""
_SPLIT = re.compile(r"^(?P<name>.+?)(?:_\d+)?$")
_MAX_DEPTH = 3
_CMU_GPR_CSV = CMU_GPR_FILES["gpr"][0]


@dataclass
class FoundSequence:
    """One sequence under SRC: its log in each format found, and its pose file (bags)."""

    name: str
    sources: dict[str, LogSource] = field(default_factory=dict)
    pose_file: Path | None = None

    def pick(self, fmt: str | None = None, log_format: str | None = None) -> LogSource:
        """The log to read: of format ``fmt``, else the first of ``SOURCE_PREFERENCE`` it has (of
        the kind ``log_format`` names, ``ros`` or ``cmu-gpr``, when a description is given)."""
        if fmt is not None:
            if fmt not in self.sources:
                have = ", ".join(self.sources) or "none"
                raise UsageError(f"sequence {self.name} has no {fmt} log (it has {have}); pick one of those")
            return self._with_poses(self.sources[fmt])
        kinds = {"ros": FORMAT_PREFERENCE, "cmu-gpr": (CMU_GPR, CMU_GPR_ZIP)}.get(log_format or "", SOURCE_PREFERENCE)
        for candidate in kinds:
            if candidate in self.sources:
                return self._with_poses(self.sources[candidate])
        for candidate in SOURCE_PREFERENCE:  # none of that kind: the caller says it does not fit
            if candidate in self.sources:
                return self._with_poses(self.sources[candidate])
        raise UsageError(f"sequence {self.name} has no log")

    def _with_poses(self, source: LogSource) -> LogSource:
        if isinstance(source, RosSource):
            return replace(source, pose_file=self.pose_file, sequence=self.name)
        return source


def _ros2_format(bag_dir: Path) -> str:
    return ros2_storage((bag_dir / "metadata.yaml").read_text(encoding="utf-8", errors="replace"))


def _cmu_gpr_named(path: Path) -> bool:
    """Named like the dataset's archives (``...-cmu-gpr.zip``) or their extracted folders."""
    return path.name.removesuffix(".zip").endswith(CMU_GPR)


def _sequence_name(path: Path) -> str:
    """A log's sequence name: a bag's stem without a split suffix (``NAME_0.bag``, ``NAME_0.mcap``).
    A CMU-GPR archive (or extracted folder) named like the dataset's takes the name of the
    directory it lies in, when it is the only one of its kind there."""
    if _cmu_gpr_named(path) and path.parent.name:
        siblings = [p for p in path.parent.iterdir() if _cmu_gpr_named(p) and p.is_dir() == path.is_dir()]
        if len(siblings) == 1:
            return path.parent.name
    if path.is_dir():
        return path.name
    match = _SPLIT.match(path.stem)
    return match.group("name") if match else path.stem


def _is_cmu_gpr_zip(path: Path) -> bool:
    """A zip holding a CMU-GPR sequence, or one named like the dataset's archives (a damaged one
    then fails its own sequence when read, with the reason)."""
    if path.suffix.lower() != ".zip":
        return False
    try:
        return find_cmu_gpr(path) is not None
    except DataError:
        return _cmu_gpr_named(path)


def _split_index(path: Path) -> int:
    """Part number of a split bag file (``NAME_3.bag`` is 3; an unsplit one is 0)."""
    tail = path.stem.rsplit("_", 1)
    return int(tail[1]) if len(tail) == 2 and tail[1].isdigit() else 0


def _scan(directory: Path, depth: int = 0) -> list[tuple[str, str, Path]]:
    """(bag name, format, path) of every bag below ``directory``."""
    found: list[tuple[str, str, Path]] = []
    if (directory / "metadata.yaml").is_file():
        return [(directory.name, _ros2_format(directory), directory)]
    if (directory / _CMU_GPR_CSV).is_file():
        return [(_sequence_name(directory), CMU_GPR, directory)]
    try:
        entries = sorted(directory.iterdir())
    except OSError:
        return found
    for entry in entries:
        if entry.name.startswith(".") or entry.name.endswith(".orig.bag"):  # `rosbag reindex` backups
            continue
        if entry.is_dir() and depth < _MAX_DEPTH:
            found.extend(_scan(entry, depth + 1))
        elif entry.suffix in FILE_SUFFIXES:
            found.append((_sequence_name(entry), FILE_SUFFIXES[entry.suffix], entry))
        elif _is_cmu_gpr_zip(entry):
            found.append((_sequence_name(entry), CMU_GPR_ZIP, entry))
    return found


def _owner(src: Path, path: Path, bag_name: str) -> str:
    """The sequence a bag below ``src`` belongs to: a directory named like the bag, else the
    top-level directory it sits in (unless that is a format directory), else its own name."""
    folders = path.relative_to(src).parts[:-1]
    if not folders or bag_name in folders or folders[0] in FORMAT_DIRS:
        return bag_name
    return folders[0]


def _collect(found: list[tuple[str, str, Path]], owner_of) -> dict[str, FoundSequence]:  # type: ignore[no-untyped-def]
    """Group logs into sequences. Of several ROS1 bag sets in one sequence, the one named after
    it is taken (split parts in part order); a set that cannot be chosen is an error."""
    groups: dict[str, dict[str, dict[str, list[Path]]]] = {}
    for name, fmt, path in found:
        owner = owner_of(path, name)
        groups.setdefault(owner, {}).setdefault(fmt, {}).setdefault(name, []).append(path)
    sequences: dict[str, FoundSequence] = {}
    for owner, formats in groups.items():
        seq = sequences[owner] = FoundSequence(owner)
        for fmt, sets in formats.items():
            chosen = sets.get(owner) or (next(iter(sets.values())) if len(sets) == 1 else None)
            if chosen is None:
                raise UsageError(
                    f"sequence {owner}: several {fmt} bags ({', '.join(sorted(sets))}) and none named {owner}; "
                    "convert one of them directly"
                )
            seq.sources[fmt] = _source(fmt, chosen)
    return sequences


def _source(fmt: str, paths: list[Path]) -> LogSource:
    if fmt in (CMU_GPR, CMU_GPR_ZIP):
        if len(paths) > 1:
            raise UsageError(
                f"several CMU-GPR {'archives' if fmt == CMU_GPR_ZIP else 'folders'} for one sequence "
                f"({', '.join(map(str, paths))}); put each in a directory of its own, named after its sequence"
            )
        return CmuGprSource(paths[0])
    # Split files are read together in part order; a bag directory stands alone.
    parts = tuple(sorted(paths, key=_split_index)) if all(p.is_file() for p in paths) else (paths[0],)
    return RosSource(fmt, parts)


def _find_pose_file(name: str, near: list[Path], far: list[Path], topics: TopicMap) -> Path | None:
    """The pose file in (or one level below) the sequence's own directories, else right in one
    of the ``far`` directories around them (never in a sibling's subdirectory)."""
    filename = topics.reference_path(name)
    candidates = [c for place in near for c in [place / filename, *sorted(place.glob(f"*/{filename}"))]]
    for candidate in [*candidates, *(place / filename for place in far)]:
        if candidate.is_file():
            return candidate
    return None


def _file_format(path: Path) -> str:
    fmt = FILE_SUFFIXES.get(path.suffix)
    if fmt is None and _is_cmu_gpr_zip(path):
        return CMU_GPR_ZIP
    if fmt is None:
        raise UsageError(
            f"{path}: not a log this toolkit reads (.bag, .mcap, .db3, a ROS2 bag directory, a CMU-GPR folder or .zip)"
        )
    return fmt


def find_sequences(src: Path, topics: TopicMap, names: list[str] | None = None) -> list[FoundSequence]:
    """Every sequence under ``src`` (or ``src`` itself), optionally only those in ``names``."""
    if not src.exists():
        raise UsageError(f"{src}: no such file or directory")
    if src.is_file():
        found = [(_sequence_name(src), _file_format(src), src)]
        single: str | None = found[0][0]
        home = src.parent
    else:
        found = _scan(src)
        is_one = (src / "metadata.yaml").is_file() or (src / _CMU_GPR_CSV).is_file()
        is_one = is_one or any(n == src.name for n, _, _ in found)
        single = (_sequence_name(src) if (src / _CMU_GPR_CSV).is_file() else src.name) if is_one else None
        home = src
    if single is not None:
        sequences = _collect(found, lambda path, name: single)
    else:
        sequences = _collect(found, lambda path, name: _owner(src, path, name))
    for seq in sequences.values():
        if topics.reference_file is None or not any(isinstance(v, RosSource) for v in seq.sources.values()):
            continue  # a CMU-GPR log carries its reference
        if single is not None:
            # A lone bag's pose file may sit a level or two up, beside the format directories.
            near, far = [home], list(home.parents)[:2]
        else:
            first = seq.pick().files()[0]
            near = [src / seq.name, *[p for p in first.parents if src in p.parents][:3]]
            far = [src, *list(src.parents)[:2]]
        seq.pose_file = _find_pose_file(seq.name, near, far, topics)
    if names:
        unknown = [n for n in names if n not in sequences]
        if unknown:
            raise UsageError(
                f"{src}: no sequence {', '.join(unknown)}; it has {', '.join(sorted(sequences)) or 'none'}"
            )
        return [sequences[n] for n in names]
    if not sequences:
        raise UsageError(
            f"{src}: no logs found (.bag, .mcap, .db3, ROS2 bag directories, CMU-GPR folders or .zip archives)"
        )
    return [sequences[n] for n in sorted(sequences)]
