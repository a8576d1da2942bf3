"""The filter: robot_localization's EKF in two_d_mode, numpy only.

State ``x, y, yaw, vx, vy, yaw_rate, ax, ay`` (``config.STATE``): map-frame position and yaw,
body-frame velocities and accelerations. The omnidirectional constant-acceleration model of
robot_localization's ``ekf.cpp`` with roll, pitch and z held at zero; its Jacobian; process
noise ``Q dt``; updates of any subset of the state with the innovation's yaw wrapped, an
optional Mahalanobis gate and the Joseph form ``P = (I - KH) P (I - KH)^T + K R K^T``, then P
made symmetric and the state's yaw wrapped into (-pi, pi].

A ``Measurement`` names the state indices it observes; ``EKF.update`` predicts to its stamp and
corrects. The per-step work is a few 8x8 products; the small innovation covariance is inverted
in closed form, as Eigen does for robot_localization.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ...errors import ParameterError
from .config import STATE, EKFConfig

X, Y, YAW, VX, VY, YAW_RATE, AX, AY = range(len(STATE))
MIN_VARIANCE = 1e-9
"""A measurement variance below this is raised to it (robot_localization does the same)."""
TAU = 2.0 * math.pi

# The entries of the Jacobian that are not the identity's, in the order ``_predict`` fills them.
_JACOBIAN = ((X, YAW), (X, VX), (X, VY), (X, AX), (X, AY), (Y, YAW), (Y, VX), (Y, VY), (Y, AX), (Y, AY))
_JACOBIAN += ((YAW, YAW_RATE), (VX, AX), (VY, AY))
_JACOBIAN_FLAT = np.array([r * len(STATE) + c for r, c in _JACOBIAN])


def wrap_angle(angle: float) -> float:
    """``angle`` in (-pi, pi]."""
    wrapped = math.remainder(angle, TAU)
    return wrapped + TAU if wrapped <= -math.pi else wrapped


def wrap_angles(angles: np.ndarray) -> np.ndarray:
    """Each angle in (-pi, pi]."""
    wrapped = np.remainder(np.asarray(angles, dtype=np.float64) + math.pi, TAU) - math.pi
    return np.where(wrapped <= -math.pi, wrapped + TAU, wrapped)


def state_indices(indices: Sequence[int | str]) -> tuple[int, ...]:
    """State indices from indices or names (``"yaw"``), checked: in range, each once, one at least."""
    if isinstance(indices, str | int):
        indices = (indices,)
    out = []
    for i in indices:
        if isinstance(i, str):
            if i not in STATE:
                raise ParameterError("indices", f"name {i!r}, not one of the state's {', '.join(STATE)}")
            i = STATE.index(i)
        if not isinstance(i, int | np.integer) or isinstance(i, bool) or not 0 <= i < len(STATE):
            raise ParameterError("indices", f"must be state indices 0 to {len(STATE) - 1} or names, not {i!r}")
        out.append(int(i))
    if not out or len(set(out)) != len(out):
        raise ParameterError("indices", f"must name each observed state once, and one at least, not {out!r}")
    return tuple(out)


def selector(indices: Sequence[int]) -> np.ndarray | slice:
    """What picks ``indices`` out of the state: a slice where they are consecutive (a view, the
    faster), else an index array."""
    first = indices[0]
    if list(indices) == list(range(first, first + len(indices))):
        return slice(first, first + len(indices))
    return np.array(indices)


@dataclass(frozen=True, eq=False)
class Measurement:
    """An observation of some of the state: ``value[k]`` of state ``indices[k]``, with
    ``covariance`` over them. Variances below ``MIN_VARIANCE`` are raised to it."""

    stamp: float
    indices: tuple[int, ...]
    """State indices (or names, turned into indices): ``(3, 4, 5)`` or ``("vx", "vy", "yaw_rate")``."""
    value: np.ndarray
    covariance: np.ndarray
    name: str = ""
    """The stream it comes from (``wheels``, ``imu``, ``gpr``): what the counts are kept by."""

    def __post_init__(self) -> None:
        if not isinstance(self.stamp, int | float | np.integer | np.floating) or not math.isfinite(self.stamp):
            raise ParameterError("stamp", f"must be a finite time in seconds, not {self.stamp!r}")
        object.__setattr__(self, "stamp", float(self.stamp))
        indices = state_indices(self.indices)
        object.__setattr__(self, "indices", indices)
        m = len(indices)
        value = np.array(self.value, dtype=np.float64).reshape(-1) if np.ndim(self.value) <= 1 else None
        if value is None or value.shape != (m,) or not np.all(np.isfinite(value)):
            raise ParameterError("value", f"must be {m} finite numbers, one per index, not {self.value!r}")
        covariance = np.array(self.covariance, dtype=np.float64)
        if covariance.ndim == 1 and covariance.shape == (m,):
            covariance = np.diag(covariance)
        if covariance.shape != (m, m) or not np.all(np.isfinite(covariance)):
            raise ParameterError(
                "covariance", f"must be a finite ({m}, {m}) matrix (or its diagonal), not {covariance!r}"
            )
        if not np.allclose(covariance, covariance.T, rtol=1e-9, atol=1e-12) or np.any(np.diag(covariance) < 0):
            raise ParameterError("covariance", "must be symmetric with a non-negative diagonal")
        diagonal = np.diag_indices(m)
        covariance[diagonal] = np.maximum(covariance[diagonal], MIN_VARIANCE)
        object.__setattr__(self, "value", value)
        object.__setattr__(self, "covariance", covariance)


def _inverse(s: np.ndarray) -> np.ndarray:
    """The inverse of a small symmetric positive-definite matrix (closed form up to 3 x 3)."""
    m = s.shape[0]
    if m == 1:
        return 1.0 / s
    if m == 2:
        (a, b), (c, d) = s.tolist()
        det = a * d - b * c
        return np.array(((d / det, -b / det), (-c / det, a / det)))
    if m == 3:
        (a, b, c), (d, e, f), (g, h, i) = s.tolist()
        ei_fh, fg_di, dh_eg = e * i - f * h, f * g - d * i, d * h - e * g
        det = a * ei_fh + b * fg_di + c * dh_eg
        return np.array(
            (
                (ei_fh / det, (c * h - b * i) / det, (b * f - c * e) / det),
                (fg_di / det, (a * i - c * g) / det, (c * d - a * f) / det),
                (dh_eg / det, (b * g - a * h) / det, (a * e - b * d) / det),
            )
        )
    return np.linalg.solve(s, np.eye(m))


class EKF:
    """The extended Kalman filter of robot_localization in two_d_mode.

    ``state`` (8,) and ``covariance`` (8, 8) start at zeros and the config's
    ``initial_covariance`` unless given; ``stamp`` is the filter's time (None: set by the first
    ``predict`` or ``update``, without a prediction).
    """

    def __init__(
        self,
        config: EKFConfig | None = None,
        *,
        state: Sequence[float] | np.ndarray | None = None,
        covariance: np.ndarray | None = None,
        stamp: float | None = None,
    ) -> None:
        self.config = config if config is not None else EKFConfig()
        n = len(STATE)
        x = np.zeros(n) if state is None else np.array(state, dtype=np.float64)
        if x.shape != (n,) or not np.all(np.isfinite(x)):
            raise ParameterError("state", f"must be {n} finite numbers ({', '.join(STATE)}), not {state!r}")
        x[YAW] = wrap_angle(x[YAW])
        p = np.diag(self.config.initial_covariance) if covariance is None else np.array(covariance, dtype=np.float64)
        if p.shape != (n, n) or not np.all(np.isfinite(p)) or not np.allclose(p, p.T):
            raise ParameterError("covariance", f"must be a finite symmetric ({n}, {n}) matrix")
        if stamp is not None and not math.isfinite(stamp):
            raise ParameterError("stamp", f"must be a finite time in seconds or None, not {stamp!r}")
        self._x = x
        self._p = p
        self._stamp = None if stamp is None else float(stamp)
        self._q = np.diag(self.config.process_noise)
        self._eye = np.eye(n)
        self._f = np.eye(n)
        threshold = self.config.mahalanobis_threshold
        self._gate = None if threshold is None else threshold * threshold

    @property
    def state(self) -> np.ndarray:
        """A copy of the state, ``STATE``'s order."""
        return self._x.copy()

    @property
    def covariance(self) -> np.ndarray:
        """A copy of the state's covariance."""
        return self._p.copy()

    @property
    def stamp(self) -> float | None:
        """The time the state is at (None before the first predict or update)."""
        return self._stamp

    def predict(self, t: float) -> None:
        """Move the state and its covariance forward to time ``t`` (seconds); ``t`` before the
        filter's time is refused (measurements must come in time order)."""
        if not isinstance(t, int | float | np.integer | np.floating) or not math.isfinite(t):
            raise ParameterError("t", f"must be a finite time in seconds, not {t!r}")
        if self._stamp is None:
            self._stamp = float(t)
            return
        dt = t - self._stamp
        if not dt >= 0:
            raise ParameterError(
                "t", f"{t!r} is before the filter's time {self._stamp!r}: measurements must come in time order"
            )
        if dt > 0:
            self._predict(dt)
            self._stamp = float(t)

    def update(self, measurement: Measurement) -> bool:
        """Predict to the measurement's stamp and fuse it; False if the gate rejected it."""
        if not isinstance(measurement, Measurement):
            raise ParameterError("measurement", f"must be a Measurement, not {type(measurement).__name__}")
        self.predict(measurement.stamp)
        indices = measurement.indices
        yaw = tuple(k for k, i in enumerate(indices) if i == YAW)
        return self._correct(
            selector(indices), self._eye[list(indices)], measurement.value, measurement.covariance, yaw
        )

    # The two steps, for callers that checked their input (``run_ekf``: tens of thousands a run).

    def _predict(self, dt: float) -> None:
        px, py, yaw, vx, vy, w, ax, ay = self._x.tolist()
        c, s = math.cos(yaw), math.sin(yaw)
        h = 0.5 * dt * dt
        bx, by = vx * dt + ax * h, vy * dt + ay * h  # body-frame displacement over dt
        dx, dy = c * bx - s * by, s * bx + c * by  # ... in the map frame
        self._x = np.array((px + dx, py + dy, wrap_angle(yaw + w * dt), vx + ax * dt, vy + ay * dt, w, ax, ay))
        # The Jacobian (``_JACOBIAN``'s entries): d(x, y)/d(yaw, vx, vy, ax, ay), d yaw/d yaw_rate, d v/d a.
        cdt, sdt, ch, sh = c * dt, s * dt, c * h, s * h
        self._f.put(_JACOBIAN_FLAT, (-dy, cdt, -sdt, ch, -sh, dx, sdt, cdt, sh, ch, dt, dt, dt))
        p = self._f.dot(self._p).dot(self._f.T)
        p += self._q * dt
        self._p = p

    def _correct(
        self, idx: np.ndarray | slice, h: np.ndarray, z: np.ndarray, r: np.ndarray, yaw: tuple[int, ...]
    ) -> bool:
        """Fuse ``z`` (covariance ``r``) of the states ``idx`` (an index array or a slice; ``h``:
        the same as a selection matrix); ``yaw``: where in ``z`` a yaw is."""
        p, x = self._p, self._x
        pht = p[:, idx]
        s_inv = _inverse(pht[idx] + r)
        innovation = z - x[idx]
        for k in yaw:
            innovation[k] = wrap_angle(innovation[k])
        if self._gate is not None and not float(innovation.dot(s_inv).dot(innovation)) <= self._gate:
            return False
        gain = pht.dot(s_inv)
        x = x + gain.dot(innovation)
        x[YAW] = wrap_angle(x[YAW])
        residual = self._eye - gain.dot(h)  # I - K H
        p = residual.dot(p).dot(residual.T) + gain.dot(r).dot(gain.T)  # Joseph form
        p = p + p.T
        p *= 0.5
        self._x, self._p = x, p
        return True
