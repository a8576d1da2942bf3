"""Inference time a sample and peak memory of the learned baselines: the paper's runtime table
(Table "Performance metrics", 3.4 ms a sample and 1.90 GB on CPU for GPRFormer) on this machine.

For GPRFormer (the default config: the paper's model) and Wick.* (its default config), at batch
1 (a rover deciding on the newest window) and batch 128 (the paper's batch, evaluation
throughput), this measures in one run, side by side:
- eager PyTorch, the model in eval mode under ``torch.inference_mode`` (which takes the
  transformer layers' fused fast path);
- ONNX Runtime on the model exported by ``marslgpr_data.baselines.export.export_onnx``, with the
  session options of ``onnx_session`` (graph optimizations "all", operators run sequentially);
each at 1 and 2 intra-op threads on the CPU (threading environment variables such as
``OMP_WAIT_POLICY`` pass to every process and are printed), and on CUDA when torch sees a GPU
(eager, and ONNX Runtime where its CUDA provider is installed).

Every configuration runs in a process of its own, started for it, so that its peak memory
(the process's peak RSS, ``getrusage(RUSAGE_SELF).ru_maxrss``, everything included: the
interpreter, the libraries, the weights, the activations) is its own and no configuration's
memory hides another's. An ONNX Runtime process imports neither torch nor this package, as a
deployment needs only onnxruntime and numpy; the main process imports neither torch nor
onnxruntime (the export runs in a child as well), since on Linux a child's ``ru_maxrss``
starts at its parent's size, which ``execve`` carries over. Time a sample: the median over ``--repeats``
calls, after warm-up calls, of one call's wall time divided by the batch. The configurations
run in ``--rounds`` rounds, each round all of them in turn; the table shows each one's fastest
round (the least disturbed by whatever else the machine runs), the JSON keeps every round.

The issue's targets: ONNX Runtime at least 1.6 times as fast as eager at batch 1 in the same
run, and its peak memory under 0.4 GB.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

MODELS = ("gprformer", "wick")
BATCHES = (1, 128)
THREADS = (1, 2)
SPEEDUP_TARGET = 1.6
PEAK_TARGET_GB = 0.4
THREADING_ENV = ("OMP_NUM_THREADS", "OMP_WAIT_POLICY", "MKL_NUM_THREADS")
"""Environment variables that change how the eager threads wait; the children inherit them, the
header prints them. On a machine whose cores other work keeps busy, OpenMP's default spin-wait
can make eager PyTorch at 2 threads many times slower than at 1 (``OMP_WAIT_POLICY=PASSIVE``
avoids it); ONNX Runtime has a thread pool of its own."""


def _peak_rss_gb() -> float:
    """This process's peak resident memory in GB (10^9 bytes); ``ru_maxrss`` is KiB on Linux."""
    import resource

    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return peak / 1e9 if sys.platform == "darwin" else peak * 1024 / 1e9


def _time_calls(call: Any, warmup: int, repeats: int) -> list[float]:
    """Wall seconds of ``repeats`` calls of ``call`` after ``warmup`` untimed ones."""
    for _ in range(warmup):
        call()
    seconds = []
    for _ in range(repeats):
        start = time.perf_counter()
        call()
        seconds.append(time.perf_counter() - start)
    return seconds


def _build(model: str) -> Any:
    """The default-config model, eval mode, its weights from the config's seed."""
    if model == "gprformer":
        from marslgpr_data.baselines.gprformer import GPRFormer

        return GPRFormer().eval()
    from marslgpr_data.baselines.wick import Wick

    return Wick().eval()


def worker(spec: dict[str, Any]) -> dict[str, Any]:
    """Run one configuration in this (fresh) process; return its timings and peak memory."""
    import numpy as np

    batch, window, samples = spec["batch"], spec["window"], spec["samples"]
    x = np.random.default_rng(0).standard_normal((batch, window, samples), dtype=np.float32)
    result: dict[str, Any] = {}
    if spec["engine"] == "onnxruntime":
        import onnxruntime as ort

        options = ort.SessionOptions()  # as marslgpr_data.baselines.export.onnx_session opens it
        if spec["threads"] is not None:
            options.intra_op_num_threads = spec["threads"]
        options.inter_op_num_threads = 1
        options.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
        options.graph_optimization_level = getattr(
            ort.GraphOptimizationLevel, spec.get("optimization", "ORT_ENABLE_ALL")
        )
        providers = ["CUDAExecutionProvider"] if spec["device"] == "cuda" else ["CPUExecutionProvider"]
        session = ort.InferenceSession(spec["onnx"], options, providers=providers)
        feed = {"bscan": x}
        seconds = _time_calls(lambda: session.run(None, feed), spec["warmup"], spec["repeats"])
        result["versions"] = {"onnxruntime": ort.__version__}
    else:
        import torch

        if spec["threads"] is not None:
            torch.set_num_threads(spec["threads"])
            torch.set_num_interop_threads(1)
        model = _build(spec["model"]).to(spec["device"])
        bscan = torch.from_numpy(x).to(spec["device"])
        cuda = spec["device"] == "cuda"
        if cuda:
            torch.cuda.reset_peak_memory_stats()

        def call() -> None:
            with torch.inference_mode():
                model(bscan)
            if cuda:
                torch.cuda.synchronize()

        seconds = _time_calls(call, spec["warmup"], spec["repeats"])
        if cuda:
            result["gpu_peak_gb"] = torch.cuda.max_memory_allocated() / 1e9
        result["versions"] = {"torch": torch.__version__}
    result["median_s"] = float(np.median(seconds))
    result["per_sample_s"] = result["median_s"] / batch
    result["seconds"] = seconds
    result["peak_rss_gb"] = _peak_rss_gb()
    return result


def prepare(tmp: str, models: list[str]) -> dict[str, Any]:
    """In a process of its own: export each model to ``tmp``, check ONNX Runtime against PyTorch,
    and say what this machine has (versions, CUDA, ONNX Runtime's providers). Kept out of the
    main process so that it stays small: a child's peak RSS on Linux starts from its parent's
    size, which ``execve`` carries over into ``ru_maxrss``."""
    import onnxruntime
    import torch

    from marslgpr_data.baselines.export import OPSET, export_onnx, max_difference

    torch.set_num_threads(1)
    shapes, exports, notes = {}, {}, []
    for model in models:
        try:
            built = _build(model)
        except ImportError as exc:
            notes.append(f"{model} left out: it does not import here ({exc})")
            continue
        shapes[model] = (built.config.window, built.config.samples)
        start = time.perf_counter()
        path = export_onnx(built, Path(tmp) / f"{model}.onnx")
        exports[model] = {
            "export_s": time.perf_counter() - start,
            "bytes": path.stat().st_size,
            "max_difference": max_difference(built, path, torch.randn(8, *shapes[model]), threads=1),
        }
    return {
        "shapes": shapes,
        "exports": exports,
        "notes": notes,
        "cuda": torch.cuda.is_available(),
        "cuda_onnxruntime": "CUDAExecutionProvider" in onnxruntime.get_available_providers(),
        "versions": {"torch": torch.__version__, "onnxruntime": onnxruntime.__version__, "opset": OPSET},
    }


def _child(flag: str, payload: Any) -> Any:
    """Run this script with ``flag payload`` in a fresh interpreter; its last stdout line, as JSON."""
    out = subprocess.run(
        [sys.executable, __file__, flag, json.dumps(payload)], check=True, capture_output=True, text=True
    ).stdout
    return json.loads(out.strip().splitlines()[-1])


def _configurations(machine: dict[str, Any], args: argparse.Namespace) -> list[dict]:
    """Every (model, device, batch, threads, engine) to measure, the engines of one setting adjacent."""
    devices: list[tuple[str, int | None]] = [("cpu", t) for t in args.threads]
    if machine["cuda"]:
        devices.append(("cuda", None))
    specs = []
    for model, (window, samples) in machine["shapes"].items():
        for device, threads in devices:
            for batch in args.batches:
                both = device == "cpu" or machine["cuda_onnxruntime"]
                for engine in ["eager", "onnxruntime"] if both else ["eager"]:
                    repeats = args.repeats if batch == 1 else max(5, args.repeats // 10)
                    specs.append(
                        {
                            "model": model,
                            "device": device,
                            "threads": threads,
                            "batch": batch,
                            "engine": engine,
                            "window": window,
                            "samples": samples,
                            "warmup": max(3, repeats // 10),
                            "repeats": repeats,
                        }
                    )
    return specs


def _fmt_ms(seconds: float) -> str:
    return f"{seconds * 1000:.3f}"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--worker", help=argparse.SUPPRESS)
    parser.add_argument("--prepare", help=argparse.SUPPRESS)
    parser.add_argument("--repeats", type=int, default=200, help="timed calls at batch 1 (a tenth at batch 128)")
    parser.add_argument("--rounds", type=int, default=3, help="times each configuration runs, in turn")
    parser.add_argument("--batches", type=int, nargs="+", default=list(BATCHES))
    parser.add_argument("--threads", type=int, nargs="+", default=list(THREADS))
    parser.add_argument("--models", nargs="+", default=list(MODELS), choices=MODELS)
    parser.add_argument("--out", type=Path, default=Path(__file__).with_name("results") / "bench_inference.json")
    args = parser.parse_args()
    if args.worker:
        print(json.dumps(worker(json.loads(args.worker))))
        return
    if args.prepare:
        tmp, models = json.loads(args.prepare)
        print(json.dumps(prepare(tmp, models)))
        return

    threading_env = {k: os.environ[k] for k in THREADING_ENV if k in os.environ}
    load_before = os.getloadavg()
    with tempfile.TemporaryDirectory(prefix="bench-inference-") as tmp:
        machine = _child("--prepare", [tmp, args.models])
        specs = _configurations(machine, args)
        for spec in specs:
            spec["onnx"] = str(Path(tmp) / f"{spec['model']}.onnx")
        rounds: list[list[dict]] = [[] for _ in specs]
        for _ in range(args.rounds):
            for i, spec in enumerate(specs):
                rounds[i].append(_child("--worker", spec))
    load_after = os.getloadavg()
    exports, notes, versions = machine["exports"], machine["notes"], machine["versions"]

    rows = []
    for spec, runs in zip(specs, rounds, strict=True):
        best = min(runs, key=lambda r: r["per_sample_s"])
        rows.append(
            {
                **{k: spec[k] for k in ("model", "device", "threads", "batch", "engine", "repeats")},
                "per_sample_s": best["per_sample_s"],
                "per_sample_s_rounds": [r["per_sample_s"] for r in runs],
                "peak_rss_gb": max(r["peak_rss_gb"] for r in runs),
                "gpu_peak_gb": best.get("gpu_peak_gb"),
            }
        )
    eager = {(r["model"], r["device"], r["threads"], r["batch"]): r for r in rows if r["engine"] == "eager"}
    for r in rows:
        if r["engine"] == "onnxruntime":
            r["speedup"] = (
                eager[(r["model"], r["device"], r["threads"], r["batch"])]["per_sample_s"] / r["per_sample_s"]
            )

    print(
        f"{platform.processor() or platform.machine()}, {os.cpu_count()} CPUs, load average {load_before[0]:.2f} "
        f"before and {load_after[0]:.2f} after; torch {versions['torch']}, onnxruntime {versions['onnxruntime']}, "
        f"opset {versions['opset']}; fastest of {args.rounds} rounds, each the median of {args.repeats} calls "
        f"at batch 1 (a tenth at batch 128); threading environment: "
        f"{' '.join(f'{k}={v}' for k, v in threading_env.items()) or 'none of ' + ', '.join(THREADING_ENV) + ' set'}"
    )
    for model, e in exports.items():
        print(
            f"{model}: exported in {e['export_s']:.1f} s, {e['bytes'] / 1e6:.1f} MB, "
            f"max |ONNX Runtime - PyTorch| {e['max_difference']:.1e}"
        )
    for note in notes:
        print(note)
    print()
    print("| model | device | threads | batch | engine | ms a sample | speed-up | peak RSS (GB) |")
    print("|---|---|---:|---:|---|---:|---:|---:|")
    names = {"gprformer": "GPRFormer", "wick": "Wick.*"}
    for r in rows:
        threads = "-" if r["threads"] is None else str(r["threads"])
        speedup = f"{r['speedup']:.2f}x" if "speedup" in r else ""
        gpu = f" (GPU {r['gpu_peak_gb']:.3f})" if r["gpu_peak_gb"] is not None else ""
        print(
            f"| {names[r['model']]} | {r['device']} | {threads} | {r['batch']} | {r['engine']} | "
            f"{_fmt_ms(r['per_sample_s'])} | {speedup} | {r['peak_rss_gb']:.3f}{gpu} |"
        )
    print()
    for r in rows:
        if r["engine"] == "onnxruntime" and r["batch"] == 1:
            verdict = "met" if r["speedup"] >= SPEEDUP_TARGET and r["peak_rss_gb"] < PEAK_TARGET_GB else "NOT met"
            print(
                f"target ({SPEEDUP_TARGET}x at batch 1, peak under {PEAK_TARGET_GB} GB) {verdict}: "
                f"{names[r['model']]} {r['device']} {r['threads'] or '-'} threads: {r['speedup']:.2f}x, "
                f"{r['peak_rss_gb']:.3f} GB"
            )
    args.out.parent.mkdir(parents=True, exist_ok=True)
    record = {
        "machine": {
            "processor": platform.processor(),
            "cpus": os.cpu_count(),
            "load": [load_before, load_after],
            "environment": threading_env,
        },
        "versions": versions,
        "rounds": args.rounds,
        "repeats": args.repeats,
        "exports": exports,
        "notes": notes,
        "rows": rows,
    }
    args.out.write_text(json.dumps(record, indent=2))


if __name__ == "__main__":
    main()
