"""Trajectory metrics of the EKF, numpy only: ATE after a yaw-only alignment, drift, path length.

The MarsLGPR paper scores its EKF by the ATE (absolute trajectory error) RMSE in metres after
aligning the estimate to the reference "in the yaw axis": a rotation about the vertical (z)
axis plus a translation, 4 degrees of freedom in 3-D (3 in 2-D), never a scale, never a roll or
a pitch. The EKF fuses an IMU, which sees gravity: the estimate's roll and pitch are tied to the
vertical, and its distances are metric (wheel encoders, GPR). What no sensor on board fixes is
where the run started and which way it faced, i.e. a translation and a yaw, so those are the
only freedoms the alignment takes; letting it also roll, pitch or scale would hide real errors.
evo has no such mode (its ``--align`` is a full SE(3) or, with ``--correct_scale``, Sim(3) fit).

``align_yaw`` is the closed-form least-squares fit (Umeyama / Horn restricted to rotations about
z). With the centroids ``ē``, ``r̄`` of the estimate and reference positions and the centred
``e'ᵢ = eᵢ - ē``, ``r'ᵢ = rᵢ - r̄``, the cost ``Σ |R(θ) eᵢ + t - rᵢ|²`` is minimal at

    θ = atan2(Σ (e'ₓ r'ᵧ - e'ᵧ r'ₓ), Σ (e'ₓ r'ₓ + e'ᵧ r'ᵧ))      (xy components only)
    t = r̄ - R(θ) ē                                            (so t_z = mean(r_z - e_z) in 3-D)

A row is valid when every coordinate of it is finite in both the estimate and the reference;
the other rows are left out of every fit and every figure here.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import ParameterError
from ..words import plural


def _as_points(points: np.ndarray, name: str) -> np.ndarray:
    array = np.asarray(points, dtype=np.float64)
    if array.ndim != 2 or array.shape[1] not in (2, 3):
        raise ParameterError(name, f"must be positions of shape (N, 2) or (N, 3) in metres, not shape {array.shape}")
    return array


def _pair(estimate: np.ndarray, reference: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Both as float arrays of one shape, and the indices of the valid rows (finite in both)."""
    estimate = _as_points(estimate, "estimate")
    reference = _as_points(reference, "reference")
    if estimate.shape != reference.shape:
        raise ParameterError(
            "reference", f"must have the estimate's shape {estimate.shape} (one row per pose), not {reference.shape}"
        )
    rows = np.flatnonzero(np.all(np.isfinite(estimate), axis=1) & np.all(np.isfinite(reference), axis=1))
    return estimate, reference, rows


def _require(estimate: np.ndarray, reference: np.ndarray, rows: np.ndarray, least: int, why: str) -> None:
    """A clear error naming the argument when fewer than ``least`` rows are valid."""
    if rows.size >= least:
        return
    for name, array in (("estimate", estimate), ("reference", reference)):
        finite = int(np.all(np.isfinite(array), axis=1).sum())
        if finite < least:
            raise ParameterError(
                name, f"has {plural(finite, 'row')} without NaN, of {len(array)}; {why} needs at least {least}"
            )
    raise ParameterError(
        "estimate",
        f"and reference share only {plural(int(rows.size), 'row')} without NaN in either, of {len(estimate)}; "
        f"{why} needs at least {least}",
    )


def _rotation(yaw: float, dim: int) -> np.ndarray:
    c, s = math.cos(yaw), math.sin(yaw)
    rotation = np.eye(dim)
    rotation[:2, :2] = [[c, -s], [s, c]]
    return rotation


@dataclass(frozen=True, eq=False)
class YawAlignment:
    """``p ↦ R_z(yaw) p + translation``: what carries the estimate onto the reference."""

    yaw: float
    """Rotation about z (radians, counter-clockwise seen from above), in (-π, π]."""
    translation: np.ndarray
    """(2,) or (3,) metres, applied after the rotation."""

    def __post_init__(self) -> None:
        translation = np.array(self.translation, dtype=np.float64)
        if translation.shape not in ((2,), (3,)):
            raise ParameterError("translation", f"must have shape (2,) or (3,), not {translation.shape}")
        translation.setflags(write=False)
        object.__setattr__(self, "translation", translation)
        object.__setattr__(self, "yaw", float(self.yaw))

    @property
    def dim(self) -> int:
        return int(self.translation.size)

    @property
    def rotation(self) -> np.ndarray:
        """The (dim, dim) rotation matrix about z."""
        return _rotation(self.yaw, self.dim)

    def apply(self, points: np.ndarray) -> np.ndarray:
        """The points (..., dim) carried into the reference's frame; NaN rows stay NaN."""
        points = np.asarray(points, dtype=np.float64)
        if points.shape[-1:] != (self.dim,):
            raise ParameterError("points", f"must have {self.dim} coordinates per point, not shape {points.shape}")
        return points @ self.rotation.T + self.translation

    def to_dict(self) -> dict[str, float | list[float]]:
        return {"yaw_rad": self.yaw, "translation_m": self.translation.tolist()}


def _fit(estimate: np.ndarray, reference: np.ndarray) -> YawAlignment:
    """The closed-form fit on valid rows only (at least 2)."""
    e_mean, r_mean = estimate.mean(axis=0), reference.mean(axis=0)
    e, r = estimate - e_mean, reference - r_mean
    cross = float(np.sum(e[:, 0] * r[:, 1] - e[:, 1] * r[:, 0]))
    dot = float(np.sum(e[:, 0] * r[:, 0] + e[:, 1] * r[:, 1]))
    yaw = math.atan2(cross, dot)  # atan2(0, 0) = 0: any yaw fits equally when the xy do not spread
    if yaw <= -math.pi:
        yaw += 2 * math.pi
    return YawAlignment(yaw, r_mean - _rotation(yaw, estimate.shape[1]) @ e_mean)


def align_yaw(estimate: np.ndarray, reference: np.ndarray) -> YawAlignment:
    """The least-squares rotation about z plus translation carrying ``estimate`` onto ``reference``.

    Both are positions (N, 2) or (N, 3) in metres, row ``i`` of one the same pose (time) as row
    ``i`` of the other. Rows with a NaN (or inf) on either side are left out; at least 2 valid
    rows are needed. In 3-D, z is only translated (by the mean z difference). No scale, ever.
    If the estimate's valid xy all coincide, every yaw fits equally and 0 is returned.
    """
    estimate, reference, rows = _pair(estimate, reference)
    _require(estimate, reference, rows, 2, "a yaw alignment")
    return _fit(estimate[rows], reference[rows])


@dataclass(frozen=True, eq=False)
class ATEResult:
    """The absolute trajectory error of one estimate; the arrays are over the valid rows only."""

    rmse_m: float
    mean_m: float
    max_m: float
    n: int
    """Valid rows: finite in both the estimate and the reference."""
    alignment: YawAlignment | None
    """The yaw alignment applied to the estimate first; ``None`` when not aligned."""
    errors: np.ndarray
    """(n,) Euclidean distance (m) of each aligned estimated position from the reference's."""
    rows: np.ndarray
    """(n,) indices of the valid rows in the inputs."""
    stamps: np.ndarray | None = None
    """(n,) the given stamps of the valid rows, for plotting the errors over time."""

    def to_dict(self) -> dict[str, object]:
        return {
            "n": self.n,
            "rmse_m": self.rmse_m,
            "mean_m": self.mean_m,
            "max_m": self.max_m,
            "alignment": self.alignment.to_dict() if self.alignment is not None else None,
        }


class AbsoluteTrajectoryError:
    """The paper's ATE: align the estimate to the reference in yaw (``align=True``), then the
    per-pose position errors and their RMSE, mean and maximum in metres."""

    def __init__(self, align: bool = True) -> None:
        if not isinstance(align, bool):
            raise ParameterError("align", f"must be True or False, not {align!r}")
        self.align = align

    def compute(self, estimate: np.ndarray, reference: np.ndarray, stamps: np.ndarray | None = None) -> ATEResult:
        """``estimate`` and ``reference``: (N, 2) or (N, 3) positions (m), one row per pose, the
        same poses in both (associate by time first). ``stamps`` (N,), optional, are only carried
        into the result. Rows with a NaN on either side are left out; aligning needs 2 valid
        rows, scoring without aligning 1."""
        estimate, reference, rows = _pair(estimate, reference)
        if stamps is not None:
            stamps = np.asarray(stamps).ravel()
            if stamps.size != len(estimate):
                raise ParameterError("stamps", f"must hold one stamp per pose ({len(estimate)}), not {stamps.size}")
            stamps = stamps[rows]
        why = "the ATE with alignment" if self.align else "the ATE"
        _require(estimate, reference, rows, 2 if self.align else 1, why)
        estimate, reference = estimate[rows], reference[rows]
        alignment = _fit(estimate, reference) if self.align else None
        aligned = alignment.apply(estimate) if alignment is not None else estimate
        errors = np.linalg.norm(aligned - reference, axis=1)
        return ATEResult(
            rmse_m=float(np.sqrt(np.mean(np.square(errors)))),
            mean_m=float(np.mean(errors)),
            max_m=float(np.max(errors)),
            n=int(rows.size),
            alignment=alignment,
            errors=errors,
            rows=rows,
            stamps=stamps,
        )


def path_length(points: np.ndarray) -> float:
    """The length (m) of the polyline through the finite rows of ``points`` (N, 2) or (N, 3), in
    order: a NaN row is skipped, its neighbours joined by a straight segment. 0 for fewer than 2."""
    points = _as_points(points, "points")
    points = points[np.all(np.isfinite(points), axis=1)]
    return float(np.sum(np.linalg.norm(np.diff(points, axis=0), axis=1))) if len(points) > 1 else 0.0


@dataclass(frozen=True, eq=False)
class DriftResult:
    """How far the estimate ends from the reference, per metre the reference travelled."""

    final_error_m: float
    """Distance between the estimate and the reference at the last valid row."""
    distance_m: float
    """Path length of the reference over the valid rows (``path_length``)."""
    n: int
    """Valid rows: finite in both."""
    alignment: YawAlignment | None = None
    """The yaw alignment applied first (``align=True``); ``None`` when not aligned (the default)."""

    @property
    def drift_per_metre(self) -> float:
        """Metres of end-point error per metre travelled."""
        return self.final_error_m / self.distance_m

    @property
    def drift_percent(self) -> float:
        """The same, in percent: 0.1 m off after 10 m is 1 %."""
        return 100.0 * self.drift_per_metre

    def to_dict(self) -> dict[str, object]:
        return {
            "n": self.n,
            "final_error_m": self.final_error_m,
            "distance_m": self.distance_m,
            "drift_percent": self.drift_percent,
            "alignment": self.alignment.to_dict() if self.alignment is not None else None,
        }


def drift_per_metre(estimate: np.ndarray, reference: np.ndarray, *, align: bool = False) -> DriftResult:
    """The end-point error over the distance travelled along the reference.

    ``final_error_m`` is ``|estimate - reference|`` at the last valid row (finite in both), as
    given: by default NOT aligned, since drift is how far dead reckoning has wandered from a
    shared start, and a whole-trajectory fit would spread the end error over the run and report
    roughly half of it. Pass both in one frame (the EKF initialised at the reference's first
    pose). ``align=True`` first applies ``align_yaw`` (the ATE's alignment), for an estimate in
    a frame of its own; that figure is smaller and is not comparable with unaligned drift.
    ``distance_m`` is ``path_length`` of the reference over the valid rows. At least 2 valid rows,
    and a reference that moves, are needed.
    """
    if not isinstance(align, bool):
        raise ParameterError("align", f"must be True or False, not {align!r}")
    estimate, reference, rows = _pair(estimate, reference)
    _require(estimate, reference, rows, 2, "drift")
    estimate, reference = estimate[rows], reference[rows]
    alignment = _fit(estimate, reference) if align else None
    last = alignment.apply(estimate[-1]) if alignment is not None else estimate[-1]
    distance = path_length(reference)
    if distance == 0.0:
        raise ParameterError("reference", "does not move over the valid rows (path length 0): drift is undefined")
    return DriftResult(float(np.linalg.norm(last - reference[-1])), distance, int(rows.size), alignment)
