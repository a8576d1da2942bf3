"""Ctrl-C that always stops the toolkit, and stops it cleanly.

The first SIGINT raises ``KeyboardInterrupt`` as usual and is remembered: one that a library
swallows (Python ignores an exception raised inside a ``__del__``, and h5py and rosbags run
cleanup there) is raised again at the next ``checkpoint()`` of a long loop. Cleanup then runs
(partial outputs removed, workers stopped). A second SIGINT exits at once with status 130.
"""

from __future__ import annotations

import contextlib
import os
import signal
import threading
from collections.abc import Iterator
from types import FrameType

_requested = threading.Event()

EXIT_CODE = 130
"""128 + SIGINT, what a shell reports for a program stopped by Ctrl-C."""


def _on_sigint(signum: int, frame: FrameType | None) -> None:
    if _requested.is_set():
        os.write(2, b"interrupted again: exiting now\n")
        os._exit(EXIT_CODE)
    _requested.set()
    raise KeyboardInterrupt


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
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)
        _requested.clear()
