"""Rotor commands from the HIL link: fractions of T_max, the armed bit, bad values made safe.

The rotor lag itself, ``T = c_t/(tau s + 1) T_d`` bounded to ``[0, T_max]``, is integrated with
the plant (``plant.py``); this module turns one ``HIL_ACTUATOR_CONTROLS`` into the two commands,
and ``EscTimeout`` is the ESCs' signal-loss timeout: a command older than the timeout (simulated
time) is dropped and the rotors are commanded zero until the next one.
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
        self.armed = (mode & MAV_MODE_FLAG_SAFETY_ARMED) != 0
        u, v = controls[0], controls[1]
        if 0.0 <= u <= 1.0 and 0.0 <= v <= 1.0:   # taken as they are (NaN fails the comparison)
            self.left, self.right = u, v
        else:
            self.left = self._clean(u)
            self.right = self._clean(v)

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


class EscTimeout:
    """The ESCs' command timeout: ``heard(t_us)`` when a command is taken, ``expired(t_us)`` before
    each frame is integrated: True once per silence, when the last command is ``timeout_us`` old
    (simulated time; 0: never). The last command is held until then, as an ESC holds its last
    input until its signal-loss timeout."""

    def __init__(self, timeout_us: int):
        self.timeout_us = timeout_us
        self.last_us: int | None = None    # when the last command was taken (None: none yet)
        self.cut = False                   # the rotors are cut until the next command
        self.count = 0

    def heard(self, t_us: int) -> None:
        self.last_us, self.cut = t_us, False

    def expired(self, t_us: int) -> bool:
        if self.cut or self.timeout_us <= 0 or self.last_us is None or t_us - self.last_us < self.timeout_us:
            return False
        self.cut = True
        self.count += 1
        return True
