"""Align reference poses onto sensor stamps: linear for position, SLERP for orientation.

Never extrapolate: a stamp before the first or after the last reference pose, or inside a gap
of the reference longer than ``max_gap``, is masked (``valid`` is False, values are NaN).

A reference of positions only (a total station) has no orientation: its heading then comes
from the IMU's yaw, turned into the reference frame by the offset that best matches the
direction of travel, or without an IMU from the direction of travel itself (``track_heading``).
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


TRACK_BASELINE_M = 0.1
"""Path length over which the direction of travel is measured: long enough to beat the total
station's millimetre noise, short enough to follow a turn."""


def _chords(positions: np.ndarray, baseline: float) -> tuple[np.ndarray, np.ndarray]:
    """For each point, the points half a baseline of path before and after it (indices)."""
    n = len(positions)
    if n == 0:
        return np.empty(0, np.int64), np.empty(0, np.int64)
    steps = np.linalg.norm(np.diff(positions[:, :2], axis=0), axis=1)
    path = np.concatenate([[0.0], np.cumsum(steps)])
    lo = np.clip(np.searchsorted(path, path - baseline / 2, side="left"), 0, n - 1)
    hi = np.clip(np.searchsorted(path, path + baseline / 2, side="right") - 1, 0, n - 1)
    return lo, hi


def track_heading(
    positions: np.ndarray, reversing: np.ndarray | None = None, baseline: float = TRACK_BASELINE_M
) -> tuple[np.ndarray, np.ndarray]:
    """Heading (rad, unwrapped) at each position from the direction of travel, and where it
    could be measured. Where ``reversing`` is true the rover moves backwards: its heading is
    the direction of travel turned by pi.

    The direction of a point is that of the chord between the points half a baseline of path
    before and after it; where the rover stands (no such chord), the last heading is held.
    """
    n = len(positions)
    lo, hi = _chords(positions, baseline)
    chord = positions[hi, :2] - positions[lo, :2] if n else np.empty((0, 2))
    moving = np.linalg.norm(chord, axis=1) >= baseline / 2
    if not moving.any():
        return np.zeros(n), moving
    heading = np.arctan2(chord[:, 1], chord[:, 0])
    if reversing is not None:
        heading = heading + np.pi * reversing
    held = np.maximum.accumulate(np.where(moving, np.arange(n), -1))
    heading = heading[np.where(held < 0, int(np.argmax(moving)), held)]
    return np.unwrap(heading), moving


def reversing_from_wheels(
    ref_stamps: np.ndarray, positions: np.ndarray, wheel_stamps: np.ndarray, wheel_distance: np.ndarray
) -> np.ndarray:
    """Where the rover moves backwards: the signed encoder distance falls over a point's chord."""
    lo, hi = _chords(positions, TRACK_BASELINE_M)
    along = np.interp(ref_stamps, wheel_stamps, wheel_distance)
    return along[hi] < along[lo]


def reference_heading(
    ref_stamps: np.ndarray,
    positions: np.ndarray,
    imu: tuple[np.ndarray, np.ndarray] | None,
    wheels: tuple[np.ndarray, np.ndarray] | None = None,
) -> tuple[np.ndarray, str]:
    """Heading at each reference stamp for a reference of positions only, and its source.

    ``imu`` (stamps, yaw): its yaw plus the constant offset to the heading the track gives (a
    circular mean over the samples where the rover moves); else ``track``: that heading itself.
    The track gives the direction of travel; ``wheels`` (stamps, signed along-track distance)
    tell where that is backwards. Without them the rover is taken to drive forwards.
    """
    reversing = None
    if wheels is not None and wheels[0].size >= 2:
        reversing = reversing_from_wheels(ref_stamps, positions, *wheels)
    travel, moving = track_heading(positions, reversing)
    if imu is None or imu[0].size < 2 or not np.isfinite(imu[1]).any():
        return travel, "track"
    good = np.isfinite(imu[1])
    yaw = np.interp(ref_stamps, imu[0][good], np.unwrap(imu[1][good]))
    if not moving.any():
        return yaw, "imu"
    delta = travel[moving] - yaw[moving]
    offset = np.arctan2(np.sin(delta).mean(), np.cos(delta).mean())
    return yaw + offset, "imu"


def align(
    ref_stamps: np.ndarray,
    ref_positions: np.ndarray,
    ref_orientations: np.ndarray | None,
    stamps: np.ndarray,
    max_gap: float,
    ref_heading: np.ndarray | None = None,
) -> dict[str, np.ndarray]:
    """Everything ``aligned/`` holds. Without ``ref_orientations`` the yaw is ``ref_heading``
    (unwrapped, at the reference stamps) interpolated linearly, and there is no orientation."""
    if ref_orientations is None and ref_heading is None:
        raise ValueError("a reference without orientations needs ref_heading")
    valid = coverage(ref_stamps, stamps, max_gap)
    position = np.full((stamps.size, 3), np.nan)
    orientation = np.full((stamps.size, 4), np.nan)
    yaw = np.full(stamps.size, np.nan)
    if valid.any():
        position[valid] = interpolate_positions(ref_stamps, ref_positions, stamps[valid])
        if ref_orientations is not None:
            orientation[valid] = slerp(ref_stamps, ref_orientations, stamps[valid])
            yaw[valid] = yaw_of(orientation[valid])
        else:
            yaw[valid] = np.interp(stamps[valid], ref_stamps, ref_heading)
    out = {
        "aligned/valid": valid,
        "aligned/position": position,
        "aligned/yaw": yaw,
        "aligned/displacement": along_track(position, yaw),
    }
    if ref_orientations is not None:
        out["aligned/orientation"] = orientation
    return out
