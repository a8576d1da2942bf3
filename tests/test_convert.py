"""Conversion of synthetic bags: same arrays from every format, faithful to the synthetic truth."""

from __future__ import annotations

import shutil
import time
from pathlib import Path

import numpy as np
import pytest

from marslgpr_data.cli import main
from marslgpr_data.convert import convert
from marslgpr_data.convert.gpr import EMPTY, KEPT, OUT_OF_RANGE
from marslgpr_data.h5 import SCHEMA, open_sequence
from marslgpr_data.h5.validate import validate_file

from .helpers import load_manifest, load_truth, strip_mcap_summary

FORMATS = ("ros1", "ros2-mcap", "ros2-sqlite")


def _read_all(path: Path) -> dict[str, np.ndarray]:
    with open_sequence(path) as f:
        return {name: f.read(name) for name in f.datasets()}


@pytest.fixture(scope="module")
def converted(world: Path, tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """The shared world converted once from each format."""
    out = {}
    for fmt in FORMATS:
        dest = tmp_path_factory.mktemp(f"h5-{fmt}")
        results = convert(world, dest, fmt=fmt)
        assert [r.status for r in results] == ["converted", "converted"], [r.message for r in results]
        out[fmt] = dest
    return out


def test_every_format_gives_the_same_arrays(world: Path, converted: dict[str, Path]) -> None:
    for entry in load_manifest(world)["sequences"]:
        name = entry["name"]
        reference = _read_all(converted["ros1"] / f"{name}.h5")
        assert set(reference) == set(SCHEMA)
        for fmt in FORMATS[1:]:
            other = _read_all(converted[fmt] / f"{name}.h5")
            for key, value in reference.items():
                np.testing.assert_array_equal(value, other[key], err_msg=f"{fmt} {key}")


def test_aligned_reference_matches_the_truth_within_the_pose_noise(world: Path, converted: dict[str, Path]) -> None:
    for entry in load_manifest(world)["sequences"]:
        name = entry["name"]
        data = _read_all(converted["ros1"] / f"{name}.h5")
        truth = load_truth(world, name)
        stamps, valid = data["gpr/stamps"], data["aligned/valid"]
        assert valid.mean() > 0.95
        x = np.interp(stamps, truth["stamp"], truth["x"])
        y = np.interp(stamps, truth["stamp"], truth["y"])
        error = np.hypot(data["aligned/position"][valid, 0] - x[valid], data["aligned/position"][valid, 1] - y[valid])
        assert np.sqrt(np.mean(error**2)) < 0.03  # the pose file's centimetre noise
        yaw = np.interp(stamps, truth["stamp"], np.unwrap(truth["yaw"]))
        assert np.abs(np.angle(np.exp(1j * (data["aligned/yaw"][valid] - yaw[valid])))).max() < np.deg2rad(2)
        true_step = np.diff(np.interp(stamps, truth["stamp"], truth["along_track"]), prepend=np.nan)
        ok = np.isfinite(data["aligned/displacement"])
        rmse = np.sqrt(np.mean((data["aligned/displacement"][ok] - true_step[ok]) ** 2))
        assert rmse < 0.01


def test_gpr_cleaning_counts_equal_what_synth_injected(world: Path, converted: dict[str, Path]) -> None:
    for entry in load_manifest(world)["sequences"]:
        name = entry["name"]
        data = _read_all(converted["ros1"] / f"{name}.h5")
        truth = load_truth(world, name)
        with open_sequence(converted["ros1"] / f"{name}.h5") as f:
            counts = f.attrs["counts"]
        kinds, ntraces = truth["gpr_message_kind"], truth["gpr_message_traces"]
        assert counts["gpr_empty_messages"] == (kinds == 1).sum() == (data["gpr/messages/status"] == EMPTY).sum()
        assert counts["gpr_multi_trace_messages"] == (kinds == 2).sum()
        assert counts["gpr_split_traces"] == ntraces[kinds == 2].sum()
        assert counts["gpr_out_of_range_traces"] == truth["gpr_trace_glitch"].sum()
        np.testing.assert_array_equal(data["gpr/raw/reason"] == OUT_OF_RANGE, truth["gpr_trace_glitch"])
        assert counts["gpr_raw_traces"] == truth["gpr_trace_time"].size
        # Split traces get their acquisition time back (to the driver's latency).
        assert np.abs(data["gpr/raw/stamps"] - truth["gpr_trace_time"]).max() < 0.05
        assert np.abs(data["gpr/traces"]).max() <= 50.0
        kept = data["gpr/raw/reason"] == KEPT
        assert data["gpr/stack_count"].sum() == kept.sum()
        assert np.all(data["gpr/stack_count"] <= 3) and np.all(data["gpr/stack_count"] >= 1)
        # Each stacked trace is the mean of its kept raw members.
        for row in (0, len(data["gpr/traces"]) // 2):
            members = data["gpr/raw/traces"][data["gpr/raw/stack"] == row]
            np.testing.assert_allclose(data["gpr/traces"][row], members.mean(axis=0), atol=1e-5)


def test_wheels_and_imu(world: Path, converted: dict[str, Path]) -> None:
    sand = load_manifest(world)["sequences"][0]["name"]
    data = _read_all(converted["ros1"] / f"{sand}.h5")
    truth = load_truth(world, sand)
    with open_sequence(converted["ros1"] / f"{sand}.h5") as f:
        counts = f.attrs["counts"]
    assert counts["imu_duplicate_stamps"] == int(truth["imu_duplicates"])
    assert np.all(np.diff(data["imu/stamps"]) > 0)
    # On sand the encoders run ahead of the truth by the slip.
    wheel = np.abs(np.diff(data["aligned/wheel_distance"])).sum()
    true = np.abs(np.diff(np.interp(data["gpr/stamps"], truth["stamp"], truth["along_track"]))).sum()
    assert wheel / true > 1.2
    omega = np.interp(data["wheels/stamps"], truth["stamp"], truth["omega"])
    v = np.interp(data["wheels/stamps"], truth["stamp"], truth["v"])
    straight = np.abs(omega) < 0.01
    ratio = data["wheels/linear_velocity"][straight & (np.abs(v) > 0.03)] / v[straight & (np.abs(v) > 0.03)]
    assert 1.1 < np.median(ratio) < 1.9


def test_mcap_without_summary_is_read_by_streaming(world: Path, converted: dict[str, Path], tmp_path: Path) -> None:
    name = load_manifest(world)["sequences"][0]["name"]
    seq = tmp_path / "src" / name
    seq.mkdir(parents=True)
    strip_mcap_summary(world / name / "ros2-mcap" / name / f"{name}.mcap", seq / f"{name}.mcap")
    shutil.copy(world / name / f"{name}_poses.txt", seq)
    (result,) = convert(seq, tmp_path / "h5")
    assert result.status == "converted", result.message
    ours = _read_all(tmp_path / "h5" / f"{name}.h5")
    theirs = _read_all(converted["ros2-mcap"] / f"{name}.h5")
    for key in ("gpr/traces", "gpr/stamps", "imu/orientation", "aligned/position"):
        np.testing.assert_array_equal(ours[key], theirs[key])


def test_rerun_is_cheap_and_overwrite_redoes(world: Path, tmp_path: Path) -> None:
    start = time.perf_counter()
    first = convert(world, tmp_path, fmt="ros1")
    first_s = time.perf_counter() - start
    second_s = float("inf")
    for _ in range(3):  # the skip changes nothing, so its best time is its cost without noise
        start = time.perf_counter()
        second = convert(world, tmp_path, fmt="ros1")
        second_s = min(second_s, time.perf_counter() - start)
    assert [r.status for r in first] == ["converted"] * 2
    assert [r.status for r in second] == ["skipped"] * 2
    # A skip opens each output and compares what it records (about 8 ms a sequence here); the
    # conversion of these two short bags, about 0.4 s: a tenth leaves room for a loaded machine.
    assert second_s < 0.1 * first_s, (first_s, second_s)
    assert [r.status for r in convert(world, tmp_path, fmt="ros1", overwrite=True)] == ["converted"] * 2
    # Other parameters mean another output: not skipped.
    from marslgpr_data.convert import ConvertParams

    assert [r.status for r in convert(world, tmp_path, fmt="ros1", params=ConvertParams(stack=2))] == ["converted"] * 2
    assert not list(tmp_path.glob(".*partial"))


def test_validate_detects_a_flipped_byte(
    converted: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    dest = tmp_path / "copy"
    shutil.copytree(converted["ros1"], dest)
    assert main(["validate", str(dest)]) == 0
    target = sorted(dest.glob("*.h5"))[0]
    data = bytearray(target.read_bytes())
    data[len(data) // 2] ^= 0x01
    target.write_bytes(bytes(data))
    assert main(["validate", str(dest)]) == 1
    out = capsys.readouterr().out
    assert f"INVALID {target}" in out and "1 valid, 1 invalid" in out


def test_no_keep_raw_and_info(world: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["convert", str(world), str(tmp_path), "--no-keep-raw", "--format", "ros1"]) == 0
    files = sorted(tmp_path.glob("*.h5"))
    assert len(files) == 2
    with open_sequence(files[0]) as f:
        assert not f.has("gpr/raw/traces") and f.has("gpr/raw/reason")
    assert not validate_file(files[0])
    capsys.readouterr()
    assert main(["info", str(files[0])]) == 0
    out = capsys.readouterr().out
    for word in ("gpr", "imu", "wheels", "reference", "covers", "converted from ros1", "sha256", "not kept"):
        assert word in out


def test_format_doc_documents_every_dataset() -> None:
    doc = (Path(__file__).resolve().parents[1] / "docs" / "format.md").read_text()
    for name, spec in SCHEMA.items():
        assert f"`{name}`" in doc, name
        assert spec.units.split()[0] in doc


def test_a_sequence_no_manifest_lists_converts_skips_and_shows(
    world: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    # No manifest.json beside the bag: no dataset split is known, and the file records none.
    name = load_manifest(world)["sequences"][0]["name"]
    lone = tmp_path / "lone" / name
    shutil.copytree(world / name / "ros1", lone / "ros1")
    shutil.copy(world / name / f"{name}_poses.txt", lone)
    (first,) = convert(lone, tmp_path / "h5")
    (second,) = convert(lone, tmp_path / "h5")
    assert (first.status, second.status) == ("converted", "skipped")
    with open_sequence(first.output) as f:
        assert f.split is None and f.attrs["split"] == ""
    assert main(["info", str(first.output)]) == 0
