"""Damaged bags: lost messages are never silent, chunk CRCs are checked, and the fuzz loop.

Bytes are flipped, zeroed and cut in real bags written by the synthetic world (and, for a
recorder that writes no CRCs, by rosbags' own MCAP writer).
"""

from __future__ import annotations

import shutil
import sqlite3
from pathlib import Path

import numpy as np
import pytest
from rosbags.rosbag2 import Reader as Ros2Reader
from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2 import Writer as Ros2Writer

from marslgpr_data.bags import BagFormat
from marslgpr_data.cli import main
from marslgpr_data.convert import convert
from marslgpr_data.h5 import open_sequence
from marslgpr_data.synth import SynthConfig, synthesize

from . import fuzzing
from .helpers import load_manifest


@pytest.fixture(scope="module")
def pristine(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, str]:
    root = tmp_path_factory.mktemp("corrupt") / "raw"
    synthesize(root, sequences=1, sites=["wash"], formats=list(BagFormat), config=SynthConfig(duration_s=20.0), seed=5)
    return root, load_manifest(root)["sequences"][0]["name"]


def _one_format(pristine: tuple[Path, str], fmt: BagFormat, tmp_path: Path) -> tuple[Path, Path]:
    """A copy of the sequence with only one bag format: (sequence directory, bag path)."""
    root, name = pristine
    home = tmp_path / "raw" / name
    home.mkdir(parents=True)
    shutil.copytree(root / name / fmt.value, home / fmt.value)
    shutil.copy(root / name / f"{name}_poses.txt", home)
    return home, fmt.bag_path(home, name)


def _errors(capsys: pytest.CaptureFixture[str]) -> list[str]:
    return [line for line in capsys.readouterr().err.splitlines() if line.startswith("error: ")]


def _without_crcs(bag: Path) -> None:
    """Rewrite a ROS2 MCAP bag with rosbags' own writer, which stores no chunk CRCs."""
    copy = bag.with_name(bag.name + "-copy")
    with Ros2Reader(bag) as reader, Ros2Writer(copy, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        out = {
            c.id: writer.add_connection(c.topic, c.msgtype, msgdef=c.msgdef.data, rihs01=c.digest)
            for c in reader.connections
        }
        for connection, timestamp, data in reader.messages():
            writer.write(out[connection.id], timestamp, data)
    shutil.rmtree(bag)
    (copy / f"{copy.name}.mcap").rename(copy / f"{bag.name}.mcap")
    meta = (copy / "metadata.yaml").read_text().replace(copy.name, bag.name)
    (copy / "metadata.yaml").write_text(meta)
    copy.rename(bag)


def _damaged_without_crcs(pristine: tuple[Path, str], tmp_path: Path) -> tuple[Path, Path]:
    """An MCAP bag as a recorder without CRCs writes it, with 16 KiB zeroed in its first chunk."""
    home, bag = _one_format(pristine, BagFormat.ROS2_MCAP, tmp_path)
    _without_crcs(bag)
    fuzzing.Damage("zero", 40_000, 16_384).apply(fuzzing.storage_file(bag), np.random.default_rng(0))
    return home, bag


def test_synth_writes_mcap_as_rosbag2_does_chunked_with_crcs(pristine: tuple[Path, str], tmp_path: Path) -> None:
    from mcap.reader import make_reader

    _, bag = _one_format(pristine, BagFormat.ROS2_MCAP, tmp_path)
    with fuzzing.storage_file(bag).open("rb") as f:
        reader = make_reader(f, validate_crcs=True)
        summary = reader.get_summary()
        assert summary is not None and len(summary.chunk_indexes) > 1
        assert sum(1 for _ in reader.iter_messages()) == summary.statistics.message_count
    from mcap.records import Chunk
    from mcap.stream_reader import StreamReader

    with fuzzing.storage_file(bag).open("rb") as f:
        chunks = [r for r in StreamReader(f, emit_chunks=True).records if isinstance(r, Chunk)]
    assert chunks and all(c.uncompressed_crc != 0 for c in chunks)


@pytest.mark.parametrize("seed", range(4))
def test_flipped_bytes_in_a_chunked_mcap_are_caught_by_its_crc_with_checksums(
    pristine: tuple[Path, str], tmp_path: Path, capsys: pytest.CaptureFixture[str], seed: int
) -> None:
    """Flips in the first 4 KiB used to convert with exit 0 and silently different data.
    ``--checksums`` reads every chunk whole, by the library's path, which checks its CRC."""
    home, bag = _one_format(pristine, BagFormat.ROS2_MCAP, tmp_path)
    storage = fuzzing.storage_file(bag)
    (chunk, *_) = fuzzing.mcap_covered(storage)
    rng = np.random.default_rng(seed)
    fuzzing.Damage("flip", max(chunk.start + 8, 200), 4096 - 200).apply(storage, rng)  # inside the first chunk
    assert main(["convert", str(home), str(tmp_path / "h5"), "--checksums"]) == 1
    (line,) = _errors(capsys)
    assert str(bag) in line and "checksum mismatch" in line.lower(), line
    assert not list((tmp_path / "h5").glob("*.h5"))


def test_the_index_reader_checks_the_crc_of_the_compressed_chunks_it_reads_whole(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    raw = tmp_path / "raw"
    config = SynthConfig(duration_s=10.0, compress=True)
    synthesize(raw, sequences=1, sites=["sand"], formats=[BagFormat.ROS2_MCAP], config=config, seed=8)
    (home,) = [p for p in raw.iterdir() if p.is_dir()]
    storage = fuzzing.storage_file(BagFormat.ROS2_MCAP.bag_path(home, home.name))
    (chunk, *_) = fuzzing.mcap_covered(storage, reader="index")
    fuzzing.Damage("flip", chunk.start + 200, 64).apply(storage, np.random.default_rng(0))
    assert main(["convert", str(home), str(tmp_path / "h5")]) == 1
    (line,) = _errors(capsys)
    assert str(storage.parent) in line and ("checksum mismatch" in line.lower() or "decompress" in line.lower()), line


def test_messages_lost_from_a_damaged_bag_are_refused_with_the_counts(
    pristine: tuple[Path, str], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """A zeroed region in an MCAP without CRCs: the reader stops early without an error."""
    home, bag = _damaged_without_crcs(pristine, tmp_path)
    assert main(["convert", str(home), str(tmp_path / "h5")]) == 1
    (line,) = _errors(capsys)
    assert str(bag) in line and "the bag is damaged" in line and "--allow-partial" in line, line
    assert "gpr (/gpr/traces): read " in line and "messages the bag declares" in line, line
    assert not list((tmp_path / "h5").glob("*.h5"))


def test_allow_partial_converts_what_can_be_read_and_records_the_loss(
    pristine: tuple[Path, str], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    home, _ = _damaged_without_crcs(pristine, tmp_path)
    assert main(["convert", str(home), str(tmp_path / "h5"), "--allow-partial"]) == 0
    (warning,) = [w for w in capsys.readouterr().err.splitlines() if "gpr (/gpr/traces): read " in w]
    assert warning.startswith("warning: ") and "messages the bag declares" in warning
    (output,) = (tmp_path / "h5").glob("*.h5")
    with open_sequence(output) as f:
        warnings = f.attrs["warnings"]
        gpr_messages = f.length("gpr/messages/stamps")
    lost = [w for w in warnings if w.startswith("gpr (/gpr/traces): read ")]
    assert len(lost) == 1, warnings
    read, declared = (int(n) for n in lost[0].split("read ")[1].split(" messages")[0].split(" of the "))
    assert read == gpr_messages < declared


def test_rows_missing_from_a_sqlite_bag_are_refused(
    pristine: tuple[Path, str], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    home, bag = _one_format(pristine, BagFormat.ROS2_SQLITE, tmp_path)
    with sqlite3.connect(fuzzing.storage_file(bag)) as db:
        (imu,) = db.execute("SELECT id FROM topics WHERE name = '/zed2i/zed_node/imu/data'").fetchone()
        db.execute("DELETE FROM messages WHERE topic_id = ? AND id % 10 = 0", (imu,))
    assert main(["convert", str(home), str(tmp_path / "h5")]) == 1
    (line,) = _errors(capsys)
    assert "imu (/zed2i/zed_node/imu/data): read " in line and "the bag is damaged" in line, line


@pytest.mark.parametrize("fmt", list(BagFormat), ids=str)
def test_fuzz_damaged_bags_end_in_a_clean_outcome(pristine: tuple[Path, str], tmp_path: Path, fmt: BagFormat) -> None:
    """The fuzz loop of benchmarks/bench_fuzz.py, on a few variants: never a defect."""
    home, bag = _one_format(pristine, fmt, tmp_path)
    storage = fuzzing.storage_file(bag)
    clean = storage.read_bytes()
    (result,) = convert(home, tmp_path / "pristine", checksums=False)
    reference = fuzzing.arrays_of(result.output)
    rng = np.random.default_rng(list(BagFormat).index(fmt))
    for _ in range(8):
        storage.write_bytes(clean)
        damage = fuzzing.random_damage(len(clean), rng)
        damage.apply(storage, rng)
        kind, message = fuzzing.classify(home, tmp_path / "out", reference, storage, damage)
        assert kind not in fuzzing.DEFECTS, (damage, kind, message)
        if kind == "error":
            assert "\n" not in message and str(home) in message, message
