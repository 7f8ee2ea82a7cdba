"""Child processes that exit with their parent: ``tandem sitl`` and ``tandem fly`` start the
simulator and the autopilot with ``PARENT_ENV`` set to their own pid, and each program calls
``die_with_parent()`` first thing. On Linux that asks the kernel (``prctl(PR_SET_PDEATHSIG,
SIGTERM)``) for a SIGTERM when the parent dies, however it dies (SIGKILL included), so a killed
``tandem sitl`` leaves no vehicle flying; SIGTERM stops either program cleanly (logs closed).
Elsewhere a thread watches the parent's pid instead. A parent already gone when the child
starts: the child exits at once.
"""
from __future__ import annotations

import os
import signal
import sys
import threading
import time

PARENT_ENV = "TANDEM_PARENT_PID"
_PR_SET_PDEATHSIG = 1


def child_env(env: dict | None = None) -> dict:
    """``env`` (default: this process's) with ``PARENT_ENV`` naming this process."""
    return dict(os.environ if env is None else env, **{PARENT_ENV: str(os.getpid())})


def _watch(parent: int) -> None:
    while os.getppid() == parent:
        time.sleep(0.2)
    os.kill(os.getpid(), signal.SIGTERM)


def die_with_parent(environ=os.environ) -> None:
    """If ``PARENT_ENV`` names a parent: exit with it (see the module docstring)."""
    text = environ.get(PARENT_ENV)
    if not text:
        return
    try:
        parent = int(text)
    except ValueError:
        return
    armed = False
    if sys.platform.startswith("linux"):
        try:
            import ctypes
            libc = ctypes.CDLL(None, use_errno=True)
            armed = libc.prctl(_PR_SET_PDEATHSIG, int(signal.SIGTERM), 0, 0, 0) == 0
        except (OSError, AttributeError):
            armed = False
    if os.getppid() != parent:       # the parent died before the request took effect
        sys.exit(0)
    if not armed:
        threading.Thread(target=_watch, args=(parent,), daemon=True, name="parent-watch").start()
