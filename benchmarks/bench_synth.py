"""Time ``marslgpr-data synth`` on real-sized sequences; report bag sizes and write throughput.

Cases: a 10-minute sequence without cameras, and a 2-minute sequence with
cameras (about 2.2 GB a minute, like the real bags), each per bag format. For scale, the same
number of bytes is also written with a plain ``write()`` loop to the same disk: the floor that
any bag writer sits on.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

CASES = {"10min-no-cameras": (600, False), "2min-cameras": (120, True)}
FORMATS = ("ros1", "ros2-mcap", "ros2-sqlite")


def _command() -> list[str]:
    return [str(Path(sys.executable).with_name("marslgpr-data")), "synth"]


def _bag_bytes(out: Path) -> int:
    return sum(
        p.stat().st_size for p in out.rglob("*") if p.is_file() and not p.name.endswith((".npz", ".txt", ".json"))
    )


def plain_write_seconds(path: Path, size: int, block: int = 1 << 22) -> float:
    """Write ``size`` bytes in 4 MiB blocks and fsync: the disk's own speed."""
    data = os.urandom(block)
    start = time.perf_counter()
    with path.open("wb") as f:
        remaining = size
        while remaining > 0:
            f.write(data[: min(block, remaining)])
            remaining -= block
        f.flush()
        os.fsync(f.fileno())
    elapsed = time.perf_counter() - start
    path.unlink()
    return elapsed


def run_case(out_root: Path, case: str, fmt: str) -> dict:
    duration, cameras = CASES[case]
    out = out_root / f"{case}-{fmt}"
    shutil.rmtree(out, ignore_errors=True)
    argv = [*_command(), str(out), "--sequences", "1", "--duration", str(duration), "--format", fmt]
    argv.append("--cameras" if cameras else "--no-cameras")
    start = time.perf_counter()
    subprocess.run(argv, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    os.sync()
    wall = time.perf_counter() - start
    size = _bag_bytes(out)
    plain = plain_write_seconds(out_root / "plain.bin", size)
    shutil.rmtree(out)
    return {"case": case, "format": fmt, "wall_s": wall, "bag_bytes": size, "plain_write_s": plain}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--out", type=Path, default=Path("/tmp/bench-synth"), help="scratch directory (needs ~5 GB)")
    parser.add_argument("--cases", nargs="+", default=list(CASES), choices=list(CASES))
    parser.add_argument("--formats", nargs="+", default=list(FORMATS), choices=list(FORMATS))
    args = parser.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    rows = [run_case(args.out, case, fmt) for case in args.cases for fmt in args.formats]
    print(f"{'case':<18} {'format':<12} {'wall s':>8} {'bag MB':>9} {'MB/s':>7} {'plain write s':>14} {'ratio':>6}")
    for r in rows:
        mb = r["bag_bytes"] / 1e6
        print(
            f"{r['case']:<18} {r['format']:<12} {r['wall_s']:8.1f} {mb:9.1f} {mb / r['wall_s']:7.1f} "
            f"{r['plain_write_s']:14.2f} {r['wall_s'] / r['plain_write_s']:6.1f}"
        )
    results = Path(__file__).with_name("results")
    results.mkdir(exist_ok=True)
    (results / "bench_synth.json").write_text(json.dumps({"cpus": os.cpu_count(), "rows": rows}, indent=2))


if __name__ == "__main__":
    main()
