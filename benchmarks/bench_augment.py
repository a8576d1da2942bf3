"""What GPRFormer needs to generalize on a small synthetic world: one training recipe against another.

Each variant trains a fresh model for the same wall-clock budget on the train split of a
directory of converted sequences and prints, after every epoch, its training loss and, on the
test split, the MSE (m²), R² and correlation of its predictions with the truth. The target is
the size of the displacement over the window (``direction = "magnitude"``: the sign comes from
the encoders in the real pipeline); the batches go through the training's own ``augment``, so
a variant is a set of ``TrainingConfig`` keys. Unlike ``train``, the loop trains on the whole
train split (no validation hold-out) and keeps the learning rate constant after its warm-up
(no schedule). ``cnn`` is a small convolutional
network (not a baseline of the paper, not part of the package): a reference for what the
filtered B-scans hold when the model has a locality prior.

::

    marslgpr-data synth /tmp/exp/raw -n 20 --duration 300 --test-sequences 4 --seed 7
    marslgpr-data convert /tmp/exp/raw /tmp/exp/h5
    python benchmarks/bench_augment.py --data /tmp/exp/h5 --variants shift0,shift16 --minutes 6
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch
from torch import nn
from torch.nn import functional as F

from marslgpr_data.baselines.gprformer import GPRFormer, GPRFormerConfig
from marslgpr_data.baselines.training import augment, lr_factor, window_target
from marslgpr_data.datasets import SequenceDataset

COMMON = {
    "learning_rate": 3e-4,
    "lr_warmup_steps": 200,
    "augment_reverse": 0.5,
    "augment_noise": 0.05,
    "augment_gain": 0.1,
}
VARIANTS: dict[str, dict[str, object]] = {
    "reverse": {"learning_rate": 3e-4, "augment_reverse": 0.5},
    "shift0": {**COMMON, "augment_shift": 0},
    "shift16": {**COMMON, "augment_shift": 16},
    "shift40": {**COMMON, "augment_shift": 40},
    "shift16-lr1e-3": {**COMMON, "learning_rate": 1e-3, "augment_shift": 16},
    "cnn": {"learning_rate": 1e-3, "augment_reverse": 0.5},
}
"""Each variant: the TrainingConfig keys it sets (the model is GPRFormer at the paper's size, but
for ``cnn``)."""


class SmallCNN(nn.Module):
    """Three small convolutions over (trace, sample) and a two-layer head: 0.2 M parameters."""

    def __init__(self, scale: float, window: int, samples: int) -> None:
        super().__init__()
        self.scale = scale
        self.features = nn.Sequential(
            nn.Conv2d(1, 16, (3, 9), padding=(1, 4)),
            nn.ReLU(),
            nn.MaxPool2d((1, 4)),
            nn.Conv2d(16, 32, (3, 5), padding=(1, 2)),
            nn.ReLU(),
            nn.MaxPool2d((1, 5)),
            nn.Conv2d(32, 32, (3, 3), padding=(1, 1)),
            nn.ReLU(),
        )
        self.head = nn.Sequential(
            nn.Flatten(), nn.Linear(32 * window * (samples // 20), 64), nn.ReLU(), nn.Linear(64, 1)
        )

    def forward(self, bscan: torch.Tensor) -> torch.Tensor:
        return self.head(self.features(bscan[:, None] / self.scale))[:, 0]


def windows(ds: SequenceDataset) -> tuple[torch.Tensor, torch.Tensor]:
    batch = ds.__getitems__(list(range(len(ds))))
    columns = batch.columns if hasattr(batch, "columns") else batch
    return columns["bscan"].float(), columns["step_displacement"].float()


def run(name: str, changes: dict[str, object], data: tuple, minutes: float) -> list[dict[str, float]]:
    (x, steps), (x_test, steps_test) = data
    # A wall-clock budget has no last step to decay towards: the warm-up, then a constant rate.
    config = GPRFormerConfig(
        samples=x.shape[2], window=x.shape[1], direction="magnitude", lr_schedule="constant", **changes
    )
    span = config.window - 1
    truth = window_target(steps_test, span, "magnitude")
    torch.manual_seed(0)
    net: nn.Module = SmallCNN(float(x.std()), *x.shape[1:]) if name == "cnn" else GPRFormer(config)
    optimizer = torch.optim.Adam(net.parameters(), lr=config.learning_rate, weight_decay=config.weight_decay)
    generator = torch.Generator().manual_seed(0)
    history, step, started = [], 0, time.perf_counter()
    while time.perf_counter() - started < minutes * 60:
        order = torch.randperm(len(x), generator=generator)
        total = 0.0
        for i in range(0, len(order), config.batch_size):
            rows = order[i : i + config.batch_size]
            bscan, batch_steps = augment(x[rows], steps[rows], config, generator)
            for group in optimizer.param_groups:
                group["lr"] = config.learning_rate * lr_factor(config, step, step + 1)
            loss = F.mse_loss(net(bscan), window_target(batch_steps, span, "magnitude"))
            optimizer.zero_grad()
            loss.backward()
            optimizer.step()
            total += float(loss.detach()) * len(rows)
            step += 1
        net.eval()
        with torch.inference_mode():
            predicted = torch.cat([net(x_test[i : i + 512]) for i in range(0, len(x_test), 512)])
        net.train()
        mse = float(F.mse_loss(predicted, truth))
        record = {
            "epoch": len(history) + 1,
            "seconds": time.perf_counter() - started,
            "train": total / len(order),
            "test_mse": mse,
            "r2": 1 - mse / float(truth.var()),
            "corr": float(np.corrcoef(predicted.numpy(), truth.numpy())[0, 1]),
        }
        history.append(record)
        print(
            f"{name} epoch {record['epoch']} ({record['seconds']:.0f} s): train {record['train']:.4f}  "
            f"test MSE {mse:.4f}  R2 {record['r2']:.3f}  corr {record['corr']:.3f}",
            flush=True,
        )
    return history


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--data", required=True, help="Directory of converted sequences (train and test splits).")
    parser.add_argument("--variants", default="shift0,shift16", help=f"Comma-separated, of: {', '.join(VARIANTS)}.")
    parser.add_argument("--minutes", type=float, default=6.0, help="Wall-clock budget of each variant.")
    parser.add_argument("--threads", type=int, default=1)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    data = windows(SequenceDataset(args.data, split="train")), windows(SequenceDataset(args.data, split="test"))
    print(f"{len(data[0][0])} training and {len(data[1][0])} test windows")
    results = {name: run(name, VARIANTS[name], data, args.minutes) for name in args.variants.split(",")}
    print("| variant | epochs | train MSE | test MSE (last 3 epochs) | corr (last 3) |")
    print("|---|---:|---:|---|---|")
    for name, history in results.items():
        last = history[-3:]
        mses = " / ".join(f"{r['test_mse']:.3f}" for r in last)
        corrs = " / ".join(f"{r['corr']:.2f}" for r in last)
        print(f"| {name} | {len(history)} | {history[-1]['train']:.4f} | {mses} | {corrs} |")


if __name__ == "__main__":
    main()
