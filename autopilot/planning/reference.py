"""Trajectory sources: a reference sample ``(x_d, xd_d, xdd_d, z_d, zd_d, zdd_d)`` at a time.

Pure and time-indexed (``sample(t_s) -> Reference``), so the commander can switch between them:

- ``PaperCircle``: the paper's eq. 42, a 10 m circle of period ``T1`` with a 0.2 m wobble of
  period ``T2``, about a settable centre, started at ``t0_s``.
- ``Hold``: a point at rest.
- ``MinJerk``: a minimum-jerk segment between two points at rest (take-off, point to point).
- ``Descent``: a constant-speed descent that goes on below the ground until landing is detected.
- ``Rejoin``: from a point in motion back to a point at rest (a quintic per axis): the braking
  curve after the estimate jumped (a GPS reset) under a hold.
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



@dataclass(frozen=True)
class Rejoin:
    """From (x0, z0) moving at (xd0, zd0) at ``t0_s`` back to (x1, z1) at rest: first a braking
    curve along the velocity, ``v(u) = v0 (1 - 3u^2 + 2u^3)`` for ``u = (t - t0) / T_brake_s`` (the
    acceleration ``6 v0 u (u - 1) / T`` is zero at both ends, its peak ``1.5 |v0| / T``; it stops
    ``v0 T / 2`` further on), then a ``MinJerk`` from where it stopped to (x1, z1), and it holds
    that point after. The reference after the estimate jumped (a GPS reset) under a hold: it
    starts where the estimate now puts the vehicle, with its velocity, instead of a point hold
    that the controller chases with all it has."""
    x0_m: float
    z0_m: float
    xd0_mps: float
    zd0_mps: float
    x1_m: float
    z1_m: float
    t0_s: float
    T_brake_s: float
    T_back_s: float

    @staticmethod
    def for_limits(x0, z0, xd0, zd0, x1, z1, t0_s, brake_acc_mps2, back_acc_mps2, speed_max_mps,
                   min_T_s=1.0) -> "Rejoin":
        """The braking time that keeps its acceleration to ``brake_acc_mps2``, and a way back at no
        more than ``speed_max_mps`` and ``back_acc_mps2`` (a minimum-jerk segment's peaks are 1.875
        and 5.77 times the distance over ``T`` and ``T^2``); each at least ``min_T_s``."""
        Tb = max(min_T_s, 1.5 * math.hypot(xd0, zd0) / brake_acc_mps2)
        xs, zs = x0 + 0.5 * xd0 * Tb, z0 + 0.5 * zd0 * Tb
        dist = math.hypot(x1 - xs, z1 - zs)
        Tk = max(min_T_s, 1.875 * dist / speed_max_mps, math.sqrt(10.0 / math.sqrt(3.0) * dist / back_acc_mps2))
        return Rejoin(x0, z0, xd0, zd0, x1, z1, t0_s, Tb, Tk)

    @property
    def t_end_s(self) -> float:
        return self.t0_s + self.T_brake_s + self.T_back_s

    @property
    def stop(self) -> tuple[float, float]:
        """Where the braking curve comes to rest."""
        return self.x0_m + 0.5 * self.xd0_mps * self.T_brake_s, self.z0_m + 0.5 * self.zd0_mps * self.T_brake_s

    def sample(self, t_s: float) -> Reference:
        T = self.T_brake_s
        if t_s >= self.t0_s + T:
            xs, zs = self.stop
            return MinJerk(xs, zs, self.x1_m, self.z1_m, self.t0_s + T, self.T_back_s).sample(t_s)
        u = max((t_s - self.t0_s) / T, 0.0)
        fp = u - u ** 3 + 0.5 * u ** 4               # position: v0 T fp(u)
        fv = 1.0 - 3.0 * u * u + 2.0 * u ** 3        # velocity: v0 fv(u)
        fa = 6.0 * u * (u - 1.0) / T                 # acceleration: v0 fa(u)
        fj = (12.0 * u - 6.0) / (T * T) if u > 0.0 else 0.0
        vx, vz = self.xd0_mps, self.zd0_mps
        return Reference(self.x0_m + vx * T * fp, vx * fv, vx * fa, self.z0_m + vz * T * fp, vz * fv, vz * fa,
                         vx * fj, vz * fj)
