"""Replanning with the adaptive loops' estimates (PLN_REPLAN_EST, planning/mission_plan.py and
commander/executor.py): when a change of the estimate starts a replan and when it does not, the
limits an estimated vehicle plans with, the old plan kept when a replan fails or is not ready,
and the estimate reaching the commander through messages.PlantEstimate."""
import math

import numpy as np
import pytest

from autopilot import params as P
from autopilot.commander import mission as MI
from autopilot.commander.commander import Commander
from autopilot.messages import PlantEstimate
from autopilot.planning import mission_plan as MP
from tandem_common.modes import MISSION


def item(seq, command, x=None, z=None, params=(0.0, 0.0, 0.0, 0.0)):
    return MI.Item(MI.RawItem(seq, 6, command, 0, 1, tuple(params), 0.0, 0.0, 0.0), x, z)


def fence_circle(seq, x, z, r):
    return item(seq, MI.FENCE_CIRCLE_EX, x, z, (r, 0, 0, 0))

NOMINAL = MP.PlanVehicle.nominal(P.ParamStore())        # (m + m_p)/c_t = 5 kg with the defaults


def estimate(scale_out: float, scale_in: float = 1.0) -> PlantEstimate:
    return PlantEstimate((NOMINAL.a_out1 * scale_out, 1.0), (NOMINAL.a_in[0] * scale_in, NOMINAL.a_in[1] * scale_in))


def test_the_change_that_starts_a_replan_is_relative_and_beyond_the_tolerance():
    assert NOMINAL.a_out1 == 5.0 and not NOMINAL.estimated
    est = MP.PlanVehicle.from_estimate
    assert MP.replan_change(NOMINAL, est((5.45, 1.0), NOMINAL.a_in), 0.1, 0) is None         # +9 %
    assert MP.replan_change(NOMINAL, est((4.55, 1.0), NOMINAL.a_in), 0.1, 0) is None         # -9 %
    assert MP.replan_change(NOMINAL, est((5.55, 1.0), NOMINAL.a_in), 0.1, 0) == pytest.approx(0.11)
    assert MP.replan_change(NOMINAL, est((4.45, 1.0), NOMINAL.a_in), 0.1, 0) == pytest.approx(-0.11)
    assert MP.replan_change(NOMINAL, est((5.55, 1.0), NOMINAL.a_in), 0.2, 0) is None         # its tolerance
    # the double integrator's plans do not depend on the inner loop's estimate; the hover model's do
    inner = est((5.0, 1.0), (NOMINAL.a_in[0] * 2.0, NOMINAL.a_in[1]))
    assert MP.replan_change(NOMINAL, inner, 0.1, 0) is None
    assert MP.replan_change(NOMINAL, inner, 0.1, 1) == pytest.approx(1.0)
    for bad in ((math.nan, 1.0), (-1.0, 1.0), (0.0, 1.0)):                                     # never from nonsense
        assert MP.replan_change(NOMINAL, est(bad, NOMINAL.a_in), 0.1, 0) is None


def test_an_estimated_vehicle_plans_with_the_thrust_limits_of_its_mass_per_c_t():
    p = P.ParamStore({"VEH_CT": 0.8})
    leg = MP.Leg(0, 0, 0.0, 5.0, 10.0, 5.0, 2.0, 1.0)
    nominal = MP.leg_world(MP.FenceShapes(), leg, p).limits
    heavy = MP.leg_world(MP.FenceShapes(), leg, p, MP.PlanVehicle(15.0, (1.0, -5.0), True)).limits
    assert nominal.mass_kg == p["VEH_MASS"] + p["VEH_PAY_MASS"]
    assert heavy.mass_kg == pytest.approx(15.0 * 0.8) and (heavy.f_min_n, heavy.f_max_n) == (nominal.f_min_n, nominal.f_max_n)
    # hover: (m+m_p) g within F_max at the nominal, no longer at 15 kg/0.8 with the rotors' 2 c_t T_max (1 - margin)
    assert nominal.accel_ok(0.0, 0.0) and not heavy.accel_ok(0.0, 0.0) and heavy.accel_ok(0.0, -1.0)
    # the hover model from the estimates: I_yy = a_in1 VEH_CT, the payload's pitch term -a_in2/a_in1
    p1 = P.ParamStore({"PLN_MODEL": 1})
    m_nom = MP.model_from_params(p1)
    m_est = MP.model_from_params(p1, MP.PlanVehicle.from_estimate((NOMINAL.a_out1, 1.0), NOMINAL.a_in))
    assert np.allclose(m_est.A, m_nom.A, rtol=1e-12) and np.allclose(m_est.B, m_nom.B, rtol=1e-12)


def flying(params: dict, items=None, fence=None) -> Commander:
    """A commander in MISSION, in the air at (0, 5), with its legs planned and its first leg flying."""
    p = P.ParamStore({"PLN_ITER": 40, "PLN_ITER_TICK": 20, "PLN_REPLAN_EST": 1, **params})
    c = Commander(p)
    c.fence = fence if fence is not None else [fence_circle(0, 6.0, 5.0, 1.0)]
    c.set_mission(items or [item(0, MI.NAV_WAYPOINT, 10.0, 5.0), item(1, MI.NAV_WAYPOINT, 20.0, 7.0),
                            item(2, MI.NAV_WAYPOINT, 30.0, 5.0)])
    c.arm(0.0)
    c.start_mission(0.0, 0.0, 5.0)
    t = 0.0
    while not c._mplan.finished:
        c.step(t, 0.0, 5.0, 0.0)
        t += 0.004
    assert c.mode == MISSION and c._phase == "fly" and c.mission_index == 0
    c.t = t
    return c


def ticks(c: Commander, n: int, est, x=1.0, z=5.0) -> None:
    for _ in range(n):
        c.step(c.t, x, z, 0.0, est)
        c.t += 0.004


def plan_events(c: Commander, state=None) -> list:
    return [e for e in c.events if e.kind == "plan" and (state is None or e.fields["state"] == state)]


def test_an_estimate_beyond_the_tolerance_replans_the_legs_not_yet_flown_and_below_it_does_not():
    c = flying({})
    before = len(plan_events(c))
    ticks(c, 20, estimate(1.08))                       # 8 %: within PLN_REPLAN_TOL 0.1
    ticks(c, 20, estimate(1.0, 3.0))                   # the inner loop's estimate: not in the plan
    assert len(plan_events(c)) == before and c._mplan.vehicle is not None and not c._mplan.vehicle.estimated
    old = [lp.plan for lp in c._mplan.legs]
    ticks(c, 1, estimate(1.3))                         # 30 %: the legs after the one flown, planned again
    ev = plan_events(c, "replan")
    assert len(ev) == 1 and ev[0].fields["legs"] == [2, 3] and ev[0].fields["reason"] == "estimate"
    assert ev[0].fields["change"] == pytest.approx(0.3) and ev[0].fields["a_out_used"] == 5.0
    assert ev[0].text == ("replanning legs 2-3: the estimate (m+m_p)/c_t = 6.50 kg against 5.00 kg planned "
                          "(+30 %, PLN_REPLAN_TOL 0.1)")
    assert c._mplan.legs[0].plan is old[0]             # the leg being flown keeps its plan
    ticks(c, 10, estimate(1.3))                        # 40 iterations a leg, 20 a tick: both in 4 ticks
    done = plan_events(c, "replanned")
    assert [e.fields["leg"] for e in done] == [2, 3] and all(e.fields["a_out_used"] == 6.5 for e in done)
    assert all(len(e.fields["path_xz"]) > 2 for e in done) and "6.50 kg (estimated)" in done[0].text
    # from now on the estimate is measured against what the new plans used: 6.5 kg
    n = len(plan_events(c))
    ticks(c, 20, estimate(1.35))
    assert len(plan_events(c)) == n
    ticks(c, 1, estimate(1.0))                         # back to 5 kg: -23 % from 6.5
    assert plan_events(c, "replan")[-1].fields["legs"] == [2, 3]


def test_no_replan_when_it_is_off_on_the_ground_or_in_the_take_off():
    c = flying({"PLN_REPLAN_EST": 0})
    n = len(plan_events(c))
    ticks(c, 20, estimate(2.0))
    assert len(plan_events(c)) == n
    c = flying({})
    n = len(plan_events(c))
    ticks(c, 20, estimate(2.0), z=0.2)                 # not airborne
    ticks(c, 20, None)                                 # no adaptive law (PID, LQR): no estimate
    assert len(plan_events(c)) == n
    c = flying({}, items=[item(0, MI.NAV_TAKEOFF, None, 8.0), item(1, MI.NAV_WAYPOINT, 10.0, 8.0)], fence=[])
    n = len(plan_events(c))
    ticks(c, 20, estimate(2.0), x=0.0, z=6.0)         # climbing in the take-off leg (the loops still adapting)
    assert len(plan_events(c)) == n


def test_a_replan_that_fails_keeps_the_old_plan_and_says_so():
    c = flying({})
    old = c._mplan.legs[1].plan
    ticks(c, 5, estimate(3.0))                         # 15 kg per c_t: more than the rotors lift with the margin
    failed = plan_events(c, "replan_failed")
    assert [e.fields["leg"] for e in failed] == [2, 3]
    assert "replan failed (hovering takes 147 N, more than the thrust limit 136 N" in failed[0].text
    assert failed[0].text.endswith("keeping the old plan")
    assert c._mplan.legs[1].plan is old and c.mode == MISSION and c.mission_state == "active"


def test_a_leg_reached_before_its_replan_is_ready_flies_its_old_plan():
    c = flying({"PLN_ITER": 200, "PLN_ITER_TICK": 1})
    old = c._mplan.legs[1].plan
    ticks(c, 1, estimate(1.3))
    assert plan_events(c, "replan")
    c.t = c.source.t_end_s                             # the first leg's end, at its goal, a tick later
    ticks(c, 1, estimate(1.3), x=10.0)
    assert c.mission_index == 1
    dropped = plan_events(c, "replan_dropped")
    assert [e.fields["leg"] for e in dropped] == [2] and "flying the old plan" in dropped[0].text
    assert isinstance(c.source, MP.PlannedLeg) and c.source.plan is old
    ticks(c, 400, estimate(1.3), x=10.0)               # the leg after it is still replanned
    assert [e.fields["leg"] for e in plan_events(c, "replanned")] == [3]


def test_the_estimate_reaches_the_commander_from_the_core_through_the_typed_seam():
    from autopilot.core import Autopilot
    from autopilot.control.interface import VehicleState
    from autopilot.messages import SensorFrame
    ap = Autopilot(P.ParamStore(), feedback="truth", initial_state=(0.0, 5.0, 0.0, 0.0, 0.0))
    ap.commander.arm(0.0)
    ap.commander.hold(0.0, 0.0, 5.0)
    truth = VehicleState(0.0, 5.0, 0.0, 0.0, 0.0, 0.0)
    outs = []
    for k in range(3):
        outs.append(ap.tick(SensorFrame(4000 * (k + 1), 0.0, 0.0, 9.81, None, (), truth)).output.control)
        est = ap.commander.plant_estimate              # what this tick's commander got: the last tick's
        if k == 0:
            assert est is None
        else:
            assert isinstance(est, PlantEstimate)
            assert est.a_out == outs[k - 1].a_hat_out and est.a_in == outs[k - 1].a_hat_in
    assert outs[1].a_hat_out != outs[2].a_hat_out or outs[0].a_hat_out is not None
