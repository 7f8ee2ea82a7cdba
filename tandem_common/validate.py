"""One check for the numbers every program reads from files, command lines and the wire:
"a finite number, optionally in a range", with one wording for its errors.

    number(v, "key 'plant.m_kg'", lo=0.0, lo_open=True, unit="kg", error=ScenarioError)

raises ``error("key 'plant.m_kg' = -1.0: out of range (0, inf) kg")``. The three ways to fail:

- ``NAME = VALUE: must be a finite number`` (not a number, a boolean, NaN or infinite);
- ``NAME = VALUE: must be a whole number`` (``whole=True`` and a fraction);
- ``NAME = VALUE: out of range [lo, hi] UNIT`` (``(`` for an open lower bound, ``inf`` for none).

``NAME`` is the caller's: ``key 'section.key'`` for scenario files, the bare parameter name for
parameters. Callers that know the file prefix it (``path: key '...' = ...``); the exception's
``why`` holds the reason alone.
"""
from __future__ import annotations

import argparse
import math
import tomllib


def interval(lo: float | None, hi: float | None, lo_open: bool = False) -> str:
    """``[lo, hi]`` in the wording of the range errors (``inf`` for a missing bound)."""
    left = "(-inf" if lo is None else f"{'(' if lo_open else '['}{lo:g}"
    right = "inf)" if hi is None else f"{hi:g}]"
    return f"{left}, {right}"


def number(value, name: str, lo: float | None = None, hi: float | None = None, *, lo_open: bool = False,
           unit: str = "", whole: bool = False, error: type[Exception] = ValueError) -> float:
    """``value`` as a float if it is a finite number (not a bool) within [lo, hi] (``lo_open``:
    above lo), a whole number if ``whole``; else ``error`` naming ``name`` and the value."""
    why = None
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        why = "must be a finite number"
    elif whole and not float(value).is_integer():
        why = "must be a whole number"
    elif (lo is not None and (value <= lo if lo_open else value < lo)) or (hi is not None and value > hi):
        why = f"out of range {interval(lo, hi, lo_open)}{' ' + unit if unit else ''}"
    if why is not None:
        e = error(f"{name} = {value!r}: {why}")
        e.why = why           # the reason alone, for a caller that names the key its own way
        raise e
    return float(value)


# -- command lines ------------------------------------------------------------------------------
def arg_number(lo: float | None = None, hi: float | None = None, *, lo_open: bool = False, whole: bool = False,
               unit: str = ""):
    """An argparse ``type``: a finite number in [lo, hi] (a whole one if ``whole``), else argparse's
    error naming the flag and the value (``argument --port: '70000': out of range [0, 65535]``)."""
    def number_arg(text: str):
        try:
            v = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r}: must be a {'whole ' if whole else ''}number") from None
        try:
            v = number(v, "", lo, hi, lo_open=lo_open, unit=unit, whole=whole)
        except ValueError as e:
            raise argparse.ArgumentTypeError(f"{text!r}: {e.why}") from None
        return int(v) if whole else v
    return number_arg


SEEDS_FORM = "seeds like 0-2, 0,3,5 or 0,3,5-7"


def seed_list(text: str) -> list[int]:
    """The seeds of ``"0-2"``, ``"0,3,5"`` or ``"0,3,5-7"`` (campaign specs and the benchmarks'
    ``--seeds``); ``ValueError`` with the reason alone (the caller names the flag or key)."""
    out: list[int] = []
    try:
        for part in text.split(","):
            a, _, b = part.strip().partition("-")
            out += list(range(int(a), int(b) + 1)) if b else [int(a)]
    except ValueError:
        raise ValueError(f"expected {SEEDS_FORM}") from None
    if not out:
        raise ValueError("no seed")
    if len(set(out)) != len(out):
        raise ValueError("a seed is listed twice")
    if any(not 0 <= s < 2 ** 32 for s in out):
        raise ValueError("seeds are 0 to 2^32 - 1")
    return out


PORT = arg_number(0, 65535, whole=True)          # a UDP port (0: any free one)
SYSTEM_ID = arg_number(1, 255, whole=True)       # a MAVLink system id
SEED = arg_number(0, 2 ** 32 - 1, whole=True)


class OneLineParser(argparse.ArgumentParser):
    """argparse with its usage errors on one line: ``PROG: error: WHAT`` (exit code 2)."""

    def error(self, message):
        self.exit(2, f"{self.prog}: error: {message}\n")


def read_toml(path, error: type[Exception] = ValueError) -> dict:
    """The TOML document in the file at ``path``; ``error("PATH: why")`` when it cannot be read,
    is not UTF-8 text, or is not valid TOML (scenario files and campaign specs alike)."""
    try:
        with open(path, "rb") as fh:
            return tomllib.load(fh)
    except tomllib.TOMLDecodeError as e:
        raise error(f"{path}: not valid TOML: {e}") from None
    except UnicodeDecodeError as e:
        raise error(f"{path}: not UTF-8 text (byte {e.start}: {e.object[e.start:e.start + 1]!r})") from None
    except OSError as e:
        raise error(f"{path}: cannot read: {e.strerror or e}") from None
