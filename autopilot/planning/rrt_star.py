"""Kinodynamic RRT* (Webb and van den Berg, ICRA 2013), anytime and pure: counted in iterations,
never in wall time; random numbers from a ``numpy`` Generator seeded by the caller, so the same
inputs and seed give the identical plan.

One iteration draws a sample (uniform over the position bounds and the velocity limits; rejected
while it is not clear of the world, or while its lower bound of cost through it, ``lb(start, s)
+ lb(s, goal)``, cannot beat the best plan), finds its cost-bounded neighbourhood, connects it to
the neighbour of least cost-to-come plus connection cost whose connection is feasible
(choose-parent), rewires the neighbours it reaches more cheaply, and tries the goal from it. The
goal itself is tried on the first iteration and every ``goal_every``-th one (from every node whose
bound can beat the best).

Neighbourhoods: the states within connection cost ``J(n) = radius_scale J0 (log n / n)^(1/(D+1))``
(``J0`` the cost of crossing the bounds' diagonal from rest to rest, ``D`` the state dimension),
never more than the best plan's cost. For the double integrator the set is bounded by the
reachable-set box of ``kinodynamic.di_reach_box`` and queried with a k-d tree (``scipy.spatial``,
Chebyshev metric on scaled coordinates, rebuilt when the nodes added since the last build exceed a
quarter of the tree; the newer ones are scanned directly), then filtered by the exact costs
computed in one vectorised call. When none is in reach, the ``k_nearest`` nearest nodes are tried.
Other models use the ``k_rrt log n`` nearest nodes.

Time-scaled steering (double integrator): a connection whose optimal duration breaks a limit is
replaced by the cheapest of the durations ``tau* f`` (``f`` on ``kinodynamic.TAU_LADDER``) that
holds the limits, if any; candidates are ordered by these costs (docs/planner.md).

Branch and bound: when the best cost falls, the nodes whose cost-to-come plus a lower bound of
cost-to-go exceed it are dropped from every later neighbourhood. The bound is consistent (the
unconstrained optimal cost, and the least time at the speed limits), so a dropped node's
descendants are dropped too.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from .kinodynamic import (DOUBLE_INTEGRATOR, TAU_LADDER, Connection, LinearModel, PolyConnection,
                          di_cost_at, di_cost_batch, di_cost_lower, di_poly, di_reach_box, steer)
from .world import World


SAMPLE_GROUP = 32      # candidate samples screened together; a group gives at most one sample
SAMPLE_TRIES = 8       # groups an iteration may use before it gives up
SAMPLE_BLOCK = 64      # groups drawn into the buffer at once
KDTREE_MIN_NODES = 3000  # below this a box query scans the node array (cheaper than the tree)


class PlanningError(ValueError):
    pass


@dataclass(frozen=True, eq=False)
class Plan:
    """A chain of connections from the start to the goal."""
    connections: tuple[Connection, ...]

    def __post_init__(self):
        taus = np.array([c.tau_s for c in self.connections], float)
        object.__setattr__(self, "t_starts", np.concatenate([[0.0], np.cumsum(taus)]))

    @property
    def duration_s(self) -> float:
        return float(self.t_starts[-1])

    @property
    def cost(self) -> float:
        return float(sum(c.cost for c in self.connections))

    @property
    def waypoints(self) -> np.ndarray:
        """The states at the knots: the start, every tree node on the way, the goal."""
        return np.stack([self.connections[0].x0] + [c.x1 for c in self.connections])

    def _locate(self, t):
        t = np.clip(np.asarray(t, float), 0.0, self.duration_s)
        i = np.clip(np.searchsorted(self.t_starts, t, side="right") - 1, 0, len(self.connections) - 1)
        return t, i

    def states(self, t):
        """Model states at times ``t`` (clipped to ``[0, duration_s]``)."""
        t, i = self._locate(t)
        n = self.connections[0].model.n
        out = np.zeros(t.shape + (n,))
        for k in np.unique(i):
            m = i == k
            out[m] = self.connections[k].state(t[m] - self.t_starts[k])
        return out

    def sample(self, t):
        """``(x, z, xd, zd, xdd, zdd)`` at times ``t`` (scalar or array, clipped to the plan)."""
        t, i = self._locate(t)
        scalar = t.ndim == 0
        t = np.atleast_1d(t)
        i = np.atleast_1d(i)
        out = np.zeros((6,) + t.shape)
        for k in np.unique(i):
            m = i == k
            out[:, m] = np.stack(self.connections[k].outputs(t[m] - self.t_starts[k]))
        return tuple(o[0] for o in out) if scalar else tuple(out)

    @staticmethod
    def concat(plans) -> "Plan":
        return Plan(tuple(c for p in plans for c in p.connections))


def lower_bound_cost(model: LinearModel, world: World, x0, x1):
    """A lower bound of the cost of any feasible plan from ``x0`` to ``x1`` (arrays broadcast):
    at least its duration, which is at least the time to cover the distance at the speed limits;
    for the double integrator also the unconstrained optimum."""
    x0, x1 = np.broadcast_arrays(np.atleast_2d(x0), np.atleast_2d(x1))
    ix, iz = model.pos_idx
    lim = world.limits
    t = np.maximum(np.abs(x1[:, ix] - x0[:, ix]) / lim.v_max_mps, np.abs(x1[:, iz] - x0[:, iz]) / lim.vz_max_mps)
    if model.kind == DOUBLE_INTEGRATOR:
        t = np.maximum(t, di_cost_batch(x0, x1, model.consts["r"])[1])
    return t


class Planner:
    """Anytime kinodynamic RRT* from ``start`` to ``goal`` (model states), sampling positions in
    ``bounds = ((x_lo, x_hi), (z_lo, z_hi))``. Call ``step(iterations)`` as often as wanted."""

    def __init__(self, model: LinearModel, world: World, start, goal, seed: int, bounds=None, *,
                 goal_every: int = 20, radius_scale: float = 1.0, k_nearest: int = 6,
                 k_rrt: float = 4.0, max_parent_checks: int = 12, max_nodes: int = 200_000,
                 kdtree: bool = True, rebuild_min: int = 64, kdtree_min_nodes: int = KDTREE_MIN_NODES,
                 tau_ladder=TAU_LADDER):
        self.model, self.world = model, world
        n = model.n
        self.start = np.asarray(start, float).reshape(-1)
        self.goal = np.asarray(goal, float).reshape(-1)
        for name, s in (("start", self.start), ("goal", self.goal)):
            if s.shape != (n,) or not np.all(np.isfinite(s)):
                raise PlanningError(f"{name} {s.tolist()} is not a finite state of {n} values")
            if not world.point_free(s[0], s[1], 0.5 * world.eps_m):
                raise PlanningError(f"{name} at x = {s[0]:g} m, z = {s[1]:g} m is not clear of the world "
                                    f"(clearance {world.clearance(s[0], s[1]):.3g} m)")
        if bounds is None:
            bounds = world.bounds()
            if bounds is None:
                raise PlanningError("no sampling bounds: give bounds or an inclusion boundary")
        (xl, xh), (zl, zh) = bounds
        if not (xl < xh and zl < zh):
            raise PlanningError(f"sampling bounds {bounds!r} are empty")
        self.bounds = ((float(xl), float(xh)), (float(zl), float(zh)))
        self.rng = np.random.default_rng(seed)
        world.use_grid(self.bounds)
        self.goal_every = max(1, int(goal_every))
        self.radius_scale = float(radius_scale)
        self.k_nearest = int(k_nearest)
        self.k_rrt = float(k_rrt)
        self.max_parent_checks = int(max_parent_checks)
        self.max_nodes = int(max_nodes)
        self.use_kdtree = bool(kdtree)
        self.rebuild_min = int(rebuild_min)
        self.kdtree_min_nodes = int(kdtree_min_nodes)
        self.is_di = model.kind == DOUBLE_INTEGRATOR and model.consts.get("axes") == 2
        self.tau_ladder = np.sort(np.asarray([] if tau_ladder is None else tau_ladder, float))
        if np.any(self.tau_ladder <= 1.0):
            raise PlanningError(f"tau_ladder {self.tau_ladder.tolist()} must be factors > 1")

        cap = 1024
        self.X = np.zeros((cap, n))
        self.g = np.zeros(cap)
        self.h = np.zeros(cap)
        self.cg = np.zeros(cap)        # double integrator: the optimal cost and duration to the goal
        self.tg = np.zeros(cap)
        self.active = np.zeros(cap, bool)
        self.parent = np.full(cap, -1, int)
        self.conn: list[Connection | None] = []
        self.children: list[list[int]] = []
        self.n = 0
        self._add(self.start, -1, None, 0.0)

        lo = model.state_from(xl, zl)
        hi = model.state_from(xh, zh)
        self.J0 = float(lower_bound_cost(model, world, lo, hi)[0])
        self.iterations = 0
        self.first_solution_iteration: int | None = None
        self.cost_history: list[float] = []
        self.goal_idx: int | None = None
        self.optimal = False       # the best plan costs the lower bound: no sample can improve it
        self._lb_start_goal = float(lower_bound_cost(model, world, self.start, self.goal)[0])
        self.best_cost = math.inf
        self._tree = None
        self._tree_n = 0
        self._vel_scale = 1.0
        self._plan_cache = None
        n_s = len(self.start)
        self._buf_S = np.zeros((0, n_s))
        self._buf_free = np.zeros(0, bool)
        self._buf_tin = self._buf_tout = self._buf_lb = np.zeros(0)
        self._buf_pos = 0
        self.stats = {"samples": 0, "rejected": 0, "checks": 0, "rewired": 0, "pruned": 0}

    # -- the tree --------------------------------------------------------------------------
    @property
    def nodes(self) -> int:
        return self.n

    @property
    def lower_bound(self) -> float:
        """No plan from start to goal costs less (the unconstrained optimum, the speed limits)."""
        return self._lb_start_goal

    def _add(self, x, parent, conn, g, h=None, cg=None) -> int:
        i = self.n
        if i == len(self.g):
            grow = len(self.g)
            self.X = np.vstack([self.X, np.zeros((grow, self.X.shape[1]))])
            self.g = np.concatenate([self.g, np.zeros(grow)])
            self.h = np.concatenate([self.h, np.zeros(grow)])
            self.cg = np.concatenate([self.cg, np.zeros(grow)])
            self.tg = np.concatenate([self.tg, np.zeros(grow)])
            self.active = np.concatenate([self.active, np.zeros(grow, bool)])
            self.parent = np.concatenate([self.parent, np.full(grow, -1, int)])
        self.X[i] = x
        self.g[i] = g
        self.h[i] = lower_bound_cost(self.model, self.world, x, self.goal)[0] if h is None else h
        if self.is_di:
            if cg is None:
                t, c = di_cost_batch(x, self.goal, self.model.consts["r"])
                cg = (t[0], c[0])
            self.tg[i], self.cg[i] = cg
        self.active[i] = True
        self.parent[i] = parent
        self.conn.append(conn)
        self.children.append([])
        if parent >= 0:
            self.children[parent].append(i)
        self.n += 1
        return i

    def _reparent(self, m, p, conn, g_new):
        old = self.parent[m]
        self.children[old].remove(m)
        self.children[p].append(m)
        self.parent[m] = p
        self.conn[m] = conn
        delta = g_new - self.g[m]
        stack = [m]
        while stack:
            k = stack.pop()
            self.g[k] += delta
            stack.extend(self.children[k])
        self.stats["rewired"] += 1

    def _radius(self) -> float:
        n = self.n + 1
        D = self.model.n
        J = self.radius_scale * self.J0 * (math.log(n) / n) ** (1.0 / (D + 1))
        return min(J, self.best_cost)

    # -- neighbours ------------------------------------------------------------------------
    def _scaled(self, X):
        k = len(self.model.pos_idx)
        S = np.ones(self.model.n)
        S[k:] = self._vel_scale
        return X * S

    def _maybe_rebuild(self):
        pending = self.n - self._tree_n
        if self.use_kdtree and self.n >= self.kdtree_min_nodes and \
                pending >= max(self.rebuild_min, self._tree_n // 4):
            J = self._radius()
            if self.is_di and math.isfinite(J) and J > 0:
                self._vel_scale = 3.0 * J / 8.0       # position/velocity half-widths of the box
            self._tree = cKDTree(self._scaled(self.X[:self.n]))
            self._tree_n = self.n

    def _box(self, lo, hi) -> np.ndarray:
        """Active nodes inside the box (ascending)."""
        if self._tree is None:
            X = self.X[:self.n]
            return np.flatnonzero(np.all((X >= lo) & (X <= hi), axis=1) & self.active[:self.n])
        parts = []
        if self._tree is not None:
            c = self._scaled(0.5 * (lo + hi))
            r = float(np.max(self._scaled(0.5 * (hi - lo))))
            idx = np.array(sorted(self._tree.query_ball_point(c, r * (1 + 1e-12), p=np.inf)), int)
            parts.append(idx)
        parts.append(np.arange(self._tree_n, self.n))
        idx = np.concatenate(parts)
        Xi = self.X[idx]
        m = np.all((Xi >= lo) & (Xi <= hi), axis=1) & self.active[idx]
        return idx[m]

    def _nearest(self, x, k) -> np.ndarray:
        act = np.flatnonzero(self.active[:self.n])
        d = np.sum((self._scaled(self.X[act]) - self._scaled(x)) ** 2, axis=1)
        order = np.argsort(d, kind="stable")[:k]
        return act[order]

    def _near_to(self, x, J):
        """Candidate parents of ``x``: ``(idx, connection costs, aux)`` with ``aux`` the
        durations (double integrator) or the connections themselves (other models)."""
        if self.is_di:
            r = self.model.consts["r"]
            if math.isfinite(J):
                idx = self._box(*di_reach_box(x, J, r, forward=False))
                if len(idx):
                    t, c = di_cost_batch(self.X[idx], x, r)
                    keep = c <= J
                    if keep.any():
                        return idx[keep], c[keep], t[keep]
            idx = self._nearest(x, self.k_nearest)
            t, c = di_cost_batch(self.X[idx], x, r)
            return idx, c, t
        idx = self._nearest(x, self._k())
        return (idx,) + self._generic_batch(self.X[idx], np.broadcast_to(x, (len(idx), len(x))))

    def _near_from(self, x, J):
        """Nodes ``x`` may rewire: ``(idx, connection costs, aux)``."""
        if self.is_di:
            r = self.model.consts["r"]
            idx = self._box(*di_reach_box(x, J, r, forward=True))
            if not len(idx):
                return idx, np.zeros(0), np.zeros(0)
            t, c = di_cost_batch(x, self.X[idx], r)
            keep = c <= J
            return idx[keep], c[keep], t[keep]
        idx = self._nearest(x, self._k())
        return (idx,) + self._generic_batch(np.broadcast_to(x, (len(idx), len(x))), self.X[idx])

    def _k(self) -> int:
        return max(self.k_nearest, int(math.ceil(self.k_rrt * math.log(self.n + 1))))

    def _generic_batch(self, X0, X1):
        conns = [steer(self.model, a, b) for a, b in zip(X0, X1)]
        c = np.array([np.inf if k is None else k.cost for k in conns], float)
        return c, conns

    def _pairs(self, X0, X1):
        """``(costs, aux)`` of pairs, whatever the model."""
        if self.is_di:
            t, c = di_cost_batch(X0, X1, self.model.consts["r"])
            return c, t
        X0, X1 = np.broadcast_arrays(np.atleast_2d(X0), np.atleast_2d(X1))
        return self._generic_batch(X0, X1)

    # -- one iteration ---------------------------------------------------------------------
    def _draw_block(self, groups: int):
        """Draw ``groups * SAMPLE_GROUP`` candidate samples and what does not change about them:
        the time part of their lower bound through them, and clear of the world or not (False
        where the time bound alone already rejects them)."""
        lim = self.world.limits
        (xl, xh), (zl, zh) = self.bounds
        u = self.rng.random((groups * SAMPLE_GROUP, 4))
        x = xl + (xh - xl) * u[:, 0]
        z = zl + (zh - zl) * u[:, 1]
        xd = lim.v_max_mps * (2.0 * u[:, 2] - 1.0)
        zd = lim.vz_max_mps * (2.0 * u[:, 3] - 1.0)
        S = np.stack([x, z, xd, zd], axis=1) if self.is_di else \
            np.stack([self.model.state_from(*r) for r in zip(x, z, xd, zd)])
        ix, iz = self.model.pos_idx
        t_in = np.maximum(np.abs(x - self.start[ix]) / lim.v_max_mps, np.abs(z - self.start[iz]) / lim.vz_max_mps)
        t_out = np.maximum(np.abs(self.goal[ix] - x) / lim.v_max_mps, np.abs(self.goal[iz] - z) / lim.vz_max_mps)
        # clear or not: only where the time bound can still beat the best (it only falls)
        free = np.zeros(len(x), bool)
        may = t_in + t_out < self.best_cost
        free[may] = self.world.point_free(x[may], z[may], 0.5 * self.world.eps_m, build=False)
        return S, free, t_in, t_out

    def _sample(self, batch: int = SAMPLE_GROUP, tries: int = SAMPLE_TRIES):
        """The first acceptable of up to ``batch * tries`` draws, screened ``batch`` at a time: a
        sample is acceptable when it is clear of the world and (once there is a plan) its lower
        bound through it, ``lb(start, s) + lb(s, goal)``, is below the best cost; a group's other
        draws are dropped once it gives one.

        The draws come from a buffer filled ``SAMPLE_BLOCK`` groups at a time (the same stream of
        random numbers, in the same order, as drawing group by group). The lower bounds are
        computed in one vectorised call for the buffer's remaining samples that can still pass,
        lazily (clear ones whose time bound alone is below the best; the best only falls, so a
        sample the time bound rejects stays rejected)."""
        if batch != SAMPLE_GROUP:
            raise ValueError(f"sample batch {batch} must be {SAMPLE_GROUP}")
        B = SAMPLE_GROUP
        if self._buf_pos + tries * B > len(self._buf_free):
            S, free, t_in, t_out = self._draw_block(max(SAMPLE_BLOCK, tries))
            k = self._buf_pos
            self._buf_S = np.concatenate([self._buf_S[k:], S])
            self._buf_free = np.concatenate([self._buf_free[k:], free])
            self._buf_tin = np.concatenate([self._buf_tin[k:], t_in])
            self._buf_tout = np.concatenate([self._buf_tout[k:], t_out])
            self._buf_lb = np.concatenate([self._buf_lb[k:], np.full(len(free), np.nan)])
            self._buf_pos = 0
        k0 = self._buf_pos
        sl = slice(k0, k0 + tries * B)
        ok = self._buf_free[sl]
        best = self.best_cost
        if math.isfinite(best) and ok.any():
            rest = slice(k0, None)
            need = self._buf_free[rest] & (self._buf_tin[rest] + self._buf_tout[rest] < best) & \
                np.isnan(self._buf_lb[rest])
            if need.any():
                i = k0 + np.flatnonzero(need)
                self._buf_lb[i] = self._lb_sum(self._buf_S[i], self._buf_tin[i], self._buf_tout[i], best)
            ok = ok & (self._buf_lb[sl] < best)      # NaN (not computed: the time bound rejects) too
        okg = ok.reshape(tries, B)
        anyg = okg.any(axis=1)
        if not anyg.any():
            self.stats["samples"] += tries * B
            self.stats["rejected"] += tries * B
            self._buf_pos += tries * B
            return None
        gi = int(np.argmax(anyg))
        j = int(np.argmax(okg[gi]))
        self.stats["samples"] += (gi + 1) * B
        self.stats["rejected"] += gi * B + j
        self._buf_pos += (gi + 1) * B
        # a copy: a row of the buffer is a view that kept the whole buffer alive (about 33 kB) in
        # the tree's connections, one buffer per refill: 40-70 MB for a mission's legs
        return self._buf_S[k0 + gi * B + j].copy()

    def _lb_sum(self, S, t_in, t_out, best=math.inf):
        """``lb(start, s) + lb(s, goal)`` of samples (``lower_bound_cost``, given its time part).
        For the double integrator, where the cheap bound of ``di_cost_lower`` already reaches
        ``best`` (the sample is rejected whatever its exact bound) that bound is returned instead:
        a value at least ``best`` either way."""
        if not self.is_di:
            return t_in + t_out
        r = self.model.consts["r"]
        out = np.empty(len(S))
        todo = np.arange(len(S))
        if math.isfinite(best):
            st = np.broadcast_to(self.start, S.shape)
            gl = np.broadcast_to(self.goal, S.shape)
            cheap = np.maximum(t_in, di_cost_lower(st, S, r, best)) + \
                np.maximum(t_out, di_cost_lower(S, gl, r, best))
            done = cheap >= best
            out[done] = cheap[done]
            todo = np.flatnonzero(~done)
        if len(todo):
            Sx = S[todo]
            k = len(Sx)
            _, c = di_cost_batch(np.vstack([np.broadcast_to(self.start, Sx.shape), Sx]),
                                 np.vstack([Sx, np.broadcast_to(self.goal, Sx.shape)]), r, ferrari=True)
            out[todo] = np.maximum(t_in[todo], c[:k]) + np.maximum(t_out[todo], c[k:])
        return out

    def _feasible(self, a, x, aux) -> Connection | None:
        """The connection from node ``a`` to ``x`` if it is feasible; ``aux`` its duration
        (double integrator: the closed form needs no new root) or the connection itself."""
        if self.is_di:
            conn = PolyConnection(self.model, self.X[a], x, float(aux[0]), float(aux[1]))
        else:
            conn = aux
        self.stats["checks"] += 1
        if conn is None or not self.world.connection_ok(conn):
            return None
        return conn

    def _choose_parent(self, x, idx, c, aux, limit):
        if self.is_di:
            return self._choose_parent_di(x, idx, c, aux, limit)
        total = self.g[idx] + c
        order = np.argsort(total, kind="stable")
        for j in order[:self.max_parent_checks]:
            if total[j] >= limit:
                break
            conn = self._feasible(idx[j], x, aux[j])
            if conn is not None:
                return int(idx[j]), conn, float(self.g[idx[j]] + conn.cost)
        return None

    # -- the double integrator: many connections at once -------------------------------------
    def _di_connect(self, X0, X1, tau, c, useful=None):
        """Durations and costs of the connections ``X0 -> X1`` (optimal ``tau``, ``c``) that hold
        the limits: the optimum where it does, else the cheapest duration ``tau * f`` over the
        factors ``f`` of ``tau_ladder`` that does (time-scaled steering), else ``inf`` cost.
        ``useful``: per pair, a cost at or above which the connection is of no use to the caller
        (its rungs there are not checked; such a pair may come back ``inf``). Returns ``(tau,
        cost, alpha, beta)``."""
        X0, X1 = np.broadcast_arrays(np.atleast_2d(X0), np.atleast_2d(X1))
        tau = np.asarray(tau, float).copy()
        c = np.asarray(c, float).copy()
        alpha, beta = di_poly(X0, X1, tau)
        ok = self.world.di_limits_ok(X0, alpha, beta, tau)
        bad = np.flatnonzero(~ok & (tau > 0.0))
        c[~ok] = np.inf
        L = len(self.tau_ladder)
        if len(bad) and L:
            r = self.model.consts["r"]
            rows = np.repeat(bad, L)
            tl = (tau[bad][:, None] * self.tau_ladder[None, :]).reshape(-1)
            cl = di_cost_at(X0[rows], X1[rows], tl, r)
            keep = np.isfinite(cl)
            if useful is not None:      # a little slack: the callers compare exactly
                u = np.asarray(useful, float)[rows]
                keep &= cl < u + 1e-9 * (1.0 + np.abs(u))
            k = np.flatnonzero(keep)
            if len(k):
                al, be = di_poly(X0[rows[k]], X1[rows[k]], tl[k])
                okl = self.world.di_limits_ok(X0[rows[k]], al, be, tl[k])
                k, al, be = k[okl], al[okl], be[okl]
            if len(k):
                # per pair the cheapest rung that holds (the first of equals): sort by pair, cost
                o = np.lexsort((k, cl[k], rows[k]))
                first = np.ones(len(o), bool)
                first[1:] = rows[k[o[1:]]] != rows[k[o[:-1]]]
                pick = o[first]
                dst = rows[k[pick]]
                tau[dst] = tl[k[pick]]
                c[dst] = cl[k[pick]]
                alpha[dst] = al[pick]
                beta[dst] = be[pick]
        return tau, c, alpha, beta

    def _di_make(self, x0, x1, tau, c) -> PolyConnection:
        return PolyConnection(self.model, x0, x1, float(tau), float(c))

    def _choose_parent_di(self, x, idx, c, t, limit):
        """The least ``g + cost`` of the ``max_parent_checks`` candidates of least ``g + c*``
        (``c*`` the unconstrained optimum, a lower bound of the connection's cost), among those
        whose connection holds the limits (time-scaled if need be) and is clear."""
        total = self.g[idx] + c
        order = np.argsort(total, kind="stable")[:self.max_parent_checks]
        order = order[total[order] < limit]
        if not len(order):
            return None
        cand = idx[order]
        X0 = self.X[cand]
        tau, ce, al, be = self._di_connect(X0, x, t[order], c[order], limit - self.g[cand])
        tot = self.g[cand] + ce
        o2 = np.argsort(tot, kind="stable")
        o2 = o2[tot[o2] < limit]
        self.stats["checks"] += len(o2)
        if not len(o2):
            return None
        free = self.world.di_collision_free(X0[o2], al[o2], be[o2], tau[o2])
        if not free.any():
            return None
        j = o2[int(np.argmax(free))]
        return int(cand[j]), self._di_make(X0[j], x, tau[j], ce[j]), float(tot[j])

    def _set_goal(self, p, conn, g_new):
        if self.goal_idx is None:
            self.goal_idx = self._add(self.goal, p, conn, g_new)
        else:
            self._reparent(self.goal_idx, p, conn, g_new)

    def _try_goal_from_all(self):
        act = np.flatnonzero(self.active[:self.n])
        if self.goal_idx is not None:
            act = act[act != self.goal_idx]
        if not len(act):
            return
        if self.is_di:          # each node's optimal connection to the goal is kept
            c, aux = self.cg[act], self.tg[act]
        else:
            c, aux = self._pairs(self.X[act], self.goal)
        found = self._choose_parent(self.goal, act, c, aux, self.best_cost)
        if found is not None:
            self._set_goal(*found)

    def _extend(self):
        s = self._sample()
        if s is None:
            return
        J = self._radius()
        if self.is_di and math.isfinite(J):
            # one vectorised call: the candidate parents to s, s to the nodes it may rewire, s
            # to the goal
            r = self.model.consts["r"]
            ib = self._box(*di_reach_box(s, J, r, forward=False))
            jf = self._box(*di_reach_box(s, J, r, forward=True))
            nb, nf = len(ib), len(jf)
            X0 = np.vstack([self.X[ib], np.broadcast_to(s, (nf + 1, len(s)))])
            X1 = np.vstack([np.broadcast_to(s, (nb, len(s))), self.X[jf], self.goal[None]])
            t, c = di_cost_batch(X0, X1, r)
            kb = c[:nb] <= J
            if kb.any():
                idx_b, c_b, a_b = ib[kb], c[:nb][kb], t[:nb][kb]
            else:
                idx_b, c_b, a_b = self._near_to(s, math.inf)
            kf = c[nb:nb + nf] <= J
            idx_f, c_f, a_f = jf[kf], c[nb:nb + nf][kf], t[nb:nb + nf][kf]
            cg, ag = float(c[-1]), (t[-1], c[-1])
            h_s = max(cg, float(self._time_bound(s, self.goal)))
        else:
            idx_b, c_b, a_b = self._near_to(s, J)
            idx_f = None
            cg = None
            h_s = self.h_of(s)
        found = self._choose_parent(s, idx_b, c_b, a_b, self.best_cost - h_s)
        if found is None:
            return
        p, conn, g_new = found
        new = self._add(s, p, conn, g_new, h_s, None if cg is None else (float(ag[0]), cg))
        # rewire
        if idx_f is None:
            idx_f, c_f, a_f = self._near_from(s, J)
        better = (g_new + c_f < self.g[idx_f] - 1e-9) & (idx_f != p) & (idx_f != 0) & (idx_f != new)
        try_goal = self.goal_idx != new and g_new + h_s < self.best_cost
        if try_goal and cg is None:
            cgs, ags = self._pairs(s, self.goal)
            cg, ag = float(cgs[0]), (ags[0] if self.is_di else ags[0])
        try_goal = try_goal and g_new + cg < self.best_cost
        if self.is_di:
            # the rewiring candidates and the goal: their connections from s in one go (the
            # goal's does not depend on the rewiring: g_new stays, s descends from no candidate)
            jb = np.flatnonzero(better)
            tg = float(ag[0]) if isinstance(ag, tuple) else float(ag) if try_goal else 0.0
            Xt = np.vstack([self.X[idx_f[jb]], self.goal[None]]) if try_goal else self.X[idx_f[jb]]
            tt = np.append(a_f[jb], tg) if try_goal else a_f[jb]
            ct = np.append(c_f[jb], cg) if try_goal else c_f[jb]
            if not len(tt):
                return
            lim_b = np.append(self.g[idx_f[jb]] - 1e-9, self.best_cost) if try_goal else self.g[idx_f[jb]] - 1e-9
            tau_b, c_e, al, be = self._di_connect(s, Xt, tt, ct, lim_b - g_new)
            still = np.flatnonzero(g_new + c_e < lim_b)
            self.stats["checks"] += len(still)
            free = np.zeros(len(tt), bool)
            free[still] = self.world.di_collision_free(np.broadcast_to(s, (len(still), len(s))), al[still],
                                                       be[still], tau_b[still])
            nr = len(jb)
            fr = np.flatnonzero(free[:nr])
            for k in fr[np.argsort((g_new + c_e[:nr] - self.g[idx_f[jb]])[fr], kind="stable")]:
                m = int(idx_f[jb[k]])
                if g_new + c_e[k] >= self.g[m] - 1e-9:
                    continue
                self._reparent(m, new, self._di_make(s, self.X[m], tau_b[k], c_e[k]), g_new + c_e[k])
            if try_goal and free[nr]:
                self._set_goal(new, self._di_make(s, self.goal, tau_b[nr], c_e[nr]), float(g_new + c_e[nr]))
            return
        for j in np.flatnonzero(better)[np.argsort((g_new + c_f - self.g[idx_f])[better], kind="stable")]:
            m = int(idx_f[j])
            if g_new + c_f[j] >= self.g[m] - 1e-9:
                continue
            conn_m = self._feasible(new, self.X[m], a_f[j])
            if conn_m is not None:
                self._reparent(m, new, conn_m, g_new + conn_m.cost)
        # the goal from the new node
        if try_goal:
            conn_g = self._feasible(new, self.goal, ag)
            if conn_g is not None:
                self._set_goal(new, conn_g, g_new + conn_g.cost)

    def _time_bound(self, x0, x1):
        ix, iz = self.model.pos_idx
        lim = self.world.limits
        return max(abs(x1[ix] - x0[ix]) / lim.v_max_mps, abs(x1[iz] - x0[iz]) / lim.vz_max_mps)

    def h_of(self, x) -> float:
        return float(lower_bound_cost(self.model, self.world, x, self.goal)[0])

    def _prune(self):
        keep = np.zeros(self.n, bool)
        k = self.goal_idx
        while k is not None and k >= 0:
            keep[k] = True
            k = self.parent[k] if self.parent[k] >= 0 else None
        act = self.active[:self.n]
        drop = act & ~keep & (self.g[:self.n] + self.h[:self.n] > self.best_cost * (1 + 1e-9) + 1e-9)
        self.active[:self.n] &= ~drop
        self.stats["pruned"] += int(drop.sum())

    def step(self, iterations: int = 1) -> "Plan | None":
        """Run ``iterations`` more iterations; returns the best plan so far."""
        for _ in range(int(iterations)):
            self.iterations += 1
            if self.n < self.max_nodes and not self.optimal:
                self._maybe_rebuild()
                if self.iterations == 1 or self.iterations % self.goal_every == 0:
                    self._try_goal_from_all()
                else:
                    self._extend()
            if self.goal_idx is not None:
                cost = float(self.g[self.goal_idx])
                if cost < self.best_cost:
                    if self.first_solution_iteration is None:
                        self.first_solution_iteration = self.iterations
                    self.best_cost = cost
                    self._prune()
                    # nothing can beat a plan that costs its own lower bound
                    self.optimal = cost <= self._lb_start_goal * (1 + 1e-12)
            self.cost_history.append(self.best_cost)
        return self.best

    @property
    def best(self) -> Plan | None:
        if self.goal_idx is None:
            return None
        if self._plan_cache is None or self._plan_cache[0] != self.iterations:
            chain = []
            k = self.goal_idx
            while self.parent[k] >= 0:
                chain.append(self.conn[k])
                k = self.parent[k]
            self._plan_cache = (self.iterations, Plan(tuple(reversed(chain))))
        return self._plan_cache[1]


def plan_through(model: LinearModel, world: World, states, seed: int, iterations_per_leg: int,
                 bounds=None, **planner_kw) -> Plan:
    """Plan leg by leg through ``states`` (model states, or ``(x, z, xd, zd)`` tuples) and
    concatenate. Each waypoint is met exactly with the velocity given with it: rest for a stop,
    a velocity to pass through (the caller chooses; a mission's waypoints default to rest, which
    needs no heading of its own and keeps each leg's plan independent of the next). Leg ``i``
    uses the seed ``SeedSequence(seed).spawn`` gives it. Raises ``PlanningError`` naming the leg
    that found no plan."""
    xs = [np.asarray(s, float) if len(s) == model.n else model.state_from(*s) for s in states]
    if len(xs) < 2:
        raise PlanningError("plan_through needs at least two states")
    seeds = np.random.SeedSequence(seed).spawn(len(xs) - 1)
    plans = []
    for i, (a, b) in enumerate(zip(xs[:-1], xs[1:])):
        p = Planner(model, world, a, b, np.random.default_rng(seeds[i]).integers(2 ** 63), bounds, **planner_kw)
        best = p.step(iterations_per_leg)
        if best is None:
            raise PlanningError(f"leg {i + 1} from x = {a[0]:g}, z = {a[1]:g} to x = {b[0]:g}, "
                                f"z = {b[1]:g} m: no plan in {iterations_per_leg} iterations")
        plans.append(best)
    return Plan.concat(plans)
