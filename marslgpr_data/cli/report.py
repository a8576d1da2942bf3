"""`marslgpr-data reproduce` and `demo`: the paper's experiments in one report, and the whole
chain (synthesize, convert, train, evaluate, EKF, report) on a small synthetic world."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import click

from ..errors import UsageError
from ._common import app, note, quiet, say, stderr
from .baselines import MODEL_NAMES, TrainingDisplay, read_config_file

DEMO_SIZES: dict[str, dict[str, Any]] = {
    "quick": {"sequences": 8, "duration": 150.0, "gprformer_epochs": 4, "wick_epochs": 2},
    "full": {"sequences": 16, "duration": 300.0, "gprformer_epochs": 10, "wick_epochs": 4},
}
"""The demo's synthetic world and training: two or four sequences a site, one a site for the test split."""
DEMO_GPRFORMER = {"direction": "magnitude", "learning_rate": 3e-4, "lr_warmup_steps": 20}
"""The demo's GPRFormer training (the sign of motion from the encoders: a B-scan looks the same
driven backwards; a higher rate than the paper's, for a training of minutes)."""


def demo_commands(out: Path, quick: bool, seed: int = 2026) -> list[list[str]]:
    """The ``synth`` and ``convert`` command lines the demo runs (its raw bags into OUT/raw, the
    converted files into OUT/h5; the last four sequences, one a site, are the test split)."""
    size = DEMO_SIZES["quick" if quick else "full"]
    return [
        [
            "synth",
            str(out / "raw"),
            *("--sequences", str(size["sequences"]), "--duration", str(size["duration"])),
            *("--seed", str(seed), "--test-sequences", "4"),
        ],
        ["convert", str(out / "raw"), str(out / "h5")],
    ]


DEMO_MARK = ".marslgpr-demo"
"""The file by which a directory says a demo made it, so a second demo may clear it."""
DEMO_PARTS = ("raw", "h5", "report")


def _clear_demo_dir(out: Path) -> None:
    """Make ``out`` an empty demo directory: a new or empty one, or one that holds nothing but
    what an earlier demo made (its ``DEMO_MARK`` file and the directories ``DEMO_PARTS``), of
    which the parts are removed. Anything else is refused, so a demo never deletes a user's files."""
    import shutil
    import stat

    if out.is_symlink() or (out.exists() and not out.is_dir()):
        raise UsageError(f"{out}: is not a directory; give --out a directory for the demo")
    if out.exists() and any(out.iterdir()):
        mark = out / DEMO_MARK
        if not mark.exists() or not stat.S_ISREG(mark.lstat().st_mode):
            raise UsageError(f"{out}: exists and was not made by a demo; give another --out (or remove it)")
        others = sorted(p.name for p in out.iterdir() if p.name not in (DEMO_MARK, *DEMO_PARTS))
        parts = [out / part for part in DEMO_PARTS if (out / part).exists() or (out / part).is_symlink()]
        strange = [p.name for p in parts if p.is_symlink() or not p.is_dir()]
        if others or strange:
            raise UsageError(
                f"{out}: holds {', '.join(others + strange)} besides what a demo makes; "
                "give another --out, or move those away"
            )
        for part in parts:
            shutil.rmtree(part)
    out.mkdir(parents=True, exist_ok=True)
    (out / DEMO_MARK).write_text("made by marslgpr-data demo: a second demo replaces raw/, h5/ and report/ here\n")


def _run_reproduce(data: Path, out: Path, stopped: str, **kwargs: Any) -> Any:
    """``reproduce`` with a progress display a stage; ``stopped`` is what Ctrl-C prints."""
    from ..report import Callbacks, reproduce

    display: TrainingDisplay | None = None  # made on a training stage's first step

    def stage(what: str) -> None:
        nonlocal display
        if display is not None:
            display.stop()
        display = None
        note(f"== {what}")

    def step(p: Any) -> None:
        nonlocal display
        if display is None:
            display = TrainingDisplay()
        display.on_step(p)

    def epoch(r: Any) -> None:
        if display is not None:
            display.on_epoch(r)

    try:
        return reproduce(data, out, callbacks=Callbacks(stage, step, epoch), **kwargs)
    except KeyboardInterrupt:
        note(stopped)
        raise
    finally:
        if display is not None:
            display.stop()


def _summary(report: Any) -> None:
    if quiet():
        return
    table = report.trajectories
    columns = table.site_columns
    stderr.print("EKF RMSE ATE (m), aligned in yaw:", markup=False, highlight=False)
    for column in columns:
        figures = ", ".join(f"{m}: {table.ate_m(m, column):.3f}" for m in table.methods)
        stderr.print(f"  {column.label}: {figures}", markup=False, highlight=False)


@app.command()
@click.argument("data", type=click.Path(path_type=Path))
@click.option("--out", required=True, type=click.Path(path_type=Path), help="Report directory to write.")
@click.option(
    "--runs", "run_dirs", multiple=True, type=click.Path(path_type=Path), help="A trained run to use (repeatable)."
)
@click.option("--epochs", type=int, help="Epochs of every model trained (default: each config's, the paper's).")
@click.option(
    "--config",
    "config_files",
    multiple=True,
    type=(click.Choice(MODEL_NAMES), click.Path(path_type=Path)),
    metavar="MODEL FILE",
    help="A TOML or JSON table of config keys for MODEL's training (repeatable).",
)
@click.option("--ablations", is_flag=True, help="Also train and score the paper's ablation (Table V).")
@click.option(
    "--sweep", "sweeps", multiple=True, type=click.Choice(["alpha", "k"]), help="Also run a sweep (Figs. 7, 8)."
)
@click.option("--ekf-config", type=click.Path(path_type=Path), help="A TOML file of EKF settings (docs/ekf.md).")
@click.option("--device", default="auto", show_default=True, help="auto, cpu or cuda (training).")
@click.option("--plots/--no-plots", default=True, show_default=True, help="Also draw the PNGs (needs matplotlib).")
def reproduce(
    data: Path,
    out: Path,
    run_dirs: tuple[Path, ...],
    epochs: int | None,
    config_files: tuple[tuple[str, Path], ...],
    ablations: bool,
    sweeps: tuple[str, ...],
    ekf_config: Path | None,
    device: str,
    plots: bool,
) -> None:
    """Reproduce the paper's experiments on the converted sequences in DATA into --out.

    Trains Wick.* and GPRFormer on the train split (unless --runs gives trained runs; runs go to
    OUT/runs/ and a second call reuses the finished ones and resumes the others), scores every
    run on the test split beside the wheel encoders and the oracle, runs the EKF with the
    encoders and IMU alone and with each model's GPR displacements, times the models, and
    writes OUT/index.md, which links every table (Markdown and CSV, the paper's published
    figures beside) and picture. See docs/reproduce.md.
    """
    from ..baselines.ekf import EKFConfig

    if not data.exists():
        raise UsageError(f"{data}: no such directory of converted sequences")
    for run in run_dirs:
        if not run.exists():
            raise UsageError(f"{run}: no such run directory")
    if epochs is not None and epochs < 1:
        raise UsageError(f"--epochs must be at least 1, not {epochs}")
    configs = {model: read_config_file(path) for model, path in config_files}
    ekf = EKFConfig.load(ekf_config) if ekf_config else None
    report = _run_reproduce(
        data,
        out,
        f"stopped; the finished epochs of every run are kept in {out / 'runs'}: the same command goes on "
        "after the last of them",
        runs=run_dirs,
        epochs=epochs,
        configs=configs,
        ablations=ablations,
        sweeps=sweeps,
        ekf_config=ekf,
        device=device,
        plots=plots,
    )
    _summary(report)
    say(str(report.index))


@app.command()
@click.option(
    "--out", default=Path("demo-out"), show_default=True, type=click.Path(path_type=Path), help="Where to write."
)
@click.option("--quick", is_flag=True, help="A smaller world and shorter training (about 75 s).")
@click.option("--seed", default=2026, show_default=True, help="Seed of the synthetic world.")
@click.pass_context
def demo(ctx: click.Context, out: Path, quick: bool, seed: int) -> None:
    """Run the whole chain on a small synthetic Mars-analog world, and write the report.

    Synthesizes raw ROS1 bags of the four sites into OUT/raw, converts them into OUT/h5, trains
    GPRFormer and Wick.* briefly, evaluates them against the wheel encoders, runs the EKF with
    and without the GPR, and writes OUT/report/index.md: about 8 minutes on 2 CPU cores
    (--quick: about 75 s). OUT must be new, empty, or a directory an earlier demo made (it
    holds a .marslgpr-demo file and nothing but raw/, h5/ and report/), which is replaced.
    """
    size = DEMO_SIZES["quick" if quick else "full"]
    started = time.perf_counter()
    _clear_demo_dir(out)
    for args in demo_commands(out, quick, seed):
        note(f"== marslgpr-data {' '.join(args)}")
        command = app.commands[args[0]]
        with command.make_context(args[0], args[1:], parent=ctx) as sub:
            command.invoke(sub)
    report = _run_reproduce(
        out / "h5",
        out / "report",
        "stopped; run the demo again to start it over",
        configs={
            "gprformer": {**DEMO_GPRFORMER, "epochs": size["gprformer_epochs"]},
            "wick": {"epochs": size["wick_epochs"]},
        },
        device="cpu",
    )
    _summary(report)
    note(f"demo finished in {time.perf_counter() - started:.0f} s; the report: {report.index}")
    say(str(report.index))
