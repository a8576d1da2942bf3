"""Window predictions and their file: exact round trip, atomic writes, clear errors on foreign files."""

from __future__ import annotations

import os
from pathlib import Path

import h5py
import numpy as np
import pytest

from marslgpr_data import atomic
from marslgpr_data.baselines.predictions import (
    FORMAT,
    FORMAT_VERSION,
    PredictionsFile,
    WindowPredictions,
    read_predictions,
    with_stamps,
    write_predictions,
)
from marslgpr_data.errors import DataError, OutputError, ParameterError

CONFIG = {"window": 10, "samples": 200, "heads": 4, "alpha_init": 0.5, "nested": {"lr": [1e-4, 1e-6]}}
RUN = {"toolkit_version": "0.2.0", "seed": 3, "data_sha256": {"a.h5": "ab" * 32}}


def _predictions(n: int = 50, variance: bool = True) -> WindowPredictions:
    rng = np.random.default_rng(1)
    starts = np.arange(n, dtype=np.int64) * 2
    prediction = rng.normal(0.3, 0.1, n)
    prediction[3] = np.nan  # a window the model gave nothing for
    stamps = 1.7e9 + np.stack([starts * 0.6, (starts + 9) * 0.6], axis=1) + rng.uniform(0, 1e-3, (n, 2))
    return WindowPredictions(
        "01-12-17-01-44",
        starts,
        prediction,
        9,
        variance=rng.uniform(1e-6, 1e-4, n) if variance else None,
        stamps=stamps,
    )


def test_a_file_gives_back_exactly_what_was_written(tmp_path: Path) -> None:
    original = _predictions()
    path = write_predictions(tmp_path / "p.h5", original, model="GPRFormer", config=CONFIG, run=RUN)
    read = read_predictions(path)
    assert isinstance(read, PredictionsFile)
    got = read.predictions
    assert (got.sequence, got.span, read.model, read.config, read.run) == (
        original.sequence,
        9,
        "GPRFormer",
        CONFIG,
        RUN,
    )
    for name in ("starts", "prediction", "variance", "stamps"):
        np.testing.assert_array_equal(getattr(got, name), getattr(original, name), err_msg=name)  # NaN == NaN here
        assert getattr(got, name).dtype == getattr(original, name).dtype
    assert got.starts.dtype == np.int64 and got.stamps.shape == (50, 2)
    assert read.created.endswith("+00:00")
    # What a reader with h5py alone sees: the layout docs/format.md documents.
    with h5py.File(path, "r") as f:
        assert f.attrs["format"] == FORMAT and f.attrs["format_version"] == FORMAT_VERSION
        assert {k: f[k].attrs["units"] for k in f} == {
            "starts": "index",
            "stamps": "s",
            "prediction": "m",
            "variance": "m^2",
        }
        assert f.attrs["span"] == 9 and f.attrs["sequence"] == "01-12-17-01-44" and f.attrs["model"] == "GPRFormer"


def test_without_variances_and_without_windows(tmp_path: Path) -> None:
    plain = _predictions(variance=False)
    read = read_predictions(write_predictions(tmp_path / "p.h5", plain, model="Wheel encoders", config={}))
    assert read.predictions.variance is None and read.run == {} and read.config == {}
    with h5py.File(tmp_path / "p.h5", "r") as f:
        assert "variance" not in f
    empty = WindowPredictions("s", np.empty(0, np.int64), np.empty(0), 2, stamps=np.empty((0, 2)))
    back = read_predictions(write_predictions(tmp_path / "e.h5", empty, model="Wick.*", config={})).predictions
    assert len(back) == 0 and back.stamps.shape == (0, 2) and back.span == 2


def test_stamps_come_from_the_sequence_files_gpr_stamps() -> None:
    gpr = 100.0 + 0.6 * np.arange(30)
    p = with_stamps(WindowPredictions("s", np.array([0, 5, 20]), np.array([0.1, 0.2, 0.3]), 9), gpr)
    np.testing.assert_array_equal(p.stamps, [[gpr[0], gpr[9]], [gpr[5], gpr[14]], [gpr[20], gpr[29]]])
    with pytest.raises(ParameterError, match="gpr_stamps hold 30 traces, but a window of s ends at row 30"):
        with_stamps(WindowPredictions("s", np.array([21]), np.array([0.1]), 9), gpr)


def test_a_file_needs_the_stamps(tmp_path: Path) -> None:
    bare = WindowPredictions("s", np.array([0]), np.array([0.1]), 9)
    with pytest.raises(ParameterError, match=r"no stamps.*with_stamps"):
        write_predictions(tmp_path / "p.h5", bare, model="m", config={})
    with pytest.raises(ParameterError, match="config must hold only JSON values"):
        write_predictions(tmp_path / "p.h5", _predictions(), model="m", config={"f": object()})
    with pytest.raises(ParameterError, match="run must hold only JSON"):
        write_predictions(tmp_path / "p.h5", _predictions(), model="m", config={}, run={"x": float("nan")})
    with pytest.raises(ParameterError, match="model must name the model"):
        write_predictions(tmp_path / "p.h5", _predictions(), model="", config={})
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize(
    ("fields", "parameter"),
    [
        ({"sequence": ""}, "sequence"),
        ({"starts": np.zeros((2, 2), np.int64)}, "starts"),
        ({"starts": np.array([0.0, 1.5, 2.0, 3.0])}, "starts"),
        ({"starts": np.array([-1, 0, 1, 2])}, "starts"),
        ({"prediction": np.zeros(3)}, "prediction"),
        ({"span": 0}, "span"),
        ({"span": True}, "span"),
        ({"variance": np.zeros(5)}, "variance"),
        ({"variance": np.array([1e-4, -1e-6, 1e-4, 1e-4])}, "variance"),
        ({"stamps": np.zeros((4, 3))}, "stamps"),
        ({"stamps": np.zeros(4)}, "stamps"),
    ],
)
def test_shapes_that_do_not_fit_name_the_field(fields: dict, parameter: str) -> None:
    good = {"sequence": "s", "starts": np.arange(4), "prediction": np.zeros(4), "span": 2}
    args = good | fields
    with pytest.raises(ParameterError, match=f"^{parameter} "):
        WindowPredictions(
            args["sequence"],
            args["starts"],
            args["prediction"],
            args["span"],
            variance=args.get("variance"),
            stamps=args.get("stamps"),
        )


def test_whole_float_starts_and_lists_are_taken() -> None:
    p = WindowPredictions("s", np.array([0.0, 2.0]), [0.1, 0.2], np.int64(3), variance=[0.0, np.nan])
    assert p.starts.dtype == np.int64 and p.prediction.dtype == np.float64 and isinstance(p.span, int)
    assert p.variance is not None and np.isnan(p.variance[1])


def test_a_failed_write_leaves_nothing_at_the_path(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    target = tmp_path / "p.h5"

    def half_then_fail(path: Path, data: bytes) -> None:
        path.write_bytes(bytes(data[: len(data) // 2]))
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(atomic, "write_file", half_then_fail)
    with pytest.raises(OutputError, match=f"{target}: cannot write the predictions \\(No space left on device\\)"):
        write_predictions(target, _predictions(), model="GPRFormer", config=CONFIG)
    assert list(tmp_path.iterdir()) == []  # neither the file nor a partial one
    # A file already there stays whole when writing over it fails.
    monkeypatch.undo()
    write_predictions(target, _predictions(variance=False), model="old", config={})
    before = target.read_bytes()
    monkeypatch.setattr(atomic, "write_file", half_then_fail)
    with pytest.raises(OutputError):
        write_predictions(target, _predictions(), model="new", config={})
    assert target.read_bytes() == before and read_predictions(target).model == "old"
    assert [p.name for p in tmp_path.iterdir()] == ["p.h5"]


def test_the_file_is_renamed_into_place_only_when_whole(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """The rename is the last step: what is at the path before it is not a predictions file at all."""
    seen = []
    real_replace = os.replace

    def spy(src: str | Path, dst: str | Path) -> None:
        seen.append((Path(src).name, Path(dst).exists(), read_predictions(src).model))
        real_replace(src, dst)

    monkeypatch.setattr(atomic.os, "replace", spy)
    write_predictions(tmp_path / "p.h5", _predictions(), model="GPRFormer", config={})
    assert seen == [(f".p.h5.{os.getpid()}.partial", False, "GPRFormer")]


def _rewrite(path: Path, edit) -> None:  # type: ignore[no-untyped-def]
    with h5py.File(path, "r+") as f:
        edit(f)


@pytest.mark.parametrize(
    ("make", "message"),
    [
        (lambda p: None, "no such file"),
        (lambda p: p.mkdir(), "a directory, not a predictions file"),
        (lambda p: p.write_text("sequence,start\n"), r"not a predictions file: not HDF5 \(a text file\)"),
        (lambda p: p.write_bytes(b""), r"not a predictions file: not HDF5 \(an empty file\)"),
        (lambda p: p.write_bytes(b"#ROSBAG V2.0\n" + bytes(100)), r"not a predictions file: not HDF5 \(a ROS1 bag"),
    ],
)
def test_what_is_not_an_hdf5_predictions_file(tmp_path: Path, make, message: str) -> None:  # type: ignore[no-untyped-def]
    path = tmp_path / "p.h5"
    make(path)
    with pytest.raises(DataError, match=f"^{path}: {message}"):
        read_predictions(path)


def _sequence_like(f: h5py.File) -> None:
    for key in list(f.attrs):
        del f.attrs[key]
    f.attrs["format_version"] = 2
    f.attrs["sequence"] = "x"


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (_sequence_like, r"not a predictions file \(a converted sequence file\)"),
        (lambda f: f.attrs.__setitem__("format", "something-else"), "of format 'something-else'"),
        (lambda f: [f.attrs.__delitem__(k) for k in list(f.attrs)], "without a format attribute"),
        (lambda f: f.attrs.__setitem__("format_version", 7), "version 7, .*a newer marslgpr-data wrote it"),
        (lambda f: f.attrs.__setitem__("format_version", 0), "version 0, .*write the predictions again"),
        (lambda f: f.__delitem__("prediction"), "dataset prediction is missing"),
        (lambda f: f.__delitem__("stamps"), "dataset stamps is missing"),
        (lambda f: f.attrs.__delitem__("span"), "attribute span is missing"),
        (lambda f: f.attrs.__setitem__("span", "nine"), "attribute span is corrupt"),
        (lambda f: f.attrs.__setitem__("config", "{not json"), "attribute config is corrupt"),
        (lambda f: f.attrs.__setitem__("run", "[1, 2]"), "attribute run is corrupt"),
        (
            lambda f: (f.__delitem__("variance"), f.create_dataset("variance", data=np.zeros(3))),
            "do not fit together \\(variance must hold one value per window",
        ),
    ],
)
def test_a_foreign_or_edited_file_is_refused_naming_it(tmp_path: Path, edit, message: str) -> None:  # type: ignore[no-untyped-def]
    path = write_predictions(tmp_path / "p.h5", _predictions(), model="GPRFormer", config={})
    _rewrite(path, edit)
    with pytest.raises(DataError, match=f"^{path}: .*{message}"):
        read_predictions(path)


def test_a_damaged_file_is_refused(tmp_path: Path) -> None:
    path = write_predictions(tmp_path / "p.h5", _predictions(2000), model="GPRFormer", config={})
    with h5py.File(path, "r") as f:
        chunk = f["prediction"].id.get_chunk_info(0)
    data = bytearray(path.read_bytes())
    data[chunk.byte_offset + chunk.size // 2] ^= 0xFF  # inside the compressed chunk: fletcher32 catches it
    damaged = tmp_path / "damaged.h5"
    damaged.write_bytes(bytes(data))
    with pytest.raises(DataError, match=f"^{damaged}: dataset prediction is corrupt"):
        read_predictions(damaged)
    truncated = tmp_path / "truncated.h5"
    truncated.write_bytes(path.read_bytes()[: chunk.byte_offset])
    with pytest.raises(DataError, match=f"^{truncated}: "):
        read_predictions(truncated)


def test_docs_format_documents_every_dataset_and_attribute(tmp_path: Path) -> None:
    doc = (Path(__file__).resolve().parents[1] / "docs" / "format.md").read_text()
    section = doc[doc.index("## Predictions files") :]
    listed = {
        line.split("|")[1].split("(")[0].strip().strip("`") for line in section.splitlines() if line.startswith("| `")
    }
    path = write_predictions(tmp_path / "p.h5", _predictions(), model="GPRFormer", config={})
    with h5py.File(path, "r") as f:
        written = set(f) | set(f.attrs)
        for name in f:  # each dataset's row gives its dtype and units as the file has them
            row = next(line for line in section.splitlines() if line.startswith(f"| `{name}`"))
            assert f"| {f[name].dtype} |" in row and f"| {f[name].attrs['units']} |" in row, name
    assert listed == written
