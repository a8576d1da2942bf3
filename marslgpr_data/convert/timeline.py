"""Stamps: put a stream in time order and drop repeats, counting what was done."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np


def sort_by_stamp(stamps: np.ndarray) -> tuple[np.ndarray, int]:
    """Stable order by stamp, and how many samples arrived out of order."""
    out_of_order = int((np.diff(stamps) < 0).sum()) if stamps.size > 1 else 0
    return np.argsort(stamps, kind="stable"), out_of_order


def drop_repeated_stamps(stamps: np.ndarray) -> np.ndarray:
    """Mask keeping the first of each run of equal stamps (stamps already sorted)."""
    keep = np.ones(stamps.size, dtype=bool)
    keep[1:] = np.diff(stamps) > 0
    return keep


def header_seconds(msg: object) -> float:
    stamp = msg.header.stamp  # type: ignore[attr-defined]
    return stamp.sec + stamp.nanosec * 1e-9


@dataclass(frozen=True)
class Ordered:
    """A stream's rows sorted by stamp with repeated stamps dropped, and what that took."""

    stamps: np.ndarray
    values: np.ndarray
    duplicates: int
    out_of_order: int
    conflicts: int = 0
    """Dropped repeats whose values differ from the row kept for that stamp."""

    def counts(self, stream: str, messages: int) -> dict[str, int]:
        """What was done to the stream, as the file's ``counts`` attribute records it."""
        return {
            f"{stream}_messages": messages,
            f"{stream}_duplicate_stamps": self.duplicates,
            f"{stream}_out_of_order": self.out_of_order,
        }


def in_time_order(stamps: Sequence[float], values: Sequence[Sequence[float]], width: int) -> Ordered:
    """Sort ``width``-wide rows by their stamps (stable) and keep the first row of each stamp."""
    stamp_array = np.asarray(stamps, dtype=np.float64)
    rows = np.asarray(values, dtype=np.float64).reshape(stamp_array.size, width)
    order, unordered = sort_by_stamp(stamp_array)
    stamp_array, rows = stamp_array[order], rows[order]
    keep = drop_repeated_stamps(stamp_array)
    kept_row = np.maximum.accumulate(np.where(keep, np.arange(keep.size), 0))
    conflicts = int((~keep & (rows != rows[kept_row]).any(axis=1)).sum()) if rows.size else 0
    return Ordered(stamp_array[keep], rows[keep], int((~keep).sum()), unordered, conflicts)
