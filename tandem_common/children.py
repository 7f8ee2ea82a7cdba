"""Child processes that exit with their parent: ``tandem sitl`` and ``tandem fly`` start the
simulator and the autopilot with ``PARENT_ENV`` set to their own pid, and each program calls
``die_with_parent()`` first thing. On Linux that asks the kernel (``prctl(PR_SET_PDEATHSIG,
SIGTERM)``) for a SIGTERM when the parent dies, however it dies (SIGKILL included), so a killed
``tandem sitl`` leaves no vehicle flying; SIGTERM stops either program cleanly (logs closed).
Elsewhere a thread watches the parent's pid instead. A parent already gone when the child
starts: the child exits at once.

``stop(*procs)`` is the one teardown of child processes (``subprocess.Popen``) the programs, the
benchmarks and the tests use: a signal (SIGTERM unless told otherwise) to each that still runs,
then SIGKILL for whatever has not exited within ``wait_s`` (in all, not per process), and every
one reaped, so that no process, zombie or port is left behind.
"""
from __future__ import annotations

import os
import signal
import subprocess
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


def _signal(p: subprocess.Popen, sig: int, group: bool) -> None:
    try:
        if group:
            os.killpg(p.pid, sig)
        elif p.poll() is None:
            p.send_signal(sig)
    except (ProcessLookupError, PermissionError):
        pass


def _reap(p: subprocess.Popen, collect: bool, timeout_s: float | None) -> tuple:
    """Wait for ``p`` (reading its pipes to the end with ``collect``); TimeoutExpired if it runs on."""
    if collect:
        if p.stdin is not None and p.stdin.closed:
            p.stdin = None              # closed by the caller (its end of input): nothing to flush
        try:
            return p.communicate(timeout=timeout_s)
        except ValueError:              # its pipes were read to the end and closed already
            pass
    p.wait(timeout_s)
    return (None, None)


def stop(*procs: subprocess.Popen | None, sig: int = signal.SIGTERM, wait_s: float = 10.0, grace_s: float = 0.0,
         collect: bool = False, group: bool = False) -> list[tuple[str | None, str | None]]:
    """Stop child processes and reap them; never raises for one that had to be killed or had
    already exited (``None`` entries are skipped).

    ``grace_s``: first wait that long for them to end on their own (a program told to stop through
    its input). Then ``sig`` to each still running, and a wait of at most ``wait_s`` in all; SIGKILL
    for what is left. ``group``: signal each one's process group (a child started with
    ``start_new_session=True``, and everything it started; what is left of the group gets SIGKILL
    at the end). ``collect``: read their pipes to the end (``communicate``) while waiting. Returns
    one ``(stdout, stderr)`` per process (None where nothing was piped or collected)."""
    live = [p for p in procs if p is not None]
    got: dict[int, tuple] = {}

    def wait_all(until: float) -> None:
        for p in live:
            if id(p) not in got:
                try:
                    got[id(p)] = _reap(p, collect, max(0.0, until - time.monotonic()))
                except subprocess.TimeoutExpired:
                    pass

    try:
        if grace_s > 0:
            wait_all(time.monotonic() + grace_s)
        for p in live:
            if id(p) not in got:
                _signal(p, sig, group)
        wait_all(time.monotonic() + wait_s)
    finally:
        for p in live:
            if id(p) not in got:
                _signal(p, signal.SIGKILL, group)
                got[id(p)] = _reap(p, collect, None)
            elif group:
                _signal(p, signal.SIGKILL, True)     # whatever of its group outlived it
    return [got.get(id(p), (None, None)) for p in procs]
