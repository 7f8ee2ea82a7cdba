"""Guards on the values that reach the controller, flown in lockstep (harness.py): a sensor that
sends values no real sensor can measure is rejected and counted, and the hover holds."""
import math
from dataclasses import replace

import numpy as np
import pytest

from tandem_common.events import EventKind
from tandem_common.modes import Mode

import harness


def _imu_fault(t0_s, t1_s, **values):
    """The simulator's IMU sample replaced by ``values`` from ``t0_s`` to ``t1_s``."""
    def tamper(frame):
        if t0_s <= frame.t_us / 1e6 < t1_s:
            return replace(frame, imu=replace(frame.imu, **values))
        return frame
    return tamper


@pytest.mark.parametrize("values", [{"fx_mps2": 1e30}, {"fz_mps2": -1e30}, {"gyro_y_radps": 35.0},
                                    {"fx_mps2": math.nan, "gyro_y_radps": math.inf}])
def test_imu_values_out_of_the_sensors_range_are_rejected_and_the_hover_holds(values):
    """0.1 s of an accelerometer at 1e30 m/s^2 blew the estimate to 1e27 m and killed the process;
    a gyro at 35 rad/s (past a 2000 deg/s gyro's full scale) crashed the vehicle. Now each such
    sample is skipped, counted, reported once, and the hover at 5 m holds within 0.3 m."""
    f = harness.fly("hover", 0, 16.0, tamper=_imu_fault(12.0, 12.1, **values), record_every=5)
    ekf = f.autopilot.ekf.counters
    assert ekf.imu_out_of_range + ekf.imu_nonfinite == 25          # 0.1 s at 250 Hz
    assert not f.sim.crashed and f.autopilot.status.mode == Mode.HOLD
    hold = [r["truth"][1] for r in f.records if r["t_s"] >= 10.0]
    assert max(abs(z - 5.0) for z in hold) < 0.3
    faults = [e for e in f.events if e.kind == EventKind.FAULT]
    assert len(faults) == 1 and "IMU" in faults[0].text, [e.text for e in faults]


def test_after_controller_faults_the_fallback_levels_the_vehicle_and_lands_it():
    """The safe command after controller faults (level, hover thrust split evenly) tumbled the
    vehicle in 2.5 s: the payload makes pitch open-loop unstable. The fallback now holds the
    attitude from the gyro and the estimate and lets the vehicle down; the fault starts a landing.
    Here the controller's adaptive state turns NaN at 12 s in the hover at 5 m, and every later
    step faults (the core keeps the state it had before a fault)."""
    def script(t_s, vehicle):
        ap = vehicle._ap
        if t_s >= 12.0 and ap.ctl_state.a_out1 == ap.ctl_state.a_out1:
            ap.ctl_state = ap.ctl_state._replace(a_out1=math.nan, a_in1=math.nan)

    f = harness.fly("hover", 0, 30.0, script=script, record_every=5)
    assert f.autopilot.faults > 0
    assert not f.sim.crashed
    after = [r for r in f.records if r["t_s"] >= 12.0]
    assert max(abs(r["truth"][2]) for r in after) < 0.2                # level: pitch within 0.2 rad
    fs = [e for e in f.events if e.kind == EventKind.FAILSAFE]
    assert fs and fs[0].fields["trigger"] == "controller_fault" and fs[0].fields["action"] == "land"
    assert f.records[-1]["truth"][1] < 0.05 and not f.records[-1]["armed"]   # landed and disarmed


def _no_gps(t0_s, t1_s):
    def tamper(frame):
        return replace(frame, gps=None) if t0_s <= frame.t_us / 1e6 < t1_s else frame
    return tamper


def test_gps_lost_for_a_while_holds_on_the_imu_and_comes_back_without_a_jump():
    """GPS lost in a 5 m hover for 4 s: a failsafe that holds on the IMU and the barometer, then
    "GPS regained"; the vehicle stays within 1 m and does not jump when the fixes correct the
    estimate (the hold is anchored again where the vehicle is)."""
    f = harness.fly("hover", 0, 19.0, tamper=_no_gps(12.0, 16.0), record_every=5)
    fs = [e for e in f.events if e.kind == EventKind.FAILSAFE]
    assert [e.fields["trigger"] for e in fs] == ["gps_lost", "gps_regained"], [e.text for e in fs]
    assert 12.9 < fs[0].t_s < 13.2 and 16.0 <= fs[1].t_s < 16.3
    assert not f.sim.crashed and f.autopilot.status.mode == Mode.HOLD
    hold = [r for r in f.records if 12.0 <= r["t_s"]]
    assert max(math.hypot(r["truth"][0], r["truth"][1] - 5.0) for r in hold) < 1.0
    back = [r["truth"][0] for r in f.records if 16.0 <= r["t_s"] <= 17.0]
    assert max(back) - min(back) < 0.15                        # no jump after the return


def test_gps_back_after_a_drifted_outage_does_not_tumble_the_vehicle():
    """The soak's third GPS loss: the pitch estimate 0.13 rad off when the fixes stop (here put
    there at 12 s), 6 s without GPS: the vehicle flies off 21 m at up to 6.5 m/s, pitched to -1 rad,
    while the estimate holds. When the fixes came back the estimator rejected five of them before
    its reset, and the hold, anchored at the first fix ("GPS regained") on the old estimate, was
    then 20 m from the corrected one: the vehicle tumbled (pitch past 7 rad) and hit the ground.
    Now the first fix back resets the estimate on that tick, the hold is anchored on the corrected
    estimate, and the following fixes correct the pitch: the vehicle brakes and holds."""
    shifted = []

    def script(t_s, vehicle):
        if t_s >= 12.0 and not shifted:
            ekf = vehicle._ap.ekf
            ekf._kf.x[2] += 0.13
            ekf._hist_x[:, 2] += 0.13
            shifted.append(t_s)

    f = harness.fly("hover", 0, 20.0, tamper=_no_gps(12.0, 18.0), script=script, record_every=5)
    fs = [e for e in f.events if e.kind == EventKind.FAILSAFE]
    assert [e.fields["trigger"] for e in fs] == ["gps_lost", "gps_regained"], [e.text for e in fs]
    assert not f.sim.crashed and f.autopilot.status.mode == Mode.HOLD
    out = [r for r in f.records if 12.0 <= r["t_s"] < 18.0]
    assert max(r["truth"][0] for r in out) > 15.0              # the drift this test is about
    back = [r for r in f.records if r["t_s"] >= 18.0]
    # it brakes hard from 6.5 m/s (pitch up to 1.6 rad: the hold is a point, not a braking curve)
    assert max(abs(r["truth"][2]) for r in back) < 2.0, max(abs(r["truth"][2]) for r in back)
    assert min(r["truth"][1] for r in back) > 4.0
    c = f.autopilot.ekf.counters
    assert c.gps_resets == 1 and c.gps_rejected == 1, c


def _peak_acceleration(records, window_s=0.2):
    """The truth's largest mean acceleration over ``window_s`` (m/s^2, x-z)."""
    w = max(1, round(window_s / (records[1]["t_s"] - records[0]["t_s"])))
    return max(math.hypot(b["truth"][3] - a["truth"][3], b["truth"][4] - a["truth"][4]) / (b["t_s"] - a["t_s"])
               for a, b in zip(records, records[w:]))


def test_gps_back_after_a_drift_in_wind_brakes_and_comes_back_to_the_hold_without_a_spike():
    """Issue 14, "GPS back: no jump": 9 s without GPS in wind 1 at a 5 m hold, the vehicle drifts
    2.6 m on the IMU and the barometer. When the fixes return the estimate moves 2.5 m in one tick.
    The hold then becomes a braking curve from where the estimate puts the vehicle, with its
    velocity, and a smooth way back to the hold's point: no overshoot past it, no spike (the peak
    acceleration over 0.2 s stays under 3 m/s^2, the pitch under 0.35 rad), at the hold 4 s later.
    (Before, the hold was anchored again where the vehicle was when the fixes came back: it stayed
    2.5 m from its hold.)"""
    f = harness.fly("hover", 0, 31.0, sets=("wind.intensity=1", "start.land_at_s=100"),
                    tamper=_no_gps(12.0, 21.0), record_every=5)
    fs = [e for e in f.events if e.kind == EventKind.FAILSAFE]
    assert [e.fields["trigger"] for e in fs] == ["gps_lost", "gps_regained"], [e.text for e in fs]
    assert fs[1].fields["action"] == "rejoin" and fs[1].fields["jump_m"] > 2.0, fs[1]
    assert not f.sim.crashed and f.autopilot.status.mode == Mode.HOLD
    hold = [r for r in f.records if 10.0 <= r["t_s"] < 12.0]
    hx = sum(r["truth"][0] for r in hold) / len(hold)
    back = [r for r in f.records if r["t_s"] >= 21.0]
    drift = back[0]["truth"][0] - hx
    assert drift > 2.0, drift                                         # the drift this test is about
    side = math.copysign(1.0, drift)
    assert min(side * (r["truth"][0] - hx) for r in back) > -0.3     # no overshoot past the hold
    assert _peak_acceleration(back) < 3.0, _peak_acceleration(back)
    assert max(abs(r["truth"][2]) for r in back) < 0.35
    assert min(r["truth"][1] for r in back) > 4.7
    end = [r for r in back if r["t_s"] >= 27.0]
    assert max(abs(r["truth"][0] - hx) for r in end) < 0.3           # back at the hold


def test_gps_lost_for_good_lands_after_com_gpsl_land_t():
    """GPS lost for good in the 5 m hover: hold, then land on the IMU and the barometer, detect
    the landing and disarm. The touch-down stops the vehicle within one IMU sample, which only
    the baro shows: the estimator's baro reset (after the gate rejected it) takes the vertical
    velocity from the rejected samples too, so the estimate comes to rest on the ground and the
    land detector (slower than 0.3 m/s for 1 s) fires. With a height-only reset the estimate kept
    the descent and the controller flew the vehicle away; the land detector's old special case
    (an estimate under the ground counted as still) hid that, and left the estimate 0.3 m and
    0.4 m/s off on the ground."""
    late = []

    def script(t_s, vehicle):
        if t_s >= 30.0:
            late.append(vehicle._ap.ekf.x[[1, 4]])

    f = harness.fly("hover", 0, 40.0, tamper=_no_gps(12.0, 1e9), params=("COM_GPSL_LAND_T=3",), record_every=5,
                    script=script)
    fs = [e for e in f.events if e.kind == EventKind.FAILSAFE]
    assert [(e.fields["trigger"], e.fields["action"]) for e in fs] == [("gps_lost", "hold"), ("gps_lost", "land")]
    assert fs[1].t_s - fs[0].t_s == pytest.approx(3.0, abs=0.01) and fs[1].text == "GPS lost for 3 s: land"
    assert not f.sim.crashed and f.records[-1]["truth"][1] < 0.05 and not f.records[-1]["armed"]
    touchdown = next(r["t_s"] for r in f.records if r["t_s"] > fs[1].t_s and r["truth"][1] <= 0.0)
    landed = [e.t_s for e in f.events if e.kind == EventKind.LANDED]
    assert len(landed) == 1 and touchdown < landed[0] < touchdown + 4.0, (touchdown, landed)
    assert f.autopilot.ekf.counters.baro_vel_resets >= 1
    est = np.array(late)                        # on the ground, disarmed: the estimate at rest there
    assert np.abs(est[:, 0]).max() < 0.15 and np.abs(est[:, 1]).max() < 0.15, np.abs(est).max(axis=0)


def _fence(command, x_m, z_m, r_m):
    from autopilot.commander import mission as MI
    return MI.RawItem(0, MI.F_LOCAL_NED, command, 0, 1, (r_m, 0.0, 0.0, 0.0), x_m, 0.0, -z_m)   # heading 0: x north


@pytest.mark.parametrize("shape, act, mode", [("exclusion", 2, Mode.RTL), ("inclusion", 1, Mode.HOLD)])
def test_a_geofence_breach_is_announced_and_answered_as_com_fence_act_says(shape, act, mode):
    """The step flight (3 m, then 2 m along x at 8 s) into an exclusion circle at x = 2 m, or out
    of an inclusion circle of 2.2 m round (0, 1.5) m (it holds the take-off): a failsafe, SYS_STATUS's geofence bit down,
    and the action COM_FENCE_ACT names (2 return, 1 hold)."""
    from autopilot import messages as C
    from autopilot.commander import mission as MI
    item = (_fence(MI.FENCE_CIRCLE_EX, 2.0, 3.0, 0.6) if shape == "exclusion"
            else _fence(MI.FENCE_CIRCLE_IN, 0.0, 1.5, 2.2))
    said, breached = [], []

    def script(t_s, vehicle):
        if not said:
            said.append(vehicle.submit(C.SetList(MI.FENCE, (item,))))
        if vehicle.status.fence_breached and not breached:
            breached.append(t_s)

    f = harness.fly("tests/data/step.toml", 0, 12.0, script=script, params=(f"COM_FENCE_ACT={act}",),
                    record_every=5)
    assert said[0].accepted, said[0].text
    fs = [e for e in f.events if e.kind == EventKind.FAILSAFE]
    assert fs and fs[0].fields["trigger"] == "fence_breach" and 8.0 < fs[0].t_s < 10.0, [e.text for e in fs]
    where = "inside an exclusion shape" if shape == "exclusion" else "outside the inclusion shape"
    assert where in fs[0].text and fs[0].text.endswith(("rtl", "hold")[act == 1])
    modes = [e.fields["to"] for e in f.events if e.kind == EventKind.MODE_CHANGE and e.t_s >= fs[0].t_s]
    assert breached and modes[0] == mode and not f.sim.crashed


def test_after_a_touch_down_in_wind_the_estimated_pitch_is_the_skids(tmp_path):
    """The soak's arming refusals: a touch-down levels the vehicle within one IMU sample (the
    skids), which the gyro does not see, and a bounce on the skids tips it again. Here a landing in
    wind 1 with a 1 kg payload and c_t 0.9 (the soak's plant) touches down at 0.03 rad and rocks
    twice on its skids: the estimate kept 0.12-0.31 rad nose-up or down on the ground (0.196 rad
    0.1 s after "landed", still 0.022 rad at the disarm). Landed, the pitch is now set from the
    gravity direction whenever the vehicle is at rest: within 0.03 rad from 0.5 s after "landed"
    to the end (before: 0.083 rad), and the vehicle is ready to arm again at once."""
    scen = tmp_path / "land-wind-payload.toml"
    scen.write_text('[scenario]\nextends = "hover"\nname = "land-wind-payload"\ndescription = "a landing in wind '
                    'with a payload"\nduration_s = 32.0\n\n[wind]\nintensity = 1.0\n\n[[plant_change]]\n'
                    't_s = 0.5\nm_p_kg = 1.0\nc_t = 0.9\n')
    f = harness.fly(str(scen), 1, 32.0, record_every=5)
    landed = [e.t_s for e in f.events if e.kind == EventKind.LANDED]
    assert len(landed) == 1 and not f.sim.crashed
    down = [r for r in f.records if r["t_s"] >= landed[0] + 0.5]
    assert max(abs(r["flown"][2] - r["truth"][2]) for r in down) < 0.03
    assert not f.records[-1]["armed"] and f.autopilot.pre_arm_failure() is None
    assert f.autopilot.ekf.counters.ground_levels > 0


def test_a_landing_after_a_flight_in_wind_touches_down_once():
    """Take-off, three legs (seeded, up to 20 m out), back over home, LAND, in wind 1 with 1 kg of
    payload and c_t 0.9 (the soak's plant): after the touch-down the vehicle stays down. With the
    law's per-rotor clipping on the skids, the pitch demands of the touch-down raised the sum of the
    thrusts by what the moment asked for: this flight lifted off again 0.54 m and came back down at
    1.6 m/s (7 of 30 seeds bounced; the soak saw one come down at 2.2 m/s, a crash). On the ground
    in LAND the mixer now cuts the moment instead (``mixer.mix_collective_first``)."""
    import random
    from autopilot import messages as C
    rng = random.Random(0)
    legs = [(rng.uniform(-20, 20), rng.uniform(3, 10)) for _ in range(3)] + [(0.0, 5.0)]
    step = {"i": 0, "t": 0.0}

    def script(t_s, v):
        i = step["i"]
        if i == 0 and v.status.pre_arm_failure is None:
            assert v.submit(C.Arm()).accepted and v.submit(C.Takeoff(5.0)).accepted
            step.update(i=1, t=t_s + 12.0)
        elif 1 <= i <= len(legs) and t_s >= step["t"]:
            assert v.submit(C.Goto(*legs[i - 1])).accepted
            step.update(i=i + 1, t=t_s + 10.0)
        elif i == len(legs) + 1 and t_s >= step["t"]:
            assert v.submit(C.Land()).accepted
            step.update(i=i + 1, t=t_s)

    f = harness.fly("ground", 0, 77.0, script=script, record_every=1,
                    sets=("wind.intensity=1.0", "plant.m_p_kg=1.0", "plant.c_t=0.9"))
    assert step["i"] == len(legs) + 2
    down = next(r["t_s"] for r in f.records if r["t_s"] > step["t"] and r["truth"][1] <= 0.01)
    after = [r["truth"][1] for r in f.records if r["t_s"] >= down]
    assert max(after) < 0.05, max(after)                      # it stays on the skids
    landed = [e.t_s for e in f.events if e.kind == EventKind.LANDED]
    assert len(landed) == 1 and down < landed[0] < down + 3.0 and not f.sim.crashed
