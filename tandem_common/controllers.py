"""The controllers a vehicle can fly, in the order of their ``CTL_TYPE`` numbers.

The autopilot's parameter ``CTL_TYPE`` is an index into this table; a ground station turns a
scenario's ``[autopilot] controller`` name into that number with it.
"""
from __future__ import annotations

CONTROLLERS: tuple[str, ...] = ("full", "nonadaptive", "linear", "pid", "lqr")


def ctl_type(name: str) -> int:
    """The ``CTL_TYPE`` number of a controller name (ValueError naming the known ones)."""
    if name not in CONTROLLERS:
        raise ValueError(f"{name!r}: must be one of {', '.join(CONTROLLERS)}")
    return CONTROLLERS.index(name)
