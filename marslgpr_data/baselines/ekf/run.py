"""``run_ekf``: one sequence through the EKF, one state per GPR stamp.

Every measurement is taken in time order (at equal stamps: wheels, IMU, then the GPR): the
filter predicts to its stamp and fuses it. At every GPR stamp the posterior is recorded, so the
trajectory lines up with the file's ``aligned/position``; the GPR's position measurement at
trace t is built on the posterior recorded at trace t - 1.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ...errors import ParameterError
from ...h5 import SequenceFile
from ..predictions import PredictionsFile, WindowPredictions
from .config import EKFConfig
from .filter import EKF, YAW, X, Y, selector
from .measurements import SequenceMeasurements, sequence_measurements


@dataclass(frozen=True, eq=False)
class EKFTrajectory:
    """The filter's estimate at each GPR stamp of one sequence."""

    sequence: str
    stamps: np.ndarray
    """(N,) ``gpr/stamps``, seconds since the Unix epoch."""
    position: np.ndarray
    """(N, 2) x, y in the reference's map frame (metres); NaN before the run's start (a
    reference that starts after the GPR), as are ``yaw``, ``covariance`` and ``state`` there."""
    yaw: np.ndarray
    """(N,) radians in (-pi, pi] (``np.unwrap`` it to compare with ``aligned/yaw``)."""
    covariance: np.ndarray
    """(N, 3, 3) of x, y, yaw."""
    state: np.ndarray
    """(N, 8) the whole state (``config.STATE``)."""
    streams: tuple[str, ...]
    """The streams fused, e.g. ``("wheels", "imu", "gpr")``."""
    accepted: dict[str, int]
    """Measurements fused, per stream."""
    rejected: dict[str, int]
    """Measurements the Mahalanobis gate rejected, per stream."""

    def __len__(self) -> int:
        return int(self.stamps.size)


def run_ekf(
    path: str | Path | SequenceFile | SequenceMeasurements,
    *,
    predictions: WindowPredictions | PredictionsFile | str | Path | None = None,
    streams: Sequence[str] | None = None,
    config: EKFConfig | None = None,
) -> EKFTrajectory:
    """The EKF over one converted sequence (a path, an open ``SequenceFile``, or what
    ``sequence_measurements`` made of one), from its start (``SequenceMeasurements.first_row``:
    the reference's first valid GPR stamp, else the first) to its last GPR stamp.

    ``predictions``: a model's window predictions of the sequence, fused as the ``gpr`` stream.
    ``streams``: which of ``wheels``, ``imu``, ``gpr`` to fuse (each must be there); None: what
    the file has. ``config``: None for the packaged defaults (``EKFConfig.default()``).
    """
    config = config if config is not None else EKFConfig.default()
    if isinstance(path, SequenceMeasurements):
        if predictions is not None or streams is not None:
            raise ParameterError("predictions", "and streams are chosen by sequence_measurements, not given again")
        measurements = path
    else:
        measurements = sequence_measurements(path, predictions=predictions, streams=streams, config=config)
    return _run(measurements, config)


def _run(m: SequenceMeasurements, config: EKFConfig) -> EKFTrajectory:
    stamps = m.stamps
    n, start, end = stamps.size, float(stamps[m.first_row]), float(stamps[-1])
    k_gpr = len(m.streams)
    later = np.arange(m.first_row, n)
    kinds = [np.full(len(s), k) for k, s in enumerate(m.streams)] + [np.full(later.size, k_gpr)]
    rows = [np.arange(len(s)) for s in m.streams] + [later]
    times = np.concatenate([s.stamps for s in m.streams] + [stamps[later]])
    kind, row = np.concatenate(kinds), np.concatenate(rows)
    keep = (times >= start) & (times <= end)
    order = np.lexsort((kind[keep], times[keep]))  # in time; at equal stamps wheels, IMU, then the GPR
    events = zip(times[keep][order].tolist(), kind[keep][order].tolist(), row[keep][order].tolist(), strict=True)

    ekf = EKF(config, state=m.initial_state, stamp=start)
    eye = np.eye(8)
    select = [selector(s.indices) for s in m.streams]
    picks = [eye[list(s.indices)] for s in m.streams]
    values = [list(s.values) for s in m.streams]
    covariances = [s.covariance for s in m.streams]
    yaws = [tuple(k for k, i in enumerate(s.indices) if i == YAW) for s in m.streams]
    accepted, rejected = [0] * (k_gpr + 1), [0] * (k_gpr + 1)
    gpr = m.gpr
    gpr_select, gpr_pick = selector((X, Y)), eye[[X, Y]]
    out_state = np.full((n, 8), np.nan)  # the rows before the start stay NaN
    out_covariance = np.full((n, 3, 3), np.nan)
    previous: tuple[float, float] | None = None
    for t, k, i in events:
        dt = t - ekf._stamp
        if dt > 0:
            ekf._predict(dt)
            ekf._stamp = t
        if k < k_gpr:
            if ekf._correct(select[k], picks[k], values[k][i], covariances[k], yaws[k]):
                accepted[k] += 1
            else:
                rejected[k] += 1
            continue
        z = None if gpr is None or previous is None else gpr.position(i, previous, float(ekf._x[YAW]))
        if z is not None:
            if ekf._correct(gpr_select, gpr_pick, np.array(z), eye[:2, :2] * gpr.variance[i], ()):
                accepted[k] += 1
            else:
                rejected[k] += 1
        out_state[i] = ekf._x
        out_covariance[i] = ekf._p[:3, :3]
        previous = (float(ekf._x[X]), float(ekf._x[Y]))
    names = m.names
    counts = [(s.name, k) for k, s in enumerate(m.streams)] + ([("gpr", k_gpr)] if gpr is not None else [])
    return EKFTrajectory(
        m.sequence,
        stamps,
        out_state[:, :2].copy(),
        out_state[:, YAW].copy(),
        out_covariance,
        out_state,
        names,
        {name: accepted[k] for name, k in counts},
        {name: rejected[k] for name, k in counts},
    )
