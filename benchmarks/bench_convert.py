"""Time ``marslgpr-data convert`` on a real-sized synthetic sequence with cameras.

For each bag format of one sequence (by default a fresh 2-minute synthetic sequence with cameras,
about 4.4 GB per format, mostly images) this prints, measured in the same run:
- the conversion's wall time and peak memory (a child process; its max RSS);
- the time to read the same files sequentially (``cat`` to /dev/null): the disk floor;
- the plain library path: rosbags' ``AnyReader`` iterating only the needed connections and
  deserializing every message, with nothing else done (its wall time and peak memory);
- the same conversion with ``--no-checksums`` (no sha256 of the sources, so a SQLite bag's
  images are never read);
- a second ``convert`` of the same data (skipped as up to date), as a whole command.
Whether the page cache held the files is reported, not controlled: run it twice to see both.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import textwrap
import time
from pathlib import Path

FORMATS = ("ros1", "ros2-mcap", "ros2-sqlite")

PLAIN = textwrap.dedent(
    """
    import json, resource, sys, time
    from pathlib import Path
    from rosbags.highlevel import AnyReader
    topics = {"/gpr/traces", "/zed2i/zed_node/imu/data", "/joint_states", "/husky_velocity_controller/odom"}
    start = time.perf_counter()
    n = 0
    with AnyReader([Path(sys.argv[1])]) as reader:
        connections = [c for c in reader.connections if c.topic in topics]
        for connection, _, raw in reader.messages(connections=connections):
            reader.deserialize(raw, connection.msgtype)
            n += 1
    print(json.dumps({"seconds": time.perf_counter() - start, "messages": n,
                      "peak_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}))
    """
)

CONVERT = textwrap.dedent(
    """
    import json, resource, sys, time
    from marslgpr_data.cli import main
    start = time.perf_counter()
    code = main(sys.argv[1:])
    print(json.dumps({"seconds": time.perf_counter() - start, "code": code,
                      "peak_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}))
    """
)


def _json_tail(argv: list[str]) -> dict:
    out = subprocess.run(argv, check=True, capture_output=True, text=True).stdout
    return json.loads(out.strip().splitlines()[-1])


def _files(bag: Path) -> list[Path]:
    return [bag] if bag.is_file() else sorted(p for p in bag.rglob("*") if p.is_file())


def _cat_seconds(files: list[Path]) -> float:
    start = time.perf_counter()
    subprocess.run(["cat", *map(str, files)], check=True, stdout=subprocess.DEVNULL)
    return time.perf_counter() - start


def bench(seq_dir: Path, fmt: str, scratch: Path) -> dict:
    name = seq_dir.name
    bag = seq_dir / fmt / (f"{name}.bag" if fmt == "ros1" else name)
    files = _files(bag)
    size = sum(f.stat().st_size for f in files)
    dest = scratch / f"h5-{fmt}"
    shutil.rmtree(dest, ignore_errors=True)
    cat = _cat_seconds(files)
    plain = _json_tail([sys.executable, "-c", PLAIN, str(bag)])
    argv = [sys.executable, "-c", CONVERT, "convert", str(seq_dir), str(dest), "--format", fmt]
    first = _json_tail(argv)
    again = _json_tail(argv)
    fast = _json_tail([*argv[:4], str(seq_dir), str(dest) + "-fast", "--format", fmt, "--no-checksums"])
    shutil.rmtree(str(dest) + "-fast", ignore_errors=True)
    return {"format": fmt, "bytes": size, "cat_s": cat, "plain": plain, "convert": first, "rerun": again, "fast": fast}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--sequence", type=Path, help="an existing synthetic sequence directory (all formats)")
    parser.add_argument("--scratch", type=Path, default=Path("/tmp/bench-convert"))
    parser.add_argument("--duration", type=float, default=120.0)
    parser.add_argument("--formats", nargs="+", default=list(FORMATS), choices=list(FORMATS))
    args = parser.parse_args()
    args.scratch.mkdir(parents=True, exist_ok=True)
    seq_dir = args.sequence
    if seq_dir is None:
        raw = args.scratch / "raw"
        shutil.rmtree(raw, ignore_errors=True)
        synth = [str(Path(sys.executable).with_name("marslgpr-data")), "synth", str(raw), "-n", "1"]
        synth += ["--duration", str(args.duration), "--format", "all", "--cameras", "--sites", "sand"]
        subprocess.run(synth, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        (seq_dir,) = [p for p in raw.iterdir() if p.is_dir()]
    rows = [bench(seq_dir, fmt, args.scratch) for fmt in args.formats]
    print(f"sequence {seq_dir.name}, {os.cpu_count()} CPUs")
    header = f"{'format':<12} {'GB':>5} {'cat s':>7} {'AnyReader s':>12} {'MB':>6} {'convert s':>10} {'MB':>6}"
    header += f" {'ratio':>6} {'no-sha s':>9} {'ratio':>6} {'rerun s':>8}"
    print(header)
    for r in rows:
        c, p = r["convert"], r["plain"]
        print(
            f"{r['format']:<12} {r['bytes'] / 1e9:5.2f} {r['cat_s']:7.2f} {p['seconds']:12.2f} {p['peak_mb']:6.0f} "
            f"{c['seconds']:10.2f} {c['peak_mb']:6.0f} {c['seconds'] / p['seconds']:6.2f} "
            f"{r['fast']['seconds']:9.2f} {r['fast']['seconds'] / p['seconds']:6.2f} {r['rerun']['seconds']:8.3f}"
        )
    results = Path(__file__).with_name("results")
    results.mkdir(exist_ok=True)
    (results / "bench_convert.json").write_text(json.dumps({"sequence": str(seq_dir), "rows": rows}, indent=2))


if __name__ == "__main__":
    main()
