"""One synthetic world written as ROS1 bags and as CMU-GPR folders converts to the same data.

The bag's traces are float32 mV; the CSV's are int16 counts of a +-50 mV range, so the traces
agree to half a count (50 / 32767 / 2 mV). The stamps agree to the CSV's nanoseconds, the
reference positions exactly (the total station file holds the pose file's positions), and
``SequenceDataset`` yields the same windows from both. What differs by design: a total station
has no orientation, so the CMU-GPR file's heading comes from the IMU (``heading_source``).
"""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest

from marslgpr_data import SequenceDataset
from marslgpr_data.convert import ConvertParams, ConvertStatus, convert
from marslgpr_data.h5 import open_sequence
from marslgpr_data.synth import SynthConfig, synthesize

HALF_COUNT_MV = 50 / 32767 / 2


@pytest.fixture(scope="module")
def world(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path, Path]:
    root = tmp_path_factory.mktemp("layouts")
    raw = root / "raw"
    synthesize(raw, sequences=2, formats=["ros1", "cmu-gpr"], config=SynthConfig(duration_s=30.0), seed=3)
    bags, csv = root / "h5-bag", root / "h5-cmu"
    for dest, fmt, params in ((bags, "ros1", None), (csv, "cmu-gpr", ConvertParams(stack=3))):
        results = convert(raw, dest, fmt=fmt, params=params)
        assert [r.status for r in results] == [ConvertStatus.CONVERTED] * 2, [r.message for r in results]
    return raw, bags, csv


def test_the_two_files_agree(world: tuple[Path, Path, Path]) -> None:
    _, bags, csv = world
    for path in sorted(bags.glob("*.h5")):
        with open_sequence(path) as a, open_sequence(csv / path.name) as b:
            assert a.provenance.source_format == "ros1" and b.provenance.source_format == "cmu-gpr"
            np.testing.assert_allclose(b.read("gpr/raw/stamps"), a.read("gpr/raw/stamps"), atol=1e-6, rtol=0)
            np.testing.assert_allclose(b.read("gpr/stamps"), a.read("gpr/stamps"), atol=1e-6, rtol=0)
            np.testing.assert_array_equal(b.read("gpr/raw/reason"), a.read("gpr/raw/reason"))
            np.testing.assert_allclose(b.read("gpr/traces"), a.read("gpr/traces"), atol=HALF_COUNT_MV, rtol=0)
            np.testing.assert_allclose(b.read("reference/position"), a.read("reference/position"), atol=1e-6)
            np.testing.assert_array_equal(b.read("aligned/valid"), a.read("aligned/valid"))
            np.testing.assert_allclose(b.read("aligned/wheel_distance"), a.read("aligned/wheel_distance"), atol=1e-6)
            # The heading: the reference's orientation in one, the IMU's yaw turned into its frame in the other.
            assert (a.provenance.heading_source, b.provenance.heading_source) == ("reference", "imu")
            np.testing.assert_allclose(b.read("aligned/yaw"), a.read("aligned/yaw"), atol=0.05)
            assert b.streams == ("gpr", "imu", "wheels", "reference") and not b.has("reference/orientation")
            assert b.provenance.gpr["measured"] == ["samples", "trigger_period_s"]
            assert b.sensor.trigger_period_s == pytest.approx(a.sensor.trigger_period_s, rel=0.01)


def test_the_dataset_yields_the_same_windows_from_both(world: tuple[Path, Path, Path]) -> None:
    _, bags, csv = world
    a, b = SequenceDataset(bags, filters=None), SequenceDataset(csv, filters=None)
    assert len(a) == len(b) > 0 and a.sequences == b.sequences
    for i in range(0, len(a), 7):
        x, y = a[i], b[i]
        assert (x["sequence"], x["index"]) == (y["sequence"], y["index"])
        np.testing.assert_array_equal(x["stamps"], y["stamps"])
        np.testing.assert_allclose(y["bscan"], x["bscan"], atol=HALF_COUNT_MV, rtol=0)
        assert float(y["displacement"]) == pytest.approx(float(x["displacement"]), abs=2e-3)
        assert float(y["wheel_displacement"]) == pytest.approx(float(x["wheel_displacement"]), abs=1e-6)


def test_the_zip_converts_to_the_same_file_as_the_folder(world: tuple[Path, Path, Path], tmp_path: Path) -> None:
    raw, _, csv = world
    (result, _) = convert(raw, tmp_path, fmt="cmu-gpr-zip", params=ConvertParams(stack=3))
    assert result.status is ConvertStatus.CONVERTED, result.message
    with open_sequence(result.output) as z, open_sequence(csv / result.output.name) as f:
        assert z.provenance.source_format == "cmu-gpr-zip" and len(z.provenance.sources) == 1
        for name in f.datasets():
            np.testing.assert_array_equal(z.read(name), f.read(name), err_msg=name)


def test_cmu_gpr_sequences_take_the_papers_splits_from_the_shipped_manifest(
    world: tuple[Path, Path, Path], tmp_path: Path
) -> None:
    """Laid out as a download leaves them (``A.N/<archive>.zip`` or its extracted folder)."""
    raw, _, _ = world
    first = sorted(p for p in raw.iterdir() if p.is_dir())[0]
    for k in range(11):
        home = tmp_path / "cmu" / f"A.{k}"
        home.mkdir(parents=True)
        if k % 2:
            shutil.copy(next(first.glob("*-cmu-gpr.zip")), home / f"16130{k}-0-gates_g-cmu-gpr.zip")
        else:
            shutil.copytree(first / "cmu-gpr", home / f"16130{k}-0-nsh_b-cmu-gpr")
    results = convert(tmp_path / "cmu", tmp_path / "h5", checksums=False)
    assert sorted(r.name for r in results if r.status is ConvertStatus.CONVERTED) == sorted(f"A.{k}" for k in range(11))
    with open_sequence(tmp_path / "h5" / "A.3.h5") as f:
        assert (f.provenance.dataset, f.split) == ("cmu-gpr", "test")
    assert sorted(SequenceDataset(tmp_path / "h5", split="test").sequences) == ["A.1", "A.3", "A.7", "A.9"]
    assert SequenceDataset(tmp_path / "h5", split="test").samples == 200  # the trace length of the file


def test_cmu_gpr_sources_go_through_the_process_pool(world: tuple[Path, Path, Path], tmp_path: Path) -> None:
    """A job naming a CMU-GPR source pickles to a worker like one naming a bag."""
    raw, _, csv = world
    results = convert(raw, tmp_path, fmt="cmu-gpr", params=ConvertParams(stack=3), workers=2)
    assert [r.status for r in results] == [ConvertStatus.CONVERTED] * 2
    for r in results:
        with open_sequence(r.output) as a, open_sequence(csv / r.output.name) as b:
            np.testing.assert_array_equal(a.read("gpr/traces"), b.read("gpr/traces"))


def test_a_file_of_positions_only_is_drawn(world: tuple[Path, Path, Path], tmp_path: Path) -> None:
    pytest.importorskip("matplotlib")
    from marslgpr_data.datasets.plot import plot_sequence

    _, _, csv = world
    fig = plot_sequence(sorted(csv.glob("*.h5"))[0], tmp_path / "cmu.png")
    assert (tmp_path / "cmu.png").stat().st_size > 10_000 and fig.axes


def _one_sequence(raw: Path) -> Path:
    return sorted(p for p in raw.iterdir() if p.is_dir())[0]


def test_cmu_gpr_logs_are_named_by_their_directory_only_when_alone_there(
    world: tuple[Path, Path, Path], tmp_path: Path
) -> None:
    raw, _, _ = world
    first = _one_sequence(raw)
    from marslgpr_data.convert import find_sequences
    from marslgpr_data.topics import load_topics

    flat = tmp_path / "flat"  # two archives side by side: each is its own sequence
    flat.mkdir()
    for stem in ("1613063428-0-gates_g-cmu-gpr", "1613063708-0-gates_g-cmu-gpr"):
        shutil.copy(next(first.glob("*-cmu-gpr.zip")), flat / f"{stem}.zip")
    assert [s.name for s in find_sequences(flat, load_topics())] == [
        "1613063428-0-gates_g-cmu-gpr",
        "1613063708-0-gates_g-cmu-gpr",
    ]
    # An extracted folder given as SRC is the sequence of the directory it lies in, like its zip.
    (seq,) = find_sequences(first / "cmu-gpr", load_topics())
    assert seq.name == first.name


def test_a_damaged_archive_fails_its_own_sequence_and_no_other(world: tuple[Path, Path, Path], tmp_path: Path) -> None:
    raw, _, _ = world
    first = _one_sequence(raw)
    src = tmp_path / "src"
    shutil.copytree(first / "ros1", src / first.name / "ros1")
    shutil.copy(first / f"{first.name}_poses.txt", src / first.name)
    broken = src / "A.4" / "1613064646-0-gates_g-cmu-gpr.zip"
    broken.parent.mkdir()
    broken.write_bytes(next(first.glob("*-cmu-gpr.zip")).read_bytes()[:5000])  # a download cut short
    results = {r.name: r for r in convert(src, tmp_path / "h5", checksums=False)}
    assert results[first.name].status is ConvertStatus.CONVERTED
    assert results["A.4"].status is ConvertStatus.FAILED and str(broken) in results["A.4"].message
    assert "\n" not in results["A.4"].message


def test_a_named_description_picks_the_logs_of_its_kind(world: tuple[Path, Path, Path], tmp_path: Path) -> None:
    raw, _, _ = world
    first = _one_sequence(raw)
    (result,) = convert(raw, tmp_path / "h5", dataset="cmu-gpr", sequences=[first.name], checksums=False)
    assert result.status is ConvertStatus.CONVERTED, result.message
    with open_sequence(result.output) as f:
        assert f.provenance.source_format == "cmu-gpr" and f.provenance.topics["name"] == "cmu-gpr"


def test_asking_for_the_descriptions_own_stack_is_the_same_conversion(
    world: tuple[Path, Path, Path], tmp_path: Path
) -> None:
    raw, _, _ = world
    first = _one_sequence(raw)
    runs = [
        convert(raw, tmp_path, fmt="cmu-gpr", sequences=[first.name], params=params)[0].status
        for params in (None, ConvertParams(stack=1, gpr_bound_mv=50.0), None, ConvertParams(stack=3))
    ]
    assert runs == ["converted", "skipped", "skipped", "converted"]
