"""Find the sequences under a source path, and the bags each one has in which formats.

A sequence is a directory holding something named after it (``<name>/ros1/<name>.bag``,
``<name>/<name>_poses.txt``, a ROS2 bag directory ``<name>/`` with ``metadata.yaml``, ...), or a
loose bag file (``<name>.bag``, split ``<name>_0.bag`` ``<name>_1.bag``, ``<name>.mcap``).
SRC is either one sequence or a directory of them.

When a sequence is present in several formats it is converted once, from the first format of
``FORMAT_PREFERENCE`` it has (or the one ``--format`` names). SQLite storage comes first because
it indexes messages by topic, so the converter reads the GPR, IMU and wheel rows without
touching the camera images that make up most of a bag; ROS1 and MCAP interleave them in chunks.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path

from ..errors import UsageError
from ..topics import TopicMap

FORMAT_PREFERENCE = ("ros2-sqlite", "ros1", "ros2-mcap", "mcap")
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
                raise UsageError(f"sequence {self.name} has no {fmt} bag (it has {have}); drop --format or pick one")
            return self.bags[fmt]
        for candidate in FORMAT_PREFERENCE:
            if candidate in self.bags:
                return self.bags[candidate]
        raise UsageError(f"sequence {self.name} has no bag")


def _ros2_format(bag_dir: Path) -> str:
    text = (bag_dir / "metadata.yaml").read_text(encoding="utf-8", errors="replace")
    return "ros2-mcap" if re.search(r"storage_identifier:\s*['\"]?mcap", text) else "ros2-sqlite"


def _sequence_name(path: Path) -> str:
    stem = path.name if path.is_dir() else path.stem
    match = _SPLIT.match(stem)
    return match.group("name") if match and path.suffix == ".bag" else stem


def _scan(directory: Path, depth: int = 0) -> list[tuple[str, str, Path]]:
    """(sequence name, format, path) of every bag below ``directory``."""
    found: list[tuple[str, str, Path]] = []
    if (directory / "metadata.yaml").is_file():
        return [(directory.name, _ros2_format(directory), directory)]
    try:
        entries = sorted(directory.iterdir())
    except OSError:
        return found
    for entry in entries:
        if entry.name.startswith("."):
            continue
        if entry.is_dir() and depth < _MAX_DEPTH:
            found.extend(_scan(entry, depth + 1))
        elif entry.suffix == ".bag":
            found.append((_sequence_name(entry), "ros1", entry))
        elif entry.suffix == ".mcap":
            found.append((entry.stem, "mcap", entry))
        elif entry.suffix == ".db3" and not (entry.parent / "metadata.yaml").exists():
            found.append((entry.stem, "ros2-sqlite", entry))
    return found


def _add(sequences: dict[str, SequenceSource], name: str, fmt: str, path: Path) -> None:
    seq = sequences.setdefault(name, SequenceSource(name))
    if fmt in seq.bags and fmt == "ros1":
        seq.bags[fmt] = BagSource(fmt, (*seq.bags[fmt].paths, path))
    elif fmt not in seq.bags:
        seq.bags[fmt] = BagSource(fmt, (path,))


def _find_pose_file(name: str, places: list[Path], topics: TopicMap) -> Path | None:
    filename = topics.reference_path(name)
    for place in places:
        for candidate in [place / filename, *sorted(place.glob(f"*/{filename}"))]:
            if candidate.is_file():
                return candidate
    return None


def _file_format(path: Path) -> str:
    fmt = {".bag": "ros1", ".mcap": "mcap", ".db3": "ros2-sqlite"}.get(path.suffix)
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
    sequences: dict[str, SequenceSource] = {}
    for name, fmt, path in found:
        if single is None:  # SRC holds sequences: the top-level entry a bag sits in names it
            top = src / path.relative_to(src).parts[0]
            name = top.name if top.is_dir() else name
        _add(sequences, single or name, fmt, path)
    for seq in sequences.values():
        # A lone bag's pose file may sit a level or two up, beside the format directories.
        places = [home, *list(home.parents)[:2]] if single else [home / seq.name, home]
        seq.pose_file = _find_pose_file(seq.name, places, topics)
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
