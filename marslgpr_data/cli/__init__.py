"""The ``marslgpr-data`` command line: a thin layer over the library.

Every command is a library function first; this module parses options, shows progress and
turns a ``MarsLGPRError`` into one ``error: ...`` line and a non-zero exit code (1, or 2 for a
usage error), never a traceback. Ctrl-C prints ``interrupted`` and exits 130 once the
command has cleaned up; a second Ctrl-C exits at once (see ``marslgpr_data.interrupt``).
"""

from __future__ import annotations

import sys

import click

from .. import interrupt
from ..errors import MarsLGPRError
from . import convert, download, synth  # noqa: F401  (each module registers its commands)
from ._common import add_verbosity, app, stderr

__all__ = ["app", "main"]

add_verbosity(app)


def main(argv: list[str] | None = None) -> int:
    """Entry point of the console script; returns the exit code."""
    try:
        with interrupt.handling_sigint():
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
        return interrupt.EXIT_CODE
    return code if isinstance(code, int) else 0


if __name__ == "__main__":
    sys.exit(main())
