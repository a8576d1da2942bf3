"""Whether a heteroscedastic model's variances mean what they say: numpy only.

A model that predicts a variance ``v`` with each window's displacement claims its error is
about ``sqrt(v)``. If the errors were Gaussian with those variances, 68.3 % of them would lie
within one predicted standard deviation and 95.4 % within two, and the mean of the squared
standardised errors ``z² = error² / v`` would be 1. ``calibration`` measures the three: shares
below the Gaussian's mean over-confident variances (too small), shares above them cautious
ones. ``window_truth`` gives the true displacement of each window to compare with: the sum of
the reference steps it spans (``metrics.displacement`` for how windows and steps relate).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import ParameterError

EXPECTED_WITHIN_1 = math.erf(1 / math.sqrt(2))
"""Share of a Gaussian within one standard deviation of its mean: 0.6827."""
EXPECTED_WITHIN_2 = math.erf(2 / math.sqrt(2))
"""Share within two standard deviations: 0.9545."""


def window_truth(starts: np.ndarray, span: int | np.ndarray, reference_steps: np.ndarray) -> np.ndarray:
    """Each window's true displacement (metres): the sum of ``reference_steps`` (a file's
    ``aligned/displacement``) over the steps ``s + 1 .. s + span`` it covers; NaN where any of
    those steps is NaN (the reference masked there)."""
    starts = np.asarray(starts, dtype=np.int64).ravel()
    spans = np.broadcast_to(np.asarray(span, dtype=np.int64), starts.shape)
    steps = np.asarray(reference_steps, dtype=np.float64).ravel()
    rows = steps.size
    if starts.size and (spans.min() < 1 or starts.min() < 0 or (starts + spans).max() >= rows):
        raise ParameterError("starts", f"name windows outside the sequence's {rows} traces (steps 1 to {rows - 1})")
    missing = ~np.isfinite(steps)
    total = np.concatenate([[0.0], np.cumsum(np.where(missing, 0.0, steps))])
    holes = np.concatenate([[0], np.cumsum(missing)])
    first, last = starts + 1, starts + spans + 1  # the steps first .. last - 1
    truth = total[last] - total[first]
    return np.where(holes[last] - holes[first] > 0, np.nan, truth)


@dataclass(frozen=True)
class CalibrationResult:
    """How often the truth fell within one and two predicted standard deviations."""

    count: int
    """Windows with a prediction, a variance and a truth (the others are skipped)."""
    skipped: int
    """Windows with a NaN in any of the three."""
    within_1sigma: float
    """Share of errors within one predicted standard deviation; 0.683 if calibrated."""
    within_2sigma: float
    """Share within two; 0.954 if calibrated."""
    mean_z2: float
    """Mean of error² / variance; 1 if calibrated, above 1 over-confident, below 1 cautious."""

    def to_dict(self) -> dict[str, float | int]:
        return {
            "count": self.count,
            "skipped": self.skipped,
            "within_1sigma": self.within_1sigma,
            "within_2sigma": self.within_2sigma,
            "expected_within_1sigma": EXPECTED_WITHIN_1,
            "expected_within_2sigma": EXPECTED_WITHIN_2,
            "mean_z2": self.mean_z2,
        }


def calibration(prediction: np.ndarray, variance: np.ndarray, truth: np.ndarray) -> CalibrationResult:
    """The calibration of predicted variances (m²) against the errors ``prediction - truth`` (m).

    A window with a NaN anywhere is skipped. A variance of 0 claims no error at all: the window
    counts within both bounds only if its error is exactly 0 (and its z² is then 0, else inf).
    """
    arrays = [np.asarray(a, dtype=np.float64).ravel() for a in (prediction, variance, truth)]
    prediction, variance, truth = arrays
    if not prediction.size == variance.size == truth.size:
        raise ParameterError(
            "variance",
            f"and truth must hold one value per prediction: {prediction.size}, {variance.size}, {truth.size}",
        )
    if np.any(variance < 0):
        raise ParameterError("variance", f"must be 0 or more (m²), not {float(variance[variance < 0][0])}")
    good = np.isfinite(prediction) & np.isfinite(variance) & np.isfinite(truth)
    error = np.abs(prediction[good] - truth[good])
    sigma = np.sqrt(variance[good])
    count = int(good.sum())
    if not count:
        return CalibrationResult(0, int(good.size), math.nan, math.nan, math.nan)
    with np.errstate(divide="ignore", invalid="ignore"):
        z2 = np.where(error == 0, 0.0, np.square(error) / variance[good])
    return CalibrationResult(
        count,
        int(good.size - count),
        float(np.mean(error <= sigma)),
        float(np.mean(error <= 2 * sigma)),
        float(np.mean(z2)),
    )
