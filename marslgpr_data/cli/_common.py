"""What every command shares: the command group, the stderr console, progress displays, and how
a library parameter is named on the command line."""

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
    """The MarsLGPR GPR rover dataset: synthesize, download, convert and inspect sequences; train and
    evaluate the paper's baselines on them."""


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
            click.Option(flags, is_flag=True, expose_value=False, callback=_remember, help=help_text)
            for flags, help_text in (
                (["-q", "--quiet"], "Print only errors and warnings: no progress, no summary."),
                (["-v", "--verbose"], "Also say what is done and why (what is skipped, which path was read)."),
            )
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


def note(message: str) -> None:
    """A line on stderr about the run (an estimate, what is about to happen), unless ``--quiet``."""
    if not quiet():
        stderr.print(message, markup=False, highlight=False, soft_wrap=True)


def error(message: str) -> None:
    """``error: ...`` on stderr, always: one line, however long (a path is never broken)."""
    stderr.print(f"error: {message}", markup=False, highlight=False, soft_wrap=True)


def warn(message: str) -> None:
    """``warning: ...`` on stderr, always (also with ``--quiet``)."""
    stderr.print(f"warning: {message}", markup=False, highlight=False, soft_wrap=True)


PARAMETER_OPTIONS = {
    "duration_s": "duration",
    "gpr_bound_mv": "gpr_bound",
    "sequences": "names",
    "topics": "topics_file",
    "slip_window_s": "slip_window",
    "speed_window_s": "speed_window",
}
"""Library parameter -> the Python name of the option that sets it, where the two differ (``convert``'s
``sequences`` is its ``--sequences`` option, named ``names``). Looked up only when the command has no
option of the parameter's own name (``synth``'s ``--sequences`` is named ``sequences``)."""


def invoked_command(argv: list[str]) -> click.Command | None:
    """The command ``argv`` runs (``manifest build`` is ``build``); None if it names none.

    The groups take no option with a value, so every word that is not an option names a command
    until a command that is not a group is reached."""
    command: click.Command = app
    for word in argv:
        if not isinstance(command, click.Group):
            break
        if word.startswith("-"):
            continue
        found = command.commands.get(word)
        if found is None:
            return None
        command = found
    return None if isinstance(command, click.Group) else command


def flags(command: click.Command) -> dict[str, str]:
    """{Python name of each parameter: how the command line spells it}: an option's longest flag
    (``--workers``), an argument's metavar (``DEST``)."""
    spelled = {}
    for param in command.params:
        if param.name is None:
            continue
        if isinstance(param, click.Option):
            spelled[param.name] = max(param.opts, key=len)
        else:
            spelled[param.name] = param.human_readable_name
    return spelled


def flag_for(command: click.Command | None, parameter: str) -> str | None:
    """The flag of ``command`` that sets the library's ``parameter``, or None if it has none."""
    if command is None:
        return None
    spelled = flags(command)
    return spelled.get(parameter) or spelled.get(PARAMETER_OPTIONS.get(parameter, ""))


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
