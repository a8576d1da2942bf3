"""How often the paper's orderings hold, test sequence by test sequence, over many of them.

The paper's table has one test sequence a site. On the synthetic world a ten-minute sequence's
cumulative cell is decided by a few percent of drift (``bench_drift.py``), so whether
"GPRFormer beats Wick.* on every test sequence" holds on one draw of four sequences is a matter
of chance that the table cannot show. This benchmark scores trained runs (the run directories
of ``bench_baselines.py``, their last checkpoints) on a directory with many test sequences a
site and counts on how many of each site's sequences each ordering holds, for the cumulative
and the per-step RMSE:

- each GPRFormer run against each Wick.* run;
- each GPRFormer run against the mean predictor;
- each GPRFormer run against the raw wheel encoders (the paper: better on sand, worse on
  concrete).

From the per-site rates it gives the chance that a table of one sequence a site, drawn at
random from these, shows GPRFormer beating Wick.* on all four (the product of the four rates),
and the verdict on the site columns (each site's sequences pooled; a single site has none).

Then, per test sequence, its mean step between stacked traces beside each learned row's drift
and cumulative figure (marking where a GPRFormer run loses to Wick.*), and per row a straight
line through its drifts against the mean steps: the correlation, the slope in points a
centimetre, the line's drift at the train split's mean step and the scatter about the line.
The mean step is the sequence's, over all its steps (Wick.* scores all but the first 200 or
so). A model that leans on its training mean reads a sequence driven slower than the training
average long and a faster one short; the mean predictor, which takes everything from the mean,
gives the slope of leaning on it wholly.

The directory holds the runs' training sequences (from which the calibrated wheels and the
mean predictor learn, as in the table) and the test sequences: links to both, as below. No
run may have trained or validated on a test sequence (``score_runs`` refuses). Nothing is
written into the runs.

::

    for s in 2041 2043; do
        marslgpr-data synth /tmp/more-tests/raw-$s -n 12 --duration 600 --test-sequences 12 --seed $s
        marslgpr-data convert /tmp/more-tests/raw-$s /tmp/more-tests/h5 --no-keep-raw
    done
    mkdir /tmp/orderings && ln -s /tmp/paper/h5/* /tmp/more-tests/h5/* /tmp/orderings/
    python benchmarks/bench_orderings.py --data /tmp/orderings /tmp/paper/runs/tuned /tmp/paper/runs/wick

(``/tmp/paper`` as ``bench_baselines.py`` makes it: its four test sequences join the 24.)
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

import numpy as np
import torch

from marslgpr_data.baselines.evaluation import WHEELS, Column, DisplacementTable
from marslgpr_data.baselines.run_evaluation import MEAN, score_runs
from marslgpr_data.datasets.sequence_dataset import converted_sequences
from marslgpr_data.h5 import open_sequence

TABLES = ("cumulative", "step")


def beats(table: DisplacementTable, row: str, other: str, column: Column, metric: str) -> bool | None:
    """Whether ``row`` scores below ``other`` in ``column``; None where either has nothing there."""
    a, b = table.cell(row, column, metric).rmse_mm, table.cell(other, column, metric).rmse_mm
    return None if math.isnan(a) or math.isnan(b) else a < b


def wins(table: DisplacementTable, row: str, other: str, metric: str) -> dict[str, tuple[int, int]]:
    """Per site: on how many of its test sequences ``row`` scores below ``other``, of how many
    both scored."""
    out: dict[str, tuple[int, int]] = {}
    for column in (c for c in table.columns if c.kind == "sequence"):
        won = beats(table, row, other, column, metric)
        if won is not None:
            so_far, n = out.get(column.site or "unknown", (0, 0))
            out[column.site or "unknown"] = (so_far + won, n + 1)
    return out


def site_verdicts(table: DisplacementTable, row: str, other: str, metric: str) -> dict[str, bool]:
    """Per site, on its sequences pooled: whether ``row`` scores below ``other`` (a site where
    either has nothing to score is left out)."""
    verdicts = {c.site or "unknown": beats(table, row, other, c, metric) for c in table.columns if c.kind == "site"}
    return {site: won for site, won in verdicts.items() if won is not None}


def finite_or_none(value: float) -> float | None:
    """``value``, or None where it is NaN (JSON has no NaN)."""
    return None if math.isnan(value) else value


def mean_step_m(reference: np.ndarray) -> float:
    """The mean size of a sequence's steps between stacked traces (m), masked steps left out."""
    size = np.abs(reference[np.isfinite(reference)])
    return float(size.mean()) if size.size else float("nan")


def training_mean_step_m(data: Path) -> float:
    """The mean step of the train split's sequences, pooled: the speed a model that leans on its
    training mean reads where the B-scans say little."""
    references = []
    for path, split in converted_sequences(data).values():
        if split == "train":
            with open_sequence(path) as f:
                references.append(f.read("aligned/displacement").astype(np.float64))
    return mean_step_m(np.concatenate(references)) if references else float("nan")


def drift_against_speed(
    table: DisplacementTable, rows: list[str], speed: np.ndarray, at_m: float
) -> dict[str, dict[str, float]]:
    """Per row: a straight line through its drift on each test sequence against the sequence's
    mean step (``speed``, m, in the order of ``table.sequences``). The correlation; the slope,
    in points of drift a centimetre of mean step; the line's drift at a mean step of ``at_m``
    (the training split's); and the scatter about the line (its residuals' standard deviation,
    points)."""
    out = {}
    for row in rows:
        drift = np.array([table.drift(row, s.name) for s in table.sequences])
        keep = np.isfinite(drift) & np.isfinite(speed)
        if keep.sum() < 3:
            continue
        x, y = 100 * speed[keep], 100 * drift[keep]
        slope, intercept = np.polyfit(x, y, 1)
        residual = y - (intercept + slope * x)
        out[row] = {
            "correlation": float(np.corrcoef(x, y)[0, 1]),
            "slope_points_per_cm": float(slope),
            "drift_at_training_mean_step": float(intercept + slope * 100 * at_m),
            "scatter_points": float(residual.std(ddof=2)),
        }
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("runs", nargs="+", type=Path, help="Run directories (marslgpr-data train).")
    parser.add_argument("--data", type=Path, required=True, help="Training and test sequences, converted.")
    parser.add_argument("--threads", type=int, default=2, help="torch intra-op threads.")
    parser.add_argument("--results", type=Path, default=Path(__file__).parent / "results" / "bench_orderings.json")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)

    scored = score_runs(args.runs, args.data, on_run=lambda p: print(f"predicting with {p}", flush=True))
    table = scored.table
    sites = list(dict.fromkeys(c.site or "unknown" for c in table.columns if c.kind == "sequence"))
    gprformers = [r.title for r in scored.rows if r.run.kind.name == "gprformer"]
    wicks = [r.title for r in scored.rows if r.run.kind.name == "wick"]
    per_site = [sum(1 for c in table.columns if c.kind == "sequence" and (c.site or "unknown") == s) for s in sites]
    print(f"{len(scored.files)} test sequences: " + ", ".join(f"{s} {n}" for s, n in zip(sites, per_site, strict=True)))

    comparisons = [(g, w, f"beats {w}") for g in gprformers for w in wicks]
    comparisons += [(g, MEAN, "beats the mean predictor") for g in gprformers]
    comparisons += [(g, WHEELS, "beats the wheel encoders") for g in gprformers]
    records = []
    print("| row | ordering | metric | " + " | ".join(sites) + " | chance on one a site | pooled, per site |")
    print("|---|---|---|" + "---:|" * len(sites) + "---:|---|")
    for row, other, ordering in comparisons:
        for metric in TABLES:
            counts = wins(table, row, other, metric)
            # One random sequence a site: the product over every site, so only when each has one.
            chance = math.prod(won / n for won, n in counts.values()) if set(counts) == set(sites) else math.nan
            pooled = site_verdicts(table, row, other, metric)
            records.append(
                {
                    "row": row,
                    "other": other,
                    "metric": metric,
                    "wins": {s: list(v) for s, v in counts.items()},
                    "chance_all_sites": finite_or_none(chance),
                    "pooled": pooled,
                }
            )
            cells = " | ".join(f"{counts[s][0]} of {counts[s][1]}" if s in counts else "-" for s in sites)
            verdict = ", ".join(f"{s} {'yes' if pooled[s] else 'no'}" if s in pooled else f"{s} -" for s in sites)
            print(f"| {row} | {ordering} | {metric} | {cells} | {chance:.2f} | {verdict} |", flush=True)

    learned = gprformers + wicks
    train_step = training_mean_step_m(args.data)
    print()
    print(f"Each test sequence's mean step and each row's drift (the train split's: {100 * train_step:.2f} cm)")
    print("| sequence | mean step, cm | " + " | ".join(f"{r}: drift %, cumulative mm" for r in learned) + " |")
    print("|---|---:|" + "---|" * len(learned))
    speed = np.array([mean_step_m(s.reference) for s in table.sequences])
    sequences = []
    columns = (c for c in table.columns if c.kind == "sequence")
    for s, column, step in zip(table.sequences, columns, speed, strict=True):
        cells = []
        for r in learned:
            drift, rmse = table.drift(r, s.name), table.cell(r, column).rmse_mm
            loses = r in gprformers and any(beats(table, w, r, column, "cumulative") for w in wicks)
            cells.append(f"{100 * drift:+.1f}, {rmse:.0f}" + (" (loses)" if loses else ""))
        sequences.append({"sequence": s.name, "site": s.site, "mean_step_m": finite_or_none(float(step))})
        print(f"| {s.label} | {100 * step:.2f} | " + " | ".join(cells) + " |")
    # The mean predictor too: its slope is that of taking everything from the mean.
    against = drift_against_speed(table, [*learned, MEAN], speed, train_step)
    print()
    print("| row | correlation of drift and mean step | points a cm | drift at the train split's mean step | scatter |")
    print("|---|---:|---:|---:|---:|")
    for r, fit in against.items():
        print(
            f"| {r} | {fit['correlation']:+.2f} | {fit['slope_points_per_cm']:+.1f} "
            f"| {fit['drift_at_training_mean_step']:+.1f} | {fit['scatter_points']:.1f} |"
        )
    print()
    print(table.to_markdown())
    args.results.parent.mkdir(parents=True, exist_ok=True)
    args.results.write_text(
        json.dumps(
            {
                "data": str(args.data),
                "runs": [str(p) for p in args.runs],
                "orderings": records,
                "training_mean_step_m": finite_or_none(train_step),
                "sequences": sequences,
                "drift_against_speed": against,
                "table": table.records(),
            },
            indent=2,
        )
    )
    print(f"written: {args.results}")


if __name__ == "__main__":
    main()
