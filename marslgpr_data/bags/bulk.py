"""Decode many messages of one type at once with numpy, where their layout is fixed.

The messages the converter keeps (GPR traces, IMU samples, joint states, odometry) have the
same layout message after message: the same frame id, the same number of samples, the same
joint names. Of such a group the layout is worked out once, from the first message and the
type's definition in the typestore (``layout``), and every numeric field the caller wants is
then one strided view of the group's bytes (``decode``), instead of a Python object per message.

A group is decoded in bulk only if every message has the length and the structure (every
string's and sequence's length, every string's bytes) of the first; the rest, and any type
this does not know, is left to the caller's generic path (``None``). Values are the bytes the
generic deserializer reads, in the dtype it reads them as, so both give the same arrays.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from rosbags.typesys.store import Nodetype, Typestore

SIZES = {
    "bool": 1,
    "byte": 1,
    "char": 1,
    "int8": 1,
    "uint8": 1,
    "octet": 1,
    "int16": 2,
    "uint16": 2,
    "int32": 4,
    "uint32": 4,
    "float32": 4,
    "int64": 8,
    "uint64": 8,
    "float64": 8,
}
DTYPES = {"bool": "u1", "byte": "i1", "char": "u1", "octet": "u1", "int8": "i1", "uint8": "u1"}
"""As rosbags reads them: ``byte`` is signed (numpy.byte), ``char`` unsigned."""
CDR_HEADER = 4
"""A CDR message starts with its 4-byte encapsulation header; alignment counts from after it."""


class _NotFixed(Exception):
    """The message does not parse as its type (a damaged message, an unknown type)."""


@dataclass(frozen=True)
class Leaf:
    """A numeric field of the layout: where it starts, its dtype and how many values (1 for a
    scalar, the length of an array or sequence)."""

    offset: int
    dtype: np.dtype
    count: int
    sequence: bool
    """An array or sequence (even of one value), not a scalar field."""


@dataclass
class Layout:
    """Where each field of one message lies, and the byte ranges that fix its structure."""

    size: int
    leaves: dict[str, Leaf] = field(default_factory=dict)
    strings: dict[str, bytes] = field(default_factory=dict)
    structure: list[tuple[int, int]] = field(default_factory=list)
    """(start, stop) of every length field and string: equal bytes there mean the same layout."""


class _Walker:
    def __init__(self, store: Typestore, data: bytes, cdr: bool) -> None:
        self.store, self.data, self.cdr = store, data, cdr
        self.base = CDR_HEADER if cdr else 0
        self.at = self.base
        self.layout = Layout(len(data))

    def _align(self, size: int) -> None:
        if self.cdr and size > 1:
            self.at += -(self.at - self.base) % size

    def _count(self) -> int:
        self._align(4)
        if self.at + 4 > len(self.data):
            raise _NotFixed
        value = int.from_bytes(self.data[self.at : self.at + 4], "little")
        self.layout.structure.append((self.at, self.at + 4))
        self.at += 4
        return value

    def _string(self, path: str) -> None:
        n = self._count()
        if self.at + n > len(self.data):
            raise _NotFixed
        text = self.data[self.at : self.at + n]
        self.layout.strings[path] = text[:-1] if self.cdr and text.endswith(b"\0") else text
        self.layout.structure.append((self.at, self.at + n))
        self.at += n

    def _numbers(self, path: str, name: str, count: int, sequence: bool) -> None:
        size = SIZES.get(name)
        if size is None:
            raise _NotFixed
        if count:  # an empty sequence has no element to align
            self._align(size)
        if self.at + size * count > len(self.data):
            raise _NotFixed
        dtype = np.dtype(DTYPES.get(name, f"<{name[0] if name[0] in 'iu' else 'f'}{size}"))
        self.layout.leaves[path] = Leaf(self.at, dtype, count, sequence)
        self.at += size * count

    def message(self, msgtype: str, path: str) -> None:
        try:
            _, fields = self.store.fielddefs[msgtype]
        except KeyError:
            raise _NotFixed from None
        if not fields and self.cdr:  # an empty message is one byte in CDR
            self.at += 1
        for name, (kind, detail) in fields:
            self.node(f"{path}{name}", kind, detail)

    def node(self, path: str, kind: Nodetype, detail: object) -> None:
        if kind == Nodetype.NAME:
            self.message(str(detail), f"{path}.")
        elif kind == Nodetype.BASE:
            name = detail[0]  # type: ignore[index]
            if name == "string":
                self._string(path)
            else:
                self._numbers(path, name, 1, False)
        elif kind in (Nodetype.ARRAY, Nodetype.SEQUENCE):
            (inner_kind, inner), length = detail  # type: ignore[misc]
            n = length if kind == Nodetype.ARRAY else self._count()
            if inner_kind == Nodetype.BASE and inner[0] != "string":
                self._numbers(path, inner[0], n, True)
            else:
                for i in range(n):
                    self.node(f"{path}[{i}]", inner_kind, inner)
        else:
            raise _NotFixed


def layout(store: Typestore, msgtype: str, data: bytes | memoryview, cdr: bool) -> Layout | None:
    """The layout of ``data``, one serialized ``msgtype``; None if it does not parse as one."""
    walker = _Walker(store, bytes(data), cdr)
    try:
        walker.message(msgtype, "")
    except _NotFixed:
        return None
    if walker.at > len(data) or (not cdr and walker.at != len(data)):
        return None  # CDR may end in padding; ROS1 never does
    return walker.layout


@dataclass(frozen=True)
class Group:
    """Messages of one layout, as a (messages, bytes) array, and that layout."""

    rows: np.ndarray
    layout: Layout
    indexes: np.ndarray
    """Which of the messages given these are."""

    def column(self, path: str) -> np.ndarray:
        """The values of field ``path`` (``orientation.x``, ``trace``): (n,) or (n, count)."""
        leaf = self.layout.leaves[path]
        width = leaf.dtype.itemsize * leaf.count
        values = self.rows[:, leaf.offset : leaf.offset + width].copy().view(leaf.dtype)
        return values[:, 0] if leaf.count == 1 and values.ndim == 2 else values

    def has(self, path: str) -> bool:
        return path in self.layout.leaves


def groups(
    store: Typestore, msgtype: str, messages: Sequence[bytes | memoryview], cdr: bool
) -> tuple[list[Group], list[int]]:
    """``messages`` split into groups of one fixed layout each, and the indexes of those left
    over (a layout of their own that appears once, or no layout: the generic path's)."""
    by_size: dict[int, list[int]] = {}
    for i, data in enumerate(messages):
        by_size.setdefault(len(data), []).append(i)
    found: list[Group] = []
    rest: list[int] = []
    for size, members in by_size.items():
        first = layout(store, msgtype, messages[members[0]], cdr)
        if first is None or len(members) < 2:
            rest.extend(members)
            continue
        rows = np.frombuffer(b"".join(messages[i] for i in members), dtype=np.uint8).reshape(len(members), size)
        same = np.ones(len(members), dtype=bool)
        for start, stop in first.structure:
            same &= (rows[:, start:stop] == rows[0, start:stop]).all(axis=1)
        index = np.asarray(members)
        if same.all():
            found.append(Group(rows, first, index))
        else:
            found.append(Group(rows[same], first, index[same]))
            rest.extend(int(i) for i in index[~same])
    return found, sorted(rest)
