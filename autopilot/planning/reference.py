"""Trajectory sources: a reference sample ``(x_d, xd_d, xdd_d, z_d, zd_d, zdd_d)`` at a time.

Pure and time-indexed (``sample(t_s) -> Reference``), so the commander can switch between them:

- ``PaperCircle``: the paper's eq. 42, a 10 m circle of period ``T1`` with a 0.2 m wobble of
  period ``T2``, about a settable centre, started at ``t0_s``.
- ``Hold``: a point at rest.
- ``MinJerk``: a minimum-jerk segment between two points at rest (take-off, point to point).
- ``Descent``: a constant-speed descent that goes on below the ground until landing is detected.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from ..control.interface import Reference


@dataclass(frozen=True)
class PaperCircle:
    center_x_m: float = 0.0
    center_z_m: float = 15.0
    T1_s: float = 20.0
    T2_s: float = 5.0
    t0_s: float = 0.0
    radius_m: float = 10.0
    wobble_m: float = 0.2

    def sample(self, t_s: float) -> Reference:
        t = t_s - self.t0_s
        w1 = 2.0 * math.pi / self.T1_s
        w2 = 2.0 * math.pi / self.T2_s
        R, r = self.radius_m, self.wobble_m
        c1, s1, c2, s2 = math.cos(w1 * t), math.sin(w1 * t), math.cos(w2 * t), math.sin(w2 * t)
        # eq. 42 (note: both axes carry 0.2 cos(2 pi t/T2))
        return Reference(
            x_d_m=self.center_x_m + R * c1 + r * c2,
            xd_d_mps=-R * w1 * s1 - r * w2 * s2,
            xdd_d_mps2=-R * w1 * w1 * c1 - r * w2 * w2 * c2,
            z_d_m=self.center_z_m + R * s1 + r * c2,
            zd_d_mps=R * w1 * c1 - r * w2 * s2,
            zdd_d_mps2=-R * w1 * w1 * s1 - r * w2 * w2 * c2,
            xddd_d_mps3=R * w1 ** 3 * s1 + r * w2 ** 3 * s2,
            zddd_d_mps3=-R * w1 ** 3 * c1 + r * w2 ** 3 * s2,
        )


@dataclass(frozen=True)
class Hold:
    x_m: float
    z_m: float

    def sample(self, t_s: float) -> Reference:
        return Reference(self.x_m, 0.0, 0.0, self.z_m, 0.0, 0.0)


@dataclass(frozen=True)
class MinJerk:
    """From (x0, z0) at rest at t0 to (x1, z1) at rest at t0 + T: p = p0 + (p1-p0)(10u^3-15u^4+6u^5)."""
    x0_m: float
    z0_m: float
    x1_m: float
    z1_m: float
    t0_s: float
    T_s: float

    @staticmethod
    def for_speed(x0, z0, x1, z1, t0_s, speed_mps, min_T_s=1.0) -> "MinJerk":
        """Duration so that the peak speed (1.875 x mean) is ``speed_mps``."""
        dist = math.hypot(x1 - x0, z1 - z0)
        return MinJerk(x0, z0, x1, z1, t0_s, max(min_T_s, 1.875 * dist / speed_mps))

    @property
    def t_end_s(self) -> float:
        return self.t0_s + self.T_s

    def sample(self, t_s: float) -> Reference:
        u = min(max((t_s - self.t0_s) / self.T_s, 0.0), 1.0)
        p = u ** 3 * (10.0 - 15.0 * u + 6.0 * u * u)
        v = 30.0 * u * u * (1.0 - u) ** 2 / self.T_s
        a = 60.0 * u * (1.0 - u) * (1.0 - 2.0 * u) / self.T_s ** 2
        j = 60.0 * (1.0 - 6.0 * u + 6.0 * u * u) / self.T_s ** 3 if 0.0 < u < 1.0 else 0.0
        dx, dz = self.x1_m - self.x0_m, self.z1_m - self.z0_m
        return Reference(self.x0_m + dx * p, dx * v, dx * a, self.z0_m + dz * p, dz * v, dz * a, dx * j, dz * j)


@dataclass(frozen=True)
class Descent:
    """Straight down at ``speed_mps`` from z0 at t0 (eased in over ``ease_s``), without end."""
    x_m: float
    z0_m: float
    t0_s: float
    speed_mps: float
    ease_s: float = 1.0

    def sample(self, t_s: float) -> Reference:
        t = max(t_s - self.t0_s, 0.0)
        v, e = self.speed_mps, self.ease_s
        if t < e:   # quadratic ease-in: velocity ramps from 0 to -v
            return Reference(self.x_m, 0.0, 0.0, self.z0_m - 0.5 * v * t * t / e, -v * t / e, -v / e)
        return Reference(self.x_m, 0.0, 0.0, self.z0_m - 0.5 * v * e - v * (t - e), -v, 0.0)
