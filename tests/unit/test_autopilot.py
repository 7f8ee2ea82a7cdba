"""Autopilot pieces without the network: parameters, references, commander, decoder, plane, core."""
import math

import pytest

from autopilot import params as P
from autopilot.commander.commander import (HOLD, LAND, LANDED, REFERENCE, STANDBY, TAKEOFF, Commander, PlanError,
                                           StartPlan, parse_reference, parse_start)
from autopilot.control.interface import VehicleState
from autopilot.core import Autopilot
from autopilot.messages import EventKind, SensorFrame
from tandem_common.geo import PlaneFrame, pitch_from_quaternion
from autopilot.link.mav import FastDecoder, mavlink, new_parser, pack, parse_datagram
from autopilot.planning.reference import Descent, MinJerk, PaperCircle, Rejoin
from tandem_common.modes import Mode


def test_parameters_are_declared_once_with_mavlink_names():
    assert len({p.name for p in P.PARAMS}) == len(P.PARAMS)
    assert all(len(p.name) <= 16 and p.name.isupper() and p.lo <= p.default <= p.hi for p in P.PARAMS)
    table = P.markdown_table()
    assert all(table.count(f"`{p.name}`") == 1 for p in P.PARAMS)


@pytest.mark.parametrize("name, value, why", [
    ("CTL_K_TH", -1.0, r"CTL_K_TH = -1.0: out of range \[0, 50\] N m"), ("CTL_K_TH", math.nan, "nan: must be a finite number"),
    ("CTL_TYPE", 1.5, "1.5: must be a whole number"), ("NO_SUCH_PARAM", 1.0, "unknown"),
    ("CTL_K_X", "six", "'six': must be a finite number"),
])
def test_bad_parameter_values_are_refused_with_a_reason(name, value, why):
    store = P.ParamStore()
    old = store.as_dict()
    with pytest.raises(P.ParamError, match=why):
        store.set(name, value)
    assert store.as_dict() == old


def test_projection_bounds_are_checked_as_pairs():
    with pytest.raises(P.ParamError, match="above"):
        P.ParamStore({"CTL_AIN1_MIN": 2.0})
    s = P.ParamStore({"CTL_AIN1_MIN": 2.0, "CTL_AIN1_MAX": 3.0})   # both at once: fine
    with pytest.raises(P.ParamError):
        s.set("CTL_AIN1_MAX", 1.0)
    assert s["CTL_AIN1_MAX"] == 3.0
    assert P.ParamStore({"CTL_TYPE": 3}).controller_name() == "pid"


def test_paper_circle_is_eq_42_and_its_derivatives_are_consistent():
    c = PaperCircle(0.0, 15.0, 20.0, 5.0, 0.0)
    r = c.sample(0.0)
    assert (r.x_d_m, r.z_d_m) == pytest.approx((10.2, 15.2))
    assert r.xd_d_mps == pytest.approx(0.0) and r.zd_d_mps == pytest.approx(20 * math.pi / 20.0)
    assert r.xdd_d_mps2 == pytest.approx(-40 * (math.pi / 20) ** 2 - 0.8 * (math.pi / 5) ** 2)
    h = 1e-5
    for t in (1.3, 7.7, 12.0):
        a, b = c.sample(t - h), c.sample(t + h)
        m = c.sample(t)
        assert (b.x_d_m - a.x_d_m) / (2 * h) == pytest.approx(m.xd_d_mps, abs=1e-6)
        assert (b.zd_d_mps - a.zd_d_mps) / (2 * h) == pytest.approx(m.zdd_d_mps2, abs=1e-6)
        assert (b.xdd_d_mps2 - a.xdd_d_mps2) / (2 * h) == pytest.approx(m.xddd_d_mps3, abs=1e-5)
        assert (b.zdd_d_mps2 - a.zdd_d_mps2) / (2 * h) == pytest.approx(m.zddd_d_mps3, abs=1e-5)


def test_min_jerk_starts_and_ends_at_rest_with_the_asked_peak_speed():
    mj = MinJerk.for_speed(0.0, 0.0, 0.0, 6.0, 1.0, speed_mps=1.5)
    assert mj.T_s == pytest.approx(1.875 * 6.0 / 1.5)
    a, e = mj.sample(1.0), mj.sample(mj.t_end_s)
    assert (a.z_d_m, a.zd_d_mps, e.z_d_m, e.zd_d_mps) == pytest.approx((0.0, 0.0, 6.0, 0.0))
    assert mj.sample(1.0 + mj.T_s / 2).zd_d_mps == pytest.approx(1.5)
    d = Descent(1.0, 5.0, 0.0, 0.7)
    assert d.sample(0.0).zd_d_mps == 0.0 and d.sample(3.0).zd_d_mps == -0.7
    assert d.sample(3.0).z_d_m == pytest.approx(5.0 - 0.35 - 0.7 * 2.0)


def test_rejoin_starts_with_the_vehicles_velocity_brakes_and_comes_back_to_rest_smoothly():
    """The reference after a jump of the estimate under a hold: it starts where the vehicle is with
    its velocity (no step for the controller to chase), brakes within its acceleration, then comes
    back to the hold's point at rest; position, velocity and acceleration are continuous, and each
    is the derivative of the one before."""
    r = Rejoin.for_limits(20.0, 5.0, 6.0, -1.0, 0.0, 5.0, 10.0, brake_acc_mps2=2.5, back_acc_mps2=1.0,
                          speed_max_mps=2.0)
    a = r.sample(10.0)
    assert (a.x_d_m, a.z_d_m, a.xd_d_mps, a.zd_d_mps, a.xdd_d_mps2, a.zdd_d_mps2) == pytest.approx(
        (20.0, 5.0, 6.0, -1.0, 0.0, 0.0))
    e = r.sample(r.t_end_s)
    assert (e.x_d_m, e.z_d_m, e.xd_d_mps, e.zd_d_mps) == pytest.approx((0.0, 5.0, 0.0, 0.0))
    assert r.sample(r.t_end_s + 5.0) == r.sample(r.t_end_s)
    ts = [10.0 + k * 0.01 for k in range(int((r.t_end_s - 10.0) / 0.01) + 1)]
    refs = [r.sample(t) for t in ts]
    acc = [math.hypot(q.xdd_d_mps2, q.zdd_d_mps2) for q in refs]
    assert max(acc[:int(r.T_brake_s / 0.01)]) <= 2.5 + 1e-9          # braking
    assert max(acc[int(r.T_brake_s / 0.01) + 1:]) <= 1.0 + 1e-9      # the way back
    back = refs[int(r.T_brake_s / 0.01) + 1:]
    assert max(math.hypot(q.xd_d_mps, q.zd_d_mps) for q in back) <= 2.0 + 1e-9
    assert max(q.x_d_m for q in refs) == pytest.approx(r.stop[0]) and r.stop[0] < 20.0 + 6.0 ** 2 / 2.5
    h = 1e-5
    for t in (10.3, 12.0, r.t0_s + r.T_brake_s - 0.1, r.t0_s + r.T_brake_s + 0.1, r.t_end_s - 1.0):
        m, lo, hi = r.sample(t), r.sample(t - h), r.sample(t + h)
        assert (hi.x_d_m - lo.x_d_m) / (2 * h) == pytest.approx(m.xd_d_mps, abs=1e-5)
        assert (hi.xd_d_mps - lo.xd_d_mps) / (2 * h) == pytest.approx(m.xdd_d_mps2, abs=1e-5)
        assert (hi.xdd_d_mps2 - lo.xdd_d_mps2) / (2 * h) == pytest.approx(m.xddd_d_mps3, abs=1e-4)
        assert (hi.zd_d_mps - lo.zd_d_mps) / (2 * h) == pytest.approx(m.zdd_d_mps2, abs=1e-5)
    tb = r.t0_s + r.T_brake_s
    for f in ("x_d_m", "z_d_m", "xd_d_mps", "xdd_d_mps2"):       # continuous where the phases meet
        assert getattr(r.sample(tb - 1e-9), f) == pytest.approx(getattr(r.sample(tb + 1e-9), f), abs=1e-6)


def test_start_and_reference_sections_are_validated():
    assert parse_start({"arm_at_s": 1, "takeoff_alt_m": 5}) == StartPlan(1.0, 5.0, None, None)
    with pytest.raises(PlanError, match="'start.arm_at'"):
        parse_start({"arm_at": 1})
    with pytest.raises(PlanError, match=r"'start.takeoff_alt_m' = -3: out of range \[0.5, 1000\]"):
        parse_start({"takeoff_alt_m": -3})
    with pytest.raises(PlanError, match="'reference.kind'"):
        parse_reference({"kind": "spiral"})
    with pytest.raises(PlanError, match="'reference.T1_s' = 0"):
        parse_reference({"kind": "paper-circle", "T1_s": 0})
    assert parse_reference({"kind": "setpoints", "points": [[5, 1, 2], [0, 0, 2]]}).sample(6.0).x_d_m == 1.0


def test_commander_takes_off_holds_lands_and_disarms():
    store = P.ParamStore({"COM_DISARM_LAND": 0.5})
    c = Commander(store, StartPlan(arm_at_s=1.0, takeoff_alt_m=4.0, land_at_s=20.0))
    assert c.step(0.5, 0.0, 0.0, 0.0) is None and c.mode == STANDBY and not c.armed
    r = c.step(1.0, 0.0, 0.0, 0.0)
    assert c.mode == TAKEOFF and c.armed and r.z_d_m == pytest.approx(0.0)
    t_end = c.source.t_end_s
    c.step(t_end + 0.01, 0.0, 4.0, 0.0)
    assert c.mode == HOLD and c.source.sample(30.0).z_d_m == 4.0
    c.step(20.0, 0.0, 4.0, 0.0)
    assert c.mode == LAND
    t = 20.0
    while c.mode == LAND and t < 40.0:     # the vehicle sits on the ground, the reference floors under it
        t += 0.1
        c.step(t, 0.0, 0.0, 0.0)
    assert c.mode == LANDED
    while c.armed and t < 45.0:
        t += 0.1
        c.step(t, 0.0, 0.0, 0.0)
    assert not c.armed and c.mode == STANDBY
    kinds = [e.kind for e in c.events]
    assert EventKind.ARMED in kinds and EventKind.LANDED in kinds and EventKind.DISARMED in kinds
    assert [e.text for e in c.events if e.kind == EventKind.LANDED] == ["landed"]


def _land_at(c: Commander, t: float, z: float) -> None:
    c.step(t, 0.0, z, 0.0)
    c.land(t, 0.0, z)


def test_the_landing_reference_floors_under_the_ground_and_keeps_the_landing_speed():
    from autopilot.commander.commander import LAND_FLOOR_M
    c = Commander(P.ParamStore({"NAV_LAND_SPEED": 0.7}), StartPlan(arm_at_s=0.0))
    _land_at(c, 0.0, 3.0)
    zs = [c.source.sample(t).z_d_m for t in (2.0, 6.0, 10.0, 60.0)]
    assert zs[0] > 0.0 and zs[1:] == [LAND_FLOOR_M] * 3     # never deeper than the floor, however long
    r = c.source.sample(60.0)
    assert (r.zd_d_mps, r.zdd_d_mps2) == (-0.7, 0.0)        # still asking for the landing speed (PX4)
    assert not c.source.at_floor(5.0) and c.source.at_floor(6.0)
    low = Commander(P.ParamStore(), StartPlan(arm_at_s=0.0))  # a landing begun under the floor: no floor
    _land_at(low, 0.0, -2.0)
    assert low.source.sample(10.0).z_d_m < -2.0 - 5.0


def _land_and_sit(c: Commander, z_of_t, zd_of_t=lambda t: 0.0, t_end: float = 30.0) -> float | None:
    """Land from 3 m at t = 0 and step at 100 Hz with the vehicle at z_of_t(t): the landed time."""
    _land_at(c, 0.0, 3.0)
    t = 0.0
    while t < t_end:
        t = round(t + 0.01, 6)
        c.step(t, 0.0, z_of_t(t), zd_of_t(t))
        if c.mode == LANDED:
            return t
    return None


def test_landing_is_detected_one_second_after_ground_contact_with_the_reference_at_its_floor():
    t_floor = 1.0 + (3.0 + 0.3 - 0.35) / 0.7          # the descent (eased in over 1 s) reaches -0.3 m
    on_ground_early = _land_and_sit(Commander(P.ParamStore({"NAV_LAND_SPEED": 0.7}), StartPlan(arm_at_s=0.0)),
                                    lambda t: 0.0)
    assert on_ground_early == pytest.approx(t_floor + 1.0, abs=0.03)   # contact counts once the floor is reached
    # hovering 1 m up with the reference on the floor is no ground contact
    assert _land_and_sit(Commander(P.ParamStore(), StartPlan(arm_at_s=0.0)), lambda t: 1.0) is None
    # nor is a vehicle still moving down at 0.5 m/s
    assert _land_and_sit(Commander(P.ParamStore(), StartPlan(arm_at_s=0.0)), lambda t: 0.2, lambda t: -0.5) is None


def test_a_short_break_in_ground_contact_does_not_restart_the_landed_count():
    from autopilot.commander.commander import LAND_RESET_S
    t_floor = 1.0 + (3.0 + 0.3 - 0.35) / 0.7
    # estimator noise on the skids: a 0.1 m/s spike in |zd| above 0.3 for 0.05 s every 0.5 s
    spikes = lambda t: 0.4 if (t - t_floor) % 0.5 < 0.05 else 0.0   # noqa: E731
    t = _land_and_sit(Commander(P.ParamStore(), StartPlan(arm_at_s=0.0)), lambda t: 0.0, spikes)
    assert t is not None and t == pytest.approx(t_floor + 1.0, abs=0.06)
    # a break longer than LAND_RESET_S (a bounce) restarts it
    bounce = lambda t: 0.5 if t_floor + 0.5 <= t < t_floor + 0.5 + LAND_RESET_S + 0.1 else 0.0   # noqa: E731
    t = _land_and_sit(Commander(P.ParamStore(), StartPlan(arm_at_s=0.0)), bounce)
    assert t == pytest.approx(t_floor + 0.5 + LAND_RESET_S + 0.1 + 1.0, abs=0.03)


def test_commander_starts_the_reference_in_the_air():
    c = Commander(P.ParamStore(), StartPlan(arm_at_s=0.0, reference_at_s=0.0),
                  PaperCircle(0.0, 15.0, 20.0, 5.0))
    r = c.step(0.0, 10.2, 15.2, 3.14)
    assert c.mode == REFERENCE and r.x_d_m == pytest.approx(10.2)


def test_fast_decoder_agrees_with_pymavlink_and_refuses_what_it_cannot_vouch_for():
    m = new_parser(1, 51)
    msgs = [mavlink.MAVLink_hil_state_quaternion_message(5, [0.9, 0.1, 0.2, 0.3], 0.1, 0.2, 0.3, 474000000,
                                                         85000000, 488000, 10, -20, 30, 100, 100, 1, 2, 3),
            mavlink.MAVLink_hil_gps_message(4, 3, 473977420, 85455940, 488000, 30, 30, 10, 10, 0, 0, 0, 10, 0, 0),
            mavlink.MAVLink_hil_sensor_message(5, 0.1, 0.0, -9.8, 0, 0.02, 0, 0, 0, 0, 1013.1, 0, 488.3, 15.0, 0x3F, 0)]
    data = b"".join(pack(m, x) for x in msgs)
    kinds = [mavlink.MAVLink_hil_state_quaternion_message, mavlink.MAVLink_hil_gps_message,
             mavlink.MAVLink_hil_sensor_message]
    d = FastDecoder(kinds)
    fast = d.decode(data)
    slow, bad = parse_datagram(new_parser(1, 1), data)
    assert bad == 0 and len(fast) == len(slow) == 3
    for f, s in zip(fast, slow):
        assert f.get_msgId() == s.get_msgId()
        for name in s.ordered_fieldnames:
            assert getattr(f, name) == getattr(s, name)
    broken = bytearray(data)
    broken[15] ^= 0x01
    assert d.decode(bytes(broken)) is None                       # CRC
    assert d.decode(data[:-3]) is None                           # truncated
    other = pack(m, mavlink.MAVLink_statustext_message(6, b"hello", 0, 0))
    assert d.decode(data + other) is None                        # a kind it does not know


def test_plane_frame_projection_round_trips_and_follows_the_heading():
    f = PlaneFrame(47.0, 8.0, 400.0, 30.0)
    lat, lon, alt = f.to_global(120.0, 15.0, 2.0)
    x, y, z = f.to_plane(lat, lon, alt)
    assert (x, y, z) == pytest.approx((120.0, 2.0, 15.0), abs=1e-6)
    vn, ve, vd = f.vel_to_ned(3.0, 1.0)
    assert f.vel_to_plane(vn, ve, vd) == pytest.approx((3.0, 0.0, 1.0))
    th = 0.3
    assert pitch_from_quaternion(math.cos(th / 2), 0.0, math.sin(th / 2), 0.0) == pytest.approx(th)


def test_a_non_finite_state_never_reaches_the_rotors():
    ap = Autopilot(P.ParamStore(), StartPlan(arm_at_s=0.0), None, "truth", (0.0, 10.0, 0.0, 0.0, 0.0))
    good = VehicleState(0.0, 10.0, 0.0, 0.0, 0.0, 0.0)
    out = ap.tick(SensorFrame(0, 0.0, 0.0, -9.81, None, (), good)).output
    assert out.armed and 0.0 < out.left < 1.0
    bad = VehicleState(0.0, math.nan, 0.0, 0.0, 0.0, 0.0)
    res = ap.tick(SensorFrame(4000, 0.0, 0.0, -9.81, None, (), bad))
    out = res.output
    hover = 5.0 * 9.81 / 2 / 80.0
    # the fallback: level (no rate measured), descending: a little less than hover thrust
    assert out.left == pytest.approx(out.right) and 0.8 * hover < out.left < hover
    assert res.status.faults == 1 and [e.kind for e in res.events] == [EventKind.FAULT]
    assert "non-finite" in res.events[0].text
    out = ap.tick(SensorFrame(8000, 0.0, 0.0, -9.81, None, (), good)).output   # and recovers
    assert ap.faults == 1 and math.isfinite(out.left)


def _hover_frames(ap, vehicle, t0_us, n, z_m=10.0):
    """Run ``n`` ticks on truth at height ``z_m``, handing over the commands the handle took."""
    st = VehicleState(0.0, z_m, 0.0, 0.0, 0.0, 0.0)
    res = None
    events = []
    for k in range(n):
        res = ap.tick(SensorFrame(t0_us + 4000 * k, 0.0, 0.0, -9.81, None, (), st), vehicle.take())
        events.extend(res.events)
    return res, events


def test_commands_are_checked_at_once_and_carried_out_at_the_next_tick():
    from autopilot import messages as C
    ap = Autopilot(P.ParamStore({"COM_ARM_EKF": 0}), StartPlan(), None, "truth", (0.0, 10.0, 0.0, 0.0, 0.0))
    vehicle = ap.handle()
    assert vehicle.status.pre_arm_failure.startswith("no sensor data")
    v = vehicle.submit(C.Arm())
    assert not v.accepted and v.text.startswith("arming refused: no sensor data")
    _hover_frames(ap, vehicle, 0, 1)
    assert vehicle.submit(C.Takeoff(alt_m=900.0)).text.startswith("takeoff refused: altitude 900.0 m")
    assert vehicle.submit(C.Arm()).accepted and not vehicle.status.armed     # accepted, not yet done
    assert vehicle.submit(C.Arm()).text == "already armed"                    # the pending arm counts
    assert vehicle.submit(C.Hold()).text == "hold refused: not flying"
    assert not vehicle.tasked()
    assert vehicle.submit(C.Takeoff(alt_m=12.0)).accepted and vehicle.tasked()
    res, events = _hover_frames(ap, vehicle, 4000, 1)
    assert res.status.armed and res.status.mode == Mode.TAKEOFF and res.status.airborne
    assert [e.kind for e in events] == [EventKind.ARMED, EventKind.MODE_CHANGE, EventKind.MODE_CHANGE]
    assert events[-1].fields == {"from": "LANDED", "to": "TAKEOFF"} and events[-1].text == "mode LANDED -> TAKEOFF"
    assert not vehicle.submit(C.SetCurrent(3)).accepted                       # no mission
    assert vehicle.submit(C.Disarm()).text == "disarm refused: in flight (land first, or force)"


@pytest.mark.parametrize("act, mode, text", [(0, Mode.HOLD, "ground station lost"),
                                             (2, Mode.RTL, "ground station lost: rtl"),
                                             (3, Mode.LAND, "ground station lost: land")])
def test_ground_station_loss_is_the_commanders_reaction(act, mode, text):
    from autopilot import messages as C
    ap = Autopilot(P.ParamStore({"COM_GCSL_ACT": act}), StartPlan(arm_at_s=0.0), None, "truth",
                   (0.0, 10.0, 0.0, 0.0, 0.0))
    vehicle = ap.handle()
    _hover_frames(ap, vehicle, 0, 2)
    assert vehicle.status.mode == Mode.HOLD
    assert vehicle.submit(C.GcsLost()).accepted
    res, events = _hover_frames(ap, vehicle, 8000, 1)
    assert res.status.mode == mode
    fs = [e for e in events if e.kind == EventKind.FAILSAFE]
    assert [e.text for e in fs] == [text] and fs[0].fields["trigger"] == "gcs_lost"
    assert fs[0].t_s == pytest.approx(0.004)      # when it was detected: the tick before


def test_offboard_loss_holds_and_a_setpoint_is_data_taken_at_once():
    from autopilot import messages as C
    ap = Autopilot(P.ParamStore(), StartPlan(arm_at_s=0.0), None, "truth", (0.0, 10.0, 0.0, 0.0, 0.0))
    vehicle = ap.handle()
    _hover_frames(ap, vehicle, 0, 2)
    assert not vehicle.submit(C.Offboard(0.0)).accepted                       # no setpoint yet
    vehicle.submit(C.OffboardSetpoint(x_m=2.0, z_m=12.0, here=(0.0, 10.0)))
    assert vehicle.take() == ()                                               # applied, not queued
    assert not vehicle.submit(C.Offboard(99.0)).accepted                      # too old
    assert vehicle.submit(C.Offboard(0.1)).accepted
    res, _ = _hover_frames(ap, vehicle, 8000, 1)
    assert res.status.mode == Mode.OFFBOARD and res.output.reference.x_d_m == 2.0
    vehicle.submit(C.OffboardLost())
    res, events = _hover_frames(ap, vehicle, 12000, 1)
    assert res.status.mode == Mode.HOLD
    assert [e.text for e in events if e.kind == EventKind.FAILSAFE] == ["offboard setpoints lost: hold"]


def test_hil_decoding_gives_a_typed_frame_and_gps_fixes_in_the_plane():
    from autopilot.link.hil import decode
    home = PlaneFrame(47.397742, 8.545594, 488.0, 0.0)
    lat, lon, alt = home.to_global(12.0, 5.0)
    msgs = [mavlink.MAVLink_hil_gps_message(4, 3, int(round(lat * 1e7)), int(round(lon * 1e7)), int(round(alt * 1e3)),
                                            30, 40, 150, 100, 0, -50, 0, 10, 0, 0),
            mavlink.MAVLink_hil_sensor_message(5, 0.1, 0.0, -9.8, 0, 0.02, 0, 0, 0, 0, 1013.1, 0, 490.0, 15.0, 0x800, 0)]
    got = decode(msgs, home)
    assert got.frame.t_us == 5 and got.frame.baro_alt_m == pytest.approx(2.0) and got.frame.truth is None
    (g,) = got.gps
    assert (g.x_m, g.z_m) == pytest.approx((12.0, 5.0), abs=0.01) and (g.xd_mps, g.zd_mps) == pytest.approx((1.0, 0.5))
    assert (g.fix_type, g.eph, g.epv, g.vel_cmps, g.satellites) == (3, 30, 40, 150, 10) and not got.end
    assert decode([mavlink.MAVLink_heartbeat_message(2, 0, 0, 0, mavlink.MAV_STATE_POWEROFF, 3)], home).end
