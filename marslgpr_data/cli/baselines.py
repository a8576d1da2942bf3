"""`marslgpr-data train`, `evaluate` and `export`: the paper's baselines on converted sequences."""

from __future__ import annotations

import json
import tomllib
from pathlib import Path
from typing import Any

import click
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

from ..errors import ConfigError, UsageError
from ._common import app, note, quiet, say, stderr, stop

MODEL_NAMES = ("gprformer", "wick")
"""The names of ``baselines.models.MODELS`` (a test keeps them equal; importing it here would import torch)."""


def read_config_file(path: Path) -> dict[str, Any]:
    """A model config table from a TOML or JSON file (by its suffix)."""
    if not path.is_file():
        raise UsageError(f"{path}: no such config file")
    try:
        text = path.read_text()
        values = json.loads(text) if path.suffix == ".json" else tomllib.loads(text)
    except (OSError, UnicodeDecodeError, json.JSONDecodeError, tomllib.TOMLDecodeError) as exc:
        raise ConfigError(
            f"{path}: not a readable {'JSON' if path.suffix == '.json' else 'TOML'} table ({exc})"
        ) from None
    if not isinstance(values, dict):
        raise ConfigError(f"{path}: must hold a table of config names and values")
    return values


def _progress() -> Progress:
    return Progress(
        TextColumn("{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TextColumn("loss {task.fields[loss]}  lr {task.fields[lr]}  {task.fields[rate]} windows/s"),
        TimeRemainingColumn(),
        console=stderr,
        disable=quiet(),
    )


class TrainingDisplay:
    """A training's progress bar (epoch, loss, learning rate, windows/s, time left) and a line
    an epoch saying where its time went; ``on_step``/``on_epoch`` are ``train``'s callbacks."""

    def __init__(self) -> None:
        self.progress = _progress()
        self.task: Any = None

    def on_step(self, p: Any) -> None:
        if self.task is None:
            self.progress.start()
            self.task = self.progress.add_task("", total=p.steps * (p.epochs - p.epoch + 1), loss="-", lr="-", rate="-")
        self.progress.update(
            self.task,
            advance=1,
            description=f"epoch {p.epoch}/{p.epochs}",
            loss=f"{p.loss:.3g}",
            lr=f"{p.learning_rate:.2g}",
            rate=f"{p.windows_per_s:,.0f}",
        )

    def on_epoch(self, r: Any) -> None:
        if quiet():
            return
        val = "" if r.val_loss is None else f", validation loss {r.val_loss:.4g}"
        self.progress.console.print(
            f"epoch {r.epoch}: training loss {r.train_loss:.4g}{val} ({r.seconds:.1f} s, "
            f"{r.windows_per_s:,.0f} windows/s; data {r.data_s:.1f} s, forward {r.forward_s:.1f} s, "
            f"backward {r.backward_s:.1f} s)",
            markup=False,
            highlight=False,
        )

    def stop(self) -> None:
        stop(self.progress)


@app.command()
@click.argument("model", type=click.Choice(MODEL_NAMES))
@click.option("--data", required=True, type=click.Path(path_type=Path), help="Directory of converted .h5 sequences.")
@click.option("--out", required=True, type=click.Path(path_type=Path), help="Run directory to write (new or empty).")
@click.option("--epochs", type=int, help="Epochs to train (default: the config's).")
@click.option(
    "--config", "config_file", type=click.Path(path_type=Path), help="TOML or JSON table of config keys to change."
)
@click.option("--seed", type=int, help="Seed of the weights, the validation draw and the shuffling (default: 0).")
@click.option(
    "--device", default="auto", show_default=True, help="auto (CUDA when a GPU is there, else the CPU), cpu or cuda."
)
@click.option("--resume", is_flag=True, help="Continue the run in --out after its last finished epoch.")
@click.option("--workers", type=int, default=0, show_default=True, help="DataLoader worker processes.")
@click.option(
    "--threads",
    type=int,
    help="CPU threads for torch (default: torch's own, or with --resume the run's). A CPU run is the "
    "same bit for bit only at the same number of threads.",
)
@click.option(
    "--keep-checkpoints",
    default="2",
    show_default=True,
    help="How many of the last epochs' checkpoints to keep, or 'all'.",
)
def train(
    model: str,
    data: Path,
    out: Path,
    epochs: int | None,
    config_file: Path | None,
    seed: int | None,
    device: str,
    resume: bool,
    workers: int,
    threads: int | None,
    keep_checkpoints: str,
) -> None:
    """Train MODEL (gprformer or wick) on the train split of --data into the run directory --out.

    The config is the paper's unless --config changes keys of it (see docs/baselines.md for
    every key); --epochs and --seed override the file. Whole sequences of the train split are
    held out for validation (the config's val_sequences; the end of a lone one). Each epoch
    ends in a checkpoint (checkpoints/epoch-NNNN.pt, with the full config) and a row of
    history.csv; run.json says the model, config, toolkit version, seed, device, CPU threads and
    every data file with its sha256. Ctrl-C stops after the current step, keeping the finished
    epochs; --resume continues from the last of them at the run's number of threads, and on the
    CPU gives the same weights as an uninterrupted run.
    """
    from ..baselines.models import model_kind
    from ..baselines.runs import open_run
    from ..baselines.training import train as train_model

    if not data.exists():
        raise UsageError(f"{data}: no such directory of converted sequences")
    if workers < 0:
        raise UsageError(f"--workers must be at least 0, not {workers}")
    keep = None if keep_checkpoints == "all" else _whole("--keep-checkpoints", keep_checkpoints)
    if epochs is not None and epochs < 1:
        raise UsageError(f"--epochs must be at least 1, not {epochs}")
    if seed is not None and seed < 0:
        raise UsageError(f"--seed must be at least 0, not {seed}")
    if threads is not None and threads < 1:
        raise UsageError(f"--threads must be at least 1, not {threads}")
    resumed = open_run(out) if resume else None
    if threads is None and resumed is not None:
        threads = resumed.cpu_threads
    if threads is not None:
        import torch

        torch.set_num_threads(threads)
    kind = model_kind(model)
    config = None
    if not resume or config_file or epochs is not None or seed is not None:
        table = resumed.config.to_dict() if resumed else {}  # what is given must match the run's
        table.update(read_config_file(config_file) if config_file else {})
        try:
            config = kind.configure(table, epochs=epochs, seed=seed)
        except ConfigError as exc:
            raise ConfigError(f"{config_file}: {exc}" if config_file else str(exc)) from None
    display = TrainingDisplay()
    trained: list[int] = []

    def on_epoch(r: Any) -> None:
        trained.append(r.epoch)
        display.on_epoch(r)

    try:
        run = train_model(
            data,
            out,
            kind,
            config,
            device=device,
            resume=resume,
            keep_checkpoints=keep,
            num_workers=workers,
            on_step=display.on_step,
            on_epoch=on_epoch,
        )
    except KeyboardInterrupt:
        display.stop()
        if (out / "run.json").is_file():
            note(
                f"stopped; the finished epochs are kept: continue with `marslgpr-data train {model} "
                f"--data {data} --out {out} --resume`"
            )
        raise
    finally:
        display.stop()
    last = run.history[-1] if run.history else None
    if not trained:
        note(f"nothing to do: {out} has finished all {run.config.epochs} epochs")
    elif last is not None:
        note(
            f"{run.kind.title}: {len(run.history)} epochs, final training loss {last.train_loss:.4g}"
            + ("" if last.val_loss is None else f", validation loss {last.val_loss:.4g}")
        )
    say(str(run.path))


def _whole(flag: str, value: str) -> int:
    try:
        number = int(value)
    except ValueError:
        raise UsageError(f"{flag} must be a whole number or 'all', not {value!r}") from None
    if number < 1:
        raise UsageError(f"{flag} must be at least 1, not {number}")
    return number


@app.command()
@click.argument("runs", nargs=-1, required=True, type=click.Path(path_type=Path))
@click.option("--data", required=True, type=click.Path(path_type=Path), help="Directory of converted .h5 sequences.")
@click.option(
    "--split", default="test", show_default=True, type=click.Choice(["train", "test"]), help="Split to score."
)
@click.option("--device", default="cpu", show_default=True, help="auto, cpu or cuda.")
@click.option("--plots/--no-plots", default=True, show_default=True, help="Also draw the PNGs (needs matplotlib).")
def evaluate(runs: tuple[Path, ...], data: Path, split: str, device: str, plots: bool) -> None:
    """Score the trained RUNS on a split of --data, beside the rows that need no model.

    Each run predicts every window of the split (its last checkpoint) into
    RUN/predictions/SPLIT/<sequence>.h5; the table of the paper (cumulative displacement RMSE per
    test sequence, per site and over the split, and the per-step RMSE), with the wheel encoders,
    calibrated wheels, the mean predictor and the oracle beside the runs and the paper's
    published figures below, goes to RUN/evaluation/SPLIT/ of every run as displacement.md and
    .csv, with PNG plots of the per-step and cumulative displacement of each sequence. A run is
    never scored on a sequence it trained or validated on.
    """
    from ..baselines.run_evaluation import EVALUATION, evaluate_runs

    for path in (data, *runs):
        if not path.exists():
            raise UsageError(f"{path}: no such directory")
    table = evaluate_runs(runs, data, split=split, device=device, plots=plots, on_run=lambda p: note(f"predicting {p}"))
    say(table.to_markdown())
    for run in runs:
        note(f"written: {run / EVALUATION / split}")


@app.command()
@click.argument("run", type=click.Path(path_type=Path))
@click.option("--onnx", "onnx_out", is_flag=True, required=True, help="Write RUN/model.onnx (the one format so far).")
@click.option("--epoch", type=int, help="Checkpoint to export (default: the last).")
def export(run: Path, onnx_out: bool, epoch: int | None) -> None:
    """Export the trained model of RUN to ONNX (RUN/model.onnx), checked against PyTorch.

    The graph takes `bscan` of shape (batch, window, samples), any batch, and gives
    `displacement` (and `log_var` for a heteroscedastic model). ONNX Runtime's output on a
    batch of the run's shape is compared with PyTorch's, and the largest difference printed.
    Needs the onnx extra (pip install 'marslgpr-data[onnx]'); see docs/baselines.md.
    """
    import torch

    from ..baselines.export import export_onnx, max_difference
    from ..baselines.inference import load_model
    from ..baselines.runs import open_run

    net = load_model(open_run(run), epoch)
    target = export_onnx(net, run / "model.onnx")
    example = torch.randn(4, net.config.window, net.config.samples, generator=torch.Generator().manual_seed(0))
    note(f"ONNX Runtime against PyTorch on a batch of 4: largest difference {max_difference(net, target, example):.2e}")
    say(str(target))
