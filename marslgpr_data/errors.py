"""The one error hierarchy of the toolkit.

Library code raises these; the CLI turns them into a single ``error: ...`` line and a
non-zero exit code (``exit_code``), never a traceback. Messages say what went wrong, on which
file, and what the user can do about it.
"""

from __future__ import annotations


class MarsLGPRError(Exception):
    """Base class of every error the toolkit raises on purpose."""

    exit_code: int = 1


class UsageError(MarsLGPRError):
    """The user asked for something that cannot be done as asked (bad option, bad path)."""

    exit_code = 2


class ParameterError(UsageError, ValueError):
    """A bad argument to a library function or class.

    The message names the parameter as a Python caller spells it (``workers must be at least
    1, not 0``); the CLI shows the flag instead (``--workers``). It is also a ``ValueError``,
    what Python callers expect of a bad value.
    """

    def __init__(self, parameter: str, problem: str) -> None:
        self.parameter = parameter
        self.problem = problem
        super().__init__(f"{parameter} {problem}")


class ConfigError(MarsLGPRError):
    """A shipped or user-supplied configuration file is missing or malformed."""


class DataError(MarsLGPRError):
    """Input data (a bag, a pose file, a manifest) is unreadable or inconsistent."""


class OutputError(MarsLGPRError):
    """The output cannot be written (disk full, no permission); nothing partial is kept."""


class UnreachableError(MarsLGPRError):
    """A server the command needs (a mirror, a Dask scheduler) did not answer, or failed: the
    system failed, not the command line."""


class BusyError(MarsLGPRError):
    """Another run holds the destination (its lock); wait for it or pick another destination."""
