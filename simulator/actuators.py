"""Rotor commands from the HIL link: fractions of T_max, the armed bit, bad values made safe.

The rotor lag itself, ``T = c_t/(tau s + 1) T_d`` bounded to ``[0, T_max]``, is integrated with
the plant (``plant.py``); this module turns one ``HIL_ACTUATOR_CONTROLS`` into the two commands.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

MAV_MODE_FLAG_SAFETY_ARMED = 128


@dataclass
class CommandStats:
    non_finite: int = 0   # NaN or inf controls, replaced by 0
    clamped: int = 0      # controls outside [0, 1], clamped

    def as_dict(self) -> dict:
        return {"non_finite_controls": self.non_finite, "clamped_controls": self.clamped}


@dataclass
class RotorCommand:
    """Commands of rotor L (front, controls[0]) and R (rear, controls[1]) in [0, 1] of T_max."""
    left: float = 0.0
    right: float = 0.0
    armed: bool = False
    stats: CommandStats = field(default_factory=CommandStats)

    def set_from(self, controls, mode: int) -> None:
        self.armed = bool(mode & MAV_MODE_FLAG_SAFETY_ARMED)
        self.left = self._clean(controls[0])
        self.right = self._clean(controls[1])

    def _clean(self, u: float) -> float:
        if not math.isfinite(u):
            self.stats.non_finite += 1
            return 0.0
        if u < 0.0:
            self.stats.clamped += 1
            return 0.0
        if u > 1.0:
            self.stats.clamped += 1
            return 1.0
        return u

    def fractions(self) -> tuple[float, float]:
        """What the rotors are asked for: nothing while disarmed."""
        return (self.left, self.right) if self.armed else (0.0, 0.0)
