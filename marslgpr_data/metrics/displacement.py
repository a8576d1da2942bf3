"""Displacement RMSE: overlap-add of window predictions, then per-step and cumulative errors.

Steps are indexed as ``aligned/displacement`` is: step ``t`` is the displacement from trace
``t - 1`` to trace ``t`` (step 0 does not exist and is NaN). A window whose first trace is row
``s`` and which spans ``span`` steps covers steps ``s + 1 .. s + span``: a window of ``k``
traces spans its ``k - 1`` steps (the ``displacement`` target ``SequenceDataset`` gives is their
sum); Wick.*'s two patches two traces apart span 2.

The paper's overlap-add: "each window's prediction is distributed evenly across its span and
averaged with other overlapping contributions, producing a single displacement estimate per
timestep". So a prediction ``p`` gives ``p / span`` to each step it covers, and a step's
estimate is the mean of what it was given. The cumulative displacement is the running sum of
the steps, over the steps where both the estimate and the reference exist.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass

import numpy as np

from ..errors import ParameterError

MM_PER_M = 1000.0


def overlap_add(
    starts: np.ndarray, predictions: np.ndarray, span: int | np.ndarray, rows: int
) -> tuple[np.ndarray, np.ndarray]:
    """Per-step estimates (metres, NaN where no window covers the step) and how many windows
    cover each step, for a sequence of ``rows`` traces."""
    starts = np.asarray(starts, dtype=np.int64).ravel()
    predictions = np.asarray(predictions, dtype=np.float64).ravel()
    spans = np.broadcast_to(np.asarray(span, dtype=np.int64), starts.shape)
    if predictions.shape != starts.shape:
        raise ParameterError("predictions", f"has {predictions.size} values for {starts.size} window starts")
    if starts.size and (spans.min() < 1 or starts.min() < 0 or (starts + spans).max() >= rows):
        raise ParameterError("starts", f"name windows outside the sequence's {rows} traces (steps 1 to {rows - 1})")
    total = np.zeros(rows)
    count = np.zeros(rows, dtype=np.int64)
    good = np.isfinite(predictions)
    for s, p, n in zip(starts[good], predictions[good], spans[good], strict=True):
        total[s + 1 : s + 1 + n] += p / n
        count[s + 1 : s + 1 + n] += 1
    with np.errstate(invalid="ignore", divide="ignore"):
        estimate = np.where(count > 0, total / count, np.nan)
    return estimate, count


def cumulative(steps: np.ndarray) -> np.ndarray:
    """Running sum of the steps (metres)."""
    return np.cumsum(np.asarray(steps, dtype=np.float64))


def _rmse_mm(error: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.square(error))) * MM_PER_M) if error.size else float("nan")


@dataclass(frozen=True, eq=False)
class DisplacementResult:
    """One sequence's figures; the arrays are over the evaluated steps only."""

    sequence: str
    steps: np.ndarray
    """Indices of the evaluated steps: covered by a window and by the reference."""
    estimate: np.ndarray
    reference: np.ndarray

    @property
    def count(self) -> int:
        return int(self.steps.size)

    @property
    def step_rmse_mm(self) -> float:
        return _rmse_mm(self.estimate - self.reference)

    @property
    def cumulative_error(self) -> np.ndarray:
        """Estimated minus reference cumulative displacement at each evaluated step (metres)."""
        return cumulative(self.estimate) - cumulative(self.reference)

    @property
    def cumulative_rmse_mm(self) -> float:
        """The paper's table: the RMSE of the cumulative displacement, in millimetres."""
        return _rmse_mm(self.cumulative_error)

    @property
    def final_error_mm(self) -> float:
        """How far the estimated distance is off at the last evaluated step."""
        return float(self.cumulative_error[-1] * MM_PER_M) if self.count else float("nan")

    @property
    def distance_m(self) -> float:
        """How far the reference moved over the evaluated steps, forwards and backwards alike."""
        return float(np.abs(self.reference).sum())

    @property
    def drift(self) -> float:
        """The final error as a share of ``distance_m``: 0.05 where the cumulative displacement
        ends 5 % of the distance driven ahead of the reference (5 % long, driving forwards). A
        bias of scale shows here, and the cumulative RMSE adds it up over the sequence. NaN
        where the reference did not move."""
        distance = self.distance_m
        return self.final_error_mm / MM_PER_M / distance if self.count and distance > 0 else float("nan")

    def to_dict(self) -> dict[str, float | int | str]:
        return {
            "sequence": self.sequence,
            "steps": self.count,
            "step_rmse_mm": self.step_rmse_mm,
            "cumulative_rmse_mm": self.cumulative_rmse_mm,
            "final_error_mm": self.final_error_mm,
            "distance_m": self.distance_m,
            "drift": self.drift,
        }


class DisplacementMetric:
    """Scores window predictions of one model (windows spanning ``span`` steps), as evo scores
    a trajectory: ``process`` one sequence at a time, get a result object back."""

    def __init__(self, span: int) -> None:
        if not isinstance(span, int) or isinstance(span, bool) or span < 1:
            raise ParameterError("span", f"must be a whole number of steps, at least 1, not {span!r}")
        self.span = span

    def process(
        self, sequence: str, starts: np.ndarray, predictions: np.ndarray, reference_steps: np.ndarray
    ) -> DisplacementResult:
        """``reference_steps`` is the file's ``aligned/displacement`` (NaN where the reference is masked)."""
        reference_steps = np.asarray(reference_steps, dtype=np.float64)
        estimate, _ = overlap_add(starts, predictions, self.span, reference_steps.size)
        steps = np.flatnonzero(np.isfinite(estimate) & np.isfinite(reference_steps))
        return DisplacementResult(sequence, steps, estimate[steps], reference_steps[steps])


@dataclass(frozen=True)
class AggregateResult:
    """Sequences pooled (a site, or a whole split): every evaluated step of each weighs the same."""

    group: str
    sequences: tuple[str, ...]
    count: int
    step_rmse_mm: float
    cumulative_rmse_mm: float
    """Over the cumulative errors of each sequence (each starts from zero at its own start)."""

    def to_dict(self) -> dict[str, object]:
        return {
            "group": self.group,
            "sequences": list(self.sequences),
            "steps": self.count,
            "step_rmse_mm": self.step_rmse_mm,
            "cumulative_rmse_mm": self.cumulative_rmse_mm,
        }


def aggregate(
    results: Iterable[DisplacementResult], group_of: Callable[[str], str] = lambda sequence: "all"
) -> dict[str, AggregateResult]:
    """The results pooled by ``group_of(sequence)`` (e.g. the site), groups in first-seen order."""
    groups: dict[str, list[DisplacementResult]] = {}
    for result in results:
        groups.setdefault(group_of(result.sequence), []).append(result)
    out = {}
    for group, members in groups.items():
        steps = np.concatenate([r.estimate - r.reference for r in members]) if members else np.empty(0)
        cumulative_errors = np.concatenate([r.cumulative_error for r in members]) if members else np.empty(0)
        out[group] = AggregateResult(
            group,
            tuple(r.sequence for r in members),
            int(steps.size),
            _rmse_mm(steps),
            _rmse_mm(cumulative_errors),
        )
    return out
