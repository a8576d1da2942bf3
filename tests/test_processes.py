"""Random processes of the synthetic sensors."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from marslgpr_data.synth.processes import ou_process


@settings(max_examples=25, deadline=None)
@given(
    mean=st.floats(-5, 5),
    std=st.floats(0.01, 3),
    timescale=st.floats(0.5, 20),
    dt=st.floats(0.005, 1.0),
    seed=st.integers(0, 2**32 - 1),
)
def test_ou_process_is_stationary_with_the_asked_statistics(
    mean: float, std: float, timescale: float, dt: float, seed: int
) -> None:
    n = int(4000 * timescale / dt) // 10 + 20000
    x = ou_process(n, dt, mean, std, timescale, np.random.default_rng(seed))
    assert x.size == n
    # Effective independent samples: n dt / (2 timescale).
    tolerance = 6 * std / np.sqrt(n * dt / (2 * timescale))
    assert x.mean() == pytest.approx(mean, abs=tolerance)
    assert x.std() == pytest.approx(std, rel=0.25)
    lag = max(1, round(timescale / dt))
    rho = np.corrcoef(x[:-lag], x[lag:])[0, 1]
    assert rho == pytest.approx(np.exp(-lag * dt / timescale), abs=0.15)
