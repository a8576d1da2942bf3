"""`demo --quick` and `reproduce`: the whole chain ends in a report that holds its tables and
pictures, a second call reuses the runs, and the pieces of the report say what they should."""

from __future__ import annotations

import csv
import io
import json
import re
from pathlib import Path

import numpy as np
import pytest

from marslgpr_data.cli import main
from marslgpr_data.errors import ParameterError, UsageError
from marslgpr_data.report import ekf_method, reproduce
from marslgpr_data.report.ablations import ABLATIONS, ablation_markdown, sweep_markdown, variants
from marslgpr_data.report.published import PUBLISHED_ALPHA, PUBLISHED_K

pytestmark = pytest.mark.usefixtures("one_torch_thread")

PNG = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def demo(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("demo") / "demo-out"
    assert main(["demo", "--quick", "--out", str(out)]) == 0
    return out


def _site_of(out: Path) -> dict[str, str]:
    manifest = json.loads((out / "raw" / "manifest.json").read_text())
    return {s["name"]: s["synthetic"]["site"] for s in manifest["sequences"] if s["split"] == "test"}


def test_the_demo_writes_a_report_whose_links_all_resolve(demo: Path) -> None:
    report = demo / "report"
    index = (report / "index.md").read_text()
    links = re.findall(r"\]\(([^)]+)\)", index)
    assert len(links) >= 7, index
    for link in links:
        assert (report / link).is_file(), link
    for name in ("displacement/displacement.png", "ekf/trajectories.png", "bscan.png"):
        assert f"({name})" in index
        data = (report / name).read_bytes()
        assert data.startswith(PNG) and len(data) > 20_000, name
    assert "EKF RMSE ATE (m) per site" in index and "not evidence about Mars" in index


def test_the_report_holds_every_table_with_the_papers_figures_beside(demo: Path) -> None:
    report = demo / "report"
    sites = _site_of(demo)
    assert sorted(sites.values()) == ["clay", "concrete", "sand", "wash"]
    ekf = (report / "ekf" / "ekf.md").read_text()
    for method in (ekf_method(None), ekf_method("Wick.*"), ekf_method("GPRFormer"), ekf_method("Oracle (floor)")):
        assert f"| {method} |" in ekf
    for sequence in sites:
        assert sequence in ekf
        assert (report / "ekf" / f"trajectory-{sequence}.png").read_bytes().startswith(PNG)
    assert "4.947" in ekf and "2.576" in ekf  # the paper's Table III, on its own
    displacement = (report / "displacement" / "displacement.md").read_text()
    assert "| GPRFormer |" in displacement and "| Wick.* |" in displacement and "| Wheel encoders |" in displacement
    runtime = (report / "runtime.md").read_text()
    assert re.search(r"\| GPRFormer \| 0\.\d{4} \|", runtime) and re.search(r"\| Wick\.\* \| 0\.\d{4} \|", runtime)
    assert "0.0034" in runtime  # the paper's GPRFormer on its CPU
    rows = (report / "ekf" / "ekf.csv").read_text().splitlines()
    assert rows[0].startswith("source,method,column")
    assert sum(r.startswith("ours,") for r in rows) == 4 * (len(sites) + 1)


def test_on_the_slipping_sand_the_gpr_lowers_the_ekfs_error(demo: Path) -> None:
    """The paper's effect where the world puts it: on sand the wheels over-count by a third,
    and the GPR displacement (the oracle's, and the briefly trained GPRFormer's) pulls the
    filter back."""
    rows = csv.DictReader(io.StringIO((demo / "report" / "ekf" / "ekf.csv").read_text()))
    sand = next(s for s, site in _site_of(demo).items() if site == "sand")
    ate = {r["method"]: float(r["ate_rmse_m"]) for r in rows if r["source"] == "ours" and r["sequences"] == sand}
    wheels = ate[ekf_method(None)]
    assert ate[ekf_method("Oracle (floor)")] < 0.2 * wheels
    assert ate[ekf_method("GPRFormer")] < wheels


def test_a_second_reproduce_reuses_the_finished_runs(demo: Path, tmp_path: Path) -> None:
    runs = demo / "report" / "runs"
    before = {p: p.stat().st_mtime_ns for p in runs.rglob("checkpoints/*.pt")}
    assert len(before) >= 2
    report = reproduce(demo / "h5", demo / "report", configs=_demo_configs())
    assert {p: p.stat().st_mtime_ns for p in runs.rglob("checkpoints/*.pt")} == before
    assert set(report.runs) == {"Wick.*", "GPRFormer"}
    # given as --runs, the same runs make the same EKF table in another report directory
    other = reproduce(demo / "h5", tmp_path / "other", runs=[runs / "wick", runs / "gprformer"], plots=False)
    assert not (tmp_path / "other" / "runs").exists()
    a, b = report.trajectories, other.trajectories
    for method in a.methods:
        for column in a.site_columns:
            assert a.ate_m(method, column) == pytest.approx(b.ate_m(method, column), rel=1e-9)
    # a pooled ATE is the RMSE over every pose of its column's sequences
    method = ekf_method(None)
    everything = np.concatenate([a.results[method][s].ate.errors for s in a.sequences])
    assert a.ate_m(method, a.site_columns[-1]) == pytest.approx(float(np.sqrt(np.mean(everything**2))))
    for s in a.sequences:
        one = a.results[method][s]
        assert one.trajectory.stamps.size == one.reference.shape[0]


def test_reproduce_refuses_a_run_of_another_config_naming_it(demo: Path) -> None:
    configs = _demo_configs()
    configs["wick"] = {"epochs": 3}
    with pytest.raises(UsageError, match=r"epochs=2 \(not 3\).*runs/wick: remove it"):
        reproduce(demo / "h5", demo / "report", plots=False, configs=configs)


def test_the_demo_refuses_a_directory_it_did_not_make(tmp_path: Path, capsys) -> None:
    mine = tmp_path / "work"
    (mine / "raw").mkdir(parents=True)
    (mine / "raw" / "manifest.json").write_text("{}")
    (mine / "notes.txt").write_text("keep me")
    assert main(["demo", "--quick", "--out", str(mine)]) == 2
    assert "not made by a demo" in capsys.readouterr().err
    assert (mine / "notes.txt").read_text() == "keep me"
    made = tmp_path / "made"  # a demo's directory, into which the user put a file of their own
    (made / "report").mkdir(parents=True)
    (made / ".marslgpr-demo").write_text("")
    (made / "thesis.tex").write_text("keep me")
    assert main(["demo", "--quick", "--out", str(made)]) == 2
    assert "thesis.tex besides what a demo makes" in capsys.readouterr().err
    assert (made / "thesis.tex").exists() and (made / "report").is_dir()
    (tmp_path / "a-file").write_text("x")
    assert main(["demo", "--quick", "--out", str(tmp_path / "a-file")]) == 2


def _demo_configs() -> dict[str, dict[str, object]]:
    from marslgpr_data.cli.report import DEMO_GPRFORMER, DEMO_SIZES

    quick = DEMO_SIZES["quick"]
    return {
        "gprformer": {**DEMO_GPRFORMER, "epochs": quick["gprformer_epochs"]},
        "wick": {"epochs": quick["wick_epochs"]},
    }


def test_reproduce_refuses_data_without_a_test_split(demo: Path, tmp_path: Path, capsys) -> None:
    train_only = tmp_path / "h5"
    train_only.mkdir()
    for path in sorted((demo / "h5").glob("*.h5"))[:2]:
        (train_only / path.name).symlink_to(path)
    code = main(["reproduce", str(train_only), "--out", str(tmp_path / "r"), "--no-plots"])
    assert code == 2
    assert "train and the test split" in capsys.readouterr().err
    assert main(["reproduce", str(tmp_path / "missing"), "--out", str(tmp_path / "r")]) == 2


def test_the_variants_are_the_papers_ablation_and_sweeps() -> None:
    assert variants(False, ()) == []
    ablation = variants(True, ())
    assert [v.label for v in ablation] == list(ABLATIONS)
    assert {k for v in ablation for k in v.overrides} == {"filters", "encoder", "dropout", "pooling", "layers", "heads"}
    alpha = variants(False, ("alpha",))
    assert [v.value for v in alpha] == [a for a, _ in PUBLISHED_ALPHA]
    k = variants(False, ("k",))
    assert [v.overrides["window"] for v in k] == [5, 15, 20, 30, 40]  # k = 10 is the default run
    # the report's GPRFormer is the sweep's point at its own value: not trained again
    assert [v.overrides["window"] for v in variants(False, ("k",), {"window": 20})] == [5, 10, 15, 30, 40]
    assert 0.7 not in [v.value for v in variants(False, ("alpha",), {"alpha": 0.7})]
    names = [v.name for v in variants(True, ("alpha", "k"))]
    assert len(names) == len(set(names)) == 5 + 9 + 5
    with pytest.raises(ParameterError, match="beta"):
        variants(False, ("beta",))


def test_the_ablation_table_marks_the_component_each_row_removes() -> None:
    text = ablation_markdown({"GPRFormer (all components)": 20.0, "dropout 0": 18.5, "no linear encoder": 25.0})
    rows = [line for line in text.splitlines() if line.startswith("| ") and "✓" in line]
    assert len(rows) == 3
    full, encoder, dropout = rows  # the paper's order, whatever the mapping's
    assert full.count("✓") == 5 and "15.57" in full
    assert encoder.split("|")[2].strip() == "" and "25.00" in encoder and "16.94" in encoder
    assert dropout.split("|")[3].strip() == "" and "**18.50**" in dropout
    sweep = sweep_markdown("k", {10.0: 20.0, 5.0: 21.0})
    assert "| 10 | 20.00 | 15.57 |" in sweep and "| 40 | - | 18.19 |" in sweep
    assert len([line for line in sweep.splitlines() if re.match(r"\| \d", line)]) == len(PUBLISHED_K)


def test_the_ablation_and_the_k_sweep_train_variants_of_the_reports_gprformer(demo: Path, tmp_path: Path) -> None:
    runs = demo / "report" / "runs"
    out = tmp_path / "report"
    with pytest.warns(UserWarning, match="runs of different lengths"):  # 1 epoch against the run's 4
        reproduce(demo / "h5", out, runs=[runs / "wick", runs / "gprformer"], ablations=True, sweeps=["k"], epochs=1)
    ablation = (out / "ablation.md").read_text()
    rows = [line for line in ablation.splitlines() if line.startswith("| ") and "✓" in line]
    assert len(rows) == 6 and all(re.search(r"\| \**\d+\.\d\d\** \| \d+\.\d\d \|$", r) for r in rows), ablation
    sweep = (out / "sweep-k.md").read_text()
    assert all(re.search(rf"^\| {k} \| \d+\.\d\d \|", sweep, flags=re.M) for k in (5, 10, 15, 20, 30, 40)), sweep
    assert (out / "sweep-k.png").read_bytes().startswith(PNG)
    index = (out / "index.md").read_text()
    assert "(ablation.md)" in index and "(sweep-k.md)" in index and "(sweep-k.png)" in index
    from marslgpr_data.baselines.runs import open_run

    given = open_run(runs / "gprformer").config
    variant = open_run(out / "runs" / "gprformer-no-linear-encoder").config
    assert variant.encoder is False and variant.direction == given.direction == "magnitude"
    assert variant.learning_rate == given.learning_rate and variant.epochs == 1
    assert open_run(out / "runs" / "gprformer-k-40").config.window == 40
