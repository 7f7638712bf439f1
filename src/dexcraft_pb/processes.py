"""Worker processes that end with their parent, however the parent ends (``kill -9`` included).

A killed parent cannot stop its workers, and an orphaned worker would run its current item to the end (minutes
of CPU for a generation task) and only then notice. So every pool's workers start with
:func:`exit_with_parent`: on Linux the kernel kills the worker when its parent dies (``prctl(PR_SET_PDEATHSIG)``),
and elsewhere a watch thread ends it within ``poll_s`` of the parent-pid change; :func:`parent_alive` is the
check a worker makes between items. :func:`run_tied_to_parent` is a process target that ties itself to its parent
before it unpickles (and so imports) its real work, which keeps the window in which a parent's death goes unseen
to the interpreter's start.

The Linux death signal follows the thread that started the worker: start workers from a thread that outlives
them (the main thread, as every pool here does).
"""

from __future__ import annotations

import ctypes
import ctypes.util
import os
import pickle
import signal
import sys
import threading
import time
from collections.abc import Callable
from typing import Any

_PR_SET_PDEATHSIG = 1  # from <linux/prctl.h>


def _request_death_signal() -> bool:
    """Ask the Linux kernel to SIGKILL this process when its parent dies; False where that is not available."""
    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or None, use_errno=True)
        return libc.prctl(_PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0) == 0
    except (OSError, AttributeError):
        return False


def parent_alive(parent_pid: int) -> bool:
    """Whether ``parent_pid`` is still this process's parent (an orphan is re-parented to another process)."""
    return os.getppid() == parent_pid


def exit_with_parent(parent_pid: int, poll_s: float = 0.5) -> None:
    """Worker initializer: end this process as soon as ``parent_pid`` is gone.

    The death signal is requested first; a parent that died before the request took effect is caught by the
    pid check right after it, and the watch thread covers systems without ``prctl``.
    """
    _request_death_signal()
    if not parent_alive(parent_pid):
        os._exit(1)

    def watch() -> None:
        while parent_alive(parent_pid):
            time.sleep(poll_s)
        os._exit(1)

    threading.Thread(target=watch, daemon=True, name="exit-with-parent").start()


def tied_payload(target: Callable[..., Any], *args: Any) -> bytes:
    """``target`` and its leading ``args`` pickled for :func:`run_tied_to_parent` (plain picklable objects only;
    queues and other objects that must travel at spawn time go as that function's trailing arguments)."""
    return pickle.dumps((target, args))


def run_tied_to_parent(parent_pid: int, payload: bytes, *spawned: Any) -> None:
    """Process target: :func:`exit_with_parent` first, then ``target(*args, *spawned)`` from ``payload``."""
    exit_with_parent(parent_pid)
    target, args = pickle.loads(payload)
    target(*args, *spawned)
