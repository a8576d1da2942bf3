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


def test_plural() -> None:
    from marslgpr_data.words import plural

    assert [plural(n, "GPR trace") for n in (0, 1, 2)] == ["0 GPR traces", "1 GPR trace", "2 GPR traces"]
    assert plural(1, "sequence") == "1 sequence" and plural(3, "sequence") == "3 sequences"
    assert plural(2, "index", "indices") == "2 indices"


def test_parameters_are_named_by_the_flag_of_the_invoked_command() -> None:
    from marslgpr_data.cli._common import flag_for, invoked_command

    convert, synth = invoked_command(["convert", "a", "b"]), invoked_command(["-v", "synth", "out"])
    assert (convert.name, synth.name) == ("convert", "synth")  # type: ignore[union-attr]
    assert invoked_command(["manifest", "build", "dir"]).name == "build"  # type: ignore[union-attr]
    assert invoked_command(["manifest"]) is None and invoked_command(["nope"]) is None
    assert flag_for(convert, "workers") == "--workers"
    assert flag_for(convert, "fmt") == "--format"
    assert flag_for(convert, "sequences") == "--sequences"  # the option is named `names`
    assert flag_for(convert, "topics") == "--topics"
    assert flag_for(convert, "dest") == "DEST"
    assert flag_for(synth, "duration_s") == "--duration" and flag_for(synth, "sequences") == "--sequences"
    assert flag_for(synth, "workers") is None  # synth has no --workers: the parameter's own name is kept


def test_a_parameter_error_without_a_flag_keeps_its_name(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    import marslgpr_data.synth as library
    from marslgpr_data.errors import ParameterError

    def refuse(*args: object, **kwargs: object) -> None:
        raise ParameterError("window", "must be positive, not 0")

    monkeypatch.setattr(library, "synthesize", refuse)
    assert main(["synth", str(tmp_path / "out")]) == 2
    assert _error_line(capsys) == "error: window must be positive, not 0"


def _fake_synthesize(monkeypatch: pytest.MonkeyPatch) -> None:
    """synthesize that passes its checks, announces the first sequence, then is interrupted: writes nothing."""
    import marslgpr_data.synth as library
    from marslgpr_data.synth.generate import plan_sequences

    def first_sequence_then_ctrl_c(out_dir: Path, *, sequences: int, config, on_sequence, **kwargs):  # type: ignore[no-untyped-def]
        plan = plan_sequences(sequences, config.duration_s, ["sand"], 0)[0]
        on_sequence(plan, 100)
        raise KeyboardInterrupt

    monkeypatch.setattr(library, "synthesize", first_sequence_then_ctrl_c)


def test_synth_announces_its_size_before_writing(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    _fake_synthesize(monkeypatch)
    out = tmp_path / "out"
    assert main(["synth", str(out), "--duration", "60"]) == 130
    err = capsys.readouterr().err
    assert f"writing up to 31.0 MB into {out} (2 sequences of 60 s in 1 bag format)" in err
    assert err.rstrip().endswith("interrupted")
    assert main(["synth", str(out), "--duration", "60", "-q"]) == 130
    assert capsys.readouterr().err.strip() == "interrupted"


def test_synth_warns_clearly_of_a_large_run_with_the_cameras(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    _fake_synthesize(monkeypatch)
    out = tmp_path / "out"
    argv = ["synth", str(out), "--sequences", "2", "--duration", "120", "--format", "all", "--cameras", "-q"]
    assert main(argv) == 130
    (warning, last) = [line for line in capsys.readouterr().err.splitlines() if line]
    assert warning.startswith(f"warning: this writes up to 29.33 GB into {out} (2 sequences of 120 s in 3 bag formats")
    assert "--no-cameras writes about 0.14 GB" in warning and last == "interrupted"


def test_synth_exit_codes_of_failed_writes(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    import shutil

    from marslgpr_data.synth import generate

    real = generate.write_truth

    def full_disk(sequence, path):  # type: ignore[no-untyped-def]
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(generate, "write_truth", full_disk)
    assert main(["synth", str(tmp_path / "a"), "-n", "1", "--duration", "5", "-q"]) == 1
    assert "No space left on device" in _error_line(capsys)
    monkeypatch.setattr(generate, "write_truth", real)

    def refused(path):  # type: ignore[no-untyped-def]
        raise PermissionError(13, "Permission denied", str(path))

    monkeypatch.setattr(shutil, "disk_usage", refused)  # an OSError the library does not wrap: no traceback
    assert main(["synth", str(tmp_path / "b"), "-n", "1", "--duration", "5", "-q"]) == 1
    assert _error_line(capsys) == f"error: {tmp_path}: Permission denied"
