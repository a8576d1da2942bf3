"""Loader throughput over a full epoch, against one training step of the paper's GPRFormer.

On a directory of converted sequences (by default 35 synthetic 10-minute sequences, made with
``marslgpr-data synth ... -n 35 --duration 600`` and ``convert``), this measures windows per
second over one full epoch of the training split with the paper's filters, for 0 and 2
workers, cold (a fresh dataset: files read, every window filtered) and cached (the second
epoch of persistent workers), each three ways: batched (the DataLoader fetches a batch with
``SequenceDataset.__getitems__``, one gather) and per-item (the same dataset behind a wrapper
without ``__getitems__``, so that the DataLoader calls ``ds[i]`` for each index, as it did before
``__getitems__``), both through the default collate; and gathered: ``__getitems__`` with
``collate_fn=collate_windows``, which hands the gathered batch over without taking it apart and
stacking it again (what the DataModule and the training loop use). All three give the same
batches. It then
times one training step (forward, backward, Adam) of the paper's GPRFormer
(``baselines.gprformer``, its default config) at batch 128 and prints how long the loader
takes to deliver one batch, as a share of that step. The loader must not be what a
training run waits on.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

import torch
from torch import nn
from torch.utils.data import DataLoader, Dataset

from marslgpr_data import SequenceDataset
from marslgpr_data.baselines.gprformer import GPRFormer, GPRFormerConfig
from marslgpr_data.datasets import collate_windows


def model_step_seconds(batch: int = 128, repeats: int = 20) -> float:
    """Seconds of one training step (forward, backward, Adam) of the paper's GPRFormer."""
    torch.manual_seed(0)
    config = GPRFormerConfig()
    model = GPRFormer(config)
    optimiser = torch.optim.Adam(model.parameters(), lr=1e-4)
    x, y = torch.randn(batch, config.window, config.samples), torch.randn(batch)
    for _ in range(3):  # warm-up
        loss = nn.functional.mse_loss(model(x), y)
        optimiser.zero_grad()
        loss.backward()
        optimiser.step()
    start = time.perf_counter()
    for _ in range(repeats):
        loss = nn.functional.mse_loss(model(x), y)
        optimiser.zero_grad()
        loss.backward()
        optimiser.step()
    return (time.perf_counter() - start) / repeats


class PerItem(Dataset):
    """The dataset without ``__getitems__``: the DataLoader fetches a batch one ``ds[i]`` at a time."""

    def __init__(self, dataset: SequenceDataset) -> None:
        self.dataset = dataset

    def __len__(self) -> int:
        return len(self.dataset)

    def __getitem__(self, i: int) -> dict:
        return self.dataset[i]


def epoch(loader: DataLoader) -> tuple[int, float]:
    start = time.perf_counter()
    n = 0
    for batch in loader:
        n += len(batch["bscan"])
    return n, time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--root", type=Path, default=Path("/tmp/bench-loader/h5"))
    parser.add_argument("--batch-size", type=int, default=128)
    parser.add_argument("--split", default="train", help="train, test, or all (files without a split)")
    args = parser.parse_args()
    rows = []
    for workers in (0, 2):
        for fetch in ("per-item", "batched", "gathered"):
            dataset = SequenceDataset(args.root, split=None if args.split == "all" else args.split)
            loader = DataLoader(
                PerItem(dataset) if fetch == "per-item" else dataset,
                batch_size=args.batch_size,
                shuffle=True,
                num_workers=workers,
                persistent_workers=workers > 0,
                collate_fn=collate_windows if fetch == "gathered" else None,
            )
            for label in ("cold", "cached"):
                n, seconds = epoch(loader)
                rows.append({"workers": workers, "fetch": fetch, "epoch": label, "windows": n, "seconds": seconds})
            del loader  # its workers end before the next loader's start
    step = model_step_seconds(args.batch_size)
    print(
        f"{len(dataset.sequences)} sequences ({args.split}), {len(dataset)} windows, "
        f"{os.cpu_count()} CPUs, torch {torch.__version__}"
    )
    print(f"GPRFormer training step at batch {args.batch_size}: {step * 1000:.1f} ms (forward, backward, Adam, CPU)")
    print(f"{'workers':>7} {'fetch':>9} {'epoch':>7} {'windows/s':>10} {'ms/batch':>9} {'loader/step':>12}")
    for r in rows:
        per_batch = r["seconds"] / (r["windows"] / args.batch_size)
        r["ratio"] = per_batch / step
        print(
            f"{r['workers']:>7} {r['fetch']:>9} {r['epoch']:>7} {r['windows'] / r['seconds']:10.0f} "
            f"{per_batch * 1000:9.2f} {r['ratio']:12.3f}"
        )
    results = Path(__file__).with_name("results")
    results.mkdir(exist_ok=True)
    (results / "bench_loader.json").write_text(json.dumps({"step_s": step, "rows": rows}, indent=2))


if __name__ == "__main__":
    main()
