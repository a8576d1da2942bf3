"""One GPRFormer training step (forward, MSE, backward, Adam) at batch 128 on the CPU: eager
against ``torch.compile``, at 1 and 2 threads.

The model is the paper's (4.04 M parameters), on random windows of its input shape; a step is
what ``baselines.training`` does for each batch. Each configuration: warm-up steps (for the
compiled one the first of them compiles, and that time is printed), then the median of the
timed steps. ``torch.compile`` needs a C++ compiler on the CPU (inductor); where it fails,
the line says why.

::

    python benchmarks/bench_train_step.py --steps 20
"""

from __future__ import annotations

import argparse
import statistics
import time

import torch
from torch.nn import functional as F

from marslgpr_data.baselines.gprformer import GPRFormer, GPRFormerConfig


def step_seconds(compiled: bool, threads: int, batch: int, steps: int) -> tuple[float, float]:
    """(median seconds a step, seconds of the first step: the compile, for a compiled model)."""
    torch.set_num_threads(threads)
    config = GPRFormerConfig()
    model = GPRFormer(config)
    optimizer = torch.optim.Adam(model.parameters(), lr=1e-4)
    forward = torch.compile(model) if compiled else model
    bscan = torch.randn(batch, config.window, config.samples)
    target = torch.randn(batch)

    def one() -> float:
        start = time.perf_counter()
        loss = F.mse_loss(forward(bscan), target)
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()
        return time.perf_counter() - start

    first = one()
    for _ in range(2):
        one()
    return statistics.median(one() for _ in range(steps)), first


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--batch", type=int, default=128)
    parser.add_argument("--steps", type=int, default=20, help="Timed steps of each configuration.")
    parser.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    args = parser.parse_args()
    print(f"GPRFormer training step at batch {args.batch}, CPU, torch {torch.__version__}")
    print(f"{'threads':>7} {'eager ms':>9} {'compiled ms':>12} {'speed-up':>9} {'compile s':>10}")
    for threads in args.threads:
        eager, _ = step_seconds(False, threads, args.batch, args.steps)
        try:
            compiled, first = step_seconds(True, threads, args.batch, args.steps)
        except Exception as exc:  # inductor needs a compiler and more; say why and go on
            print(f"{threads:>7} {eager * 1e3:9.1f}   torch.compile failed: {type(exc).__name__}: {exc}"[:200])
            continue
        print(f"{threads:>7} {eager * 1e3:9.1f} {compiled * 1e3:12.1f} {eager / compiled:8.2f}x {first:10.1f}")


if __name__ == "__main__":
    main()
