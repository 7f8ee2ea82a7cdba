"""Compiled kernels for the frame's arithmetic: ``numba.njit(cache=True)``, or plain Python.

``@kernel`` marks a function of floats, tuples of floats and float arrays (the plant's RK4 frame,
the EKF's predict, the sliding law's arithmetic). With numba installed, and the environment not
saying ``TANDEM_JIT=0``, the function is compiled by numba on its first call (``nopython`` mode,
no ``fastmath``: IEEE arithmetic in the order written, so the kernels give the interpreter's bits;
tests/unit/test_jit.py checks each against its Python to the last bit). Otherwise the decorator
is the identity: the same code runs as Python, and a machine without numba flies the same flight.

Start-up: numba itself is imported only when the first kernel is first called (an import of
numba costs about 0.4 s of CPU; a process that never flies never pays it). Then every kernel
declared so far becomes a numba dispatcher, bound in place of the Python function in its module's
namespace (so that kernels calling kernels, and module code calling them by name, reach the
compiled ones); each compiles at its own first call. The machine code is cached next to the
sources (``__pycache__``, numba's ``cache=True``: written atomically, so processes that compile
at once do not clash); a process with a warm cache loads it instead of compiling.

Not at the first frame, though: the two-process SITL counts wall time between frames (the
autopilot's sensor-frame watchdog, the simulator's resends), and a frame that waits for numba's
import and the cache (0.4 s or more; a compile takes seconds) is a sensor fault. So the objects
a flight is built from call their module's ``@warm_up`` function as they are made (the plant's
constants, the EKF, the law's parameters): the kernels load, or compile, before the first frame.

``TANDEM_JIT``: ``0`` runs the Python; unset or ``1`` compiles when numba imports. Any other value
is reported on stderr once and taken as ``1``.
"""
from __future__ import annotations

import functools
import importlib.util
import os
import sys
import threading
from typing import Callable

_ENV = "TANDEM_JIT"


def _wanted() -> bool:
    value = os.environ.get(_ENV, "1").strip()
    if value not in ("0", "1", ""):
        print(f"tandem: environment variable {_ENV}={value!r} is not 0 or 1: taken as 1 "
              f"(compiled kernels when numba is installed)", file=sys.stderr)
    return value != "0"


#: True when kernels are compiled (numba is installed and ``TANDEM_JIT`` is not ``0``).
ENABLED: bool = _wanted() and importlib.util.find_spec("numba") is not None

_pending: list = []          # (module namespace, name, Python function) not yet handed to numba
_lock = threading.Lock()


def compile_all() -> None:
    """Hand every kernel declared so far to numba (each compiles, or loads from the cache, at its
    first call). Called by the first call of any kernel; a no-op when ``ENABLED`` is False."""
    if not ENABLED:
        return
    with _lock:
        if not _pending:
            return
        from numba import njit
        for namespace, name, fn in _pending:
            namespace[name] = njit(cache=True)(fn)
        _pending.clear()


def kernel(fn: Callable, name: str | None = None) -> Callable:
    """``numba.njit(cache=True)`` when ``ENABLED`` (lazily, see the module's docstring), else
    ``fn`` itself. The kernel must be bound to ``name`` (``fn.__name__`` by default) in the
    namespace of ``fn``'s module, where the compiled kernel replaces it."""
    if not ENABLED:
        return fn
    namespace = sys.modules[fn.__module__].__dict__
    name = name or fn.__name__

    @functools.wraps(fn)
    def first_call(*args):
        compile_all()
        return namespace[name](*args)

    _pending.append((namespace, name, fn))
    return first_call


def warm_up(fn: Callable) -> Callable:
    """A module's warm-up (calls of its kernels on arguments of the flight's types): the decorated
    function runs at its first call in a process when ``ENABLED``, and is a no-op otherwise."""
    done: list = []

    @functools.wraps(fn)
    def run(*args) -> None:
        if ENABLED and not done:
            done.append(True)
            fn(*args)

    return run


def python_of(f: Callable) -> Callable:
    """The Python function behind a kernel (itself when it is not compiled): what the tests
    compare a compiled kernel with."""
    py = getattr(f, "py_func", None)        # a numba dispatcher
    if py is not None:
        return py
    return getattr(f, "__wrapped__", f)     # a kernel not yet compiled, or plain Python
