"""The file explains itself and records how it was made, in one typed place (h5.attributes).

A stranger with only h5py reads a title, a description, the sample interval of the traces and
the units of the wheel positions; sources are recorded relative to one root; the parameters
and the platform rebuild from the file; a touched source with the same content is no change.
"""

from __future__ import annotations

import dataclasses
import json
import os
import shutil
from pathlib import Path

import h5py
import pytest

from marslgpr_data.checksums import sha256
from marslgpr_data.cli import main
from marslgpr_data.convert import ConvertParams, ConvertStatus, convert
from marslgpr_data.convert.identity import recorded_rereader
from marslgpr_data.errors import ConfigError, DataError, MarsLGPRError, ParameterError
from marslgpr_data.h5 import open_sequence
from marslgpr_data.h5.attributes import GROUP_DESCRIPTIONS, ROOT_ATTRIBUTES, Provenance
from marslgpr_data.h5.validate import sidecar, validate_file, write_checksum
from marslgpr_data.platform import HUSKY, Platform
from marslgpr_data.synth import SynthConfig, synthesize

WIDE = dataclasses.replace(HUSKY, wheel_radius=0.17, wheel_separation=0.56)


@pytest.fixture(scope="module")
def converted(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """(raw root, converted file) of one 12 s sequence converted with a non-default platform."""
    raw = tmp_path_factory.mktemp("attrs") / "raw"
    synthesize(raw, sequences=1, sites=["wash"], config=SynthConfig(duration_s=12.0), seed=3)
    dest = tmp_path_factory.mktemp("attrs-h5")
    (result,) = convert(raw, dest, params=ConvertParams(stack=2, platform=WIDE))
    assert result.status is ConvertStatus.CONVERTED, result.message
    return raw, result.output


def _copy_world(converted: tuple[Path, Path], tmp_path: Path) -> tuple[Path, Path]:
    raw = converted[0]
    shutil.copytree(raw, tmp_path / "raw", copy_function=shutil.copy2)
    (result,) = convert(tmp_path / "raw", tmp_path / "h5")
    return tmp_path / "raw", result.output


def test_a_stranger_with_h5py_reads_what_the_file_is(converted: tuple[Path, Path]) -> None:
    _, output = converted
    with h5py.File(output, "r") as f:
        assert set(ROOT_ATTRIBUTES) == set(f.attrs)
        assert "sequence" in f.attrs["title"] and "marslgpr" in f.attrs["title"]
        assert "docs/format.md" in f.attrs["format_document"]
        assert "umfieldrobotics.github.io/marslgpr" in f.attrs["paper"]
        assert "200 samples" in f.attrs["description"] and "0.1 ns" in f.attrs["description"]
        traces = f["gpr/traces"].attrs
        assert traces["units"] == "mV"
        assert traces["sample_interval_ns"] == pytest.approx(0.1)
        assert traces["samples_per_trace"] == 200
        assert traces["centre_frequency_mhz"] == pytest.approx(500.0)
        assert traces["time_window_ns"] == pytest.approx(20.0)
        wheels = f["wheels/position"].attrs
        assert wheels["units"] == "rad" and wheels["wheel_radius_m"] == pytest.approx(0.17)
        for group, description in GROUP_DESCRIPTIONS.items():
            assert f[group].attrs["description"] == description


def test_sources_are_relative_to_one_recorded_root(converted: tuple[Path, Path]) -> None:
    raw, output = converted
    with open_sequence(output) as f:
        made = f.provenance
    assert Path(made.source_root) == raw.resolve() / made.sequence
    assert made.sources and all(not Path(s.path).is_absolute() for s in made.sources)
    assert {s.location(made.source_root).resolve() for s in made.sources} == {
        p.resolve() for p in (raw / made.sequence).rglob("*") if p.suffix in (".bag", ".txt")
    }
    # By default a bag is read in part and not hashed; the pose file, read whole, is.
    for source in made.sources:
        bag = source.path.endswith(".bag")
        assert source.partial == bag and (source.sha256 is None) == bag, source
    assert made.reader == "index" and made.read_digest is not None and len(made.read_digest) == 64


def test_parameters_and_platform_rebuild_from_the_file(converted: tuple[Path, Path]) -> None:
    _, output = converted
    with open_sequence(output) as f:
        assert f.platform == WIDE
        assert ConvertParams.from_dict(f.attrs["parameters"]) == ConvertParams(stack=2, platform=WIDE)
    assert Platform.from_dict(HUSKY.to_dict()) == HUSKY
    assert ConvertParams.from_dict(ConvertParams().to_dict()) == ConvertParams()
    with pytest.raises(ConfigError, match="wheel_diameter"):
        Platform.from_dict({"wheel_diameter": 0.33})
    with pytest.raises(ConfigError, match="stak"):
        ConvertParams.from_dict({"stak": 3})
    for bad in ({"stack": "3"}, {"stack": 2.5}, {"platform": [1]}, {"stack": 0}, {"keep_raw": 1}):
        with pytest.raises(ConfigError):
            ConvertParams.from_dict(bad)
    for bad in ({"gpr_samples": 200}, {"gpr_lever_arm": [0.1, 0.2, 0.3]}, {"wheel_radius": "0.2"}):
        with pytest.raises(ConfigError, match=next(iter(bad))):
            Platform.from_dict(bad)
    assert Platform.from_dict({"wheel_radius": 1}).wheel_radius == 1.0


@pytest.mark.parametrize(
    ("kwargs", "parameter"),
    [
        ({"stack": 0}, "stack"),
        ({"gpr_bound_mv": -1.0}, "gpr_bound_mv"),
        ({"platform": dataclasses.replace(HUSKY, wheel_radius=0.0)}, "wheel_radius"),
        ({"max_reference_gap_s": 0.0}, "max_reference_gap_s"),
    ],
)
def test_bad_parameters_are_the_packages_errors_naming_the_parameter(kwargs: dict, parameter: str) -> None:
    with pytest.raises(MarsLGPRError) as caught:
        ConvertParams(**kwargs)
    assert isinstance(caught.value, ParameterError) and caught.value.parameter == parameter
    assert str(caught.value).startswith(f"{parameter} ") and "--" not in str(caught.value)


def _flip_in_first_gpr_record(bag: Path) -> None:
    """Change one sample of the bag's first GPR message, keeping its size and time."""
    from rosbags.highlevel import AnyReader

    with AnyReader([bag]) as reader:
        connections = [c for c in reader.connections if c.topic == "/gpr/traces"]
        _, _, raw = next(reader.messages(connections=connections))
    stat = bag.stat()
    data = bytearray(bag.read_bytes())
    at = data.find(bytes(raw))
    assert at > 0
    data[at + len(raw) - 2] ^= 0x01
    bag.write_bytes(bytes(data))
    os.utime(bag, ns=(stat.st_atime_ns, stat.st_mtime_ns))


def test_a_touched_bag_with_the_same_records_is_not_a_change(converted: tuple[Path, Path], tmp_path: Path) -> None:
    """By default a bag is identified by the records read: a touch alone is not a change,
    a changed record read is, in validate and in a re-run of convert alike."""
    raw, output = _copy_world(converted, tmp_path)
    with open_sequence(output) as f:
        made = f.provenance
    (bag_source,) = [s for s in made.sources if s.partial]
    bag = bag_source.location(made.source_root)
    os.utime(bag, ns=(bag_source.mtime_ns + 10**9, bag_source.mtime_ns + 10**9))
    assert validate_file(output, reread_of=recorded_rereader) == []
    assert main(["validate", str(output.parent)]) == 0
    (again,) = convert(raw, output.parent)
    assert again.status is ConvertStatus.SKIPPED
    _flip_in_first_gpr_record(bag)
    (problem,) = validate_file(output, reread_of=recorded_rereader)
    assert "the records the conversion read changed" in problem and str(bag) in problem
    (again,) = convert(raw, output.parent)
    assert again.status is ConvertStatus.CONVERTED


def test_with_checksums_a_touched_source_is_compared_by_sha256(converted: tuple[Path, Path], tmp_path: Path) -> None:
    raw = converted[0]
    shutil.copytree(raw, tmp_path / "raw", copy_function=shutil.copy2)
    (result,) = convert(tmp_path / "raw", tmp_path / "h5", checksums=True)
    output = result.output
    with open_sequence(output) as f:
        made = f.provenance
    assert made.checksums and made.reader == "library"
    assert all(s.sha256 is not None and len(s.sha256) == 64 for s in made.sources)
    bag = made.sources[0].location(made.source_root)
    os.utime(bag, ns=(made.sources[0].mtime_ns + 10**9, made.sources[0].mtime_ns + 10**9))
    assert validate_file(output, deep=True) == validate_file(output) == []
    (again,) = convert(tmp_path / "raw", output.parent, checksums=True)
    assert again.status is ConvertStatus.SKIPPED
    with bag.open("r+b") as f:  # same size and time, other bytes: only the sha256 sees it
        f.seek(100)
        byte = f.read(1)
        f.seek(100)
        f.write(bytes([byte[0] ^ 0xFF]))
    os.utime(bag, ns=(made.sources[0].mtime_ns, made.sources[0].mtime_ns))
    (problem,) = validate_file(output, deep=True)
    assert "content changed" in problem and str(bag) in problem


def test_without_a_way_to_read_it_again_a_touched_bag_is_reported(converted: tuple[Path, Path], tmp_path: Path) -> None:
    _, output = _copy_world(converted, tmp_path)
    with open_sequence(output) as f:
        made = f.provenance
    (bag_source,) = [s for s in made.sources if s.partial]
    assert bag_source.sha256 is None
    bag = bag_source.location(made.source_root)
    os.utime(bag, ns=(bag_source.mtime_ns + 10**9, bag_source.mtime_ns + 10**9))
    (problem,) = validate_file(output, deep=True)  # no reread_of: h5 alone cannot read a bag
    assert str(bag) in problem and "no sha256 was recorded" in problem


@pytest.mark.parametrize(
    ("files", "root"),
    [
        (["a/x.bag"], "a"),
        (["a/x_0.bag", "a/x_1.bag", "a/x_poses.txt"], "a"),
        (["a/ros1/x.bag", "a/x_poses.txt"], "a"),
        (["a/ros2/x/metadata.yaml", "a/ros2/x/x.mcap", "b/x_poses.txt"], ""),
    ],
)
def test_the_source_root_is_the_deepest_common_directory(tmp_path: Path, files: list[str], root: str) -> None:
    paths = [tmp_path / f for f in files]
    for path in paths:
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(b"x")
    assert Provenance.root_of(paths) == (tmp_path / root).resolve()


def test_files_from_before_the_source_root_still_validate_and_skip(
    converted: tuple[Path, Path], tmp_path: Path
) -> None:
    """Files written before ``source_root`` existed hold absolute paths and no root."""
    raw, output = _copy_world(converted, tmp_path)
    with open_sequence(output) as f:
        made = f.provenance
    old_style = [{**s.to_dict(), "path": str(s.location(made.source_root).resolve())} for s in made.sources]
    with h5py.File(output, "r+") as f:
        del f.attrs["source_root"]
        f.attrs["sources"] = json.dumps(old_style)

    write_checksum(output, sha256(output))
    assert sidecar(output).is_file()
    assert validate_file(output, deep=True) == []
    (again,) = convert(raw, output.parent)
    assert again.status is ConvertStatus.SKIPPED, again.message


def test_a_corrupt_platform_is_named_once(converted: tuple[Path, Path], tmp_path: Path) -> None:
    copy = tmp_path / "copy.h5"
    shutil.copy2(converted[1], copy)
    with h5py.File(copy, "r+") as f:
        parameters = json.loads(f.attrs["parameters"])
        parameters["platform"] = [1, 2]
        f.attrs["parameters"] = json.dumps(parameters)
    with open_sequence(copy) as f, pytest.raises(DataError) as caught:
        _ = f.platform
    assert str(caught.value).count(str(copy)) == 1 and "parameters is corrupt" in str(caught.value)


def test_a_corrupt_provenance_is_a_data_error_naming_the_attribute(tmp_path: Path) -> None:
    attrs = {"dataset": "x", "sequence": "s", "sources": "not a list", "parameters": {}, "topics": {}}
    with pytest.raises(DataError, match="attribute sources"):
        Provenance.from_attrs(attrs, tmp_path / "f.h5")
    with pytest.raises(DataError, match="attribute parameters is corrupt"):
        Provenance.from_attrs({**attrs, "sources": [], "parameters": []}, tmp_path / "f.h5")


@pytest.mark.parametrize(
    ("content", "said"),
    [
        (b"hello, this is text\n", "not an HDF5 file (a text file)"),
        (b"", "not an HDF5 file (an empty file)"),
        (b"#ROSBAG V2.0\n" + bytes(range(256)), "a ROS1 bag"),
        (b"\x89MCAP0\r\n" + bytes(200), "an MCAP file"),
    ],
)
def test_opening_what_is_not_a_sequence_file_says_what_it_is(tmp_path: Path, content: bytes, said: str) -> None:
    path = tmp_path / "thing.h5"
    path.write_bytes(content)
    with pytest.raises(DataError) as caught:
        open_sequence(path)
    assert said in str(caught.value) and str(path) in str(caught.value)
    assert "\n" not in str(caught.value)


def test_opening_a_directory_says_it_is_one(tmp_path: Path) -> None:
    with pytest.raises(DataError, match="a directory, not a sequence file"):
        open_sequence(tmp_path)


def test_docs_format_lists_every_root_attribute() -> None:
    doc = (Path(__file__).resolve().parents[1] / "docs" / "format.md").read_text()
    table = doc[doc.index("## Root attributes") : doc.index("## How the GPR datasets relate")]
    listed = {line.split("|")[1].strip().strip("`") for line in table.splitlines() if line.startswith("| `")}
    assert listed == set(ROOT_ATTRIBUTES)
