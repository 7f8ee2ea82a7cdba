"""Issue 14, "GPS back: no jump", in every mode with a position reference (not only under a hold):
a GPS glitch during a mission leg (the estimator resets to the glitched fixes after a run of
rejections, and back to the true ones when the glitch ends: two jumps of the estimate), and the fix
back after an outage during a landing. Flown in lockstep (harness.py)."""
import math
from dataclasses import replace

import pytest

from tandem_common.events import EventKind
from tandem_common.modes import Mode

import harness

MISSION = "tests/data/obstacle-mission.toml"    # take off to 3 m, on to (6, 4), land there


def _glitch(t0_s, t1_s, dx_m):
    """The GPS fixes put ``dx_m`` north (the plane's x) from ``t0_s`` to ``t1_s``."""
    def tamper(frame):
        if frame.gps and t0_s <= frame.t_us / 1e6 < t1_s:
            return replace(frame, gps=replace(frame.gps, lat_deg=frame.gps.lat_deg + math.degrees(dx_m / 6378137.0)))
        return frame
    return tamper


def _peak_acceleration(records, window_s=0.2):
    """The truth's largest mean acceleration over ``window_s`` (m/s^2, x-z)."""
    w = max(1, round(window_s / (records[1]["t_s"] - records[0]["t_s"])))
    return max(math.hypot(b["truth"][3] - a["truth"][3], b["truth"][4] - a["truth"][4]) / (b["t_s"] - a["t_s"])
               for a, b in zip(records, records[w:]))


@pytest.mark.parametrize("planner, t0_s", [(0, 6.2), (1, 7.0)])
def test_a_gps_glitch_in_a_mission_leg_moves_the_reference_with_the_estimate_and_the_leg_goes_on(planner, t0_s):
    """Wind 1, the leg from (0, 3) to (6, 4) at 3 m/s (a minimum-jerk segment, or the planner's
    leg), the fixes 2.5 m off for 3 s from early in the leg: the estimator resets to them 0.4 s
    later (2.2 m; 2.8 m on the planned leg) and back when the glitch ends (2.9 m; 2.4 m). Each
    time the reference moves with the estimate and the move is blended out (the tracking error
    does not step), and the leg flies on to its goal: after the second jump no overshoot past it
    (under 0.3 m), the peak acceleration under 4 m/s^2 (3.0; 3.3), the pitch under 0.5 rad (0.21;
    0.42), the mission completed at (6, 0). Before, the leg's reference stayed where it was and
    the vehicle chased the step: 7.6 and 6.8 m/s^2, 1.3 and 1.7 m past the goal, pitch 0.70 and
    0.76 rad."""
    f = harness.fly(MISSION, 0, 30.0, sets=("wind.intensity=1",), params=(f"PLN_ENABLE={planner}",),
                    ground_station=True, tamper=_glitch(t0_s, t0_s + 3.0, 2.5), record_every=1)
    fs = [e for e in f.events if e.kind == EventKind.FAILSAFE]
    assert [(e.fields["trigger"], e.fields["action"], e.fields["mode"]) for e in fs] == [
        ("position_jump", "rejoin", "MISSION")] * 2, [e.text for e in fs]
    assert all(e.fields["jump_m"] > 2.0 for e in fs)
    assert not f.sim.crashed
    recs = f.records
    for e in fs:          # the reference starts where the estimate now is: no step to chase
        r = next(r for r in recs if r["t_s"] >= e.t_s - 1e-9)
        assert math.dist(r["ref"], r["flown"][:2]) < 1e-6, (e.t_s, r["ref"], r["flown"])
    after = [r for r in recs if r["t_s"] >= fs[1].t_s]
    assert max(r["truth"][0] for r in after) < 6.0 + 0.3             # no overshoot past the goal
    soon = [r for r in after if r["t_s"] < fs[1].t_s + 6.0]          # (the touch-down comes later)
    assert _peak_acceleration(soon) < 4.0, _peak_acceleration(soon)
    assert max(abs(r["truth"][2]) for r in soon) < 0.5
    reached = sorted(int(e.fields["seq"]) for e in f.events if e.kind == EventKind.ITEM_REACHED)
    assert reached == [0, 1, 2]
    assert abs(recs[-1]["truth"][0] - 6.0) < 0.5 and recs[-1]["truth"][1] < 0.05


def test_gps_back_during_a_landing_brakes_and_lands_where_the_vehicle_is_without_a_reference_step():
    """GPS lost at 12 s in the 5 m hover in wind 1, the landing begun 4 s later (COM_GPSL_LAND_T),
    the fixes back at 19.5 s in the descent move the estimate 1.1 m. The landing's reference goes
    on from the estimate and its velocity: no step in the reference's velocity against the
    vehicle's (before, the landing was anchored again at rest: a 0.7 m/s step, the descent's
    rate), braking horizontally, and it lands within 1 m of where it was when the fixes came back."""
    seen = []

    def script(t_s, vehicle):
        last = vehicle._ap.last
        if last is not None and last.reference is not None and last.state is not None and 19.3 <= t_s <= 19.8:
            r, s = last.reference, last.state
            seen.append((t_s, r.xd_d_mps - s.xd_mps, r.zd_d_mps - s.zd_mps))

    def no_gps(frame):
        return replace(frame, gps=None) if 12.0 <= frame.t_us / 1e6 < 19.5 else frame

    f = harness.fly("hover", 0, 30.0, sets=("wind.intensity=1", "start.land_at_s=100"), params=("COM_GPSL_LAND_T=4",),
                    tamper=no_gps, script=script, record_every=1)
    fs = [e for e in f.events if e.kind == EventKind.FAILSAFE]
    assert [(e.fields["trigger"], e.fields["action"]) for e in fs] == [
        ("gps_lost", "hold"), ("gps_lost", "land"), ("gps_regained", "rejoin")], [e.text for e in fs]
    assert fs[2].fields["mode"] == "LAND" and fs[2].fields["jump_m"] > 1.0
    steps = [math.dist(a[1:], b[1:]) for a, b in zip(seen, seen[1:])]
    assert max(steps) < 0.2, max(steps)                           # the velocity error does not step
    back = next(r for r in f.records if r["t_s"] >= 19.5)
    assert not f.sim.crashed and any(e.kind == EventKind.LANDED for e in f.events)
    assert abs(f.records[-1]["truth"][0] - back["truth"][0]) < 1.0 and f.records[-1]["truth"][1] < 0.05
    assert f.autopilot.status.mode in (Mode.LANDED, Mode.STANDBY)
