"""The ROS1 index path on a bag in ROS's C++ writer's field order, against the same bag as rosbags writes it.

``synth`` writes its ROS1 bags with the rosbags library, which orders a record's header fields
its own way (a message record: op, conn, time). ``rosbag record`` (ROS's C++ writer) sorts them
by name (conn, op, time), as every bag recorded that way does. This copies a synthetic bag, rewrites
every message, index-data and chunk-info record of the copy into the sorted order (the same
lengths, so every offset stays), and times the converter's read stage (``RosSource.read``) on
both, warm, best of ``--repeat`` runs in one process each, with the read digest of each::

    python benchmarks/bench_ros1_layout.py            # a fresh 2-minute sequence with cameras, or --sequence SEQ
"""

from __future__ import annotations

import argparse
import re
import shutil
import struct
import subprocess
import sys
import time
from pathlib import Path

from marslgpr_data.bags.ros1_records import header_fields, parse_record
from marslgpr_data.convert.ros import RosSource
from marslgpr_data.topics import load_topics

CLI = str(Path(sys.executable).with_name("marslgpr-data"))
_OP_MESSAGE = b"\x04\x00\x00\x00op=\x02"
_TIME = b"\x0d\x00\x00\x00time="
_OP_INDEX = b"\x04\x00\x00\x00op=\x04"
_VER = b"\x08\x00\x00\x00ver=\x01\x00\x00\x00"


def sorted_fields(data: bytes) -> tuple[bytes, dict[str, int]]:
    """``data`` (a whole bag) with its message, index-data and chunk-info records' header fields
    sorted by name, and how many of each were rewritten."""
    message = re.escape(b"\x26\x00\x00\x00" + _OP_MESSAGE) + b"(\x09\x00\x00\x00conn=....)" + re.escape(_TIME)
    data, messages = re.subn(message, lambda m: b"\x26\x00\x00\x00" + m[1] + _OP_MESSAGE + _TIME, data, flags=re.S)
    index = (
        re.escape(b"\x2f\x00\x00\x00" + _OP_INDEX + _VER) + b"(\x09\x00\x00\x00conn=....)(\x0a\x00\x00\x00count=....)"
    )
    data, indexes = re.subn(index, lambda m: b"\x2f\x00\x00\x00" + m[1] + m[2] + _OP_INDEX + _VER, data, flags=re.S)
    out = bytearray(data)
    header, _, _ = parse_record(out, 13)
    at, chunk_infos = int.from_bytes(header["index_pos"], "little"), 0
    while at < len(out):
        head, start, end = parse_record(out, at)
        if head["op"] == b"\x06":
            fields = header_fields(memoryview(out)[at + 4 : start - 4])
            out[at + 4 : start - 4] = b"".join(
                struct.pack("<I", len(name) + 1 + len(value)) + name.encode() + b"=" + value
                for name, value in sorted(fields.items())
            )
            chunk_infos += 1
        at = end
    return bytes(out), {"message records": messages, "index-data records": indexes, "chunk infos": chunk_infos}


def read_stage(bag: Path, poses: Path, repeat: int) -> tuple[float, str, str]:
    """(best seconds of ``repeat`` read stages, the read digest, the path that read it)."""
    topics, best = load_topics(), float("inf")
    for _ in range(repeat):
        start = time.perf_counter()
        raw = RosSource("ros1", (bag,), poses).read(topics, False, None)
        best = min(best, time.perf_counter() - start)
    return best, raw.read_digest, raw.reader


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--sequence", type=Path, help="a synthetic sequence directory with a ros1 bag")
    parser.add_argument("--scratch", type=Path, default=Path("/tmp/bench-ros1-layout"))
    parser.add_argument("--repeat", type=int, default=7)
    args = parser.parse_args()
    shutil.rmtree(args.scratch, ignore_errors=True)
    seq = args.sequence
    if seq is None:
        argv = [CLI, "synth", str(args.scratch / "raw"), "-n", "1", "--format", "ros1", "--cameras", "-q"]
        subprocess.run(argv, check=True)
        (seq,) = [p for p in (args.scratch / "raw").iterdir() if p.is_dir()]
    (bag,) = seq.rglob("*.bag")
    (poses,) = seq.glob("*_poses.txt")
    copy = args.scratch / "cxx" / bag.name
    copy.parent.mkdir(parents=True)
    rewritten, counts = sorted_fields(bag.read_bytes())
    copy.write_bytes(rewritten)
    print(f"{bag} ({bag.stat().st_size / 1e9:.2f} GB); rewritten in the copy: {counts}")
    if not all(counts.values()):
        sys.exit(f"{bag}: not a bag as the rosbags library writes it (nothing to rewrite: {counts})")
    digests = []
    for name, path in (("rosbags library's order", bag), ("C++ writer's order", copy)):
        seconds, digest, reader = read_stage(path, poses, args.repeat)
        digests.append(digest)
        print(f"{name:<24} read stage {seconds:.3f} s (best of {args.repeat})  {reader}  digest {digest[:16]}")
    print("the same messages in both: " + ("yes" if digests[0] == digests[1] else "NO (the digests differ)"))
    shutil.rmtree(args.scratch / "cxx", ignore_errors=True)


if __name__ == "__main__":
    main()
