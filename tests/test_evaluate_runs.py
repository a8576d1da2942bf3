"""`evaluate` on trained runs: predictions files, the table with the model-free rows, Wick.*'s
late windows, a heteroscedastic model's calibration, and the command line."""

from __future__ import annotations

import dataclasses
import shutil
from pathlib import Path

import numpy as np
import pytest
import torch

from marslgpr_data import SequenceDataset
from marslgpr_data.baselines.evaluation import CALIBRATED, ORACLE, WHEELS, load_rows
from marslgpr_data.baselines.gprformer import GPRFormerConfig
from marslgpr_data.baselines.inference import dataset_for, load_model, predict
from marslgpr_data.baselines.predictions import read_predictions
from marslgpr_data.baselines.run_evaluation import MEAN, evaluate_runs, score_runs
from marslgpr_data.baselines.training import train
from marslgpr_data.baselines.wick import WickConfig
from marslgpr_data.cli import main
from marslgpr_data.h5 import open_sequence

GPR = GPRFormerConfig(
    width=16, layers=1, heads=1, mlp_ratio=2.0, head_hidden=8, batch_size=32, epochs=1, val_sequences=1
)
WICK = WickConfig(
    patch=24, blocks=1, pooled=2, channels=4, embedding=8, hidden=8, head_hidden=8, epochs=1, val_sequences=1
)
"""Tiny configs; Wick.*'s patches of 24 traces fit the tests' 40 s sequences (about 66 traces)."""


pytestmark = pytest.mark.usefixtures("one_torch_thread")


@pytest.fixture(scope="module")
def runs(h5_world: Path, tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("runs")
    made = {
        "gprformer": train(h5_world, root / "gprformer", "gprformer", GPR, device="cpu").path,
        "wick": train(h5_world, root / "wick", "wick", WICK, device="cpu").path,
    }
    hetero = dataclasses.replace(GPR, heteroscedastic=True, loss="gaussian_nll")
    made["hetero"] = train(h5_world, root / "hetero", "gprformer", hetero, device="cpu").path
    return made


def test_evaluate_writes_predictions_and_one_table_into_every_run(h5_world: Path, runs: dict[str, Path]) -> None:
    table = evaluate_runs([runs["gprformer"], runs["wick"]], h5_world, plots=False)
    assert table.methods == (WHEELS, CALIBRATED, MEAN, "Wick.*", "GPRFormer", ORACLE)
    test = SequenceDataset(h5_world, split="test", filters=None)
    for run in (runs["gprformer"], runs["wick"]):
        assert (run / "evaluation" / "test" / "displacement.md").read_text() == table.to_markdown()
        files = sorted((run / "predictions" / "test").glob("*.h5"))
        assert [f.stem for f in files] == test.sequences
        read = read_predictions(files[0])
        assert read.run["seed"] == 0 and read.run["epoch"] == 1 and read.config["samples"] == 200
        with open_sequence(test.paths[0]) as f:
            stamps = f.read("gpr/stamps")
        p = read.predictions
        np.testing.assert_array_equal(p.stamps, np.stack([stamps[p.starts], stamps[p.starts + p.span]], axis=1))
    # The rows read back from the files are the ones the table scored.
    rows = load_rows(sorted((runs["wick"] / "predictions" / "test").glob("*.h5")))
    assert list(rows) == ["Wick.*"]
    column = table.columns[0]
    assert table.cell("Wick.*", column).steps == table.results["Wick.*"][test.sequences[0]].count


def test_score_runs_writes_nothing_and_scores_what_evaluate_writes(
    h5_world: Path, runs: dict[str, Path], tmp_path: Path
) -> None:
    run = shutil.copytree(runs["gprformer"], tmp_path / "gprformer")
    shutil.rmtree(run / "predictions", ignore_errors=True)
    shutil.rmtree(run / "evaluation", ignore_errors=True)

    def listing() -> list[tuple[Path, int, int]]:  # every file, its size and when it was last written
        return sorted((p.relative_to(run), p.stat().st_size, p.stat().st_mtime_ns) for p in run.rglob("*"))

    before = listing()
    scored = score_runs([run], h5_world)
    assert listing() == before
    assert [r.title for r in scored.rows] == ["GPRFormer"]
    assert sorted(scored.files) == SequenceDataset(h5_world, split="test", filters=None).sequences
    assert scored.table.to_markdown() == evaluate_runs([run], h5_world, plots=False).to_markdown()


def test_wick_predicts_the_last_two_steps_of_its_windows(h5_world: Path, runs: dict[str, Path]) -> None:
    from marslgpr_data.baselines.runs import open_run

    net = load_model(open_run(runs["wick"]))
    ds = dataset_for(net, str(h5_world), "test")
    assert ds.window == 26
    (p,) = predict(net, ds)
    # A window starting at row s covers steps s + 24 and s + 25: the metric's start s + 23, span 2.
    np.testing.assert_array_equal(p.starts, ds.window_targets(p.sequence)["index"] + 23)
    assert p.span == 2


def test_a_heteroscedastic_run_reports_its_calibration(h5_world: Path, runs: dict[str, Path]) -> None:
    table = evaluate_runs([runs["hetero"]], h5_world, plots=False)
    assert "GPRFormer" in table.calibration
    result = table.calibration["GPRFormer"]
    assert result.count > 0 and 0 <= result.within_1sigma <= result.within_2sigma <= 1
    assert (runs["hetero"] / "evaluation" / "test" / "calibration.csv").is_file()
    (written,) = (read_predictions(f) for f in (runs["hetero"] / "predictions" / "test").glob("*.h5"))
    variance = written.predictions.variance
    assert variance is not None and (variance > 0).all()
    from marslgpr_data.baselines.runs import open_run

    net = load_model(open_run(runs["hetero"]))
    ds = dataset_for(net, str(h5_world), "test")
    with torch.inference_mode():
        mean, log_var = net(ds[5]["bscan"][None])
    assert variance[5] == pytest.approx(float(log_var.exp()), rel=1e-5)
    assert written.predictions.prediction[5] == pytest.approx(float(mean), abs=1e-6)


def test_evaluate_refuses_a_run_twice_and_sequences_a_run_has_seen(
    h5_world: Path, runs: dict[str, Path], tmp_path: Path
) -> None:
    from marslgpr_data.errors import UsageError

    with pytest.raises(UsageError, match="given twice"):
        evaluate_runs([runs["gprformer"], runs["gprformer"]], h5_world, plots=False)
    with pytest.raises(UsageError, match="trained or validated on"):
        evaluate_runs([runs["gprformer"]], h5_world, split="train", plots=False)


def test_the_commands_name_every_model() -> None:
    from marslgpr_data.baselines.models import MODELS
    from marslgpr_data.cli.baselines import MODEL_NAMES

    assert set(MODEL_NAMES) == set(MODELS)


def test_evaluate_on_the_command_line(
    h5_world: Path, runs: dict[str, Path], capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["evaluate", str(runs["gprformer"]), "--data", str(h5_world)]) == 0
    out = capsys.readouterr().out
    assert "| GPRFormer |" in out and "Published (paper)" in out
    pngs = sorted(p.name for p in (runs["gprformer"] / "evaluation" / "test").glob("*.png"))
    assert "displacement.png" in pngs and len(pngs) == 2  # all sequences, and the one test sequence
    assert main(["evaluate", str(h5_world), "--data", str(h5_world)]) == 2
    assert "not a run directory" in capsys.readouterr().err
