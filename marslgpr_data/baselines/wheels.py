"""The rows of the paper's table that need no model: wheel encoders, calibrated wheels, the
mean predictor, the oracle.

Each gives, for every window of a ``SequenceDataset``, a displacement over the window, and goes
through the same overlap-add as a model's predictions (``metrics``): the fair comparison,
since under the paper's metric a window-level estimator has a floor that per-step encoders do
not. ``oracle`` is the true window displacement through the overlap-add: that floor itself.
``calibrated`` divides the encoders by a slip factor per site learned on the training split;
``mean_predictor`` predicts the mean training window displacement for every window (what a
model that learned nothing from the B-scans scores).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping

import numpy as np

from ..datasets import SequenceDataset
from ..errors import DataError, ParameterError
from ..h5 import open_sequence
from ..metrics import DisplacementMetric, DisplacementResult
from .predictions import WindowPredictions


def _windows(ds: SequenceDataset, sequence: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(starts, reference displacement, encoder displacement) of every window of ``sequence``,
    without filtering a B-scan."""
    targets = ds.window_targets(sequence)
    return (
        targets["index"].astype(np.int64),
        targets["displacement"].astype(np.float64),
        targets["wheel_displacement"].astype(np.float64),
    )


def wheels(ds: SequenceDataset) -> list[WindowPredictions]:
    """The encoders' along-track distance over each window (NaN for a file without wheels)."""
    return [WindowPredictions(n, s, w, ds.window - 1) for n, (s, _, w) in _each(ds)]


def oracle(ds: SequenceDataset) -> list[WindowPredictions]:
    """The reference's own window displacement: the best any window-level estimator can score."""
    return [WindowPredictions(n, s, t, ds.window - 1) for n, (s, t, _) in _each(ds)]


def mean_predictor(train: SequenceDataset, ds: SequenceDataset) -> list[WindowPredictions]:
    """The mean window displacement of ``train`` (the reference's), predicted for every window of ``ds``."""
    truths = [t[np.isfinite(t)] for _, (_, t, _) in _each(train)]
    values = np.concatenate(truths) if truths else np.empty(0)
    if not values.size:
        raise DataError("the training windows hold no reference displacement to take a mean of")
    mean = float(values.mean())
    return [WindowPredictions(n, s, np.full(s.size, mean), ds.window - 1) for n, (s, _, _) in _each(ds)]


def _each(ds: SequenceDataset) -> list[tuple[str, tuple[np.ndarray, np.ndarray, np.ndarray]]]:
    return [(name, _windows(ds, name)) for name in ds.sequences]


def slip_factors(train: SequenceDataset, site_of: Callable[[str], str]) -> dict[str, float]:
    """Per site, the distance the encoders report per metre the rover moved, over the training
    windows (both as absolute sums: a window driven backwards counts as far as one driven forwards)."""
    totals: dict[str, list[float]] = {}
    for name, (_, truth, wheel) in _each(train):
        good = np.isfinite(truth) & np.isfinite(wheel)
        site = totals.setdefault(site_of(name), [0.0, 0.0])
        site[0] += float(np.abs(wheel[good]).sum())
        site[1] += float(np.abs(truth[good]).sum())
    factors = {}
    for site, (encoder, moved) in totals.items():
        if not moved > 0 or not encoder > 0:
            raise DataError(
                f"site {site}: the training windows hold no motion with wheel data to learn a slip factor from"
            )
        factors[site] = encoder / moved
    return factors


def calibrated(
    ds: SequenceDataset, factors: Mapping[str, float], site_of: Callable[[str], str]
) -> list[WindowPredictions]:
    """The encoders divided by their site's slip factor (``slip_factors`` of the training split)."""
    out = []
    for prediction in wheels(ds):
        site = site_of(prediction.sequence)
        if site not in factors:
            raise ParameterError(
                "factors",
                f"has no slip factor for site {site!r} of {prediction.sequence} (it has {', '.join(factors)})",
            )
        out.append(
            WindowPredictions(
                prediction.sequence, prediction.starts, prediction.prediction / factors[site], prediction.span
            )
        )
    return out


def score(ds: SequenceDataset, predictions: list[WindowPredictions]) -> list[DisplacementResult]:
    """Each sequence's predictions against its file's reference steps (``aligned/displacement``)."""
    paths = dict(zip(ds.sequences, ds.paths, strict=True))
    results = []
    for p in predictions:
        if p.sequence not in paths:
            raise ParameterError("predictions", f"name sequence {p.sequence!r}, not one of the dataset's")
        with open_sequence(paths[p.sequence]) as f:
            reference = f.read("aligned/displacement")
        results.append(DisplacementMetric(p.span).process(p.sequence, p.starts, p.prediction, reference))
    return results
