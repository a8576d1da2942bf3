"""The calibration of predicted variances, and each window's true displacement."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from marslgpr_data.errors import ParameterError
from marslgpr_data.metrics import EXPECTED_WITHIN_1, EXPECTED_WITHIN_2, calibration, window_truth

NAN = np.nan


def test_the_gaussian_shares() -> None:
    assert abs(EXPECTED_WITHIN_1 - 0.682689) < 1e-6
    assert abs(EXPECTED_WITHIN_2 - 0.954500) < 1e-6


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), spread=st.floats(0.0, 2.0), scale=st.floats(1e-4, 1.0))
def test_errors_drawn_with_the_stated_variance_are_calibrated(seed: int, spread: float, scale: float) -> None:
    """Each window its own standard deviation (log-normal around ``scale``): shares within a few
    binomial standard deviations (0.0033 and 0.0015 at n = 20,000) of the Gaussian's."""
    rng = np.random.default_rng(seed)
    n = 20_000
    sigma = scale * np.exp(spread * rng.standard_normal(n))
    truth = rng.uniform(-1, 1, n)
    prediction = truth + sigma * rng.standard_normal(n)
    result = calibration(prediction, sigma**2, truth)
    assert result.count == n and result.skipped == 0
    assert result.within_1sigma == pytest.approx(EXPECTED_WITHIN_1, abs=0.02)
    assert result.within_2sigma == pytest.approx(EXPECTED_WITHIN_2, abs=0.01)
    assert result.mean_z2 == pytest.approx(1.0, abs=0.06)
    # Variances four times too small (over-confident), then four times too large (cautious).
    tight = calibration(prediction, sigma**2 / 4, truth)
    assert tight.within_1sigma == pytest.approx(0.383, abs=0.02) and tight.mean_z2 == pytest.approx(4.0, rel=0.06)
    loose = calibration(prediction, sigma**2 * 4, truth)
    assert loose.within_1sigma == pytest.approx(EXPECTED_WITHIN_2, abs=0.01)


@settings(max_examples=60, deadline=None)
@given(
    errors=st.lists(st.floats(-1.0, 1.0), min_size=1, max_size=40),
    variances=st.lists(st.floats(1e-6, 1.0), min_size=40, max_size=40),
    factors=st.lists(st.floats(0.01, 100.0), min_size=2, max_size=5),
)
def test_larger_variances_never_lower_the_shares(
    errors: list[float], variances: list[float], factors: list[float]
) -> None:
    truth = np.zeros(len(errors))
    variance = np.array(variances[: len(errors)])
    results = [calibration(np.array(errors), variance * f, truth) for f in sorted(factors)]
    for smaller, larger in itertools.pairwise(results):
        assert larger.within_1sigma >= smaller.within_1sigma
        assert larger.within_2sigma >= smaller.within_2sigma
        assert larger.mean_z2 <= smaller.mean_z2 * (1 + 1e-12)
        assert larger.within_2sigma >= larger.within_1sigma


@settings(max_examples=60, deadline=None)
@given(
    values=st.lists(st.tuples(st.floats(-1, 1), st.floats(1e-6, 1), st.floats(-1, 1)), min_size=1, max_size=30),
    holes=st.lists(st.tuples(st.integers(0, 29), st.integers(0, 2)), max_size=20),
)
def test_nans_are_skipped(values: list[tuple[float, float, float]], holes: list[tuple[int, int]]) -> None:
    """A window with a NaN in its prediction, variance or truth counts as if it were not there."""
    arrays = np.array(values, dtype=np.float64).T.copy()
    n = arrays.shape[1]
    holed = arrays.copy()
    for row, which in holes:
        if row < n:
            holed[which, row] = NAN
    keep = np.isfinite(holed).all(axis=0)
    with_nans = calibration(*holed)
    assert with_nans.count == int(keep.sum()) and with_nans.skipped == n - int(keep.sum())
    if keep.any():
        without = calibration(*arrays[:, keep])
        assert (with_nans.within_1sigma, with_nans.within_2sigma) == (without.within_1sigma, without.within_2sigma)
        assert with_nans.mean_z2 == pytest.approx(without.mean_z2)
    else:
        assert np.isnan(with_nans.within_1sigma) and np.isnan(with_nans.mean_z2)


def test_a_hand_example_and_a_zero_variance() -> None:
    # Errors 1, 3, 0.5 and 0 mm against standard deviations of 2, 2, 1 mm and 0 (a claim of no error).
    result = calibration(np.array([1.0, -3.0, 0.5, 2.0]) * 1e-3, np.array([4.0, 4.0, 1.0, 0.0]) * 1e-6, [0, 0, 0, 2e-3])
    assert result.count == 4
    assert result.within_1sigma == pytest.approx(3 / 4)  # 1 <= 2, 0.5 <= 1, 0 <= 0; not 3 > 2
    assert result.within_2sigma == pytest.approx(1.0)
    assert result.mean_z2 == pytest.approx((0.25 + 2.25 + 0.25 + 0.0) / 4)
    missed = calibration([1e-3], [0.0], [0.0])
    assert missed.within_2sigma == 0.0 and missed.mean_z2 == np.inf
    d = result.to_dict()
    assert d["count"] == 4 and d["expected_within_1sigma"] == EXPECTED_WITHIN_1 and d["mean_z2"] == result.mean_z2


def test_bad_input_names_the_parameter() -> None:
    with pytest.raises(ParameterError, match=r"^variance and truth must hold one value per prediction: 2, 1, 2"):
        calibration([0.1, 0.2], [0.1], [0.1, 0.2])
    with pytest.raises(ParameterError, match=r"^variance must be 0 or more"):
        calibration([0.1], [-0.1], [0.1])
    with pytest.raises(ParameterError, match=r"^starts name windows outside the sequence's 5 traces"):
        window_truth(np.array([3]), 2, np.zeros(5))


@settings(max_examples=60, deadline=None)
@given(
    steps=st.lists(st.one_of(st.floats(-0.2, 0.2), st.just(NAN)), min_size=3, max_size=50),
    span=st.integers(1, 9),
)
def test_a_windows_truth_is_the_sum_of_the_steps_it_spans(steps: list[float], span: int) -> None:
    reference = np.array([NAN, *steps])
    starts = np.arange(0, max(0, reference.size - span))
    got = window_truth(starts, span, reference)
    expected = [sum(reference[s + 1 : s + 1 + span]) for s in starts]  # a NaN step makes the sum NaN
    np.testing.assert_allclose(got, expected, atol=1e-12)
