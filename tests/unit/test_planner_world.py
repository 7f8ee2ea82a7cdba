"""The planner's world: clearances, the collision check that skips no obstacle, the limits."""
import math

import numpy as np
import pytest

from autopilot import params
from autopilot.planning.kinodynamic import LinearModel, steer
from autopilot.planning.world import Limits, World, polygon_signed_distance

M = LinearModel.double_integrator_2d(0.5)
LIM = Limits.from_vehicle(3.0, 2.0, 1.0, 80.0, 0.15, 20.0, 20.0, 1.4)   # loose: collisions only


def test_clearance_of_circles_polygons_boundary_and_ground():
    w = World(circles=[(10.0, 5.0, 1.0)], polygons=[[(20, 0), (22, 0), (22, 4), (20, 4)]],
              boundary=(15.0, 5.0, 14.0), ground_z_m=0.0, margin_m=0.5, arm_l_m=0.5)
    assert w.clearance_m == 0.75
    assert w.clearance(10.0, 7.0) == pytest.approx(1.0 - 0.75)
    assert w.clearance(21.0, 2.0) < 0.0                           # inside the polygon
    assert w.clearance(23.0, 2.0) == pytest.approx(1.0 - 0.75)    # 1 m right of it
    assert w.clearance(15.0, 0.4) == pytest.approx(0.4 - 0.5)     # the ground keeps the margin only
    assert w.clearance(28.5, 5.0) == pytest.approx(0.5 - 0.75)    # 0.5 m inside the boundary circle
    v = np.array([(0, 0), (2, 0), (2, 2), (0, 2)], float)
    assert np.allclose(polygon_signed_distance(v, [1.0, 3.0, 1.0], [1.0, 1.0, 2.5]), [-1.0, 1.0, 0.5])


def test_a_thin_wall_a_coarse_check_skips_is_caught():
    """A 1 cm wall across a 2 s connection at up to about 13 m/s: checked at 20 points it slips
    between two of them; checked at v_max dt <= eps with the eps/2 inflation it is caught."""
    x0 = M.state_from(0.0, 5.0, 10.0, 0.0)
    x1 = M.state_from(20.0, 5.0, 10.0, 0.0)
    c = steer(M, x0, x1)
    wall = [(10.3, 0.0), (10.31, 0.0), (10.31, 10.0), (10.3, 10.0)]
    w = World(polygons=[wall], ground_z_m=None, margin_m=0.0, arm_l_m=0.0, limits=LIM, eps_m=0.05)
    naive = c.state(np.linspace(0.0, c.tau_s, 20))
    assert np.all(w.point_free(naive[:, 0], naive[:, 1]))        # the coarse check misses it
    assert not w.collision_free(c)
    free = World(ground_z_m=None, margin_m=0.0, arm_l_m=0.0, limits=LIM)
    assert free.collision_free(c)
    t = w.check_times(c)
    assert np.max(np.diff(t)) * c.speed_bound() <= w.eps_m * (1 + 1e-12)


def test_the_sampling_argument_on_random_connections():
    """Whatever passes the check stays clear when sampled at 1 ms (the obstacles unit-sized or
    thin, the connections fast)."""
    rng = np.random.default_rng(2)
    w = World(circles=[(x, z, r) for x, z, r in rng.uniform([2, 2, 0.05], [18, 8, 0.3], (25, 3))],
              ground_z_m=None, margin_m=0.1, arm_l_m=0.0, limits=LIM, eps_m=0.1)
    passed = 0
    for _ in range(60):
        a = np.concatenate([rng.uniform([0, 0], [20, 10]), rng.uniform(-6, 6, 2)])
        b = np.concatenate([rng.uniform([0, 0], [20, 10]), rng.uniform(-6, 6, 2)])
        c = steer(M, a, b)
        if w.collision_free(c):
            passed += 1
            s = c.state(np.arange(0.0, c.tau_s, 1e-3))
            assert np.all(w.clearance(s[:, 0], s[:, 1]) >= 0.0)
    assert passed >= 5


def test_exact_limits_of_the_double_integrator_agree_with_dense_sampling():
    lim = Limits.from_vehicle(3.0, 2.0, 1.0, 80.0, 0.15, 3.0, 2.0, 0.5)
    w = World(ground_z_m=None, limits=lim)
    rng = np.random.default_rng(4)
    seen = {True: 0, False: 0}
    for _ in range(150):
        a = np.concatenate([rng.uniform(0, 10, 2), rng.uniform(-3, 3, 2)])
        b = np.concatenate([rng.uniform(0, 10, 2), rng.uniform(-3, 3, 2)])
        c = steer(M, a, b)
        t = np.linspace(0.0, c.tau_s, 5001)
        _, _, xd, zd, xdd, zdd = c.outputs(t)
        dense = bool(np.all(lim.velocity_ok(xd, zd, 1e-6)) and np.all(lim.accel_ok(xdd, zdd, 1e-6)))
        exact = w.limits_ok(c)
        seen[exact] += 1
        if exact:
            assert dense
        else:       # refused: dense sampling finds the violation (up to its resolution)
            assert not bool(np.all(lim.velocity_ok(xd, zd, -1e-4)) and np.all(lim.accel_ok(xdd, zdd, -1e-4)))
    assert seen[True] > 10 and seen[False] > 10


def test_limits_from_the_parameters():
    p = params.ParamStore().as_dict()
    lim = Limits.from_params(p)
    full = 2 * p["VEH_CT"] * p["VEH_TMAX"]
    assert lim.f_max_n == pytest.approx(full * (1 - p["PLN_THR_MARGIN"]))
    assert lim.f_min_n == pytest.approx(full * p["PLN_THR_MARGIN"])
    assert lim.mass_kg == p["VEH_MASS"] + p["VEH_PAY_MASS"]
    # hover is inside, a pitch at the limit is on its edge
    assert lim.accel_ok(0.0, 0.0)
    a = math.tan(lim.pitch_max_rad) * lim.g
    assert lim.accel_ok(a * 0.999, 0.0) and not lim.accel_ok(a * 1.01, 0.0)


def test_bad_worlds_are_refused_with_a_reason():
    with pytest.raises(ValueError, match="radius > 0"):
        World(circles=[(1.0, 2.0, -1.0)])
    with pytest.raises(ValueError, match="at least 3"):
        World(polygons=[[(0, 0), (1, 1)]])
    with pytest.raises(ValueError, match="not a circle"):
        World(circles=[(1.0, 2.0)])


def _cluttered(grid):
    w = World(circles=[(6.0, 4.0, 1.0), (12.0, 7.0, 0.4)],
              polygons=[[(14, 0), (14.01, 0), (14.01, 6), (14, 6)], [(2, 6), (4, 6), (3, 8.5)]],
              boundary=[(0, 0), (20, 0), (20, 10), (0, 10)], margin_m=0.3, arm_l_m=0.2, limits=LIM)
    if grid:
        w.use_grid(((0.0, 20.0), (0.0, 10.0)))
    return w


def test_the_clearance_grid_gives_the_exact_answers():
    """The grid decides a point only where the 1-Lipschitz bound is conclusive: point_free and
    the collision check answer as without it, on points crowded about the obstacles' edges (a
    1 cm wall among them) and on random fast connections; its bounds hold."""
    exact, gridded = _cluttered(False), _cluttered(True)
    rng = np.random.default_rng(9)
    px = rng.uniform(-3.0, 23.0, 40_000)
    pz = rng.uniform(-3.0, 13.0, 40_000)
    c = exact.clearance(px, pz)
    near = np.abs(c - 0.025) < 0.2          # most of these are where the grid cannot decide
    assert near.sum() > 2000
    g = gridded._grid
    for _ in range(3):       # tiles measured a few per call: partly measured, then all of them
        for extra in (0.0, 0.025, 0.3):
            assert np.array_equal(gridded.point_free(px, pz, extra), exact.point_free(px, pz, extra))
        for _ in range(60):
            lb = g.lower(px, pz)
    known = np.isfinite(lb)
    assert known.mean() > 0.85 and g.built.all()      # the rest is outside the grid
    assert np.all(lb[known] <= c[known]) and np.all(c[known] <= lb[known] + 2 * g.d)
    seen = {True: 0, False: 0}
    for _ in range(150):
        a = np.concatenate([rng.uniform([0, 0], [20, 10]), rng.uniform(-3, 3, 2)])
        b = np.concatenate([a[:2] + rng.uniform(-4, 4, 2), rng.uniform(-3, 3, 2)])
        conn = steer(M, a, b)
        want = exact.collision_free(conn)
        seen[want] += 1
        assert gridded.collision_free(conn) == want
        al, be = conn.alpha[None], conn.beta[None]
        for w in (exact, gridded):          # coarse to fine, with and without the grid
            assert w.di_collision_free(a[None], al, be, np.array([conn.tau_s]))[0] == want
    assert seen[True] > 10 and seen[False] > 10


def test_the_thin_wall_is_caught_with_the_grid_and_coarse_to_fine():
    x0 = M.state_from(0.0, 5.0, 10.0, 0.0)
    x1 = M.state_from(20.0, 5.0, 10.0, 0.0)
    c = steer(M, x0, x1)
    wall = [(10.3, 0.0), (10.31, 0.0), (10.31, 10.0), (10.3, 10.0)]
    w = World(polygons=[wall], ground_z_m=None, margin_m=0.0, arm_l_m=0.0, limits=LIM, eps_m=0.05)
    w.use_grid(((0.0, 20.0), (0.0, 10.0)))
    assert w._grid.h > 0.01                  # the wall is thinner than a cell
    assert not w.collision_free(c)
    assert not w.di_collision_free(x0[None], c.alpha[None], c.beta[None], np.array([c.tau_s]))[0]
    free = World(ground_z_m=None, margin_m=0.0, arm_l_m=0.0, limits=LIM)
    free.use_grid(((0.0, 20.0), (0.0, 10.0)))
    assert free.di_collision_free(x0[None], c.alpha[None], c.beta[None], np.array([c.tau_s]))[0]
