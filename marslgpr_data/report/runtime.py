"""The paper's Table IV on this machine: how long one prediction takes (batch 1, as a rover
predicts as the traces come) and how much memory the process holds, per model, on the CPU and,
when there is one, the GPU; and the EKF's time a sequence beside it."""

from __future__ import annotations

import math
import sys
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import torch

from ..baselines.inference import dataset_for, load_model
from ..baselines.runs import Run
from .published import PUBLISHED_RUNTIME

GB = 1e9


@dataclass(frozen=True)
class RuntimeRow:
    model: str
    device: str
    predictions: int
    """How many single-window predictions were timed (after as many again to warm up)."""
    seconds: float
    """Mean wall time of one prediction."""
    peak_gb: float
    """CPU: the process's peak resident memory (everything it has loaded, as a user would see
    it); CUDA: the peak memory torch allocated on the device."""


def _peak_rss_gb() -> float:
    try:
        import resource  # POSIX only: imported where it is used
    except ImportError:
        return float("nan")
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss  # kilobytes on Linux, bytes on macOS
    return peak / GB if sys.platform == "darwin" else peak * 1024 / GB


def measure_inference(run: Run, title: str, data: str, *, device: str = "cpu", predictions: int = 100) -> RuntimeRow:
    """Time ``predictions`` single-window forward passes of ``run``'s model on real test windows."""
    net = load_model(run, device=device)
    ds = dataset_for(net, data, "test")
    n = min(predictions, len(ds))
    step = max(1, len(ds) // max(n, 1))  # spread over the test sequences
    windows = [ds[i * step]["bscan"].unsqueeze(0).to(device) for i in range(n)]
    cuda = device.startswith("cuda")
    if cuda:
        torch.cuda.reset_peak_memory_stats()
    with torch.inference_mode():
        for x in windows:  # warm up: first calls allocate and pick kernels
            net(x)
        if cuda:
            torch.cuda.synchronize()
        start = time.perf_counter()
        for x in windows:
            net(x)
        if cuda:
            torch.cuda.synchronize()
        seconds = (time.perf_counter() - start) / max(n, 1)
    peak = torch.cuda.max_memory_allocated() / GB if cuda else _peak_rss_gb()
    return RuntimeRow(title, "cuda" if cuda else "cpu", n, seconds, peak)


def runtime_rows(runs: Mapping[str, Run], data: str, *, predictions: int = 100) -> list[RuntimeRow]:
    """Every run timed on the CPU, and on the GPU when torch sees one."""
    rows = []
    for title, run in runs.items():
        rows.append(measure_inference(run, title, data, predictions=predictions))
        if torch.cuda.is_available():
            rows.append(measure_inference(run, title, data, device="cuda", predictions=predictions))
    return rows


def runtime_markdown(rows: Sequence[RuntimeRow], ekf_seconds: Mapping[str, float]) -> str:
    """Table IV's layout (ours, then the paper's), and the EKF's time a sequence."""
    models = list(dict.fromkeys(r.model for r in rows))
    cell = {(r.model, r.device): r for r in rows}

    def fmt(row: RuntimeRow | None, what: str) -> str:
        if row is None:
            return "-"
        return f"{row.seconds:.4f}" if what == "s" else f"{row.peak_gb:.2f}"

    out = [
        "## Runtime: one prediction (batch 1)",
        "",
        "| Model | CPU s | GPU s | CPU GB | GPU GB |",
        "|---|---:|---:|---:|---:|",
    ]
    for m in models:
        cpu, gpu = cell.get((m, "cpu")), cell.get((m, "cuda"))
        out.append(f"| {m} | {fmt(cpu, 's')} | {fmt(gpu, 's')} | {fmt(cpu, 'gb')} | {fmt(gpu, 'gb')} |")
    timed = next(iter(rows)).predictions if rows else 0
    out += [
        "",
        f"Mean of {timed} single-window predictions after as many to warm up, eager PyTorch "
        f"({torch.get_num_threads()} CPU threads). CPU GB: the peak resident memory of the whole process that made "
        "the report (so it includes everything else loaded); GPU GB: the peak torch allocated. - : no GPU here.",
        "",
        "## EKF: time a sequence",
        "",
        "| EKF | s a sequence |",
        "|---|---:|",
        *[f"| {method} | {f'{s:.3f}' if math.isfinite(s) else '-'} |" for method, s in ekf_seconds.items()],
        "",
        "## Published (paper): Table IV, on the authors' machine",
        "",
        "| Model | CPU s | GPU s | CPU GB | GPU GB |",
        "|---|---:|---:|---:|---:|",
        *[
            f"| {m} | {v['cpu_s']:.4f} | {v['gpu_s']:.4f} | {v['cpu_gb']:.2f} | {v['gpu_gb']:.2f} |"
            for m, v in PUBLISHED_RUNTIME.items()
        ],
        "",
    ]
    return "\n".join(out)
