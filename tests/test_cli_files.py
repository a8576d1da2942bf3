"""`info`, `validate` and `convert` on the command line: several files, JSON, exit codes, --quiet/--verbose.

One small world (two 8 s sequences) is written and converted once for the module.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from marslgpr_data.atomic import directory_lock
from marslgpr_data.cli import main
from marslgpr_data.convert import convert
from marslgpr_data.convert.run import LOCK_NAME
from marslgpr_data.synth import SynthConfig, synthesize

from .helpers import load_manifest


@pytest.fixture(scope="module")
def raw(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("cli-files") / "raw"
    synthesize(root, sequences=2, sites=["wash"], config=SynthConfig(duration_s=8.0), seed=5)
    return root


@pytest.fixture(scope="module")
def h5_dir(raw: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    dest = tmp_path_factory.mktemp("cli-files-h5")
    assert [r.status for r in convert(raw, dest)] == ["converted", "converted"]
    return dest


def _files(h5_dir: Path) -> list[Path]:
    return sorted(h5_dir.glob("*.h5"))


def _errors(err: str) -> list[str]:
    return [line for line in err.splitlines() if line.startswith("error: ")]


# info --------------------------------------------------------------------------------------------


def test_info_takes_several_files_and_directories(h5_dir: Path, capsys: pytest.CaptureFixture[str]) -> None:
    first, second = _files(h5_dir)
    assert main(["info", str(first), str(second)]) == 0
    out = capsys.readouterr().out
    assert f"{first.stem}  {first}" in out and f"{second.stem}  {second}" in out
    assert main(["info", str(h5_dir)]) == 0  # a directory: every .h5 in it
    assert capsys.readouterr().out == out


def test_info_json_is_one_list_with_utc_starts(h5_dir: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["info", "--json", str(h5_dir)]) == 0
    documents = json.loads(capsys.readouterr().out)
    assert [d["path"] for d in documents] == [str(p) for p in _files(h5_dir)]
    gpr = next(s for s in documents[0]["streams"] if s["name"] == "gpr")
    assert gpr["count"] == documents[0]["attrs"]["counts"]["gpr_traces"] > 0
    assert gpr["start_utc"].startswith("2024-01-") and gpr["start_utc"].endswith("Z")
    assert documents[0]["sequence"] == _files(h5_dir)[0].stem


def test_info_prints_the_start_in_utc_beside_the_epoch(h5_dir: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from marslgpr_data.h5.info import summarize, utc_time

    path = _files(h5_dir)[0]
    gpr = next(s for s in summarize(path).streams if s.name == "gpr")
    assert main(["info", str(path)]) == 0
    (row,) = [line for line in capsys.readouterr().out.splitlines() if line.startswith("gpr ")]
    assert f"{gpr.start:.3f}" in row and utc_time(gpr.start) in row
    assert utc_time(0.0) == "1970-01-01T00:00:00.000Z" and utc_time(1.9996) == "1970-01-01T00:00:02.000Z"


def test_info_never_breaks_a_long_path(
    h5_dir: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("COLUMNS", "80")  # what a pipe gets: not a terminal, 80 columns
    deep = tmp_path / ("a-rather-long-directory-name-" * 4) / "sequence-with-a-long-name.h5"
    deep.parent.mkdir()
    shutil.copy(_files(h5_dir)[0], deep)
    assert len(str(deep)) > 80
    assert main(["info", str(deep)]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert any(str(deep) in line for line in lines), lines[:2]
    table = lines[1 : 1 + 8]
    assert table[0].startswith("stream") and all(len(line) <= 80 for line in table), table


def test_info_goes_on_after_a_bad_file_and_exits_1(
    h5_dir: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    bad = tmp_path / "bad.h5"
    bad.write_text("not hdf5")
    first, second = _files(h5_dir)
    assert main(["info", str(first), str(bad), str(second)]) == 1
    out, err = capsys.readouterr()
    assert f"{first.stem}  {first}" in out and f"{second.stem}  {second}" in out
    (line,) = _errors(err)
    assert line.startswith(f"error: {bad}: not an HDF5 file")
    assert main(["info", "--json", str(bad), str(first)]) == 1
    documents = json.loads(capsys.readouterr().out)
    assert documents[0]["path"] == str(bad) and "not an HDF5 file" in documents[0]["error"]
    assert documents[1]["sequence"] == first.stem


def test_info_quiet_prints_no_summary(h5_dir: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["info", "-q", str(h5_dir)]) == 0
    assert capsys.readouterr().out == ""


def test_info_counts_gpr_traces_in_words(h5_dir: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from marslgpr_data.h5.info import summarize

    path = _files(h5_dir)[0]
    traces = summarize(path).attrs["counts"]["gpr_traces"]
    assert main(["info", str(path)]) == 0
    assert f"of {traces} GPR traces; raw traces kept" in capsys.readouterr().out


@pytest.mark.parametrize(
    ("make", "code", "message"),
    [
        (lambda d: d / "missing.h5", 2, "no such file or directory"),
        (lambda d: d, 2, "no .h5 files"),  # an empty directory
        (lambda d: d / "text.h5", 1, "not an HDF5 file"),
    ],
    ids=["missing", "empty-directory", "not-hdf5"],
)
def test_info_exit_codes(make, code: int, message: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:  # type: ignore[no-untyped-def]
    (tmp_path / "other.txt").write_text("x")
    path = make(tmp_path)
    if path.name == "text.h5":
        path.write_text("x")
    assert main(["info", str(path)]) == code
    (line,) = _errors(capsys.readouterr().err)
    assert message in line


def test_info_interrupted_exits_130(h5_dir: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import marslgpr_data.h5.info as info

    def interrupted(path: Path) -> None:
        raise KeyboardInterrupt

    monkeypatch.setattr(info, "summarize", interrupted)
    assert main(["info", str(h5_dir)]) == 130


# validate ----------------------------------------------------------------------------------------


def test_validate_shows_progress_unless_quiet(h5_dir: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["validate", str(h5_dir)]) == 0
    out, err = capsys.readouterr()
    size_kb = sum(p.stat().st_size for p in h5_dir.glob("*.h5")) / 1e3
    assert f"validated {'━' * 10}" in err and f"{size_kb:.1f}/{size_kb:.1f} kB" in err  # over the bytes hashed
    assert "2 files: 2 valid, 0 invalid" in out
    assert main(["validate", "-q", str(h5_dir)]) == 0
    assert capsys.readouterr() == ("", "")


@pytest.mark.parametrize(("name", "code"), [("missing", 2), ("text.h5", 1)])
def test_validate_exit_codes(name: str, code: int, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / name
    if name.endswith(".h5"):
        path.write_text("x")
    assert main(["validate", str(path)]) == code
    out, err = capsys.readouterr()
    if code == 2:
        assert "no such file or directory" in _errors(err)[0]
    else:
        assert f"INVALID {path}" in out and "1 file: 0 valid, 1 invalid" in out


def test_validate_quiet_still_reports_invalid_files(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    (tmp_path / "text.h5").write_text("x")
    assert main(["validate", "-q", str(tmp_path)]) == 1
    out, err = capsys.readouterr()
    assert out.startswith(f"INVALID {tmp_path / 'text.h5'}") and "valid," not in out and err == ""


# convert -----------------------------------------------------------------------------------------


def test_convert_verbose_says_why_skipped_and_what_was_read(
    raw: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    first, second = (e["name"] for e in load_manifest(raw)["sequences"])
    dest = tmp_path / "h5"
    assert main(["convert", str(raw), str(dest), "--sequences", first, "-v"]) == 0
    out, err = capsys.readouterr()
    bag = raw / first / "ros1" / f"{first}.bag"
    assert f"{first}: read the ros1 bag {bag} and the poses " in err
    assert "read by index)" in err and "GPR traces)" in err
    assert "converted" in out and "ConvertStatus" not in out
    assert "1 sequence: 1 converted, 0 skipped, 0 failed" in out
    assert main(["convert", str(raw), str(dest), "-v"]) == 0
    out, err = capsys.readouterr()
    assert f"{first}: skipped: {dest / (first + '.h5')} is up to date" in err
    assert f"{second}: read the ros1 bag" in err
    assert "2 sequences: 1 converted, 1 skipped, 0 failed" in out
    library = ["convert", str(raw), str(tmp_path / "library"), "--sequences", first, "--reader", "library", "-v"]
    assert main(library) == 0
    assert "read by library)" in capsys.readouterr().err


def test_convert_quiet_prints_no_table(raw: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    first = load_manifest(raw)["sequences"][0]["name"]
    assert main(["convert", str(raw), str(tmp_path / "h5"), "--sequences", first, "-q"]) == 0
    out, err = capsys.readouterr()
    assert out == "" and err == ""


def test_convert_names_the_flag_of_a_bad_parameter(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from marslgpr_data.errors import ParameterError

    with pytest.raises(ParameterError) as caught:
        convert(tmp_path, tmp_path / "h5", workers=0)
    assert str(caught.value).startswith("workers ")
    assert main(["convert", str(tmp_path), str(tmp_path / "h5"), "--workers", "0"]) == 2
    assert _errors(capsys.readouterr().err) == ["error: --workers must be at least 1, not 0"]


def test_convert_exit_codes_of_a_wrong_command_line(
    raw: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    dest = str(tmp_path / "h5")
    for argv, message in [
        (["convert", str(tmp_path / "missing"), dest], "no such file or directory"),
        (["convert", str(raw), dest, "--sequences", "01-01-00-00-00"], "no sequence 01-01-00-00-00"),
        (["convert", str(raw), dest, "--topics", str(tmp_path / "missing.toml")], "does not exist"),
        (["convert", str(raw), dest, "--stack", "0"], "--stack must be between 1 and 255"),
    ]:
        assert main(argv) == 2, argv
        (line,) = _errors(capsys.readouterr().err)
        assert message in line, line
    assert not (tmp_path / "h5").exists()


def test_convert_exit_codes_of_failed_data_and_a_held_lock(
    raw: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    junk = tmp_path / "junk" / "junk.bag"
    junk.parent.mkdir()
    junk.write_bytes(b"#ROSBAG V2.0\n" + b"\0" * 64)
    assert main(["convert", str(junk), str(tmp_path / "h5"), "-q"]) == 1
    assert _errors(capsys.readouterr().err)
    dest = tmp_path / "busy"
    dest.mkdir()
    with directory_lock(dest, LOCK_NAME, "convert"):  # held by this process: a run must wait for it
        assert main(["convert", str(raw), str(dest), "-q"]) == 1
    (line,) = _errors(capsys.readouterr().err)
    assert "is writing here" in line


def test_convert_interrupted_exits_130(raw: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import marslgpr_data.convert as library

    def interrupted(*args: object, **kwargs: object) -> None:
        raise KeyboardInterrupt

    monkeypatch.setattr(library, "convert", interrupted)
    assert main(["convert", str(raw), str(tmp_path / "h5")]) == 130
