"""The paper's B-scan pre-processing, as small vectorised functions.

Every filter takes an array of traces whose last axis is the samples and whose second-to-last
axis is the traces of a window: one window ``(k, samples)`` or a batch ``(batch, k, samples)``
alike, with no Python loop per trace. ``FilterChain`` composes them by name; the paper's order
(background removal, dewow, SEC gain, wavelet denoising) is ``FilterChain.paper()``.
"""

from __future__ import annotations

import inspect
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from functools import cache
from typing import Any

import numpy as np
import pywt

from ..errors import ParameterError


def background_removal(traces: np.ndarray) -> np.ndarray:
    """Subtract, at every sample, the mean over the window's k traces (paper eq. 2)."""
    return traces - traces.mean(axis=-2, keepdims=True)


@cache
def _polynomial_projector(samples: int, degree: int) -> np.ndarray:
    # Orthonormal basis of the polynomials of the given degree over i = 0 .. samples-1, from a
    # QR of the Vandermonde matrix of i scaled to [0, 1] (the same space, well conditioned).
    i = np.linspace(0.0, 1.0, samples)
    q, _ = np.linalg.qr(np.vander(i, degree + 1, increasing=True))
    return q @ q.T


def dewow(traces: np.ndarray, degree: int = 3) -> np.ndarray:
    """Subtract from each trace its least-squares polynomial of ``degree`` (paper eqs. 3 to 5)."""
    projector = _polynomial_projector(traces.shape[-1], degree)
    return traces - traces @ projector.T


def sec_gain_curve(samples: int, a: float = 0.015, b: float = 0.0, t: int = 100) -> np.ndarray:
    """gamma_i = i**b * exp(a * i) for i < T, held at T**b * exp(a * T) from i = T on (paper eq. 6)."""
    i = np.minimum(np.arange(samples, dtype=np.float64), t)
    return np.power(i, b) * np.exp(a * i)


def sec_gain(traces: np.ndarray, a: float = 0.015, b: float = 0.0, t: int = 100) -> np.ndarray:
    """Spreading and exponential compensation: multiply sample i by ``sec_gain_curve``."""
    return traces * sec_gain_curve(traces.shape[-1], a, b, t)


def wavelet_denoise(traces: np.ndarray, wavelet: str = "db6", level: int = 2, mode: str = "symmetric") -> np.ndarray:
    """Daubechies-6 wavelet denoising of each trace (the paper names only the wavelet).

    The choices, since the paper does not state them:
    - threshold: the universal ("VisuShrink") threshold ``sigma * sqrt(2 ln n)`` of Donoho and
      Johnstone, soft thresholding, the noise ``sigma`` of each trace estimated robustly from its
      finest detail band (median absolute value / 0.6745);
    - level 2: with 100 ps sampling the two finest detail bands hold 1.25 to 5 GHz, above the
      band of a 500 MHz antenna, so they are mostly noise; the next bands (0.3 to 1.25 GHz) are
      the signal itself, and thresholding them erodes weak reflections. Measured on synthetic
      traces, level 2 halves the error for 1 to 3 mV of noise, where level 4 (the deepest
      PyWavelets allows for 200 samples) made it worse at 0.4 mV;
    - ``symmetric`` extension (the PyWavelets default), which adds no jumps at the ends of a
      trace as zero padding would.
    """
    samples = traces.shape[-1]
    coefficients = pywt.wavedec(traces, wavelet, mode=mode, level=level, axis=-1)
    sigma = np.median(np.abs(coefficients[-1]), axis=-1, keepdims=True) / 0.6745
    threshold = sigma * np.sqrt(2.0 * np.log(samples))
    # Soft thresholding written out: pywt.threshold divides by the magnitude and turns the
    # all-zero bands of a flat window (background removal of identical traces) into NaN.
    denoised = [coefficients[0]] + [np.sign(d) * np.maximum(np.abs(d) - threshold, 0.0) for d in coefficients[1:]]
    return pywt.waverec(denoised, wavelet, mode=mode, axis=-1)[..., :samples]


FILTERS: dict[str, Callable[..., np.ndarray]] = {
    "background_removal": background_removal,
    "dewow": dewow,
    "sec_gain": sec_gain,
    "wavelet_denoise": wavelet_denoise,
}
PAPER_ORDER = ("background_removal", "dewow", "sec_gain", "wavelet_denoise")

Step = str | tuple[str, Mapping[str, Any]]


@dataclass(frozen=True)
class FilterChain:
    """Filters applied in order; each step is a name or ``(name, {parameter: value})``."""

    steps: tuple[tuple[str, Mapping[str, Any]], ...] = field(default_factory=tuple)

    @classmethod
    def from_config(cls, config: Sequence[Step] | Mapping[str, Mapping[str, Any]]) -> FilterChain:
        """A chain from names and ``(name, {parameter: value})`` pairs, or a ``{name: parameters}``
        mapping; ``ParameterError`` (on ``filters``) for an unknown filter or parameter."""
        if isinstance(config, Mapping):
            items: Any = config.items()
        elif isinstance(config, Sequence) and not isinstance(config, str):
            items = config
        else:
            raise ParameterError("filters", f"must be a list of steps or a mapping of filters, not {config!r}")
        return cls(tuple(_step(step) for step in items))

    @classmethod
    def paper(cls) -> FilterChain:
        return cls.from_config(PAPER_ORDER)

    def __call__(self, traces: np.ndarray) -> np.ndarray:
        """The filtered traces as float32, always a new array (a chain without steps copies them:
        a caller may change what it gets in place)."""
        if not self.steps:
            return np.array(traces, dtype=np.float32, copy=True)
        out = np.asarray(traces, dtype=np.float64)
        for name, params in self.steps:
            out = FILTERS[name](out, **params)
        return out.astype(np.float32)

    def names(self) -> list[str]:
        return [name for name, _ in self.steps]

    def check(self, shape: tuple[int, ...]) -> None:
        """Run the chain once on zeros of ``shape``, so that a parameter value a filter refuses
        (an unknown wavelet, a string for a number) raises ``ParameterError`` now, not on the
        first sample in a DataLoader worker."""
        try:
            self(np.zeros(shape))
        except (TypeError, ValueError) as exc:
            raise ParameterError("filters", f"cannot run on a window of shape {shape}: {exc}") from None


def resolve_filters(filters: str | FilterChain | Sequence[Step] | None) -> FilterChain:
    """``"paper"``, ``None`` (no filter, the paper's ablation), a chain, or a config list."""
    if filters is None:
        return FilterChain()
    if isinstance(filters, FilterChain):
        for step in filters.steps:
            _step(step)
        return filters
    if filters == "paper":
        return FilterChain.paper()
    if isinstance(filters, str):
        raise ParameterError("filters", f"must be 'paper', None, a FilterChain or a list of steps, not {filters!r}")
    return FilterChain.from_config(filters)


def _filter(name: object) -> Callable[..., np.ndarray]:
    if not isinstance(name, str) or name not in FILTERS:
        raise ParameterError("filters", f"names an unknown filter {name!r}; choose from {', '.join(FILTERS)}")
    return FILTERS[name]


def _step(step: object) -> tuple[str, dict[str, Any]]:
    """One step of a config as ``(name, parameters)``, its parameter names checked against the filter's."""
    if isinstance(step, str):
        name, params = step, {}
    elif isinstance(step, Sequence) and len(step) == 2 and isinstance(step[1], Mapping):
        name, params = step[0], dict(step[1])
    else:
        raise ParameterError("filters", f"has a step {step!r} that is neither a name nor (name, {{parameter: value}})")
    function = _filter(name)
    try:
        inspect.signature(function).bind(None, **params)
    except TypeError:
        takes = [p for p in inspect.signature(function).parameters][1:]
        raise ParameterError(
            "filters", f"gives {name} the parameters {', '.join(sorted(params))}; it takes {', '.join(takes)}"
        ) from None
    return name, params
