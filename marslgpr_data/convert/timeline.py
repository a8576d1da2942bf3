"""Stamps: put a stream in time order and drop repeats, counting what was done."""

from __future__ import annotations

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
