"""MAVSDK (4.x, in-process C++ core) as a user would fly the vehicle: parameters, arm, take off,
land, and missions (Mission and MissionRaw: upload, download, fly), against `tandem sitl` over real UDP."""
import math
import threading
import time

import pytest

mavsdk = pytest.importorskip("mavsdk")
from mavsdk import ComponentType, Configuration, Mavsdk  # noqa: E402
from mavsdk.plugins.action import Action, ActionError, ActionResult  # noqa: E402
from mavsdk.plugins.mission import Mission, MissionItem, MissionPlan  # noqa: E402
from mavsdk.plugins.mission_raw import MissionItem as MissionRawItem  # noqa: E402
from mavsdk.plugins.mission_raw import MissionRaw, MissionRawError, MissionRawResult  # noqa: E402
from mavsdk.plugins.param import Param  # noqa: E402
from mavsdk.plugins.telemetry import LandedState, Telemetry  # noqa: E402


def test_mavsdk_parameters_arm_takeoff_land(sitl_process):
    _, port = sitl_process
    m = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
    try:
        assert int(m.add_any_connection(f"udpin://127.0.0.1:{port}")) == 0
        s = m.first_autopilot(10.0)
        assert s is not None and s.is_connected()
        p = Param(s)
        assert p.get_param_float("CTL_LAM_TH") == pytest.approx(6.0)
        p.set_param_float("COM_DISARM_PRFLT", -1.0)       # lockstep-max: simulated time runs fast
        assert p.get_param_float("COM_DISARM_PRFLT") == -1.0
        t, a = Telemetry(s), Action(s)
        a.arm()
        a.set_takeoff_altitude(3.0)
        a.takeoff()
        end = time.monotonic() + 20
        while time.monotonic() < end and not abs(t.position().relative_altitude_m - 3.0) <= 0.3:   # (NaN until the first fix)
            time.sleep(0.1)
        assert abs(t.position().relative_altitude_m - 3.0) <= 0.3
        end = time.monotonic() + 3                        # armed shows in the next 1 Hz HEARTBEAT
        while time.monotonic() < end and not t.armed():
            time.sleep(0.1)
        assert t.armed()
        a.land()
        end = time.monotonic() + 20
        while time.monotonic() < end and t.armed():
            time.sleep(0.1)
        assert not t.armed() and t.position().relative_altitude_m < 0.3
    finally:
        m.destroy()


# -- missions ---------------------------------------------------------------------------------------
# Home of the `ground` scenario; heading 0, so the flight plane's x is north: a point x metres ahead
# is latitude HOME_LAT + degrees(x / R), on the home's longitude.
HOME_LAT, HOME_LON, R = 47.397742, 8.545594, 6378137.0


def _lat(x_m: float) -> float:
    return HOME_LAT + math.degrees(x_m / R)


def _connect(port: int):
    m = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
    assert int(m.add_any_connection(f"udpin://127.0.0.1:{port}")) == 0
    s = m.first_autopilot(10.0)
    assert s is not None and s.is_connected()
    return m, s


def _same(a: float, b: float, tol: float = 0.0) -> bool:
    """Equal within tol, NaN equal to NaN (MAVSDK's 'unused')."""
    return (math.isnan(a) and math.isnan(b)) or abs(a - b) <= tol


def _raw(seq, frame, command, p, x=0, y=0, z=0.0, current=0):
    return MissionRawItem(seq, frame, command, current, 1, *p, x, y, z, 0)


RAW_FIELDS = ("seq", "frame", "command", "current", "autocontinue", "param1", "param2", "param3", "param4",
              "x", "y", "z", "mission_type")


def _assert_raw_equal(got, want):
    assert len(got) == len(want)
    for g, w in zip(got, want):
        for f in RAW_FIELDS:
            assert _same(float(getattr(g, f)), float(getattr(w, f)), 1e-6), (f, str(g), str(w))


def test_mavsdk_mission_raw_upload_download_and_a_refusal(sitl_process):
    """MissionRaw: every field of every item comes back as sent (NaN included); an item off the
    flight plane is refused and the mission already there stays."""
    _, port = sitl_process
    m, s = _connect(port)
    try:
        raw = MissionRaw(s)
        nan = math.nan
        items = [_raw(0, 3, 22, (nan, nan, nan, nan), int(round(HOME_LAT * 1e7)), int(round(HOME_LON * 1e7)), 4.0,
                      current=1),                                                  # take-off to 4 m
                 _raw(1, 6, 16, (0.5, 0.8, 0.0, nan), int(round(_lat(6.0) * 1e7)), int(round(HOME_LON * 1e7)), 5.0),
                 _raw(2, 2, 178, (1.0, 3.0, -1.0, 0.0), z=nan),                    # change speed, MAVSDK's way
                 _raw(3, 3, 19, (1.0, 0.0, 0.0, nan), int(round(_lat(10.0) * 1e7)), int(round(HOME_LON * 1e7)), 6.0),
                 _raw(4, 1, 16, (0.0, 0.0, 0.0, nan), 120000000, 0, -3.0),        # LOCAL_NED: 12 m north, 3 m up
                 _raw(5, 6, 21, (nan, nan, nan, nan), int(round(_lat(12.0) * 1e7)), int(round(HOME_LON * 1e7)), 0.0)]
        raw.upload_mission(items)
        _assert_raw_equal(raw.download_mission(), items)
        off_plane = _raw(1, 6, 16, (0.0, 1.0, 0.0, nan), int(round(_lat(6.0) * 1e7)),
                         int(round((HOME_LON + math.degrees(8.0 / (R * math.cos(math.radians(HOME_LAT))))) * 1e7)), 5.0)
        with pytest.raises(MissionRawError) as refused:            # 8 m east of a north-going plane
            raw.upload_mission([items[0], off_plane])
        assert refused.value.result == MissionRawResult.INVALID_ARGUMENT    # MAV_MISSION_INVALID_PARAM6_Y
        _assert_raw_equal(raw.download_mission(), items)           # atomic: the old mission stays
    finally:
        m.destroy()


def test_mavsdk_mission_upload_download_fly_rtl(sitl_process):
    """The Mission plugin as a user flies it: take-off, three waypoints in the plane (one with a
    speed change, one fly-through), return to launch; downloaded back with Mission and MissionRaw,
    then flown: every item reached in order, each waypoint visited, landed at home and disarmed."""
    _, port = sitl_process
    m, s = _connect(port)
    try:
        Param(s).set_param_float("COM_DISARM_PRFLT", -1.0)       # lockstep-max: simulated time runs fast
        t, a, mission = Telemetry(s), Action(s), Mission(s)
        tko = MissionItem(_lat(0.0), HOME_LON, 4.0, acceptance_radius_m=1.0,     # (MAVSDK reads a take-off's
                          vehicle_action=MissionItem.VehicleAction.TAKEOFF)      # radius back as 1 m)
        wps = [MissionItem(_lat(5.0), HOME_LON, 6.0, acceptance_radius_m=0.5),  # not in line: a skipped one shows
               MissionItem(_lat(10.0), HOME_LON, 4.0, acceptance_radius_m=0.5, speed_m_s=3.0),
               MissionItem(_lat(15.0), HOME_LON, 5.0, acceptance_radius_m=0.5, is_fly_through=True)]
        plan = [tko, *wps]
        mission.set_return_to_launch_after_mission(True)
        mission.upload_mission(MissionPlan(plan))

        back = mission.download_mission().mission_items               # Mission's view, item by item
        assert len(back) == len(plan)
        for got, want in zip(back, plan):
            for f in ("latitude_deg", "longitude_deg"):
                assert _same(getattr(got, f), getattr(want, f), 2e-7), (f, str(got), str(want))
            for f in ("relative_altitude_m", "speed_m_s", "gimbal_pitch_deg", "gimbal_yaw_deg", "loiter_time_s",
                      "acceptance_radius_m", "yaw_deg", "camera_photo_distance_m"):
                assert _same(getattr(got, f), getattr(want, f), 1e-6), (f, str(got), str(want))
            assert (got.is_fly_through, got.camera_action, got.vehicle_action) == \
                   (want.is_fly_through, want.camera_action, want.vehicle_action)
        assert mission.get_return_to_launch_after_mission()

        # What MAVSDK 4 made of it on the wire (MissionRaw download): the take-off with NaN
        # parameters, waypoints with a 0.5 s hold unless fly-through, DO_CHANGE_SPEED after its
        # waypoint, an RTL at the end; global positions times 1e7, relative altitude (frame 3).
        nan, lon = math.nan, int(round(HOME_LON * 1e7))
        want = [_raw(0, 3, 22, (nan, nan, nan, nan), int(round(_lat(0.0) * 1e7)), lon, 4.0, current=1),
                _raw(1, 3, 16, (0.5, 0.5, 0.0, nan), int(round(_lat(5.0) * 1e7)), lon, 6.0),
                _raw(2, 3, 16, (0.5, 0.5, 0.0, nan), int(round(_lat(10.0) * 1e7)), lon, 4.0),
                _raw(3, 2, 178, (1.0, 3.0, -1.0, 0.0), z=nan),
                _raw(4, 3, 16, (0.0, 0.5, 0.0, nan), int(round(_lat(15.0) * 1e7)), lon, 5.0),
                _raw(5, 2, 20, (nan, nan, nan, nan))]
        _assert_raw_equal(MissionRaw(s).download_mission(), want)

        samples, progress, texts, lock = [], [], [], threading.Lock()

        def on_position(p, _):
            with lock:
                samples.append((time.monotonic(), math.radians(p.latitude_deg - HOME_LAT) * R,
                                math.radians(p.longitude_deg - HOME_LON) * R * math.cos(math.radians(HOME_LAT)),
                                p.relative_altitude_m))

        def on_progress(p, _):
            with lock:
                progress.append((p.current, p.total))

        t.set_rate_position(50.0)          # wall-clock rate: at ~25x simulated time, one sample each 0.5 s simulated
        t.subscribe_position(on_position)
        mission.subscribe_mission_progress(on_progress)
        t.subscribe_status_text(lambda st, _: texts.append(st.text))
        a.arm()
        mission.start_mission()

        def flew():                        # from the 50 Hz position: the 1 Hz in_air could miss a short flight
            with lock:
                return any(p[3] > 1.0 for p in samples)

        end = time.monotonic() + 90
        while time.monotonic() < end and not (flew() and not t.armed() and mission.is_mission_finished()):
            time.sleep(0.05)
        assert flew() and not t.armed(), texts
        assert mission.is_mission_finished()
        end = time.monotonic() + 5                                    # MISSION_CURRENT comes at 1 Hz
        while time.monotonic() < end and mission.mission_progress().current != len(plan):
            time.sleep(0.1)
        pr = mission.mission_progress()
        assert (pr.current, pr.total) == (len(plan), len(plan))
        with lock:
            seen, track = list(progress), list(samples)
        assert seen and all(b[0] >= a_[0] for a_, b in zip(seen, seen[1:])), seen    # never backwards
        # every MAVLink item (take-off, three waypoints, the speed change, the RTL) reached, in order
        reached = [int(x.rsplit(" ", 2)[1]) for x in texts if x.startswith("mission item ") and x.endswith(" reached")]
        assert reached == list(range(len(want))), texts
        # each position item was actually visited, in order (the vehicle may count a waypoint reached
        # after a timeout, so this is checked on the telemetry): each within its acceptance radius
        # (+ 0.3 m for the 0.5 s simulated between samples) after the one before it
        track = [p for p in track if math.isfinite(p[1]) and math.isfinite(p[3])]
        assert len(track) > 50
        i = 0
        for item in plan:
            x, z = math.radians(item.latitude_deg - HOME_LAT) * R, item.relative_altitude_m
            near = [j for j in range(i, len(track)) if math.hypot(track[j][1] - x, track[j][3] - z)
                    <= item.acceptance_radius_m + 0.3]
            assert near, (x, z, min(math.hypot(p[1] - x, p[3] - z) for p in track[i:]))
            i = near[0]
        assert max(abs(p[2]) for p in track) < 0.5                     # never off the plane
        assert max(p[3] for p in track) < 6.0 + 1.0                   # no overshoot above the highest item
        p = t.position()                                              # back home, on the ground
        assert abs(math.radians(p.latitude_deg - HOME_LAT) * R) < 1.0 and p.relative_altitude_m < 0.3
        end = time.monotonic() + 5                                    # EXTENDED_SYS_STATE comes at 1 Hz
        while time.monotonic() < end and t.landed_state() != LandedState.ON_GROUND:
            time.sleep(0.1)
        assert t.landed_state() == LandedState.ON_GROUND
        assert any("landed" in x for x in texts) and any("disarmed" in x for x in texts), texts
    finally:
        m.destroy()


def test_mavsdk_mission_with_delay_camera_and_gimbal_items_then_goto_and_speed(sitl_process):
    """What MAVSDK adds for loiter_time_s (NAV_DELAY 93), a gimbal pitch (1000/1001) and a photo
    (2000) is accepted: the delay holds, the payload items are passed over with a STATUSTEXT.
    Then Action.goto_location (DO_REPOSITION, AMSL altitude) moves the vehicle in the plane and
    set_current_speed (DO_CHANGE_SPEED) is taken; land."""
    _, port = sitl_process
    m, s = _connect(port)
    try:
        Param(s).set_param_float("COM_DISARM_PRFLT", -1.0)
        t, a, mission = Telemetry(s), Action(s), Mission(s)
        texts = []
        t.subscribe_status_text(lambda st, _: texts.append(st.text))
        t.set_rate_position(50.0)
        plan = [MissionItem(_lat(0.0), HOME_LON, 4.0, acceptance_radius_m=1.0,
                            vehicle_action=MissionItem.VehicleAction.TAKEOFF),
                MissionItem(_lat(4.0), HOME_LON, 5.0, acceptance_radius_m=0.5, loiter_time_s=2.0,
                            gimbal_pitch_deg=-30.0, camera_action=MissionItem.CameraAction.TAKE_PHOTO)]
        mission.set_return_to_launch_after_mission(False)
        mission.upload_mission(MissionPlan(plan))
        commands = [it.command for it in MissionRaw(s).download_mission()]
        assert 93 in commands and 2000 in commands and (1000 in commands or 1001 in commands), commands
        a.arm()
        mission.start_mission()
        end = time.monotonic() + 60
        while time.monotonic() < end and not mission.is_mission_finished():
            time.sleep(0.05)
        assert mission.is_mission_finished(), texts
        passed = [x for x in texts if "passed over" in x]
        assert any("command 2000" in x and "camera" in x for x in passed), texts
        assert any("gimbal" in x for x in passed), texts
        p = t.position()
        assert abs(math.radians(p.latitude_deg - HOME_LAT) * R - 4.0) < 0.8 and abs(p.relative_altitude_m - 5.0) < 0.8

        a.set_current_speed(1.5)
        home_amsl = p.absolute_altitude_m - p.relative_altitude_m
        a.goto_location(_lat(9.0), HOME_LON, home_amsl + 3.0, 0.0)   # 9 m ahead, 3 m up
        end = time.monotonic() + 30
        while time.monotonic() < end:
            p = t.position()
            if abs(math.radians(p.latitude_deg - HOME_LAT) * R - 9.0) < 0.4 and abs(p.relative_altitude_m - 3.0) < 0.4:
                break
            time.sleep(0.05)
        assert abs(math.radians(p.latitude_deg - HOME_LAT) * R - 9.0) < 0.4 and abs(p.relative_altitude_m - 3.0) < 0.4
        east = HOME_LON + math.degrees(10.0 / (R * math.cos(math.radians(HOME_LAT))))
        with pytest.raises(ActionError) as denied:                     # 10 m off the plane: denied
            a.goto_location(_lat(9.0), east, home_amsl + 3.0, 0.0)
        assert denied.value.result == ActionResult.COMMAND_DENIED
        assert any("off the flight plane" in x for x in texts[-5:]), texts
        a.land()
        end = time.monotonic() + 60
        while time.monotonic() < end and t.armed():
            time.sleep(0.1)
        assert not t.armed(), (t.position(), t.landed_state(), texts[-12:])   # (once in CI: still armed after 30 s)
    finally:
        m.destroy()
