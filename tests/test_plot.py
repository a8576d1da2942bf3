"""Pictures of a converted sequence and of one window: panels, PNGs, missing streams, errors."""

from __future__ import annotations

import shutil
import struct
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("matplotlib")

from marslgpr_data.cli import main
from marslgpr_data.datasets.plot import PANELS, SAMPLE_PANELS, plot_sample, plot_sequence
from marslgpr_data.datasets.tracks import dead_reckon, masked_spans, slip_ratio
from marslgpr_data.errors import DataError, ParameterError, UsageError
from marslgpr_data.figures import NEEDS_MATPLOTLIB

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def _first(h5_world: Path) -> Path:
    return sorted(h5_world.glob("*.h5"))[0]


def _png_size(path: Path) -> tuple[int, int]:
    data = path.read_bytes()
    assert data[:8] == PNG_MAGIC
    assert data[12:16] == b"IHDR"
    width, height = struct.unpack(">II", data[16:24])
    assert data[-8:-4] == b"IEND"
    return width, height


def _panels(fig) -> dict:  # type: ignore[no-untyped-def]
    return {ax.get_label(): ax for ax in fig.axes if ax.get_label() != "<colorbar>"}


def _without(src: Path, dst: Path, *groups: str) -> Path:
    import h5py

    shutil.copy(src, dst)
    with h5py.File(dst, "r+") as f:
        for group in groups:
            del f[group]
    return dst


def _texts(ax) -> str:  # type: ignore[no-untyped-def]
    return " ".join(t.get_text() for t in ax.texts)


# --- the numbers --------------------------------------------------------------------------------


def test_dead_reckoning_of_a_straight_line() -> None:
    heading = 0.3
    xy = dead_reckon(np.array([0.0, 1.0, 3.0, 3.5]), np.full(4, heading), start=(1.0, -2.0))
    expected = np.array([1.0, -2.0]) + np.outer([0.0, 1.0, 3.0, 3.5], [np.cos(heading), np.sin(heading)])
    np.testing.assert_allclose(xy, expected, atol=1e-12)


def test_dead_reckoning_of_a_turn() -> None:
    # A quarter circle of radius 2 to the left, in 7 samples: it ends at (R, R), and every
    # sample lies on the circle (the chord of each arc step is exact, whatever the step size).
    radius = 2.0
    yaw = np.linspace(0.0, np.pi / 2, 7)
    xy = dead_reckon(radius * yaw, yaw)
    np.testing.assert_allclose(xy[-1], [radius, radius], atol=1e-12)
    np.testing.assert_allclose(xy, radius * np.stack([np.sin(yaw), 1 - np.cos(yaw)], axis=1), atol=1e-12)


def test_dead_reckoning_by_hand() -> None:
    # One metre east; then one metre while the heading turns from 0 to pi/2 (an arc of radius
    # 2/pi: it ends at (1 + 2/pi, 2/pi)); then a spin on the spot, which moves nothing.
    xy = dead_reckon(np.array([0.0, 1.0, 2.0, 2.0]), np.array([0.0, 0.0, np.pi / 2, np.pi]))
    r = 2 / np.pi
    np.testing.assert_allclose(xy, [[0, 0], [1, 0], [1 + r, r], [1 + r, r]], atol=1e-12)


def test_dead_reckoning_refuses_mismatched_arrays() -> None:
    with pytest.raises(ParameterError, match="one length"):
        dead_reckon(np.zeros(3), np.zeros(4))


def test_slip_ratio_of_wheels_that_overstate_by_a_fifth() -> None:
    t = np.arange(20.0)
    steps = np.full(20, 0.1)
    steps[0] = np.nan
    encoder = 0.12 * np.arange(20.0)
    valid = np.ones(20, bool)
    valid[10] = False
    steps[10:12] = np.nan
    ratio = slip_ratio(t, encoder, steps, valid, window_s=4.0, min_distance=0.1)
    near_mask = np.abs(t - 10) <= 2
    np.testing.assert_allclose(ratio[~near_mask], 1.2)
    assert np.isnan(ratio[near_mask]).all()
    standing = slip_ratio(t, encoder, np.where(np.isnan(steps), np.nan, 0.0), np.ones(20, bool), 4.0, 0.1)
    assert np.isnan(standing).all()


def test_masked_spans_reach_halfway_to_the_neighbours() -> None:
    valid = np.array([True, False, False, True, True, False])
    assert masked_spans(np.array([0.0, 1.0, 2.0, 3.0, 4.0, 5.0]), valid) == [(0.5, 2.5), (4.5, 5.0)]


# --- the figure ---------------------------------------------------------------------------------


def test_plot_sequence_writes_a_png_with_every_panel(h5_world: Path, tmp_path: Path) -> None:
    path = _first(h5_world)
    out = tmp_path / "picture.png"
    fig = plot_sequence(path, out, site="wash")
    width, height = _png_size(out)
    assert (width, height) == (1300, 1250)
    assert out.stat().st_size > 50_000
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")], "no partial file may remain"
    panels = _panels(fig)
    assert list(panels) == list(PANELS)
    assert sum(ax.get_label() == "<colorbar>" for ax in fig.axes) == 2
    from marslgpr_data.h5 import open_sequence

    with open_sequence(path) as f:
        sequence = f.sequence
    assert sequence in fig.get_suptitle() and "site wash" in fig.get_suptitle()
    assert panels["radargram"].get_ylabel() == "two-way time (ns)"
    assert panels["radargram_filtered"].get_xlabel().startswith("distance along the track (m)")
    assert "background_removal" in panels["radargram_filtered"].get_title()
    assert (panels["trajectory"].get_xlabel(), panels["trajectory"].get_ylabel()) == ("x (m)", "y (m)")
    assert panels["speed"].get_ylabel() == "speed (m/s)"
    assert panels["slip"].get_xlabel() == "time since the first GPR trace (s)"
    legend = [t.get_text() for t in panels["trajectory"].get_legend().get_texts()]
    assert legend[:3] == ["reference (map frame)", "wheels + IMU yaw (integrated)", "odometry (odom/position)"]
    # 20 ns of 0.1 ns samples, time running down
    assert panels["radargram"].get_ylim() == pytest.approx((19.95, -0.05))
    # the radargrams' colour limits are symmetric
    for ax in (panels["radargram"], panels["radargram_filtered"]):
        low, high = ax.collections[0].get_clim()
        assert low == -high and high > 0


def test_the_odometry_tracks_start_on_the_reference(h5_world: Path) -> None:
    fig = plot_sequence(_first(h5_world))
    lines = _panels(fig)["trajectory"].get_lines()
    reference, wheels, odom = (line.get_xydata() for line in lines[:3])
    np.testing.assert_allclose(wheels[0], reference[0], atol=0.05)
    np.testing.assert_allclose(odom[0], reference[0], atol=0.05)
    # 40 s at a few cm/s: the wheel track ends within a metre of the reference's end
    assert np.linalg.norm(wheels[-1] - reference[-1]) < 1.0


def test_masked_stretches_are_shaded(h5_world: Path, tmp_path: Path) -> None:
    import h5py

    path = tmp_path / "masked.h5"
    shutil.copy(_first(h5_world), path)
    with h5py.File(path, "r+") as f:
        valid = f["aligned/valid"][()]
        valid[20:30] = False
        f["aligned/valid"][...] = valid
    panels = _panels(plot_sequence(path))
    for name in ("speed", "slip"):
        assert len(panels[name].patches) >= 1, name
    labels = [t.get_text() for t in panels["speed"].get_legend().get_texts()]
    assert "reference masked" in labels
    assert "hatched: reference masked" in panels["radargram_filtered"].get_xlabel()


def test_a_file_without_odometry_still_plots(h5_world: Path, tmp_path: Path) -> None:
    path = _without(_first(h5_world), tmp_path / "no-odom.h5", "odom")
    out = tmp_path / "no-odom.png"
    panels = _panels(plot_sequence(path, out))
    _png_size(out)
    labels = [t.get_text() for t in panels["trajectory"].get_legend().get_texts()]
    assert "odometry (odom/position)" not in labels and "reference (map frame)" in labels
    assert "not in this file: odom" in _texts(panels["trajectory"])


def test_a_file_without_reference_or_odometry_still_plots(h5_world: Path, tmp_path: Path) -> None:
    path = _without(_first(h5_world), tmp_path / "bare.h5", "odom", "reference", "aligned")
    out = tmp_path / "bare.png"
    fig = plot_sequence(path, out)
    _png_size(out)
    panels = _panels(fig)
    assert list(panels) == list(PANELS)
    assert "no reference in this file" in _texts(panels["slip"])
    assert "no reference" in panels["trajectory"].get_title()
    assert "distance from the wheel encoders" in panels["radargram_filtered"].get_xlabel()
    assert "no reference aligned" in fig.get_suptitle()


def test_a_file_with_gpr_only_still_plots(h5_world: Path, tmp_path: Path) -> None:
    path = _without(_first(h5_world), tmp_path / "gpr.h5", "odom", "reference", "aligned", "wheels", "imu")
    panels = _panels(plot_sequence(path, tmp_path / "gpr.png"))
    assert panels["radargram_filtered"].get_xlabel().startswith("trace number")
    assert "no reference, wheel or odometry data" in _texts(panels["trajectory"])
    assert "no reference, wheel or odometry data" in _texts(panels["speed"])


def test_no_filter_shows_the_traces_as_converted(h5_world: Path) -> None:
    panels = _panels(plot_sequence(_first(h5_world), filters=None))
    raw, filtered = (panels[n].collections[0].get_array() for n in ("radargram", "radargram_filtered"))
    np.testing.assert_array_equal(raw, filtered)


def test_not_a_sequence_file_is_a_data_error(tmp_path: Path) -> None:
    bad = tmp_path / "bad.h5"
    bad.write_text("not hdf5")
    with pytest.raises(DataError, match="not an HDF5 file \\(a text file\\)"):
        plot_sequence(bad, tmp_path / "bad.png")
    assert not (tmp_path / "bad.png").exists()


def test_plot_sample_of_a_dataset_item(h5_world: Path, tmp_path: Path) -> None:
    from marslgpr_data import SequenceDataset

    ds = SequenceDataset(h5_world, split="train")
    sample = ds[3]
    out = tmp_path / "sample.png"
    fig = plot_sample(sample, out, sample_interval_ns=0.1)
    assert _png_size(out) == (1000, 450)
    panels = _panels(fig)
    assert list(panels) == list(SAMPLE_PANELS)
    assert sample["sequence"] in fig.get_suptitle()
    assert panels["bscan"].get_ylabel() == "two-way time (ns)"
    assert panels["bscan"].get_ylim()[0] == pytest.approx(19.95)  # 200 samples of 0.1 ns, lowest edge
    # Without the file's sample interval the axis is the sample index, never a guessed time.
    assert _panels(plot_sample(sample))["bscan"].get_ylabel() == "sample"
    assert panels["displacement"].get_ylabel() == "along-track displacement (m)"
    reference = panels["displacement"].get_lines()[0].get_ydata()
    assert reference[-1] == pytest.approx(float(sample["displacement"]), abs=1e-5)
    with pytest.raises(ParameterError, match="one window"):
        plot_sample({"bscan": np.zeros((2, 10, 200))})


def test_the_dataset_draws_its_own_samples(h5_world: Path, tmp_path: Path) -> None:
    """``SequenceDataset.plot(i)``, as torchgeo datasets have: sample i, on the file's own time axis."""
    from marslgpr_data import SequenceDataset

    ds = SequenceDataset(h5_world, split="train")
    fig = ds.plot(3, tmp_path / "three.png")
    assert (tmp_path / "three.png").is_file() and ds[3]["sequence"] in fig.get_suptitle()
    low, high = _panels(fig)["bscan"].get_ylim()
    assert low == pytest.approx(199.5 * 0.1) and high == pytest.approx(-0.05)  # 200 samples of 100 ps: 20 ns


# --- without matplotlib -------------------------------------------------------------------------


def test_without_matplotlib_the_error_is_one_line(h5_world: Path, tmp_path: Path) -> None:
    code = f"""
import sys
sys.modules["matplotlib"] = None  # what an interpreter without matplotlib sees on import
from marslgpr_data.datasets.plot import plot_sample, plot_sequence
from marslgpr_data.errors import UsageError
for call in (lambda: plot_sequence({str(_first(h5_world))!r}), lambda: plot_sample({{"bscan": [[0.0]]}})):
    try:
        call()
    except UsageError as exc:
        print(exc)
    else:
        raise SystemExit("no error")
from marslgpr_data.cli import main
sys.exit(main(["plot", {str(_first(h5_world))!r}, "--out", {str(tmp_path / "x.png")!r}]))
"""
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert run.returncode == 2, run.stderr
    assert run.stdout.splitlines() == [NEEDS_MATPLOTLIB, NEEDS_MATPLOTLIB]
    assert run.stderr.strip() == f"error: {NEEDS_MATPLOTLIB}"
    assert not (tmp_path / "x.png").exists()


def test_without_matplotlib_in_process(monkeypatch: pytest.MonkeyPatch) -> None:
    for name in list(sys.modules):
        if name == "matplotlib" or name.startswith("matplotlib."):
            monkeypatch.delitem(sys.modules, name)
    monkeypatch.setitem(sys.modules, "matplotlib", None)
    with pytest.raises(UsageError) as info:
        plot_sample({"bscan": np.zeros((3, 200))})
    assert str(info.value) == "plotting needs matplotlib: pip install 'marslgpr-data[plot]'"


# --- the command --------------------------------------------------------------------------------


def test_cli_writes_beside_the_file_by_default(
    h5_world: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = tmp_path / "seq.h5"
    shutil.copy(_first(h5_world), path)
    assert main(["plot", str(path)]) == 0
    assert capsys.readouterr().out.strip() == str(tmp_path / "seq.png")
    _png_size(tmp_path / "seq.png")


def test_cli_out(h5_world: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "elsewhere.png"
    assert main(["plot", str(_first(h5_world)), "--out", str(out), "--filters", "none", "-q"]) == 0
    assert capsys.readouterr().out == ""
    _png_size(out)


def _error_line(capsys: pytest.CaptureFixture[str]) -> str:
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    assert err.startswith("error: ") and "Traceback" not in err
    return err


def test_cli_missing_file_is_a_usage_error(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["plot", str(tmp_path / "nope.h5")]) == 2
    assert "no such file" in _error_line(capsys)
    assert list(tmp_path.iterdir()) == []


def test_cli_not_a_sequence_exits_1(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bad = tmp_path / "bad.h5"
    bad.write_text("not hdf5")
    assert main(["plot", str(bad)]) == 1
    assert "not an HDF5 file (a text file)" in _error_line(capsys)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.h5"]


@pytest.mark.parametrize(
    ("option", "message"),
    [
        (["--filter-window", "0"], "--filter-window must be at least 1"),
        (["--slip-window", "-1"], "--slip-window must be positive"),
        (["--out", "/nonexistent-dir/x.png"], "no such directory"),
    ],
)
def test_cli_bad_options(option: list[str], message: str, h5_world: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["plot", str(_first(h5_world)), *option]) == 2
    assert message in _error_line(capsys)
