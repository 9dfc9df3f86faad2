"""Child processes that end with their parent, however it ends (SIGKILL included).

Sits beside the floors and imports nothing of smplx_jax: the detection workers (``smplx_jax.detect``) and the batch
pool's workers (``smplx_jax.batch``) both call :func:`die_with_parent` first thing.
"""

from __future__ import annotations

import contextlib
import ctypes
import os
import signal
import sys
import threading
import time

PR_SET_PDEATHSIG = 1
"""Linux prctl option: the signal the kernel sends a process when its parent ends (linux/prctl.h)."""
PARENT_POLL_S = 0.5
"""How often a worker's watchdog checks that its parent still runs, seconds (where prctl is not available)."""


def die_with_parent(parent: int) -> None:
    """Make this process end when process ``parent`` ends: the kernel sends SIGKILL on Linux
    (``PR_SET_PDEATHSIG``), and a watchdog thread polls the parent's id as a fallback."""
    if sys.platform.startswith("linux"):
        with contextlib.suppress(OSError, AttributeError):
            ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0)
    if os.getppid() != parent:  # the parent ended before the kernel was told
        os._exit(1)
    threading.Thread(target=_watch_parent, args=(parent,), name="parent-watchdog", daemon=True).start()


def _watch_parent(parent: int) -> None:
    while os.getppid() == parent:
        time.sleep(PARENT_POLL_S)
    os._exit(1)  # the parent is gone (its children were handed to another process): stop at once
