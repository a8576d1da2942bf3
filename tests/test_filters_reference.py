"""``wavelet_denoise`` against an independent reference written from its documented rule.

The rule (docs/loading.md and the filter's docstring): Daubechies-6, level 2, ``symmetric``
extension; per trace, the noise sigma is the median absolute value of the finest detail band
over 0.6745, the threshold is the universal ``sigma * sqrt(2 ln n)``, and every detail band is
soft-thresholded while the approximation is kept. The reference does this one trace at a time
with PyWavelets' own ``threshold(mode="soft")``.
"""

from __future__ import annotations

import numpy as np
import pywt
from hypothesis import given, settings
from hypothesis import strategies as st

from marslgpr_data.datasets.filters import wavelet_denoise

SAMPLES = 200


def _reference_trace(trace: np.ndarray, mode: str = "soft") -> np.ndarray:
    approximation, *details = pywt.wavedec(trace, "db6", mode="symmetric", level=2)
    sigma = np.median(np.abs(details[-1])) / 0.6745  # details[-1] is the finest band, cD1
    threshold = sigma * np.sqrt(2.0 * np.log(trace.size))
    kept = [pywt.threshold(d, threshold, mode=mode) for d in details]
    return pywt.waverec([approximation, *kept], "db6", mode="symmetric")[: trace.size]


def reference(traces: np.ndarray, mode: str = "soft") -> np.ndarray:
    flat = traces.reshape(-1, traces.shape[-1])
    return np.stack([_reference_trace(t, mode) for t in flat]).reshape(traces.shape)


def _bscan(rng: np.random.Generator, k: int, noise_mv: float) -> np.ndarray:
    """k traces of a few Ricker-like reflections that drift from trace to trace, plus white noise."""
    i = np.arange(SAMPLES, dtype=np.float64)
    out = np.zeros((k, SAMPLES))
    for _ in range(4):
        depth = rng.uniform(20, 180) + np.cumsum(rng.normal(0, 0.5, k))
        amplitude = rng.uniform(-20, 20)
        u = (i[None, :] - depth[:, None]) / 3.0
        out += amplitude * (1 - 2 * u**2) * np.exp(-(u**2))
    return out + rng.normal(0.0, noise_mv, out.shape)


def test_wavelet_denoise_is_soft_universal_thresholding_of_db6_level_2() -> None:
    rng = np.random.default_rng(20240117)
    scan = _bscan(rng, 16, 2.0)
    expected = reference(scan)
    out = wavelet_denoise(scan)
    assert out.shape == scan.shape
    np.testing.assert_allclose(out, expected, rtol=0, atol=1e-9 * np.abs(scan).max())
    # The check can tell soft from hard thresholding on this scan, by far more than its tolerance.
    hard = reference(scan, mode="hard")
    assert np.abs(hard - expected).max() > 0.1
    # A batch of windows is each window denoised on its own.
    batch = np.stack([scan[:8], scan[8:]])
    np.testing.assert_allclose(wavelet_denoise(batch), expected.reshape(2, 8, SAMPLES), rtol=0, atol=1e-9 * 60)


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), k=st.integers(1, 10), noise=st.floats(0.05, 10.0))
def test_wavelet_denoise_matches_the_soft_threshold_reference(seed: int, k: int, noise: float) -> None:
    scan = _bscan(np.random.default_rng(seed), k, noise)
    scale = max(1.0, float(np.abs(scan).max()))
    np.testing.assert_allclose(wavelet_denoise(scan), reference(scan), rtol=0, atol=1e-9 * scale)
