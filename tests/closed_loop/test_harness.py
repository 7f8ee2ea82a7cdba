"""Closed-loop flights in one process (harness.py): the commander's flows and the paper's circle,
flown through the same MAVLink conversions as SITL, in a second or two each."""
import math

from autopilot import messages as C
from tandem_common.events import EventKind
from tandem_common.modes import Mode

import harness


def test_arm_take_off_hold_and_land_through_the_vehicle_handle():
    """The ground scenario flown by commands a link would submit: arm once ready, take off to
    3 m, land at 20 s; the vehicle climbs, holds within 0.3 m, lands and disarms itself."""
    said = []

    def script(t_s, vehicle):
        st = vehicle.status
        if not said and st.pre_arm_failure is None:
            said.append(vehicle.submit(C.Arm()))
            said.append(vehicle.submit(C.Takeoff(3.0)))
        elif len(said) == 2 and t_s >= 20.0:
            said.append(vehicle.submit(C.Land()))

    f = harness.fly("ground", 0, 40.0, script=script, record_every=5)
    assert [v.accepted for v in said] == [True, True, True], [v.text for v in said]
    kinds = [e.kind for e in f.events]
    assert kinds.index(EventKind.ARMED) < kinds.index(EventKind.LANDED) < kinds.index(EventKind.DISARMED)
    modes = [e.fields.get("to") for e in f.events if e.kind == EventKind.MODE_CHANGE]
    # armed on the ground first idles (LANDED, as after a landing), then the take-off
    assert modes == [Mode.LANDED, Mode.TAKEOFF, Mode.HOLD, Mode.LAND, Mode.LANDED, Mode.STANDBY], modes
    hold = [r["truth"][1] for r in f.records if 12.0 <= r["t_s"] <= 20.0]
    assert hold and max(abs(z - 3.0) for z in hold) < 0.3
    assert f.records[-1]["truth"][1] < 0.05 and not f.records[-1]["armed"]
    assert not f.sim.crashed


def test_a_refused_command_changes_nothing():
    """Land before take-off is refused with the reason, and the vehicle stays on the ground."""
    said = []

    def script(t_s, vehicle):
        if not said and t_s >= 1.0:
            said.append(vehicle.submit(C.Land()))

    f = harness.fly("ground", 0, 3.0, script=script)
    assert not said[0].accepted and "not flying" in said[0].text
    assert all(not r["armed"] and r["truth"][1] < 0.01 for r in f.records)


def test_the_appendix_circle_flies_on_the_ekf():
    """paper-appendix-robust, 60 s (take-off and the start of eq. 42), EKF in the loop, unit wind:
    no crash, the reference flown from 30 s on, and the estimate within half a metre of the truth."""
    f = harness.fly("paper-appendix-robust", 0, 60.0)
    errs = [r for r in f.records if r["t_s"] >= 30.0]
    assert errs and not f.sim.crashed
    assert all(r["mode"] == Mode.REFERENCE for r in errs)
    est = [math.hypot(r["flown"][0] - r["truth"][0], r["flown"][1] - r["truth"][1]) for r in errs]
    assert max(est) < 0.5           # the EKF follows the truth
