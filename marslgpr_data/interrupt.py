"""Ctrl-C that always stops the toolkit, and stops it cleanly.

The first SIGINT raises ``KeyboardInterrupt`` as usual and is remembered: one that a library
swallows (Python ignores an exception raised inside a ``__del__``, and h5py and rosbags run
cleanup there, and in weakref callbacks) is raised again at the next ``checkpoint()`` of a long
loop, and Python's "Exception ignored in ..." report of it is not printed: the interrupt is not
lost, so the user sees one ``interrupted`` line, not a traceback. Cleanup then runs (partial
outputs removed, workers stopped). A second SIGINT exits at once with status 130.
"""

from __future__ import annotations

import contextlib
import os
import signal
import sys
import threading
from collections.abc import Iterator
from types import FrameType

_requested = threading.Event()

EXIT_CODE = 130
"""128 + SIGINT, what a shell reports for a program stopped by Ctrl-C."""


_deferring = 0
"""Inside ``deferred()``: a first Ctrl-C is remembered, and raised when the block ends."""


def _on_sigint(signum: int, frame: FrameType | None) -> None:
    if _requested.is_set():
        os.write(2, b"interrupted again: exiting now\n")
        os._exit(EXIT_CODE)
    _requested.set()
    if not _deferring:
        raise KeyboardInterrupt


@contextlib.contextmanager
def deferred() -> Iterator[None]:
    """Run a few steps that must not be cut in the middle (a rename and the file's ``.sha256``):
    a Ctrl-C during the block takes effect when it ends. A second one still exits at once."""
    global _deferring
    _deferring += 1
    try:
        yield
    finally:
        _deferring -= 1
    checkpoint()


def checkpoint() -> None:
    """Raise ``KeyboardInterrupt`` if Ctrl-C was pressed, even if its first raise was lost."""
    if _requested.is_set():
        raise KeyboardInterrupt


@contextlib.contextmanager
def handling_sigint() -> Iterator[None]:
    """Install the handler for the duration of a command (main thread only; else a no-op)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    _requested.clear()
    previous = signal.signal(signal.SIGINT, _on_sigint)
    previous_hook = sys.unraisablehook

    def quiet_about_remembered_interrupts(report: sys.UnraisableHookArgs) -> None:
        if report.exc_type is KeyboardInterrupt and _requested.is_set():
            return  # raised again by the next checkpoint()
        previous_hook(report)

    sys.unraisablehook = quiet_about_remembered_interrupts
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)
        sys.unraisablehook = previous_hook
        _requested.clear()
