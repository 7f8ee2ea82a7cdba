"""Giving freed memory back to the system at a quiet point (after a landing, between runs).

CPython's small-object allocator and numpy's arrays live on the C library's heap. What a flight
frees (a mission's planning, the temporaries of a burst of messages) goes back to that heap, but
glibc keeps the pages of its arenas resident unless told: the process's resident size then
follows the highest it has ever been, not what it holds. ``release_free_memory()`` asks glibc to
return the free pages (``malloc_trim(0)``); elsewhere (musl, macOS, Windows) it does nothing."""
from __future__ import annotations

import ctypes
import ctypes.util
import sys

_trim = None
_looked = False


def _malloc_trim():
    global _trim, _looked
    if not _looked:
        _looked = True
        if sys.platform.startswith("linux"):
            try:
                libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
                fn = libc.malloc_trim           # glibc only (AttributeError elsewhere)
                fn.argtypes, fn.restype = [ctypes.c_size_t], ctypes.c_int
                _trim = fn
            except (OSError, AttributeError):
                _trim = None
    return _trim


def release_free_memory() -> bool:
    """Return the C heap's free pages to the system; True when it could (glibc)."""
    fn = _malloc_trim()
    if fn is None:
        return False
    fn(0)
    return True
