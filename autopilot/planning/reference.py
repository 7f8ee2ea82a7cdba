"""Trajectory sources: a reference sample ``(x_d, xd_d, xdd_d, z_d, zd_d, zdd_d)`` at a time.

Pure and time-indexed (``sample(t_s) -> Reference``), so the commander can switch between them:

- ``PaperCircle``: the paper's eq. 42, a 10 m circle of period ``T1`` with a 0.2 m wobble of
  period ``T2``, about a settable centre, started at ``t0_s``.
- ``Hold``: a point at rest.
- ``MinJerk``: a minimum-jerk segment between two points at rest (take-off, point to point).
- ``Descent``: a constant-speed descent that goes on below the ground until landing is detected.
- ``Rejoin``: from a point in motion back to a point at rest (a quintic per axis): the braking
  curve after the estimate jumped (a GPS reset) under a hold.
- ``Shifted``: a source moved by the estimate's jump, the move blended out (the way on after a
  jump in a take-off, a return or a mission).
- ``BrakingDescent``: a landing after the estimate jumped: horizontally the braking curve from
  the estimate's velocity to rest, vertically from the estimate's climb rate to the landing
  speed, then down at it.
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

    def __post_init__(self):
        # eq. 42's coefficients, each the product the expressions below spell out, in the same
        # order (so the same bits): the sample is then two products a term
        w1 = 2.0 * math.pi / self.T1_s
        w2 = 2.0 * math.pi / self.T2_s
        R, r = self.radius_m, self.wobble_m
        object.__setattr__(self, "_k", (
            w1, w2,
            -R * w1, r * w2, R * w1,                 # -R w1, r w2, R w1
            -R * w1 * w1, r * w2 * w2,               # -R w1^2, r w2^2
            R * w1 ** 3, r * w2 ** 3, -R * w1 ** 3,  # R w1^3, r w2^3, -R w1^3
        ))

    def sample(self, t_s: float) -> Reference:
        t = t_s - self.t0_s
        w1, w2, mRw1, rw2, Rw1, mRw1w1, rw2w2, Rw1_3, rw2_3, mRw1_3 = self._k
        R, r = self.radius_m, self.wobble_m
        c1, s1, c2, s2 = math.cos(w1 * t), math.sin(w1 * t), math.cos(w2 * t), math.sin(w2 * t)
        # eq. 42 (note: both axes carry 0.2 cos(2 pi t/T2)); the fields in Reference's order: x_d,
        # xd_d = -R w1 s1 - r w2 s2, xdd_d = -R w1^2 c1 - r w2^2 c2, z_d, zd_d = R w1 c1 - r w2 s2,
        # zdd_d = -R w1^2 s1 - r w2^2 c2, xddd_d = R w1^3 s1 + r w2^3 s2, zddd_d = -R w1^3 c1 + r w2^3 s2
        return Reference(
            self.center_x_m + R * c1 + r * c2,
            mRw1 * s1 - rw2 * s2,
            mRw1w1 * c1 - rw2w2 * c2,
            self.center_z_m + R * s1 + r * c2,
            Rw1 * c1 - rw2 * s2,
            mRw1w1 * s1 - rw2w2 * c2,
            Rw1_3 * s1 + rw2_3 * s2,
            mRw1_3 * c1 + rw2_3 * s2,
        )

    def sample_as_written(self, t_s: float) -> Reference:
        """eq. 42 as the paper writes it, term by term (``sample`` is the same arithmetic with the
        coefficients computed once: tests/unit/test_reference.py compares the two)."""
        t = t_s - self.t0_s
        w1 = 2.0 * math.pi / self.T1_s
        w2 = 2.0 * math.pi / self.T2_s
        R, r = self.radius_m, self.wobble_m
        c1, s1, c2, s2 = math.cos(w1 * t), math.sin(w1 * t), math.cos(w2 * t), math.sin(w2 * t)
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



def brake_time_s(speed_mps: float, acc_mps2: float, min_T_s: float = 1.0) -> float:
    """The braking curve's time from ``speed_mps`` to rest with its peak acceleration (``1.5 v0 / T``)
    at ``acc_mps2``, at least ``min_T_s``."""
    return max(min_T_s, 1.5 * speed_mps / acc_mps2)


def braking_shape(u: float, T: float) -> tuple[float, float, float, float]:
    """The braking curve from a speed ``v0`` to rest in ``T`` at ``u = t / T`` in [0, 1]: position
    ``v0 T fp``, velocity ``v0 fv``, acceleration ``v0 fa``, jerk ``v0 fj`` (``Rejoin``,
    ``BrakingDescent``)."""
    fp = u - u ** 3 + 0.5 * u ** 4
    fv = 1.0 - 3.0 * u * u + 2.0 * u ** 3
    fa = 6.0 * u * (u - 1.0) / T
    fj = (12.0 * u - 6.0) / (T * T) if u > 0.0 else 0.0
    return fp, fv, fa, fj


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
        Tb = brake_time_s(math.hypot(xd0, zd0), brake_acc_mps2, min_T_s)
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
        fp, fv, fa, fj = braking_shape(max((t_s - self.t0_s) / T, 0.0), T)
        vx, vz = self.xd0_mps, self.zd0_mps
        return Reference(self.x0_m + vx * T * fp, vx * fv, vx * fa, self.z0_m + vz * T * fp, vz * fv, vz * fa,
                         vx * fj, vz * fj)


@dataclass(frozen=True)
class BrakingDescent:
    """A landing from a point in motion (after the estimate jumped: ``Commander.rejoin``): along
    x the braking curve of ``Rejoin`` from ``xd0_mps`` to rest in ``T_brake_s``, so it lands where
    that stops, with no lateral dash; along z from ``zd0_mps`` to the landing speed ``-speed_mps``
    at a constant acceleration over ``ease_s``, then down at that speed without end (as
    ``Descent``, which is this from rest)."""
    x0_m: float
    z0_m: float
    xd0_mps: float
    zd0_mps: float
    t0_s: float
    speed_mps: float
    T_brake_s: float
    ease_s: float

    @staticmethod
    def for_limits(x0, z0, xd0, zd0, t0_s, speed_mps, acc_mps2, min_T_s=1.0) -> "BrakingDescent":
        """Each phase at least ``min_T_s`` and within ``acc_mps2`` (the braking's peak, the
        vertical change's constant acceleration)."""
        return BrakingDescent(x0, z0, xd0, zd0, t0_s, speed_mps, brake_time_s(abs(xd0), acc_mps2, min_T_s),
                              max(min_T_s, abs(-speed_mps - zd0) / acc_mps2))

    @property
    def x_m(self) -> float:
        """Where it lands (the braking's stop)."""
        return self.x0_m + 0.5 * self.xd0_mps * self.T_brake_s

    def sample(self, t_s: float) -> Reference:
        t = max(t_s - self.t0_s, 0.0)
        T, v0 = self.T_brake_s, self.xd0_mps
        if t >= T:
            x, xd, xdd, xddd = self.x_m, 0.0, 0.0, 0.0
        else:
            fp, fv, fa, fj = braking_shape(t / T, T)
            x, xd, xdd, xddd = self.x0_m + v0 * T * fp, v0 * fv, v0 * fa, v0 * fj
        v, e, w0 = self.speed_mps, self.ease_s, self.zd0_mps
        a = (-v - w0) / e
        if t < e:
            z, zd, zdd = self.z0_m + w0 * t + 0.5 * a * t * t, w0 + a * t, a
        else:
            z, zd, zdd = self.z0_m + w0 * e + 0.5 * a * e * e - v * (t - e), -v, 0.0
        return Reference(x, xd, xdd, z, zd, zdd, xddd, 0.0)


@dataclass(frozen=True)
class Shifted:
    """A trajectory source moved by the estimate's jump at ``t0_s`` (a GPS reset: the position by
    ``dx_m``, ``dz_m``, the velocity by ``dxd_mps``, ``dzd_mps``), the move blended out over
    ``T_s``: at the jump the reference moves with the estimate (PX4 adds the estimator's reset
    deltas to its position and velocity setpoints), so the tracking error does not step; after
    ``T_s`` it is ``source``'s again, whose goal in the world stays. The offset is per axis the
    quintic from the jump (``d``, ``v``, no acceleration) to rest at zero,
    ``d (1 - s(u)) + v T q(u)`` with ``s = 10u^3 - 15u^4 + 6u^5`` and ``q = u (1 - u)^3 (1 + 3u)``:
    it adds at most ``5.77 |d| / T^2 + 3.94 |v| / T`` of acceleration. ``t_end_s``, ``x1_m``,
    ``z1_m`` are the source's (its end not before the blend's; a ``Hold``'s goal its point)."""
    source: object
    dx_m: float
    dz_m: float
    t0_s: float
    T_s: float
    dxd_mps: float = 0.0
    dzd_mps: float = 0.0

    @staticmethod
    def for_limits(source, dx_m, dz_m, dxd_mps, dzd_mps, t0_s, pos_acc_mps2, vel_acc_mps2,
                   min_T_s=1.0) -> "Shifted":
        """The blend's time that keeps the acceleration it adds within ``pos_acc_mps2`` for the
        position's part and ``vel_acc_mps2`` for the velocity's."""
        T = max(min_T_s, math.sqrt(10.0 / math.sqrt(3.0) * math.hypot(dx_m, dz_m) / pos_acc_mps2),
                3.94 * math.hypot(dxd_mps, dzd_mps) / vel_acc_mps2)
        return Shifted(source, dx_m, dz_m, t0_s, T, dxd_mps, dzd_mps)

    @property
    def t_end_s(self) -> float:
        return max(getattr(self.source, "t_end_s", self.t0_s), self.t0_s + self.T_s)

    @property
    def x1_m(self) -> float:
        """The source's goal (a ``Hold``'s point)."""
        return getattr(self.source, "x1_m", None) if not isinstance(self.source, Hold) else self.source.x_m

    @property
    def z1_m(self) -> float:
        return getattr(self.source, "z1_m", None) if not isinstance(self.source, Hold) else self.source.z_m

    def sample(self, t_s: float) -> Reference:
        r = self.source.sample(t_s)
        u = min(max((t_s - self.t0_s) / self.T_s, 0.0), 1.0)
        if u >= 1.0:
            return r
        T = self.T_s
        k = 1.0 - u ** 3 * (10.0 - 15.0 * u + 6.0 * u * u)
        k1 = -30.0 * u * u * (1.0 - u) ** 2 / T
        k2 = -60.0 * u * (1.0 - u) * (1.0 - 2.0 * u) / T ** 2
        k3 = -60.0 * (1.0 - 6.0 * u + 6.0 * u * u) / T ** 3 if u > 0.0 else 0.0
        q = u * (1.0 - u) ** 3 * (1.0 + 3.0 * u) * T        # = (u - 6u^3 + 8u^4 - 3u^5) T
        q1 = 1.0 - 18.0 * u * u + 32.0 * u ** 3 - 15.0 * u ** 4
        q2 = (-36.0 * u + 96.0 * u * u - 60.0 * u ** 3) / T
        q3 = (-36.0 + 192.0 * u - 180.0 * u * u) / (T * T) if u > 0.0 else 0.0
        dx, dz, vx, vz = self.dx_m, self.dz_m, self.dxd_mps, self.dzd_mps
        return Reference(r.x_d_m + dx * k + vx * q, r.xd_d_mps + dx * k1 + vx * q1, r.xdd_d_mps2 + dx * k2 + vx * q2,
                         r.z_d_m + dz * k + vz * q, r.zd_d_mps + dz * k1 + vz * q1, r.zdd_d_mps2 + dz * k2 + vz * q2,
                         r.xddd_d_mps3 + dx * k3 + vx * q3, r.zddd_d_mps3 + dz * k3 + vz * q3)
