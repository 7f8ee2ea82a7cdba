"""The planner benchmark (bench/planner.py): its maps are valid, its judge catches what it must,
and, when OMPL is installed (the ``bench`` extra), a tiny run of the OMPL side is scored."""
from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np
import pytest

BENCH = Path(__file__).resolve().parents[2] / "bench"
sys.path.insert(0, str(BENCH))

import planner as bench  # noqa: E402
from planner_maps import MAPS  # noqa: E402

ENV = bench.Envelope(clearance_m=0.75, ground_margin_m=0.5, v_max_mps=5.0, vz_max_mps=3.0,
                     pitch_max_rad=0.6, f_min_mps2=3.2, f_max_mps2=25.6, g_mps2=9.81, r_weight=0.1)


def test_the_four_maps_are_there():
    assert set(MAPS) == {"open", "gap", "slalom", "corridor"}


@pytest.mark.parametrize("name", list(MAPS))
def test_map_is_plain_and_valid(name):
    m = MAPS[name]
    x0, x1, z0, z1 = m["bounds"]
    assert x0 < x1 and z0 == 0.0 < z1
    for c in m["circles"]:
        assert len(c) == 3 and c[2] > 0
    for poly in m["polygons"]:
        assert len(poly) >= 3 and all(len(v) == 2 for v in poly)
    for key in ("start", "goal"):
        s = m[key]
        assert len(s) == 4 and s[2] == s[3] == 0.0, f"{name} {key} not at rest"
        assert bench.clearance(m, ENV, [s[:2]])[0] > 0.0, f"{name} {key} {s} is not clear"
        assert bench.ScalarClearance(m, ENV)(*s[:2]) == pytest.approx(
            bench.clearance(m, ENV, [s[:2]])[0])


def test_our_world_takes_the_map_and_agrees_with_the_judge():
    pytest.importorskip("autopilot.planning.rrt_star")
    for name, m in MAPS.items():
        world = bench._our_world(m)
        env = bench.envelope(world, 0.1)
        rng = np.random.default_rng(1)
        x0, x1, z0, z1 = m["bounds"]
        P = np.column_stack([rng.uniform(x0, x1, 400), rng.uniform(z0, z1, 400)])
        np.testing.assert_allclose(bench.clearance(m, env, P), world.clearance(P[:, 0], P[:, 1]),
                                   atol=1e-9, err_msg=name)


def test_segment_check_is_exact():
    """A segment with both ends clear that crosses the gap map's wall, or grazes a circle,
    is caught; one that keeps the clearance is not."""
    free = bench.ScalarClearance(MAPS["gap"], ENV)
    assert free(10.0, 3.0) > 0 and free(30.0, 3.0) > 0
    assert not free.segment_clear(10.0, 3.0, 30.0, 3.0, 0.0)
    assert free.segment_clear(10.0, 7.5, 30.0, 7.5, 0.0)         # through the gap's middle
    assert not free.segment_clear(10.0, 6.6, 30.0, 6.6, 0.0)     # 0.6 m from its lower side
    circ = bench.ScalarClearance(MAPS["slalom"], ENV)
    # passes (8, 5, r 2) at 2.7 m from its centre: inside the 0.75 m clearance
    assert circ(5.0, 7.7) > 0 and circ(11.0, 7.7) > 0
    assert not circ.segment_clear(5.0, 7.7, 11.0, 7.7, 0.0)
    assert circ.segment_clear(5.0, 7.8, 11.0, 7.8, 0.0)


def test_the_judge_agrees_with_our_planner_on_its_own_plan():
    """The judge's eq. 11 integral over 1 ms samples is the planner's own cost of the plan, and
    the plan is feasible and ends on the goal: the judge scores both sides alike."""
    pytest.importorskip("autopilot.planning.rrt_star")
    m = MAPS["gap"]
    model, world, planner = bench._our_planner(m, 0)
    env = bench.envelope(world, bench._r_weight(model))
    planner.step(100)
    plan = planner.best
    assert plan is not None
    t, S = bench._our_samples(plan)()
    v = bench.judge(m, env, t, S)
    assert v.feasible, v.why
    assert v.cost == pytest.approx(plan.cost, rel=1e-4)
    assert v.goal_error < 1e-6


def test_slalom_holds_the_paper_main_fence():
    assert {(8.0, 5.0, 2.0), (22.0, 7.0, 2.5), (33.0, 1.5, 1.5)} <= set(MAPS["slalom"]["circles"])


def test_corridor_is_the_only_way():
    """The corridor map's blocks span the whole height but for the passage."""
    m = MAPS["corridor"]
    for z in np.linspace(0.8, 14.2, 60):
        free = bench.clearance(m, ENV, [(20.0, z)])[0] >= 0
        assert free == (5.75 <= z <= 6.75), z


def _line(x0, z0, x1, z1, T):
    """A rest-to-rest straight flight (cubic in time) sampled at 1 ms."""
    t = bench.dense_times(T)
    s = 3 * (t / T) ** 2 - 2 * (t / T) ** 3
    sd = (6 * t / T ** 2) * (1 - t / T)
    sdd = (6 / T ** 2) * (1 - 2 * t / T)
    dx, dz = x1 - x0, z1 - z0
    return t, np.column_stack([x0 + s * dx, z0 + s * dz, sd * dx, sd * dz, sdd * dx, sdd * dz])


def test_judge_scores_eq11_and_rejects_an_obstacle_crossing():
    m = MAPS["open"]
    t, S = _line(0.0, 5.0, 40.0, 5.0, 16.0)
    v = bench.judge(m, ENV, t, S)
    assert v.feasible, v.why
    # eq. 11 in closed form for the cubic: T + r (dx^2) 12 / T^3
    assert v.cost == pytest.approx(16.0 + 0.1 * 40.0 ** 2 * 12 / 16.0 ** 3, rel=1e-6)
    assert v.goal_error == pytest.approx(0.0, abs=1e-9)
    wall = dict(MAPS["gap"])
    t, S = _line(0.0, 3.0, 40.0, 3.0, 16.0)
    v = bench.judge(wall, ENV, t, S)
    assert not v.feasible and "obstacle" in v.why


def test_judge_rejects_limits():
    m = MAPS["open"]
    t, S = _line(0.0, 5.0, 40.0, 5.0, 6.0)          # peak speed 10 m/s > 5
    v = bench.judge(m, ENV, t, S)
    assert not v.feasible and "|xd|" in v.why
    t, S = _line(0.0, 5.0, 8.0, 5.0, 2.0)           # 12 m/s^2 forward: pitch beyond 0.6 rad
    v = bench.judge(m, ENV, t, S)
    assert not v.feasible and "pitch" in v.why


def test_piecewise_constant_is_exact():
    us = [(1.0, 0.5), (-1.0, -0.5)]
    t, S = bench.piecewise_constant((0.0, 5.0, 0.0, 0.0), us, [1.0, 1.0])
    assert t[-1] == pytest.approx(2.0)
    np.testing.assert_allclose(S[-1, :4], [1.0, 5.5, 0.0, 0.0], atol=1e-12)
    assert bench.eq11_piecewise(us, [1.0, 1.0], 0.1) == pytest.approx(2.0 * (1 + 0.1 * 1.25))


def test_time_parametrisation_keeps_the_limits():
    s = np.linspace(0.0, math.pi, 400)
    P = np.column_stack([10.0 + 8.0 * np.cos(s), 7.0 + 5.0 * np.sin(s)])    # half an ellipse
    U, dt = bench.time_parametrise(P, ENV, 0.95 * ENV.rho_mps2)
    t, S = bench.piecewise_constant((P[0, 0], P[0, 1], 0.0, 0.0), U, dt)
    m = {"bounds": (-5.0, 45.0, 0.0, 15.0), "circles": [], "polygons": [],
         "start": (P[0, 0], P[0, 1], 0.0, 0.0), "goal": (P[-1, 0], P[-1, 1], 0.0, 0.0)}
    v = bench.judge(m, ENV, t, S)
    assert v.feasible, v.why
    assert v.goal_error < 0.05


@pytest.mark.parametrize("which", ["ompl-rrt", "ompl-rrtstar"])
def test_a_tiny_ompl_run_is_scored(which):
    pytest.importorskip("ompl")
    m = MAPS["open"]
    fn = bench.run_ompl_rrt if which == "ompl-rrt" else bench.run_ompl_rrtstar
    run = fn(m, ENV, 1.0, 0)
    assert run.nodes > 0
    out = bench.score(m, ENV, run, (1.0,))
    assert out["planner"] == which
    if which == "ompl-rrtstar":     # RRT* finds the open map at once; the control RRT may not in 1 s
        assert out["first_solution_s"] is not None and out["first_solution_s"] <= 1.0
        assert isinstance(out["cost_1s"], float) and out["cost_1s"] > 8.0
    if out["first_solution_s"] is not None:
        assert out["goal_error_1s"] <= bench.GOAL_TOL + 1e-9
