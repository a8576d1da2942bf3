"""``evaluate_runs``: trained runs on a split, beside the rows that need no model.

For each run it predicts every window of the split's sequences with the run's last checkpoint
and writes one predictions file a sequence (``RUN_DIR/predictions/<split>/<sequence>.h5``);
then it scores every run together with the wheel encoders, the calibrated wheels (a slip
factor a site, learned on the train split), the mean predictor (the mean training window
displacement for every window) and the oracle (the metric's floor), and writes the table and
the plots into each run's ``evaluation/<split>/`` (``DisplacementTable.write``). A sequence a
run trained or validated on is never scored as its test. ``score_runs`` does the same and
writes nothing: the table of runs on other data, leaving their own evaluation as it was.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

from .. import interrupt
from ..datasets import SequenceDataset
from ..datasets.sequence_dataset import converted_sequences
from ..errors import DataError, ParameterError, UsageError
from ..h5 import open_sequence
from .evaluation import CALIBRATED, ORACLE, WHEELS, DisplacementTable, displacement_table, file_site
from .inference import dataset_for, load_model, predict
from .predictions import WindowPredictions, with_stamps, write_predictions
from .runs import Run, open_run
from .wheels import calibrated, mean_predictor, oracle, slip_factors, wheels

MEAN = "Mean predictor"
PREDICTIONS = "predictions"
EVALUATION = "evaluation"


@dataclass(frozen=True)
class RunRow:
    """One run's row of the table."""

    run: Run
    title: str
    predictions: list[WindowPredictions]


def evaluate_runs(
    run_dirs: Sequence[str | Path],
    data: str | Path,
    *,
    split: str = "test",
    device: str = "cpu",
    plots: bool = True,
    on_run: Callable[[Path], None] | None = None,
) -> DisplacementTable:
    """Predict ``split`` of ``data`` with every run, write the predictions and the table into
    every run, and return the table. Nothing is written until every run is predicted and the
    table is made, so an error or a Ctrl-C on the way leaves each run's evaluation as it was."""
    scored = score_runs(run_dirs, data, split=split, device=device, on_run=on_run)
    for row in scored.rows:
        _write_predictions(row.run, row.title, row.predictions, scored.files, split)
        scored.table.write(row.run.path / EVALUATION / split, plots=plots)
    return scored.table


@dataclass(frozen=True)
class ScoredRuns:
    """What ``score_runs`` found: the table, each run's row and the split's files."""

    table: DisplacementTable
    rows: list[RunRow]
    files: dict[str, Path]


def score_runs(
    run_dirs: Sequence[str | Path],
    data: str | Path,
    *,
    split: str = "test",
    device: str = "cpu",
    on_run: Callable[[Path], None] | None = None,
) -> ScoredRuns:
    """Predict ``split`` of ``data`` with every run's last checkpoint and score it beside the
    rows that need no model, writing nothing (``evaluate_runs`` writes)."""
    if not run_dirs:
        raise UsageError("give at least one run directory")
    paths = [Path(p).resolve() for p in run_dirs]
    twice = sorted({str(p) for p in paths if paths.count(p) > 1})
    if twice:
        raise UsageError(f"{', '.join(twice)}: given twice; give each run once")
    runs = [open_run(Path(p)) for p in run_dirs]
    known = converted_sequences(data)
    files = {name: path for name, (path, s) in known.items() if s == split}
    if not files:
        raise UsageError(f"{data}: no sequence of the {split} split")
    for run in runs:
        seen = sorted(set(files) & {f["sequence"] for f in run.record["data"]["files"]})
        if seen:
            raise UsageError(
                f"{run.path}: trained or validated on {', '.join(seen)}, which {data} puts in its {split} split; "
                "score a run only on sequences it has not seen"
            )
    sites = _sites(known)
    titles = run_titles(runs)
    rows: list[RunRow] = []
    for run, title in zip(runs, titles, strict=True):
        if on_run is not None:
            on_run(run.path)
        net = load_model(run, device=device)
        predictions = predict(net, dataset_for(net, str(data), split))
        rows.append(RunRow(run, title, predictions))
        interrupt.checkpoint()

    # The model-free rows over the windows of the first GPRFormer run (the paper's k), else k = 10.
    window = next((r.run.config.window for r in rows if r.run.kind.name == "gprformer"), 10)
    test = SequenceDataset(data, split=split, window=window, filters=None)
    train = SequenceDataset(data, split="train", window=window, filters=None)
    table_rows: dict[str, list[WindowPredictions]] = {WHEELS: wheels(test)}
    try:
        table_rows[CALIBRATED] = calibrated(test, slip_factors(train, sites.__getitem__), sites.__getitem__)
    except (DataError, ParameterError) as exc:  # no wheels to learn from, or a site not trained on
        warnings.warn(f"no {CALIBRATED} row: {exc}", stacklevel=2)
    table_rows[MEAN] = mean_predictor(train, test)
    for row in sorted(rows, key=lambda r: r.run.kind.name == "gprformer"):  # Wick.* before GPRFormer, as the paper
        table_rows[row.title] = row.predictions
    table_rows[ORACLE] = oracle(test)
    return ScoredRuns(displacement_table(table_rows, files, site_of=sites), rows, files)


def run_titles(runs: Sequence[Run]) -> list[str]:
    """Each run's row name: the model's title, with the run directory where titles repeat (its
    path where names repeat too)."""
    titles = [r.kind.title for r in runs]
    names = [r.path.name for r in runs]
    return [
        title
        if titles.count(title) == 1
        else f"{title} ({run.path.name if names.count(run.path.name) == 1 else run.path})"
        for title, run in zip(titles, runs, strict=True)
    ]


def _sites(known: dict[str, tuple[Path, str | None]]) -> dict[str, str]:
    """Each sequence's site, where a manifest gives it, else ``unknown``."""
    sites = {}
    for name, (path, _) in known.items():
        with open_sequence(path) as f:
            sites[name] = file_site(f) or "unknown"
    return sites


def _write_predictions(
    run: Run, title: str, predictions: list[WindowPredictions], files: dict[str, Path], split: str
) -> None:
    out = run.path / PREDICTIONS / split
    out.mkdir(parents=True, exist_ok=True)
    record = {k: run.record[k] for k in ("model", "title", "seed", "toolkit", "torch", "created", "data")}
    record["epoch"] = run.last_epoch()
    for p in predictions:
        with open_sequence(files[p.sequence]) as f:
            stamps = f.read("gpr/stamps")
        write_predictions(
            out / f"{p.sequence}.h5", with_stamps(p, stamps), model=title, config=run.config.to_dict(), run=record
        )
