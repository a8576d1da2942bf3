"""What SQLite reads of a rosbag2 ``.db3`` for the converter's query, and what the kernel reads for it.

The converter reads SQLite storage through rosbags, whose query (``SELECT topics.id,
messages.timestamp, messages.data ... WHERE topics.id IN (...) ORDER BY timestamp``) reads only
the wanted topics. This measures, cold (page cache dropped before each run), that same query
run through apsw two ways:

- ``sqlite``: SQLite's own file access, as rosbags runs it (the kernel's read-ahead on);
- ``exact``: a VFS that serves SQLite's page reads with ``os.pread`` on a descriptor opened
  with ``POSIX_FADV_RANDOM`` (the kernel reads only the pages asked for), which also counts them.

For each: wall time, ``read_bytes`` of ``/proc/self/io`` (what came from the disk), and for
``exact`` the reads SQLite asked for (each of one page, and one of the file's header); the
``dbstat`` sizes of the messages table's and its timestamp index's pages (interior, leaf,
overflow) show what the minimum is. Each is also timed warm (the file in the page cache), where
the difference between the two is the Python VFS's own cost a read. By default a fresh
2-minute synthetic sequence with cameras is written (``synth --format ros2-sqlite --cameras``, about 4.4 GB)::

    python benchmarks/bench_sqlite_readahead.py            # or --db3 FILE
"""

from __future__ import annotations

import argparse
import contextlib
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import apsw

WANTED = ("/gpr/traces", "/zed2i/zed_node/imu/data", "/joint_states", "/husky_velocity_controller/odom")
CLI = str(Path(sys.executable).with_name("marslgpr-data"))


class ExactFile:
    """A read-only database file whose every read is a ``pread`` of just what SQLite asks."""

    def __init__(self, path: str, counter: list[int]) -> None:
        self.fd = os.open(path, os.O_RDONLY)
        os.posix_fadvise(self.fd, 0, 0, os.POSIX_FADV_RANDOM)
        self.size = os.fstat(self.fd).st_size
        self.counter = counter

    # apsw's VFS file methods (its names)
    def xRead(self, amount: int, offset: int) -> bytes:
        self.counter.append(amount)
        data = os.pread(self.fd, amount, offset)
        if len(data) != amount:
            raise apsw.IOError(f"short read at {offset}")
        return data

    def xFileSize(self) -> int:
        return self.size

    def xClose(self) -> None:
        os.close(self.fd)

    def xLock(self, level: int) -> None:
        pass

    def xUnlock(self, level: int) -> None:
        pass

    def xCheckReservedLock(self) -> bool:
        return False

    def xFileControl(self, op: int, pointer: int) -> bool:
        return False

    def xSectorSize(self) -> int:
        return 4096

    def xDeviceCharacteristics(self) -> int:
        return 0


class ExactVFS(apsw.VFS):
    def __init__(self) -> None:
        self.reads: list[int] = []
        super().__init__("exact", "")

    def xOpen(self, name: apsw.URIFilename | str | None, flags: list[int]) -> ExactFile:
        return ExactFile(name.filename() if isinstance(name, apsw.URIFilename) else str(name), self.reads)


def read_bytes() -> int:
    fields = dict(line.split(": ") for line in Path("/proc/self/io").read_text().splitlines())
    return int(fields["read_bytes"])


def evict(path: Path) -> None:
    os.sync()
    with contextlib.suppress(OSError):
        Path("/proc/sys/vm/drop_caches").write_text("1\n")
    fd = os.open(path, os.O_RDONLY)
    try:
        os.posix_fadvise(fd, 0, 0, os.POSIX_FADV_DONTNEED)
    finally:
        os.close(fd)


def query(path: Path, vfs: str | None, cold: bool) -> tuple[int, float, int]:
    """(messages, seconds, bytes read from the disk) of the converter's query."""
    if cold:
        evict(path)
    before, start = read_bytes(), time.perf_counter()
    flags = apsw.SQLITE_OPEN_READONLY | apsw.SQLITE_OPEN_URI
    db = apsw.Connection(f"file:{path}?immutable=1", flags=flags, **({"vfs": vfs} if vfs else {}))
    marks = ",".join("?" * len(WANTED))
    ids = [row[0] for row in db.execute(f"SELECT id FROM topics WHERE name IN ({marks})", WANTED)]
    sql = (
        "SELECT topics.id,messages.timestamp,messages.data FROM messages JOIN topics ON messages.topic_id=topics.id"
        f" WHERE topics.id IN ({','.join('?' * len(ids))}) ORDER BY timestamp"
    )
    n = sum(1 for _ in db.execute(sql, ids))
    db.close()
    return n, time.perf_counter() - start, read_bytes() - before


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--db3", type=Path, help="a rosbag2 SQLite file (default: a fresh synthetic one)")
    parser.add_argument("--scratch", type=Path, default=Path("/tmp/bench-sqlite"))
    parser.add_argument("--rounds", type=int, default=3)
    args = parser.parse_args()
    db3 = args.db3
    if db3 is None:
        shutil.rmtree(args.scratch, ignore_errors=True)
        argv = [CLI, "synth", str(args.scratch), "-n", "1", "--format", "ros2-sqlite", "--cameras", "-q"]
        subprocess.run(argv, check=True)
        (db3,) = args.scratch.rglob("*.db3")
    size = db3.stat().st_size
    db = apsw.Connection(f"file:{db3}?immutable=1", flags=apsw.SQLITE_OPEN_READONLY | apsw.SQLITE_OPEN_URI)
    try:
        pages = dict(
            (
                (f"{name} {kind}", nbytes)
                for name, kind, nbytes in db.execute(
                    "SELECT name, pagetype, sum(pgsize) FROM dbstat WHERE name IN ('messages', 'timestamp_idx')"
                    " GROUP BY name, pagetype"
                )
            )
        )
    except apsw.SQLError:
        pages = {}
    db.close()
    print(f"{db3}: {size / 1e9:.2f} GB; pages, MB: ", end="")
    print(", ".join(f"{kind} {nbytes / 1e6:.1f}" for kind, nbytes in sorted(pages.items())) or "(no dbstat)")
    exact = ExactVFS()
    print(f"{'how':<8}{'cache':<6}{'messages':>10}{'seconds':>9}{'read MB':>9}{'read %':>8}{'reads asked':>13}")
    for _ in range(args.rounds):  # interleaved
        for cache in ("cold", "warm"):
            for how in ("sqlite", "exact"):
                exact.reads.clear()
                n, seconds, nbytes = query(db3, "exact" if how == "exact" else None, cache == "cold")
                asked = f"{len(exact.reads):>13}" if how == "exact" else ""
                line = f"{how:<8}{cache:<6}{n:>10}{seconds:>9.3f}{nbytes / 1e6:>9.1f}{100 * nbytes / size:>7.2f}%"
                print(line + asked)
    print(f"read_ahead_kb of the disks: {', '.join(_read_ahead())}")


def _read_ahead() -> list[str]:
    return [f"{p.parent.parent.name} {p.read_text().strip()}" for p in Path("/sys/block").glob("*/queue/read_ahead_kb")]


if __name__ == "__main__":
    main()
