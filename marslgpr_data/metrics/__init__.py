"""Displacement metrics of the MarsLGPR paper, numpy only: predictions in, figures out.

A model predicts the displacement over a window of consecutive GPR traces. ``overlap_add``
turns overlapping window predictions into one estimate per step between consecutive traces
(the paper's overlap-add), and ``DisplacementMetric`` scores it against the reference: the
RMSE of the per-step displacement and of the cumulative displacement, in millimetres, per
sequence; ``aggregate`` pools sequences (per site, or all). ``calibration`` checks a
heteroscedastic model's predicted variances against the errors (``window_truth``: each
window's true displacement).
"""

from .calibration import EXPECTED_WITHIN_1, EXPECTED_WITHIN_2, CalibrationResult, calibration, window_truth
from .displacement import (
    AggregateResult,
    DisplacementMetric,
    DisplacementResult,
    aggregate,
    cumulative,
    overlap_add,
)

__all__ = [
    "EXPECTED_WITHIN_1",
    "EXPECTED_WITHIN_2",
    "AggregateResult",
    "CalibrationResult",
    "DisplacementMetric",
    "DisplacementResult",
    "aggregate",
    "calibration",
    "cumulative",
    "overlap_add",
    "window_truth",
]
