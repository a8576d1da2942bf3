"""Random processes shared by the synthetic sensors."""

from __future__ import annotations

import numpy as np
from scipy.signal import lfilter


def ou_process(n: int, dt: float, mean: float, std: float, timescale: float, rng: np.random.Generator) -> np.ndarray:
    """An Ornstein-Uhlenbeck process on a uniform grid of ``n`` steps of ``dt`` seconds.

    Stationary from the first sample (it starts drawn from the stationary distribution), with
    the given mean, standard deviation and correlation time. Exact discretisation, so the
    statistics do not depend on ``dt``.
    """
    if n == 0:
        return np.empty(0)
    phi = np.exp(-dt / timescale)
    shocks = rng.standard_normal(n) * std * np.sqrt(1.0 - phi * phi)
    shocks[0] = rng.standard_normal() * std
    return mean + lfilter([1.0], [1.0, -phi], shocks)
