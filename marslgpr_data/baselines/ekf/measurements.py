"""What the EKF fuses, read from a converted sequence file (docs/ekf.md).

- ``wheels``: the encoders' body velocity ``wheels/linear_velocity`` as vx, vy = 0 (the
  non-holonomic constraint) and the yaw rate ``wheels/angular_velocity`` (left out where the
  file has none: a distance encoder), averaged into bins of ``1 / wheels_rate_hz`` seconds.
- ``imu``: the yaw ``imu/yaw`` (relative to its own at the start, turned into the initial
  pose's, unless ``imu_relative`` is off), the yaw rate ``imu/angular_velocity[:, 2]`` and, if
  configured, the body acceleration ``imu/linear_acceleration[:, :2]`` with gravity removed,
  averaged into bins of ``1 / imu_rate_hz`` seconds.
- ``gpr``: a model's window predictions spread over the steps between consecutive traces
  (``metrics.overlap_add``); at trace t the step d_t becomes a position measurement built on the
  filter's own position at trace t - 1 (the paper's construction; ``run_ekf`` builds it), with a
  variance per step raised while the rover turns.

Every stream is optional: ``streams=None`` fuses what the file has (and the GPR when predictions
are given); a stream asked for by name that the file lacks is a ``DataError``.
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ...errors import DataError, ParameterError
from ...h5 import SequenceFile, open_sequence
from ...metrics import overlap_add
from ..predictions import PredictionsFile, WindowPredictions, read_predictions
from .config import EKFConfig
from .filter import AX, AY, VX, VY, YAW, YAW_RATE, Measurement, X, Y, wrap_angle, wrap_angles

STREAMS: tuple[str, ...] = ("wheels", "imu", "gpr")
"""The streams the EKF can fuse, in the order it lists them."""
GRAVITY = 9.80665
"""m/s²: what the accelerometer reads at rest, removed before the acceleration is fused."""
STANDING = 1e-3
"""m/s: a wheel side slower than this turns neither way (the opposite-sides turning rule)."""
STAMP_TOLERANCE = 1e-6
"""s: how far a predictions file's window stamps may be from the sequence file's own."""

_WHEEL_INDEX = {"vx": VX, "vy": VY, "yaw_rate": YAW_RATE}
_IMU_INDEX = {"yaw": YAW, "yaw_rate": YAW_RATE, "ax": AX, "ay": AY}


@dataclass(frozen=True, eq=False)
class MeasurementStream:
    """One sensor's measurements of the same states, one row per stamp, one covariance for all."""

    name: str
    stamps: np.ndarray
    """(n,) seconds since the Unix epoch, increasing."""
    indices: tuple[int, ...]
    """The state indices each row observes (``config.STATE``)."""
    values: np.ndarray
    """(n, len(indices)): yaw wrapped into (-pi, pi]."""
    covariance: np.ndarray
    """(m, m), the same for every row."""

    def __len__(self) -> int:
        return int(self.stamps.size)

    def measurement(self, i: int) -> Measurement:
        """Row ``i`` as a ``Measurement`` for ``EKF.update``."""
        return Measurement(float(self.stamps[i]), self.indices, self.values[i], self.covariance, self.name)

    def __iter__(self) -> Iterator[Measurement]:
        return (self.measurement(i) for i in range(len(self)))


@dataclass(frozen=True, eq=False)
class GPRSteps:
    """The GPR's displacement at each trace of the file, ready to become position measurements."""

    stamps: np.ndarray
    """(N,) ``gpr/stamps``."""
    step: np.ndarray
    """(N,) metres along body x from trace t - 1 to trace t; NaN where no window covers it (and at 0)."""
    variance: np.ndarray
    """(N,) m² of each step, along and across the track, raised where ``turning``."""
    yaw: np.ndarray
    """(N,) the heading the step is taken along: the IMU's yaw at the trace (as the IMU stream
    gives it), wrapped; NaN without an IMU (the filter's own yaw is taken then)."""
    turning: np.ndarray
    """(N,) bool: the rover was turning at the trace (the variance was multiplied)."""

    def position(self, t: int, previous: Sequence[float], yaw: float | None = None) -> tuple[float, float] | None:
        """The paper's position at trace ``t``: ``previous`` (the filter's x, y at trace t - 1)
        moved by the step along the heading (``yaw`` where the IMU gives none); None where
        there is no step."""
        d = float(self.step[t])
        if t < 1 or not math.isfinite(d):
            return None
        heading = float(self.yaw[t]) if math.isfinite(self.yaw[t]) else yaw
        if heading is None:
            raise ParameterError("yaw", f"is needed at trace {t}: the file gave no IMU yaw there")
        return (previous[0] + d * math.cos(heading), previous[1] + d * math.sin(heading))

    def measurement(self, t: int, previous: Sequence[float], yaw: float | None = None) -> Measurement | None:
        """``position`` as a ``Measurement`` for ``EKF.update``, with the step's variance."""
        value = self.position(t, previous, yaw)
        if value is None:
            return None
        return Measurement(float(self.stamps[t]), (X, Y), value, np.eye(2) * self.variance[t], "gpr")


@dataclass(frozen=True, eq=False)
class SequenceMeasurements:
    """Everything one run of the EKF fuses on one sequence, from ``stamps[first_row]`` to its last GPR stamp."""

    sequence: str
    stamps: np.ndarray
    """(N,) ``gpr/stamps``: where the run gives its states."""
    initial_state: np.ndarray
    """(8,) the state at ``stamps[first_row]``: the reference's first pose, or zeros."""
    streams: tuple[MeasurementStream, ...]
    """The absolute measurements: ``wheels``, ``imu``, as asked for."""
    gpr: GPRSteps | None
    first_row: int = 0
    """The row of ``stamps`` the run starts at (the reference's first valid one when it starts
    there): the states before it are NaN."""

    @property
    def names(self) -> tuple[str, ...]:
        """The streams fused, in ``STREAMS`` order."""
        return tuple(s.name for s in self.streams) + (("gpr",) if self.gpr is not None else ())


def sequence_measurements(
    file_or_path: str | Path | SequenceFile,
    *,
    predictions: WindowPredictions | PredictionsFile | str | Path | None = None,
    streams: Sequence[str] | None = None,
    config: EKFConfig | None = None,
) -> SequenceMeasurements:
    """The measurements of a converted sequence for ``run_ekf``.

    ``predictions``: a model's ``WindowPredictions`` of this sequence (or its predictions file),
    for the ``gpr`` stream. ``streams``: names from ``STREAMS``, each of which must be there
    (``DataError`` for a stream the file lacks, ``ParameterError`` for ``gpr`` without
    predictions); None: every stream the file has, and the GPR when predictions are given.
    """
    config = config if config is not None else EKFConfig.default()
    if isinstance(file_or_path, SequenceFile):
        return _measurements(_Reader(file_or_path), predictions, streams, config)
    with open_sequence(file_or_path) as f:
        return _measurements(_Reader(f), predictions, streams, config)


class _Reader:
    """A sequence file whose datasets are read once (the turning rule reads the wheels and the
    IMU again); everything else is the file's."""

    def __init__(self, f: SequenceFile) -> None:
        self._file = f
        self._arrays: dict[str, np.ndarray] = {}

    def read(self, name: str) -> np.ndarray:
        if name not in self._arrays:
            self._arrays[name] = self._file.read(name)
        return self._arrays[name]

    def __getattr__(self, name: str) -> Any:
        return getattr(self._file, name)


def _measurements(
    f: _Reader,
    predictions: WindowPredictions | PredictionsFile | str | Path | None,
    streams: Sequence[str] | None,
    config: EKFConfig,
) -> SequenceMeasurements:
    held = f.streams
    wanted = _wanted(f, held, predictions, streams)
    stamps = f.read("gpr/stamps")
    if stamps.size == 0:
        raise DataError(f"{f.path}: holds no GPR trace, so no stamps to run the EKF over")
    initial, first = _initial_state(f, config)
    start, end = float(stamps[first]), float(stamps[-1])
    imu = _imu_yaw(f, start, initial[YAW], config) if "imu" in held else None
    out: list[MeasurementStream] = []
    if "wheels" in wanted:
        out.append(_wheels(f, start, end, config))
    if "imu" in wanted and imu is not None:
        out.append(_imu(f, imu, start, end, config))
    gpr = None
    if "gpr" in wanted and predictions is not None:
        gpr = _gpr(f, stamps, _window_predictions(predictions), imu, held, config)
    return SequenceMeasurements(f.sequence, stamps, initial, tuple(out), gpr, first)


def _wanted(
    f: _Reader,
    held: tuple[str, ...],
    predictions: object,
    streams: Sequence[str] | None,
) -> tuple[str, ...]:
    if streams is None:
        wanted = tuple(s for s in STREAMS if (s in held if s != "gpr" else predictions is not None))
        if not wanted:
            raise DataError(
                f"{f.path}: holds neither wheels nor imu, and no GPR predictions were given: nothing to fuse"
            )
        return wanted
    if isinstance(streams, str) or not all(isinstance(s, str) for s in streams):
        raise ParameterError("streams", f"must be a list of stream names among {', '.join(STREAMS)}, not {streams!r}")
    unknown = [s for s in streams if s not in STREAMS]
    if unknown or len(set(streams)) != len(streams) or not streams:
        raise ParameterError(
            "streams", f"must name each of {', '.join(STREAMS)} at most once, and one at least, not {list(streams)!r}"
        )
    for s in streams:
        if s == "gpr" and predictions is None:
            raise ParameterError("predictions", "are needed for the gpr stream: give a model's WindowPredictions")
        if s != "gpr" and s not in held:
            raise DataError(
                f"{f.path}: holds no {s} stream (it has {', '.join(held)}); leave {s} out of streams, "
                "or give streams=None to fuse what the file has"
            )
    return tuple(s for s in STREAMS if s in streams)


def _initial_state(f: _Reader, config: EKFConfig) -> tuple[np.ndarray, int]:
    """The state the run starts in, and the row of ``gpr/stamps`` it starts at: the reference's
    first pose at a GPR stamp (``aligned``) and its row, or zeros at the first row."""
    state = np.zeros(8)
    if config.initial_pose != "reference" or not all(f.has(f"aligned/{n}") for n in ("valid", "position", "yaw")):
        return state, 0
    position, yaw = f.read("aligned/position"), f.read("aligned/yaw")
    good = f.read("aligned/valid") & np.all(np.isfinite(position[:, :2]), axis=1) & np.isfinite(yaw)
    if good.any():
        k = int(np.argmax(good))
        state[[X, Y]] = position[k, :2]
        state[YAW] = wrap_angle(float(yaw[k]))
        return state, k
    return state, 0


def _crop(stamps: np.ndarray, start: float, end: float, *columns: np.ndarray) -> list[np.ndarray]:
    """The rows from ``start`` to ``end`` whose columns are all finite."""
    keep = (stamps >= start) & (stamps <= end)
    for c in columns:
        keep &= np.all(np.isfinite(c.reshape(c.shape[0], -1)), axis=1)
    return [stamps[keep], *(c[keep] for c in columns)]


def _average(rate_hz: float | None, stamps: np.ndarray, values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rows averaged into bins of ``1 / rate_hz`` seconds from the first stamp, stamped at their
    mean stamp; as they are without a rate."""
    if rate_hz is None or stamps.size == 0:
        return stamps, values
    bins = np.floor((stamps - stamps[0]) * rate_hz + 0.5).astype(np.int64)  # a sample mid-bin: jitter stays in
    first = np.flatnonzero(np.r_[True, bins[1:] != bins[:-1]])
    counts = np.diff(np.r_[first, bins.size])
    mean_stamps = stamps[0] + np.add.reduceat(stamps - stamps[0], first) / counts  # epoch seconds lose digits summed
    return mean_stamps, np.add.reduceat(values, first, axis=0) / counts[:, None]


def _stream(
    name: str, stamps: np.ndarray, indices: list[int], values: np.ndarray, variances: list[float]
) -> MeasurementStream:
    return MeasurementStream(name, stamps, tuple(indices), np.ascontiguousarray(values), np.diag(variances))


def _wheels(f: _Reader, start: float, end: float, config: EKFConfig) -> MeasurementStream:
    t, v, w = f.read("wheels/stamps"), f.read("wheels/linear_velocity"), f.read("wheels/angular_velocity")
    fields = [n for n in config.wheels_fuse if n != "yaw_rate" or np.isfinite(w).any()]  # a distance encoder has none
    if not fields:
        raise DataError(f"{f.path}: its wheels give no yaw rate, the one field wheels.fuse names")
    column = {"vx": v, "vy": np.zeros_like(v), "yaw_rate": w}
    t, values = _crop(t, start, end, np.column_stack([column[n] for n in fields]))
    t, values = _average(config.wheels_rate_hz, t, values)
    variance = {
        "vx": config.wheels_velocity_variance,
        "vy": config.wheels_lateral_variance,
        "yaw_rate": config.wheels_yaw_rate_variance,
    }
    return _stream("wheels", t, [_WHEEL_INDEX[n] for n in fields], values, [variance[n] for n in fields])


def _imu_yaw(f: _Reader, start: float, initial_yaw: float, config: EKFConfig) -> tuple[np.ndarray, np.ndarray]:
    """The IMU's stamps and unwrapped yaw, relative to its yaw at ``start`` plus ``initial_yaw``
    (``imu_relative``), else as recorded."""
    t, yaw = f.read("imu/stamps"), f.read("imu/yaw").astype(np.float64)
    good = np.isfinite(yaw)
    if config.imu_relative and good.any():
        yaw = yaw + (initial_yaw - float(np.interp(start, t[good], yaw[good])))
    return t, yaw


def _imu(
    f: _Reader, imu: tuple[np.ndarray, np.ndarray], start: float, end: float, config: EKFConfig
) -> MeasurementStream:
    t, yaw = imu
    column = {"yaw": yaw, "yaw_rate": f.read("imu/angular_velocity")[:, 2]}
    if "ax" in config.imu_fuse or "ay" in config.imu_fuse:
        linear = _without_gravity(f.read("imu/linear_acceleration"), f.read("imu/orientation"))
        column["ax"], column["ay"] = linear[:, 0], linear[:, 1]
    fields = list(config.imu_fuse)
    t, values = _crop(t, start, end, np.column_stack([column[n] for n in fields]))
    t, values = _average(config.imu_rate_hz, t, values)  # the yaw is unwrapped: its mean is the bin's
    if "yaw" in fields:
        k = fields.index("yaw")
        values[:, k] = wrap_angles(values[:, k])
    variance = {
        "yaw": config.imu_yaw_variance,
        "yaw_rate": config.imu_yaw_rate_variance,
        "ax": config.imu_acceleration_variance,
        "ay": config.imu_acceleration_variance,
    }
    return _stream("imu", t, [_IMU_INDEX[n] for n in fields], values, [variance[n] for n in fields])


def _without_gravity(acceleration: np.ndarray, orientation: np.ndarray) -> np.ndarray:
    """The accelerometer less gravity, in the IMU's frame: ``a - R^T (0, 0, g)`` for the
    orientation ``R`` (quaternion x y z w), as robot_localization's
    ``remove_gravitational_acceleration`` does."""
    q = orientation / np.linalg.norm(orientation, axis=1, keepdims=True)
    x, y, z, w = q.T
    up = np.column_stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)])  # R^T e_z
    return acceleration - GRAVITY * up


def _window_predictions(predictions: WindowPredictions | PredictionsFile | str | Path) -> WindowPredictions:
    if isinstance(predictions, WindowPredictions):
        return predictions
    if isinstance(predictions, PredictionsFile):
        return predictions.predictions
    if isinstance(predictions, str | Path):
        return read_predictions(predictions).predictions
    raise ParameterError(
        "predictions", f"must be WindowPredictions, a PredictionsFile or a predictions file's path, not {predictions!r}"
    )


def _gpr(
    f: _Reader,
    stamps: np.ndarray,
    predictions: WindowPredictions,
    imu: tuple[np.ndarray, np.ndarray] | None,
    held: tuple[str, ...],
    config: EKFConfig,
) -> GPRSteps:
    n = stamps.size
    if predictions.sequence != f.sequence:
        raise ParameterError("predictions", f"are of sequence {predictions.sequence!r}, not {f.sequence!r} of {f.path}")
    step, _ = overlap_add(predictions.starts, predictions.prediction, predictions.span, n)
    if predictions.stamps is not None and len(predictions):
        expected = np.stack([stamps[predictions.starts], stamps[predictions.starts + predictions.span]], axis=1)
        if not np.allclose(predictions.stamps, expected, rtol=0, atol=STAMP_TOLERANCE):
            raise ParameterError(
                "predictions",
                f"have window stamps that are not {f.path}'s gpr/stamps: predictions of another conversion",
            )
    variance = np.full(n, config.gpr_step_variance)
    if config.gpr_use_predicted_variance:
        if predictions.variance is None:
            raise ParameterError(
                "predictions",
                "carry no variance (not a heteroscedastic model's); set gpr.use_predicted_variance = false",
            )
        # A window of variance v spreads p / n over n steps: v / n² a step. The windows over a step
        # overlap, so their errors are not independent: the mean of v / n², not that over m.
        per_step = np.where(np.isfinite(predictions.prediction), predictions.variance / predictions.span, np.nan)
        spread, _ = overlap_add(predictions.starts, per_step, predictions.span, n)
        variance = np.where(np.isfinite(spread), np.maximum(spread, 1e-9), variance)
    turning = _turning(f, stamps, held, config)
    variance = np.where(turning, variance * config.gpr_turn_factor, variance)
    yaw = np.full(n, np.nan)
    if imu is not None:
        t, unwrapped = imu
        good = np.isfinite(unwrapped)
        if good.any():
            yaw = wrap_angles(np.interp(stamps, t[good], unwrapped[good]))
    return GPRSteps(stamps, step, variance, yaw, turning)


def _turning(f: _Reader, stamps: np.ndarray, held: tuple[str, ...], config: EKFConfig) -> np.ndarray:
    """Where the rover turns at each GPR stamp: its left and right wheels turn opposite ways, or
    the wheels' or the IMU's yaw rate exceeds ``gpr_turn_yaw_rate`` (each where the file has it)."""
    turning = np.zeros(stamps.size, dtype=bool)
    limit = config.gpr_turn_yaw_rate
    if "wheels" in held:
        t, v, w = f.read("wheels/stamps"), f.read("wheels/linear_velocity"), f.read("wheels/angular_velocity")
        good = np.isfinite(v) & np.isfinite(w)
        if good.any():
            v, w = np.interp(stamps, t[good], v[good]), np.interp(stamps, t[good], w[good])
            half = 0.5 * f.platform.wheel_separation * w
            left, right = v - half, v + half
            turning |= ((left < -STANDING) & (right > STANDING)) | ((left > STANDING) & (right < -STANDING))
            turning |= np.abs(w) > limit
    if "imu" in held:
        t, rate = f.read("imu/stamps"), f.read("imu/angular_velocity")[:, 2]
        good = np.isfinite(rate)
        if good.any():
            turning |= np.abs(np.interp(stamps, t[good], rate[good])) > limit
    return turning
