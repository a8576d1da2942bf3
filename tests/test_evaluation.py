"""The paper's displacement table and figures: hand-checked figures on tiny files, and a real conversion."""

from __future__ import annotations

import ast
import csv
import io
import json
import math
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from marslgpr_data.baselines.evaluation import (
    ALL,
    GPRFORMER,
    ORACLE,
    PUBLISHED,
    WHEELS,
    WICK,
    displacement_table,
    load_rows,
)
from marslgpr_data.baselines.predictions import WindowPredictions, with_stamps, write_predictions
from marslgpr_data.errors import DataError, ParameterError, UsageError
from marslgpr_data.h5 import open_sequence, sequence_image
from marslgpr_data.h5.attributes import Provenance
from marslgpr_data.metrics import DisplacementMetric, window_truth

NAN = np.nan
PAPER = Path(__file__).resolve().parents[2] / "shared" / "reference" / "marslgpr-paper.tex"
GPR = {"sample_interval_ns": 0.1, "samples": 4, "trigger_period_s": 0.2, "units": "mV", "stack": 3, "measured": []}


def tiny_sequence(path: Path, name: str, reference: list[float], source_root: Path) -> Path:
    """A converted file of ``len(reference)`` traces 0.6 s apart whose ``aligned/displacement`` is
    ``reference``: only what the evaluation reads is meaningful."""
    n = len(reference)
    stamps = 1.7e9 + 0.6 * np.arange(n)
    steps = np.array(reference, dtype=np.float64)
    arrays = {
        "gpr/stamps": stamps,
        "gpr/traces": np.zeros((n, 4), np.float32),
        "gpr/stack_count": np.full(n, 3, np.uint8),
        "gpr/raw/stamps": stamps,
        "gpr/raw/reason": np.zeros(n, np.uint8),
        "gpr/raw/stack": np.arange(n),
        "gpr/raw/message": np.arange(n),
        "gpr/messages/stamps": stamps,
        "gpr/messages/n_traces": np.ones(n, np.int32),
        "gpr/messages/status": np.zeros(n, np.uint8),
        "reference/stamps": stamps,
        "reference/position": np.zeros((n, 3)),
        "aligned/valid": np.ones(n, bool),
        "aligned/position": np.zeros((n, 3)),
        "aligned/yaw": np.zeros(n),
        "aligned/displacement": steps,
        "aligned/wheel_distance": np.full(n, NAN),
    }
    made = Provenance(
        dataset="tiny",
        split="test",
        sequence=name,
        toolkit_version="0.2.0",
        created="2024-01-01T00:00:00+00:00",
        source_format="ros1",
        source_root=str(source_root),
        sources=(),
        parameters={},
        topics={},
        checksums=False,
        gpr=GPR,
        streams=("gpr", "reference"),
    )
    path.write_bytes(sequence_image(arrays, made))
    return path


@pytest.fixture
def tiny(tmp_path: Path) -> dict[str, Path]:
    """Two test sequences: ``s-a`` (its site, sand, from a manifest beside its sources) steps
    0.1 m five times; ``s-b`` (no manifest: its site must be given) steps 0.05 m four times."""
    sources = tmp_path / "raw" / "s-a"
    sources.mkdir(parents=True)
    manifest = {
        "format_version": 1,
        "dataset": "tiny",
        "sequences": [{"name": "s-a", "split": "test", "files": [], "site": "sand"}],
    }
    (tmp_path / "raw" / "manifest.json").write_text(json.dumps(manifest))
    return {
        "s-a": tiny_sequence(tmp_path / "s-a.h5", "s-a", [NAN, 0.1, 0.1, 0.1, 0.1, 0.1], sources),
        "s-b": tiny_sequence(tmp_path / "s-b.h5", "s-b", [NAN, 0.05, 0.05, 0.05, 0.05], tmp_path / "elsewhere"),
    }


def _windows(name: str, value: float, n: int, variance: np.ndarray | None = None) -> WindowPredictions:
    """Windows of 3 traces (2 steps) at every row, each predicting ``value``."""
    return WindowPredictions(name, np.arange(n), np.full(n, value), 2, variance=variance)


def hand_rows() -> dict[str, list[WindowPredictions]]:
    """Wheels: 2 mm short over each window on s-a (1 mm a step), 4 mm long on s-b (2 mm a step).
    GPRFormer: exact on s-a, nothing on s-b. The oracle: exact on both."""
    return {
        WHEELS: [_windows("s-a", 0.198, 4), _windows("s-b", 0.104, 3)],
        GPRFORMER: [_windows("s-a", 0.2, 4)],
        ORACLE: [_windows("s-a", 0.2, 4), _windows("s-b", 0.1, 3)],
    }


# By hand. s-a: 5 steps each 1 mm short: cumulative errors 1..5 mm, RMSE sqrt(55 / 5); per step 1.
# s-b: 4 steps each 2 mm long: cumulative 2, 4, 6, 8 mm, RMSE sqrt(120 / 4); per step 2.
# Pooled (9 steps): cumulative sqrt((55 + 120) / 9), per step sqrt((5 + 16) / 9).
CUMULATIVE = {"s-a": math.sqrt(11), "s-b": math.sqrt(30), ALL: math.sqrt(175 / 9)}
STEP = {"s-a": 1.0, "s-b": 2.0, ALL: math.sqrt(21 / 9)}


def test_the_table_is_the_hand_computation(tiny: dict[str, Path]) -> None:
    table = displacement_table(hand_rows(), tiny, site_of={"s-b": "clay"})
    assert [s.label for s in table.sequences] == ["s-a (sand)", "s-b (clay)"]
    columns = table.columns
    assert [(c.label, c.kind, c.sequences) for c in columns] == [
        ("s-a (sand)", "sequence", ("s-a",)),
        ("s-b (clay)", "sequence", ("s-b",)),
        ("sand", "site", ("s-a",)),
        ("clay", "site", ("s-b",)),
        (ALL, "all", ("s-a", "s-b")),
    ]
    by = {c.label: c for c in columns}
    for label, key in (("s-a (sand)", "s-a"), ("s-b (clay)", "s-b"), ("sand", "s-a"), ("clay", "s-b"), (ALL, ALL)):
        cumulative, step = table.cell(WHEELS, by[label]), table.cell(WHEELS, by[label], "step")
        assert cumulative.rmse_mm == pytest.approx(CUMULATIVE[key]), label
        assert step.rmse_mm == pytest.approx(STEP[key]), label
        assert cumulative.complete
    assert table.cell(WHEELS, by[ALL]).steps == 9
    assert table.cell(GPRFORMER, by["s-a (sand)"]).rmse_mm == pytest.approx(0.0, abs=1e-9)
    missing = table.cell(GPRFORMER, by["s-b (clay)"])
    assert math.isnan(missing.rmse_mm) and missing.steps == 0
    partial = table.cell(GPRFORMER, by[ALL])
    assert partial.rmse_mm == pytest.approx(0.0, abs=1e-9) and not partial.complete and partial.steps == 5
    assert table.cell(ORACLE, by[ALL]).rmse_mm == pytest.approx(0.0, abs=1e-9)
    assert table.calibration == {}


def test_the_markdown_holds_every_row_and_column(tiny: dict[str, Path]) -> None:
    text = displacement_table(hand_rows(), tiny, site_of={"s-b": "clay"}).to_markdown()
    cumulative, step = text.split("## Per-step displacement RMSE (mm)")
    assert cumulative.startswith("## Cumulative displacement RMSE (mm)\n")
    header = "| Method | s-a (sand) | s-b (clay) | sand | clay | all test |"
    assert header in cumulative and header in step.split("## Published")[0]
    # The best method of each column in bold, the oracle (a floor) never; GPRFormer's pooled
    # figure covers only s-a, so it is marked and not compared.
    assert "| Wheel encoders | 3.32 | **5.48** | 3.32 | **5.48** | **4.41** |" in cumulative
    assert "| GPRFormer | **0.00** | - | **0.00** | - | 0.00 † |" in cumulative
    assert "| Oracle (floor) | 0.00 | 0.00 | 0.00 | 0.00 | 0.00 |" in cumulative
    assert "†: pooled over only the column's sequences" in cumulative
    assert "| Wheel encoders | 1.00 | **2.00** | 1.00 | **2.00** | **1.53** |" in step
    assert "Calibration" not in text


def test_the_drift_is_where_each_distance_ends(tiny: dict[str, Path]) -> None:
    # Wheels: 5 mm short over s-a's 0.5 m (-1 %), 8 mm long over s-b's 0.2 m (+4 %).
    table = displacement_table(hand_rows(), tiny, site_of={"s-b": "clay"})
    assert table.drift(WHEELS, "s-a") == pytest.approx(-0.01) and table.drift(WHEELS, "s-b") == pytest.approx(0.04)
    assert math.isnan(table.drift(GPRFORMER, "s-b"))
    drift = table.to_markdown().split("## Drift: the distance's error at the end (% of the distance driven)")[1]
    drift = drift.split("## ")[0]
    assert "| Method | s-a (sand) | s-b (clay) |" in drift
    # The least in size is bold: GPRFormer's 0 on s-a, the wheels' +4.0 on s-b (the oracle never).
    assert "| Wheel encoders | -1.0 | **+4.0** |" in drift
    assert "| GPRFormer | **0.0** | - |" in drift
    assert "| Oracle (floor) | 0.0 | 0.0 |" in drift
    with pytest.raises(ParameterError, match="method"):
        table.drift("nobody", "s-a")
    with pytest.raises(ParameterError, match="sequence"):
        table.drift(WHEELS, "s-c")


def test_the_published_figures_are_the_papers_and_stand_apart(tiny: dict[str, Path]) -> None:
    text = displacement_table(hand_rows(), tiny, site_of={"s-b": "clay"}).to_markdown()
    ours, published = text.split("## Published (paper): real data, for reference")
    assert "20.65" not in ours and "not comparable column by column" in published
    assert "| Method | 12-17-01-44 | 15-14-58-25 | 15-15-42-09 | 15-15-55-14 |" in published
    assert "| Wheel Encoder | 20.65 | 27.42 | 29.89 | 29.62 |" in published
    assert "| Wick.* | - | 23.56 | 22.46 | 19.37 |" in published
    assert "| GPRFormer (Ours) | 15.59 | 13.32 | 16.92 | 17.58 |" in published
    assert "| Method | Seq 1 | Seq 3 | Seq 7 | Seq 9 |" in published
    assert "| Wheel Encoder | 9.72 | 4.12 | 4.20 | 3.55 |" in published
    assert "| Wick.* | 22.02 | 18.32 | 14.54 | 14.09 |" in published
    assert "| GPRFormer (Ours) | 8.62 | 7.64 | 6.51 | 5.98 |" in published


@pytest.mark.skipif(not PAPER.is_file(), reason="the paper's source is not beside the checkout")
def test_the_published_constants_are_the_papers_table() -> None:
    tex = PAPER.read_text()
    table = tex[tex.index(r"\label{table:rmse-comp}") :].split(r"\end{tabular}")[0]

    def cells(line: str) -> list[str]:
        parts = [re.sub(r"\\textbf\{(.*?)\}|\\cite\{.*?\}", r"\1", c).strip() for c in line.split("&")]
        return [p.rstrip("\\").strip() for p in parts if p.strip()]

    rows = [cells(line) for line in table.splitlines() if "&&" in line and "multicolumn" not in line]
    header, *methods = rows
    marslgpr, cmu = PUBLISHED
    assert header[1:] == [*cmu.columns, *marslgpr.columns]
    for (name, cmu_values), (_, mars_values), line in zip(cmu.rows, marslgpr.rows, methods, strict=True):
        assert line[0].startswith(name.split(" (")[0])
        expected = ["-" if v is None else f"{v:.2f}" for v in (*cmu_values, *mars_values)]
        assert line[1:] == expected


def test_the_csv_holds_every_figure(tiny: dict[str, Path]) -> None:
    table = displacement_table(hand_rows(), tiny, site_of={"s-b": "clay"})
    lines = list(csv.DictReader(io.StringIO(table.to_csv())))
    ours = [line for line in lines if line["source"] == "ours"]
    assert len(ours) == 2 * 3 * 5  # two tables, three rows, five columns
    got = {(line["table"], line["method"], line["column"]): line for line in ours}
    for key, figures in (("cumulative", CUMULATIVE), ("step", STEP)):
        for column, expected in (("s-a (sand)", figures["s-a"]), ("s-b (clay)", figures["s-b"]), (ALL, figures[ALL])):
            assert float(got[(key, WHEELS, column)]["rmse_mm"]) == pytest.approx(expected)
    assert got[("cumulative", GPRFORMER, "s-b (clay)")]["rmse_mm"] == ""
    assert float(got[("cumulative", WHEELS, "s-b (clay)")]["drift_percent"]) == pytest.approx(4.0)
    # A drift on the cumulative table's lines of one sequence only.
    assert (
        got[("cumulative", WHEELS, ALL)]["drift_percent"] == got[("step", WHEELS, "s-a (sand)")]["drift_percent"] == ""
    )
    assert got[("cumulative", GPRFORMER, ALL)]["complete"] == "False"
    assert got[("step", WHEELS, "clay")]["sequences"] == "s-b" and got[("step", WHEELS, ALL)]["steps"] == "9"
    paper = [line for line in lines if line["source"].startswith("paper")]
    assert len(paper) == 2 * 3 * 4
    wick = {line["column"]: line["rmse_mm"] for line in paper if line["method"] == "Wick.*"}
    assert wick["12-17-01-44"] == "" and wick["Seq 9"] == "14.09"


def test_rows_with_variances_get_their_calibration(tiny: dict[str, Path], tmp_path: Path) -> None:
    # s-a's windows are each 2 mm off (0.198 m over 0.2 m): two with a standard deviation of
    # 3 mm (within 1 sigma), two of 1.5 mm (within 2 only). z²: 4/9 twice, 16/9 twice.
    variance = np.array([3e-3, 3e-3, 1.5e-3, 1.5e-3]) ** 2
    rows = {GPRFORMER: [_windows("s-a", 0.198, 4, variance)], WHEELS: [_windows("s-a", 0.198, 4)]}
    table = displacement_table(rows, tiny, site_of={"s-b": "clay"})
    assert list(table.calibration) == [GPRFORMER]
    result = table.calibration[GPRFORMER]
    assert (result.count, result.within_1sigma, result.within_2sigma) == (4, 0.5, 1.0)
    assert result.mean_z2 == pytest.approx((4 / 9 + 16 / 9) / 2)
    text = table.to_markdown()
    assert "| GPRFormer | 4 | 0.500 | 1.000 | 1.11 |" in text and "| calibrated Gaussian | | 0.683 | 0.954 |" in text
    written = table.write(tmp_path / "report", plots=False)
    assert [p.name for p in written] == ["displacement.md", "displacement.csv", "calibration.csv"]
    assert (tmp_path / "report" / "calibration.csv").read_text().splitlines()[1].startswith("GPRFormer,4,0,0.5,1.0,")


def _png_size(path: Path) -> tuple[int, int]:
    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and data[12:16] == b"IHDR" and data.endswith(b"IEND\xaeB`\x82")
    return int.from_bytes(data[16:20], "big"), int.from_bytes(data[20:24], "big")


def test_write_gives_the_report_and_a_figure_per_sequence(tiny: dict[str, Path], tmp_path: Path) -> None:
    pytest.importorskip("matplotlib")
    table = displacement_table(hand_rows(), tiny, site_of={"s-b": "clay"})
    out = tmp_path / "report"
    written = table.write(out)
    names = [p.name for p in written]
    assert names == [
        "displacement.md",
        "displacement.csv",
        "displacement.png",
        "displacement-s-a.png",
        "displacement-s-b.png",
    ]
    assert sorted(p.name for p in out.iterdir()) == sorted(names)  # nothing else, no partial files
    assert (out / "displacement.md").read_text() == table.to_markdown()
    assert (out / "displacement.csv").read_text() == table.to_csv()
    width, height = _png_size(out / "displacement.png")
    one_width, one_height = _png_size(out / "displacement-s-a.png")
    assert width == one_width > 1000 and height > 1.7 * one_height  # two sequences, one row each


def test_the_figure_draws_the_reference_and_each_row(tiny: dict[str, Path]) -> None:
    pytest.importorskip("matplotlib")
    from marslgpr_data.baselines.plots import REFERENCE, displacement_figure

    table = displacement_table(hand_rows(), tiny, site_of={"s-b": "clay"})
    fig = displacement_figure([table.curves("s-a")])
    cumulative, step = fig.axes
    assert (cumulative.get_label(), step.get_label()) == ("cumulative", "step")
    lines = {line.get_label(): line for line in cumulative.get_lines()}
    assert list(lines) == [REFERENCE, WHEELS, GPRFORMER, ORACLE]
    np.testing.assert_allclose(lines[REFERENCE].get_ydata(), [0, 0.1, 0.2, 0.3, 0.4, 0.5])
    np.testing.assert_allclose(lines[WHEELS].get_ydata(), [0.099, 0.198, 0.297, 0.396, 0.495])
    np.testing.assert_allclose(lines[WHEELS].get_xdata(), 0.6 * np.arange(1, 6), rtol=1e-6)
    steps = {line.get_label(): line for line in step.get_lines()}
    np.testing.assert_allclose(steps[WHEELS].get_ydata(), np.full(5, 99.0))  # mm
    assert [t.get_text() for t in fig.legends[0].get_texts()] == [REFERENCE, WHEELS, GPRFORMER, ORACLE]
    # A row whose first window comes late starts on the reference there (0.1 m after step 1), and
    # a step it does not score (3) is a gap in its line.
    late = WindowPredictions("s-a", np.array([1, 3, 4]), np.array([0.1, 0.1, 0.1]), 1)
    table = displacement_table({WICK: [late]}, tiny, site_of={"s-b": "clay"})
    cumulative, _ = displacement_figure([table.curves("s-a")]).axes
    line = next(x for x in cumulative.get_lines() if x.get_label() == WICK)
    np.testing.assert_allclose(line.get_ydata(), [0.2, NAN, 0.3, 0.4])
    np.testing.assert_allclose(line.get_xdata(), [1.2, NAN, 2.4, 3.0], rtol=1e-6)


def test_without_matplotlib_the_plots_name_the_extra(
    tiny: dict[str, Path], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    table = displacement_table(hand_rows(), tiny, site_of={"s-b": "clay"})
    for name in [m for m in sys.modules if m == "matplotlib" or m.startswith("matplotlib.")]:
        monkeypatch.delitem(sys.modules, name)
    monkeypatch.setitem(sys.modules, "matplotlib", None)  # import matplotlib raises ImportError
    with pytest.raises(UsageError, match=r"^plotting needs matplotlib: pip install 'marslgpr-data\[plot\]'$"):
        table.write(tmp_path / "report")
    assert not (tmp_path / "report").exists()  # refused before anything was written
    assert [p.name for p in table.write(tmp_path / "report", plots=False)] == ["displacement.md", "displacement.csv"]


def test_predictions_files_give_the_same_table(tiny: dict[str, Path], tmp_path: Path) -> None:
    paths = []
    for method, predictions in hand_rows().items():
        for p in predictions:
            with open_sequence(tiny[p.sequence]) as f:
                stamped = with_stamps(p, f.read("gpr/stamps"))
            target = tmp_path / f"{method.split()[0]}-{p.sequence}.h5"
            paths.append(write_predictions(target, stamped, model=method, config={}))
    rows = load_rows(paths)
    assert list(rows) == [WHEELS, GPRFORMER, ORACLE]
    again = displacement_table(rows, list(tiny.values()), site_of={"s-b": "clay"})
    assert again.to_markdown() == displacement_table(hand_rows(), tiny, site_of={"s-b": "clay"}).to_markdown()
    with pytest.raises(DataError, match=r"Wheel encoders on s-a again \(also in "):
        load_rows([paths[0], paths[0]])


def test_what_cannot_be_tabled_says_why(tiny: dict[str, Path]) -> None:
    with pytest.raises(ParameterError, match=r"^rows GPRFormer: has predictions for 's-c', not a test sequence"):
        displacement_table({GPRFORMER: [_windows("s-c", 0.2, 4)]}, tiny)
    with pytest.raises(ParameterError, match=r"^rows GPRFormer: has two sets of predictions for s-a"):
        displacement_table({GPRFORMER: [_windows("s-a", 0.2, 4), _windows("s-a", 0.2, 4)]}, tiny)
    with pytest.raises(ParameterError, match=r"^rows GPRFormer on s-b: starts name windows outside"):
        displacement_table({GPRFORMER: [_windows("s-b", 0.2, 4)]}, tiny)
    with pytest.raises(ParameterError, match=r"^files give .*s-a.h5 as sequence 's-a' \(the file's own name\)"):
        displacement_table({}, {"other": tiny["s-a"]})
    with pytest.raises(ParameterError, match=r"^files name a sequence twice: s-a"):
        displacement_table({}, [tiny["s-a"], tiny["s-a"]])
    with pytest.raises(DataError, match="no such file"):
        displacement_table({}, [tiny["s-a"].with_name("gone.h5")])
    # Without site_of, s-b has no site: its column is its name, and no site is pooled alone.
    table = displacement_table({WHEELS: hand_rows()[WHEELS]}, tiny)
    assert [c.label for c in table.columns] == ["s-a (sand)", "s-b", ALL]


def test_a_converted_sequence_gets_its_site_from_the_manifest_beside_its_sources(h5_world: Path) -> None:
    """A real conversion: sites from synth's manifest (found from the file's source_root), and the
    true window displacements scored as the metric scores them."""
    files = sorted(h5_world.glob("*.h5"))
    rows: dict[str, list[WindowPredictions]] = {ORACLE: []}
    expected = {}
    for path in files:
        with open_sequence(path) as f:
            reference = f.read("aligned/displacement")
        starts = np.arange(reference.size - 9)
        truth = window_truth(starts, 9, reference)
        rows[ORACLE].append(WindowPredictions(path.stem, starts, truth, 9))
        expected[path.stem] = DisplacementMetric(9).process(path.stem, starts, truth, reference).cumulative_rmse_mm
    table = displacement_table(rows, files)
    sites = {s.name: s.site for s in table.sequences}
    assert set(sites.values()) == {"wash", "sand"}
    for column in table.columns[: len(files)]:
        assert table.cell(ORACLE, column).rmse_mm == pytest.approx(expected[column.sequences[0]])
        assert column.label == f"{column.sequences[0]} ({sites[column.sequences[0]]})"


def test_reading_predictions_and_tabling_them_needs_no_torch() -> None:
    """The EKF and `evaluate` read predictions without torch: not even indirectly (the loaders)."""
    modules = "marslgpr_data.baselines.predictions, marslgpr_data.baselines.evaluation, marslgpr_data.baselines.plots"
    code = (
        f"import sys; import {modules}, marslgpr_data.metrics; "
        "print(sorted(m for m in ('torch', 'marslgpr_data.datasets', 'lightning') if m in sys.modules))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert ast.literal_eval(out.strip()) == []
