"""The EKF on every test sequence, with and without each model's GPR displacements: the paper's
Table III (RMSE ATE after aligning in yaw), the drift per metre, and the trajectory pictures.

A row is a set of streams: the wheel encoders and the IMU alone (the paper's baseline), then
the same with the displacements of each model's predictions file (Wick.*, GPRFormer, a user's),
then with the oracle's (the true window displacements through the same overlap-add: what the
GPR measurement could give at best). A column is a test sequence, then each site pooled, then
all: a pooled ATE is the RMSE over every pose of the column's sequences, a pooled drift the
mean of theirs.
"""

from __future__ import annotations

import math
import time
import warnings
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..atomic import write_text
from ..baselines.ekf import EKFConfig, EKFTrajectory, run_ekf
from ..baselines.evaluation import ORACLE, records_csv
from ..baselines.predictions import WindowPredictions
from ..errors import DataError, ParameterError
from ..h5 import open_sequence
from ..metrics import AbsoluteTrajectoryError, ATEResult, DriftResult, drift_per_metre
from .published import EKF_WHEELS_IMU, EKF_WITH, PUBLISHED_ATE


def ekf_method(model: str | None) -> str:
    """The row name of the EKF with ``model``'s displacements (None: wheels and IMU alone)."""
    return EKF_WHEELS_IMU if model is None else EKF_WITH.format(model=model)


@dataclass(frozen=True, eq=False)
class TrajectoryResult:
    """One EKF run on one sequence, scored."""

    method: str
    sequence: str
    trajectory: EKFTrajectory
    reference: np.ndarray
    """(N, 2) reference positions at the trajectory's stamps (NaN where there is none)."""
    ate: ATEResult
    drift: DriftResult
    seconds: float
    """Wall time of the filter over the sequence (reading the file included)."""


@dataclass(frozen=True)
class Column:
    label: str
    sequences: tuple[str, ...]


@dataclass(frozen=True, eq=False)
class TrajectoryTable:
    """Every EKF row on every test sequence; ``to_markdown``, ``to_csv``, ``write``."""

    sequences: tuple[str, ...]
    sites: Mapping[str, str]
    methods: tuple[str, ...]
    results: Mapping[str, Mapping[str, TrajectoryResult]]
    """Per method, per sequence: the scored run."""

    @property
    def site_columns(self) -> list[Column]:
        """Each site's sequences pooled, then all of them."""
        by_site: dict[str, list[str]] = {}
        for s in self.sequences:
            by_site.setdefault(self.sites.get(s) or "unknown", []).append(s)
        return [Column(site, tuple(names)) for site, names in by_site.items()] + [Column("all", self.sequences)]

    @property
    def columns(self) -> list[Column]:
        """Each sequence, then each site pooled (where a site has several), then all."""
        columns = [Column(f"{s} ({self.sites[s]})" if self.sites.get(s) else s, (s,)) for s in self.sequences]
        sites = self.site_columns
        if any(len(c.sequences) > 1 for c in sites[:-1]):
            return columns + sites
        return columns + sites[-1:]

    def _runs(self, method: str, column: Column) -> list[TrajectoryResult] | None:
        """``method``'s scored runs on the column's sequences; None if it lacks one."""
        runs = [self.results[method].get(s) for s in column.sequences]
        return None if any(r is None for r in runs) else runs  # type: ignore[return-value]

    def ate_m(self, method: str, column: Column) -> float:
        """RMSE ATE (m) of ``method`` over every pose of the column's sequences (NaN if it lacks one)."""
        runs = self._runs(method, column)
        if runs is None:
            return math.nan
        errors = np.concatenate([r.ate.errors for r in runs])
        return float(np.sqrt(np.mean(np.square(errors)))) if errors.size else math.nan

    def drift_percent(self, method: str, column: Column) -> float:
        runs = self._runs(method, column)
        return math.nan if runs is None else float(np.mean([r.drift.drift_percent for r in runs]))

    def seconds(self, method: str) -> float:
        """Mean wall time of the filter a sequence (NaN where it ran on none)."""
        runs = [r.seconds for r in self.results[method].values()]
        return float(np.mean(runs)) if runs else math.nan

    def _table(self, value: Callable[[str, Column], float], digits: int) -> list[str]:
        columns = self.columns
        figures = {(m, c.label): value(m, c) for m in self.methods for c in columns}
        oracle = ekf_method(ORACLE)
        best = {
            c.label: min(
                (figures[m, c.label] for m in self.methods if m != oracle and math.isfinite(figures[m, c.label])),
                default=math.nan,
            )
            for c in columns
        }
        lines = ["| Method | " + " | ".join(c.label for c in columns) + " |", "|---|" + "---:|" * len(columns)]
        for method in self.methods:
            cells = []
            for column in columns:
                v = figures[method, column.label]
                text = "-" if not math.isfinite(v) else f"{v:.{digits}f}"
                if method != oracle and math.isfinite(v) and v == best[column.label]:
                    text = f"**{text}**"
                cells.append(text)
            lines.append(f"| {method} | " + " | ".join(cells) + " |")
        return lines

    def to_markdown(self) -> str:
        out = ["## EKF: RMSE ATE (m), aligned in yaw and translation", ""]
        out += self._table(self.ate_m, 3)
        out += [
            "",
            "Bold: the lowest of the rows (the oracle row, the GPR measurement's best case, left out). "
            "A site or `all` column pools every pose of its sequences.",
            "",
            "## EKF: drift (% of the distance travelled; end-point error, not aligned)",
            "",
        ]
        out += self._table(self.drift_percent, 2)
        out += ["", *published_ate_markdown()]
        return "\n".join(out).rstrip() + "\n"

    def records(self) -> list[dict[str, object]]:
        lines: list[dict[str, object]] = []
        for method in self.methods:
            for column in self.columns:
                lines.append(
                    {
                        "source": "ours",
                        "method": method,
                        "column": column.label,
                        "sequences": " ".join(column.sequences),
                        "ate_rmse_m": self.ate_m(method, column),
                        "drift_percent": self.drift_percent(method, column),
                    }
                )
        for p in PUBLISHED_ATE:
            for method, value in ((EKF_WHEELS_IMU, p.wheels_imu_m), (ekf_method("GPRFormer"), p.with_gprformer_m)):
                lines.append(
                    {
                        "source": f"paper ({p.dataset}, real data)",
                        "method": method,
                        "column": p.sequence,
                        "sequences": "",
                        "ate_rmse_m": value,
                        "drift_percent": "",
                    }
                )
        return lines

    def to_csv(self) -> str:
        """Every figure, one line each: ``source`` says ours or the paper's (real data)."""
        return records_csv(self.records())

    def write(self, out_dir: str | Path, *, plots: bool = True) -> list[Path]:
        """``ekf.md``, ``ekf.csv`` and, with ``plots``, ``trajectories.png`` (every sequence) and
        ``trajectory-<sequence>.png`` each; each file whole or absent."""
        from ..figures import require_matplotlib

        if plots:
            require_matplotlib()
        out = Path(out_dir)
        written = [write_text(out / "ekf.md", self.to_markdown()), write_text(out / "ekf.csv", self.to_csv())]
        if plots:
            from .plots import plot_trajectories

            written.append(plot_trajectories(out / "trajectories.png", self, self.sequences))
            for s in self.sequences:
                written.append(plot_trajectories(out / f"trajectory-{s}.png", self, (s,)))
        return written


def published_ate_markdown() -> list[str]:
    out = [
        "## Published (paper): real data, for reference",
        "",
        "The paper's Table III (RMSE ATE in m) on its real test sequences; not comparable column by column "
        "with the synthetic sequences above.",
        "",
        "| Method | " + " | ".join(f"{p.dataset} {p.sequence}" for p in PUBLISHED_ATE) + " |",
        "|---|" + "---:|" * len(PUBLISHED_ATE),
        f"| {EKF_WHEELS_IMU} | " + " | ".join(f"{p.wheels_imu_m:.3f}" for p in PUBLISHED_ATE) + " |",
        f"| {ekf_method('GPRFormer')} | " + " | ".join(f"{p.with_gprformer_m:.3f}" for p in PUBLISHED_ATE) + " |",
        "",
    ]
    return out


def score_trajectory(method: str, path: Path, trajectory: EKFTrajectory, seconds: float) -> TrajectoryResult:
    """ATE (aligned in yaw) and drift of ``trajectory`` (``run_ekf``'s: a row per GPR stamp)
    against the file's reference on the same rows."""
    with open_sequence(path) as f:
        stamps = f.read("gpr/stamps")
        position = f.read("aligned/position")[:, :2].astype(np.float64)
        valid = f.read("aligned/valid").astype(bool)
    reference = np.where(valid[:, None], position, np.nan)
    if not np.array_equal(trajectory.stamps, stamps):
        raise ParameterError("trajectory", f"must have one row per gpr/stamps row of {path}, as run_ekf gives")
    ate = AbsoluteTrajectoryError(align=True).compute(trajectory.position, reference, stamps=trajectory.stamps)
    drift = drift_per_metre(trajectory.position, reference)
    return TrajectoryResult(method, trajectory.sequence, trajectory, reference, ate, drift, seconds)


def trajectory_table(
    files: Mapping[str, Path],
    sites: Mapping[str, str],
    predictions: Mapping[str, Mapping[str, WindowPredictions]],
    *,
    config: EKFConfig | None = None,
    on_run: Callable[[str, str], None] | None = None,
) -> TrajectoryTable:
    """Run the EKF on every sequence of ``files``: wheels and IMU alone, then with the GPR
    displacements of each model of ``predictions`` (model title -> sequence -> its windows),
    in the order given."""
    methods: list[str] = [ekf_method(None)] + [ekf_method(m) for m in predictions]
    results: dict[str, dict[str, TrajectoryResult]] = {m: {} for m in methods}
    sequences = tuple(sorted(files))
    for sequence in sequences:
        path = files[sequence]
        runs: Sequence[tuple[str, WindowPredictions | None]] = [(methods[0], None)] + [
            (ekf_method(model), rows.get(sequence)) for model, rows in predictions.items()
        ]
        for method, windows in runs:
            if method != methods[0] and windows is None:
                continue
            if on_run is not None:
                on_run(method, sequence)
            start = time.perf_counter()
            try:
                trajectory = run_ekf(path, predictions=windows, config=config)  # the streams the file has
            except DataError as exc:  # nothing to fuse (neither wheels nor IMU)
                warnings.warn(f"{path}: no {method} row: {exc}", stacklevel=2)
                continue
            try:
                results[method][sequence] = score_trajectory(method, path, trajectory, time.perf_counter() - start)
            except ParameterError as exc:  # too little reference to score against
                warnings.warn(f"{path}: no {method} row: {exc}", stacklevel=2)
    return TrajectoryTable(sequences, dict(sites), tuple(methods), results)
