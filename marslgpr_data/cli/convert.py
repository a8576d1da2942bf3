"""`marslgpr-data convert`, `info` and `validate`: raw bags to verified HDF5 files."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import Any

import click
from rich.console import Console
from rich.table import Table

from ..bags.formats import FORMAT_PREFERENCE
from ..errors import UsageError
from ..platform import HUSKY
from ._common import add_task, app, progress_messages, stderr, stop


@app.command()
@click.argument("src", type=click.Path(path_type=Path))
@click.argument("dest", type=click.Path(path_type=Path))
@click.option(
    "--topics",
    "topics_file",
    type=click.Path(path_type=Path),
    help="Topic-role TOML file (default: the shipped MarsLGPR one).",
)
@click.option(
    "--sequences", "names", multiple=True, help="Only these sequences (repeat the option or separate by commas)."
)
@click.option(
    "--format",
    "fmt",
    type=click.Choice([str(f) for f in FORMAT_PREFERENCE]),
    help=f"Read this format when a sequence has several (default: the first of {', '.join(FORMAT_PREFERENCE)}).",
)
@click.option("--workers", default=1, show_default=True, help="Sequences converted in parallel, one process each.")
@click.option(
    "--scheduler", metavar="ADDRESS", help="Run one task per sequence on this Dask scheduler (tcp://HOST:PORT) instead."
)
@click.option("--overwrite", is_flag=True, help="Convert again even if an up-to-date output exists.")
@click.option(
    "--keep-raw/--no-keep-raw",
    default=True,
    show_default=True,
    help="Store every raw GPR trace beside the cleaned ones.",
)
@click.option(
    "--checksums/--no-checksums",
    default=True,
    show_default=True,
    help="Record the sha256 of every source file (reads the whole bag, images included).",
)
@click.option(
    "--allow-partial",
    is_flag=True,
    help="Convert what can be read of a damaged bag; the messages lost are recorded as warnings in the file.",
)
@click.option("--gpr-bound", default=50.0, show_default=True, help="Drop a raw trace with a sample beyond +-this (mV).")
@click.option("--stack", default=HUSKY.gpr_stack, show_default=True, help="Consecutive raw traces averaged into one.")
@click.option("--wheel-radius", default=HUSKY.wheel_radius, show_default=True, help="Wheel radius R, metres.")
@click.option("--wheel-separation", default=HUSKY.wheel_separation, show_default=True, help="Track width W, metres.")
def convert(
    src: Path,
    dest: Path,
    topics_file: Path | None,
    names: tuple[str, ...],
    fmt: str | None,
    workers: int,
    scheduler: str | None,
    overwrite: bool,
    keep_raw: bool,
    checksums: bool,
    allow_partial: bool,
    gpr_bound: float,
    stack: int,
    wheel_radius: float,
    wheel_separation: float,
) -> None:
    """Convert raw bags under SRC into one verified HDF5 file per sequence in DEST.

    SRC is one sequence (a bag, a ROS2 bag directory, or a directory named after the
    sequence) or a directory of sequences. GPR traces are split, cleaned (+-50 mV) and
    stacked; wheels, IMU and odometry are extracted; the reference poses are aligned onto every
    GPR stamp. Up-to-date outputs are skipped. One failing sequence does not stop the others.
    """
    from ..convert import ConvertParams, ConvertStatus
    from ..convert import convert as run_convert

    if scheduler is not None and workers != 1:
        raise UsageError("give either --workers or --scheduler, not both")
    try:
        platform = dataclasses.replace(HUSKY, wheel_radius=wheel_radius, wheel_separation=wheel_separation)
        params = ConvertParams(gpr_bound_mv=gpr_bound, stack=stack, keep_raw=keep_raw, platform=platform)
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    sequences = [n.strip() for item in names for n in item.split(",") if n.strip()]
    progress = progress_messages()
    tasks: dict[str, Any] = {}
    overall: list[Any] = []

    def on_progress(name: str, done: int, total: int) -> None:
        if name not in tasks:
            tasks[name] = add_task(progress, name, total)
        progress.update(tasks[name], completed=done, total=total)

    def on_plan(jobs: list[Any]) -> None:
        overall.append(add_task(progress, "all sequences", len(jobs), unit="sequences"))

    def on_result(result: Any) -> None:
        progress.advance(overall[0], 1)
        if result.name in tasks:
            progress.update(tasks[result.name], completed=progress.tasks[tasks[result.name]].total)

    try:
        results = run_convert(
            src,
            dest,
            topics=topics_file,
            params=params,
            checksums=checksums,
            allow_partial=allow_partial,
            sequences=sequences or None,
            fmt=fmt,
            workers=workers,
            scheduler=scheduler,
            overwrite=overwrite,
            on_progress=on_progress,
            on_result=on_result,
            on_plan=on_plan,
        )
    finally:
        stop(progress)
    table = Table(title=f"{dest}")
    for column in ("sequence", "status", "traces", "masked", "seconds", "note"):
        table.add_column(column)
    for r in results:
        note = r.message if r.status is not ConvertStatus.CONVERTED else "; ".join(r.warnings)
        table.add_row(
            r.name,
            r.status,
            str(r.counts.get("gpr_traces", "")),
            str(r.counts.get("aligned_masked", "")),
            f"{r.seconds:.1f}",
            note,
        )
    Console().print(table)
    for r in results:
        for warning in r.warnings if r.status is ConvertStatus.CONVERTED else []:
            stderr.print(f"warning: {r.name}: {warning}", markup=False, highlight=False, soft_wrap=True)
    failed = [r for r in results if r.status is ConvertStatus.FAILED]
    for r in failed:
        stderr.print(f"error: {r.message}", markup=False, highlight=False, soft_wrap=True)
    if failed:
        raise click.exceptions.Exit(1)


@app.command()
@click.argument("file", type=click.Path(path_type=Path))
def info(file: Path) -> None:
    """Show what a converted sequence FILE.h5 holds: streams, rates, span, coverage, provenance."""
    from ..h5.info import summarize

    summary = summarize(file)
    console = Console()
    attrs = summary.attrs
    console.print(
        f"[bold]{summary.sequence}[/bold]  {file}  (format {attrs.get('format_version')}, "
        f"toolkit {attrs.get('toolkit_version')}, {attrs.get('created')})"
    )
    table = Table()
    for column in ("stream", "count", "rate Hz", "start", "span s"):
        table.add_column(column)
    for s in summary.streams:
        table.add_row(s.name, str(s.count), f"{s.rate_hz:.2f}", f"{s.start:.3f}", f"{s.end - s.start:.1f}")
    console.print(table)
    counts = attrs.get("counts", {})
    console.print(
        f"reference covers {summary.coverage:.1%} of GPR traces; "
        f"raw traces {'kept' if summary.keeps_raw else 'not kept'}"
    )
    console.print("counts: " + ", ".join(f"{k}={v}" for k, v in counts.items()))
    for w in attrs.get("warnings", []):
        console.print(f"warning: {w}", markup=False)
    console.print(f"converted from {attrs.get('source_format')}:")
    for source in attrs.get("sources", []):
        console.print(f"  {source['path']}  {source['size']:,} bytes  sha256 {source.get('sha256', '?')}", markup=False)
    console.print("parameters: " + json.dumps(attrs.get("parameters", {})), markup=False)


@app.command()
@click.argument("dest", type=click.Path(path_type=Path))
@click.option(
    "--checksums", is_flag=True, help="Also recompute the sha256 of every source still present (slow on large bags)."
)
def validate(dest: Path, checksums: bool) -> None:
    """Re-check every converted file in DEST (or one FILE.h5): schema, checksums, stamps, sources."""
    from ..h5.validate import validate_file

    if not dest.exists():
        raise UsageError(f"{dest}: no such file or directory")
    files = [dest] if dest.is_file() else sorted(dest.glob("*.h5"))
    if not files:
        raise UsageError(f"{dest}: no .h5 files to validate")
    bad = 0
    for path in files:
        problems = validate_file(path, deep=checksums)
        bad += bool(problems)
        click.echo(f"{'ok     ' if not problems else 'INVALID'} {path}")
        for problem in problems:
            click.echo(f"        {problem}")
    click.echo(f"{len(files) - bad} valid, {bad} invalid")
    if bad:
        raise click.exceptions.Exit(1)
