"""The report's pictures: the EKF's trajectories against the reference (as the paper's Fig. 10),
the sweeps (Figs. 7 and 8), and a raw and a filtered B-scan (Fig. 3). matplotlib (the ``plot``
extra) is imported only through ``marslgpr_data.figures``, inside the functions."""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ..baselines.plots import REFERENCE, colours
from ..figures import figure, save_png

if TYPE_CHECKING:
    from .trajectories import TrajectoryTable


def plot_trajectories(out: str | Path, table: TrajectoryTable, sequences: Sequence[str], dpi: float = 110) -> Path:
    """One panel a sequence: the reference path in black and each EKF row's, aligned to it in
    yaw and translation as the ATE scores it; a circle marks the start."""
    styles = colours(list(table.methods))
    ncols = min(2, len(sequences))
    nrows = math.ceil(len(sequences) / ncols)
    fig = figure((6.0 * ncols, 0.8 + 5.0 * nrows), dpi)
    axes = np.atleast_1d(fig.subplots(nrows, ncols, squeeze=False)).ravel()
    for ax, sequence in zip(axes, sequences, strict=False):
        reference = None
        for method in table.methods:
            result = table.results[method].get(sequence)
            if result is None:
                continue
            reference = result.reference
            aligned = result.ate.alignment.apply(result.trajectory.position) if result.ate.alignment else None
            path = result.trajectory.position if aligned is None else aligned
            ax.plot(path[:, 0], path[:, 1], lw=1.2, label=f"{method} ({result.ate.rmse_m:.2f} m)", **styles[method])
        if reference is not None:
            ax.plot(reference[:, 0], reference[:, 1], color="black", lw=1.6, label=REFERENCE)
            first = np.flatnonzero(np.all(np.isfinite(reference), axis=1))
            if first.size:
                ax.plot(*reference[first[0]], "o", color="black", ms=5)
        site = table.sites.get(sequence)
        ax.set_title(f"{sequence} ({site})" if site else sequence, fontsize=10)
        ax.set_aspect("equal", adjustable="datalim")
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
        ax.legend(fontsize=7, loc="best")
    for ax in axes[len(sequences) :]:
        ax.set_visible(False)
    return save_png(fig, out, dpi)


def plot_sweep(
    out: str | Path,
    name: str,
    ours: Sequence[tuple[float, float]],
    published: Sequence[tuple[float, float]],
    dpi: float = 110,
) -> Path:
    """RMSE (mm) against a swept value: ours and the paper's (real data), on two y axes, since
    the two are on different data and only their shapes compare."""
    fig = figure((6.0, 3.6), dpi)
    ax = fig.subplots()
    if ours:
        x, y = zip(*sorted(ours), strict=True)
        ax.plot(x, y, "o-", color="tab:blue", label="this toolkit (synthetic)")
    ax.set_xlabel(name)
    ax.set_ylabel("cumulative RMSE, all test (mm)", color="tab:blue")
    twin = ax.twinx()
    px, py = zip(*published, strict=True)
    twin.plot(px, py, "s--", color="tab:green", label="paper (real data)")
    twin.set_ylabel("paper's RMSE (mm)", color="tab:green")
    handles = ax.get_legend_handles_labels()[0] + twin.get_legend_handles_labels()[0]
    labels = ax.get_legend_handles_labels()[1] + twin.get_legend_handles_labels()[1]
    ax.legend(handles, labels, fontsize=8, loc="upper center")
    ax.set_title(f"Impact of {name} on the displacement RMSE", fontsize=10)
    return save_png(fig, out, dpi)


def plot_bscans(out: str | Path, raw: np.ndarray, filtered: np.ndarray, title: str, dpi: float = 110) -> Path:
    """A raw and a filtered B-scan of the same traces side by side (traces across, samples down)."""
    fig = figure((9.0, 4.0), dpi)
    axes = fig.subplots(1, 2)
    for ax, image, what in zip(axes, (raw, filtered), ("raw (mV)", "filtered (paper's chain)"), strict=True):
        limit = float(np.nanpercentile(np.abs(image), 99)) or 1.0
        shown = ax.imshow(image.T, aspect="auto", cmap="seismic", vmin=-limit, vmax=limit, interpolation="nearest")
        ax.set_title(what, fontsize=10)
        ax.set_xlabel("trace")
        ax.set_ylabel("sample (100 ps)")
        fig.colorbar(shown, ax=ax, shrink=0.8)
    fig.suptitle(title, fontsize=10)
    return save_png(fig, out, dpi)
