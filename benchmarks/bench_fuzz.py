"""Corrupt every bag format ``synth`` writes, hundreds of times, and classify each conversion.

For each format (ROS1, ROS2 MCAP, ROS2 SQLite) of one synthetic sequence, each variant damages
the storage file once (flip bits, zero a 16-64 KiB region, truncate, or append garbage; see
``tests/fuzzing.py``) and converts it in a forked child with a time limit. Each outcome is one
of: error (one clean line), identical output, warned (different, with a recorded warning of
what was lost), unprotected (different where the format has no checksum over the damaged
byte), and the defects: silent (different although a checksum covers it), unexpected (the
converter's catch-all), crash (a traceback), hang (past the time limit).

    .venv/bin/python benchmarks/bench_fuzz.py --variants 100
"""

from __future__ import annotations

import argparse
import collections
import json
import multiprocessing
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # the repository's tests/fuzzing.py

from marslgpr_data.bags import BagFormat
from marslgpr_data.convert import convert
from marslgpr_data.synth import SynthConfig, synthesize
from tests import fuzzing

COLUMNS = ("error", "identical", "warned", "unprotected", *fuzzing.DEFECTS)


def _child(args: tuple, out: multiprocessing.Queue) -> None:  # type: ignore[type-arg]
    out.put(fuzzing.classify(*args))


def run_variant(args: tuple, timeout_s: float) -> tuple[str, str]:
    context = multiprocessing.get_context("fork")  # the imports are paid once, in the parent
    out = context.Queue()
    child = context.Process(target=_child, args=(args, out))
    child.start()
    child.join(timeout_s)
    if child.is_alive():
        child.kill()
        child.join()
        return "hang", f"no answer in {timeout_s:.0f} s"
    if child.exitcode != 0 or out.empty():
        return "crash", f"the converter's process died (exit {child.exitcode})"
    return out.get()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--variants", type=int, default=100, help="damaged copies per format")
    parser.add_argument("--duration", type=float, default=20.0, help="seconds of the synthetic sequence")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--timeout", type=float, default=120.0, help="seconds before a conversion is a hang")
    parser.add_argument("--work", type=Path, help="scratch directory (default: a temporary one)")
    args = parser.parse_args()
    work = args.work or Path(tempfile.mkdtemp(prefix="bench-fuzz-"))
    raw = work / "raw"
    shutil.rmtree(raw, ignore_errors=True)
    synthesize(raw, sequences=1, formats=list(BagFormat), config=SynthConfig(duration_s=args.duration), seed=args.seed)
    (seq,) = [p for p in raw.iterdir() if p.is_dir()]
    rng = np.random.default_rng(args.seed)
    table: dict[str, collections.Counter[str]] = {}
    defects: list[str] = []
    started = time.perf_counter()
    for fmt in BagFormat:
        home = work / fmt.value / seq.name
        shutil.rmtree(home.parent, ignore_errors=True)
        home.mkdir(parents=True)
        shutil.copytree(seq / fmt.value, home / fmt.value)
        shutil.copy(seq / f"{seq.name}_poses.txt", home)
        storage = fuzzing.storage_file(fmt.bag_path(home, seq.name))
        clean = storage.read_bytes()
        (result,) = convert(home, home.parent / "pristine", checksums=False)
        pristine = fuzzing.arrays_of(result.output)
        counts: collections.Counter[str] = collections.Counter()
        for i in range(args.variants):
            storage.write_bytes(clean)
            damage = fuzzing.random_damage(len(clean), rng)
            damage.apply(storage, rng)
            kind, message = run_variant((home, home.parent / "out", pristine, storage, damage), args.timeout)
            counts[kind] += 1
            if kind in fuzzing.DEFECTS:
                defects.append(f"{fmt.value} #{i} {damage}: {kind}: {message[:300]}")
        storage.write_bytes(clean)
        table[fmt.value] = counts
        print(f"{fmt.value}: {dict(counts)}", flush=True)
    seconds = time.perf_counter() - started
    print(f"\n{args.variants} damaged copies per format of a {args.duration:.0f} s sequence, {seconds:.0f} s in all\n")
    print("| format | " + " | ".join(COLUMNS) + " |")
    print("|---|" + "---|" * len(COLUMNS))
    for fmt, counts in table.items():
        print(f"| {fmt} | " + " | ".join(str(counts.get(c, 0)) for c in COLUMNS) + " |")
    for line in defects:
        print(line)
    results = Path(__file__).with_name("results")
    results.mkdir(exist_ok=True)
    record = {"variants": args.variants, "duration_s": args.duration, "seed": args.seed, "table": table}
    (results / "bench_fuzz.json").write_text(json.dumps(record, indent=1))


if __name__ == "__main__":
    main()
