"""Where each run's distance goes wrong: the drift on every test sequence, split by step size.

The cumulative RMSE of a ten-minute sequence is mostly its drift (``DisplacementResult.drift``:
where the running sum ends, as a share of the distance driven), so this splits each run's
drift into what its steps of each size contributed: slow steps (up to 8 cm between stacked
traces, where two traces still share much), middling ones (8 to 15 cm) and fast ones (over
15 cm, beyond which two synthetic traces share nothing: ``bench_decorrelation.py``). The three
parts add up to the drift. A model that leans on the training mean reads slow steps long and
fast ones short, and a sequence's drift is the net of the two: it depends on the site (how
little its B-scans hold) as much as on how much of the sequence was driven fast.

For every run it predicts the test split with each kept checkpoint (``--checkpoints``; by
default the last only), so that two consecutive epochs of one run can be compared; with
``--ensemble`` it adds the mean of the GPRFormer runs' last predictions (the same windows) as
one more row.

::

    python benchmarks/bench_drift.py --data /tmp/paper/h5 /tmp/paper/runs/tuned /tmp/paper/runs/wick --checkpoints
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import torch

from marslgpr_data.baselines.evaluation import ScoredSequence, read_test_sequence
from marslgpr_data.baselines.inference import dataset_for, load_model, predict
from marslgpr_data.baselines.predictions import WindowPredictions
from marslgpr_data.baselines.runs import open_run
from marslgpr_data.datasets.sequence_dataset import converted_sequences
from marslgpr_data.metrics import DisplacementMetric, DisplacementResult

BANDS = (("slow", -np.inf, 0.08), ("middling", 0.08, 0.15), ("fast", 0.15, np.inf))
"""Step sizes (m between stacked traces): each band is (lower, upper], so a step standing
still is slow."""


def split_drift(result: DisplacementResult) -> dict[str, float]:
    """The drift and what each band of step size contributed to it (shares of the distance)."""
    size = np.abs(result.reference)
    error = result.estimate - result.reference
    distance = result.distance_m
    out = {"drift": result.drift}
    for name, low, high in BANDS:
        band = (size > low) & (size <= high)
        out[name] = float(error[band].sum() / distance)
        if name == "fast":
            out["fast_steps"] = float(band.mean())
    return out


def score(predictions: list[WindowPredictions], tests: dict[str, ScoredSequence]) -> dict[str, dict[str, float]]:
    """Per test sequence: cumulative and per-step RMSE, the drift and its split."""
    out = {}
    for p in predictions:
        sequence = tests[p.sequence]
        result = DisplacementMetric(p.span).process(p.sequence, p.starts, p.prediction, sequence.reference)
        out[p.sequence] = {
            "site": sequence.site,
            "cumulative_rmse_mm": result.cumulative_rmse_mm,
            "step_rmse_mm": result.step_rmse_mm,
            "distance_m": result.distance_m,
            **split_drift(result),
        }
    return out


def print_rows(label: str, scored: dict[str, dict[str, float]]) -> None:
    for name, s in scored.items():
        print(
            f"| {label} | {name} ({s['site']}) | {s['cumulative_rmse_mm']:.0f} | {s['step_rmse_mm']:.2f} "
            f"| {100 * s['fast_steps']:.1f} | {100 * s['drift']:+.1f} | {100 * s['slow']:+.1f} "
            f"| {100 * s['middling']:+.1f} | {100 * s['fast']:+.1f} |",
            flush=True,
        )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("runs", nargs="+", type=Path, help="Run directories (marslgpr-data train).")
    parser.add_argument("--data", type=Path, required=True, help="Directory of converted sequences.")
    parser.add_argument("--split", default="test")
    parser.add_argument("--checkpoints", action="store_true", help="Every kept checkpoint, not only the last.")
    parser.add_argument("--ensemble", action="store_true", help="Add the mean of the GPRFormer runs' last predictions.")
    parser.add_argument("--threads", type=int, default=2, help="torch intra-op threads.")
    parser.add_argument("--results", type=Path, default=Path(__file__).parent / "results" / "bench_drift.json")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)

    known = converted_sequences(args.data)
    tests = {name: read_test_sequence(path) for name, (path, split) in known.items() if split == args.split}
    print(
        "| run, epoch | sequence | cumulative mm | per step mm | fast steps % | drift % "
        "| from slow steps | from middling | from fast |"
    )
    print("|---|---|---:|---:|---:|---:|---:|---:|---:|")
    results: dict[str, object] = {}
    last: list[list[WindowPredictions]] = []
    for path in args.runs:
        run = open_run(path)
        kept = run.finished_epochs() if args.checkpoints else run.finished_epochs()[-1:]
        if not kept:
            raise SystemExit(f"{path}: has no checkpoint to predict with")
        for epoch in kept:
            net = load_model(run, epoch)
            predictions = predict(net, dataset_for(net, str(args.data), args.split))
            label = f"{path.name}, {epoch}"
            results[label] = scored = score(predictions, tests)
            print_rows(label, scored)
            if epoch == kept[-1] and run.kind.name == "gprformer":
                last.append(predictions)
    if args.ensemble and len(last) < 2:
        print(f"--ensemble: {len(last)} GPRFormer run given; the mean needs two or more")
    elif args.ensemble:
        mean = []
        for group in zip(*last, strict=True):
            first = group[0]
            if any(p.sequence != first.sequence or not np.array_equal(p.starts, first.starts) for p in group):
                raise SystemExit("the GPRFormer runs predict different windows: give runs of one window")
            value = np.mean([p.prediction for p in group], axis=0)
            mean.append(WindowPredictions(first.sequence, first.starts, value, first.span))
        results["ensemble"] = scored = score(mean, tests)
        print_rows(f"mean of {len(last)} GPRFormer runs", scored)
    args.results.parent.mkdir(parents=True, exist_ok=True)
    args.results.write_text(
        json.dumps(
            {
                "data": str(args.data),
                "bands_m": {name: [None if np.isinf(a) else a, None if np.isinf(b) else b] for name, a, b in BANDS},
                "results": results,
            },
            indent=2,
        )
    )
    print(f"written: {args.results}")


if __name__ == "__main__":
    main()
