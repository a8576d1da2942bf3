"""The paper's qualitative displacement figures: each row's estimate against the reference.

As the paper's Figs. 8 and 9, one row of two panels per test sequence: on the left the
cumulative displacement (m) against time, on the right the displacement at each step (mm), the
reference in black and each method in its colour (the same colour on every sequence; the
oracle, the metric's floor, dashed grey). The per-step estimate is the overlap-add of a row's
window predictions (``metrics.overlap_add``), drawn over the steps the metric scores; a row's
running sum starts on the reference's at its first scored step (so a row whose first windows
come late, like Wick.*, is drawn from where the rover then was). A break in the scored steps
(the reference masked) is a gap in the line.

matplotlib is optional (the ``plot`` extra) and imported only here, inside the functions;
figures are drawn on its Agg canvas, never through ``pyplot``, so no display is needed.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ..errors import ParameterError
from ..figures import figure as _figure
from ..figures import save_png
from ..metrics import DisplacementResult
from ..metrics.displacement import MM_PER_M

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

REFERENCE = "Reference"
PALETTE = ("tab:red", "tab:blue", "tab:green", "tab:purple", "tab:orange", "tab:brown", "tab:pink", "tab:olive")
FLOOR_STYLE = {"color": "0.55", "linestyle": "--"}
PANELS = ("cumulative", "step")
"""The label (``Axes.get_label()``) of each sequence's two panels, left to right."""


@dataclass(frozen=True, eq=False)
class DisplacementCurves:
    """What one sequence's row of the figure shows."""

    sequence: str
    label: str
    """The panel title: the sequence and its site."""
    time: np.ndarray
    """Seconds since the sequence's first trace, one per row of its file."""
    reference: np.ndarray
    """The reference step ending at each row (``aligned/displacement``, m)."""
    rows: Mapping[str, DisplacementResult]
    """Each method's scored steps (``DisplacementResult``), in drawing order."""


def _broken(steps: np.ndarray, time: np.ndarray, values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(x, y) with a NaN between steps that are not consecutive: a gap where none was scored."""
    if steps.size < 2:
        return time[steps], values
    cut = np.flatnonzero(np.diff(steps) > 1) + 1
    return np.insert(time[steps], cut, np.nan), np.insert(values.astype(np.float64), cut, np.nan)


def colours(methods: Sequence[str]) -> dict[str, dict[str, str]]:
    """Each method's line style, the same on every sequence: the palette in order, the oracle grey."""
    from .evaluation import ORACLE

    styles: dict[str, dict[str, str]] = {}
    k = 0
    for method in methods:
        if method == ORACLE:
            styles[method] = dict(FLOOR_STYLE)
        else:
            styles[method] = {"color": PALETTE[k % len(PALETTE)], "linestyle": "-"}
            k += 1
    return styles


def _draw(ax_cum: Axes, ax_step: Axes, curves: DisplacementCurves, styles: Mapping[str, Mapping[str, str]]) -> None:
    time = np.asarray(curves.time, dtype=np.float64)
    reference = np.asarray(curves.reference, dtype=np.float64)
    if time.shape != reference.shape:
        raise ParameterError("curves", f"of {curves.sequence}: {time.size} times for {reference.size} reference steps")
    known = np.isfinite(reference)
    running = np.cumsum(np.where(known, reference, 0.0))
    ax_cum.plot(
        time, np.where(known | (np.arange(time.size) == 0), running, np.nan), color="k", lw=1.8, label=REFERENCE
    )
    ax_step.plot(time, reference * MM_PER_M, color="k", lw=1.6, label=REFERENCE)
    for method, result in curves.rows.items():
        if not result.count:
            continue
        style = styles[method]
        first = int(result.steps[0])
        offset = running[first - 1] if first > 0 else 0.0
        x, y = _broken(result.steps, time, offset + np.cumsum(result.estimate))
        ax_cum.plot(x, y, lw=1.3, label=method, **style)
        x, y = _broken(result.steps, time, result.estimate * MM_PER_M)
        ax_step.plot(x, y, lw=1.0, alpha=0.85, label=method, **style)
    ax_cum.set_label(PANELS[0])
    ax_step.set_label(PANELS[1])
    ax_cum.set_title(f"{curves.label}: cumulative displacement", fontsize=10)
    ax_step.set_title(f"{curves.label}: displacement per step", fontsize=10)
    ax_cum.set_ylabel("cumulative displacement (m)")
    ax_step.set_ylabel("displacement per step (mm)")
    for ax in (ax_cum, ax_step):
        ax.grid(True, lw=0.4, alpha=0.5)
        ax.tick_params(labelsize=8)


def displacement_figure(curves: Sequence[DisplacementCurves], dpi: float = 110) -> Figure:
    """One row of two panels per sequence (cumulative, per step), one legend below them all."""
    if not curves:
        raise ParameterError("curves", "are empty: give at least one sequence to draw")
    methods: list[str] = []
    for c in curves:
        methods += [m for m in c.rows if m not in methods]
    styles = colours(methods)
    fig = _figure((12.0, 0.6 + 2.9 * len(curves)), dpi)
    axes = fig.subplots(len(curves), 2, squeeze=False)
    for (ax_cum, ax_step), one in zip(axes, curves, strict=True):
        _draw(ax_cum, ax_step, one, styles)
    for ax in axes[-1]:
        ax.set_xlabel("time since the first trace (s)")
    handles, labels = [], []
    for ax in axes[:, 0]:
        for handle, label in zip(*ax.get_legend_handles_labels(), strict=True):
            if label not in labels:
                handles.append(handle)
                labels.append(label)
    fig.legend(handles, labels, loc="outside lower center", ncol=min(len(labels), 6), fontsize=9, frameon=False)
    return fig


def plot_displacement(out: str | Path, curves: Sequence[DisplacementCurves], dpi: float = 110) -> Path:
    """Draw ``curves`` (``displacement_figure``) into the PNG ``out``, atomically; return its path."""
    return save_png(displacement_figure(curves, dpi), out, dpi)
