"""The ``marslgpr-data`` command line: a thin layer over the library.

Every command is a library function first; this module parses options, shows progress and
turns a ``MarsLGPRError`` into one ``error: ...`` line and a non-zero exit code (1, or 2 for a
usage error), never a traceback.
"""

from __future__ import annotations

import sys
from collections.abc import Callable
from pathlib import Path

import click
from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn
from rich.table import Table

from . import __version__
from .errors import MarsLGPRError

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
def synth(out_dir: Path, sequences: int, duration: float, sites: str, fmt: str, cameras: bool, seed: int) -> None:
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
            on_sequence=lambda plan, total: _task(progress, f"{plan.name} ({plan.site})", total),
        )
    finally:
        progress.stop()
    table = Table(title=f"written to {out_dir}")
    for column in ("sequence", "site", "duration", "files", "size"):
        table.add_column(column)
    for entry in manifest["sequences"]:
        size = sum(f["size"] for f in entry["files"])
        table.add_row(
            entry["name"],
            entry["synthetic"]["site"],
            f"{entry['synthetic']['duration_s']:g} s",
            str(len(entry["files"])),
            f"{size / 1e6:,.1f} MB",
        )
    Console().print(table)


def _progress() -> Progress:
    return Progress(
        TextColumn("{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TextColumn("messages"),
        TimeElapsedColumn(),
        console=stderr,
    )


def _task(progress: Progress, description: str, total: int) -> Callable[[int], None]:
    """Add a bar, starting the display with the first one (so early errors print alone)."""
    if not progress.live.is_started:
        progress.start()
    task = progress.add_task(description, total=total)
    return lambda n: progress.advance(task, n)


def main(argv: list[str] | None = None) -> int:
    """Entry point of the console script; returns the exit code."""
    try:
        app.main(args=argv, prog_name="marslgpr-data", standalone_mode=False)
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
    return 0


if __name__ == "__main__":
    sys.exit(main())
