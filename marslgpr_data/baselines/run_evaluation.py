"""``evaluate_runs``: trained runs on a split, beside the rows that need no model.

For each run it predicts every window of the split's sequences with the run's last checkpoint
and writes one predictions file a sequence (``RUN_DIR/predictions/<sequence>.h5``); then it
scores every run together with the wheel encoders, the calibrated wheels (a slip factor a site,
learned on the train split), the mean predictor (the mean training window displacement for
every window) and the oracle (the metric's floor), and writes the table and the plots into
each run's ``evaluation/`` (``DisplacementTable.write``).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

from .. import interrupt
from ..datasets import SequenceDataset
from ..datasets.sequence_dataset import converted_sequences
from ..errors import UsageError
from ..h5 import open_sequence
from .evaluation import CALIBRATED, GPRFORMER, ORACLE, WHEELS, DisplacementTable, displacement_table, file_site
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
    every run, and return the table."""
    if not run_dirs:
        raise UsageError("give at least one run directory")
    runs = [open_run(Path(p)) for p in run_dirs]
    known = converted_sequences(data)
    files = {name: path for name, (path, s) in known.items() if s == split}
    if not files:
        raise UsageError(f"{data}: no sequence of the {split} split")
    sites = _sites(known)
    rows: list[RunRow] = []
    titles = [r.kind.title for r in runs]
    for run in runs:
        if on_run is not None:
            on_run(run.path)
        net = load_model(run, device=device)
        predictions = predict(net, dataset_for(net, str(data), split))
        title = run.kind.title if titles.count(run.kind.title) == 1 else f"{run.kind.title} ({run.path.name})"
        rows.append(RunRow(run, title, predictions))
        _write_predictions(run, title, predictions, files)
        interrupt.checkpoint()

    # The model-free rows over the windows of the first GPRFormer run (the paper's k), else k = 10.
    window = next((r.run.config.window for r in rows if r.title.startswith(GPRFORMER)), 10)
    test = SequenceDataset(data, split=split, window=window, filters=None)
    train = SequenceDataset(data, split="train", window=window, filters=None)
    table_rows: dict[str, list[WindowPredictions]] = {WHEELS: wheels(test)}
    table_rows[CALIBRATED] = calibrated(test, slip_factors(train, sites.__getitem__), sites.__getitem__)
    table_rows[MEAN] = mean_predictor(train, test)
    for row in sorted(rows, key=lambda r: r.title.startswith(GPRFORMER)):  # Wick.* before GPRFormer, as the paper
        table_rows[row.title] = row.predictions
    table_rows[ORACLE] = oracle(test)
    table = displacement_table(table_rows, files, site_of=sites)
    for run in runs:
        table.write(run.path / EVALUATION, plots=plots)
    return table


def _sites(known: dict[str, tuple[Path, str | None]]) -> dict[str, str]:
    """Each sequence's site, where a manifest gives it, else ``unknown``."""
    sites = {}
    for name, (path, _) in known.items():
        with open_sequence(path) as f:
            sites[name] = file_site(f) or "unknown"
    return sites


def _write_predictions(run: Run, title: str, predictions: list[WindowPredictions], files: dict[str, Path]) -> None:
    out = run.path / PREDICTIONS
    out.mkdir(exist_ok=True)
    record = {k: run.record[k] for k in ("model", "title", "seed", "toolkit", "torch", "created", "data")}
    record["epoch"] = run.last_epoch()
    for p in predictions:
        with open_sequence(files[p.sequence]) as f:
            stamps = f.read("gpr/stamps")
        write_predictions(
            out / f"{p.sequence}.h5", with_stamps(p, stamps), model=title, config=run.config.to_dict(), run=record
        )
