"""How long the EKF takes on a 10-minute sequence: the paper's filter ran at about 15 Hz on the
rover; the issue asks for well under a second a sequence here.

For each converted sequence given (or, without ``--data``, one 10-minute sand sequence it
synthesizes and converts in a temporary directory), this times ``run_ekf`` with the wheels and
the IMU alone, and with the GPR displacement of the oracle (the true window displacements of
``aligned/displacement`` over windows of 10 traces, as the metric's overlap-add spreads them),
at the default rates (wheels and IMU averaged into 10 Hz bins) and at every sample
(``rate_hz = inf`` in a config file, ``None`` in ``EKFConfig``). Each time is the best of
``--repeats`` runs, file reading included. It also
prints the final position error against the reference, so that the two rates can be compared,
and writes every figure to ``benchmarks/results/bench_ekf.json``.

    python benchmarks/bench_ekf.py [--data H5_DIR] [--repeats 3]
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from marslgpr_data.baselines.ekf import EKFConfig, run_ekf
from marslgpr_data.baselines.predictions import WindowPredictions
from marslgpr_data.h5 import open_sequence

WINDOW = 10


def oracle_windows(path: Path) -> WindowPredictions:
    """The true displacement over every window of ``WINDOW`` traces of the file, without torch."""
    with open_sequence(path) as f:
        steps, sequence = f.read("aligned/displacement"), f.sequence
    span = WINDOW - 1
    starts = np.arange(steps.size - span)
    sums = np.array([steps[s + 1 : s + 1 + span].sum() for s in starts])  # NaN where a step is unknown
    return WindowPredictions(sequence, starts, sums, span)


def final_error(path: Path, position: np.ndarray) -> float:
    with open_sequence(path) as f:
        reference, valid = f.read("aligned/position")[:, :2], f.read("aligned/valid")
    last = np.flatnonzero(valid & np.all(np.isfinite(position), axis=1))[-1]
    return float(np.linalg.norm(position[last] - reference[last]))


def best_time(repeats: int, run: Callable[[], object]) -> tuple[float, object]:
    times, result = [], None
    for _ in range(repeats):
        start = time.perf_counter()
        result = run()
        times.append(time.perf_counter() - start)
    return min(times), result


def synthesize_one(root: Path) -> Path:
    from marslgpr_data.convert import convert
    from marslgpr_data.synth import SynthConfig, synthesize

    synthesize(root / "raw", sequences=1, sites=["sand"], config=SynthConfig(duration_s=600.0), seed=7)
    convert(root / "raw", root / "h5")
    return root / "h5"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--data", type=Path, help="directory of converted sequences (default: synthesize one)")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--out", type=Path, default=Path(__file__).with_name("results") / "bench_ekf.json")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        data = args.data or synthesize_one(Path(tmp))
        every = EKFConfig(wheels_rate_hz=None, imu_rate_hz=None)
        rows = []
        print("| sequence | minutes | streams | rates | s | final error m |")
        print("|---|---:|---|---|---:|---:|")
        for path in sorted(data.glob("*.h5")):
            with open_sequence(path) as f:
                stamps = f.read("gpr/stamps")
            minutes = (stamps[-1] - stamps[0]) / 60
            gpr = oracle_windows(path)
            for streams, predictions in (("wheels, IMU", None), ("wheels, IMU, oracle GPR", gpr)):
                for rates, config in (("10 Hz bins (default)", EKFConfig.default()), ("every sample", every)):
                    seconds, trajectory = best_time(
                        args.repeats, lambda f=path, c=config, p=predictions: run_ekf(f, predictions=p, config=c)
                    )
                    error = final_error(path, trajectory.position)
                    print(f"| {path.stem} | {minutes:.1f} | {streams} | {rates} | {seconds:.3f} | {error:.3f} |")
                    rows.append(
                        {"sequence": path.stem, "minutes": minutes, "streams": streams, "rates": rates}
                        | {"seconds": seconds, "final_error_m": error}
                    )
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps({"benchmark": "bench_ekf", "repeats": args.repeats, "rows": rows}, indent=2))


if __name__ == "__main__":
    main()
