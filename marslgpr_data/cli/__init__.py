"""The ``marslgpr-data`` command line: a thin layer over the library.

Every command is a library function first; this module parses options, shows progress and
turns a ``MarsLGPRError`` into one ``error: ...`` line and an exit code, never a traceback. A
library ``ParameterError`` names the flag (``--workers``), not the Python parameter.

Exit codes, the same for every command:

- 0: done.
- 1: the data or the system failed: a corrupt or unreadable file, an invalid file found by
  ``validate``, a sequence that failed to convert, another run holding the destination's lock
  (``BusyError``), a write that failed (``OutputError``, any ``OSError``).
- 2: the command line is wrong: a bad option or value, a path given on the command line that
  does not exist, an unknown sequence name (``UsageError`` and click's usage errors).
- 130: interrupted. Ctrl-C prints ``interrupted`` and exits 130 once the command has cleaned
  up; a second Ctrl-C exits at once (see ``marslgpr_data.interrupt``).
"""

from __future__ import annotations

import sys

import click

from .. import interrupt
from ..errors import MarsLGPRError, ParameterError
from . import baselines, convert, download, plot, report, synth  # noqa: F401  (each module registers its commands)
from ._common import add_verbosity, app, error, flag_for, invoked_command, stderr

__all__ = ["app", "main"]

add_verbosity(app)


def main(argv: list[str] | None = None) -> int:
    """Entry point of the console script; returns the exit code."""
    argv = sys.argv[1:] if argv is None else list(argv)
    try:
        with interrupt.handling_sigint():
            code = app.main(args=argv, prog_name="marslgpr-data", standalone_mode=False)
    except ParameterError as exc:
        flag = flag_for(invoked_command(argv), exc.parameter)
        error(f"{flag} {exc.problem}" if flag else str(exc))
        return exc.exit_code
    except MarsLGPRError as exc:
        error(str(exc))
        return exc.exit_code
    except click.exceptions.Exit as exc:
        return exc.exit_code
    except click.exceptions.NoArgsIsHelpError as exc:
        click.echo(exc.ctx.get_help() if exc.ctx else "")
        return 0
    except click.UsageError as exc:
        hint = f" (see '{exc.ctx.command_path} --help')" if exc.ctx else ""
        error(f"{exc.format_message()}{hint}")
        return exc.exit_code
    except click.ClickException as exc:
        error(exc.format_message())
        return exc.exit_code
    except (click.Abort, KeyboardInterrupt):
        stderr.print("interrupted", markup=False)
        return interrupt.EXIT_CODE
    except OSError as exc:  # the library turns its write failures into OutputError; this is the net below it
        where = f"{exc.filename}: " if exc.filename else ""
        error(f"{where}{exc.strerror or exc}")
        return 1
    return code if isinstance(code, int) else 0


if __name__ == "__main__":
    sys.exit(main())
