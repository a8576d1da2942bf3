"""Displacement metrics of the MarsLGPR paper, numpy only: predictions in, figures out.

A model predicts the displacement over a window of consecutive GPR traces. ``overlap_add``
turns overlapping window predictions into one estimate per step between consecutive traces
(the paper's overlap-add), and ``DisplacementMetric`` scores it against the reference: the
RMSE of the per-step displacement and of the cumulative displacement, in millimetres, per
sequence; ``aggregate`` pools sequences (per site, or all). ``calibration`` checks a
heteroscedastic model's predicted variances against the errors (``window_truth``: each
window's true displacement). ``AbsoluteTrajectoryError`` scores a trajectory (the EKF's) by
its ATE after ``align_yaw``, the paper's alignment in yaw and translation only, and
``drift_per_metre`` by its end-point error per metre the reference travelled (``path_length``).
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
from .trajectory import (
    AbsoluteTrajectoryError,
    ATEResult,
    DriftResult,
    YawAlignment,
    align_yaw,
    drift_per_metre,
    path_length,
)

__all__ = [
    "EXPECTED_WITHIN_1",
    "EXPECTED_WITHIN_2",
    "ATEResult",
    "AbsoluteTrajectoryError",
    "AggregateResult",
    "CalibrationResult",
    "DisplacementMetric",
    "DisplacementResult",
    "DriftResult",
    "YawAlignment",
    "aggregate",
    "align_yaw",
    "calibration",
    "cumulative",
    "drift_per_metre",
    "overlap_add",
    "path_length",
    "window_truth",
]
