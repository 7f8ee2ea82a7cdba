"""The controllers a vehicle can fly, in the order of their ``CTL_TYPE`` numbers.

The autopilot's parameter ``CTL_TYPE`` is an index into this table; a ground station turns a
scenario's ``[autopilot] controller`` name into that number with it.
"""
from __future__ import annotations

CONTROLLERS: tuple[str, ...] = ("full", "nonadaptive", "linear", "pid", "lqr")

