"""The numbers the pictures draw, as pure numpy functions: dead reckoning from wheel distance
and heading, the slip ratio over a moving window, moving means, yaw from quaternions, and the
spans where the reference is masked. No matplotlib; tested exactly (tests/test_plot.py)."""

from __future__ import annotations

import numpy as np

from ..errors import ParameterError


def dead_reckon(distance: np.ndarray, yaw: np.ndarray, start: tuple[float, float] = (0.0, 0.0)) -> np.ndarray:
    """Positions ``(N, 2)`` from the distance travelled along the track and the heading.

    ``distance`` is cumulative (metres, e.g. the mean of ``wheels/distance``'s two sides), ``yaw``
    the heading at the same instants (rad, unwrapped). Between two samples the path is taken as
    an arc of constant curvature: a step of ``ds`` while the heading turns by ``dyaw`` moves
    along the chord, of length ``ds * sin(dyaw / 2) / (dyaw / 2)`` in the direction
    ``yaw + dyaw / 2``. That is exact for straight lines and circular arcs, and needs no small
    step. The first position is ``start``.
    """
    s = np.asarray(distance, dtype=np.float64)
    heading = np.asarray(yaw, dtype=np.float64)
    if s.ndim != 1 or s.shape != heading.shape:
        raise ParameterError(
            "distance and yaw", f"must be 1-D arrays of one length, not shapes {s.shape} and {heading.shape}"
        )
    out = np.empty((s.size, 2))
    if s.size == 0:
        return out
    ds, turn = np.diff(s), np.diff(heading)
    chord = ds * np.sinc(turn / (2.0 * np.pi))  # np.sinc(x) = sin(pi x) / (pi x)
    direction = heading[:-1] + turn / 2.0
    out[0] = start
    out[1:, 0] = start[0] + np.cumsum(chord * np.cos(direction))
    out[1:, 1] = start[1] + np.cumsum(chord * np.sin(direction))
    return out


def slip_ratio(
    stamps: np.ndarray,
    encoder: np.ndarray,
    steps: np.ndarray,
    valid: np.ndarray,
    window_s: float = 5.0,
    min_distance: float = 0.1,
) -> np.ndarray:
    """Encoder distance over reference distance in a window of ``window_s`` centred on each row.

    Rows are GPR stamps (``gpr/stamps``): ``encoder`` is ``aligned/wheel_distance`` (cumulative),
    ``steps`` is ``aligned/displacement`` (the reference's step from the previous row), ``valid``
    is ``aligned/valid``. For row i the window holds rows lo..hi with stamps within
    ``window_s / 2`` of row i's; the ratio is ``(encoder[hi] - encoder[lo]) / sum(steps[lo+1..hi])``.
    It is NaN where the window holds a masked row or a row outside the wheel data, or where
    the reference moved less than ``min_distance`` metres (a rover standing still has no slip
    to measure). Above 1: the wheels turned more than the rover moved.
    """
    if window_s <= 0:
        raise ParameterError("window_s", f"must be positive, not {window_s}")
    t = np.asarray(stamps, dtype=np.float64)
    encoder = np.asarray(encoder, dtype=np.float64)
    steps = np.asarray(steps, dtype=np.float64)
    n = t.size
    if n == 0:
        return np.empty(0)
    bad_row = ~np.asarray(valid, dtype=bool) | ~np.isfinite(encoder)
    bad_step = ~np.isfinite(steps)
    bad_step[0] = False  # the first row has no step; it is never summed
    reference = np.concatenate([[0.0], np.cumsum(np.where(bad_step, 0.0, steps)[1:])])
    rows_bad = np.concatenate([[0], np.cumsum(bad_row)])
    steps_bad = np.concatenate([[0], np.cumsum(bad_step)])
    lo = np.searchsorted(t, t - window_s / 2.0, side="left")
    hi = np.searchsorted(t, t + window_s / 2.0, side="right") - 1
    travelled = reference[hi] - reference[lo]
    ok = (
        (hi > lo)
        & (rows_bad[hi + 1] - rows_bad[lo] == 0)
        & (steps_bad[hi + 1] - steps_bad[lo + 1] == 0)
        & (np.abs(travelled) >= min_distance)
    )
    safe = np.where(ok, travelled, 1.0)
    with np.errstate(invalid="ignore"):
        ratio = (encoder[hi] - encoder[lo]) / safe
    return np.where(ok, ratio, np.nan)


def moving_mean(stamps: np.ndarray, values: np.ndarray, window_s: float) -> np.ndarray:
    """The mean of the finite ``values`` within ``window_s / 2`` of each stamp; NaN stays NaN."""
    t = np.asarray(stamps, dtype=np.float64)
    v = np.asarray(values, dtype=np.float64)
    finite = np.isfinite(v)
    total = np.concatenate([[0.0], np.cumsum(np.where(finite, v, 0.0))])
    count = np.concatenate([[0], np.cumsum(finite)])
    lo = np.searchsorted(t, t - window_s / 2.0, side="left")
    hi = np.searchsorted(t, t + window_s / 2.0, side="right")
    n = count[hi] - count[lo]
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = (total[hi] - total[lo]) / n
    return np.where(finite & (n > 0), mean, np.nan)


def quaternion_yaw(q: np.ndarray) -> np.ndarray:
    """ZYX yaw (rad, unwrapped) of quaternions ``x y z w``."""
    x, y, z, w = (q[:, i] for i in range(4))
    return np.unwrap(np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z)))


def masked_spans(centres: np.ndarray, valid: np.ndarray) -> list[tuple[float, float]]:
    """``(from, to)`` of every run of rows where ``valid`` is false, halfway to the neighbours."""
    c = np.asarray(centres, dtype=np.float64)
    bad = ~np.asarray(valid, dtype=bool)
    if not bad.any():
        return []
    edges = np.diff(np.concatenate([[0], bad.astype(np.int8), [0]]))
    starts, ends = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1) - 1
    spans = []
    for a, b in zip(starts, ends, strict=True):
        left = (c[a - 1] + c[a]) / 2.0 if a > 0 else c[a]
        right = (c[b] + c[b + 1]) / 2.0 if b + 1 < c.size else c[b]
        spans.append((float(left), float(right)))
    return spans
