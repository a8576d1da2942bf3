"""The ``marslgpr-data`` command line: a thin layer over the library.

Every command is a library function first; this module parses options, shows progress and
turns a ``MarsLGPRError`` into one ``error: ...`` line and a non-zero exit code (1, or 2 for a
usage error), never a traceback.
"""

from __future__ import annotations

import dataclasses
import json
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import click
from rich.console import Console
from rich.progress import (
    BarColumn,
    DownloadColumn,
    MofNCompleteColumn,
    Progress,
    TextColumn,
    TimeElapsedColumn,
    TimeRemainingColumn,
    TransferSpeedColumn,
)
from rich.table import Table

from . import __version__
from .errors import MarsLGPRError, OutputError, UsageError
from .platform import HUSKY

stderr = Console(stderr=True)
FORMAT_CHOICES = ("ros1", "ros2-mcap", "ros2-sqlite", "all")


@click.group(context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, "--version", prog_name="marslgpr-data")
def app() -> None:
    """The MarsLGPR GPR rover dataset: synthesize, download, convert and inspect sequences."""


@app.command()
@click.argument("out_dir", type=click.Path(path_type=Path))
@click.option("--sequences", "-n", default=2, show_default=True, help="How many sequences to write.")
@click.option("--duration", default=120.0, show_default=True, help="Length of each sequence in seconds.")
@click.option(
    "--sites",
    default="sand,clay,wash,concrete",
    show_default=True,
    help="Comma-separated terrain sites, used round robin (sand, clay, wash, concrete).",
)
@click.option(
    "--format",
    "fmt",
    type=click.Choice(FORMAT_CHOICES),
    default="ros1",
    show_default=True,
    help="Bag format to write; 'all' writes the three formats of the same data.",
)
@click.option(
    "--cameras/--no-cameras",
    default=False,
    show_default=True,
    help="Also write the two ZED image topics (about 2.2 GB a minute per format).",
)
@click.option("--seed", default=0, show_default=True, help="Random seed; the same seed writes the same data.")
@click.option(
    "--test-sequences",
    type=int,
    help="How many of the last sequences form the test split (default: one in eight, at least one of two).",
)
def synth(
    out_dir: Path,
    sequences: int,
    duration: float,
    sites: str,
    fmt: str,
    cameras: bool,
    seed: int,
    test_sequences: int | None,
) -> None:
    """Write synthetic Mars-analog sequences into OUT_DIR as real ROS bags.

    Each sequence drives a simulated Husky over a fresh random site and records the topics of
    the real MarsLGPR bags (GPR, IMU, wheels, odometry, optionally the cameras), an
    RTAB-Map-like reference pose file, the truth, and a manifest.json with the size and sha256
    of every file. OUT_DIR must be new or empty.
    """
    from .bags import BagFormat
    from .synth import SynthConfig, synthesize

    formats = list(BagFormat) if fmt == "all" else [BagFormat(fmt)]
    site_names = [s.strip() for s in sites.split(",") if s.strip()]
    progress = _progress()
    try:
        manifest = synthesize(
            out_dir,
            sequences=sequences,
            sites=site_names,
            formats=formats,
            config=SynthConfig(duration_s=duration, cameras=cameras),
            seed=seed,
            test_sequences=test_sequences,
            on_sequence=lambda plan, total: _task(progress, f"{plan.name} ({plan.site})", total),
        )
    finally:
        _stop(progress)
    table = Table(title=f"written to {out_dir}")
    for column in ("sequence", "split", "site", "duration", "files", "size"):
        table.add_column(column)
    for entry in manifest["sequences"]:
        size = sum(f["size"] for f in entry["files"])
        table.add_row(
            entry["name"],
            entry["split"],
            entry["synthetic"]["site"],
            f"{entry['synthetic']['duration_s']:g} s",
            str(len(entry["files"])),
            f"{size / 1e6:,.1f} MB",
        )
    Console().print(table)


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
    type=click.Choice(["ros2-sqlite", "ros1", "ros2-mcap", "mcap"]),
    help="Read this format when a sequence has several (default: first of ros2-sqlite, ros1, ros2-mcap, mcap).",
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
@click.option("--gpr-bound", default=50.0, show_default=True, help="Drop a raw trace with a sample beyond +-this (mV).")
@click.option("--stack", default=3, show_default=True, help="Consecutive raw traces averaged into one.")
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
    from .convert import ConvertParams
    from .convert import convert as run_convert

    if scheduler is not None and workers != 1:
        raise UsageError("give either --workers or --scheduler, not both")
    try:
        platform = dataclasses.replace(HUSKY, wheel_radius=wheel_radius, wheel_separation=wheel_separation)
        params = ConvertParams(gpr_bound_mv=gpr_bound, stack=stack, keep_raw=keep_raw, platform=platform)
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    sequences = [n.strip() for item in names for n in item.split(",") if n.strip()]
    progress = _progress()
    tasks: dict[str, Any] = {}
    overall: list[Any] = []

    def on_progress(name: str, done: int, total: int) -> None:
        if name not in tasks:
            tasks[name] = _task_id(progress, name, total)
        progress.update(tasks[name], completed=done, total=total)

    def on_plan(jobs: list[Any]) -> None:
        overall.append(_task_id(progress, "all sequences", len(jobs), unit="sequences"))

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
        _stop(progress)
    table = Table(title=f"{dest}")
    for column in ("sequence", "status", "traces", "masked", "seconds", "note"):
        table.add_column(column)
    for r in results:
        note = r.message if r.status != "converted" else "; ".join(r.warnings)
        table.add_row(
            r.name,
            r.status,
            str(r.counts.get("gpr_traces", "")),
            str(r.counts.get("aligned_masked", "")),
            f"{r.seconds:.1f}",
            note,
        )
    Console().print(table)
    failed = [r for r in results if r.status == "failed"]
    for r in failed:
        stderr.print(f"error: {r.message}", markup=False, highlight=False, soft_wrap=True)
    if failed:
        raise click.exceptions.Exit(1)


@app.command()
@click.argument("file", type=click.Path(path_type=Path))
def info(file: Path) -> None:
    """Show what a converted sequence FILE.h5 holds: streams, rates, span, coverage, provenance."""
    from .h5.info import summarize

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
    from .h5.validate import validate_file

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


@app.command()
@click.option(
    "--dataset",
    metavar="NAME|MANIFEST",
    help="A shipped dataset (marslgpr, cmu-gpr) or a manifest file. Optional with --mirror.",
)
@click.option(
    "--mirror", metavar="URL", help="A mirror that publishes URL/manifest.json; its files and base URLs are used."
)
@click.option("--dest", required=True, type=click.Path(path_type=Path), help="Directory to download into.")
@click.option("--sequences", "names", multiple=True, help="Only these sequences (repeat or separate by commas).")
@click.option("--split", type=click.Choice(["train", "test"]), help="Only the sequences of this split.")
@click.option("--jobs", default=4, show_default=True, help="Files fetched in parallel.")
@click.option("--dry-run", is_flag=True, help="Show what would be fetched and the total; fetch nothing.")
@click.option("--verify-only", is_flag=True, help="Re-check size and sha256 of what is on disk; fetch nothing.")
def download(
    dataset: str | None,
    mirror: str | None,
    dest: Path,
    names: tuple[str, ...],
    split: str | None,
    jobs: int,
    dry_run: bool,
    verify_only: bool,
) -> None:
    """Download a dataset's sequences into --dest: resumable, verified, parallel.

    Each file streams into NAME.part and resumes where it stopped (HTTP Range, checked against
    the server's ETag or Last-Modified); its size and sha256 are verified before it is renamed
    into place. Files already present and verified are skipped; connection errors and 5xx are
    retried with backoff, then the next mirror is tried. Exits 1 if any file failed.
    """
    from .download import download as run_download
    from .download import plan, verify
    from .download.run import VerifiedRecord, check_on_disk

    sequences = [n.strip() for item in names for n in item.split(",") if n.strip()] or None
    console = Console()
    if dry_run or verify_only:
        if verify_only:
            summary = verify(dataset, dest, mirror=mirror, sequences=sequences, split=split)
            outcomes = summary.outcomes
        else:
            the_plan = plan(dataset, dest, mirror=mirror, sequences=sequences, split=split)
            record = VerifiedRecord(dest)
            table = Table(title=f"{the_plan.manifest.dataset} -> {dest}")
            for column in ("file", "size", "on disk"):
                table.add_column(column)
            for task in the_plan.tasks:
                table.add_row(task.entry.path, _bytes(task.entry.size or 0), check_on_disk(task, record, verify=False))
            console.print(table)
            outcomes = the_plan.unpublished
            console.print(f"{len(the_plan.tasks)} files, {_bytes(the_plan.total_bytes)} in all")
        for o in outcomes:
            if o.status != "ok":
                console.print(f"{o.status}: {o.path}: {o.message}", markup=False)
        if verify_only:
            console.print(
                f"{sum(o.status == 'ok' for o in outcomes)} ok, {len([o for o in outcomes if o.status != 'ok'])} not"
            )
        if any(o.status in ("missing", "corrupt", "unpublished") for o in outcomes):
            raise click.exceptions.Exit(1)
        return
    progress = _progress_bytes()
    overall: list[Any] = []
    files: dict[str, Any] = {}

    def on_start(the_plan: Any, needed: int) -> None:
        progress.start()
        overall.append(progress.add_task("all files", total=needed or None))

    def on_bytes(task: Any, done: int) -> None:
        key = task.entry.path
        if key not in files:
            files[key] = [progress.add_task(f"  {key}", total=task.entry.size), 0]
        tid, last = files[key]
        progress.update(tid, completed=done)
        progress.advance(overall[0], done - last)
        files[key][1] = done

    def on_outcome(task: Any, outcome: Any) -> None:
        bar = files.pop(outcome.path, None)
        if bar is not None:
            progress.remove_task(bar[0])

    try:
        summary = run_download(
            dataset,
            dest,
            mirror=mirror,
            sequences=sequences,
            split=split,
            jobs=jobs,
            on_start=on_start,
            on_bytes=on_bytes,
            on_outcome=on_outcome,
        )
    finally:
        _stop(progress)
    got = summary.count("downloaded", "resumed")
    console.print(
        f"downloaded {got} ({summary.count('resumed')} resumed), skipped {summary.count('skipped')} "
        f"(present and verified), failed {len(summary.failed)}"
    )
    for o in summary.failed:
        stderr.print(f"error: {o.path}: {o.message}", markup=False, highlight=False, soft_wrap=True)
    if summary.failed:
        raise click.exceptions.Exit(1)


@app.group()
def manifest() -> None:
    """Dataset manifests: build one for a directory of files (to host a mirror)."""


@manifest.command("build")
@click.argument("directory", type=click.Path(path_type=Path))
@click.option("--base-url", help="URL the directory will be served from (recorded as the mirror).")
@click.option("--dataset", "dataset_name", help="Dataset name (default: an existing manifest's, or the directory's).")
def manifest_build(directory: Path, base_url: str | None, dataset_name: str | None) -> None:
    """Write DIRECTORY/manifest.json listing every file below it with its size and sha256.

    Each top-level directory is one sequence. Splits and descriptions of an existing
    manifest.json are kept. Serve DIRECTORY over HTTP and users can fetch it with
    `marslgpr-data download --mirror URL --dest DIR`.
    """
    from .download import build_manifest, write_manifest

    built = build_manifest(directory, base_url, dataset_name)
    try:
        write_manifest(built, directory / "manifest.json")
    except OSError as exc:
        raise OutputError(f"{directory / 'manifest.json'}: cannot write ({exc.strerror or exc})") from None
    files = [f for s in built.sequences for f in s.files]
    click.echo(
        f"wrote {directory / 'manifest.json'}: {len(built.sequences)} sequences, {len(files)} files, "
        f"{_bytes(sum(f.size or 0 for f in files))}"
    )


def _bytes(n: int) -> str:
    return f"{n / 1e9:.2f} GB" if n >= 1e8 else f"{n / 1e6:.1f} MB"


def _progress_bytes() -> Progress:
    return Progress(
        TextColumn("{task.description}"),
        BarColumn(),
        DownloadColumn(),
        TransferSpeedColumn(),
        TimeRemainingColumn(),
        console=stderr,
    )


def _stop(progress: Progress) -> None:
    """Stop a progress display if it ever started (stopping an unstarted one prints a blank line)."""
    if progress.live.is_started:
        progress.stop()


def _progress() -> Progress:
    return Progress(
        TextColumn("{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TextColumn("{task.fields[unit]}"),
        TimeElapsedColumn(),
        console=stderr,
    )


def _task_id(progress: Progress, description: str, total: int | None, unit: str = "messages") -> Any:
    """Add a bar, starting the display with the first one (so early errors print alone)."""
    if not progress.live.is_started:
        progress.start()
    return progress.add_task(description, total=total, unit=unit)


def _task(progress: Progress, description: str, total: int) -> Callable[[int], None]:
    task = _task_id(progress, description, total)
    return lambda n: progress.advance(task, n)


def main(argv: list[str] | None = None) -> int:
    """Entry point of the console script; returns the exit code."""
    try:
        code = app.main(args=argv, prog_name="marslgpr-data", standalone_mode=False)
    except MarsLGPRError as exc:
        stderr.print(f"error: {exc}", markup=False, highlight=False, soft_wrap=True)
        return exc.exit_code
    except click.exceptions.Exit as exc:
        return exc.exit_code
    except click.exceptions.NoArgsIsHelpError as exc:
        click.echo(exc.ctx.get_help() if exc.ctx else "")
        return 0
    except click.UsageError as exc:
        hint = f" (see '{exc.ctx.command_path} --help')" if exc.ctx else ""
        stderr.print(f"error: {exc.format_message()}{hint}", markup=False, highlight=False, soft_wrap=True)
        return exc.exit_code
    except click.ClickException as exc:
        stderr.print(f"error: {exc.format_message()}", markup=False, highlight=False, soft_wrap=True)
        return exc.exit_code
    except (click.Abort, KeyboardInterrupt):
        stderr.print("interrupted", markup=False)
        return 130
    return code if isinstance(code, int) else 0


if __name__ == "__main__":
    sys.exit(main())
