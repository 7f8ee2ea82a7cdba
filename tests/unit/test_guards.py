"""Guards on every value that reaches the controller (issue 14): the estimator's sensor ranges and
envelope, the failsafe on an estimator reset, and encoders that cannot raise on any value."""
import math
from dataclasses import replace

import pytest

from autopilot import params as P
from autopilot.commander.commander import StartPlan
from autopilot.control.interface import VehicleState
from autopilot.core import Autopilot
from autopilot.estimation.ekf import EkfParams, PlanarEkf
from autopilot.link import telemetry as T
from autopilot.link.mav import mavlink, new_parser, pack
from autopilot.messages import EventKind, SensorFrame
from tandem_common.geo import PlaneFrame
from tandem_common.modes import Mode


def _level_ekf(**x):
    s = [0.0, 10.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
    for k, v in x.items():
        s[["x", "z", "th", "xd", "zd"].index(k)] = v
    return PlanarEkf(EkfParams(), x0=s, t0_s=0.0)


@pytest.mark.parametrize("imu, counter", [((35.0, 0.0, -9.81), "imu_out_of_range"),
                                          ((0.0, 1e30, -9.81), "imu_out_of_range"),
                                          ((0.0, 0.0, -170.0), "imu_out_of_range"),
                                          ((math.nan, 0.0, -9.81), "imu_nonfinite")])
def test_imu_samples_past_full_scale_are_skipped_and_counted(imu, counter):
    ekf = _level_ekf()
    x0 = ekf.x
    assert not ekf.predict_imu(0.004, *imu)
    assert getattr(ekf.counters, counter) == 1 and ekf.counters.imu_steps == 0
    assert (ekf.x == x0).all() and ekf.t_s == 0.0                 # state and time untouched
    assert ekf.predict_imu(0.008, 0.0, 0.0, -9.81)                  # the next sample integrates the gap
    assert ekf.predict_imu(0.012, -34.0, 150.0, -150.0)             # in range: taken


def test_gps_and_baro_beyond_their_range_are_skipped_and_counted():
    ekf = _level_ekf()
    assert not ekf.update_gps(0.0, 2e5, 10.0, 0.0, 0.0)
    assert not ekf.update_gps(0.0, 0.0, 10.0, 600.0, 0.0)
    assert not ekf.update_baro(0.0, 1e30)
    c = ekf.counters
    assert (c.gps_out_of_range, c.baro_out_of_range, c.gps_rejected, c.baro_rejected) == (2, 1, 0, 0)


def test_a_state_outside_its_envelope_resets_to_the_last_one_inside():
    ekf = _level_ekf(xd=299.99)              # the envelope's speed bound is 300 m/s
    t = 0.0
    for _ in range(10):
        t += 0.004
        ekf.predict_imu(t, 0.0, 5.0, -9.81)  # 5 m/s^2 forward: 0.02 m/s per sample
    c = ekf.counters
    assert c.envelope_resets >= 1 and c.nonfinite_resets == 0
    assert "envelope" in ekf.last_reset_reason
    assert abs(ekf.x[3]) <= 300.0 and ekf.x[1] == pytest.approx(10.0, abs=0.1)


def _tick(ap, k, **imu):
    f = SensorFrame(4000 * k, imu.get("gyro", 0.0), imu.get("ax", 0.0), imu.get("az", -9.81), None, (), None)
    return ap.tick(f)


def test_an_estimator_reset_in_flight_is_a_failsafe_that_lands():
    ap = Autopilot(P.ParamStore(), StartPlan(arm_at_s=0.0), None, "estimate", (0.0, 10.0, 0.0, 299.9, 0.0))
    events = []
    for k in range(12):
        events += _tick(ap, k, ax=5.0).events
    fs = [e for e in events if e.kind == EventKind.FAILSAFE]
    assert fs and fs[0].fields["trigger"] == "estimator_reset" and fs[0].fields["action"] == "land"
    assert fs[0].text.startswith("estimator reset (state outside its envelope") and fs[0].text.endswith(": land")
    assert ap.status.mode == Mode.LAND


def test_one_report_per_run_of_rejected_imu_samples():
    ap = Autopilot(P.ParamStore(), StartPlan(arm_at_s=0.0), None, "estimate", (0.0, 10.0, 0.0, 0.0, 0.0))
    kinds = []
    for k in range(30):
        gyro = 50.0 if 5 <= k < 10 or 20 <= k < 22 else 0.0
        kinds += [e for e in _tick(ap, k, gyro=gyro).events if e.kind == EventKind.FAULT]
    assert len(kinds) == 2 and all("IMU fault" in e.text for e in kinds)
    assert ap.ekf.counters.imu_out_of_range == 7 and ap.faults == 0


HOME = PlaneFrame(47.397742, 8.545594, 488.0, 30.0)


@pytest.mark.parametrize("v", [1e30, -1e30, 1e300, -1e300, 1e9])
def test_no_telemetry_message_raises_on_any_value(v):
    """A state of 1e30 m stopped the process in struct.pack (GLOBAL_POSITION_INT); every streamed
    message is packed here from a state with each field at ``v``: the packing must not raise."""
    ap = Autopilot(P.ParamStore(), StartPlan(), None, "truth", (0.0, 1.0, 0.0, 0.0, 0.0))
    ap.tick(SensorFrame(0, 0.0, 0.0, -9.81, None, (), VehicleState(0.0, 1.0, 0.0, 0.0, 0.0, 0.0)))
    st = replace(ap.status, state=VehicleState(v, v, v, v, v, v), left=v, right=-v, armed=True)
    mav = new_parser(1, 1)
    sent = 0
    for mid in T.DEFAULT_INTERVALS:
        msg = T.message(mid, st, HOME)
        if msg is not None:
            pack(mav, msg)
            sent += 1
    assert sent >= 9
    g = T.message(mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, st, HOME)
    assert abs(g.relative_alt) == 2 ** 31 - (v > 0) and abs(g.vx) <= 2 ** 15


def test_fit_leaves_values_in_range_untouched():
    msg = mavlink.MAVLink_global_position_int_message(1, 473977420, 85455940, 488000, 5000, -3, 4, 5, 9000)
    before = msg.to_dict()
    assert T.fit(msg).to_dict() == before
    big = T.fit(mavlink.MAVLink_attitude_message(1, math.inf, -1e300, math.nan, 0.0, 0.0, 0.0))
    assert big.roll == 3.4028234663852886e38 and big.pitch == -3.4028234663852886e38 and math.isnan(big.yaw)
