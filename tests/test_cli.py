"""The command line: version, help, and one-line errors that write nothing."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from marslgpr_data import __version__
from marslgpr_data.cli import main


def test_console_script_prints_version() -> None:
    out = subprocess.run(
        [Path(sys.executable).with_name("marslgpr-data"), "--version"],
        capture_output=True,
        text=True,
        check=True,
    )
    assert __version__ in out.stdout


@pytest.mark.parametrize("argv", [["--help"], ["synth", "--help"]])
def test_help(argv: list[str], capsys: pytest.CaptureFixture[str]) -> None:
    assert main(argv) == 0
    assert "Usage: marslgpr-data" in capsys.readouterr().out


def _error_line(capsys: pytest.CaptureFixture[str]) -> str:
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    assert err.startswith("error: ")
    assert "Traceback" not in err
    return err


def test_non_empty_output_dir_is_refused(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    (tmp_path / "notes.txt").write_text("mine")
    assert main(["synth", str(tmp_path), "--duration", "5"]) == 2
    assert "not empty" in _error_line(capsys)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["notes.txt"]


@pytest.mark.parametrize(
    ("option", "message"),
    [
        (["--duration", "-5"], "--duration must be a positive"),
        (["--sites", "sand,mud"], "unknown site 'mud'"),
        (["--sequences", "0"], "--sequences must be at least 1"),
        (["--format", "ros3"], "Invalid value for '--format'"),
    ],
)
def test_bad_input_writes_nothing(
    option: list[str], message: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "out"
    assert main(["synth", str(out), *option]) == 2
    assert message in _error_line(capsys)
    assert not out.exists()


def test_output_path_that_is_a_file(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    target = tmp_path / "file"
    target.write_text("x")
    assert main(["synth", str(target), "--duration", "5"]) == 2
    assert "is a file" in _error_line(capsys)
    assert target.read_text() == "x"


def test_synth_writes_and_summarises(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "out"
    assert main(["synth", str(out), "-n", "1", "--duration", "6", "--sites", "wash", "--seed", "3"]) == 0
    printed = capsys.readouterr().out
    (name,) = [p.name for p in out.iterdir() if p.is_dir()]
    assert name in printed and "wash" in printed
    assert (out / "manifest.json").is_file()
    assert not [p for p in out.rglob(".*")], "no staging files may remain"


def test_a_failure_mid_run_leaves_no_half_written_sequence(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from marslgpr_data.errors import OutputError
    from marslgpr_data.synth import SynthConfig, generate, synthesize

    calls = {"n": 0}
    real = generate.write_truth

    def fail_on_second(sequence, path):  # type: ignore[no-untyped-def]
        calls["n"] += 1
        if calls["n"] == 2:
            raise OSError(28, "No space left on device")
        real(sequence, path)

    monkeypatch.setattr(generate, "write_truth", fail_on_second)
    out = tmp_path / "out"
    with pytest.raises(OutputError, match="No space left on device"):
        synthesize(out, sequences=2, config=SynthConfig(duration_s=5.0))
    left = sorted(p.name for p in out.iterdir())
    assert len(left) == 1 and not left[0].startswith(".")  # the first, complete sequence only
    assert not (out / "manifest.json").exists()
