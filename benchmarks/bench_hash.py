"""sha256 against BLAKE3 on one large file from a warm page cache, in GB/s.

Measured, each the best (and median) of ``--repeat`` runs, after one untimed read of the file:
- sha256 (hashlib), one thread, reading 4 MiB and 8 MiB blocks with ``readinto`` into one buffer;
- sha256 of N files in parallel, one thread each, N = all CPUs: the file is cut into N equal
  ranges, each read (``os.preadv``, 8 MiB blocks) and hashed by its own thread, as N files of
  1/N the size would be (hashlib lets go of the GIL while it hashes a large block);
- BLAKE3 (the ``blake3`` package): one thread, 8 MiB blocks; ``blake3(max_threads=blake3.AUTO)``
  with 8 MiB blocks, and with ``update_mmap`` of the whole file; N ranges in parallel threads.
GB/s is file bytes / wall seconds, reading from the page cache included; "MB disk" is the
``read_bytes`` of ``/proc/self/io`` during the run (0 when the cache really was warm). For scale,
the same hashes of a 512 MiB buffer already in memory (no reading).

``blake3`` is not a dependency of the project: it is imported from the environment or from
``--blake3-path`` (default /tmp/bench-hash-blake3; ``--install-blake3`` fills it with
``pip install --target``), and skipped with a line saying so when it cannot be imported.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import statistics
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path

MiB = 1 << 20


def read_bytes() -> int:
    with open("/proc/self/io") as f:
        return next(int(line.split()[1]) for line in f if line.startswith("read_bytes"))


def hash_file(path: Path, new: Callable, block: int) -> str:
    h, buf = new(), bytearray(block)
    view = memoryview(buf)
    with path.open("rb", buffering=0) as f:
        while n := f.readinto(buf):
            h.update(view[:n])
    return h.hexdigest()


def hash_ranges(path: Path, new: Callable, parts: int, block: int = 8 * MiB) -> str:
    """N ranges of the file hashed in N threads, as N separate files would be."""
    size = path.stat().st_size
    step = -(-size // parts)
    digests: list[str] = [""] * parts
    fd = os.open(path, os.O_RDONLY)

    def work(i: int) -> None:
        h, buf = new(), bytearray(block)
        view = memoryview(buf)
        offset, end = i * step, min(size, (i + 1) * step)
        while offset < end:
            n = os.preadv(fd, [view[: min(block, end - offset)]], offset)
            h.update(view[:n])
            offset += n
        digests[i] = h.hexdigest()

    threads = [threading.Thread(target=work, args=(i,)) for i in range(parts)]
    try:
        for t in threads:
            t.start()
        for t in threads:
            t.join()
    finally:
        os.close(fd)
    return ",".join(d[:8] for d in digests)


def timed(fn: Callable[[], str], size: int, repeat: int) -> dict:
    runs, disk, digest = [], 0, ""
    for _ in range(repeat):
        before, start = read_bytes(), time.perf_counter()
        digest = fn()
        runs.append(time.perf_counter() - start)
        disk += read_bytes() - before
    return {"gbps": size / min(runs) / 1e9, "median_gbps": size / statistics.median(runs) / 1e9, "seconds": runs,
            "disk_mb": disk / 1e6, "digest": digest}  # fmt: skip


def load_blake3(path: Path, install: bool):  # type: ignore[no-untyped-def]
    try:
        import blake3

        return blake3
    except ImportError:
        pass
    if install and not path.exists():
        subprocess.run([sys.executable, "-m", "pip", "install", "-q", "--target", str(path), "blake3"], check=True)
    sys.path.insert(0, str(path))
    try:
        import blake3

        return blake3
    except ImportError:
        return None


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--file", type=Path, help="the file to hash (default: write --gib GiB of random bytes)")
    parser.add_argument("--gib", type=float, default=3.0)
    parser.add_argument("--scratch", type=Path, default=Path("/tmp/bench-hash"))
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--blake3-path", type=Path, default=Path("/tmp/bench-hash-blake3"))
    parser.add_argument("--install-blake3", action="store_true", help="pip install --target --blake3-path")
    args = parser.parse_args()
    path = args.file
    if path is None:
        path = args.scratch / "data.bin"
        size = int(args.gib * (1 << 30))
        if not path.exists() or path.stat().st_size != size:
            args.scratch.mkdir(parents=True, exist_ok=True)
            with path.open("wb") as f:
                for _ in range(size // (64 * MiB)):
                    f.write(os.urandom(64 * MiB))
                f.write(os.urandom(size % (64 * MiB)))
    size, cpus = path.stat().st_size, os.cpu_count() or 1
    hash_file(path, hashlib.sha256, 8 * MiB)  # warm the page cache
    flags = Path("/proc/cpuinfo").read_text().split("\nflags", 2)[1].split()
    simd = [f for f in ("sha_ni", "avx2", "avx512f") if f in flags]
    print(f"{path}: {size / 1e9:.2f} GB, warm cache; {cpus} CPUs ({', '.join(simd) or 'no sha_ni/avx2/avx512'})")
    print("load average at the start: " + " ".join(f"{x:.2f}" for x in os.getloadavg()))
    cases: dict[str, tuple[int, Callable[[], str]]] = {
        "sha256, 4 MiB blocks": (1, lambda: hash_file(path, hashlib.sha256, 4 * MiB)),
        "sha256, 8 MiB blocks": (1, lambda: hash_file(path, hashlib.sha256, 8 * MiB)),
        f"sha256, {cpus} files in parallel": (cpus, lambda: hash_ranges(path, hashlib.sha256, cpus)),
    }
    blake3 = load_blake3(args.blake3_path, args.install_blake3)
    if blake3 is None:
        print(f"BLAKE3 SKIPPED: cannot import blake3 (not installed, nor in {args.blake3_path}; see --install-blake3)")
    else:
        auto = blake3.blake3.AUTO

        def new_auto():  # type: ignore[no-untyped-def]
            return blake3.blake3(max_threads=auto)

        def mmap_auto() -> str:
            return new_auto().update_mmap(path).hexdigest()

        cases |= {
            "blake3, 1 thread, 8 MiB blocks": (1, lambda: hash_file(path, blake3.blake3, 8 * MiB)),
            "blake3 AUTO, 8 MiB blocks": (cpus, lambda: hash_file(path, new_auto, 8 * MiB)),
            "blake3 AUTO, update_mmap": (cpus, mmap_auto),
            f"blake3, {cpus} files in parallel": (cpus, lambda: hash_ranges(path, blake3.blake3, cpus)),
        }
    results = {}
    print(f"{'method':<34}{'threads':>8}{'GB/s best':>10}{'median':>8}{'MB disk':>8}")
    for name, (threads, fn) in cases.items():
        r = results[name] = {"threads": threads, **timed(fn, size, args.repeat)}
        print(f"{name:<34}{threads:>8}{r['gbps']:10.2f}{r['median_gbps']:8.2f}{r['disk_mb']:8.0f}")
    memory = os.urandom(512 * MiB)
    mem_cases: dict[str, Callable[[], object]] = {"sha256 (1 thread)": lambda: hashlib.sha256(memory).digest()}
    if blake3 is not None:
        mem_cases["blake3 (1 thread)"] = lambda: blake3.blake3(memory).digest()
        mem_cases["blake3 AUTO"] = lambda: blake3.blake3(memory, max_threads=blake3.blake3.AUTO).digest()
    in_memory = {}
    for name, fn in mem_cases.items():
        runs = []
        for _ in range(args.repeat):
            start = time.perf_counter()
            fn()
            runs.append(time.perf_counter() - start)
        in_memory[name] = len(memory) / min(runs) / 1e9
    print("in memory (512 MiB buffer, no reading): " + ", ".join(f"{k} {v:.2f} GB/s" for k, v in in_memory.items()))
    sha = [r["digest"] for n, r in results.items() if n.startswith("sha256, ") and "blocks" in n]
    b3 = [r["digest"] for n, r in results.items() if n.startswith("blake3") and "parallel" not in n]
    print(f"digests agree: sha256 {len(set(sha)) == 1}" + (f", blake3 {len(set(b3)) == 1}" if b3 else ""))
    if blake3 is not None:
        for label, keep in (("one thread", lambda r: r["threads"] == 1), ("any threads", lambda r: True)):
            best = {f: max((r for n, r in results.items() if n.startswith(f) and keep(r)), key=lambda r: r["gbps"])
                    for f in ("sha256", "blake3")}  # fmt: skip
            s, b = best["sha256"]["gbps"], best["blake3"]["gbps"]
            winner = "BLAKE3" if b > s else "sha256"
            print(f"faster on this machine, {label}: {winner} (blake3 {b:.2f} vs sha256 {s:.2f} GB/s: {b / s:.2f}x)")
    print("load average at the end: " + " ".join(f"{x:.2f}" for x in os.getloadavg()))
    out = Path(__file__).with_name("results")
    out.mkdir(exist_ok=True)
    record = {"file": str(path), "bytes": size, "cpus": cpus, "simd": simd, "blake3": blake3 is not None}
    record |= {"results": results, "in_memory_gbps": in_memory}
    (out / "bench_hash.json").write_text(json.dumps(record, indent=2))


if __name__ == "__main__":
    main()
