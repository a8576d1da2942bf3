"""The paper's displacement metric: overlap-add of window predictions, per-step and cumulative RMSE."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from marslgpr_data.errors import ParameterError
from marslgpr_data.metrics import DisplacementMetric, aggregate, overlap_add

NAN = np.nan


def test_overlap_add_spreads_each_prediction_evenly_and_averages_per_step() -> None:
    # Two windows of 4 traces (3 steps): rows 0-3 predict 0.3 m, rows 1-4 predict 0.6 m.
    estimate, count = overlap_add(np.array([0, 1]), np.array([0.3, 0.6]), 3, rows=6)
    np.testing.assert_allclose(estimate, [NAN, 0.1, 0.15, 0.15, 0.2, NAN])
    np.testing.assert_array_equal(count, [0, 1, 2, 2, 1, 0])
    # Wick.*: patches two traces apart, each prediction over 2 steps.
    estimate, _ = overlap_add(np.array([0, 1, 2]), np.array([0.2, 0.4, 0.2]), 2, rows=5)
    np.testing.assert_allclose(estimate, [NAN, 0.1, 0.15, 0.15, 0.1])
    # A window without a prediction (NaN) gives nothing.
    estimate, count = overlap_add(np.array([0, 1]), np.array([NAN, 0.6]), 3, rows=6)
    np.testing.assert_allclose(estimate, [NAN, NAN, 0.2, 0.2, 0.2, NAN])
    assert count.tolist() == [0, 0, 1, 1, 1, 0]


@settings(max_examples=100, deadline=None)
@given(
    steps=st.lists(st.floats(-0.2, 0.2), min_size=12, max_size=60),
    span=st.integers(1, 9),
    stride=st.integers(1, 3),
)
def test_overlap_add_keeps_every_metre_and_is_exact_at_constant_speed(
    steps: list[float], span: int, stride: int
) -> None:
    truth = np.array([NAN, *steps])
    rows = truth.size
    starts = np.arange(0, rows - span, stride)
    windows = np.array([truth[s + 1 : s + 1 + span].sum() for s in starts])
    estimate, count = overlap_add(starts, windows, span, rows)
    covered = count > 0
    # Each window's metres are handed out whole: weighted by coverage, the estimate sums to them.
    assert np.sum(estimate[covered] * count[covered]) == pytest.approx(windows.sum(), abs=1e-9)
    # At a constant speed every window sees the same steps, so the estimate is the truth.
    constant = np.full(rows, 0.05)
    estimate, count = overlap_add(starts, np.full(starts.size, 0.05 * span), span, rows)
    np.testing.assert_allclose(estimate[count > 0], constant[count > 0])


def test_the_metric_scores_only_steps_the_reference_covers_and_pools_by_site() -> None:
    metric = DisplacementMetric(span=2)
    reference = np.array([NAN, 0.10, 0.10, NAN, 0.10, 0.10])
    starts = np.array([0, 1, 2, 3])
    # Each prediction is 2 mm short over its 2 steps: 1 mm short a step.
    result = metric.process("a", starts, np.full(4, 0.198), reference)
    assert result.steps.tolist() == [1, 2, 4, 5] and result.count == 4
    assert result.step_rmse_mm == pytest.approx(1.0)
    # The cumulative error grows 1 mm a step: 1, 2, 3, 4 mm, so its RMSE is sqrt(30 / 4).
    assert result.cumulative_rmse_mm == pytest.approx(np.sqrt(30 / 4))
    assert result.final_error_mm == pytest.approx(-4.0)
    # 4 mm short over the 0.4 m driven: 1 % short.
    assert result.distance_m == pytest.approx(0.4) and result.drift == pytest.approx(-0.01)
    exact = metric.process("b", starts, np.full(4, 0.2), reference)
    assert exact.step_rmse_mm == pytest.approx(0.0, abs=1e-9) and exact.cumulative_rmse_mm == pytest.approx(
        0.0, abs=1e-9
    )
    pooled = aggregate([result, exact], group_of=lambda name: "sand")
    assert list(pooled) == ["sand"] and pooled["sand"].sequences == ("a", "b") and pooled["sand"].count == 8
    assert pooled["sand"].step_rmse_mm == pytest.approx(np.sqrt(4 / 8))
    assert pooled["sand"].cumulative_rmse_mm == pytest.approx(np.sqrt(30 / 8))
    by_name = aggregate([result, exact], group_of=lambda name: name)
    assert by_name["a"].cumulative_rmse_mm == pytest.approx(result.cumulative_rmse_mm)
    backwards = metric.process("c", starts, np.full(4, -0.198), -reference)  # ends 4 mm ahead: short, backwards
    assert backwards.distance_m == pytest.approx(0.4) and backwards.drift == pytest.approx(0.01)
    # Over the scored steps only.
    partly = metric.process("e", np.array([0, 1]), np.full(2, 0.198), reference)
    assert partly.steps.tolist() == [1, 2]  # steps 4 and 5 have a reference but no window
    assert partly.distance_m == pytest.approx(0.2) and partly.drift == pytest.approx(-0.01)
    still = metric.process("d", starts, np.zeros(4), np.where(np.isnan(reference), np.nan, 0.0))
    assert math.isnan(still.drift) and still.final_error_mm == 0.0
    assert result.to_dict()["steps"] == 4 and pooled["sand"].to_dict()["sequences"] == ["a", "b"]


@pytest.mark.parametrize(
    ("call", "parameter"),
    [
        (lambda: overlap_add(np.array([0, 1]), np.array([0.1]), 2, 5), "predictions"),
        (lambda: overlap_add(np.array([3]), np.array([0.1]), 2, 5), "starts"),
        (lambda: overlap_add(np.array([-1]), np.array([0.1]), 2, 5), "starts"),
        (lambda: DisplacementMetric(0), "span"),
        (lambda: DisplacementMetric(2.5), "span"),  # type: ignore[arg-type]
    ],
)
def test_bad_input_names_the_parameter(call, parameter: str) -> None:  # type: ignore[no-untyped-def]
    with pytest.raises(ParameterError, match=parameter):
        call()


def test_the_oracle_on_a_converted_sequence_is_the_metrics_own_floor(h5_world: Path) -> None:
    """The true window displacement through the overlap-add: the error it leaves is what any
    window-level estimator cannot beat, small but not zero where the speed changes."""
    from marslgpr_data import SequenceDataset
    from marslgpr_data.h5 import open_sequence

    ds = SequenceDataset(h5_world, split="train", filters=None)
    name = ds.sequences[0]
    windows = ds.windows_of(name)
    samples = [ds[int(i)] for i in windows]
    starts = np.array([s["index"] for s in samples])
    truth = np.array([float(s["displacement"]) for s in samples])
    with open_sequence(ds.paths[0]) as f:
        reference = f.read("aligned/displacement")
    metric = DisplacementMetric(span=ds.window - 1)
    oracle = metric.process(name, starts, truth, reference)
    mean = metric.process(name, starts, np.full(truth.size, truth.mean()), reference)
    assert oracle.count == mean.count > 0.8 * (reference.size - 1)
    assert 0.0 < oracle.step_rmse_mm < mean.step_rmse_mm
    assert oracle.cumulative_rmse_mm < mean.cumulative_rmse_mm
