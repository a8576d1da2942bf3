"""Property tests of the paper's B-scan filters."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from marslgpr_data.datasets.filters import (
    FilterChain,
    background_removal,
    dewow,
    resolve_filters,
    sec_gain,
    sec_gain_curve,
    wavelet_denoise,
)
from marslgpr_data.errors import MarsLGPRError, ParameterError
from marslgpr_data.topics import load_topics

windows = arrays(np.float64, st.tuples(st.integers(1, 12), st.just(200)), elements=st.floats(-60, 60))
batches = arrays(
    np.float64, st.tuples(st.integers(1, 4), st.integers(1, 10), st.just(200)), elements=st.floats(-60, 60)
)


@settings(max_examples=60, deadline=None)
@given(windows)
def test_background_removal_leaves_zero_mean_at_every_sample(x: np.ndarray) -> None:
    np.testing.assert_allclose(background_removal(x).mean(axis=0), 0.0, atol=1e-9)


@settings(max_examples=60, deadline=None)
@given(coefficients=arrays(np.float64, 4, elements=st.floats(-50, 50)), k=st.integers(1, 6))
def test_dewow_removes_any_cubic_exactly(coefficients: np.ndarray, k: int) -> None:
    i = np.arange(200, dtype=np.float64)
    s = i / 199.0  # a cubic in i is a cubic in i / 199: the same space, kept well scaled
    cubic = np.polynomial.polynomial.polyval(s, coefficients)
    out = dewow(np.tile(cubic, (k, 1)))
    np.testing.assert_allclose(out, 0.0, atol=1e-8 * max(1.0, np.abs(cubic).max()))


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), sigma=st.floats(0.1, 10))
def test_dewow_leaves_a_zero_mean_noise_trace_nearly_unchanged(seed: int, sigma: float) -> None:
    noise = np.random.default_rng(seed).normal(0.0, sigma, (8, 200))
    change = np.linalg.norm(dewow(noise) - noise, axis=1) / np.linalg.norm(noise, axis=1)
    assert change.max() < 0.4  # a cubic takes 4 of 200 dimensions: about 14 % of the norm


@settings(max_examples=60, deadline=None)
@given(a=st.floats(0, 0.05), b=st.floats(0, 2), t=st.integers(1, 199))
def test_sec_gain_matches_the_formula_and_is_constant_from_t(a: float, b: float, t: int) -> None:
    gamma = sec_gain_curve(200, a, b, t)
    expected = [(i**b) * np.exp(a * i) if i < t else (t**b) * np.exp(a * t) for i in range(200)]
    np.testing.assert_allclose(gamma, expected, rtol=1e-12)
    assert np.all(gamma[t:] == gamma[t])
    x = np.ones((3, 200))
    np.testing.assert_allclose(sec_gain(x, a, b, t), np.tile(gamma, (3, 1)))


def test_sec_gain_defaults_are_the_papers() -> None:
    gamma = sec_gain_curve(200)
    assert gamma[0] == 1.0 and gamma[100] == pytest.approx(np.exp(1.5)) and gamma[199] == gamma[100]


@settings(max_examples=30, deadline=None)
@given(batches)
def test_batched_and_single_window_paths_are_identical(x: np.ndarray) -> None:
    chain = FilterChain.paper()
    for f in (background_removal, dewow, sec_gain, wavelet_denoise, chain):
        batched = f(x)
        single = np.stack([f(w) for w in x])
        np.testing.assert_array_equal(batched, single)


def test_denoising_lowers_the_error_against_a_clean_synthetic_trace() -> None:
    from marslgpr_data.synth import SITES, Radar, Subsurface

    rng = np.random.default_rng(0)
    ground = Subsurface.generate(SITES["wash"], (-10, -10, 10, 10), rng)
    radar = Radar(ground, SITES["wash"].noise_mv, load_topics().gpr)
    clean = radar.clean(np.column_stack([np.linspace(0, 5, 50), np.zeros(50)]))
    for sigma in (0.4, 1.0, 3.0):
        noisy = clean + rng.normal(0.0, sigma, clean.shape)
        before = np.mean((noisy - clean) ** 2)
        after = np.mean((wavelet_denoise(noisy) - clean) ** 2)
        assert after < 0.8 * before, (sigma, before, after)


def test_a_flat_window_stays_finite() -> None:
    out = FilterChain.paper()(np.full((10, 200), 7.0))
    assert np.isfinite(out).all() and np.abs(out).max() < 1e-9


def test_chains_from_names_and_parameters() -> None:
    assert resolve_filters("paper").names() == ["background_removal", "dewow", "sec_gain", "wavelet_denoise"]
    assert resolve_filters(None).names() == []
    chain = resolve_filters(["dewow", ("sec_gain", {"a": 0.01, "t": 80})])
    x = np.random.default_rng(1).normal(size=(10, 200))
    np.testing.assert_allclose(chain(x), sec_gain(dewow(x), a=0.01, t=80).astype(np.float32), rtol=1e-6)
    with pytest.raises(ValueError, match="unknown filter 'gain'"):
        resolve_filters(["gain"])
    with pytest.raises(ValueError, match="filters must be"):
        resolve_filters("papers")


@pytest.mark.parametrize(
    "filters",
    [
        "papr",
        ["gain"],
        {"dewow": {}, "gain": {}},
        [("sec_gain", {"alpha": 0.01})],
        [("dewow", {"traces": 1})],
        [("dewow", {"degree": 2}, "extra")],
        [42],
        42,
        FilterChain((("nope", {}),)),
    ],
)
def test_a_bad_filter_argument_raises_a_parameter_error_on_filters(filters: object) -> None:
    with pytest.raises(MarsLGPRError) as caught:
        resolve_filters(filters)  # type: ignore[arg-type]
    assert isinstance(caught.value, ParameterError) and caught.value.parameter == "filters"


def test_a_parameter_value_a_filter_refuses_is_caught_by_check() -> None:
    chain = resolve_filters([("wavelet_denoise", {"wavelet": "db66"})])
    with pytest.raises(ParameterError, match=r"filters cannot run on a window of shape .*db66"):
        chain.check((10, 200))
    FilterChain.paper().check((10, 200))
