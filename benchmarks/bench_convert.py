"""Time ``marslgpr-data convert`` against the floors it can be held to, page cache cold and warm.

Formats: ros1, ros1-lz4, ros2-mcap, ros2-mcap-zstd, ros2-sqlite and mcap (the ros2-mcap bag's
``.mcap`` file alone, hard-linked, or copied where a link fails, out of its bag directory into
``SCRATCH/mcap/<seq>/`` with the pose file beside it). By default a fresh 2-minute synthetic
sequence with cameras (about 4.4 GB a format, 99% images) is written twice, plain and with
``--compress`` (ros1 lz4 chunks, MCAP zstd chunks). For each format, cold and then warm:

(a) ``marslgpr-data convert SEQ DEST --format FMT --no-checksums`` (the default reader);
(b) ``cat`` of the bag's files to /dev/null: the sequential read;
(c) the plain library path: rosbags' ``AnyReader`` iterating only the needed connections and
    deserializing every message, nothing else done;
(d) the converter with ``--reader library`` (only when ``convert --help`` lists ``--reader``);
(e) the converter with ``--checksums`` (sha256 of every source byte);
(f) (a) again on the same output (skipped as up to date), as a whole command;
(g) compressed formats: read and decompress the whole file, a minimal parser of the ROS1 or MCAP
    records that reads every record and decompresses every chunk with lz4.frame (ROS1) or
    zstandard (MCAP), nothing deserialized, no CRC checked: the floor of a reader that needs
    every chunk. A reader that skips the chunks holding none of the wanted messages can beat it
    (in synth's lz4 ROS1 bags half the chunks hold one RGB image and nothing else).
(h) the converter's read stage alone (``RosSource.read``: the bag's messages of the wanted
    topics decoded into each role's rows), timed inside its process after the imports.

How: each command is the child of a small Python wrapper that reads its own ``/proc/self/io``
before and after (a reaped child's counts are added to its parent's): ``read_bytes`` (bytes
fetched from storage) and ``rchar`` (bytes returned by read calls); peak RSS and CPU time come
from ``getrusage(RUSAGE_CHILDREN)``. Wall times are whole commands, interpreter start and imports
included: a conversion's fixed cost (the line on a 10 s sequence without cameras shows it) is
counted once per sequence, in the ratios and in the 1 TB figures. Cold: before each cold
measurement ``os.sync()``, ``echo 1 > /proc/sys/vm/drop_caches`` where permitted, and
``posix_fadvise(DONTNEED)`` on every file of the source; after a drop_caches the same command is
first run on a 10 s sequence without cameras, so that the interpreter and libraries are cached
again and only the bag (and, for the rerun, the output) is cold. That the eviction worked is
checked by cat's cold read_bytes against the file size. "read %" is
read_bytes / file size cold, rchar / file size warm (read_bytes is ~0 from a warm cache).

Targets: uncompressed, the converter reads at most 1% of the file (the whole command (a)) and its
read stage (h) is at least 5x faster than (c), both timed inside the process; compressed, (h) is
within 1.2x of (g), timed the same way. Warm, (c) and (h) are also run 5 times in one process
each, and the best is the steady state: the first run of a process includes what it does once
(the typestore, the compiled deserializers, the bulk layouts), which a worker converting bag
after bag pays once; both are printed, and for the uncompressed formats both are judged. The
cost of converting the 1 TB release (1e12 bytes, all of one format) is extrapolated from the
per-GB figures: warm, cold, and on a 150 MB/s disk (cold read_bytes / 150 MB/s + CPU seconds,
no overlap assumed), for (a) and (e). Last, peak RSS of (a) on sequences of
``--memory-durations`` minutes (ros1, with cameras when the disk has room; the output says
which); target under 300 MB.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

FORMATS = ("ros1", "ros1-lz4", "ros2-mcap", "ros2-mcap-zstd", "ros2-sqlite", "mcap")
COMPRESSED = {"ros1-lz4": "lz4", "ros2-mcap-zstd": "zstd"}
CLI_FORMAT = {"ros1-lz4": "ros1", "ros2-mcap-zstd": "ros2-mcap"}
FRESH = ("convert", "library", "checksums")  # written into an empty destination
CLI = str(Path(sys.executable).with_name("marslgpr-data"))

MEASURE = textwrap.dedent(
    """
    import json, resource, subprocess, sys, time
    def io():
        with open("/proc/self/io") as f:
            return {k: int(v) for k, v in (line.split(": ") for line in f.read().splitlines())}
    before = io()
    start = time.perf_counter()
    proc = subprocess.run(sys.argv[1:], stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    seconds = time.perf_counter() - start
    after = io()
    ru = resource.getrusage(resource.RUSAGE_CHILDREN)
    text = proc.stdout.decode(errors="replace")
    print(json.dumps({"seconds": seconds, "code": proc.returncode, "peak_mb": ru.ru_maxrss / 1024,
                      "cpu_s": ru.ru_utime + ru.ru_stime, "read_bytes": after["read_bytes"] - before["read_bytes"],
                      "rchar": after["rchar"] - before["rchar"], "tail": text[-1500:] if proc.returncode else "",
                      "last": (text.strip().splitlines() or [""])[-1][-300:]}))
    """
)

PLAIN = textwrap.dedent(
    """
    import json, sys, time
    from pathlib import Path
    from rosbags.highlevel import AnyReader
    topics = {"/gpr/traces", "/zed2i/zed_node/imu/data", "/joint_states", "/husky_velocity_controller/odom"}
    times = []
    for _ in range(int(sys.argv[2])):
        n = 0
        start = time.perf_counter()
        with AnyReader([Path(sys.argv[1])]) as reader:
            connections = [c for c in reader.connections if c.topic in topics]
            for connection, _, raw in reader.messages(connections=connections):
                reader.deserialize(raw, connection.msgtype)
                n += 1
        times.append(time.perf_counter() - start)
    print(json.dumps({"messages": n, "read_s": times[0], "best_s": min(times)}))
    """
)

READ = textwrap.dedent(
    """
    import json, sys, time
    from pathlib import Path
    from marslgpr_data.convert.ros import RosSource
    from marslgpr_data.topics import load_topics
    fmt, bag, poses = sys.argv[1], Path(sys.argv[2]), Path(sys.argv[3])
    topics = load_topics()
    times = []
    for _ in range(int(sys.argv[4])):
        start = time.perf_counter()
        raw = RosSource(fmt, (bag,), poses).read(topics, False, None)
        times.append(time.perf_counter() - start)
    n = raw.counts.get("gpr_messages", raw.gpr_stamps.size) + sum(
        len(r) for r in (raw.imu, raw.wheels, raw.odom) if r is not None)
    print(json.dumps({"messages": n, "read_s": times[0], "best_s": min(times), "reader": raw.reader}))
    """
)
"""The converter's read stage alone: the bag's messages of the wanted topics into each role's
rows (index or library path, bulk or one-by-one decoding), as ``convert`` does before cleaning."""

DECOMPRESS = textwrap.dedent(
    """
    import json, struct, sys, time
    kind, path = sys.argv[1], sys.argv[2]
    chunks = packed = unpacked = 0
    start = time.perf_counter()
    with open(path, "rb") as f:
        if kind == "lz4":  # ROS1: header_len, header fields (len, name=value), data_len, data
            import lz4.frame
            f.read(13)  # "#ROSBAG V2.0\\n"
            while head := f.read(4):
                header, pos, fields = f.read(struct.unpack("<I", head)[0]), 0, {}
                while pos < len(header):
                    (n,) = struct.unpack_from("<I", header, pos)
                    key, _, value = header[pos + 4 : pos + 4 + n].partition(b"=")
                    fields[key], pos = value, pos + 4 + n
                data = f.read(struct.unpack("<I", f.read(4))[0])
                if fields.get(b"op") == b"\\x05":
                    chunks, packed = chunks + 1, packed + len(data)
                    packed_lz4 = fields.get(b"compression") == b"lz4"
                    unpacked += len(lz4.frame.decompress(data)) if packed_lz4 else len(data)
        else:  # MCAP: opcode u8, length u64, body; a chunk's body ends in its records
            import zstandard
            dctx = zstandard.ZstdDecompressor()
            f.read(8)
            while head := f.read(9):
                op, length = struct.unpack("<BQ", head)
                body = f.read(length)
                if op == 0x02:  # footer
                    break
                if op == 0x06:
                    (size,), (clen,) = struct.unpack_from("<Q", body, 16), struct.unpack_from("<I", body, 28)
                    data = memoryview(body)[32 + clen + 8 :]
                    chunks, packed = chunks + 1, packed + len(data)
                    zstd = body[32 : 32 + clen] == b"zstd"
                    unpacked += len(dctx.decompress(data, max_output_size=size)) if zstd else len(data)
    print(json.dumps({"chunks": chunks, "packed": packed, "unpacked": unpacked, "read_s": time.perf_counter() - start}))
    """
)


def measure(argv: list[str]) -> dict:
    out = subprocess.run([sys.executable, "-c", MEASURE, *argv], check=True, capture_output=True, text=True).stdout
    result = json.loads(out.strip().splitlines()[-1])
    if result["code"]:
        print(f"  FAILED (exit {result['code']}): {' '.join(argv[:7])}\n{textwrap.indent(result['tail'], '    ')}")
    return result


def synth(out: Path, seconds: float, fmt: str = "all", cameras: bool = True, compress: bool = False) -> Path:
    shutil.rmtree(out, ignore_errors=True)
    argv = [CLI, "synth", str(out), "-n", "1", "--duration", str(seconds), "--format", fmt, "--sites", "sand", "-q"]
    argv += ["--cameras"] * cameras + ["--compress"] * compress
    done = subprocess.run(argv, capture_output=True, text=True)
    if done.returncode:
        sys.exit(f"{' '.join(argv)} failed:\n{done.stdout}{done.stderr}")
    (seq,) = [p for p in out.iterdir() if p.is_dir()]
    return seq


def bag_files(bag: Path) -> list[Path]:
    return [bag] if bag.is_file() else sorted(p for p in bag.rglob("*") if p.is_file())


def layout(fmt: str, seqs: dict[str, Path], alone_root: Path) -> tuple[Path, Path]:
    """(what to convert: the sequence directory, the bag: a file or a ROS2 bag directory)."""
    seq = seqs["compressed" if fmt in COMPRESSED else "plain"]
    name = seq.name
    if fmt.startswith("ros1"):
        return seq, seq / "ros1" / f"{name}.bag"
    if fmt == "ros2-sqlite":
        return seq, seq / "ros2-sqlite" / name
    if fmt != "mcap":
        return seq, seq / "ros2-mcap" / name
    alone = alone_root / name
    alone.mkdir(parents=True, exist_ok=True)
    for src in (seq / "ros2-mcap" / name / f"{name}.mcap", seq / f"{name}_poses.txt"):
        (dst := alone / src.name).unlink(missing_ok=True)
        try:
            os.link(src, dst)
        except OSError:
            shutil.copyfile(src, dst)
    return alone, alone / f"{name}.mcap"


def commands(fmt: str, src: Path, bag: Path, dest: Path, has_reader: bool, repeat: int = 1) -> dict[str, list[str]]:
    """The commands of one format; ``repeat``: how often the read stages (plain and read) run in
    their process (the first is the one timed as a command; the best is the steady state)."""
    files = [str(p) for p in bag_files(bag)]
    poses = str(next(src.glob("*_poses.txt")))

    def convert(name: str, *extra: str) -> list[str]:
        return [CLI, "convert", str(src), str(dest / name), "--format", CLI_FORMAT.get(fmt, fmt), *extra]

    cmds = {
        "cat": ["sh", "-c", 'exec cat "$@" > /dev/null', "cat", *files],
        "plain": [sys.executable, "-c", PLAIN, str(bag), str(repeat)],
        "read": [sys.executable, "-c", READ, CLI_FORMAT.get(fmt, fmt), str(bag), poses, str(repeat)],
        "convert": convert("default", "--no-checksums"),
        "rerun": convert("default", "--no-checksums"),
        "checksums": convert("checksums", "--checksums"),
    }
    if has_reader:
        cmds["library"] = convert("library", "--reader", "library", "--no-checksums")
    if fmt in COMPRESSED:
        data = next(f for f in files if f.endswith((".bag", ".mcap")))
        cmds["decompress"] = [sys.executable, "-c", DECOMPRESS, COMPRESSED[fmt], data]
    return cmds


def evict(files: list[Path], drop: bool) -> bool:
    """Push the files out of the page cache; True if the whole cache was dropped too."""
    os.sync()
    dropped = False
    if drop:
        try:
            Path("/proc/sys/vm/drop_caches").write_text("1\n")
            dropped = True
        except OSError:
            pass
    for path in files:
        fd = os.open(path, os.O_RDONLY)
        try:
            os.posix_fadvise(fd, 0, 0, os.POSIX_FADV_DONTNEED)
        finally:
            os.close(fd)
    return dropped


def read_all(files: list[Path]) -> None:
    buf = bytearray(8 << 20)
    for path in files:
        with path.open("rb", buffering=0) as f:
            while f.readinto(buf):
                pass


def bench(fmt: str, seqs: dict, warmups: dict, scratch: Path, has_reader: bool, drop: bool) -> dict:
    src, bag = layout(fmt, seqs, scratch / "mcap")
    wsrc, wbag = layout(fmt, warmups, scratch / "warmup" / "mcap")
    files = [*bag_files(bag), *src.glob("*_poses.txt")]
    cmds = commands(fmt, src, bag, scratch / "h5" / fmt, has_reader)
    wcmds = commands(fmt, wsrc, wbag, scratch / "warmup" / "h5" / fmt, has_reader)
    row: dict = {"format": fmt, "bytes": sum(p.stat().st_size for p in bag_files(bag)), "cold": {}, "warm": {}}
    for state in ("cold", "warm"):
        if state == "warm":
            read_all(files)
        for key, argv in cmds.items():
            if key in FRESH:
                shutil.rmtree(argv[3], ignore_errors=True)
                shutil.rmtree(wcmds[key][3], ignore_errors=True)
            if state == "cold" and evict(files, drop):
                measure(wcmds[key])  # the interpreter and libraries back into the cache, not the bag
            row[state][key] = measure(argv)
    steady = commands(fmt, src, bag, scratch / "h5" / fmt, has_reader, STEADY_REPEAT)
    for key in ("plain", "read"):  # warm: the read stages again, run STEADY_REPEAT times in one process
        row["warm"][f"{key} steady"] = measure(steady[key])
    shutil.rmtree(scratch / "h5" / fmt, ignore_errors=True)
    return row


STEADY_REPEAT = 5
"""Warm, the read stages run this often in their process: the first, as cold, includes what a
process does once (compiling the deserializers, the typestore, the bulk layouts); the best is
the steady state of a worker converting bag after bag."""


def verdict(ok: bool) -> str:
    return "PASS" if ok else "FAIL"


def report(rows: list[dict], state: str) -> None:
    print(f"\n{state.upper()} page cache (read %: {'read_bytes' if state == 'cold' else 'rchar'} / file size)")
    if state == "warm":
        print("(rchar counts the interpreter's own reads too: the rerun's rchar shows about how much)")
    head = f"{'format':<15}{'GB':>5}{'conv s':>8}{'MB disk':>8}{'MB rchar':>9}{'peak MB':>8}{'cat s':>7}{'plain s':>8}"
    print(head + f"{'plain/conv':>11}{'read %':>8}{'library s':>10}{'sha s':>7}{'rerun s':>8}{'decomp s':>9}")
    for r in rows:
        m = r[state]
        c = m["convert"]
        pct = 100 * c["read_bytes" if state == "cold" else "rchar"] / r["bytes"]
        lib = f"{m['library']['seconds']:.2f}" if "library" in m else "n/a"
        dec = f"{m['decompress']['seconds']:.2f}" if "decompress" in m else ""
        print(
            f"{r['format']:<15}{r['bytes'] / 1e9:5.2f}{c['seconds']:8.2f}{c['read_bytes'] / 1e6:8.1f}"
            f"{c['rchar'] / 1e6:9.1f}{c['peak_mb']:8.0f}{m['cat']['seconds']:7.2f}{m['plain']['seconds']:8.2f}"
            f"{m['plain']['seconds'] / c['seconds']:11.2f}{pct:8.2f}{lib:>10}"
            f"{m['checksums']['seconds']:7.2f}{m['rerun']['seconds']:8.2f}{dec:>9}"
        )
    print("every command: seconds / MB disk (read_bytes) / MB rchar / peak MB")
    for r in rows:
        cells = [f"{k} {v['seconds']:.2f}/{v['read_bytes'] / 1e6:.0f}/{v['rchar'] / 1e6:.0f}/{v['peak_mb']:.0f}"
                 for k, v in r[state].items()]  # fmt: skip
        print(f"  {r['format']:<15}" + "  ".join(cells))
    failed = [f"{r['format']} {k}" for r in rows for k, v in r[state].items() if v["code"]]
    if failed:
        print(f"FAILED (exit status not 0, their numbers are not a measurement): {', '.join(failed)}")
    if state == "cold":
        seen = [f"{r['format']} {100 * r['cold']['cat']['read_bytes'] / r['bytes']:.1f}%" for r in rows]
        ok = all(r["cold"]["cat"]["read_bytes"] >= 0.9 * r["bytes"] for r in rows)
        print(f"eviction check, cat's read_bytes / file size: {', '.join(seen)}: {'OK' if ok else 'NOT COLD'}")
    print("read stage, timed inside each process after its imports (the converter's RosSource.read: index")
    print("or library path and bulk decoding; plain: AnyReader and deserialize; floor: read and decompress)")
    steady = state == "warm"
    if steady:
        print(f"(first run in the process; then the best of {STEADY_REPEAT} runs in it, the steady state)")
    extra = f"{'steady plain s':>15}{'read s':>8}{'ratio':>7}" if steady else ""
    print(f"{'format':<15}{'plain s':>8}{'convert read s':>15}{'plain/read':>11}{'floor s':>8}{extra}  reader")
    for r in rows:
        m = r[state]
        plain, read = _inner(m["plain"]), _inner(m["read"])
        floor = f"{_inner(m['decompress']):8.2f}" if "decompress" in m else f"{'':8}"
        if steady:
            bp, br = _inner(m["plain steady"], "best_s"), _inner(m["read steady"], "best_s")
            floor += f"{bp:15.2f}{br:8.2f}{bp / br:7.2f}"
        reader = json.loads(m["read"]["last"]).get("reader", "?") if not m["read"]["code"] else "failed"
        print(f"{r['format']:<15}{plain:8.2f}{read:15.2f}{plain / read:11.2f}{floor}  {reader[:60]}")
    print("targets (bytes: the whole convert command; speed: the read stage):")
    for r in rows:
        m = r[state]
        c = m["convert"]
        read = _inner(m["read"])
        if r["format"] in COMPRESSED:
            ratio = read / _inner(m["decompress"])
            print(f"  {r['format']:<15}read stage / read+decompress = {ratio:.2f} (<= 1.2): {verdict(ratio <= 1.2)}")
        else:
            pct = 100 * c["read_bytes" if state == "cold" else "rchar"] / r["bytes"]
            speed = _inner(m["plain"]) / read
            line = (
                f"  {r['format']:<15}read {pct:.2f}% of the file (<= 1%): {verdict(pct <= 1)}; "
                f"read stage {speed:.2f}x faster than plain (>= 5x): {verdict(speed >= 5)}"
            )
            if steady:
                speed = _inner(m["plain steady"], "best_s") / _inner(m["read steady"], "best_s")
                line += f"; steady {speed:.2f}x: {verdict(speed >= 5)}"
            print(line)


def _inner(result: dict, key: str = "read_s") -> float:
    """The seconds a child measured itself, after its imports (``read_s`` on its last line: the
    first run; ``best_s``: the best of its runs)."""
    try:
        return float(json.loads(result["last"])[key])
    except (ValueError, KeyError, TypeError):
        return float("nan")


def extrapolate(rows: list[dict]) -> list[dict]:
    print("\n1 TB release (1e12 bytes, all of one format), hours: warm, cold, 150 MB/s disk (read_bytes/150MB/s+CPU)")
    cols = f"{'cold':>7}{'150MB/s':>9}"
    print(f"{'format':<15}{'default: warm':>14}{cols}{'--checksums: warm':>19}{cols}")
    out = []
    for r in rows:
        per_tb = 1e12 / r["bytes"] / 3600
        rec: dict = {"format": r["format"]}
        for key in ("convert", "checksums"):
            cold = r["cold"][key]
            disk = cold["read_bytes"] / 150e6 + cold["cpu_s"]
            rec[key] = {"warm_h": r["warm"][key]["seconds"] * per_tb, "cold_h": cold["seconds"] * per_tb}
            rec[key]["disk150_h"] = disk * per_tb
        a, b = rec["convert"], rec["checksums"]
        print(
            f"{r['format']:<15}{a['warm_h']:14.2f}{a['cold_h']:7.2f}{a['disk150_h']:9.2f}"
            f"{b['warm_h']:19.2f}{b['cold_h']:7.2f}{b['disk150_h']:9.2f}"
        )
        out.append(rec)
    return out


def memory(minutes: list[float], scratch: Path, fmt: str) -> list[dict]:
    print(f"\npeak memory of the default converter ({fmt}; target < 300 MB)")
    out = []
    for m in minutes:
        cameras = shutil.disk_usage(scratch).free > m * 2.3e9 * 1.2 + 10e9  # about 2.2 GB a minute
        raw, dest = scratch / f"mem-{m:g}min", scratch / f"mem-{m:g}min-h5"
        seq = synth(raw, m * 60, fmt, cameras=cameras)
        size = sum(p.stat().st_size for p in seq.rglob("*") if p.is_file())
        shutil.rmtree(dest, ignore_errors=True)
        r = measure([CLI, "convert", str(seq), str(dest), "--format", fmt, "--no-checksums"])
        shutil.rmtree(raw, ignore_errors=True)
        shutil.rmtree(dest, ignore_errors=True)
        ok = "PASS" if r["peak_mb"] < 300 else "FAIL"
        what = "with" if cameras else "WITHOUT"
        took = f"{r['seconds']:.1f} s, peak {r['peak_mb']:.0f} MB"
        print(f"  {m:g} min {what} cameras ({size / 1e9:.2f} GB): {took}: {ok}")
        out.append({"minutes": m, "cameras": cameras, "bytes": size, **r})
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--sequence", type=Path, help="an existing synthetic sequence directory, with cameras")
    parser.add_argument("--compressed-sequence", type=Path, help="the same, written with synth --compress")
    parser.add_argument("--scratch", type=Path, default=Path("/tmp/bench-convert"))
    parser.add_argument("--duration", type=float, default=120.0, help="seconds of a generated sequence")
    parser.add_argument("--formats", nargs="+", default=list(FORMATS), choices=list(FORMATS))
    parser.add_argument("--memory-durations", nargs="+", type=float, default=[2, 8], metavar="MINUTES")
    parser.add_argument("--memory-format", default="ros1", choices=["ros1", "ros2-mcap", "ros2-sqlite"])
    parser.add_argument("--skip-memory", action="store_true")
    parser.add_argument("--fadvise-only", action="store_true", help="never drop the whole page cache")
    args = parser.parse_args()
    scratch = args.scratch
    scratch.mkdir(parents=True, exist_ok=True)
    help_text = subprocess.run([CLI, "convert", "--help"], check=True, capture_output=True, text=True).stdout
    has_reader = "--reader" in help_text
    need_compressed = any(f in COMPRESSED for f in args.formats)
    seqs = {"plain": args.sequence or synth(scratch / "raw", args.duration)}
    if need_compressed:
        seqs["compressed"] = args.compressed_sequence or synth(scratch / "raw-compress", args.duration, compress=True)
    warmups = {"plain": synth(scratch / "warmup" / "plain", 10, cameras=False)}
    if need_compressed:
        warmups["compressed"] = synth(scratch / "warmup" / "compressed", 10, cameras=False, compress=True)
    drop = not args.fadvise_only and evict([], True)
    eviction = "drop_caches + posix_fadvise(DONTNEED)" if drop else "posix_fadvise(DONTNEED)"
    print(f"sequences {', '.join(map(str, seqs.values()))}; {os.cpu_count()} CPUs; cold by {eviction}")
    print("load average at the start: " + " ".join(f"{x:.2f}" for x in os.getloadavg()))
    print(f"convert --reader: {'listed, measured' if has_reader else 'not listed by convert --help, not measured'}")
    src, bag = layout("ros1", warmups, scratch)
    startup = measure(commands("ros1", src, bag, scratch / "s", False)["convert"])
    shutil.rmtree(scratch / "s", ignore_errors=True)
    print(
        f"for scale, convert of a 10 s sequence without cameras (ros1): {startup['seconds']:.2f} s, "
        f"rchar {startup['rchar'] / 1e6:.1f} MB, peak {startup['peak_mb']:.0f} MB"
    )
    rows = []
    for fmt in args.formats:
        rows.append(bench(fmt, seqs, warmups, scratch, has_reader, drop))
        print(f"  measured {fmt}", flush=True)
    for state in ("cold", "warm"):
        report(rows, state)
    tb = extrapolate(rows)
    mem = [] if args.skip_memory else memory(args.memory_durations, scratch, args.memory_format)
    print("load average at the end: " + " ".join(f"{x:.2f}" for x in os.getloadavg()))
    results = Path(__file__).with_name("results")
    results.mkdir(exist_ok=True)
    record = {"sequences": {k: str(v) for k, v in seqs.items()}, "cpus": os.cpu_count(), "eviction": eviction}
    record |= {"has_reader": has_reader, "startup": startup, "rows": rows, "terabyte": tb, "memory": mem}
    (results / "bench_convert.json").write_text(json.dumps(record, indent=2))


if __name__ == "__main__":
    main()
