"""Find the sequences under a source path, and the bags each one has in which formats.

A sequence is a directory holding something named after it (``<name>/ros1/<name>.bag``,
``<name>/<name>_poses.txt``, a ROS2 bag directory ``<name>/`` with ``metadata.yaml``, ...), or a
loose bag file (``<name>.bag``, split ``<name>_0.bag`` ``<name>_1.bag``, ``<name>.mcap``).
SRC is either one sequence or a directory of them.

When a sequence is present in several formats it is converted once, from the first format of
``bags.formats.FORMAT_PREFERENCE`` it has (or the one ``fmt`` names).
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path

from ..bags.formats import FILE_SUFFIXES, FORMAT_PREFERENCE, BagFormat
from ..errors import UsageError
from ..topics import TopicMap

FORMAT_DIRS = {*FORMAT_PREFERENCE, "ros2", "bags", "bag"}
"""Directory names that say how a sequence is stored, never which sequence it is."""
_SPLIT = re.compile(r"^(?P<name>.+?)(?:_\d+)?$")
_MAX_DEPTH = 3


@dataclass(frozen=True)
class BagSource:
    format: str
    paths: tuple[Path, ...]

    def files(self) -> list[Path]:
        out: list[Path] = []
        for path in self.paths:
            out.extend([path] if path.is_file() else sorted(p for p in path.rglob("*") if p.is_file()))
        return out


@dataclass
class SequenceSource:
    name: str
    bags: dict[str, BagSource] = field(default_factory=dict)
    pose_file: Path | None = None

    def pick(self, fmt: str | None = None) -> BagSource:
        if fmt is not None:
            if fmt not in self.bags:
                have = ", ".join(self.bags) or "none"
                raise UsageError(f"sequence {self.name} has no {fmt} bag (it has {have}); pick one of those")
            return self.bags[fmt]
        for candidate in FORMAT_PREFERENCE:
            if candidate in self.bags:
                return self.bags[candidate]
        raise UsageError(f"sequence {self.name} has no bag")


def _ros2_format(bag_dir: Path) -> str:
    text = (bag_dir / "metadata.yaml").read_text(encoding="utf-8", errors="replace")
    mcap = re.search(r"storage_identifier:\s*['\"]?mcap", text)
    return BagFormat.ROS2_MCAP if mcap else BagFormat.ROS2_SQLITE


def _sequence_name(path: Path) -> str:
    """A bag's sequence name: its stem without a split suffix (``NAME_0.bag``, ``NAME_0.mcap``)."""
    if path.is_dir():
        return path.name
    match = _SPLIT.match(path.stem)
    return match.group("name") if match else path.stem


def _split_index(path: Path) -> int:
    """Part number of a split bag file (``NAME_3.bag`` is 3; an unsplit one is 0)."""
    tail = path.stem.rsplit("_", 1)
    return int(tail[1]) if len(tail) == 2 and tail[1].isdigit() else 0


def _scan(directory: Path, depth: int = 0) -> list[tuple[str, str, Path]]:
    """(bag name, format, path) of every bag below ``directory``."""
    found: list[tuple[str, str, Path]] = []
    if (directory / "metadata.yaml").is_file():
        return [(directory.name, _ros2_format(directory), directory)]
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
    return found


def _owner(src: Path, path: Path, bag_name: str) -> str:
    """The sequence a bag below ``src`` belongs to: a directory named like the bag, else the
    top-level directory it sits in (unless that is a format directory), else its own name."""
    folders = path.relative_to(src).parts[:-1]
    if not folders or bag_name in folders or folders[0] in FORMAT_DIRS:
        return bag_name
    return folders[0]


def _collect(found: list[tuple[str, str, Path]], owner_of) -> dict[str, SequenceSource]:  # type: ignore[no-untyped-def]
    """Group bags into sequences. Of several ROS1 bag sets in one sequence, the one named after
    it is taken (split parts in part order); a set that cannot be chosen is an error."""
    groups: dict[str, dict[str, dict[str, list[Path]]]] = {}
    for name, fmt, path in found:
        owner = owner_of(path, name)
        groups.setdefault(owner, {}).setdefault(fmt, {}).setdefault(name, []).append(path)
    sequences: dict[str, SequenceSource] = {}
    for owner, formats in groups.items():
        seq = sequences[owner] = SequenceSource(owner)
        for fmt, sets in formats.items():
            chosen = sets.get(owner) or (next(iter(sets.values())) if len(sets) == 1 else None)
            if chosen is None:
                raise UsageError(
                    f"sequence {owner}: several {fmt} bags ({', '.join(sorted(sets))}) and none named {owner}; "
                    "convert one of them directly"
                )
            # Split files are read together in part order; a bag directory stands alone.
            parts = tuple(sorted(chosen, key=_split_index)) if all(p.is_file() for p in chosen) else (chosen[0],)
            seq.bags[fmt] = BagSource(fmt, parts)
    return sequences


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
    if fmt is None:
        raise UsageError(f"{path}: not a bag (.bag, .mcap, .db3 or a ROS2 bag directory)")
    return fmt


def find_sequences(src: Path, topics: TopicMap, names: list[str] | None = None) -> list[SequenceSource]:
    """Every sequence under ``src`` (or ``src`` itself), optionally only those in ``names``."""
    if not src.exists():
        raise UsageError(f"{src}: no such file or directory")
    if src.is_file():
        found = [(_sequence_name(src), _file_format(src), src)]
        single: str | None = found[0][0]
        home = src.parent
    else:
        found = _scan(src)
        is_one = (src / "metadata.yaml").is_file() or any(n == src.name for n, _, _ in found)
        single, home = (src.name if is_one else None), src
    if single is not None:
        sequences = _collect(found, lambda path, name: single)
    else:
        sequences = _collect(found, lambda path, name: _owner(src, path, name))
    for seq in sequences.values():
        if single is not None:
            # A lone bag's pose file may sit a level or two up, beside the format directories.
            near, far = [home], list(home.parents)[:2]
        else:
            bag = seq.pick().paths[0]
            near = [src / seq.name, *[p for p in bag.parents if src in p.parents][:3]]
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
        raise UsageError(f"{src}: no bags found (.bag, .mcap, .db3 or ROS2 bag directories)")
    return [sequences[n] for n in sorted(sequences)]
