"""Guards on the values that reach the controller, flown in lockstep (harness.py): a sensor that
sends values no real sensor can measure is rejected and counted, and the hover holds."""
import math
from dataclasses import replace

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
