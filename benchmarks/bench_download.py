"""Download 2 GB from a local HTTP server; report throughput against ``curl`` in the same run.

The files (4 x 512 MB of random bytes, with a manifest made by ``marslgpr-data manifest
build``) are served by Python's ``http.server`` on 127.0.0.1. ``curl`` fetches the same files
one after another into files on the same disk; ``marslgpr-data download`` then
fetches them with ``--jobs 1`` and ``--jobs 4``, verifying size and sha256 of each (the hashing
is part of the measured time).
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import socket
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

MB = 1 << 20


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _make_files(site: Path, count: int, size_mb: int) -> None:
    block = os.urandom(MB)
    for i in range(count):
        path = site / f"seq{i}" / f"seq{i}.bag"
        path.parent.mkdir(parents=True, exist_ok=True)
        with path.open("wb") as f:
            for k in range(size_mb):
                f.write(block[k % 7 :] + block[: k % 7])


def _timed(argv: list[str]) -> float:
    start = time.perf_counter()
    subprocess.run(argv, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    return time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--scratch", type=Path, default=Path("/tmp/bench-download"))
    parser.add_argument("--files", type=int, default=4)
    parser.add_argument("--size-mb", type=int, default=512)
    parser.add_argument("--rounds", type=int, default=3, help="runs of each client; the best is reported")
    args = parser.parse_args()
    shutil.rmtree(args.scratch, ignore_errors=True)
    site = args.scratch / "site"
    _make_files(site, args.files, args.size_mb)
    port = _free_port()
    url = f"http://127.0.0.1:{port}"
    cli = str(Path(sys.executable).with_name("marslgpr-data"))
    subprocess.run([cli, "manifest", "build", str(site), "--base-url", url], check=True, stdout=subprocess.DEVNULL)
    total = sum(p.stat().st_size for p in site.rglob("*.bag"))
    server = subprocess.Popen(
        [sys.executable, "-m", "http.server", str(port), "--bind", "127.0.0.1", "--directory", str(site)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        time.sleep(1.0)
        urls = [f"{url}/seq{i}/seq{i}.bag" for i in range(args.files)]
        clients: dict[str, Callable[[Path], list[str]]] = {
            "curl (sequential)": lambda d: [
                "curl",
                "-sSf",
                *[a for i, u in enumerate(urls) for a in ("-o", str(d / f"{i}.bag"), u)],
            ],
            "marslgpr-data --jobs 1": lambda d: [cli, "download", "--mirror", url, "--dest", str(d), "--jobs", "1"],
            "marslgpr-data --jobs 4": lambda d: [cli, "download", "--mirror", url, "--dest", str(d), "--jobs", "4"],
        }
        times: dict[str, list[float]] = {name: [] for name in clients}
        for _ in range(args.rounds):  # interleaved, so page cache and disk write-back hit all alike
            for name, argv in clients.items():
                dest = args.scratch / "dest"
                dest.mkdir()
                times[name].append(_timed(argv(dest)))
                shutil.rmtree(dest)
                os.sync()
        rows = [(name, min(ts)) for name, ts in times.items()]
    finally:
        server.terminate()
        server.wait()
    print(f"{total / 1e9:.2f} GB in {args.files} files from {url} (python -m http.server), {os.cpu_count()} CPUs")
    print(f"best of {args.rounds} interleaved runs each")
    print(f"{'client':<26} {'seconds':>8} {'MB/s':>8} {'vs curl':>8}   every run (s)")
    for name, seconds in rows:
        every = " ".join(f"{t:.2f}" for t in times[name])
        print(f"{name:<26} {seconds:8.2f} {total / 1e6 / seconds:8.0f} {rows[0][1] / seconds:8.2f}   {every}")
    results = Path(__file__).with_name("results")
    results.mkdir(exist_ok=True)
    (results / "bench_download.json").write_text(json.dumps({"bytes": total, "rows": rows, "runs": times}, indent=2))
    shutil.rmtree(args.scratch, ignore_errors=True)


if __name__ == "__main__":
    main()
