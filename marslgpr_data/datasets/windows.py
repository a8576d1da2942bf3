"""Which windows of k consecutive traces a sequence offers for training."""

from __future__ import annotations

import numbers

import numpy as np

from ..errors import ParameterError


def whole_number(parameter: str, value: object, least: int = 1) -> int:
    """``value`` as an int of at least ``least``; ``ParameterError`` naming ``parameter`` otherwise."""
    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        raise ParameterError(parameter, f"must be a whole number, not {value!r}")
    if value < least:
        raise ParameterError(parameter, f"must be at least {least}, not {value}")
    return int(value)


def check_window(window: object, stride: object = 1, max_gap_s: object = 1.0) -> tuple[int, int, float]:
    """``window`` and ``stride`` as whole numbers of at least 1, ``max_gap_s`` as a positive
    number of seconds; ``ParameterError`` naming the first that is not."""
    window, stride = whole_number("window", window), whole_number("stride", stride)
    if isinstance(max_gap_s, bool) or not isinstance(max_gap_s, numbers.Real) or not max_gap_s > 0:
        raise ParameterError("max_gap_s", f"must be a positive number of seconds, not {max_gap_s!r}")
    return window, stride, float(max_gap_s)


def window_starts(
    stamps: np.ndarray, valid: np.ndarray, window: int, stride: int = 1, max_gap_s: float = 1.0
) -> np.ndarray:
    """First rows of the windows of ``window`` consecutive traces that stay inside the sequence,
    never span a gap of more than ``max_gap_s`` between two traces, and cover only rows where
    ``valid`` holds. Within each stretch of such windows, every ``stride``-th one is taken from
    the stretch's start (so a gap does not shift the grid of the rest)."""
    window, stride, max_gap_s = check_window(window, stride, max_gap_s)
    n = stamps.size
    if n < window:
        return np.empty(0, dtype=np.int64)
    bad_step = np.diff(stamps) > max_gap_s
    invalid = np.concatenate([[0], np.cumsum(~np.asarray(valid, dtype=bool))])
    breaks = np.concatenate([[0], np.cumsum(bad_step)])
    starts = np.arange(n - window + 1)
    ok = (invalid[starts + window] == invalid[starts]) & (breaks[starts + window - 1] == breaks[starts])
    candidates = starts[ok]
    if stride == 1 or candidates.size == 0:
        return candidates.astype(np.int64)
    # A new stretch where a window is missing, or (for one-trace windows) a gap lies between two.
    run_start = np.concatenate([[True], (np.diff(candidates) != 1) | bad_step[candidates[:-1]]])
    run_id = np.cumsum(run_start) - 1
    first_of_run = candidates[run_start][run_id]
    return candidates[(candidates - first_of_run) % stride == 0].astype(np.int64)
