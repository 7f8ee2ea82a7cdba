"""Kinodynamic RRT*: anytime, deterministic, feasible plans (a property test over random maps)."""
import numpy as np
import pytest

from autopilot import params
from autopilot.planning import kinodynamic as K
from autopilot.planning.kinodynamic import LinearModel
from autopilot.planning.rrt_star import Plan, Planner, PlanningError, plan_through
from autopilot.planning.world import Limits, World

P = params.ParamStore().as_dict()
M = LinearModel.double_integrator_2d(P["PLN_R"])
LIM = Limits.from_params(P)
BOX = [(0.0, 0.0), (30.0, 0.0), (30.0, 15.0), (0.0, 15.0)]


def wall_world():
    return World(polygons=[[(14, 0), (16, 0), (16, 6), (14, 6)], [(14, 9), (16, 9), (16, 15), (14, 15)]],
                 boundary=BOX, margin_m=P["PLN_MARGIN_M"], arm_l_m=P["VEH_ARM_L"], limits=LIM)


def dense_violations(plan: Plan, world: World):
    """What a 1 ms sampling of the plan finds wrong (an empty list when nothing)."""
    t = np.arange(0.0, plan.duration_s, 1e-3)
    x, z, xd, zd, xdd, zdd = plan.sample(t)
    bad = []
    if np.any(world.clearance(x, z) < 0.0):
        bad.append(f"enters an obstacle: clearance {world.clearance(x, z).min():.3g} m")
    if not np.all(world.limits.velocity_ok(xd, zd, 1e-6)):
        bad.append(f"speed {np.abs(xd).max():.3g}, {np.abs(zd).max():.3g} m/s")
    if not np.all(world.limits.accel_ok(xdd, zdd, 1e-6)):
        bad.append("pitch or thrust limit")
    return bad


def test_wall_with_a_gap_plan_is_feasible_and_improves_without_ever_rising():
    w = wall_world()
    start, goal = M.state_from(2.0, 3.0), M.state_from(28.0, 3.0)
    p = Planner(M, w, start, goal, seed=0)
    p.step(150)
    assert p.best is not None and p.first_solution_iteration is not None
    h = np.array(p.cost_history)
    assert len(h) == p.iterations == 150
    assert np.all(np.diff(h[np.isfinite(h)]) <= 0.0)
    assert h[-1] < h[p.first_solution_iteration - 1] or h[-1] == p.lower_bound
    plan = p.best
    assert plan.cost == pytest.approx(h[-1], rel=1e-12)
    assert np.allclose(plan.states(0.0), start) and np.allclose(plan.states(plan.duration_s), goal)
    assert dense_violations(plan, w) == []
    # the plan passes through the gap
    x, z, *_ = plan.sample(np.linspace(0, plan.duration_s, 2000))
    assert np.all((z[(x > 14) & (x < 16)] > 6.0) & (z[(x > 14) & (x < 16)] < 9.0))
    assert p.nodes > 10


def test_same_inputs_and_seed_give_the_identical_plan():
    w = wall_world()
    a, b = M.state_from(2.0, 3.0), M.state_from(28.0, 3.0)
    p1 = Planner(M, w, a, b, seed=7)
    p2 = Planner(M, w, a, b, seed=7)
    p1.step(60)
    for _ in range(6):          # in another rhythm: the same iterations
        p2.step(10)
    t = np.linspace(0.0, p1.best.duration_s, 777)
    assert p1.cost_history == p2.cost_history
    assert np.array_equal(np.stack(p1.best.sample(t)), np.stack(p2.best.sample(t)))
    assert np.array_equal(p1.best.waypoints, p2.best.waypoints)
    p3 = Planner(M, w, a, b, seed=8)
    p3.step(60)
    assert not np.array_equal(p3.X[:p3.nodes][1:5], p1.X[:p1.nodes][1:5])


def test_the_k_d_tree_finds_the_same_neighbours_as_a_scan():
    """The tree (rebuilt in batches) and a plain scan of all nodes give the same plan."""
    w = wall_world()
    a, b = M.state_from(2.0, 3.0), M.state_from(28.0, 3.0)
    p1 = Planner(M, w, a, b, seed=5, rebuild_min=8, kdtree_min_nodes=0)
    p2 = Planner(M, w, a, b, seed=5, kdtree=False)
    p1.step(80)
    p2.step(80)
    assert p1._tree is not None and p1._tree_n >= 24
    assert p1.cost_history == p2.cost_history
    assert np.array_equal(p1.X[:p1.nodes], p2.X[:p2.nodes])


def test_open_map_the_direct_connection_is_tried_first_and_is_optimal():
    w = World(boundary=BOX, limits=LIM)
    p = Planner(M, w, M.state_from(2.0, 3.0), M.state_from(28.0, 3.0), seed=0)
    p.step(5)
    assert p.first_solution_iteration == 1 and len(p.best.connections) == 1
    assert p.optimal and p.best.cost == pytest.approx(p.lower_bound)


def test_no_plan_breaks_a_limit_or_enters_an_obstacle_on_random_maps():
    rng = np.random.default_rng(11)
    planned = 0
    for k in range(5):
        circles = [(x, z, r) for x, z, r in rng.uniform([6, 1, 0.5], [24, 14, 2.0], (6, 3))]
        poly = rng.uniform([8, 2], [22, 12])
        polygons = [[tuple(poly), tuple(poly + [1.5, 0.3]), tuple(poly + [0.4, 2.5])]]
        w = World(circles=circles, polygons=polygons, boundary=BOX, margin_m=P["PLN_MARGIN_M"],
                  arm_l_m=P["VEH_ARM_L"], limits=LIM)
        a = M.state_from(2.0, rng.uniform(2, 13))
        b = M.state_from(28.0, rng.uniform(2, 13), rng.uniform(-1, 1), 0.0)
        if not (w.point_free(a[0], a[1], 0.1) and w.point_free(b[0], b[1], 0.1)):
            continue
        p = Planner(M, w, a, b, seed=k)
        p.step(120)
        if p.best is None:
            continue
        planned += 1
        assert dense_violations(p.best, w) == [], f"map {k}"
        assert np.allclose(p.best.states(p.best.duration_s), b)
    assert planned >= 3


def test_plan_through_waypoints_at_rest_and_passing_through():
    w = wall_world()
    states = [(2.0, 3.0, 0.0, 0.0), (10.0, 12.0, 1.0, 0.0), (28.0, 3.0, 0.0, 0.0)]
    plan = plan_through(M, w, states, seed=3, iterations_per_leg=80)
    assert dense_violations(plan, w) == []
    knots = np.concatenate([[0.0], np.cumsum([c.tau_s for c in plan.connections])])
    got = plan.states(knots)
    for s in states:       # every waypoint is met with its velocity
        assert np.min(np.abs(got - np.array(s)).max(axis=1)) < 1e-9
    again = plan_through(M, w, states, seed=3, iterations_per_leg=80)
    assert np.array_equal(plan.waypoints, again.waypoints)


def test_hover_linearisation_plans_on_an_open_map():
    m = LinearModel.hover_linearisation(P["VEH_MASS"], P["VEH_PAY_MASS"], P["VEH_ARM_L"],
                                        P["VEH_PAY_ARM"], P["VEH_GRAVITY"], 1.0)
    w = World(boundary=BOX, limits=LIM)
    p = Planner(m, w, m.state_from(5.0, 5.0), m.state_from(8.0, 6.0), seed=0)
    p.step(1)
    assert p.best is not None
    _, _, xd, zd, xdd, zdd = p.best.sample(np.linspace(0, p.best.duration_s, 500))
    assert np.allclose(p.best.states(p.best.duration_s), m.state_from(8.0, 6.0), atol=1e-5)
    assert dense_violations(p.best, w) == []


def test_bad_requests_get_a_reason():
    w = wall_world()
    with pytest.raises(PlanningError, match="start at x = 15"):
        Planner(M, w, M.state_from(15.0, 3.0), M.state_from(28.0, 3.0), seed=0)
    with pytest.raises(PlanningError, match="not a finite state"):
        Planner(M, w, [1.0, 2.0], M.state_from(28.0, 3.0), seed=0)
    with pytest.raises(PlanningError, match="no sampling bounds"):
        Planner(M, World(), M.state_from(1.0, 3.0), M.state_from(8.0, 3.0), seed=0)
    closed = World(polygons=[[(14, 0), (16, 0), (16, 15), (14, 15)]], boundary=BOX, limits=LIM)
    with pytest.raises(PlanningError, match="leg 1"):
        plan_through(M, closed, [(2.0, 3.0), (28.0, 3.0)], seed=0, iterations_per_leg=20)


def test_time_scaled_steering_takes_off_straight_up_at_iteration_1_within_the_climb_limit():
    """A take-off leg (0, 0) -> (0, 5) at rest with a 1 m/s climb limit: the unconstrained
    optimum climbs at 1.6 m/s and is refused; the time-scaled connection (the cheapest duration
    on the ladder that holds the limits) is the plan at iteration 1, straight up."""
    lim = Limits.from_vehicle(P["VEH_MASS"], P["VEH_PAY_MASS"], P["VEH_CT"], P["VEH_TMAX"],
                              P["PLN_THR_MARGIN"], 2.0, 1.0, P["PLN_PITCHMAX_RAD"], P["VEH_GRAVITY"])
    w = World(circles=[(8, 5, 2), (22, 7, 2.5), (33, 1.5, 1.5)], ground_z_m=-0.55,
              margin_m=P["PLN_MARGIN_M"], arm_l_m=P["VEH_ARM_L"], limits=lim)
    a, b = M.state_from(0.0, 0.0), M.state_from(0.0, 5.0)
    bounds = ((-10.0, 10.0), (-0.55, 17.0))
    p = Planner(M, w, a, b, seed=0, bounds=bounds)
    p.step(1)
    assert p.first_solution_iteration == 1
    plan = p.best
    assert len(plan.connections) == 1
    t = np.linspace(0.0, plan.duration_s, 4001)
    x, z, xd, zd, xdd, zdd = plan.sample(t)
    assert np.abs(x).max() < 1e-9 and np.abs(xd).max() < 1e-9
    assert np.abs(zd).max() <= 1.0 + 1e-9
    assert np.abs(zd).max() > 0.9                  # the limit binds: no slower than it must be
    assert dense_violations(plan, w) == []
    assert np.allclose(plan.states(plan.duration_s), b)
    # the cheapest on the ladder: the optimum and the rung below break the limit
    tau_opt, c_opt = K.di_cost_batch(a, b, P["PLN_R"])
    f = plan.duration_s / tau_opt[0]
    k = int(np.argmin(np.abs(K.TAU_LADDER - f)))
    assert K.TAU_LADDER[k] == pytest.approx(f, rel=1e-12)
    for tau in (tau_opt[0], tau_opt[0] * (K.TAU_LADDER[k - 1] if k else 1.0)):
        al, be = K.di_poly(a[None], b[None], np.array([tau]))
        assert not w.di_limits_ok(a[None], al, be, np.array([tau]))[0]
    assert plan.cost == pytest.approx(float(K.di_cost_at(a, b, plan.duration_s, P["PLN_R"])), rel=1e-12)
    assert plan.cost > c_opt[0]
    # without the ladder the direct connection is refused
    q = Planner(M, w, a, b, seed=0, bounds=bounds, tau_ladder=None)
    q.step(1)
    assert q.best is None
