"""The paper's displacement table on a synthetic world of the paper's proportions.

Trains GPRFormer (each named variant: the paper's config, and the changes to training this
project found it needs) and Wick.* on the train split of a directory of converted sequences
(by default 35 training and 4 test 10-minute sequences over the four sites, a new ground each
sequence), evaluates every run with the rows that need no model (wheel encoders, calibrated
wheels, the mean predictor, the oracle), prints the table, the training times and where the
time went, and checks the orderings the paper reports on real data:

- GPRFormer beats the mean predictor on every site;
- GPRFormer beats Wick.* on every test sequence;
- GPRFormer beats the raw wheel encoders on the high-slip sand site;
- GPRFormer loses to the wheel encoders on concrete.

::

    marslgpr-data synth /tmp/paper/raw -n 39 --duration 600 --test-sequences 4 --seed 2026
    marslgpr-data convert /tmp/paper/raw /tmp/paper/h5 --no-keep-raw
    python benchmarks/bench_baselines.py --data /tmp/paper/h5 --out /tmp/paper/runs

``--variants tuned-nll`` adds the tuned GPRFormer with a heteroscedastic head (a variance per
window, Gaussian negative log-likelihood), whose evaluation reports its calibration;
``tuned-shift40`` the tuned one with shifts of up to 40 samples; ``tuned-seed1`` the tuned one
from another seed (weights, validation draw, shuffling), to see how much two runs differ;
``tuned-k20`` the tuned one reading windows of 20 traces (k = 20, the paper's Fig. 6 axis),
to see whether a longer window pulls less towards the training mean. A run
directory that exists is resumed (a finished one trains nothing), so runs trained apart, at a
thread each, are put in one table by naming them all.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import torch

from marslgpr_data.baselines.evaluation import GPRFORMER, WHEELS, WICK
from marslgpr_data.baselines.models import model_kind
from marslgpr_data.baselines.run_evaluation import MEAN, evaluate_runs
from marslgpr_data.baselines.runs import open_run
from marslgpr_data.baselines.training import train

TUNED: dict[str, object] = {
    "learning_rate": 3e-4,
    "lr_warmup_steps": 200,
    "direction": "magnitude",
    "augment_reverse": 0.5,
    "augment_noise": 0.05,
    "augment_gain": 0.1,
    "augment_shift": 16,
}
"""The changes to training GPRFormer needs here (docs/baselines.md says what each does, docs/baselines-results.md
what they measured)."""
VARIANTS: dict[str, tuple[str, dict[str, object]]] = {
    "paper": ("gprformer", {}),
    "tuned": ("gprformer", TUNED),
    "wick": ("wick", {}),
    "tuned-nll": ("gprformer", {**TUNED, "heteroscedastic": True, "loss": "gaussian_nll"}),
    "tuned-shift40": ("gprformer", {**TUNED, "augment_shift": 40}),
    "tuned-seed1": ("gprformer", {**TUNED, "seed": 1}),
    "tuned-k20": ("gprformer", {**TUNED, "window": 20}),
}
"""Each run of the benchmark: the model and the config keys it changes from the model's defaults."""


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--data", type=Path, required=True, help="Directory of converted sequences.")
    parser.add_argument("--out", type=Path, required=True, help="Directory for the run directories.")
    parser.add_argument(
        "--variants", default="paper,tuned,wick", help=f"Comma-separated variants to run, of: {', '.join(VARIANTS)}."
    )
    parser.add_argument("--epochs", type=int, default=10, help="Epochs of each GPRFormer run.")
    parser.add_argument("--wick-epochs", type=int, default=10, help="Epochs of the Wick.* run.")
    parser.add_argument("--threads", type=int, default=2, help="torch intra-op threads.")
    parser.add_argument("--results", type=Path, default=Path(__file__).parent / "results" / "bench_baselines.json")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)

    timings = {}
    run_dirs = []
    for name in args.variants.split(","):
        model, changes = VARIANTS[name]
        epochs = args.wick_epochs if model == "wick" else args.epochs
        out = args.out / name
        kind = model_kind(model)
        resume = (out / "run.json").is_file()
        config = None if resume else kind.configure(changes, epochs=epochs)
        started = time.perf_counter()
        run = train(
            args.data,
            out,
            kind,
            config,
            device="cpu",
            resume=resume,
            on_epoch=lambda r, name=name: print(
                f"{name} epoch {r.epoch}: train {r.train_loss:.5f} val {r.val_loss:.5f} "
                f"({r.seconds:.0f} s: data {r.data_s:.0f}, forward {r.forward_s:.0f}, backward {r.backward_s:.0f})",
                flush=True,
            ),
        )
        run = open_run(out)
        timings[name] = {
            "epochs": len(run.history),
            "wall_s_this_call": time.perf_counter() - started,
            "train_s": sum(r.seconds for r in run.history),
            "data_s": sum(r.data_s for r in run.history),
            "forward_s": sum(r.forward_s for r in run.history),
            "backward_s": sum(r.backward_s for r in run.history),
            "windows_per_s": run.history[-1].windows_per_s,
            "train_loss": run.history[-1].train_loss,
            "val_loss": run.history[-1].val_loss,
            "config": run.config.to_dict(),
        }
        run_dirs.append(out)

    table = evaluate_runs(run_dirs, args.data)
    print(table.to_markdown())
    print("| run | epochs | training s | data s | forward s | backward s | windows/s |")
    print("|---|---:|---:|---:|---:|---:|---:|")
    for name, t in timings.items():
        print(
            f"| {name} | {t['epochs']} | {t['train_s']:.0f} | {t['data_s']:.0f} | {t['forward_s']:.0f} "
            f"| {t['backward_s']:.0f} | {t['windows_per_s']:.0f} |"
        )

    checks = orderings(table)
    for line, ok in checks:
        print(f"{'holds' if ok else 'DOES NOT HOLD'}: {line}")
    args.results.parent.mkdir(parents=True, exist_ok=True)
    args.results.write_text(
        json.dumps(
            {
                "data": str(args.data),
                "timings": timings,
                "table": table.records(),
                "orderings": [{"ordering": line, "holds": ok} for line, ok in checks],
                "threads": args.threads,
            },
            indent=2,
        )
    )
    print(f"written: {args.results}")


def orderings(table) -> list[tuple[str, bool]]:  # type: ignore[no-untyped-def]
    """The paper's orderings, for each GPRFormer row of the table."""
    columns = table.columns
    sequences = [c for c in columns if c.kind == "sequence"]
    sites = {c.site: c for c in columns if c.kind == "site"}

    def rmse(method: str, column) -> float:  # type: ignore[no-untyped-def]
        return table.cell(method, column).rmse_mm

    out = []
    wick = next((m for m in table.methods if m.startswith(WICK)), None)
    for row in (m for m in table.methods if m.startswith(GPRFORMER)):
        out.append(
            (f"{row} beats the mean predictor on every site", all(rmse(row, c) < rmse(MEAN, c) for c in sites.values()))
        )
        if wick is not None:
            out.append(
                (f"{row} beats {wick} on every test sequence", all(rmse(row, c) < rmse(wick, c) for c in sequences))
            )
        if "sand" in sites:
            out.append(
                (f"{row} beats the wheel encoders on sand", rmse(row, sites["sand"]) < rmse(WHEELS, sites["sand"]))
            )
        if "concrete" in sites:
            out.append(
                (
                    f"{row} loses to the wheel encoders on concrete",
                    rmse(row, sites["concrete"]) > rmse(WHEELS, sites["concrete"]),
                )
            )
    return out


if __name__ == "__main__":
    main()
