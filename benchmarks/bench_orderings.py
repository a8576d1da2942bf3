"""How often the paper's orderings hold, test sequence by test sequence, over many of them.

The paper's table has one test sequence a site. On the synthetic world a ten-minute sequence's
cumulative cell is decided by a few percent of drift (``bench_drift.py``), so whether
"GPRFormer beats Wick.* on every test sequence" holds on one draw of four sequences is a matter
of chance that the table cannot show. This benchmark scores trained runs (``bench_baselines.py``'s run
directories, their last checkpoints) on a directory with many test sequences a site and counts
on how many of each site's sequences each ordering holds, for the cumulative and the per-step
RMSE:

- each GPRFormer run against each Wick.* run;
- each GPRFormer run against the mean predictor;
- each GPRFormer run against the raw wheel encoders (the paper: better on sand, worse on
  concrete).

From the per-site rates it gives the chance that a table of one sequence a site, drawn at
random from these, shows GPRFormer beating Wick.* on all four (the product of the four rates),
and it prints the site columns (each site's sequences pooled) with the verdict on them.

The directory holds the runs' training sequences (from which the calibrated wheels and the
mean predictor learn, as in the table) and the test sequences: links to both, as below. No
run may have trained or validated on a test sequence (``score_runs`` refuses). Nothing is
written into the runs.

::

    marslgpr-data synth /tmp/more-tests/raw -n 24 --duration 600 --test-sequences 24 --seed 2041
    marslgpr-data convert /tmp/more-tests/raw /tmp/more-tests/h5 --no-keep-raw
    mkdir /tmp/orderings && ln -s /tmp/paper/h5/* /tmp/more-tests/h5/* /tmp/orderings/
    python benchmarks/bench_orderings.py --data /tmp/orderings /tmp/paper/runs/tuned /tmp/paper/runs/wick
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

import torch

from marslgpr_data.baselines.evaluation import WHEELS, DisplacementTable
from marslgpr_data.baselines.run_evaluation import MEAN, score_runs

TABLES = ("cumulative", "step")


def wins(table: DisplacementTable, row: str, other: str, metric: str) -> dict[str, tuple[int, int]]:
    """Per site: on how many of its test sequences ``row`` scores below ``other``, of how many
    both scored."""
    out: dict[str, tuple[int, int]] = {}
    for column in (c for c in table.columns if c.kind == "sequence"):
        a, b = table.cell(row, column, metric).rmse_mm, table.cell(other, column, metric).rmse_mm
        if math.isnan(a) or math.isnan(b):
            continue
        won, n = out.get(column.site or "unknown", (0, 0))
        out[column.site or "unknown"] = (won + (a < b), n + 1)
    return out


def site_verdicts(table: DisplacementTable, row: str, other: str, metric: str) -> dict[str, bool]:
    """Per site, on its sequences pooled: whether ``row`` scores below ``other``."""
    return {
        c.site or "unknown": table.cell(row, c, metric).rmse_mm < table.cell(other, c, metric).rmse_mm
        for c in table.columns
        if c.kind == "site"
    }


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
            chance = math.prod(won / n for won, n in counts.values()) if counts else math.nan
            pooled = site_verdicts(table, row, other, metric)
            records.append(
                {
                    "row": row,
                    "other": other,
                    "metric": metric,
                    "wins": {s: list(v) for s, v in counts.items()},
                    "chance_all_sites": chance,
                    "pooled": pooled,
                }
            )
            cells = " | ".join(f"{counts[s][0]} of {counts[s][1]}" if s in counts else "-" for s in sites)
            verdict = ", ".join(f"{s} {'yes' if pooled[s] else 'no'}" for s in sites if s in pooled)
            print(f"| {row} | {ordering} | {metric} | {cells} | {chance:.2f} | {verdict} |", flush=True)

    print()
    print(table.to_markdown())
    args.results.parent.mkdir(parents=True, exist_ok=True)
    args.results.write_text(
        json.dumps(
            {
                "data": str(args.data),
                "runs": [str(p) for p in args.runs],
                "orderings": records,
                "table": table.records(),
            },
            indent=2,
        )
    )
    print(f"written: {args.results}")


if __name__ == "__main__":
    main()
