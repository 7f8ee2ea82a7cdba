"""The mission through the planner (autopilot/planning/mission_plan.py): legs as the mission
stepper walks them, the fence as the planner's world, the per-tick budget, a planned leg as a
trajectory source, and the commander holding until its leg is planned."""
import math

import numpy as np
import pytest

from autopilot import params as P
from autopilot.commander import mission as MI
from autopilot.commander.commander import Commander
from autopilot.planning import mission_plan as MP
from tandem_common.modes import HOLD, MISSION


def item(seq, command, x=None, z=None, params=(0.0, 0.0, 0.0, 0.0)):
    raw = MI.RawItem(seq, 6, command, 0, 1, tuple(params), 0.0, 0.0, 0.0)
    return MI.Item(raw, x, z)


def fence_circle(seq, x, z, r, inclusion=False):
    return item(seq, MI.FENCE_CIRCLE_IN if inclusion else MI.FENCE_CIRCLE_EX, x, z, (r, 0, 0, 0))


def fence_polygon(seq0, vertices, inclusion=False):
    cmd = MI.FENCE_POLY_IN if inclusion else MI.FENCE_POLY_EX
    return [item(seq0 + i, cmd, x, z, (len(vertices), 0, 0, 0)) for i, (x, z) in enumerate(vertices)]


MISSION_ITEMS = [item(0, MI.NAV_TAKEOFF, None, 5.0), item(1, MI.DO_CHANGE_SPEED, params=(0, 1.5, 0, 0)),
                 item(2, MI.NAV_WAYPOINT, 15.0, 8.0), item(3, MI.NAV_DELAY, params=(2.0, 0, 0, 0)),
                 item(4, MI.NAV_WAYPOINT, 30.0, 4.0), item(5, MI.NAV_LAND, 40.0)]


def test_legs_follow_the_stepper_through_speed_changes_delays_and_land():
    p = P.ParamStore()
    legs = MP.mission_legs(MISSION_ITEMS, 0, 0.0, 0.0, p)
    assert [(lg.index, lg.x0_m, lg.z0_m, lg.x1_m, lg.z1_m) for lg in legs] == [
        (0, 0.0, 0.0, 0.0, 5.0), (2, 0.0, 5.0, 15.0, 8.0), (4, 15.0, 8.0, 30.0, 4.0), (5, 30.0, 4.0, 40.0, 4.0)]
    assert legs[0].vz_max_mps == min(p["PLN_VZ_MAX_MPS"], p["NAV_TKO_SPEED"])
    assert legs[1].v_max_mps == min(p["PLN_V_MAX_MPS"], 1.5)          # DO_CHANGE_SPEED 1.5 m/s
    resumed = MP.mission_legs(MISSION_ITEMS, 4, 16.0, 8.0, p)
    assert [lg.index for lg in resumed] == [4, 5] and (resumed[0].x0_m, resumed[0].z0_m) == (16.0, 8.0)
    rtl = [item(0, MI.NAV_TAKEOFF, None, 5.0), item(1, MI.NAV_RTL), item(2, MI.NAV_WAYPOINT, 9.0, 9.0)]
    assert [lg.index for lg in MP.mission_legs(rtl, 0, 0.0, 0.0, p)] == [0]   # RTL ends the planned part


def test_fence_items_group_into_circles_polygons_and_the_boundary():
    items = [fence_circle(0, 8.0, 5.0, 2.0), *fence_polygon(1, [(10, 0), (12, 0), (12, 6)]),
             fence_circle(4, 20.0, 10.0, 40.0, inclusion=True)]
    sh = MP.fence_shapes(items)
    assert sh.circles == ((8.0, 5.0, 2.0),)
    assert sh.polygons == (((10, 0), (12, 0), (12, 6)),)
    assert sh.boundary == (20.0, 10.0, 40.0)


def test_a_waypoint_inside_an_obstacle_is_named_before_any_planning():
    p = P.ParamStore()
    items = [item(0, MI.NAV_TAKEOFF, None, 5.0), item(1, MI.NAV_WAYPOINT, 8.0, 5.5)]
    why = MP.check_mission(items, 0, 0.0, 0.0, [fence_circle(0, 8.0, 5.0, 2.0)], p)
    assert why is not None and why.startswith("leg 2 (to item 1 at x = 8.0 m, z = 5.5 m)") and "goal" in why
    assert MP.check_mission(items, 0, 0.0, 0.0, [fence_circle(0, 8.0, 12.0, 2.0)], p) is None


def test_planning_spends_at_most_the_tick_budget_and_is_deterministic():
    p = P.ParamStore({"PLN_ITER": 60})
    fence = [fence_circle(0, 8.0, 5.0, 2.0)]
    items = [item(0, MI.NAV_TAKEOFF, None, 5.0), item(1, MI.NAV_WAYPOINT, 15.0, 6.0)]

    def run():
        mp = MP.MissionPlan.for_mission(items, 0, 0.0, 0.0, fence, p)
        steps = 0
        while not mp.finished:
            before = sum(lp.planner.iterations for lp in mp.legs if lp.planner is not None)
            mp.step(7)
            after = sum(lp.planner.iterations for lp in mp.legs if lp.planner is not None)
            assert after - before <= 7
            steps += 1
        return mp, steps
    a, steps = run()
    b, _ = run()
    assert steps >= 2 * 60 // 7
    assert [k for k, _, _ in a.events()] == ["planned", "planned"]
    for la, lb in zip(a.legs, b.legs):
        t = np.linspace(0.0, la.plan.duration_s, 200)
        assert np.array_equal(np.array(la.plan.sample(t)), np.array(lb.plan.sample(t)))


def test_a_planned_leg_is_a_trajectory_source_that_ends_at_rest_on_its_goal():
    p = P.ParamStore({"PLN_ITER": 40})
    items = [item(0, MI.NAV_TAKEOFF, None, 5.0), item(1, MI.NAV_WAYPOINT, 12.0, 6.0)]
    mp = MP.MissionPlan.for_mission(items, 0, 0.0, 0.0, [], p)
    mp.step(1000)
    plan = mp.legs[1].plan
    src = MP.PlannedLeg(plan, 100.0)
    assert src.t_end_s == pytest.approx(100.0 + plan.duration_s) and (src.x1_m, src.z1_m) == pytest.approx((12.0, 6.0))
    for t in np.linspace(0.0, plan.duration_s, 37)[:-1]:       # (from its end on: the goal, at rest)
        r = src.sample(100.0 + t)
        want = plan.sample(t)
        assert (r.x_d_m, r.z_d_m, r.xd_d_mps, r.zd_d_mps, r.xdd_d_mps2, r.zdd_d_mps2) == pytest.approx(
            tuple(float(v) for v in want), abs=1e-9)
    end = src.sample(src.t_end_s + 5.0)
    assert (end.x_d_m, end.z_d_m, end.xd_d_mps, end.zd_d_mps) == pytest.approx((12.0, 6.0, 0.0, 0.0))
    start = src.sample(50.0)                                  # before its start: its first point
    assert (start.x_d_m, start.z_d_m) == pytest.approx((0.0, 5.0))


def test_the_commander_holds_until_the_leg_is_planned_then_flies_it():
    p = P.ParamStore({"PLN_ITER": 50, "PLN_ITER_TICK": 10})
    c = Commander(p)
    c.set_mission([item(0, MI.NAV_WAYPOINT, 10.0, 5.0)])
    c.fence = [fence_circle(0, 5.0, 5.0, 1.5)]
    c.arm(0.0)
    c.start_mission(0.0, 0.0, 5.0)
    assert c.mode == MISSION and c._phase == "plan"
    t, ticks = 0.0, 0
    while c._phase == "plan":
        r = c.step(t, 0.0, 5.0, 0.0)
        assert (r.x_d_m, r.z_d_m, r.xd_d_mps) == (0.0, 5.0, 0.0)      # holding
        t += 0.004
        ticks += 1
    assert ticks == 5                                                   # 50 iterations, 10 a tick
    assert isinstance(c.source, MP.PlannedLeg)
    ev = [e for e in c.events if e.kind == "plan"]
    assert ev[-1].fields["state"] == "planned" and ev[-1].fields["leg"] == 1 and len(ev[-1].fields["path_xz"]) > 2


def test_a_leg_without_a_plan_stops_the_mission_and_holds():
    p = P.ParamStore({"PLN_ITER": 30, "PLN_ITER_TICK": 30})
    c = Commander(p)
    c.set_mission([item(0, MI.NAV_WAYPOINT, 10.0, 5.0)])
    # a wall across the whole sampling box: no plan can exist
    c.fence = fence_polygon(0, [(4.0, -50.0), (6.0, -50.0), (6.0, 50.0), (4.0, 50.0)]) + [
        fence_circle(4, 5.0, 5.0, 20.0, inclusion=True)]
    c.arm(0.0)
    c.start_mission(0.0, 0.0, 5.0)
    for k in range(3):
        c.step(0.004 * k, 0.0, 5.0, 0.0)
    assert c.mode == HOLD and c.mission_state == "ready"
    failed = [e for e in c.events if e.kind == "plan" and e.fields.get("state") == "failed"]
    assert len(failed) == 1 and "leg 1 (to item 0" in failed[0].text and "no feasible plan" in failed[0].text


def test_without_the_planner_missions_fly_minimum_jerk_segments():
    from autopilot.planning.reference import MinJerk
    c = Commander(P.ParamStore({"PLN_ENABLE": 0}))
    c.set_mission([item(0, MI.NAV_WAYPOINT, 10.0, 5.0)])
    c.arm(0.0)
    c.start_mission(0.0, 0.0, 5.0)
    assert isinstance(c.source, MinJerk)
    assert math.isclose(c.source.x1_m, 10.0)


def test_a_mission_is_planned_ahead_on_upload_and_flown_at_once_from_there():
    p = P.ParamStore({"PLN_ITER": 30, "PLN_ITER_TICK": 10})
    c = Commander(p)
    c.fence = [fence_circle(0, 5.0, 5.0, 1.5)]
    c.set_mission([item(0, MI.NAV_TAKEOFF, None, 5.0), item(1, MI.NAV_WAYPOINT, 10.0, 5.0)])
    for k in range(6):                                    # on the ground, disarmed: planning goes on
        c.step(0.004 * k, 0.0, 0.0, 0.0)
    assert c._mplan.finished
    plans = [e for e in c.events if e.kind == "plan"]
    assert [e.fields["state"] for e in plans] == ["planned", "planned"]
    c.arm(0.1)
    c.start_mission(0.1, 0.2, 0.0)                        # within NAV_ACC_RAD of where it was planned
    assert isinstance(c.source, MP.PlannedLeg)            # no wait
    assert len([e for e in c.events if e.kind == "plan"]) == 2   # nothing planned again


def test_a_mission_planned_ahead_without_a_plan_is_refused_at_start_with_the_leg_and_why():
    from autopilot import messages as M
    p = P.ParamStore({"PLN_ITER": 200, "PLN_ITER_TICK": 50})
    c = Commander(p)
    # a wall from the ground to above the inclusion boundary: no way round
    c.fence = fence_polygon(0, [(4.0, -50.0), (6.0, -50.0), (6.0, 50.0), (4.0, 50.0)]) + [
        fence_circle(4, 5.0, 5.0, 20.0, inclusion=True)]
    c.set_mission([item(0, MI.NAV_TAKEOFF, None, 5.0), item(1, MI.NAV_WAYPOINT, 10.0, 5.0)])
    for k in range(9):
        c.step(0.004 * k, 0.0, 0.0, 0.0)
    assert c._plan_failure is not None and "leg 2 (to item 1" in c._plan_failure
    c.arm(0.1)

    class St:       # the status fields the check reads
        airborne = False
        state = type("S", (), {"x_m": 0.0, "z_m": 0.0})()
    v = c.check(M.MissionStart(), St(), [])
    assert not v.accepted and "mission start refused: mission leg 2 (to item 1" in v.text and "no feasible plan" in v.text
