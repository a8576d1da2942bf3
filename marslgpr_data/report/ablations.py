"""The paper's ablation (Table V) and its alpha and k sweeps (Figs. 7 and 8): which GPRFormer
variants to train, and their figures beside the paper's.

Each variant is GPRFormer's config with one change (``VARIANTS``); the figure of a variant is the
cumulative displacement RMSE over all the test sequences pooled (the ``all`` column of the
displacement table), the paper's "RMSE across all four test sequences".
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from ..baselines.evaluation import DisplacementTable
from ..errors import ParameterError
from .published import PUBLISHED_ABLATION, PUBLISHED_ALPHA, PUBLISHED_K

ABLATIONS: dict[str, dict[str, Any]] = {
    "no B-scan filter": {"filters": None},
    "no linear encoder": {"encoder": False},
    "dropout 0": {"dropout": 0.0},
    "no sequence pooling": {"pooling": "mean"},
    "one layer, one head": {"layers": 1, "heads": 1},
}
"""Table V's rows after the first, as config changes of GPRFormer's (the paper's order)."""

SWEEPS: dict[str, tuple[str, tuple[float, ...]]] = {
    "alpha": ("alpha", tuple(a for a, _ in PUBLISHED_ALPHA)),
    "k": ("window", tuple(k for k, _ in PUBLISHED_K)),
}
"""Each sweep: the config key it sets and the values the paper tried."""


@dataclass(frozen=True)
class Variant:
    """One GPRFormer run the report trains: its directory name, its label and its config changes."""

    name: str
    label: str
    overrides: Mapping[str, Any]
    sweep: str | None = None
    value: float | None = None


def _slug(label: str) -> str:
    return "".join(c if c.isalnum() else "-" for c in label.lower()).strip("-").replace("--", "-")


def variants(ablations: bool, sweeps: tuple[str, ...], base: Mapping[str, Any] | None = None) -> list[Variant]:
    """The GPRFormer variants to train beside the report's GPRFormer, whose config is ``base``
    (default: the paper's): the ablation's, then each sweep's, leaving out a sweep's value that
    is ``base``'s own (that run is the sweep's point there, not trained twice)."""
    own = {"window": 10, "alpha": None, **(base or {})}
    out = []
    if ablations:
        out += [Variant(f"gprformer-{_slug(label)}", label, overrides) for label, overrides in ABLATIONS.items()]
    for sweep in sweeps:
        if sweep not in SWEEPS:
            raise ParameterError("sweeps", f"names an unknown sweep {sweep!r}; choose from {', '.join(SWEEPS)}")
        key, values = SWEEPS[sweep]
        for value in values:
            typed = int(value) if key == "window" else float(value)
            if own.get(key) == typed:
                continue
            out.append(Variant(f"gprformer-{sweep}-{typed}", f"{sweep} = {typed}", {key: typed}, sweep, typed))
    return out


def all_rmse(table: DisplacementTable, method: str) -> float:
    """``method``'s cumulative RMSE (mm) over all the test sequences pooled."""
    column = table.columns[-1]
    cell = table.cell(method, column)
    return cell.rmse_mm if cell.complete else math.nan


def ablation_markdown(figures: Mapping[str, float]) -> str:
    """Table V's layout: a check mark per component kept, ours then the paper's figure."""
    components = ("B-scan filter", "encoder", "dropout", "seq pooling", "# layers")
    removed = {
        "GPRFormer (all components)": None,
        "no B-scan filter": 0,
        "no linear encoder": 1,
        "dropout 0": 2,
        "no sequence pooling": 3,
        "one layer, one head": 4,
    }
    published = dict(PUBLISHED_ABLATION)
    ours = [v for v in figures.values() if math.isfinite(v)]
    best = min(ours) if ours else math.nan
    out = [
        "## Ablation: cumulative displacement RMSE (mm), all test sequences",
        "",
        "| " + " | ".join(components) + " | ours | paper (real data) |",
        "|" + ":-:|" * len(components) + "---:|---:|",
    ]
    for label, gone in removed.items():
        if label not in figures:
            continue
        marks = ["" if i == gone else "✓" for i in range(len(components))]
        value = figures[label]
        text = "-" if not math.isfinite(value) else f"{value:.2f}"
        if math.isfinite(value) and value == best:
            text = f"**{text}**"
        out.append("| " + " | ".join(marks) + f" | {text} | {published[label]:.2f} |")
    out.append("")
    return "\n".join(out)


def sweep_markdown(sweep: str, ours: Mapping[float, float]) -> str:
    published = dict(PUBLISHED_ALPHA if sweep == "alpha" else PUBLISHED_K)
    values = sorted(set(published) | set(ours))
    out = [
        f"## Sweep of {sweep}: cumulative displacement RMSE (mm), all test sequences",
        "",
        f"| {sweep} | ours | paper (real data) |",
        "|---:|---:|---:|",
    ]
    for v in values:
        mine = ours.get(v, math.nan)
        theirs = published.get(v)
        out.append(
            f"| {v:g} | {'-' if not math.isfinite(mine) else f'{mine:.2f}'} | "
            f"{'-' if theirs is None else f'{theirs:.2f}'} |"
        )
    out.append("")
    return "\n".join(out)
