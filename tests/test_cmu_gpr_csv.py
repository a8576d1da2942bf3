"""The CMU-GPR CSV reader: every stream read back by position, in every layout, and every
malformed file refused with one line naming the file and the line."""

from __future__ import annotations

import re
import tempfile
import zipfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from marslgpr_data.bags.cmu_gpr import (
    CMU_GPR_FILES,
    CmuGprFolder,
    counts_to_mv,
    find_cmu_gpr,
    mv_to_counts,
    read_cmu_gpr,
)
from marslgpr_data.errors import DataError

IMU_HEADER = "t,ax,ay,az,gx,gy,gz,w,x,y,z"
EPOCH = 1_607_000_000.0


def _csv(path: Path, header: str, table: np.ndarray, fmt: str | list[str] = "%.17g") -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("w") as f:
        f.write(header + "\n")
        np.savetxt(f, table, fmt=fmt, delimiter=",")
    return path


def _world(seed: int = 0, n: int = 30, samples: int = 7) -> dict[str, np.ndarray]:
    """Arrays of a small sequence; every column differs from the others, so a swap shows."""
    rng = np.random.default_rng(seed)
    counts = rng.integers(-32768, 32768, (n, samples)).astype(np.int16)
    counts[0, :2] = (-32768, 32767)
    imu = rng.normal(size=(40, 10)) * np.arange(1, 11)  # ax ay az gx gy gz w x y z
    return {
        "gpr_stamps": EPOCH + np.arange(n) * 0.2 + rng.uniform(0, 0.01, n),
        "gpr_counts": counts,
        "imu_stamps": EPOCH + np.arange(40) * 0.005,
        "imu": imu,
        "wheel_stamps": EPOCH + np.arange(25) * 0.02,
        "wheel_distance": np.cumsum(rng.normal(0.01, 0.02, 25)),
        "ts_stamps": EPOCH + np.arange(12) * 0.5,
        "ts_position": rng.normal(size=(12, 3)) * (1, 10, 100),
    }


def _write(folder: Path, w: dict[str, np.ndarray], wheels: str | None = "we_odom_meas.csv", imu: bool = True) -> Path:
    samples = w["gpr_counts"].shape[1]
    header = "t," + ",".join(f"s{i}" for i in range(samples))
    gpr_table = np.column_stack([w["gpr_stamps"], w["gpr_counts"]])
    _csv(folder / "gpr_meas.csv", header, gpr_table, ["%.9f"] + ["%d"] * samples)
    if imu:
        _csv(folder / "imu_meas.csv", IMU_HEADER, np.column_stack([w["imu_stamps"], w["imu"]]))
    if wheels:
        _csv(folder / wheels, "t,dist_x", np.column_stack([w["wheel_stamps"], w["wheel_distance"]]))
    _csv(folder / "ts_meas.csv", "t,px,py,pz", np.column_stack([w["ts_stamps"], w["ts_position"]]))
    return folder


def _zip(folder: Path, archive: Path, inner: str, compression: int = zipfile.ZIP_DEFLATED) -> Path:
    archive.parent.mkdir(parents=True, exist_ok=True)
    with zipfile.ZipFile(archive, "w", compression) as z:
        for p in sorted(folder.iterdir()):
            z.write(p, f"{inner}/{p.name}" if inner else p.name)
    return archive


def _read(path: Path):  # type: ignore[no-untyped-def]
    folder = find_cmu_gpr(path)
    assert folder is not None
    return read_cmu_gpr(folder)


def _check_equal(log, w: dict[str, np.ndarray], wheels: bool = True, imu: bool = True) -> None:  # type: ignore[no-untyped-def]
    assert log.gpr_stamps.dtype == np.float64 and log.gpr_counts.dtype == np.int16
    np.testing.assert_array_equal(log.gpr_stamps, np.array([float(f"{t:.9f}") for t in w["gpr_stamps"]]))
    np.testing.assert_array_equal(log.gpr_counts, w["gpr_counts"])
    assert log.samples == w["gpr_counts"].shape[1]
    if imu:
        np.testing.assert_array_equal(log.imu.stamps, w["imu_stamps"])
        np.testing.assert_array_equal(log.imu.accel, w["imu"][:, 0:3])
        np.testing.assert_array_equal(log.imu.gyro, w["imu"][:, 3:6])
        np.testing.assert_array_equal(log.imu.orientation, w["imu"][:, [7, 8, 9, 6]])  # w x y z -> x y z w
    else:
        assert log.imu is None
    if wheels:
        np.testing.assert_array_equal(log.wheels.stamps, w["wheel_stamps"])
        np.testing.assert_array_equal(log.wheels.distance, w["wheel_distance"])
        assert log.wheels.distance.shape == (25,)
    else:
        assert log.wheels is None
    np.testing.assert_array_equal(log.total_station.stamps, w["ts_stamps"])
    np.testing.assert_array_equal(log.total_station.position, w["ts_position"])
    assert log.warnings == []
    assert all(v == 0 for v in log.counts.values())


# --- reading back -----------------------------------------------------------------------------


@pytest.mark.parametrize("wheels", CMU_GPR_FILES["wheels"])
def test_every_stream_reads_back_by_position(tmp_path: Path, wheels: str) -> None:
    w = _world()
    folder = _write(tmp_path / "A.0", w, wheels=wheels)
    found = find_cmu_gpr(folder)
    assert found == CmuGprFolder(
        folder,
        None,
        (("gpr", "gpr_meas.csv"), ("imu", "imu_meas.csv"), ("wheels", wheels), ("total_station", "ts_meas.csv")),
    )
    assert found.name == str(folder / "gpr_meas.csv")
    assert found.files() == [folder / n for n in ("gpr_meas.csv", "imu_meas.csv", wheels, "ts_meas.csv")]
    _check_equal(read_cmu_gpr(found), w)


def test_header_names_are_not_read(tmp_path: Path) -> None:
    """Columns are taken by position: headers that name them otherwise change nothing."""
    w = _world(1)
    folder = _write(tmp_path / "A.0", w)
    for name in ("imu_meas.csv", "ts_meas.csv", "gpr_meas.csv"):
        path = folder / name
        lines = path.read_text().split("\n")
        lines[0] = ",".join(reversed(lines[0].split(",")))
        path.write_text("\n".join(lines))
    _check_equal(_read(folder), w)


def test_the_subfolder_form(tmp_path: Path) -> None:
    w = _world(2)
    _write(tmp_path / "A.0" / "1607000000-0-nsh-cmu-gpr", w)
    (tmp_path / "A.0" / "notes").mkdir()
    folder = find_cmu_gpr(tmp_path / "A.0")
    assert folder is not None and folder.path == tmp_path / "A.0" / "1607000000-0-nsh-cmu-gpr" and not folder.is_zip
    _check_equal(read_cmu_gpr(folder), w)


@pytest.mark.parametrize("inner", ["", "seq", "a/b/seq"])
def test_the_zip_form(tmp_path: Path, inner: str) -> None:
    w = _world(3)
    extracted = _write(tmp_path / "x", w, wheels="we_odom.csv")
    archive = _zip(extracted, tmp_path / "A.0" / "1607000000-0-nsh-cmu-gpr.zip", inner)
    folder = find_cmu_gpr(archive)
    assert folder is not None and folder.is_zip and folder.inner == inner
    assert folder.files() == [archive]
    assert folder.name == f"{archive}:{inner + '/' if inner else ''}gpr_meas.csv"
    assert folder.file_name("wheels") == "we_odom.csv"
    _check_equal(read_cmu_gpr(folder), w)
    assert find_cmu_gpr(tmp_path / "A.0") == folder  # the zip in its download folder


def test_an_extracted_sequence_is_preferred_over_its_zip(tmp_path: Path) -> None:
    w = _world(4)
    dest = tmp_path / "A.0"
    extracted = _write(dest / "seq", w)
    _zip(extracted, dest / "seq.zip", "seq")
    folder = find_cmu_gpr(dest)
    assert folder is not None and folder.path == extracted and not folder.is_zip


def test_optional_streams_may_be_absent(tmp_path: Path) -> None:
    w = _world(5)
    folder = find_cmu_gpr(_write(tmp_path / "A.0", w, wheels=None, imu=False))
    assert folder is not None and folder.streams == ("gpr", "total_station")
    assert folder.files() == [tmp_path / "A.0" / "gpr_meas.csv", tmp_path / "A.0" / "ts_meas.csv"]
    _check_equal(read_cmu_gpr(folder), w, wheels=False, imu=False)


def test_rows_come_back_in_file_order(tmp_path: Path) -> None:
    w = _world(6)
    w["gpr_stamps"] = w["gpr_stamps"][::-1].copy()
    w["ts_stamps"] = w["ts_stamps"][[1, 0, *range(2, 12)]]
    _check_equal(_read(_write(tmp_path / "A.0", w)), w)


def test_crlf_line_ends_and_trailing_blank_lines_are_read(tmp_path: Path) -> None:
    w = _world(7)
    folder = _write(tmp_path / "A.0", w)
    for path in folder.iterdir():
        path.write_bytes(path.read_bytes().replace(b"\n", b"\r\n") + b"\r\n\r\n")
    _check_equal(_read(folder), w)


def test_a_complete_last_row_without_a_newline_is_kept(tmp_path: Path) -> None:
    w = _world(8)
    folder = _write(tmp_path / "A.0", w)
    path = folder / "gpr_meas.csv"
    path.write_bytes(path.read_bytes().rstrip(b"\n"))
    _check_equal(_read(folder), w)


def test_nothing_there_is_none(tmp_path: Path) -> None:
    assert find_cmu_gpr(tmp_path / "missing") is None
    assert find_cmu_gpr(tmp_path) is None
    (tmp_path / "notes.txt").write_text("x")
    assert find_cmu_gpr(tmp_path / "notes.txt") is None
    deep = _write(tmp_path / "a" / "b" / "c" / "d", _world())
    assert find_cmu_gpr(tmp_path / "a") is None  # two levels down is not looked at
    assert find_cmu_gpr(_zip(deep, tmp_path / "deep.zip", "a/b/c/d")) is None  # deeper than 3 in a zip
    assert find_cmu_gpr(_zip(tmp_path / "a", tmp_path / "other.zip", "")) is None  # only a folder entry


def test_counts_and_millivolts() -> None:
    counts = np.array([-32768, -32767, -1, 0, 1, 32767], dtype=np.int16)
    np.testing.assert_allclose(counts_to_mv(counts), counts / 32767 * 50, rtol=1e-7)
    np.testing.assert_array_equal(mv_to_counts(counts_to_mv(counts)), np.maximum(counts, -32767))
    np.testing.assert_array_equal(mv_to_counts(np.array([-120.0, 49.9992, 120.0])), [-32767, 32766, 32767])


@settings(max_examples=40, deadline=None)
@given(table=arrays(np.int16, st.tuples(st.integers(1, 30), st.integers(1, 12))))
@example(table=np.array([[-32768, 32767, 0, -1]], dtype=np.int16))
def test_any_int16_table_written_by_savetxt_reads_back(table: np.ndarray) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        stamps = EPOCH + np.arange(table.shape[0]) * 0.2
        header = "t," + ",".join(f"a{i}" for i in range(table.shape[1]))
        _csv(folder / "gpr_meas.csv", header, np.column_stack([stamps, table]), ["%.9f"] + ["%d"] * table.shape[1])
        _csv(folder / "ts_meas.csv", "t,px,py,pz", np.array([[EPOCH, 0.0, 0.0, 0.0]]))
        log = _read(folder)
        np.testing.assert_array_equal(log.gpr_counts, table)
        np.testing.assert_array_equal(log.gpr_stamps, stamps)


# --- what is dropped, and what is refused ----------------------------------------------------


@pytest.mark.parametrize(("stream", "name"), [("gpr", "gpr_meas.csv"), ("imu", "imu_meas.csv")])
@pytest.mark.parametrize("cut", ["short", "empty last cell"])
def test_a_truncated_last_row_is_dropped_and_counted(tmp_path: Path, stream: str, name: str, cut: str) -> None:
    w = _world(9)
    folder = _write(tmp_path / "A.0", w)
    path = folder / name
    lines = path.read_bytes().split(b"\n")[:-1]
    lines[-1] = lines[-1][: lines[-1].rindex(b",") - 2] if cut == "short" else lines[-1][: lines[-1].rindex(b",") + 1]
    path.write_bytes(b"\n".join(lines))
    log = _read(folder)
    rows = len(lines) - 1
    if stream == "gpr":
        w["gpr_stamps"], w["gpr_counts"] = w["gpr_stamps"][:-1], w["gpr_counts"][:-1]
        assert log.gpr_counts.shape[0] == rows - 1
    else:
        w["imu_stamps"], w["imu"] = w["imu_stamps"][:-1], w["imu"][:-1]
    assert log.counts[f"{stream}_truncated_rows"] == 1
    assert sum(log.counts.values()) == 1
    assert log.warnings == [
        f"{path}: dropped 1 truncated last row (line {rows + 1} is cut short and the file has no final newline: "
        "the recording stopped mid-write)"
    ]
    log.warnings.clear()
    log.counts.clear()
    _check_equal(log, w)


def _gpr_text(rows: list[str], samples: int = 3) -> str:
    return "t," + ",".join(f"s{i}" for i in range(samples)) + "\n" + "".join(r + "\n" for r in rows)


GOOD = ["1607000000.0,1,2,3", "1607000000.2,-4,5,6", "1607000000.4,7,8,9"]
"""Three GPR rows of three samples: lines 2 to 4."""


def _with(index: int, row: str) -> str:
    rows = list(GOOD)
    rows[index] = row
    return _gpr_text(rows)


MALFORMED = {
    # name: (file, content, line, words the message must hold)
    "short row": ("gpr_meas.csv", _with(1, "1607000000.2,-4,5"), 3, ["has 3 cells, too few", "a row has 4"]),
    "short last row with its newline": ("gpr_meas.csv", _with(2, "1607000000.4,7"), 4, ["has 2 cells, too few"]),
    "long row": ("gpr_meas.csv", _with(0, "1607000000.0,1,2,3,4"), 2, ["has 5 cells, too many"]),
    "long last row without newline": ("gpr_meas.csv", _with(2, "1607000000.4,7,8,9,1").rstrip("\n"), 4, ["too many"]),
    "word": ("gpr_meas.csv", _with(2, "1607000000.4,7,abc,9"), 4, ["column 3", "'abc' is not a number"]),
    "empty cell": ("gpr_meas.csv", _with(1, "1607000000.2,,5,6"), 3, ["column 2", "'' is not a number"]),
    "blank line": ("gpr_meas.csv", _gpr_text([GOOD[0], "", *GOOD[1:]]), 3, ["is blank"]),
    "fraction": ("gpr_meas.csv", _with(2, "1607000000.4,7,8,1.5"), 4, ["column 4", "'1.5' is not an int16"]),
    "too large": ("gpr_meas.csv", _with(1, "1607000000.2,-4,40000,6"), 3, ["column 3", "'40000' is not an int16"]),
    "too small": ("gpr_meas.csv", _with(0, "1607000000.0,-32769,2,3"), 2, ["column 2", "'-32769' is not an int16"]),
    "inf amplitude": ("gpr_meas.csv", _with(0, "1607000000.0,1,inf,3"), 2, ["column 3", "'inf' is not an int16"]),
    "nan amplitude": ("gpr_meas.csv", _with(0, "1607000000.0,1,nan,3"), 2, ["column 3", "'nan' is not a number"]),
    "inf stamp": ("gpr_meas.csv", _with(1, "inf,-4,5,6"), 3, ["column 1", "stamp 'inf' is not a finite"]),
    "overflowing stamp": ("gpr_meas.csv", _with(2, "1e400,7,8,9"), 4, ["column 1", "'1e400' is not a finite"]),
    "nan stamp": ("gpr_meas.csv", _with(1, "nan,-4,5,6"), 3, ["column 1", "'nan' is not a number"]),
    "lone carriage return": ("gpr_meas.csv", _gpr_text([GOOD[0], GOOD[1] + "\r" + GOOD[2]]), 3, ["too many"]),
    "empty file": ("gpr_meas.csv", "", 1, ["the file is empty (0 bytes", "the header, is missing"]),
    "header only": ("gpr_meas.csv", _gpr_text([]), 1, ["holds only its header (line 1) and no rows"]),
    "header only, no newline": ("ts_meas.csv", "t,px,py,pz", 1, ["holds only its header (line 1) and no rows"]),
    "header and a cut row": ("ts_meas.csv", "t,px,py,pz\n1607000000.0,1", 1, ["and a truncated line 2"]),
    "one-column gpr header": ("gpr_meas.csv", "t\n1607000000.0\n", 1, ["(the header) has 1 cell"]),
    "imu header": ("imu_meas.csv", "t,ax,ay,az\n1,2,3,4\n", 1, ["(the header) has 4 cells", "a row has 11 (t, ax,"]),
    "imu short row": ("imu_meas.csv", IMU_HEADER + "\n" + "1," * 10 + "1\n1,2,3\n", 3, ["has 3 cells, too few"]),
    "inf in the total station": ("ts_meas.csv", "t,px,py,pz\n1,2,3,4\n2,3,-inf,5\n", 3, ["column 3", "'-inf'"]),
    "wheel word": ("we_odom_meas.csv", "t,dist_x\n1,0.5\n2,0.6m\n", 3, ["column 2", "'0.6m' is not a number"]),
    "not utf-8": ("ts_meas.csv", "t,px,py,pz\n1,2,3,4\n2,3,\xff,5\n", 3, ["column 3", "is not a number"]),
}


@pytest.mark.parametrize("case", list(MALFORMED))
@pytest.mark.parametrize("form", ["folder", "zip"])
def test_a_malformed_file_is_one_error_naming_file_and_line(tmp_path: Path, case: str, form: str) -> None:
    name, content, line, words = MALFORMED[case]
    folder = _write(tmp_path / "A.0", _world(10))
    (folder / name).write_bytes(content.encode("latin-1"))
    path: Path = folder
    where = str(folder / name)
    if form == "zip":
        path = _zip(folder, tmp_path / "A.0.zip", "inner")
        where = f"{path}:inner/{name}"
    with pytest.raises(DataError) as info:
        _read(path)
    message = str(info.value)
    assert "\n" not in message
    assert message.startswith(f"{where}: ")
    assert f"line {line}" in message
    for word in words:
        assert word in message
    assert "download" in message  # what to do


@pytest.mark.parametrize("form", ["folder", "zip"])
@pytest.mark.parametrize("missing", ["ts_meas.csv", "gpr_meas.csv"])
def test_a_missing_required_file_is_an_error_naming_folder_and_file(tmp_path: Path, form: str, missing: str) -> None:
    folder = _write(tmp_path / "A.0", _world(11))
    (folder / missing).unlink()
    where = str(folder)
    if missing == "gpr_meas.csv":  # not a sequence to find: read what a caller describes by hand
        found: CmuGprFolder | None = CmuGprFolder(folder, None, (("total_station", "ts_meas.csv"),))
    elif form == "zip":
        archive = _zip(folder, tmp_path / "A.0.zip", "inner")
        found, where = find_cmu_gpr(archive), f"{archive}:inner/"
    else:
        found = find_cmu_gpr(folder)
    assert found is not None
    with pytest.raises(DataError, match=f"^{re.escape(where)}: no {re.escape(missing)} ") as info:
        read_cmu_gpr(found)
    assert "required" in str(info.value)


@pytest.mark.parametrize("form", ["folder", "zip"])
def test_both_wheel_file_names_are_an_error_naming_both(tmp_path: Path, form: str) -> None:
    folder = _write(tmp_path / "A.0", _world(12))
    (folder / "we_odom.csv").write_bytes((folder / "we_odom_meas.csv").read_bytes())
    path = _zip(folder, tmp_path / "A.0.zip", "inner") if form == "zip" else folder
    with pytest.raises(DataError, match=r"both we_odom_meas\.csv and we_odom\.csv") as info:
        find_cmu_gpr(path)
    assert str(info.value).startswith(str(path))


def test_several_candidates_are_an_error_naming_them(tmp_path: Path) -> None:
    w = _world(13)
    a, b = _write(tmp_path / "one" / "a", w), _write(tmp_path / "one" / "b", w)
    with pytest.raises(DataError, match="2 CMU-GPR sequences in its subfolders") as info:
        find_cmu_gpr(tmp_path / "one")
    assert str(a / "gpr_meas.csv") in str(info.value) and str(b / "gpr_meas.csv") in str(info.value)
    with zipfile.ZipFile(tmp_path / "two.zip", "w") as z:
        for inner in ("x/seq", "y"):
            for p in a.iterdir():
                z.write(p, f"{inner}/{p.name}")
    with pytest.raises(DataError, match=r"2 folders hold a gpr_meas.csv \(x/seq/, y/\)"):
        find_cmu_gpr(tmp_path / "two.zip")
    _zip(a, tmp_path / "zips" / "a.zip", "a")
    _zip(b, tmp_path / "zips" / "b.zip", "b")
    with pytest.raises(DataError, match="2 CMU-GPR sequences in its zip archives"):
        find_cmu_gpr(tmp_path / "zips")


def test_a_damaged_zip_member_names_the_zip_and_member(tmp_path: Path) -> None:
    folder = _write(tmp_path / "A.0", _world(14))
    archive = _zip(folder, tmp_path / "A.0.zip", "inner", zipfile.ZIP_STORED)
    data = bytearray(archive.read_bytes())
    text = (folder / "imu_meas.csv").read_bytes()
    at = data.index(text) + len(text) // 2
    data[at] = ord("7") if data[at] != ord("7") else ord("8")
    archive.write_bytes(bytes(data))
    folder_found = find_cmu_gpr(archive)
    assert folder_found is not None  # the names are intact
    with pytest.raises(DataError, match=f"^{re.escape(str(archive))}: member inner/imu_meas\\.csv fails its CRC check"):
        read_cmu_gpr(folder_found)


def test_a_file_that_is_not_a_zip_is_an_error(tmp_path: Path) -> None:
    (tmp_path / "A.0.zip").write_bytes(b"PK not really")
    with pytest.raises(DataError, match="not a readable zip archive"):
        find_cmu_gpr(tmp_path / "A.0.zip")
