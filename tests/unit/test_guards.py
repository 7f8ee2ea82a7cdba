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


# -- mission, fence and rally items: every coordinate in every frame ---------------------------
from autopilot import messages as C                       # noqa: E402
from autopilot.commander import mission as MI              # noqa: E402

_BAD = [math.nan, math.inf, -math.inf, 1e30, -1e30]


def _raw(seq, frame, command, x, y, z, p1=0.0):
    return MI.RawItem(seq, frame, command, 0, 1, (p1, 0.0, 0.0, 0.0), x, y, z)


def _lists(frame, x, y, z, home=HOME):
    """A mission, fence and rally list each with one item at (x, y, z) in ``frame``."""
    psi = math.radians(home.heading_deg)
    lat, lon, alt = (home.to_global(20.0, 5.0) if frame in MI.GLOBAL_FRAMES
                     else (10.0 * math.cos(psi), 10.0 * math.sin(psi), -5.0))
    alt_rel = 5.0 if frame in MI.GLOBAL_FRAMES else -5.0
    if frame in (MI.F_GLOBAL, MI.F_GLOBAL_INT):
        alt_rel = alt
    good = (lat, lon, alt_rel)
    pos = tuple(g if v is None else v for g, v in zip(good, (x, y, z)))
    return {MI.MISSION: [_raw(0, MI.F_GLOBAL_REL_INT, MI.NAV_TAKEOFF, 0.0, 0.0, 5.0),
                         _raw(1, frame, MI.NAV_WAYPOINT, *pos)],
            MI.FENCE: [_raw(0, frame, MI.FENCE_CIRCLE_EX, *pos, p1=2.0)],
            MI.RALLY: [_raw(0, frame, MI.RALLY_POINT, *pos)]}


@pytest.mark.parametrize("heading", [0.0, 30.0])
@pytest.mark.parametrize("frame", [MI.F_LOCAL_NED, MI.F_GLOBAL, MI.F_GLOBAL_REL_INT])
@pytest.mark.parametrize("axis", [0, 1, 2])
@pytest.mark.parametrize("bad", _BAD)
def test_items_with_nan_inf_or_huge_coordinates_are_refused_with_a_result_code(frame, axis, bad, heading):
    """LOCAL_NED waypoints, fence and rally points with NaN, inf or 1e30 were accepted (one flown
    gave 2,750 controller faults and a crash); every coordinate in every frame is checked now."""
    for mtype in (MI.MISSION, MI.FENCE, MI.RALLY):
        if frame in MI.GLOBAL_FRAMES and axis < 2 and not math.isfinite(bad) and mtype == MI.MISSION:
            continue           # a NaN latitude or longitude in a global frame means "here" (refused below)
        xyz = [None, None, None]
        xyz[axis] = bad
        home = PlaneFrame(HOME.lat_deg, HOME.lon_deg, HOME.alt_m, heading)
        raws = _lists(frame, *xyz, home=home)[mtype]
        with pytest.raises(MI.ItemError) as e:
            MI.validate_list(mtype, raws, home, 5.0)
        assert e.value.result in (MI.INVALID_PARAM5_X, MI.INVALID_PARAM6_Y, MI.INVALID_PARAM7), str(e.value)
        assert f"item {raws[-1].seq}" in str(e.value)


def test_the_good_lists_are_accepted():
    for frame in (MI.F_LOCAL_NED, MI.F_GLOBAL, MI.F_GLOBAL_REL_INT):
        for mtype, raws in _lists(frame, None, None, None).items():
            MI.validate_list(mtype, raws, HOME, 5.0)


def test_a_refused_list_leaves_the_old_one_in_place():
    ap = Autopilot(P.ParamStore(), StartPlan(arm_at_s=0.0), None, "truth", (0.0, 10.0, 0.0, 0.0, 0.0), HOME)
    vehicle = ap.handle()
    ap.tick(SensorFrame(0, 0.0, 0.0, -9.81, None, (), VehicleState(0.0, 10.0, 0.0, 0.0, 0.0, 0.0)))
    for mtype, raws in _lists(MI.F_LOCAL_NED, None, None, None).items():
        assert vehicle.submit(C.SetList(mtype, tuple(raws))).accepted
    c = ap.commander
    before = (list(c.mission), list(c.fence), list(c.rally))
    for mtype, raws in _lists(MI.F_LOCAL_NED, math.nan, None, None).items():
        v = vehicle.submit(C.SetList(mtype, tuple(raws)))
        assert not v.accepted and v.result == MI.INVALID_PARAM5_X, v.text
    assert (c.mission, c.fence, c.rally) == before


def test_a_here_item_uploaded_as_legacy_nan_downloads_as_int_zero():
    """A take-off "here" sent as legacy MISSION_ITEM with NaN latitude/longitude (PX4's way) made
    the MISSION_ITEM_INT download raise (int(round(nan))); it goes out as 0/0, the INT "here"."""
    from autopilot.link.mission_proto import MissionProto

    class Recorder:                       # the protocol's side of the ground-station link
        def __init__(self):
            self.sent = []

        def _send(self, msg, to=None):
            self.sent.append(msg)

        def statustext(self, text, severity="info"):
            self.sent.append(text)

        def awaiting(self, addr):         # a transfer's next message is on its way (served as it comes)
            pass

    ap = Autopilot(P.ParamStore(), StartPlan(), None, "truth", None, HOME)
    gcs = Recorder()
    proto = MissionProto(gcs, ap.handle())
    mav = new_parser(255, 190)
    count = mavlink.MAVLink_mission_count_message(1, 1, 1, 0)
    count.pack(mav)
    proto.on_count(count, None)
    item = mavlink.MAVLink_mission_item_message(1, 1, 0, MI.F_GLOBAL_REL, MI.NAV_TAKEOFF, 0, 1, 0, 0, 0, math.nan,
                                                math.nan, math.nan, 5.0, 0)
    item.pack(mav)
    proto.on_item(item, None, is_int=False)
    assert gcs.sent[-1].get_type() == "MISSION_ACK" and gcs.sent[-1].type == MI.ACCEPTED
    req = mavlink.MAVLink_mission_request_int_message(1, 1, 0, 0)
    req.pack(mav)
    proto.on_request(req, None, is_int=True)
    got = gcs.sent[-1]
    assert got.get_type() == "MISSION_ITEM_INT" and (got.x, got.y, got.z) == (0, 0, 5.0)
    pack(new_parser(1, 1), got)


# -- the fallback after a fault ---------------------------------------------------------------
from autopilot.control.fallback import fallback_thrusts   # noqa: E402
from autopilot.control.interface import PlantModel        # noqa: E402


@pytest.mark.parametrize("th0, thd0, xd0", [(0.3, 0.0, 0.0), (-0.4, 1.0, 2.0), (0.0, -2.0, -3.0)])
def test_the_fallback_levels_the_pitch_and_descends_on_the_nominal_plant(th0, thd0, xd0):
    """Eq. 2 with the nominal model (payload: pitch open-loop unstable) and first-order rotors,
    flown by the fallback alone for 8 s from a tilted, spinning, moving start: it ends level,
    slow sideways, descending at the landing speed."""
    m = PlantModel()
    M = m.m_kg + m.m_p_kg
    x = [0.0, 20.0, th0, xd0, 0.0, thd0]
    TL = TR = M * m.g_mps2 / 2
    dt, tau = 0.004, 0.05
    for _ in range(2000):
        cl, cr = fallback_thrusts(x[2], x[5], x[3], x[4], m, 0.5, 80.0)
        TL += (m.c_t * cl - TL) * dt / tau
        TR += (m.c_t * cr - TR) * dt / tau
        F, Mt = TL + TR, (TL - TR) * m.l_m / 2
        xdd = (-F * math.sin(x[2]) - m.c_d_kgpm * abs(x[3]) * x[3]) / M
        zdd = (F * math.cos(x[2]) - m.c_d_kgpm * abs(x[4]) * x[4]) / M - m.g_mps2
        thdd = (m.m_p_kg * m.l_p_m * m.g_mps2 * math.sin(x[2]) + Mt) / m.I_yy_kgm2
        x = [x[0] + x[3] * dt, x[1] + x[4] * dt, x[2] + x[5] * dt, x[3] + xdd * dt, x[4] + zdd * dt, x[5] + thdd * dt]
        assert abs(x[2]) < 1.0
    assert abs(x[2]) < 0.02 and abs(x[5]) < 0.02 and abs(x[3]) < 0.3
    assert x[4] == pytest.approx(-0.5, abs=0.05)


def test_the_fallback_never_lifts_a_vehicle_at_rest():
    m = PlantModel()
    tl, tr = fallback_thrusts(0.0, 0.0, 0.0, 0.0, m, 0.5, 80.0)
    assert tl == tr and (tl + tr) * m.c_t < (m.m_kg + m.m_p_kg) * m.g_mps2
    assert all(math.isfinite(v) for v in fallback_thrusts(math.nan, math.inf, math.nan, -math.inf, m, 0.5, 80.0))


# -- offboard setpoints and repositions: bounded ----------------------------------------------
def _offboard_vehicle(fence=()):
    ap = Autopilot(P.ParamStore(), StartPlan(arm_at_s=0.0), None, "truth", (0.0, 10.0, 0.0, 0.0, 0.0), HOME)
    vehicle = ap.handle()
    st = VehicleState(0.0, 10.0, 0.0, 0.0, 0.0, 0.0)
    for k in range(2):
        ap.tick(SensorFrame(4000 * k, 0.0, 0.0, -9.81, None, (), st), vehicle.take())
    if fence:
        assert vehicle.submit(C.SetList(MI.FENCE, tuple(fence))).accepted
    assert vehicle.submit(C.OffboardSetpoint(x_m=2.0, z_m=12.0, here=(0.0, 10.0))).accepted
    return ap, vehicle


@pytest.mark.parametrize("sp, why", [
    (dict(x_m=0.0, z_m=-20.0), "altitude -20.0 m above home outside [0.5, 1000]"),
    (dict(x_m=10_000.0, z_m=10.0), "10000.0 m from home along the plane, more than NAV_MAX_DIST 1000 m"),
    (dict(xd_mps=50.0), "speed 50 outside [-10, 10]"),
    (dict(zdd_mps2=-1e30), "acceleration -1e+30 outside [-10, 10]"),
])
def test_offboard_setpoints_below_ground_far_away_or_too_fast_are_refused(sp, why):
    """Offboard setpoints 20 m below ground or 10 km away were flown: they are bounded as
    DO_REPOSITION is, and the last good setpoint stays."""
    ap, vehicle = _offboard_vehicle()
    v = vehicle.submit(C.OffboardSetpoint(here=(0.0, 10.0), **sp))
    assert not v.accepted and v.text == f"setpoint refused: {why}"
    assert (ap.commander.offboard_sp.x_m, ap.commander.offboard_sp.z_m) == (2.0, 12.0)


def test_offboard_setpoints_and_repositions_respect_the_fence():
    fence = [_raw(0, MI.F_LOCAL_NED, MI.FENCE_CIRCLE_EX, 20.0 * math.cos(math.radians(30)),
                  20.0 * math.sin(math.radians(30)), -10.0, p1=3.0)]       # a disc of 3 m at x 20, z 10
    ap, vehicle = _offboard_vehicle(fence)
    v = vehicle.submit(C.OffboardSetpoint(x_m=20.0, z_m=11.0, here=(0.0, 10.0)))
    assert not v.accepted and "inside an exclusion shape" in v.text
    assert vehicle.submit(C.OffboardSetpoint(x_m=20.0, z_m=14.0, here=(0.0, 10.0))).accepted
    v = vehicle.submit(C.Goto(x_m=21.0, z_m=9.0))
    assert not v.accepted and v.text.startswith("reposition refused: (21.0, 9.0) m")
    assert not vehicle.submit(C.Goto(x_m=-2000.0, z_m=9.0)).accepted


# -- parameters while armed --------------------------------------------------------------------
class _GcsRecorder:
    """What the parameter protocol needs of the ground-station link: send, STATUSTEXT, counters."""

    def __init__(self):
        from autopilot.link.gcs import GcsStats
        self.sent, self.texts, self.stats = [], [], GcsStats()

    def _send(self, msg, to=None):
        self.sent.append(msg)

    def statustext(self, text, severity="info"):
        self.texts.append(text)


@pytest.mark.parametrize("name, value", [("VEH_TMAX", 1000.0), ("VEH_MASS", 50.0), ("VEH_ARM_L", 0.05),
                                         ("CTL_TYPE", 1.0), ("CTL_INIT_SCALE", 1.0)])
def test_vehicle_constants_are_read_only_while_armed(name, value):
    """VEH_TMAX = 1000 set in flight scaled every rotor command and crashed the vehicle: the
    vehicle's constants (and the controller's type) cannot change while armed; on the ground they can."""
    from autopilot.link.param_proto import ParamProto
    ap, vehicle = _offboard_vehicle()
    assert vehicle.status.armed
    gcs = _GcsRecorder()
    proto = ParamProto(gcs, vehicle)
    mav = new_parser(255, 190)

    def param_set(v):
        msg = mavlink.MAVLink_param_set_message(1, 1, name.encode(), v, mavlink.MAV_PARAM_TYPE_REAL32)
        msg.pack(mav)
        proto.on_set(msg, None)

    before = vehicle.params[name]
    param_set(value)
    assert vehicle.params[name] == before and gcs.stats.params_refused == 1
    assert gcs.texts[-1].startswith(f"PARAM_SET refused: {name} cannot change while armed")
    assert gcs.sent[-1].param_value == before                 # the value in force, as the protocol says
    ground = Autopilot(P.ParamStore(), StartPlan(), None, "truth", None, HOME)
    proto = ParamProto(gcs, ground.handle())
    msg = mavlink.MAVLink_param_set_message(1, 1, name.encode(), value, mavlink.MAV_PARAM_TYPE_REAL32)
    msg.pack(mav)
    proto.on_set(msg, None)
    assert ground.store[name] == value
