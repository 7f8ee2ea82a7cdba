"""The planner's world in the x-z flight plane: obstacles, an inclusion boundary, the ground and
the vehicle's limits, with a collision check of a whole connection that cannot skip an obstacle.
Pure (no I/O).

Clearance: every obstacle and the boundary keep ``margin_m + arm_l_m/2`` from the centre of mass
(``PLN_MARGIN_M`` plus half the rotor spacing ``l``); the ground keeps ``margin_m``
(``z >= ground_z_m + margin_m``).

Why no obstacle is skipped between check points: a connection is sampled at ``n`` times evenly
spaced by ``dt = tau/(n-1)`` with ``v_max dt <= eps`` (``v_max`` the connection's bound on its
speed, ``speed_bound()``). Any point of the path at time ``t`` lies within ``v_max |t - t_i|
<= v_max dt/2 <= eps/2`` of the nearer sample ``t_i``. Each sample is checked against the
obstacles grown by a further ``eps/2``; so if every sample is clear, every point of the path is
clear of the obstacles grown by the clearance alone. A thin wall of any thickness is caught.

Limits (``Limits``): ``|xd| <= v_max``, ``|zd| <= vz_max``, pitch ``|atan2(xdd, zdd + g)| <=
pitch_max`` (the sign of docs/conventions.md gives ``th = -atan2(xdd, zdd + g)``), thrust ``F =
(m+m_p) |(xdd, zdd + g)|`` in ``[F_min, F_max]`` with ``F_max = 2 c_t T_max (1 - thr_margin)``
and ``F_min = 2 c_t T_max thr_margin`` (the margin kept at both ends for the controller). For the
double integrator they are checked exactly: per axis the velocity is quadratic in time (its
extremes are at the ends or the vertex) and the acceleration moves on a straight segment; the
pitch cone and the ``F_max`` disc are convex, so a segment with both ends inside stays inside, and
``F_min`` is the distance from ``(0, -g)`` to the segment. For other models they are checked on the
collision samples.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .kinodynamic import Connection, PolyConnection, di_velocity_extremes


@dataclass(frozen=True)
class Limits:
    v_max_mps: float = 5.0
    vz_max_mps: float = 3.0
    pitch_max_rad: float = 0.6
    f_min_n: float = 16.0
    f_max_n: float = 128.0
    mass_kg: float = 5.0       # m + m_p
    g: float = 9.81

    @staticmethod
    def from_vehicle(m_kg, m_p_kg, c_t, T_max_N, thr_margin, v_max_mps, vz_max_mps,
                     pitch_max_rad, g=9.81) -> "Limits":
        if not 0.0 <= thr_margin < 0.5:
            raise ValueError(f"thrust margin {thr_margin!r} must be in [0, 0.5)")
        full = 2.0 * c_t * T_max_N
        return Limits(v_max_mps, vz_max_mps, pitch_max_rad, full * thr_margin,
                      full * (1.0 - thr_margin), m_kg + m_p_kg, g)

    @staticmethod
    def from_params(p) -> "Limits":
        """From a mapping of autopilot parameters (``PLN_*`` and the nominal ``VEH_*``)."""
        return Limits.from_vehicle(p["VEH_MASS"], p["VEH_PAY_MASS"], p["VEH_CT"], p["VEH_TMAX"],
                                   p["PLN_THR_MARGIN"], p["PLN_V_MAX_MPS"], p["PLN_VZ_MAX_MPS"],
                                   p["PLN_PITCHMAX_RAD"], p["VEH_GRAVITY"])

    def accel_ok(self, xdd, zdd, tol=1e-9):
        """Pitch and thrust limits of accelerations (arrays)."""
        w = np.asarray(zdd) + self.g
        ax = np.asarray(xdd)
        f = self.mass_kg * np.hypot(ax, w)
        pitch = np.abs(np.arctan2(ax, w))
        return (pitch <= self.pitch_max_rad + tol) & (f <= self.f_max_n * (1 + tol)) & \
            (f >= self.f_min_n * (1 - tol))

    def velocity_ok(self, xd, zd, tol=1e-9):
        return (np.abs(xd) <= self.v_max_mps + tol) & (np.abs(zd) <= self.vz_max_mps + tol)


def _as_circle(c, what):
    try:
        x, z, r = (float(v) for v in c)
    except (TypeError, ValueError):
        raise ValueError(f"{what}: {c!r} is not a circle (x, z, r)") from None
    if not r > 0.0 or not all(map(math.isfinite, (x, z, r))):
        raise ValueError(f"{what}: circle {c!r} needs a finite centre and a radius > 0")
    return (x, z, r)


def _as_polygon(p, what):
    try:
        v = np.asarray(p, float)
    except (TypeError, ValueError):
        raise ValueError(f"{what}: {p!r} is not a list of (x, z) vertices") from None
    if v.ndim != 2 or v.shape[1] != 2 or len(v) < 3 or not np.all(np.isfinite(v)):
        raise ValueError(f"{what}: a polygon needs at least 3 finite (x, z) vertices, got {p!r}")
    return v


def _edges(v: np.ndarray):
    a = v
    b = np.roll(v, -1, axis=0)
    ex, ez = b[:, 0] - a[:, 0], b[:, 1] - a[:, 1]
    L2 = ex * ex + ez * ez
    return a[:, 0], a[:, 1], b[:, 1], ex, ez, np.where(L2 > 0, L2, 1.0), np.where(ez != 0, ez, 1.0)


def polygon_signed_distance(v: np.ndarray, px, pz, edges=None):
    """Signed distance of points to a polygon's boundary: negative inside (even-odd rule)."""
    ax, az, bz, ex, ez, L2, ezs = _edges(v) if edges is None else edges
    px = np.asarray(px, float)[..., None]
    pz = np.asarray(pz, float)[..., None]
    wx, wz = px - ax, pz - az
    s = np.clip((wx * ex + wz * ez) / L2, 0.0, 1.0)
    d = np.hypot(wx - s * ex, wz - s * ez).min(axis=-1)
    crosses = ((az > pz) != (bz > pz)) & (px < ax + (pz - az) * ex / ezs)
    inside = (np.count_nonzero(crosses, axis=-1) % 2) == 1
    return np.where(inside, -d, d)


COARSE = 8               # di_collision_free looks at every COARSE-th sample first
GRID_TILE = 16           # nodes per side of a tile of the clearance grid, measured when first met
GRID_TILES_PER_CALL = 8  # at most this many tiles measured per call (the rest: exact, for now)
GRID_MAX_NODES = 2_000_000   # the cell grows beyond its default when a world is larger than this


class ClearanceGrid:
    """``World.clearance`` measured at the nodes of a regular grid (cell ``h``), to decide most
    points without measuring them. The grid is measured lazily, a tile of ``GRID_TILE`` x
    ``GRID_TILE`` nodes when a point first falls in it (at most ``GRID_TILES_PER_CALL`` tiles
    per call, so no call is long).

    Why it cannot skip an obstacle: the clearance is 1-Lipschitz (the distance to a circle less
    its radius, the signed distance to a polygon, the distance inside a boundary, the height above
    the ground are each 1-Lipschitz, and so is their minimum). A point ``p`` is at most ``d =
    h sqrt(2)/2`` from its nearest node ``n``, so ``c(n) - d <= c(p) <= c(n) + d``: when ``c(n) -
    d >= extra`` the point is clear, when ``c(n) + d < extra`` it is not, and only the points in
    between (and outside the grid or in a tile not measured yet) are measured exactly. So every
    answer is the exact one."""

    def __init__(self, world: "World", xl, xh, zl, zh, h):
        if not (xh > xl and zh > zl and h > 0):
            raise ValueError(f"clearance grid: empty box x {xl!r}..{xh!r}, z {zl!r}..{zh!r} or cell {h!r}")
        h = max(float(h), math.sqrt((xh - xl) * (zh - zl) / GRID_MAX_NODES))   # a large world: coarser
        T = GRID_TILE
        self.world = world
        self.tx = int(math.ceil((xh - xl) / h / T)) + 1
        self.tz = int(math.ceil((zh - zl) / h / T)) + 1
        self.nx, self.nz = self.tx * T, self.tz * T
        self.x0, self.z0, self.h = float(xl), float(zl), float(h)
        self.c = np.full((self.nx, self.nz), np.nan)
        self.c_flat = self.c.reshape(-1)
        self.built = np.zeros(self.tx * self.tz, bool)
        # the nearest node is within h/2 per axis; a little more for the rounding of the indices
        self.d = self.h * math.sqrt(0.5) * (1.0 + 1e-9) + 1e-12
        self.x1 = self.x0 + self.h * (self.nx - 1)
        self.z1 = self.z0 + self.h * (self.nz - 1)
        self._off = np.stack(np.meshgrid(np.arange(T), np.arange(T), indexing="ij"), -1).reshape(-1, 2)

    def covers(self, xl, xh, zl, zh) -> bool:
        return self.x0 <= xl and xh <= self.x1 and self.z0 <= zl and zh <= self.z1

    def _build(self, tiles):
        T = GRID_TILE
        ti, tj = np.divmod(tiles, self.tz)
        i = (ti[:, None] * T + self._off[None, :, 0]).reshape(-1)
        j = (tj[:, None] * T + self._off[None, :, 1]).reshape(-1)
        self.c[i, j] = self.world.clearance(self.x0 + self.h * i, self.z0 + self.h * j)
        self.built[tiles] = True

    def _nodes(self, px, pz, build: bool):
        """Each point's nearest node ``(i, j)`` and whether it is inside the grid; ``build``:
        measure up to ``GRID_TILES_PER_CALL`` of the tiles the points meet first."""
        with np.errstate(invalid="ignore"):
            fi = np.rint((px - self.x0) * (1.0 / self.h))
            fj = np.rint((pz - self.z0) * (1.0 / self.h))
        inside = (fi >= 0) & (fi < self.nx) & (fj >= 0) & (fj < self.nz)
        i = np.where(inside, fi, 0).astype(np.intp)
        j = np.where(inside, fj, 0).astype(np.intp)
        if build:
            tile = (i // GRID_TILE) * self.tz + j // GRID_TILE
            new = inside & ~self.built[tile]
            if new.any():
                self._build(np.unique(tile[new])[:GRID_TILES_PER_CALL])
        return i, j, inside

    def lower(self, px, pz, build: bool = True):
        """``c(n) - d`` at each point's nearest node, a lower bound of its clearance (NaN where
        not known: outside the grid, or in a tile not measured)."""
        i, j, inside = self._nodes(px, pz, build)
        return np.where(inside, self.c_flat[i * self.nz + j] - self.d, np.nan)

    def decide(self, px, pz, extra_m: float, build: bool = True):
        """``(free, unsure)``: boolean arrays, ``free`` where the grid proves ``clearance >=
        extra_m``; ``unsure`` where it cannot decide (measure those); neither: in collision.
        ``build``: measure up to ``GRID_TILES_PER_CALL`` of the tiles the points meet first."""
        i, j, inside = self._nodes(px, pz, build)
        c = self.c_flat[i * self.nz + j]         # NaN in a tile not measured: unsure
        free = inside & (c - self.d >= extra_m)
        unsure = ~inside | (~(c + self.d < extra_m) & ~free)
        return free, unsure


class World:
    """Exclusion circles ``(x, z, r)`` and polygons (vertex lists) in the x-z plane, an optional
    inclusion boundary (a circle tuple or a vertex list), the ground, the clearance and the
    limits. ``eps_m`` is the resolution of the collision check (see the module docstring)."""

    def __init__(self, circles=(), polygons=(), boundary=None, ground_z_m: float | None = 0.0,
                 margin_m: float = 0.5, arm_l_m: float = 0.5, limits: Limits | None = None,
                 eps_m: float = 0.05):
        self.circles = np.array([_as_circle(c, "obstacle") for c in circles], float).reshape(-1, 3)
        self.polygons = [_as_polygon(p, "obstacle") for p in polygons]
        self._poly_edges = [_edges(v) for v in self.polygons]
        self._poly_boxes = [(v[:, 0].min(), v[:, 0].max(), v[:, 1].min(), v[:, 1].max()) for v in self.polygons]
        self.boundary_circle = None
        self.boundary_polygon = None
        if boundary is not None:
            if len(boundary) == 3 and np.ndim(boundary[0]) == 0:
                self.boundary_circle = _as_circle(boundary, "boundary")
            else:
                self.boundary_polygon = _as_polygon(boundary, "boundary")
        self._bnd_edges = None if self.boundary_polygon is None else _edges(self.boundary_polygon)
        if not (margin_m >= 0.0 and arm_l_m >= 0.0 and eps_m > 0.0):
            raise ValueError(f"world: margin {margin_m!r} m and arm {arm_l_m!r} m must be >= 0, "
                             f"eps {eps_m!r} m > 0")
        self.ground_z_m = ground_z_m
        self.margin_m = float(margin_m)
        self.arm_l_m = float(arm_l_m)
        self.clearance_m = self.margin_m + 0.5 * self.arm_l_m
        self.limits = limits or Limits()
        self.eps_m = float(eps_m)
        self._grid = None

    # -- points --------------------------------------------------------------------------
    def clearance(self, px, pz, cap_m: float = math.inf):
        """Least distance of points to anything they must avoid, less the clearance required of
        it (>= 0 means clear): obstacles and boundary beyond ``clearance_m``, the ground beyond
        ``margin_m``. Values above ``cap_m`` may be returned as ``cap_m`` (a polygon farther than
        that from a point by its bounding box is not measured)."""
        px = np.asarray(px, float)
        pz = np.asarray(pz, float)
        px, pz = np.broadcast_arrays(px, pz)
        out = np.full(px.shape, np.inf)
        if len(self.circles):
            c = self.circles
            d = np.hypot(px[..., None] - c[:, 0], pz[..., None] - c[:, 1]) - c[:, 2]
            out = np.minimum(out, d.min(axis=-1) - self.clearance_m)
        reach = self.clearance_m + cap_m
        for v, e, (x0, x1, z0, z1) in zip(self.polygons, self._poly_edges, self._poly_boxes):
            near = (px > x0 - reach) & (px < x1 + reach) & (pz > z0 - reach) & (pz < z1 + reach)
            if near.all():
                out = np.minimum(out, polygon_signed_distance(v, px, pz, e) - self.clearance_m)
            elif near.any():
                out[near] = np.minimum(out[near], polygon_signed_distance(v, px[near], pz[near], e) - self.clearance_m)
        if self.boundary_circle is not None:
            x, z, r = self.boundary_circle
            out = np.minimum(out, r - np.hypot(px - x, pz - z) - self.clearance_m)
        if self.boundary_polygon is not None:
            out = np.minimum(out, -polygon_signed_distance(self.boundary_polygon, px, pz, self._bnd_edges) - self.clearance_m)
        if self.ground_z_m is not None:
            out = np.minimum(out, pz - self.ground_z_m - self.margin_m)
        return np.minimum(out, cap_m) if math.isfinite(cap_m) else out

    def point_free(self, px, pz, extra_m: float = 0.0, build: bool = True):
        """``clearance(px, pz) >= extra_m`` (arrays). With a clearance grid (``use_grid``) the
        points the grid decides are not measured again; the answer is the same. ``build``: let
        the grid measure the tiles the points meet."""
        if self._grid is None:
            return self.clearance(px, pz, cap_m=extra_m + 1.0) >= extra_m
        px, pz = np.broadcast_arrays(np.asarray(px, float), np.asarray(pz, float))
        shape = px.shape
        px, pz = px.reshape(-1), pz.reshape(-1)
        free, unsure = self._grid.decide(px, pz, extra_m, build)
        if unsure.any():
            free[unsure] = self.clearance(px[unsure], pz[unsure], cap_m=extra_m + 1.0) >= extra_m
        return free.reshape(shape)

    def all_free(self, px, pz, extra_m: float = 0.0) -> bool:
        """``all(point_free(px, pz, extra_m))``, stopping at the first point the grid finds in
        collision."""
        if self._grid is None:
            return bool(np.all(self.point_free(px, pz, extra_m)))
        px, pz = np.asarray(px, float), np.asarray(pz, float)
        free, unsure = self._grid.decide(px, pz, extra_m)
        if not np.all(free | unsure):
            return False
        if not unsure.any():
            return True
        return bool(np.all(self.clearance(px[unsure], pz[unsure], cap_m=extra_m + 1.0) >= extra_m))

    def use_grid(self, bounds, cell_m: float | None = None, pad_m: float = 2.0) -> "ClearanceGrid":
        """Measure the clearance on a grid (cell ``cell_m``, default ``2 eps_m``) over ``bounds``
        grown by ``pad_m``, lazily (kept: a later call whose bounds the grid covers reuses it). It
        only makes ``point_free`` and ``collision_free`` faster: their answers do not change
        (``ClearanceGrid``)."""
        (xl, xh), (zl, zh) = bounds
        xl, xh, zl, zh = xl - pad_m, xh + pad_m, zl - pad_m, zh + pad_m
        g = self._grid
        if g is not None and g.covers(xl, xh, zl, zh):
            return g
        self._grid = ClearanceGrid(self, xl, xh, zl, zh, 2.0 * self.eps_m if cell_m is None else cell_m)
        return self._grid

    def bounds(self):
        """The boundary's bounding box ``((x_lo, x_hi), (z_lo, z_hi))``, or None."""
        if self.boundary_circle is not None:
            x, z, r = self.boundary_circle
            return (x - r, x + r), (z - r, z + r)
        if self.boundary_polygon is not None:
            v = self.boundary_polygon
            return (v[:, 0].min(), v[:, 0].max()), (v[:, 1].min(), v[:, 1].max())
        return None

    # -- connections ---------------------------------------------------------------------
    def check_times(self, conn: Connection) -> np.ndarray:
        """Times evenly spaced by at most ``eps_m / speed_bound``, both ends included."""
        tau = conn.tau_s
        if tau <= 0.0:
            return np.zeros(1)
        vmax = conn.speed_bound()
        n = max(2, int(math.ceil(tau * vmax / self.eps_m)) + 1)
        return np.linspace(0.0, tau, n)

    def limits_ok(self, conn: Connection) -> bool:
        lim = self.limits
        if isinstance(conn, PolyConnection) and conn.k == 2:
            lo, hi = conn.velocity_extremes()
            if not (max(-lo[0], hi[0]) <= lim.v_max_mps + 1e-9 and max(-lo[1], hi[1]) <= lim.vz_max_mps + 1e-9):
                return False
            a0 = conn.alpha
            a1 = conn.alpha + conn.beta * conn.tau_s
            if not np.all(lim.accel_ok(np.array([a0[0], a1[0]]), np.array([a0[1], a1[1]]))):
                return False
            # F_min: least distance from (0, -g) to the segment a0-a1
            p = np.array([a0[0], a0[1] + lim.g])
            e = np.array([a1[0] - a0[0], a1[1] - a0[1]])
            L2 = float(e @ e)
            s = 0.0 if L2 == 0.0 else min(max(-float(p @ e) / L2, 0.0), 1.0)
            return lim.mass_kg * float(np.hypot(*(p + s * e))) >= lim.f_min_n * (1 - 1e-9)
        t = self.check_times(conn)
        return self._sampled_limits_ok(conn, t)

    def _sampled_limits_ok(self, conn, t) -> bool:
        _, _, xd, zd, xdd, zdd = conn.outputs(t)
        lim = self.limits
        if conn.model.kind == "hover":
            th = conn.state(t)[..., 2]
            F = lim.mass_kg * lim.g + conn.input(t)[..., 0]
            return bool(np.all(lim.velocity_ok(xd, zd)) and np.all(np.abs(th) <= lim.pitch_max_rad)
                        and np.all((F >= lim.f_min_n) & (F <= lim.f_max_n)))
        return bool(np.all(lim.velocity_ok(xd, zd)) and np.all(lim.accel_ok(xdd, zdd)))

    def collision_free(self, conn: Connection) -> bool:
        """No point of the connection comes within the clearance of an obstacle, the boundary or
        the ground (the sampling argument of the module docstring)."""
        t = self.check_times(conn)
        s = conn.state(t)
        ix, iz = conn.model.pos_idx
        px, pz = s[..., ix], s[..., iz]
        extra = 0.5 * self.eps_m
        if self._grid is not None:
            return self.all_free(px, pz, extra)
        if len(t) > 32:     # every 8th sample first: most colliding connections fail there, cheaply
            if not np.all(self.point_free(px[::8], pz[::8], extra)):
                return False
            rest = np.ones(len(t), bool)
            rest[::8] = False
            px, pz = px[rest], pz[rest]
        return bool(np.all(self.point_free(px, pz, extra)))

    # -- many double-integrator connections at once ----------------------------------------
    def di_limits_ok(self, x0, alpha, beta, tau) -> np.ndarray:
        """``limits_ok`` of planar double-integrator connections given by their start states
        ``x0`` (N, 4), inputs ``alpha + beta t`` (N, 2) and durations ``tau`` (N), vectorised:
        the speed at the ends and at the vertex (``v0 - alpha^2/(2 beta)`` at ``t = -alpha/beta``),
        the pitch and thrust at the two ends of the acceleration segment (as squares and a
        tangent: no angle is taken), and ``F_min`` as the distance from ``(0, -g)`` to the
        segment."""
        lim = self.limits
        t = np.asarray(tau, float)[:, None]
        v0 = x0[:, 2:]
        with np.errstate(divide="ignore", invalid="ignore"):
            v1 = v0 + t * (alpha + 0.5 * beta * t)
            ts = -alpha / beta
            vt = np.where((ts > 0.0) & (ts < t), np.abs(v0 + 0.5 * alpha * ts), 0.0)
        vm = np.maximum(np.maximum(np.abs(v0), np.abs(v1)), vt)
        ok = (vm[:, 0] <= lim.v_max_mps + 1e-9) & (vm[:, 1] <= lim.vz_max_mps + 1e-9)
        a1 = alpha + beta * t
        ax = np.concatenate([alpha[:, 0], a1[:, 0]])
        w = np.concatenate([alpha[:, 1], a1[:, 1]]) + lim.g
        f2 = ax * ax + w * w
        fmax = lim.f_max_n * (1 + 1e-9) / lim.mass_kg
        fmin2 = (lim.f_min_n * (1 - 1e-9) / lim.mass_kg) ** 2
        pitch_ok = np.abs(ax) <= math.tan(min(lim.pitch_max_rad + 1e-9, 0.5 * math.pi - 1e-9)) * w
        end = pitch_ok & (f2 <= fmax * fmax) & (f2 >= fmin2)
        N = len(t)
        ok &= end[:N] & end[N:]
        # F_min inside the segment: least distance from (0, -g) to it
        ex, ez = a1[:, 0] - alpha[:, 0], a1[:, 1] - alpha[:, 1]
        px, pz = ax[:N], w[:N]
        L2 = ex * ex + ez * ez
        with np.errstate(divide="ignore", invalid="ignore"):
            sg = np.where(L2 > 0.0, np.clip(-(px * ex + pz * ez) / L2, 0.0, 1.0), 0.0)
        qx, qz = px + sg * ex, pz + sg * ez
        ok &= qx * qx + qz * qz >= fmin2
        return ok

    def di_collision_free(self, x0, alpha, beta, tau) -> np.ndarray:
        """``collision_free`` of planar double-integrator connections (as ``di_limits_ok``), in
        one pass, with the same answers: each is sampled as ``check_times`` would (times ``i dt``,
        ``v_max dt <= eps_m`` with its exact speed bound ``v_max``) and every sample is checked
        with the ``eps_m/2`` inflation.

        Coarse to fine: every ``COARSE``-th sample is looked at first. The path within ``COARSE/2``
        steps of it stays within ``rho = v_max dt COARSE/2`` of it, so where its clearance (a lower
        bound of it: the grid's) is at least ``eps_m/2 + rho``, those samples are clear too and
        are not looked at; the others are checked one by one."""
        tau = np.asarray(tau, float)
        N = len(tau)
        if N == 0:
            return np.zeros(0, bool)
        extra = 0.5 * self.eps_m
        K = COARSE
        lo, hi = di_velocity_extremes(x0[:, 2:], alpha, beta, tau)
        vmax = np.sqrt(np.sum(np.maximum(np.abs(lo), np.abs(hi)) ** 2, axis=1))
        n = np.where(tau > 0.0, np.maximum(2, np.ceil(tau * vmax / self.eps_m) + 1), 1).astype(np.intp)
        dt = np.where(n > 1, tau / np.maximum(n - 1, 1), 0.0)
        rho = vmax * dt * (K // 2) * (1.0 + 1e-9) + 1e-12
        # per connection: p0, v0, alpha/2, beta/6 (positions are cubic), dt, tau, n - 1
        coef = np.concatenate([x0[:, :4], 0.5 * alpha, beta / 6.0, dt[:, None], tau[:, None],
                               (n - 1)[:, None]], axis=1)

        def points(owner, i):
            k = coef[owner]
            t = np.where(i == k[:, 10], k[:, 9], i * k[:, 8])[:, None]
            return k[:, 0:2] + t * (k[:, 2:4] + t * (k[:, 4:6] + t * k[:, 6:8]))

        m = (n + K - 2) // K + 1              # coarse samples: 0, K, 2K, ... and the last
        start = np.concatenate([[0], np.cumsum(m)[:-1]])
        owner = np.repeat(np.arange(N), m)
        ic = np.minimum((np.arange(len(owner)) - start[owner]) * K, n[owner] - 1)
        p = points(owner, ic)
        lb = self.clearance_lower_bound(p[:, 0], p[:, 1])
        open_ = ~(lb >= extra + rho[owner])   # not certified (NaN: not known)
        bad = np.zeros(N, bool)
        if open_.any():
            ow, io = owner[open_], ic[open_]
            off = np.arange(-(K // 2), K // 2 + 1)
            i = np.clip(io[:, None] + off[None, :], 0, (n[ow] - 1)[:, None]).reshape(-1)
            ow = np.repeat(ow, len(off))
            q = points(ow, i)
            if self._grid is None:
                free = self.point_free(q[:, 0], q[:, 1], extra)
                return np.bincount(ow, weights=~free, minlength=N) == 0
            # what the grid decides first; the rest is measured only for the connections that
            # the grid finds nowhere in collision
            free, unsure = self._grid.decide(q[:, 0], q[:, 1], extra)
            bad = np.bincount(ow, weights=~(free | unsure), minlength=N) > 0
            need = unsure & ~bad[ow]
            if need.any():
                ok = self.clearance(q[need, 0], q[need, 1], cap_m=extra + 1.0) >= extra
                bad |= np.bincount(ow[need], weights=~ok, minlength=N) > 0
        return ~bad

    def clearance_lower_bound(self, px, pz):
        """A lower bound of the clearance at points: the grid's where it has measured, else the
        exact value (``clearance``)."""
        px, pz = np.asarray(px, float), np.asarray(pz, float)
        if self._grid is None:
            return self.clearance(px, pz)
        lb = self._grid.lower(px, pz)
        unk = np.isnan(lb)
        if unk.any():
            lb[unk] = self.clearance(px[unk], pz[unk])
        return lb

    def connection_ok(self, conn: Connection) -> bool:
        return self.limits_ok(conn) and self.collision_free(conn)
