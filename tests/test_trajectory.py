"""Trajectory metrics: the yaw-only alignment, the ATE, drift per metre and path length."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from marslgpr_data.errors import ParameterError
from marslgpr_data.metrics import (
    AbsoluteTrajectoryError,
    YawAlignment,
    align_yaw,
    drift_per_metre,
    path_length,
)

NAN = np.nan
seeds = st.integers(0, 2**32 - 1)
dims = st.sampled_from([2, 3])


def _path(seed: int, n: int, dim: int) -> np.ndarray:
    """A random walk of ``n`` positions (steps of about 1 m), somewhere within 50 m of the origin."""
    rng = np.random.default_rng(seed)
    steps = rng.normal(size=(n, dim))
    if dim == 3:
        steps[:, 2] *= 0.1  # a rover mostly drives on the level
    return rng.uniform(-50, 50, size=dim) + np.cumsum(steps, axis=0)


def _rz(yaw: float, dim: int) -> np.ndarray:
    rotation = np.eye(dim)
    rotation[:2, :2] = [[math.cos(yaw), -math.sin(yaw)], [math.sin(yaw), math.cos(yaw)]]
    return rotation


def _angle_between(a: float, b: float) -> float:
    return abs((a - b + math.pi) % (2 * math.pi) - math.pi)


def _rms_centred(points: np.ndarray) -> float:
    centred = points - points.mean(axis=0)
    return float(np.sqrt(np.mean(np.sum(centred**2, axis=1))))


# --- recovering a known yaw and offset -------------------------------------------------------


def test_a_hand_checked_quarter_turn_and_shift() -> None:
    # The estimate drives 1 m along x; the reference saw the same 1 m along y, starting at (5, 5):
    # a counter-clockwise quarter turn (+π/2, not -π/2), then a shift by (5, 5).
    alignment = align_yaw(np.array([[0.0, 0.0], [1.0, 0.0]]), np.array([[5.0, 5.0], [5.0, 6.0]]))
    assert alignment.yaw == pytest.approx(math.pi / 2)
    np.testing.assert_allclose(alignment.translation, [5.0, 5.0], atol=1e-12)
    np.testing.assert_allclose(alignment.apply(np.array([[2.0, 0.0]])), [[5.0, 7.0]], atol=1e-12)
    # A half turn is reported as +π, the upper end of (-π, π].
    half = align_yaw(np.array([[0.0, 0.0], [1.0, 0.0]]), np.array([[0.0, 0.0], [-1.0, 0.0]]))
    assert half.yaw == pytest.approx(math.pi)
    np.testing.assert_allclose(half.translation, [0.0, 0.0], atol=1e-12)


@settings(max_examples=150, deadline=None)
@given(
    seed=seeds,
    n=st.integers(3, 40),
    dim=dims,
    yaw=st.floats(-math.pi, math.pi, exclude_min=True),
    offset=arrays(np.float64, 3, elements=st.floats(-1000, 1000)),
)
def test_a_rotated_and_shifted_trajectory_aligns_back_to_zero(
    seed: int, n: int, dim: int, yaw: float, offset: np.ndarray
) -> None:
    estimate = _path(seed, n, dim)
    translation = offset[:dim]
    reference = estimate @ _rz(yaw, dim).T + translation
    alignment = align_yaw(estimate, reference)
    assert -math.pi < alignment.yaw <= math.pi
    assert _angle_between(alignment.yaw, yaw) < 1e-9
    np.testing.assert_allclose(alignment.translation, translation, atol=1e-7)
    np.testing.assert_allclose(alignment.apply(estimate), reference, atol=1e-7)
    result = AbsoluteTrajectoryError().compute(estimate, reference)
    assert result.n == n
    assert result.rmse_m < 1e-7 and result.max_m < 1e-7
    assert _angle_between(result.alignment.yaw, yaw) < 1e-9
    # Without the alignment the same pair is far apart (unless nothing was moved at all).
    unaligned = AbsoluteTrajectoryError(align=False).compute(estimate, reference)
    np.testing.assert_allclose(unaligned.errors, np.linalg.norm(estimate - reference, axis=1))
    assert unaligned.alignment is None


# --- no more freedom than yaw and translation ------------------------------------------------


@settings(max_examples=60, deadline=None)
@given(seed=seeds, n=st.integers(3, 30), dim=dims, yaw=st.floats(-3.1, 3.1))
def test_a_scale_is_never_fitted(seed: int, n: int, dim: int, yaw: float) -> None:
    reference = _path(seed, n, dim)
    estimate = 1.1 * reference @ _rz(yaw, dim).T + 3.0
    result = AbsoluteTrajectoryError().compute(estimate, reference)
    # With a rotation R, |1.1 R p - p| >= 0.1 |p| for every centred p, with equality at the right
    # yaw: the best a rigid yaw fit can do leaves exactly 10 % of the spread.
    np.testing.assert_allclose(result.rmse_m, 0.1 * _rms_centred(reference), rtol=1e-9)
    assert _angle_between(result.alignment.yaw, -yaw) < 1e-9


@settings(max_examples=60, deadline=None)
@given(seed=seeds, n=st.integers(5, 30), roll=st.floats(0.05, 3.0), sign=st.sampled_from([-1.0, 1.0]))
def test_a_roll_is_never_fitted(seed: int, n: int, roll: float, sign: float) -> None:
    reference = _path(seed, n, 3)
    reference[:, 2] = 0.0  # a level drive: a roll about x lifts y into z
    assume(np.std(reference[:, 1]) > 0.1)
    c, s = math.cos(sign * roll), math.sin(sign * roll)
    estimate = reference @ np.array([[1, 0, 0], [0, c, -s], [0, s, c]]).T
    result = AbsoluteTrajectoryError().compute(estimate, reference)
    # A rotation about z never changes z, and a z shift removes only the mean: the z error
    # s·(y - mean y) stays, so the RMSE is at least |sin roll| · std(y).
    bound = abs(s) * float(np.std(reference[:, 1]))
    assert result.rmse_m >= bound * (1 - 1e-9)
    assert result.rmse_m > 1e-3


@settings(max_examples=60, deadline=None)
@given(seed=seeds, n=st.integers(3, 30))
def test_a_reflection_is_never_fitted(seed: int, n: int) -> None:
    reference = _path(seed, n, 2)
    centred = reference - reference.mean(axis=0)
    smallest = float(np.linalg.eigvalsh(centred.T @ centred)[0])
    assume(smallest / n > 1e-2)  # not on one line (a mirrored line is a rotated line)
    estimate = reference * [1.0, -1.0]
    result = AbsoluteTrajectoryError().compute(estimate, reference)
    # Rotation ∘ mirror is a mirror about some line; the best one leaves 4·λ_min of the scatter.
    np.testing.assert_allclose(result.rmse_m, 2 * math.sqrt(smallest / n), rtol=1e-7)
    assert result.rmse_m > 0.1


# --- the closed form is the least-squares optimum --------------------------------------------


def _brute_force(estimate: np.ndarray, reference: np.ndarray) -> tuple[float, np.ndarray, float, float]:
    """Grid search over yaw, each yaw with its best translation (minus the mean residual), the
    grid refined twice around the best: (yaw, translation, least cost, the cost's range)."""

    def costs(yaws: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        rotated = np.einsum("kij,nj->kni", np.stack([_rz(y, estimate.shape[1]) for y in yaws]), estimate)
        residual = rotated - reference
        translation = -residual.mean(axis=1)
        return np.sum((residual + translation[:, None, :]) ** 2, axis=(1, 2)), translation

    yaws = np.linspace(-math.pi, math.pi, 3601)
    cost, _ = costs(yaws)
    spread = float(cost.max() - cost.min())
    best, step = yaws[np.argmin(cost)], yaws[1] - yaws[0]
    for _ in range(2):
        yaws = np.linspace(best - 2 * step, best + 2 * step, 801)
        cost, translations = costs(yaws)
        best, step = yaws[np.argmin(cost)], yaws[1] - yaws[0]
    k = int(np.argmin(cost))
    return float(best), translations[k], float(cost[k]), spread


@settings(max_examples=25, deadline=None)
@given(seed=seeds, n=st.integers(2, 8), dim=dims, yaw=st.floats(-math.pi, math.pi), noise=st.floats(0.0, 3.0))
def test_it_equals_a_brute_force_search(seed: int, n: int, dim: int, yaw: float, noise: float) -> None:
    rng = np.random.default_rng(seed)
    estimate = _path(seed, n, dim)
    reference = estimate @ _rz(yaw, dim).T + rng.uniform(-20, 20, dim) + rng.normal(scale=noise, size=(n, dim))
    alignment = align_yaw(estimate, reference)
    cost = float(np.sum((alignment.apply(estimate) - reference) ** 2))
    brute_yaw, brute_translation, brute_cost, spread = _brute_force(estimate, reference)
    assert cost <= brute_cost + 1e-9 * (1 + brute_cost)  # nothing on the grid does better
    assert brute_cost - cost <= 1e-6 * (1 + cost)  # and the grid's best is as good
    if spread > 1e-2:  # the yaw is well defined
        assert _angle_between(alignment.yaw, brute_yaw) < 1e-4
        np.testing.assert_allclose(alignment.translation, brute_translation, atol=1e-3)


# --- valid rows and errors -------------------------------------------------------------------


def test_rows_with_nan_on_either_side_are_left_out() -> None:
    estimate = _path(3, 12, 3)
    reference = estimate @ _rz(0.7, 3).T + [1.0, -2.0, 0.5]
    reference += np.random.default_rng(4).normal(scale=0.05, size=reference.shape)
    dirty_estimate, dirty_reference = estimate.copy(), reference.copy()
    dirty_estimate[[2, 5]] = NAN
    dirty_reference[[2, 5]] = 1e6  # would ruin the fit if it were used
    dirty_reference[7, 2] = NAN  # one coordinate is enough to leave a row out
    dirty_estimate[7] = -1e6
    keep = [i for i in range(12) if i not in (2, 5, 7)]

    clean = AbsoluteTrajectoryError().compute(estimate[keep], reference[keep])
    dirty = AbsoluteTrajectoryError().compute(dirty_estimate, dirty_reference, stamps=np.arange(12) * 0.5)
    assert dirty.n == 9
    assert dirty.rows.tolist() == keep
    np.testing.assert_allclose(dirty.stamps, np.array(keep) * 0.5)
    assert dirty.alignment.yaw == pytest.approx(clean.alignment.yaw)
    np.testing.assert_allclose(dirty.alignment.translation, clean.alignment.translation)
    np.testing.assert_allclose(dirty.errors, clean.errors)
    assert (dirty.rmse_m, dirty.mean_m, dirty.max_m) == pytest.approx((clean.rmse_m, clean.mean_m, clean.max_m))
    assert align_yaw(dirty_estimate, dirty_reference).yaw == pytest.approx(clean.alignment.yaw)
    assert dirty.rmse_m < 0.2


def test_too_few_valid_rows_is_a_clear_error_naming_the_argument() -> None:
    good = np.array([[0.0, 0.0], [1.0, 0.0], [2.0, 1.0]])
    one_row = np.array([[0.0, 0.0], [NAN, 0.0], [NAN, NAN]])
    with pytest.raises(ParameterError, match=r"estimate has 1 row without NaN, of 3; .* at least 2") as raised:
        align_yaw(one_row, good)
    assert raised.value.parameter == "estimate"
    with pytest.raises(ParameterError) as raised:
        AbsoluteTrajectoryError().compute(good, one_row)
    assert raised.value.parameter == "reference"
    # Two finite rows each, but never the same two.
    with pytest.raises(ParameterError, match="share only 1 row without NaN in either") as raised:
        drift_per_metre(np.array([[0.0, 0], [1, 0], [NAN, 0]]), np.array([[0.0, 0], [NAN, 0], [2, 0]]))
    assert raised.value.parameter == "estimate"
    # Without aligning, one pose can be scored; none cannot.
    single = AbsoluteTrajectoryError(align=False).compute(good[:1] + np.array([0.3, 0.0]), good[:1])
    assert single.n == 1 and single.rmse_m == pytest.approx(0.3)
    with pytest.raises(ParameterError, match="at least 1"):
        AbsoluteTrajectoryError(align=False).compute(np.empty((0, 2)), np.empty((0, 2)))


def test_bad_shapes_and_arguments_are_named() -> None:
    points = np.zeros((4, 3))
    for estimate, reference, name in [
        (np.zeros((4, 4)), np.zeros((4, 4)), "estimate"),
        (np.zeros(4), np.zeros(4), "estimate"),
        (points, np.zeros((4, 2)), "reference"),
        (points, np.zeros((5, 3)), "reference"),
    ]:
        with pytest.raises(ParameterError) as raised:
            align_yaw(estimate, reference)
        assert raised.value.parameter == name
    with pytest.raises(ParameterError) as raised:
        AbsoluteTrajectoryError().compute(points, points, stamps=np.arange(3))
    assert raised.value.parameter == "stamps"
    with pytest.raises(ParameterError) as raised:
        AbsoluteTrajectoryError(align="yes")  # type: ignore[arg-type]
    assert raised.value.parameter == "align"
    with pytest.raises(ParameterError) as raised:
        align_yaw(_path(1, 4, 3), _path(2, 4, 3)).apply(np.zeros((2, 2)))
    assert raised.value.parameter == "points"


def test_ate_statistics_and_the_alignment_object() -> None:
    reference = np.array([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0]])
    estimate = reference + np.array([[3.0, 0.0], [0.0, 4.0], [0.0, 0.0]])
    result = AbsoluteTrajectoryError(align=False).compute(estimate, reference)
    np.testing.assert_allclose(result.errors, [3.0, 4.0, 0.0])
    assert result.rmse_m == pytest.approx(math.sqrt(25 / 3))
    assert result.mean_m == pytest.approx(7 / 3) and result.max_m == 4.0
    assert result.to_dict()["alignment"] is None
    alignment = YawAlignment(0.5, [1.0, 2.0, 3.0])
    assert alignment.dim == 3 and alignment.translation.dtype == np.float64
    with pytest.raises(dataclasses.FrozenInstanceError):
        alignment.yaw = 0.0  # type: ignore[misc]
    with pytest.raises(ValueError):
        alignment.translation[0] = 9.0
    np.testing.assert_allclose(alignment.rotation @ alignment.rotation.T, np.eye(3), atol=1e-15)
    np.testing.assert_allclose(alignment.apply(np.array([0.0, 0.0, 0.0])), [1.0, 2.0, 3.0])


# --- drift and path length -------------------------------------------------------------------


def test_a_straight_10_m_path_ending_0_1_m_off_drifts_1_percent() -> None:
    x = np.linspace(0.0, 10.0, 101)
    reference = np.stack([x, np.zeros_like(x)], axis=1)
    estimate = np.stack([x, 0.01 * x], axis=1)  # wandering off sideways, 0.1 m at the end
    drift = drift_per_metre(estimate, reference)
    assert drift.final_error_m == pytest.approx(0.1)
    assert drift.distance_m == pytest.approx(10.0)
    assert drift.drift_percent == pytest.approx(1.0)
    assert drift.drift_per_metre == pytest.approx(0.01)
    assert drift.n == 101 and drift.alignment is None
    # The yaw alignment absorbs a steady heading error: aligned drift is not comparable.
    aligned = drift_per_metre(estimate, reference, align=True)
    assert aligned.alignment is not None and aligned.drift_percent < 0.1
    # The last valid row is the end: a lost final pose does not count, nor its distance.
    estimate[-1] = NAN
    drift = drift_per_metre(estimate, reference)
    assert drift.distance_m == pytest.approx(9.9)
    assert drift.final_error_m == pytest.approx(0.099)
    # 3-D, the error in z counts too.
    flat = np.concatenate([reference, np.zeros((101, 1))], axis=1)
    lifted = flat.copy()
    lifted[-1, 2] = 0.1
    assert drift_per_metre(lifted, flat).drift_percent == pytest.approx(1.0)


def test_drift_needs_a_reference_that_moves() -> None:
    still = np.zeros((5, 2))
    with pytest.raises(ParameterError, match="does not move") as raised:
        drift_per_metre(still + 1.0, still)
    assert raised.value.parameter == "reference"


def test_path_length() -> None:
    assert path_length(np.array([[0.0, 0.0], [3.0, 4.0], [3.0, 0.0]])) == pytest.approx(9.0)
    assert path_length(np.array([[0.0, 0.0, 0.0], [NAN, 5.0, 5.0], [0.0, 3.0, 4.0]])) == pytest.approx(5.0)
    assert path_length(np.array([[1.0, 2.0]])) == 0.0
    assert path_length(np.empty((0, 3))) == 0.0
    with pytest.raises(ParameterError) as raised:
        path_length(np.zeros((3, 1)))
    assert raised.value.parameter == "points"


# --- evo, if present (never a dependency: GPL) -----------------------------------------------


def test_agrees_with_evo_where_evo_has_a_mode() -> None:
    evo_metrics = pytest.importorskip("evo.core.metrics")
    from evo.core.trajectory import PoseTrajectory3D

    rng = np.random.default_rng(8)
    reference = _path(8, 50, 3)
    estimate = reference @ _rz(0.3, 3).T + [2.0, 1.0, 0.0] + rng.normal(scale=0.1, size=(50, 3))

    def trajectory(points: np.ndarray) -> PoseTrajectory3D:
        quaternions = np.tile([1.0, 0.0, 0.0, 0.0], (len(points), 1))
        return PoseTrajectory3D(points, quaternions, np.arange(len(points), dtype=np.float64))

    def evo_rmse(align: bool) -> float:
        est = trajectory(estimate)
        if align:
            est.align(trajectory(reference), correct_scale=False)
        ape = evo_metrics.APE(evo_metrics.PoseRelation.translation_part)
        ape.process_data((trajectory(reference), est))
        return float(ape.get_statistic(evo_metrics.StatisticsType.rmse))

    ours = AbsoluteTrajectoryError(align=False).compute(estimate, reference).rmse_m
    assert ours == pytest.approx(evo_rmse(False))
    # evo's SE(3) fit has more freedom than yaw: never worse than ours.
    assert evo_rmse(True) <= AbsoluteTrajectoryError().compute(estimate, reference).rmse_m + 1e-9
