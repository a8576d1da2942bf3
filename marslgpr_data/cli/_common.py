"""What every command shares: the command group, the stderr console, progress displays."""

from __future__ import annotations

from collections.abc import Callable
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

from .. import __version__

stderr = Console(stderr=True)
"""Progress and errors go to stderr; tables and listings to stdout."""


@click.group(context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, "--version", prog_name="marslgpr-data")
def app() -> None:
    """The MarsLGPR GPR rover dataset: synthesize, download, convert and inspect sequences."""


def human_bytes(n: int) -> str:
    return f"{n / 1e9:.2f} GB" if n >= 1e8 else f"{n / 1e6:.1f} MB"


def progress_bytes() -> Progress:
    return Progress(
        TextColumn("{task.description}"),
        BarColumn(),
        DownloadColumn(),
        TransferSpeedColumn(),
        TimeRemainingColumn(),
        console=stderr,
    )


def stop(progress: Progress) -> None:
    """Stop a progress display if it ever started (stopping an unstarted one prints a blank line)."""
    if progress.live.is_started:
        progress.stop()


def progress_messages() -> Progress:
    return Progress(
        TextColumn("{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TextColumn("{task.fields[unit]}"),
        TimeElapsedColumn(),
        console=stderr,
    )


def add_task(progress: Progress, description: str, total: int | None, unit: str = "messages") -> Any:
    """Add a bar, starting the display with the first one (so early errors print alone)."""
    if not progress.live.is_started:
        progress.start()
    return progress.add_task(description, total=total, unit=unit)


def task_advancer(progress: Progress, description: str, total: int) -> Callable[[int], None]:
    task = add_task(progress, description, total)
    return lambda n: progress.advance(task, n)
