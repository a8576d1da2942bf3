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


def _remember(ctx: click.Context, param: click.Parameter, value: bool) -> None:
    ctx.meta[f"marslgpr.{param.name}"] = value or ctx.meta.get(f"marslgpr.{param.name}", False)
    if ctx.meta.get("marslgpr.quiet") and ctx.meta.get("marslgpr.verbose"):
        raise click.UsageError("--quiet and --verbose exclude each other; give one", ctx)


def add_verbosity(group: click.Group) -> None:
    """Give every command of ``group`` (and of its subgroups) ``--quiet`` and ``--verbose``."""
    for command in group.commands.values():
        if isinstance(command, click.Group):
            add_verbosity(command)
            continue
        command.params += [
            click.Option(
                ["-q", "--quiet"],
                is_flag=True,
                expose_value=False,
                callback=_remember,
                help="Print only errors and warnings: no progress, no summary.",
            ),
            click.Option(
                ["-v", "--verbose"],
                is_flag=True,
                expose_value=False,
                callback=_remember,
                help="Also say what is done and why (what is skipped, which path was read).",
            ),
        ]


def quiet() -> bool:
    """``--quiet`` was given to the running command."""
    ctx = click.get_current_context(silent=True)
    return bool(ctx and ctx.meta.get("marslgpr.quiet"))


def verbose() -> bool:
    """``--verbose`` was given to the running command."""
    ctx = click.get_current_context(silent=True)
    return bool(ctx and ctx.meta.get("marslgpr.verbose"))


def say(message: str) -> None:
    """A result line on stdout, unless ``--quiet``."""
    if not quiet():
        click.echo(message)


def detail(message: str) -> None:
    """A line on stderr only with ``--verbose``."""
    if verbose():
        stderr.print(message, markup=False, highlight=False, soft_wrap=True)


def warn(message: str) -> None:
    """``warning: ...`` on stderr, always (also with ``--quiet``)."""
    stderr.print(f"warning: {message}", markup=False, highlight=False, soft_wrap=True)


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
        disable=quiet(),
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
        disable=quiet(),
    )


def add_task(progress: Progress, description: str, total: int | None, unit: str = "messages") -> Any:
    """Add a bar, starting the display with the first one (so early errors print alone)."""
    if not progress.live.is_started:
        progress.start()
    return progress.add_task(description, total=total, unit=unit)


def task_advancer(progress: Progress, description: str, total: int) -> Callable[[int], None]:
    task = add_task(progress, description, total)
    return lambda n: progress.advance(task, n)
