"""`marslgpr-data convert`, `info` and `validate`: raw bags to verified HDF5 files."""

from __future__ import annotations

import dataclasses
import json
import math
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import click
from rich.console import Console
from rich.table import Table

from ..bags.formats import SOURCE_PREFERENCE
from ..errors import DataError, UsageError
from ..platform import HUSKY
from ..words import plural
from ._common import (
    add_task,
    app,
    detail,
    error,
    progress_bytes,
    progress_messages,
    quiet,
    say,
    stop,
    verbose,
    warn,
)


@app.command()
@click.argument("src", type=click.Path(path_type=Path))
@click.argument("dest", type=click.Path(path_type=Path))
@click.option(
    "--topics",
    "topics_file",
    type=click.Path(exists=True, dir_okay=False, path_type=Path),
    help="The rig's description: topics of the roles and what the sensors record (default: the shipped one "
    "of each log's kind, MarsLGPR for bags, CMU-GPR for CMU-GPR folders).",
)
@click.option(
    "--dataset",
    help="Use this dataset's shipped description (marslgpr, cmu-gpr) instead of choosing by each log's kind.",
)
@click.option(
    "--sequences", "names", multiple=True, help="Only these sequences (repeat the option or separate by commas)."
)
@click.option(
    "--format",
    "fmt",
    type=click.Choice([str(f) for f in SOURCE_PREFERENCE]),
    help=f"Read this format when a sequence has several (default: the first of {', '.join(SOURCE_PREFERENCE)}).",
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
    default=False,
    show_default=True,
    help="Hash every byte of every source (the whole bag, images included) and read bags by the library's "
    "path, which checks MCAP chunk CRCs. Without it a bag is read through its index, only the wanted "
    "messages, and identified by size, time, a digest of what was read and the sha256 `download` verified.",
)
@click.option(
    "--reader",
    type=click.Choice(["auto", "library"]),
    default="auto",
    show_default=True,
    help="How to read a bag: auto reads ROS1 and MCAP bags through their own index (only the wanted "
    "records) and falls back to the library where it cannot; library always uses rosbags' reader. "
    "Both give the same file; --verbose says which ran.",
)
@click.option(
    "--allow-partial",
    is_flag=True,
    help="Convert what can be read of a damaged bag; the messages lost are recorded as warnings in the file.",
)
@click.option(
    "--gpr-bound",
    type=float,
    help="Drop a raw trace with a sample beyond +-this, mV (default: the description's bound_mv, 50).",
)
@click.option(
    "--stack",
    type=int,
    help="Consecutive raw traces averaged into one (default: the description's stack, 3 for MarsLGPR, 1 for CMU-GPR).",
)
@click.option("--wheel-radius", default=HUSKY.wheel_radius, show_default=True, help="Wheel radius R, metres.")
@click.option("--wheel-separation", default=HUSKY.wheel_separation, show_default=True, help="Track width W, metres.")
def convert(
    src: Path,
    dest: Path,
    topics_file: Path | None,
    dataset: str | None,
    names: tuple[str, ...],
    fmt: str | None,
    workers: int,
    scheduler: str | None,
    overwrite: bool,
    keep_raw: bool,
    checksums: bool,
    reader: str,
    allow_partial: bool,
    gpr_bound: float | None,
    stack: int | None,
    wheel_radius: float,
    wheel_separation: float,
) -> None:
    """Convert raw logs under SRC into one verified HDF5 file per sequence in DEST.

    SRC is one sequence (a bag, a ROS2 bag directory, a CMU-GPR folder or .zip, or a
    directory named after the sequence) or a directory of sequences. GPR traces are split,
    scaled to mV, cleaned (+-50 mV) and stacked; wheels, IMU and odometry are extracted when
    the log has them; the reference poses are aligned onto every GPR stamp. What each sensor
    records comes from the rig's description (--topics). Up-to-date outputs are skipped. One
    failing sequence does not stop the others.
    """
    from ..convert import ConvertParams, ConvertStatus
    from ..convert import convert as run_convert

    if scheduler is not None and workers != 1:
        raise UsageError("give either --workers or --scheduler, not both")
    platform = dataclasses.replace(HUSKY, wheel_radius=wheel_radius, wheel_separation=wheel_separation)
    # A bad value is a ParameterError; main names its flag.
    params = ConvertParams(gpr_bound_mv=gpr_bound, stack=stack, keep_raw=keep_raw, platform=platform)
    sequences = [n.strip() for item in names for n in item.split(",") if n.strip()]
    progress = progress_messages()
    tasks: dict[str, Any] = {}
    overall: list[Any] = []
    planned: dict[str, Any] = {}

    def on_progress(name: str, done: int, total: int) -> None:
        if name not in tasks:
            tasks[name] = add_task(progress, name, total)
        progress.update(tasks[name], completed=done, total=total)

    def on_plan(jobs: list[Any]) -> None:
        planned.update((job.name, job) for job in jobs)
        unit = "sequence" if len(jobs) == 1 else "sequences"
        overall.append(add_task(progress, "all sequences", len(jobs), unit=unit))

    def on_result(result: Any) -> None:
        progress.advance(overall[0], 1)
        if result.name in tasks:
            progress.update(tasks[result.name], completed=progress.tasks[tasks[result.name]].total)
        if verbose():
            detail(_what_was_done(result, planned.get(result.name)))

    try:
        results = run_convert(
            src,
            dest,
            topics=topics_file,
            dataset=dataset,
            params=params,
            checksums=checksums,
            allow_partial=allow_partial,
            reader=reader,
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
    if not quiet():
        _print_results(dest, results)
    for r in results:
        for warning in r.warnings if r.status is ConvertStatus.CONVERTED else []:
            warn(f"{r.name}: {warning}")
    failed = [r for r in results if r.status is ConvertStatus.FAILED]
    for r in failed:
        error(r.message)
    if failed:
        raise click.exceptions.Exit(1)


def _what_was_done(result: Any, job: Any) -> str:
    """The ``--verbose`` line of one sequence: why it was skipped, or which bag was read."""
    from ..convert import ConvertStatus

    if result.status is ConvertStatus.SKIPPED:
        return (
            f"{result.name}: skipped: {result.output} is {result.message} (same sources, parameters, "
            "topics and format); --overwrite converts it again"
        )
    if job is None:
        return f"{result.name}: {result.status}"
    log = job.source.describe()
    if result.status is ConvertStatus.CONVERTED:
        traces = plural(result.counts.get("gpr_traces", 0), "GPR trace")
        return (
            f"{result.name}: read {log} (described by {job.topics.source}; read by {result.reader}); "
            f"wrote {result.output} ({traces})"
        )
    return f"{result.name}: failed reading {log}"


def _print_results(dest: Path, results: list[Any]) -> None:
    """The summary table, then one line of totals. The note column is cut to fit: each full
    message is printed below the table as its own ``warning:`` or ``error:`` line."""
    from ..convert import ConvertStatus

    table = Table(title=f"{dest}")
    for column in ("sequence", "status", "traces", "masked", "seconds"):
        table.add_column(column, no_wrap=True)
    table.add_column("note", no_wrap=True, overflow="ellipsis")
    for r in results:
        note = r.message if r.status is not ConvertStatus.CONVERTED else "; ".join(r.warnings)
        table.add_row(
            r.name,
            r.status.value,
            str(r.counts.get("gpr_traces", "")),
            str(r.counts.get("aligned_masked", "")),
            f"{r.seconds:.1f}",
            note,
            style="red" if r.status is ConvertStatus.FAILED else None,
        )
    Console().print(table)
    tally = ", ".join(f"{sum(r.status is status for r in results)} {status.value}" for status in ConvertStatus)
    say(f"{plural(len(results), 'sequence')}: {tally}")


def h5_files(paths: Iterable[Path], what: str) -> list[Path]:
    """The files named on the command line, a directory standing for every .h5 in it.

    A path that does not exist, or a directory without .h5 files, is a usage error (exit 2)."""
    files: list[Path] = []
    for path in paths:
        if not path.exists():
            raise UsageError(f"{path}: no such file or directory")
        if path.is_dir():
            found = sorted(path.glob("*.h5"))
            if not found:
                raise UsageError(f"{path}: no .h5 files to {what}")
            files += found
        else:
            files.append(path)
    return list(dict.fromkeys(files))


STREAM_COLUMNS = "{:<12}  {:>7}  {:>7}  {:>14}  {:<24}  {:>6}"
"""stream, count, rate Hz, start (epoch s), start (UTC), span s: 80 characters wide."""


def _stream_rows(summary: Any) -> list[str]:
    from ..h5.info import utc_time

    rows = [STREAM_COLUMNS.format("stream", "count", "rate Hz", "start", "start (UTC)", "span s")]
    held = summary.provenance.streams
    for s in summary.streams:
        if s.name.split("/")[0] not in held:
            rows.append(f"{s.name:<12}  absent: the log it was converted from had none")
            continue
        rate = f"{s.rate_hz:.2f}" if math.isfinite(s.rate_hz) else "-"
        start = f"{s.start:.3f}" if math.isfinite(s.start) else "-"
        span = f"{s.span_s:.1f}" if math.isfinite(s.span_s) else "-"
        rows.append(STREAM_COLUMNS.format(s.name, s.count, rate, start, utc_time(s.start) or "-", span))
    return rows


def _describe(summary: Any) -> list[str]:
    """What ``info`` prints of one file, as plain lines: never wrapped, so a path stays whole."""
    from ..h5.schema import FORMAT_VERSION

    made = summary.provenance
    gpr_traces = next((s.count for s in summary.streams if s.name == "gpr"), 0)
    version = summary.attrs.get("format_version")
    old = f"; readable, `marslgpr-data upgrade` rewrites it as {FORMAT_VERSION}" if version != FORMAT_VERSION else ""
    lines = [
        f"{summary.sequence}  {summary.path}  (format {version}{old}, toolkit {made.toolkit_version}, {made.created})",
        *_stream_rows(summary),
        _sensor_line(made),
        f"reference covers {summary.coverage:.1%} of {plural(gpr_traces, 'GPR trace')}; "
        f"raw traces {'kept' if summary.keeps_raw else 'not kept'}",
        "counts: " + ", ".join(f"{k}={v}" for k, v in made.counts.items()),
        *(f"warning: {w}" for w in made.warnings),
        f"converted from {made.source_format}"
        + (f", read by {made.reader}" if made.reader else "")
        + (f", below {made.source_root}:" if made.source_root else ":"),
        *(
            f"  {s.path}  {s.size:,} bytes  sha256 {s.sha256 or '-'}" + ("  (read in part)" if s.partial else "")
            for s in made.sources
        ),
        *([f"  read_digest {made.read_digest}"] if made.read_digest else []),
        "parameters: " + json.dumps(made.parameters),
        *(f"history: {h}" for h in made.history),
    ]
    return lines


def _sensor_line(made: Any) -> str:
    """The GPR as the file was converted: what was described, what was measured."""
    sensor, measured = made.sensor, made.gpr.get("measured", [])

    def said(name: str, text: str) -> str:
        return f"{text} (measured)" if name in measured else text

    units = "mV" if sensor.units == "mV" else f"counts x {sensor.scale:.6g} = mV"
    return (
        f"GPR: {said('samples', f'{sensor.samples} samples')} every {sensor.sample_interval_ns:g} ns, "
        f"{said('trigger_period_s', f'a trace every {sensor.trigger_period_s:.4g} s')}, {units}, "
        f"stacks of {sensor.stack}, bound +-{sensor.bound_mv:g} mV; heading from {made.heading_source}"
    )


@app.command()
@click.argument("paths", nargs=-1, required=True, metavar="FILE.h5|DIR...", type=click.Path(path_type=Path))
@click.option("--json", "as_json", is_flag=True, help="Print one JSON document: a list with one object per file.")
def info(paths: tuple[Path, ...], as_json: bool) -> None:
    """Show what converted sequence files hold: streams, rates, span, coverage, provenance.

    Give files, or directories (each stands for every .h5 in it). A file that cannot be read is
    one error line; the others are still shown, and the exit code is 1. Stream starts are
    seconds since the Unix epoch, and the same in UTC. With --json the output is one list, one
    object per file (a file that cannot be read: its path and the error).
    """
    from ..h5.info import summarize

    documents: list[dict[str, Any]] = []
    failed = shown = 0
    for path in h5_files(paths, "show"):
        detail(f"reading {path}")
        try:
            summary = summarize(path)
        except DataError as exc:
            error(str(exc))
            failed += 1
            documents.append({"path": str(path), "error": str(exc)})
            continue
        if as_json:
            documents.append(summary.to_dict())
        elif quiet():
            for w in summary.attrs.get("warnings", []):
                warn(f"{path}: {w}")
        else:
            click.echo("\n".join(["", *_describe(summary)] if shown else _describe(summary)))
            shown += 1
    if as_json:
        click.echo(json.dumps(documents, indent=2, default=str))
    if failed:
        raise click.exceptions.Exit(1)


@app.command()
@click.argument("dest", type=click.Path(path_type=Path))
@click.option(
    "--checksums",
    is_flag=True,
    help="Also recompute the sha256 of every source still present that has one recorded (slow on large bags).",
)
def validate(dest: Path, checksums: bool) -> None:
    """Re-check every converted file in DEST (or one FILE.h5): schema, checksums, stamps, sources.

    Prints each file's verdict and the problems of an invalid one; exit 1 if any is invalid.
    """
    from ..convert.identity import recorded_rereader
    from ..h5.validate import validate_file

    files = h5_files([dest], "validate")
    progress = progress_bytes()
    bad = 0
    try:
        total = sum(p.stat().st_size for p in files)
        progress.start()
        task = progress.add_task("validating", total=total)
        for i, path in enumerate(files, 1):
            progress.update(task, description=f"validating {path.name} ({i} of {len(files)})")
            problems = validate_file(
                path, deep=checksums, on_bytes=lambda n: progress.advance(task, n), reread_of=recorded_rereader
            )
            bad += bool(problems)
            if problems:
                click.echo(f"INVALID {path}")
                for problem in problems:
                    click.echo(f"        {problem}")
            elif not quiet():
                click.echo(f"ok      {path}")
        progress.update(task, description="validated")
    finally:
        stop(progress)
    say(f"{plural(len(files), 'file')}: {len(files) - bad} valid, {bad} invalid")
    if bad:
        raise click.exceptions.Exit(1)


@app.command()
@click.argument("paths", nargs=-1, required=True, type=click.Path(path_type=Path))
@click.option("--dry-run", is_flag=True, help="Only say which files would be upgraded; change nothing.")
def upgrade(paths: tuple[Path, ...], dry_run: bool) -> None:
    """Rewrite sequence files of an older format version as the current one, in place.

    PATHS are .h5 files or directories of them. The raw bags are not needed: each file is
    read as it is, written anew under a temporary name, read back and checked, then renamed
    over the old one with a new .sha256 (a kill at any moment leaves the old file or the new
    one, never half of either). A file that is not intact (its .sha256 does not match, a
    dataset fails its checks) is refused and left as it is; one without its .sha256 is
    upgraded when every dataset passes. Exits 1 if any file was refused.
    """
    from ..h5.upgrade import UpgradeStatus
    from ..h5.upgrade import upgrade as run_upgrade

    files = h5_files(paths, "upgrade")
    counts = dict.fromkeys(UpgradeStatus, 0)

    def on_result(result: Any) -> None:
        counts[result.status] += 1
        if result.status is UpgradeStatus.REFUSED:
            error(f"{result.path}: not upgraded: {result.reason}")
        elif result.status is UpgradeStatus.CURRENT:
            detail(f"{result.path}: already format version {result.version}")
        else:
            what = "would be upgraded" if dry_run else "upgraded"
            say(f"{result.path}: {what} from format version {result.version}")
            if result.reason and not result.reason.startswith("would"):
                warn(f"{result.path}: {result.reason}")

    run_upgrade(files, dry_run=dry_run, on_result=on_result)
    if not quiet():
        done = "would be upgraded" if dry_run else "upgraded"
        click.echo(
            f"{plural(len(files), 'file')}: {counts[UpgradeStatus.UPGRADED]} {done}, "
            f"{counts[UpgradeStatus.CURRENT]} already current, {counts[UpgradeStatus.REFUSED]} refused"
        )
    if counts[UpgradeStatus.REFUSED]:
        raise click.exceptions.Exit(1)
