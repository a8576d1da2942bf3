"""Worker processes that never outlive the run that started them.

A ``kill -9`` of ``convert --workers N`` gives its workers no chance to be told. On Linux the
kernel sends each worker SIGKILL when its parent dies (``PR_SET_PDEATHSIG``); everywhere, a
watcher thread notices the parent is gone (the worker is re-parented) within half a second.
Either way no orphan goes on writing files or holding the terminal's pipes.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import os
import signal
import sys
import threading
import time

_PR_SET_PDEATHSIG = 1
POLL_S = 0.5


def _kernel_kills_with_parent() -> None:
    if not sys.platform.startswith("linux"):
        return
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
        libc.prctl(_PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0)
    except (OSError, AttributeError):
        pass  # the watcher below still covers it


def _watch(parent_pid: int) -> None:
    while True:
        if os.getppid() != parent_pid:
            os._exit(1)
        time.sleep(POLL_S)


def die_with_parent(parent_pid: int) -> None:
    """Make the calling process exit as soon as ``parent_pid`` (its parent) is gone."""
    _kernel_kills_with_parent()
    if os.getppid() != parent_pid:  # the parent died before the request above took effect
        os._exit(1)
    threading.Thread(target=_watch, args=(parent_pid,), name="parent-watch", daemon=True).start()
