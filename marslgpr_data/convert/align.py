"""Align reference poses onto sensor stamps: linear for position, SLERP for orientation.

Never extrapolate: a stamp before the first or after the last reference pose, or inside a gap
of the reference longer than ``max_gap``, is masked (``valid`` is False, values are NaN).
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

from .streams import yaw_of


def coverage(ref_stamps: np.ndarray, stamps: np.ndarray, max_gap: float) -> np.ndarray:
    """Which ``stamps`` the reference covers without extrapolating or bridging a long gap."""
    if ref_stamps.size == 0:
        return np.zeros(stamps.size, dtype=bool)
    inside = (stamps >= ref_stamps[0]) & (stamps <= ref_stamps[-1])
    right = np.clip(np.searchsorted(ref_stamps, stamps, side="left"), 1, max(1, ref_stamps.size - 1))
    gap = ref_stamps[right] - ref_stamps[right - 1] if ref_stamps.size > 1 else np.zeros(stamps.size)
    exact = ref_stamps[np.clip(np.searchsorted(ref_stamps, stamps), 0, ref_stamps.size - 1)] == stamps
    return inside & ((gap <= max_gap) | exact)


def interpolate_positions(ref_stamps: np.ndarray, positions: np.ndarray, stamps: np.ndarray) -> np.ndarray:
    return np.column_stack([np.interp(stamps, ref_stamps, positions[:, k]) for k in range(positions.shape[1])])


def slerp(ref_stamps: np.ndarray, quaternions: np.ndarray, stamps: np.ndarray) -> np.ndarray:
    """Orientation at ``stamps`` (inside the reference span) on the shortest arc, x y z w."""
    if ref_stamps.size == 1:
        return np.repeat(quaternions[:1], stamps.size, axis=0)
    return Slerp(ref_stamps, Rotation.from_quat(quaternions))(stamps).as_quat()


def along_track(positions: np.ndarray, yaw: np.ndarray) -> np.ndarray:
    """Signed displacement from each previous point along the body x axis (NaN at the first).

    The heading of a step is the circular mean of the yaws at its two ends.
    """
    out = np.full(len(positions), np.nan)
    if len(positions) < 2:
        return out
    step = np.diff(positions[:, :2], axis=0)
    heading = np.arctan2(np.sin(yaw[1:]) + np.sin(yaw[:-1]), np.cos(yaw[1:]) + np.cos(yaw[:-1]))
    out[1:] = step[:, 0] * np.cos(heading) + step[:, 1] * np.sin(heading)
    return out


def align(
    ref_stamps: np.ndarray,
    ref_positions: np.ndarray,
    ref_orientations: np.ndarray,
    stamps: np.ndarray,
    max_gap: float,
) -> dict[str, np.ndarray]:
    valid = coverage(ref_stamps, stamps, max_gap)
    position = np.full((stamps.size, 3), np.nan)
    orientation = np.full((stamps.size, 4), np.nan)
    yaw = np.full(stamps.size, np.nan)
    if valid.any():
        position[valid] = interpolate_positions(ref_stamps, ref_positions, stamps[valid])
        orientation[valid] = slerp(ref_stamps, ref_orientations, stamps[valid])
        yaw[valid] = yaw_of(orientation[valid])
    displacement = along_track(position, yaw)
    return {
        "aligned/valid": valid,
        "aligned/position": position,
        "aligned/orientation": orientation,
        "aligned/yaw": yaw,
        "aligned/displacement": displacement,
    }
