"""The index readers (``bags.ros1_index``, ``bags.mcap_index``) against the library's path.

Real bags written by ``synth`` in every format it writes (ROS1 plain and lz4, ROS2 MCAP plain
and zstd, ROS2 SQLite, a standalone MCAP), with small camera images so that most chunks hold
nothing the converter wants. Each converts to the same arrays by both paths; a damaged index
falls back to the library or fails clearly, never gives other arrays.
"""

from __future__ import annotations

import itertools
import shutil
import struct
import tempfile
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from marslgpr_data.bags import BagFormat
from marslgpr_data.bags.indexed import IndexUnusable, RandomFile, flatten, in_time_order, merged, read_merged
from marslgpr_data.bags.mcap_index import McapIndexReader
from marslgpr_data.bags.reader import BagReader, RawMessage, ReadDigest
from marslgpr_data.bags.ros1_index import Ros1IndexReader
from marslgpr_data.bags.ros1_records import parse_record
from marslgpr_data.convert import convert
from marslgpr_data.h5 import open_sequence
from marslgpr_data.synth import SynthConfig, synthesize

from . import fuzzing

WANTED = ["/gpr/traces", "/zed2i/zed_node/imu/data", "/joint_states", "/husky_velocity_controller/odom"]
CASES = {
    "ros1": (BagFormat.ROS1, False),
    "ros1-lz4": (BagFormat.ROS1, True),
    "ros2-mcap": (BagFormat.ROS2_MCAP, False),
    "ros2-mcap-zstd": (BagFormat.ROS2_MCAP, True),
    "ros2-sqlite": (BagFormat.ROS2_SQLITE, False),
    "mcap": (BagFormat.ROS2_MCAP, False),
}


@pytest.fixture(scope="module")
def worlds(tmp_path_factory: pytest.TempPathFactory) -> dict[bool, Path]:
    """One 12 s sequence with (small) cameras in the three formats, plain and compressed."""
    out = {}
    for compress in (False, True):
        raw = tmp_path_factory.mktemp("fast") / "raw"
        config = SynthConfig(duration_s=12.0, cameras=True, camera_size=(160, 120), compress=compress)
        synthesize(raw, sequences=1, sites=["sand"], formats=list(BagFormat), config=config, seed=11)
        out[compress] = raw
    return out


def _sequence(worlds: dict[bool, Path], case: str, tmp_path: Path) -> tuple[Path, Path]:
    """A copy of the case's sequence holding only that log: (sequence directory, bag path)."""
    fmt, compress = CASES[case]
    (seq,) = [p for p in worlds[compress].iterdir() if p.is_dir()]
    home = tmp_path / "raw" / seq.name
    home.mkdir(parents=True)
    shutil.copy(seq / f"{seq.name}_poses.txt", home)
    if case == "mcap":  # the storage file alone, as a standalone MCAP
        (mcap,) = fmt.bag_path(seq, seq.name).glob("*.mcap")
        shutil.copy(mcap, home / f"{seq.name}.mcap")
        return home, home / f"{seq.name}.mcap"
    shutil.copytree(seq / fmt.value, home / fmt.value)
    return home, fmt.bag_path(home, seq.name)


def _converted(home: Path, dest: Path, reader: str) -> tuple[dict[str, np.ndarray], object]:
    (result,) = convert(home, dest, reader=reader)
    assert result.status == "converted", result.message
    with open_sequence(result.output) as f:
        return fuzzing.arrays_of(result.output), f.provenance


@pytest.mark.parametrize("case", list(CASES))
def test_both_paths_give_the_same_file(worlds: dict[bool, Path], tmp_path: Path, case: str) -> None:
    home, _ = _sequence(worlds, case, tmp_path)
    fast, fast_made = _converted(home, tmp_path / "auto", "auto")
    plain, plain_made = _converted(home, tmp_path / "library", "library")
    assert fuzzing.same_arrays(fast, plain)
    assert fast_made.read_digest == plain_made.read_digest and fast_made.read_digest is not None
    assert fast_made.counts == plain_made.counts and fast_made.warnings == plain_made.warnings
    assert plain_made.reader == "library"
    if case == "ros2-sqlite":
        assert fast_made.reader.startswith("library (SQLite storage: "), fast_made.reader
    else:
        assert fast_made.reader == "index"


@pytest.mark.parametrize("case", ["ros1", "ros2-mcap", "mcap"])
def test_the_index_path_skips_the_images(worlds: dict[bool, Path], tmp_path: Path, case: str) -> None:
    """Of an uncompressed bag only headers, indexes and the wanted records are read."""
    _, bag = _sequence(worlds, case, tmp_path)
    with BagReader([bag]) as reader:
        n = sum(1 for _ in reader.messages(WANTED))
        read = reader.bytes_read
    size = sum(p.stat().st_size for p in ([bag] if bag.is_file() else bag.iterdir()))
    assert n > 1000 and read is not None
    assert read < 0.35 * size, (read, size)  # images are 160x120 here; real ones are ~100 times larger


@pytest.mark.parametrize("case", ["ros1-lz4", "ros2-mcap-zstd"])
def test_compressed_chunks_are_read_whole_once(worlds: dict[bool, Path], tmp_path: Path, case: str) -> None:
    _, bag = _sequence(worlds, case, tmp_path)
    storage = fuzzing.storage_file(bag)
    with BagReader([bag]) as reader:
        assert reader.path == "index"
        sum(1 for _ in reader.messages(WANTED))
        # Each chunk once, whole; only its header's first bytes (256 of them) are read twice.
        assert reader.bytes_read is not None and reader.bytes_read <= 1.01 * storage.stat().st_size


def test_the_readers_count_what_the_index_declares(worlds: dict[bool, Path], tmp_path: Path) -> None:
    _, ros1 = _sequence(worlds, "ros1", tmp_path / "a")
    _, mcap = _sequence(worlds, "mcap", tmp_path / "b")
    for reader in (Ros1IndexReader(ros1), McapIndexReader(mcap)):
        try:
            counts = {c.topic: c.count for c in reader.connections}
            by_id = {c.id: c.topic for c in reader.connections}
            seen: dict[str, int] = {}
            last: dict[str, int] = {}
            for cid, t, _ in reader.messages([c.id for c in reader.connections if c.topic in WANTED]):
                topic = by_id[cid]
                seen[topic] = seen.get(topic, 0) + 1
                assert t >= last.get(topic, 0)
                last[topic] = t
            assert seen == {t: counts[t] for t in WANTED}
        finally:
            reader.close()


def _ros1_first_index_data(bag: Path) -> int:
    """Where the first chunk's index-data records begin."""
    data = bag.read_bytes()
    at = 13 + 4 + struct.unpack_from("<I", data, 13)[0]
    at += 4 + struct.unpack_from("<I", data, at)[0]  # past the bag header record: the first chunk
    head = struct.unpack_from("<I", data, at)[0]
    size = struct.unpack_from("<I", data, at + 4 + head)[0]
    return at + 4 + head + 4 + size


@pytest.mark.parametrize("damage", ["chunk index record", "summary", "message index"])
def test_a_damaged_index_falls_back_or_fails_clearly(worlds: dict[bool, Path], tmp_path: Path, damage: str) -> None:
    case = "ros1" if damage == "chunk index record" else "ros2-mcap"
    home, bag = _sequence(worlds, case, tmp_path)
    storage = fuzzing.storage_file(bag)
    pristine, _ = _converted(home, tmp_path / "pristine", "library")
    data = bytearray(storage.read_bytes())
    if damage == "chunk index record":
        at = _ros1_first_index_data(storage)
        data[at + 4 + 47 + 4] ^= 0x40  # the first entry's time
    else:
        from mcap.reader import make_reader

        with storage.open("rb") as f:
            summary = make_reader(f).get_summary()
        assert summary is not None
        chunk = summary.chunk_indexes[0]
        at = min(chunk.message_index_offsets.values()) + 20 if damage == "message index" else chunk.chunk_start_offset
        if damage == "summary":  # a chunk index's position, in the summary section (its CRC catches it)
            at = storage.read_bytes().rfind(struct.pack("<Q", chunk.chunk_start_offset))
        data[at] ^= 0x10
    storage.write_bytes(bytes(data))
    (result,) = convert(home, tmp_path / "out")
    if result.status == "failed":
        assert str(home) in result.message and "unexpected" not in result.message, result.message
        return
    with open_sequence(result.output) as f:
        reader = f.provenance.reader
    assert reader.startswith("library ("), reader
    assert fuzzing.same_arrays(fuzzing.arrays_of(result.output), pristine) or damage == "chunk index record"


def test_a_record_the_index_misnames_is_never_given(worlds: dict[bool, Path], tmp_path: Path) -> None:
    """The index points at a record of another connection: the index path gives it up, and
    the library (which trusts the same index) then fails clearly."""
    home, bag = _sequence(worlds, "ros1", tmp_path)
    data = bytearray(bag.read_bytes())
    at = _ros1_first_index_data(bag)
    _, first, end = parse_record(data, at)  # the first chunk's first two index-data records
    _, second, _ = parse_record(data, end)
    # Swap their first entries' offsets: each now names the other connection's record.
    a, b = bytes(data[first + 8 : first + 12]), bytes(data[second + 8 : second + 12])
    data[first + 8 : first + 12], data[second + 8 : second + 12] = b, a
    bag.write_bytes(bytes(data))
    with BagReader([bag]) as reader, pytest.raises(IndexUnusable, match="not the one the index names"):
        list(reader.messages(WANTED))
    (result,) = convert(home, tmp_path / "out")
    assert result.status == "failed" and str(bag) in result.message and "download it again" in result.message


def test_an_index_given_up_mid_read_is_read_again_by_the_library(worlds: dict[bool, Path], tmp_path: Path) -> None:
    """A chunk whose header disagrees with itself (its size field) stops the index path at that
    chunk; the library, which does not read that field, converts the bag, and the file says so."""
    home, bag = _sequence(worlds, "ros1", tmp_path)
    pristine, _ = _converted(home, tmp_path / "pristine", "library")
    data = bytearray(bag.read_bytes())
    at = _ros1_first_index_data(bag)
    size_field = data.rfind(b"size=", 0, at) + 5  # the first chunk's uncompressed size
    (size,) = struct.unpack_from("<I", data, size_field)
    struct.pack_into("<I", data, size_field, size + 1)
    bag.write_bytes(bytes(data))
    (result,) = convert(home, tmp_path / "out")
    assert result.status == "converted", result.message
    assert result.reader.startswith("library (the index was given up mid-read"), result.reader
    assert fuzzing.same_arrays(fuzzing.arrays_of(result.output), pristine)
    with open_sequence(result.output) as f:
        assert f.provenance.reader == result.reader


@given(st.lists(st.tuples(st.integers(0, 10_000), st.integers(0, 300)), max_size=40), st.integers(0, 500))
def test_merged_reads_cover_every_range_once(pairs: list[tuple[int, int]], gap: int) -> None:
    ranges = [(lo, lo + n) for lo, n in pairs]
    reads = list(merged(ranges, gap))
    assert sorted(i for _, _, covered in reads for i in covered) == list(range(len(ranges)))
    for start, stop, covered in reads:
        assert all(start <= ranges[i][0] and ranges[i][1] <= stop for i in covered)
        assert start == min(ranges[i][0] for i in covered) and stop == max(ranges[i][1] for i in covered)
    for (_, stop, _), (start, _, _) in itertools.pairwise(reads):
        assert start - stop >= gap


@given(st.lists(st.tuples(st.integers(0, 9_000), st.integers(0, 300)), max_size=40))
def test_read_merged_reads_what_merged_reads(pairs: list[tuple[int, int]]) -> None:
    """The numpy form of the merged reads: a chunk's ranges read as ``merged`` reads them, never
    merged with another chunk's, and every range's bytes where it says."""
    content = bytes(range(256)) * 40
    chunk = 3000  # the file's chunks: [0, 3000), [3000, 6000), ...; a record never leaves its chunk
    ranges = [(lo, min(lo + n, (lo // chunk + 1) * chunk)) for lo, n in pairs]
    of = [lo // chunk for lo, _ in ranges]
    expected = sum(
        stop - start
        for k in set(of)
        for start, stop, _ in merged([r for r, c in zip(ranges, of, strict=True) if c == k])
    )
    with tempfile.NamedTemporaryFile() as f:
        f.write(content)
        f.flush()
        file = RandomFile(Path(f.name))
        try:
            lo, hi = np.array([lo for lo, _ in ranges]), np.array([hi for _, hi in ranges])
            buffer, at = read_merged(file, lo, hi, np.array(of))
            assert file.bytes_read == expected
        finally:
            file.close()
    assert len(buffer) == file.bytes_read
    for (lo, hi), a in zip(ranges, at.tolist(), strict=True):
        assert buffer[a : a + hi - lo] == content[lo:hi]


@pytest.mark.parametrize("run", [1, 400, 700, 4096])
def test_chunks_read_in_runs_give_what_the_library_gives(
    worlds: dict[bool, Path], tmp_path: Path, run: int, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Uncompressed chunks are read a run at a time (``RUN`` wanted messages): a chunk a run,
    two or three (this bag's chunks hold 310-370 wanted messages each), or the whole bag at
    once give the same messages in the same order."""
    from marslgpr_data.bags import ros1_index

    monkeypatch.setattr(ros1_index, "RUN", run)
    _, bag = _sequence(worlds, "ros1", tmp_path)
    fast, plain, fast_digest, plain_digest, path = _both([bag], WANTED)
    assert path == "index" and len(fast) > 1000 and fast == plain and fast_digest == plain_digest


@pytest.mark.parametrize("order", ["conn, op, time", "time, op, conn"])
def test_a_message_record_in_another_writers_field_order_is_read(
    worlds: dict[bool, Path], tmp_path: Path, monkeypatch: pytest.MonkeyPatch, order: str
) -> None:
    """ROS's C++ writer sorts a message record's fields by name (conn, op, time): the quick
    check knows that order too. A record in any other order is parsed alone; both give the
    same messages."""
    from marslgpr_data.bags import ros1_index

    _, bag = _sequence(worlds, "ros1", tmp_path)
    data = bag.read_bytes()
    reader = Ros1IndexReader(bag)
    (gpr,) = [c.id for c in reader.connections if c.topic == "/gpr/traces"]
    reader.close()
    parsed: list[int] = []
    parse = ros1_index.message_data

    def counted(buffer: bytes, base: int, offset: int, cid: int, time_ns: int) -> bytes:
        parsed.append(cid)
        return parse(buffer, base, offset, cid, time_ns)

    monkeypatch.setattr(ros1_index, "message_data", counted)
    op, conn = b"\x04\x00\x00\x00op=\x02", b"\x09\x00\x00\x00conn=" + struct.pack("<I", gpr)
    time_field = b"\x0d\x00\x00\x00time="
    usual = b"\x26\x00\x00\x00" + op + conn + time_field
    assert data.count(usual) > 10
    if order == "conn, op, time":
        data = data.replace(usual, b"\x26\x00\x00\x00" + conn + op + time_field, 7)
    else:  # the time's value moves with its field: from where the usual header ends
        at, moved = 0, 0
        while moved < 7:
            at = data.index(usual, at)
            value = data[at + 34 : at + 42]
            data = data[:at] + b"\x26\x00\x00\x00" + time_field + value + op + conn + data[at + 42 :]
            at, moved = at + 42, moved + 1
    bag.write_bytes(data)
    fast, plain, fast_digest, plain_digest, path = _both([bag], WANTED)
    assert path == "index" and fast == plain and fast_digest == plain_digest
    # the seven records parsed alone, and only they; none in the C++ writer's order
    assert parsed == ([] if order == "conn, op, time" else [gpr] * 7)


@given(st.lists(st.lists(st.integers(0, 1000), min_size=1, max_size=8), max_size=8))
def test_in_time_order_gives_every_message_in_order(chunks: list[list[int]]) -> None:
    listed = [(min(times), (pos, times)) for pos, times in enumerate(chunks)]

    def read(chunk: tuple[int, list[int]]) -> list[tuple[int, int, int, int, bytes]]:
        pos, times = chunk
        return [(t, pos, i, pos, b"") for i, t in enumerate(times)]

    out = list(flatten(in_time_order(listed, read)))
    everything = sorted((t, pos, i) for pos, times in enumerate(chunks) for i, t in enumerate(times))
    assert [(t, cid) for cid, t, _ in out] == [(t, pos) for t, pos, _ in everything]


@pytest.mark.parametrize("case", ["ros1", "ros2-mcap-zstd", "ros2-sqlite"])
def test_bulk_decoding_gives_what_decoding_one_by_one_gives(
    worlds: dict[bool, Path], tmp_path: Path, case: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    from marslgpr_data.bags import bulk
    from marslgpr_data.convert import decode

    home, _ = _sequence(worlds, case, tmp_path)
    counted: list[int] = []
    original = decode.Extract.add_batch

    def counting(self: decode.Extract, *args: object) -> None:
        original(self, *args)  # type: ignore[arg-type]
        counted.append(self.bulk_messages)

    monkeypatch.setattr(decode.Extract, "add_batch", counting)
    fast, _ = _converted(home, tmp_path / "bulk", "auto")
    assert counted and max(counted) > 1000  # nearly every message went the bulk way
    monkeypatch.setattr(bulk, "groups", lambda store, msgtype, messages, cdr: ([], list(range(len(messages)))))
    one_by_one, _ = _converted(home, tmp_path / "generic", "auto")
    assert fuzzing.same_arrays(fast, one_by_one)


# --- what a second read of the change found: each case against rosbags' own order and counts ---


def _both(paths: list[Path], topics: list[str]) -> tuple[list, list, str, str, str]:
    """(index path's messages, library's, their digests, the path auto took)."""
    out = []
    for reader in ("auto", "library"):
        with BagReader(paths, reader) as bag:
            out.append(([(m.topic, m.log_ns, bytes(m.data)) for m in bag.raw_messages(topics)], bag.digest, bag.path))
    (fast, fast_digest, path), (plain, plain_digest, _) = out
    return fast, plain, fast_digest, plain_digest, path


def _int32(value: int) -> bytes:
    from marslgpr_data.bags.types import serialize, typestore

    return bytes(serialize(typestore(1).types["std_msgs/msg/Int32"](data=value), "std_msgs/msg/Int32", 1))


def test_ties_in_time_come_in_rosbags_order(tmp_path: Path) -> None:
    """Equal log times: rosbags orders by the connection's place in the request, then by chunk
    and index order; a topic recorded on two connections keeps that order too."""
    from rosbags.rosbag1 import Writer

    from marslgpr_data.bags.types import typestore

    bag = tmp_path / "ties.bag"
    store = typestore(1)
    with Writer(bag) as writer:
        b = writer.add_connection("/b", "std_msgs/msg/Int32", typestore=store)
        a = writer.add_connection("/a", "std_msgs/msg/Int32", typestore=store)
        a2 = writer.add_connection("/a", "std_msgs/msg/Int32", typestore=store, callerid="/other")
        writer.write(b, 10, _int32(1))
        writer.write(a, 10, _int32(2))
        writer.write(a2, 20, _int32(3))
        writer.write(a, 20, _int32(4))
        writer.write(b, 20, _int32(5))
    for topics in (["/a", "/b"], ["/b", "/a"]):
        fast, plain, fast_digest, plain_digest, path = _both([bag], topics)
        assert path == "index" and fast == plain and fast_digest == plain_digest, (topics, fast, plain)


def _small_chunks_bag(path: Path, compression: str, damage: Callable[[bytes], bytes] = lambda chunk: chunk) -> None:
    """A ROS1 bag of ``Int32`` messages on /a and /b, a few to a chunk, with equal times across
    chunks and connections; each chunk's records pass through ``damage`` as they are written."""
    from rosbags.rosbag1 import Writer

    from marslgpr_data.bags.types import typestore

    writer = Writer(path)
    if compression == "lz4":
        writer.set_compression(Writer.CompressionFormat.LZ4)
    writer.chunk_threshold = 200
    write = writer.compressor
    writer.compressor = lambda chunk: write(damage(chunk))
    with writer:
        store = typestore(1)
        a = writer.add_connection("/a", "std_msgs/msg/Int32", typestore=store)
        b = writer.add_connection("/b", "std_msgs/msg/Int32", typestore=store)
        for k in range(40):
            writer.write(a if k % 3 else b, 1_000_000_000 + k // 2, _int32(k))


@pytest.mark.parametrize("compression", ["none", "lz4"])
def test_small_chunks_with_ties_give_what_the_library_gives(tmp_path: Path, compression: str) -> None:
    bag = tmp_path / "small.bag"
    _small_chunks_bag(bag, compression)
    for topics in (["/a", "/b"], ["/b", "/a"]):
        fast, plain, fast_digest, plain_digest, path = _both([bag], topics)
        assert path == "index" and len(fast) == 40 and fast == plain and fast_digest == plain_digest


@pytest.mark.parametrize("compression", ["none", "lz4"])
@pytest.mark.parametrize("damage", ["length runs into the next record", "time 1 ns late", "connections swapped"])
def test_a_record_that_is_not_what_the_index_says_is_never_given(tmp_path: Path, compression: str, damage: str) -> None:
    """A message record whose own length, time or connection disagrees with the index (a
    chunk's bytes changed after its index was made; two records of one time that name each
    other's connection): the index path stops, whether its chunk is read whole (lz4) or record
    by record, and the bag goes to the library."""
    done = []

    def damaged(chunk: bytes) -> bytes:
        data = bytearray(chunk)
        for nsec in range(20):
            times = [i + 5 for i in range(len(chunk)) if chunk.startswith(b"time=" + struct.pack("<II", 1, nsec), i)]
            if done or not times:
                continue
            at = times[0]
            if damage == "length runs into the next record":
                struct.pack_into("<I", data, at + 8, struct.unpack_from("<I", data, at + 8)[0] + 1)
            elif damage == "time 1 ns late":
                struct.pack_into("<II", data, at, 1, nsec + 1)
            elif len(times) == 2 and chunk[at - 13 : at - 9] != chunk[times[1] - 13 : times[1] - 9]:
                # the conn field's value ends 4 bytes before the time field (its length, then "time=")
                first, second = slice(at - 13, at - 9), slice(times[1] - 13, times[1] - 9)
                data[first], data[second] = chunk[second], chunk[first]
            else:
                continue
            done.append(nsec)
        return bytes(data)

    bag = tmp_path / "damaged.bag"
    _small_chunks_bag(bag, compression, damaged)
    assert len(done) == 1
    reader = Ros1IndexReader(bag)
    try:
        with pytest.raises(IndexUnusable, match=r"not the one the index names|cut short"):
            list(reader.messages([c.id for c in reader.connections]))
    finally:
        reader.close()


def test_a_rosbag2_directory_is_read_as_its_metadata_lists_it(worlds: dict[bool, Path], tmp_path: Path) -> None:
    """A stray copy of the storage file beside it is not part of the bag."""
    _, bag = _sequence(worlds, "ros2-mcap", tmp_path)
    (storage,) = bag.glob("*.mcap")
    shutil.copy(storage, bag / "zz-copy.mcap")
    fast, plain, fast_digest, plain_digest, path = _both([bag], WANTED)
    assert path == "index" and len(fast) == len(plain) and fast_digest == plain_digest


def test_an_mcap_whose_summary_defines_no_channels_is_read_by_the_library(tmp_path: Path) -> None:
    from mcap.writer import CompressionType
    from mcap.writer import Writer as McapWriter

    from marslgpr_data.bags.types import serialize, typestore

    path = tmp_path / "bare.mcap"
    store = typestore(2)
    msgdef = "int32 data\n"
    with path.open("wb") as f:
        writer = McapWriter(f, compression=CompressionType.NONE, repeat_channels=False, repeat_schemas=False)
        writer.start(profile="ros2")
        schema = writer.register_schema("std_msgs/msg/Int32", "ros2msg", msgdef.encode())
        channel = writer.register_channel("/a", "cdr", schema)
        for i in range(3):
            data = bytes(serialize(store.types["std_msgs/msg/Int32"](data=i), "std_msgs/msg/Int32", 2))
            writer.add_message(channel, 10 + i, data, 10 + i)
        writer.finish()
    fast, plain, _, _, how = _both([path], ["/a"])
    assert how.startswith("library (the summary does not define"), how
    assert len(fast) == len(plain) == 3


@pytest.mark.parametrize("damage", ["lz4 payload", "offset past the chunk"])
def test_a_damaged_chunk_is_given_up_never_an_unexpected_error(
    worlds: dict[bool, Path], tmp_path: Path, damage: str
) -> None:
    case = "ros1-lz4" if damage == "lz4 payload" else "ros1"
    home, bag = _sequence(worlds, case, tmp_path)
    with BagReader([bag]) as reader:
        pristine = [(m.topic, m.log_ns, bytes(m.data)) for m in reader.raw_messages(WANTED)]
    data = bytearray(bag.read_bytes())
    at = _ros1_first_index_data(bag)
    if damage == "lz4 payload":
        data[at - 100] ^= 0xFF  # near the end of the first chunk's compressed data
    else:
        _, first, _ = parse_record(data, at)
        struct.pack_into("<I", data, first + 8, 0x7FFF_FFFF)  # the first entry's offset
    bag.write_bytes(bytes(data))
    with BagReader([bag]) as reader, pytest.raises(IndexUnusable):
        list(reader.raw_messages(WANTED))
    (result,) = convert(home, tmp_path / "out")
    if result.status == "failed":  # the library's clear error
        assert "unexpected" not in result.message and str(bag) in result.message, result.message
    else:  # the library read it: what it gives is what the file holds
        assert result.reader.startswith("library (the index was given up"), result.reader
    assert pristine


def test_validate_reads_a_touched_bag_again_through_the_library_when_its_index_fails(
    worlds: dict[bool, Path], tmp_path: Path
) -> None:
    from marslgpr_data.convert.identity import recorded_rereader
    from marslgpr_data.h5.validate import validate_file

    home, bag = _sequence(worlds, "ros1", tmp_path)
    (result,) = convert(home, tmp_path / "h5")
    data = bytearray(bag.read_bytes())
    size_field = data.rfind(b"size=", 0, _ros1_first_index_data(bag)) + 5
    struct.pack_into("<I", data, size_field, struct.unpack_from("<I", data, size_field)[0] + 1)
    bag.write_bytes(bytes(data))  # same size, a new time, the same records: an index the fast path gives up
    assert validate_file(result.output, reread_of=recorded_rereader) == []
    (again,) = convert(home, tmp_path / "h5")
    assert again.status == "skipped"


@given(
    st.lists(st.tuples(st.sampled_from(["/a", "/b"]), st.integers(0, 2**40), st.binary(max_size=20)), max_size=30),
    st.lists(st.integers(0, 30), max_size=5),
)
def test_the_read_digest_does_not_depend_on_where_batches_end(messages: list, cuts: list[int]) -> None:
    raw = [RawMessage(topic, "std_msgs/msg/Int32", False, t, data) for topic, t, data in messages]
    whole, parts = ReadDigest(), ReadDigest()
    whole.add(raw)
    edges = [0, *sorted(c for c in cuts if c <= len(raw)), len(raw)]
    for lo, hi in itertools.pairwise(edges):
        parts.add(raw[lo:hi])
    assert whole.hexdigest() == parts.hexdigest()
    if raw:  # and it sees every field: another time, another length
        other = ReadDigest()
        other.add([raw[0]._replace(log_ns=raw[0].log_ns + 1), *raw[1:]])
        assert other.hexdigest() != whole.hexdigest()


def test_the_files_of_a_rosbag2_directory_come_from_its_metadata() -> None:
    from marslgpr_data.bags.reader import _listed_files

    metadata = """rosbag2_bagfile_information:
  version: 9
  relative_file_paths:
  - seq_0.mcap
  # split by size
  - 'seq_1.mcap'  # the second
  starting_time:
    nanoseconds_since_epoch: 1
  files:
  - path: seq_0.mcap
"""
    assert _listed_files(metadata) == ["seq_0.mcap", "seq_1.mcap"]
    assert _listed_files("rosbag2_bagfile_information:\n  relative_file_paths: [a.mcap]\n") == []


@pytest.mark.parametrize("order", ["sorted by name", "reverse"])
def test_chunk_infos_in_another_writers_field_order_are_read(
    worlds: dict[bool, Path], tmp_path: Path, order: str
) -> None:
    """The index section's chunk-info records with their header fields sorted by name (as ROS's
    C++ writer writes them: read by the quick path too) or in reverse order (parsed field by
    field) give the same chunks and messages."""
    from marslgpr_data.bags.ros1_records import header_fields, usual_chunk_info

    _, bag = _sequence(worlds, "ros1", tmp_path)
    data = bytearray(bag.read_bytes())
    header, _, _ = parse_record(data, 13)
    at = int.from_bytes(header["index_pos"], "little")
    resorted = 0
    while at < len(data):
        head, start, end = parse_record(data, at)
        if head["op"] == b"\x06":
            before = usual_chunk_info(bytes(data), at)
            assert before is not None
            fields = header_fields(memoryview(data)[at + 4 : start - 4])
            data[at + 4 : start - 4] = b"".join(
                struct.pack("<I", len(name) + 1 + len(value)) + name.encode() + b"=" + value
                for name, value in sorted(fields.items(), reverse=order == "reverse")
            )
            assert usual_chunk_info(bytes(data), at) == (before if order == "sorted by name" else None)
            resorted += 1
        at = end
    bag.write_bytes(bytes(data))
    fast, plain, fast_digest, plain_digest, path = _both([bag], WANTED)
    assert resorted > 5 and path == "index" and fast == plain and fast_digest == plain_digest


def test_index_records_in_another_writers_field_order_are_parsed(monkeypatch: pytest.MonkeyPatch) -> None:
    """rosbags writes op, ver, conn, count; ROS's C++ writer sorts the fields by name (conn,
    count, op, ver): both are read by the quick path, and any other order by the generic parser,
    the same."""
    from marslgpr_data.bags import ros1_records
    from marslgpr_data.bags.ros1_records import ChunkInfo, index_entries

    def field(name: str, value: bytes) -> bytes:
        return struct.pack("<I", len(name) + 1 + len(value)) + name.encode() + b"=" + value

    entries = struct.pack("<III", 5, 6, 100) + struct.pack("<III", 5, 7, 200)
    u32 = lambda v: struct.pack("<I", v)  # noqa: E731
    orders = [("op", "ver", "conn", "count"), ("conn", "count", "op", "ver"), ("ver", "op", "count", "conn")]
    values = {"op": b"\x04", "ver": u32(1), "conn": u32(3), "count": u32(2)}
    parsed, slow = [], []
    parse = ros1_records.parse_record
    monkeypatch.setattr(ros1_records, "parse_record", lambda *args: slow.append(args[1]) or parse(*args))
    for order in orders:
        header = b"".join(field(name, values[name]) for name in order)
        block = struct.pack("<I", len(header)) + header + struct.pack("<I", len(entries)) + entries
        before = len(slow)
        parsed.append((index_entries(ChunkInfo(0, 0, {3: 2}), block), len(slow) - before))
    expected = [(3, 5_000_000_006, 100), (3, 5_000_000_007, 200)]
    assert parsed == [(expected, 0), (expected, 0), (expected, 1)]  # the third order alone is parsed


@pytest.mark.parametrize("order", ["op, conn, time", "conn, op, time", "time, op, conn"])
def test_a_message_record_is_read_quickly_in_either_writers_order(order: str, monkeypatch: pytest.MonkeyPatch) -> None:
    """``message_data`` (the path of compressed chunks) takes the rosbags library's and the C++
    writer's field order without the field parser, any other order with it, to the same data."""
    from marslgpr_data.bags import ros1_records

    fields = {
        "op": b"\x04\x00\x00\x00op=\x02",
        "conn": b"\x09\x00\x00\x00conn=" + struct.pack("<I", 5),
        "time": b"\x0d\x00\x00\x00time=" + struct.pack("<II", 1, 7),
    }
    header = b"".join(fields[name] for name in order.split(", "))
    record = struct.pack("<I", len(header)) + header + struct.pack("<I", 3) + b"abc"
    slow: list[int] = []
    parse = ros1_records.parse_record
    monkeypatch.setattr(ros1_records, "parse_record", lambda *args: slow.append(args[1]) or parse(*args))
    assert ros1_records.message_data(b"xx" + record, 0, 2, 5, 1_000_000_007) == b"abc"
    assert slow == ([2] if order == "time, op, conn" else [])
    with pytest.raises(IndexUnusable, match="not the one the index names"):
        ros1_records.message_data(b"xx" + record, 0, 2, 6, 1_000_000_007)
