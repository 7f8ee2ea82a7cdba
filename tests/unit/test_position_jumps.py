"""The reference after a jump of the position estimate (a GPS reset), per mode (``Commander.rejoin``;
issue 14, "GPS back: no jump"), and the trajectory sources it builds (``Shifted``,
``BrakingDescent``)."""
import math

import pytest

from autopilot import params as P
from autopilot.commander import mission as MI
from autopilot.commander.commander import (HOLD, LAND, MISSION, OFFBOARD, REFERENCE, REJOIN_BACK_MPS2,
                                           REJOIN_BRAKE_MPS2, RTL, TAKEOFF, Commander, StartPlan)
from autopilot.messages import OffboardSetpoint
from autopilot.planning.reference import BrakingDescent, MinJerk, PaperCircle, Rejoin, Shifted

H = 1e-5


def _derivatives_consistent(src, ts, tol=1e-4):
    for t in ts:
        m, lo, hi = src.sample(t), src.sample(t - H), src.sample(t + H)
        for p, v in (("x_d_m", "xd_d_mps"), ("xd_d_mps", "xdd_d_mps2"), ("xdd_d_mps2", "xddd_d_mps3"),
                     ("z_d_m", "zd_d_mps"), ("zd_d_mps", "zdd_d_mps2")):
            assert (getattr(hi, p) - getattr(lo, p)) / (2 * H) == pytest.approx(getattr(m, v), abs=tol), (t, p)


def _xz(r):
    return r.x_d_m, r.z_d_m, r.xd_d_mps, r.zd_d_mps


def test_shifted_moves_the_source_with_the_jump_and_blends_the_move_out_within_its_acceleration():
    leg = MinJerk.for_speed(0.0, 3.0, 6.0, 4.0, 5.0, 3.0)
    s = Shifted.for_limits(leg, -2.0, 0.5, 0.8, -0.3, 6.0, REJOIN_BACK_MPS2, REJOIN_BRAKE_MPS2)
    a, b = s.sample(6.0), leg.sample(6.0)
    assert _xz(a) == pytest.approx((b.x_d_m - 2.0, b.z_d_m + 0.5, b.xd_d_mps + 0.8, b.zd_d_mps - 0.3))
    assert (a.xdd_d_mps2, a.zdd_d_mps2) == pytest.approx((b.xdd_d_mps2, b.zdd_d_mps2))
    assert s.sample(6.0 + s.T_s) == leg.sample(6.0 + s.T_s) and s.sample(20.0) == leg.sample(20.0)
    assert (s.x1_m, s.z1_m, s.t_end_s) == (6.0, 4.0, max(leg.t_end_s, 6.0 + s.T_s))
    added = [math.hypot(s.sample(t).xdd_d_mps2 - leg.sample(t).xdd_d_mps2, s.sample(t).zdd_d_mps2 - leg.sample(t).zdd_d_mps2)
             for t in (6.0 + k * 0.01 for k in range(int(s.T_s / 0.01) + 1))]
    assert max(added) <= REJOIN_BACK_MPS2 + REJOIN_BRAKE_MPS2 + 1e-9
    _derivatives_consistent(s, (6.2, 7.0, 8.1, 6.0 + s.T_s - 0.1))


def test_braking_descent_starts_with_the_vehicles_velocity_and_lands_where_the_braking_stops():
    d = BrakingDescent.for_limits(3.0, 4.0, 1.5, 0.4, 10.0, 0.7, REJOIN_BRAKE_MPS2)
    assert _xz(d.sample(10.0)) == pytest.approx((3.0, 4.0, 1.5, 0.4))
    assert d.x_m == pytest.approx(3.0 + 0.5 * 1.5 * d.T_brake_s)
    late = d.sample(10.0 + max(d.T_brake_s, d.ease_s) + 1.0)
    assert (late.x_d_m, late.xd_d_mps, late.zd_d_mps) == pytest.approx((d.x_m, 0.0, -0.7))
    acc = [math.hypot(r.xdd_d_mps2, r.zdd_d_mps2) for r in (d.sample(10.0 + k * 0.01) for k in range(400))]
    assert max(acc) <= REJOIN_BRAKE_MPS2 * math.sqrt(2) + 1e-9
    assert max(abs(d.sample(10.0 + k * 0.01).xdd_d_mps2) for k in range(400)) <= REJOIN_BRAKE_MPS2 + 1e-9
    _derivatives_consistent(d, (10.3, 10.9, 11.5, 13.0))


def _commander(**params):
    return Commander(P.ParamStore({"PLN_ENABLE": 0, **params}), StartPlan())


def _jump(c, t, est, delta, dv=(0.3, -0.2)):
    """The estimate jumps by ``delta`` and its velocity by ``dv`` at ``t`` (the vehicle at ``est``
    before, at the reference's velocity): the reference starts where the estimate now is, with
    its velocity and the source's acceleration."""
    before = c.source.sample(t)
    x, z, xd, zd = est[0] + delta[0], est[1] + delta[1], before.xd_d_mps + dv[0], before.zd_d_mps + dv[1]
    goal = c.rejoin(t, x, z, xd, zd)
    after = c.source.sample(t)
    assert _xz(after) == pytest.approx((x, z, xd, zd))
    assert (after.xdd_d_mps2, after.zdd_d_mps2) == pytest.approx((before.xdd_d_mps2, before.zdd_d_mps2))
    return goal


@pytest.mark.parametrize("mode", ["takeoff", "rtl"])
def test_a_jump_in_a_take_off_or_a_return_moves_the_reference_and_keeps_the_goal(mode):
    c = _commander()
    c.arm(0.0)
    if mode == "takeoff":
        c.takeoff(0.0, 0.0, 0.0, 5.0)
        goal_want, m = (0.0, 5.0), TAKEOFF
    else:
        c.hold(0.0, 10.0, 6.0)
        c.rtl(0.0, 10.0, 6.0)
        goal_want, m = (0.0, max(6.0, c.params["NAV_RTL_ALT"])), RTL
    t = 1.5
    goal = _jump(c, t, (c.source.sample(t).x_d_m, c.source.sample(t).z_d_m), (1.5, -0.3))
    assert goal == pytest.approx(goal_want) and c.mode == m and isinstance(c.source, Shifted)
    end = c.source.sample(c.source.t_end_s)
    assert (end.x_d_m, end.z_d_m) == pytest.approx(goal_want)
    t = 1.5
    while c.mode == m and t < 60.0:          # the vehicle on its reference: the mode ends as it would
        t = round(t + 0.01, 6)
        r = c.source.sample(t)
        c.step(t, r.x_d_m, r.z_d_m, r.zd_d_mps)
    assert c.mode == (HOLD if mode == "takeoff" else LAND)


def _mission_item(seq, command, x, z, params=(0.0, 0.0, 0.0, 0.0)):
    return MI.Item(MI.RawItem(seq, MI.F_LOCAL_NED, command, 0, 1, params, x or 0.0, 0.0, -(z or 0.0)), x, z)


def test_a_jump_on_a_mission_leg_moves_the_reference_and_the_leg_ends_at_its_waypoint():
    c = _commander()
    c.arm(0.0)
    c.hold(0.0, 0.0, 3.0)
    c.set_mission([_mission_item(0, MI.NAV_WAYPOINT, 6.0, 4.0, (2.0, 0.5, 0.0, 0.0)),
                   _mission_item(1, MI.NAV_WAYPOINT, 6.0, 6.0, (0.0, 0.5, 0.0, 0.0))])
    c.start_mission(0.0, 0.0, 3.0)
    t = 1.0
    c.step(t, *(lambda r: (r.x_d_m, r.z_d_m, r.zd_d_mps))(c.source.sample(t)))
    goal = _jump(c, t, (c.source.sample(t).x_d_m, c.source.sample(t).z_d_m), (-2.0, 0.4))
    assert goal == (6.0, 4.0) and c.mode == MISSION and isinstance(c.source, Shifted)
    while c.reached == [] and t < 30.0:
        t = round(t + 0.01, 6)
        r = c.source.sample(t)
        c.step(t, r.x_d_m, r.z_d_m, r.zd_d_mps)
    assert [s for _, s in c.reached] == [0] and (c.source.x_m, c.source.z_m) == (6.0, 4.0)
    # a jump at the waypoint (its hold): back to it the same way, and the next leg waits for that
    assert c.mode == MISSION
    goal = _jump(c, t, (6.0, 4.0), (0.0, 1.2))
    assert goal == (6.0, 4.0) and isinstance(c.source, Shifted)
    assert not c._settled(t + 0.5) and c._settled(c.source.t_end_s)
    t_hold_end, t_back = c._hold_until, c.source.t_end_s
    assert t_back > t_hold_end                 # the blend outlasts the hold time: the next leg waits for it
    while c.mission_index == 1 and c._phase == "hold" and t < 30.0:
        t = round(t + 0.01, 6)
        r = c.source.sample(t)
        c.step(t, r.x_d_m, r.z_d_m, r.zd_d_mps)
    assert t >= t_back and isinstance(c.source, MinJerk) and (c.source.x0_m, c.source.z0_m) == pytest.approx((6.0, 4.0))


def test_a_jump_in_a_landing_brakes_from_the_estimate_and_lands_where_that_stops():
    c = _commander(NAV_LAND_SPEED=0.7)
    c.arm(0.0)
    c.land(0.0, 2.0, 5.0)
    goal = c.rejoin(2.0, 3.2, 4.1, 0.8, -0.6)
    assert c.mode == LAND
    assert _xz(c.source.sample(2.0)) == pytest.approx((3.2, 4.1, 0.8, -0.6))   # from the estimate
    assert goal[0] == pytest.approx(3.2 + 0.5 * 0.8 * c.source.descent.T_brake_s) and goal[0] < 3.2 + 0.8 ** 2
    t, landed = 2.0, None
    while t < 30.0 and landed is None:
        t = round(t + 0.01, 6)
        r = c.source.sample(t)
        z = max(r.z_d_m, 0.0)
        c.step(t, r.x_d_m, z, 0.0 if z == 0.0 else r.zd_d_mps)
        if c.mode != LAND:
            landed = r.x_d_m
    assert landed == pytest.approx(goal[0])


def test_a_jump_in_a_hold_rejoins_it_and_the_built_in_reference_and_offboard_are_left_alone():
    c = _commander()
    c.arm(0.0)
    c.hold(0.0, 1.0, 5.0)
    assert c.rejoin(1.0, 3.5, 5.0, 0.4, 0.0) == (1.0, 5.0) and isinstance(c.source, Rejoin)
    c.source = PaperCircle(t0_s=0.0)
    c.mode = REFERENCE
    assert c.rejoin(2.0, 3.0, 15.0, 0.0, 0.0) is None and isinstance(c.source, PaperCircle)
    sp = OffboardSetpoint(x_m=4.0, z_m=6.0)
    c.offboard(3.0, sp)
    assert c.mode == OFFBOARD and c.rejoin(3.0, 6.0, 6.0, 0.0, 0.0) is None and c.source is sp
