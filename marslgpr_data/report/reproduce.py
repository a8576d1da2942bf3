"""``reproduce``: the paper's experiments on a directory of converted sequences, in one report.

It trains what is missing (Wick.* and GPRFormer, unless runs are given; the ablation's and the
sweeps' GPRFormer variants when asked), evaluates every run on the test split beside the rows
that need no model, runs the EKF with and without each model's displacements, times the models,
and writes one report directory (``docs/reproduce.md`` lists its files). Runs live in
``OUT/runs/<name>``: a second call reuses the finished ones and resumes the unfinished.
"""

from __future__ import annotations

import datetime
import warnings
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from .. import __version__, interrupt
from ..atomic import write_text
from ..baselines.ekf import EKFConfig
from ..baselines.evaluation import ORACLE, DisplacementTable
from ..baselines.models import model_kind
from ..baselines.predictions import WindowPredictions, read_predictions
from ..baselines.run_evaluation import PREDICTIONS, evaluate_runs, run_titles
from ..baselines.runs import Run, open_run
from ..baselines.training import EpochRecord, StepProgress, train
from ..baselines.wheels import oracle
from ..datasets import FilterChain, SequenceDataset
from ..datasets.sequence_dataset import converted_sequences
from ..errors import UsageError
from .ablations import SWEEPS, ablation_markdown, all_rmse, sweep_markdown, variants
from .runtime import runtime_markdown, runtime_rows
from .trajectories import TrajectoryTable, ekf_method, trajectory_table

RUNS = "runs"
OVERVIEW = ("displacement.png", "trajectories.png", "bscan.png")
"""The pictures the index shows (the per-sequence ones are linked from their tables' directories)."""
BASELINES = ("wick", "gprformer")
"""What ``reproduce`` trains when no run of it is given (Wick.* first, as the paper's tables)."""


@dataclass(frozen=True, eq=False)
class Report:
    """What ``reproduce`` wrote, and the tables it holds."""

    out: Path
    index: Path
    displacement: DisplacementTable
    trajectories: TrajectoryTable
    runs: Mapping[str, Path]
    """Each row's title and its run directory."""
    files: list[Path] = field(default_factory=list)


@dataclass(frozen=True)
class Callbacks:
    """What ``reproduce`` tells its caller as it goes (the CLI shows it)."""

    stage: Callable[[str], None] = lambda what: None
    step: Callable[[StepProgress], None] | None = None
    epoch: Callable[[EpochRecord], None] | None = None


def _train(
    data: Path,
    out: Path,
    model: str,
    values: Mapping[str, Any],
    epochs: int | None,
    device: str,
    callbacks: Callbacks,
) -> Run:
    """A finished run of ``model`` in ``out``: trained when there is none, else resumed, which
    refuses another config or other data and trains nothing when the run is finished."""
    kind = model_kind(model)
    config = kind.configure(values, epochs=epochs)
    resume = (out / "run.json").exists()
    try:
        return train(
            data, out, kind, config, device=device, resume=resume, on_step=callbacks.step, on_epoch=callbacks.epoch
        )
    except UsageError as exc:
        if not resume:
            raise
        raise UsageError(
            f"{exc}; this report's run of {kind.title} is {out}: remove it to train it again, "
            "or give the report another --out"
        ) from None


def _predictions(runs: Mapping[str, Run], sequences: Sequence[str]) -> dict[str, dict[str, WindowPredictions]]:
    """Each run's predictions of the test ``sequences``, by its title: the files ``evaluate_runs``
    has just written (``RUN/predictions/test/<sequence>.h5``)."""
    return {
        title: {s: read_predictions(run.path / PREDICTIONS / "test" / f"{s}.h5").predictions for s in sequences}
        for title, run in runs.items()
    }


def reproduce(
    data: str | Path,
    out: str | Path,
    *,
    runs: Sequence[str | Path] = (),
    epochs: int | None = None,
    configs: Mapping[str, Mapping[str, Any]] | None = None,
    ablations: bool = False,
    sweeps: Sequence[str] = (),
    device: str = "auto",
    ekf_config: EKFConfig | None = None,
    plots: bool = True,
    callbacks: Callbacks | None = None,
) -> Report:
    """Reproduce the paper's experiments on ``data`` into the report directory ``out``.

    ``runs``: trained runs to use (their models are then not trained); ``epochs`` overrides every
    trained model's (``configs``: a config table per model name, as ``train --config``);
    ``ablations`` and ``sweeps`` (``"alpha"``, ``"k"``) train GPRFormer's variants too.
    """
    data, out = Path(data), Path(out)
    callbacks = callbacks or Callbacks()
    configs = dict(configs or {})
    sweeps = tuple(dict.fromkeys(sweeps))
    known = converted_sequences(data)
    splits = {s for _, s in known.values()}
    if not {"train", "test"} <= splits:
        raise UsageError(
            f"{data}: needs sequences of the train and the test split (it has: {sorted(map(str, splits))})"
        )
    if plots:
        from ..figures import require_matplotlib

        require_matplotlib()
    variants(ablations, sweeps)  # checks the sweep names before any work

    given = [open_run(Path(p)) for p in runs]
    main: list[Run] = list(given)
    for model in BASELINES:
        if any(r.kind.name == model for r in given):
            continue
        callbacks.stage(f"training {model_kind(model).title}")
        main.append(_train(data, out / RUNS / model, model, configs.get(model, {}), epochs, device, callbacks))
        interrupt.checkpoint()
    main.sort(key=lambda r: r.kind.name == "gprformer")  # Wick.* before GPRFormer, as the paper
    titles = dict(zip(run_titles(main), main, strict=True))

    callbacks.stage("evaluating the displacement")
    table = evaluate_runs([r.path for r in main], data, split="test", device="cpu", plots=plots)
    files = table.write(out / "displacement", plots=plots)
    interrupt.checkpoint()

    callbacks.stage("running the EKF")
    sites = {s.name: s.site or "unknown" for s in table.sequences}
    test_files = {name: path for name, (path, split) in known.items() if split == "test"}
    gpr = _predictions(titles, sorted(test_files))
    test = SequenceDataset(data, split="test", window=10, filters=None)
    gpr[ORACLE] = {p.sequence: p for p in oracle(test)}
    trajectories = trajectory_table(
        test_files, sites, gpr, config=ekf_config, on_run=lambda method, seq: interrupt.checkpoint()
    )
    files += trajectories.write(out / "ekf", plots=plots)

    callbacks.stage("timing the models")
    ekf_seconds = {m: trajectories.seconds(m) for m in trajectories.methods}
    files.append(write_text(out / "runtime.md", runtime_markdown(runtime_rows(titles, str(data)), ekf_seconds)))
    interrupt.checkpoint()

    gprformer = next(((t, r) for t, r in titles.items() if r.kind.name == "gprformer"), None)
    sections = _variants(data, out, ablations, sweeps, table, gprformer, configs, epochs, device, callbacks, plots)
    files += sections
    if plots:
        files.append(_bscan_picture(test_files, sites, out / "bscan.png"))
    index = write_text(out / "index.md", _index(data, out, table, trajectories, titles, files))
    return Report(out, index, table, trajectories, {t: r.path for t, r in titles.items()}, files)


def _variants(
    data: Path,
    out: Path,
    ablations: bool,
    sweeps: tuple[str, ...],
    table: DisplacementTable,
    gprformer: tuple[str, Run] | None,
    configs: Mapping[str, Mapping[str, Any]],
    epochs: int | None,
    device: str,
    callbacks: Callbacks,
    plots: bool,
) -> list[Path]:
    """Train and score the ablation's and the sweeps' variants; their tables and curves. Each
    variant is the report's (first) GPRFormer run's config with its one change (the config
    ``configs`` gives GPRFormer where the report has none)."""
    if not ablations and not sweeps:
        return []
    base = dict(gprformer[1].config.to_dict()) if gprformer else dict(configs.get("gprformer", {}))
    chosen = variants(ablations, sweeps, base)
    if gprformer and epochs is not None and epochs != gprformer[1].config.epochs:
        warnings.warn(
            f"the variants train for {epochs} epochs (--epochs), {gprformer[0]} ran for {gprformer[1].config.epochs}: "
            "the ablation and the sweeps compare runs of different lengths",
            stacklevel=2,
        )
    runs = []
    for v in chosen:
        callbacks.stage(f"training GPRFormer, {v.label}")
        values = {**base, **v.overrides}
        runs.append(_train(data, out / RUNS / v.name, "gprformer", values, epochs, device, callbacks))
        interrupt.checkpoint()
    callbacks.stage("evaluating the variants")
    scored = evaluate_runs([r.path for r in runs], data, split="test", device="cpu", plots=False)
    figures = {v.label: all_rmse(scored, t) for v, t in zip(chosen, run_titles(runs), strict=True)}
    default = all_rmse(table, gprformer[0]) if gprformer else float("nan")
    written = []
    if any(v.sweep is None for v in chosen):
        ablation = {"GPRFormer (all components)": default} | {v.label: figures[v.label] for v in chosen if not v.sweep}
        written.append(write_text(out / "ablation.md", ablation_markdown(ablation)))
    for sweep in dict.fromkeys(v.sweep for v in chosen if v.sweep):
        ours = {float(v.value): figures[v.label] for v in chosen if v.sweep == sweep and v.value is not None}
        own = base.get(SWEEPS[sweep][0])
        if gprformer is not None and own is not None:
            ours[float(own)] = default  # the report's GPRFormer is the sweep's point at its own value
        written.append(write_text(out / f"sweep-{sweep}.md", sweep_markdown(sweep, ours)))
        if plots:
            from .plots import plot_sweep
            from .published import PUBLISHED_ALPHA, PUBLISHED_K

            published = PUBLISHED_ALPHA if sweep == "alpha" else PUBLISHED_K
            written.append(plot_sweep(out / f"sweep-{sweep}.png", SWEEPS[sweep][0], sorted(ours.items()), published))
    return written


def _bscan_picture(files: Mapping[str, Path], sites: Mapping[str, str], path: Path) -> Path:
    """A raw and a filtered B-scan of k = 10 traces from the middle of a test sequence: one of
    the rocky wash or the sand, where the GPR sees most, when there is one."""
    from .plots import plot_bscans

    ranked = sorted(files, key=lambda s: ({"wash": 0, "sand": 1}.get(sites.get(s, ""), 2), s))
    raw = SequenceDataset(files[ranked[0]], window=10, filters=None)
    sample = raw[len(raw) // 2]
    bscan = sample["bscan"].numpy()
    site = sites.get(ranked[0])
    return plot_bscans(
        path,
        bscan,
        FilterChain.paper()(bscan),
        f"{sample['sequence']}{f' ({site})' if site else ''}, traces {sample['index']} to {sample['index'] + 9}",
    )


def _ekf_headline(trajectories: TrajectoryTable) -> list[str]:
    """Per site: the EKF's ATE without and with each model's displacements."""
    lines = ["| Site | " + " | ".join(trajectories.methods) + " |", "|---|" + "---:|" * len(trajectories.methods)]
    for column in trajectories.site_columns:
        figures = [f"{trajectories.ate_m(m, column):.3f}" for m in trajectories.methods]
        lines.append(f"| {column.label} | " + " | ".join(figures) + " |")
    return lines


def _displacement_headline(table: DisplacementTable) -> list[str]:
    """Each row's cumulative displacement RMSE per site and over all."""
    pooled = [c for c in table.columns if c.kind != "sequence"]
    lines = ["| Method | " + " | ".join(c.label for c in pooled) + " |", "|---|" + "---:|" * len(pooled)]
    for method in table.methods:
        cells = [table.cell(method, c) for c in pooled]
        lines.append(f"| {method} | " + " | ".join(f"{c.rmse_mm:.1f}" if c.steps else "-" for c in cells) + " |")
    return lines


def _index(
    data: Path,
    out: Path,
    table: DisplacementTable,
    trajectories: TrajectoryTable,
    titles: Mapping[str, Run],
    files: Sequence[Path],
) -> str:
    def link(path: Path) -> str:
        rel = path.relative_to(out)
        return f"[{rel}]({rel})"

    runs = [
        f"- {title}: `{run.path}` ({run.last_epoch()} epochs, seed {run.config.seed})" for title, run in titles.items()
    ]
    md = [p for p in files if p.suffix in (".md", ".csv")]
    pngs = [p for p in files if p.name in OVERVIEW or p.stem.startswith("sweep-")]
    wheels, best = ekf_method(None), [m for m in trajectories.methods if m != ekf_method(None)]
    lines = [
        "# MarsLGPR: the paper's experiments, reproduced",
        "",
        f"Data: `{data}` ({len(trajectories.sequences)} test sequences). Made by marslgpr-data {__version__} on "
        f"{datetime.datetime.now(datetime.UTC).strftime('%Y-%m-%d %H:%M UTC')}.",
        "",
        "## Runs",
        "",
        *runs,
        "",
        "## Headline: EKF RMSE ATE (m) per site",
        "",
        *_ekf_headline(trajectories),
        "",
        f"The first column is the paper's baseline ({wheels}); the others add each model's GPR displacements "
        f"({', '.join(best)}). The oracle's are the true window displacements: the best a GPR "
        "measurement could do with this filter.",
        "",
        "## Headline: cumulative displacement RMSE (mm) per site",
        "",
        *_displacement_headline(table),
        "",
        "On synthetic data these figures show that the toolkit and the methods work as designed (the data "
        "pipeline, the models, the filter and the metrics); they are not evidence about Mars or about the "
        "real MarsLGPR sequences.",
        "",
        "## Tables",
        "",
        *[f"- {link(p)}" for p in md],
        "",
        "## Pictures",
        "",
        *[f"![{p.stem}]({p.relative_to(out)})" for p in pngs],
        "",
    ]
    return "\n".join(lines)
