"""Missions, fences and rally points over real UDP: upload, download, refusals, a lossy link,
pymavlink's mavwp, and flying a mission to completion (the tandem plugin's vehicle: its waits
count simulated time)."""
import math
import os
import time

import pytest

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavwp  # noqa: E402
from pymavlink.dialects.v20 import common as m  # noqa: E402

from gcs_tools import missionfile as MF  # noqa: E402
from gcs_tools.client import Vehicle, mission_clear, mission_download, mission_upload  # noqa: E402
from gcs_tools.relay import LossyRelay  # noqa: E402

HOME_LAT, HOME_LON, HOME_ALT = 47.397742, 8.545594, 488.0
R = 6378137.0


def lat_of(x_m):
    return HOME_LAT + math.degrees(x_m / R)


def lon_of(y_m):
    return HOME_LON + math.degrees(y_m / (R * math.cos(math.radians(HOME_LAT))))


def wpl(path, rows):
    """rows: (frame, command, p1, p2, x_m_north, y_m_east, z)."""
    lines = ["QGC WPL 110"]
    for i, (frame, cmd, p1, p2, xn, ye, z) in enumerate(rows):
        lines.append("\t".join(str(v) for v in (i, 0, frame, cmd, p1, p2, 0, 0, f"{lat_of(xn):.8f}",
                                                  f"{lon_of(ye):.8f}", z, 1)))
    path.write_text("\n".join(lines) + "\n")
    return str(path)


MISSION = [(3, 22, 0, 0, 0.0, 0.0, 4.0),        # take off to 4 m
           (3, 16, 0.5, 0.8, 6.0, 0.0, 5.0),    # waypoint 6 m ahead, 5 m up, hold 0.5 s
           (3, 178, 1, 3.0, 0.0, 0.0, 0.0),     # change speed to 3 m/s
           (3, 16, 0, 0, 12.0, 0.0, 3.0),       # waypoint
           (3, 21, 0, 0, 12.0, 0.0, 0.0)]       # land there


@pytest.fixture(scope="module")
def vehicle(tandem_sitl_module):
    """(the client, its ground station): the tandem plugin's vehicle, whose waits count simulated time."""
    gs = tandem_sitl_module("ground", gcs_heartbeat=False)
    yield gs.client, gs


def test_upload_download_compare_item_by_item(vehicle, tmp_path):
    v, _ = vehicle
    items = MF.load(wpl(tmp_path / "m.waypoints", MISSION))[MF.MISSION]
    assert mission_upload(v, items) == (0, "accepted")
    back = mission_download(v)
    assert len(back) == len(items)
    for a, b in zip(items, back):
        assert (a.frame, a.command, a.autocontinue) == (b.frame, b.command, b.autocontinue)
        assert a.params == pytest.approx(b.params) and a.z == pytest.approx(b.z)
        assert a.x == pytest.approx(b.x, abs=2e-7) and a.y == pytest.approx(b.y, abs=2e-7)


@pytest.mark.parametrize("row, result, words", [
    ((3, 16, 0, 0, 10.0, 8.0, 5.0), 11, "off the flight plane"),      # 8 m cross-track: INVALID_PARAM6_Y
    ((3, 84, 0, 0, 10.0, 0.0, 5.0), 3, "not supported"),              # VTOL takeoff: UNSUPPORTED
    ((10, 16, 0, 0, 10.0, 0.0, 5.0), 2, "frame 10"),                  # terrain frame: UNSUPPORTED_FRAME
    ((3, 16, -4, 0, 10.0, 0.0, 5.0), 6, "hold time"),                 # INVALID_PARAM1
])
def test_a_refused_item_names_its_fault_and_keeps_the_old_mission(vehicle, tmp_path, row, result, words):
    v, _ = vehicle
    good = MF.load(wpl(tmp_path / "g.waypoints", MISSION))[MF.MISSION]
    assert mission_upload(v, good)[0] == 0
    bad = MF.load(wpl(tmp_path / "b.waypoints", [MISSION[0], row]))[MF.MISSION]
    code, text = mission_upload(v, bad)
    assert code == result and words in text
    assert len(mission_download(v)) == len(good)                      # atomic: the old list stays


def test_fence_and_rally_lists_are_separate(vehicle, tmp_path):
    v, _ = vehicle
    plan = tmp_path / "f.plan"
    plan.write_text('''{"fileType": "Plan", "mission": {"items": []},
      "geoFence": {"circles": [{"circle": {"center": [%f, %f], "radius": 2.0}, "inclusion": false, "altitude": 5.0}],
                   "polygons": [{"polygon": [[%f, %f, 1.0], [%f, %f, 1.0], [%f, %f, 3.0]], "inclusion": false}]},
      "rallyPoints": {"points": [[%f, %f, 10.0]]}}''' % (lat_of(8), HOME_LON, lat_of(15), HOME_LON, lat_of(18),
                                                         HOME_LON, lat_of(16), HOME_LON, lat_of(-5), HOME_LON))
    lists = MF.load(str(plan))
    assert mission_upload(v, lists[MF.FENCE], MF.FENCE) == (0, "accepted")
    assert mission_upload(v, lists[MF.RALLY], MF.RALLY) == (0, "accepted")
    assert len(mission_download(v, MF.FENCE)) == 4 and len(mission_download(v, MF.RALLY)) == 1
    broken = [MF.Item(3, 5002, (3.0, 0, 0, 0), lat_of(1), HOME_LON, 1.0)]      # a polygon of 3 with 1 vertex
    code, text = mission_upload(v, broken, MF.FENCE)
    assert code == 6 and "vertex count" in text
    assert len(mission_download(v, MF.FENCE)) == 4
    assert mission_clear(v, MF.RALLY) == (0, "accepted") and mission_download(v, MF.RALLY) == []
    # (the fence's circle sits on the flights of the tests below: the planner would refuse their
    # waypoints next to it)
    assert mission_clear(v, MF.FENCE) == (0, "accepted") and mission_download(v, MF.FENCE) == []


def test_second_count_mid_upload_restarts_and_a_dropped_upload_is_abandoned(vehicle):
    v, _ = vehicle
    conn = v.conn
    good_len = len(mission_download(v))
    conn.mav.mission_count_send(1, 1, 3, 0)
    assert v.recv(["MISSION_REQUEST_INT"], 2.0).seq == 0
    conn.mav.mission_count_send(1, 1, 3, 0)                              # again: the upload starts over
    assert v.recv(["MISSION_REQUEST_INT"], 2.0).seq == 0
    ack = v.recv(["MISSION_ACK"], 5.0)                                   # then silence: the vehicle gives up
    assert ack is not None and ack.type == 15
    assert len(mission_download(v)) == good_len


def test_uploads_complete_exactly_through_a_lossy_link(vehicle):
    """20 % loss and 5 % duplication each way between a ground station and the vehicle."""
    v, _ = vehicle
    assert v.conn.recv_match(type="HEARTBEAT", blocking=True, timeout=5) is not None
    vehicle_addr = next(iter(v.conn.clients))          # where the vehicle sends from (udpin learns it)
    relay = LossyRelay(vehicle_addr, 0.20, 0.05, seed=7)
    lossy = None
    try:
        lossy = Vehicle(f"udpout:127.0.0.1:{relay.port}", 20.0, source_system=254)
        items = [MF.Item(3, 16, (0.0, 1.0, 0.0, 0.0), lat_of(1.0 + i), HOME_LON, 5.0 + (i % 7)) for i in range(60)]
        t0 = time.monotonic()
        code, words = mission_upload(lossy, items, 0, timeout_s=60.0)
        upload_s = time.monotonic() - t0
        assert code == 0, words
        back = mission_download(lossy, 0, timeout_s=60.0)
        assert [(b.command, round(b.z, 3)) for b in back] == [(a.command, round(a.z, 3)) for a in items]
        assert all(abs(a.x - b.x) < 2e-7 and abs(a.y - b.y) < 2e-7 for a, b in zip(items, back))
        assert upload_s < 30.0
    finally:
        if lossy is not None:
            lossy.close()
        relay.close()


def test_pymavlink_mavwp_file_and_a_plain_upload_loop(vehicle, tmp_path):
    """What a user script does: load a WPL file with mavwp and answer the vehicle's requests."""
    v, _ = vehicle
    loader = mavwp.MAVWPLoader()
    n = loader.load(wpl(tmp_path / "u.waypoints", MISSION))
    assert n == len(MISSION)
    conn = v.conn
    conn.mav.mission_count_send(1, 1, loader.count(), 0)
    while True:
        msg = conn.recv_match(type=["MISSION_REQUEST", "MISSION_REQUEST_INT", "MISSION_ACK"], blocking=True, timeout=5)
        assert msg is not None
        if msg.get_type() == "MISSION_ACK":
            assert msg.type == m.MAV_MISSION_ACCEPTED
            break
        wp = loader.wp(msg.seq)          # a legacy MISSION_ITEM, as mavwp gives it
        wp.target_system, wp.target_component = 1, 1
        conn.mav.send(wp)
    assert len(mission_download(v)) == len(MISSION)


def test_fly_the_mission_to_completion(vehicle, tmp_path):
    v, gs = vehicle
    gs.upload_mission(MF.load(wpl(tmp_path / "f.waypoints", MISSION))[MF.MISSION])
    gs.param_set("COM_DISARM_PRFLT", -1)                         # lockstep-max: simulated time runs fast
    gs.arm()
    gs.set_mode("MISSION")
    reached = gs.wait_mission_complete(timeout_s=180, disarmed=True)
    assert sorted(reached) == list(range(len(MISSION)))
    assert any("mission item 4 reached" in t for t in v.texts) or 4 in reached


def test_pause_continue_change_speed_and_flight_termination(vehicle, tmp_path):
    """DO_PAUSE_CONTINUE holds where the vehicle is and resumes the current item; DO_CHANGE_SPEED
    is taken; DO_FLIGHTTERMINATION cuts the rotors in flight (this test runs last: it drops the
    vehicle)."""
    v, gs = vehicle
    rows = [(3, 22, 0, 0, 0.0, 0.0, 3.0), (3, 16, 0, 0.5, 14.0, 0.0, 3.0), (3, 21, 0, 0, 14.0, 0.0, 0.0)]
    gs.upload_mission(MF.load(wpl(tmp_path / "p.waypoints", rows))[MF.MISSION])
    gs.param_set("COM_DISARM_PRFLT", -1)
    assert gs.command(m.MAV_CMD_DO_CHANGE_SPEED, 1, 20.0)[0] == m.MAV_RESULT_DENIED            # outside [0.1, 10]
    gs.arm()
    gs.start_mission()
    # (the last test left the vehicle 12 m ahead: it flies back to take off at home first)
    gs.wait_until(lambda s: s.mission_seq == 1 and s.north_m is not None and 2.0 < s.north_m < 8.0,
                  "on its way to the waypoint (item 1)", timeout_s=90)
    assert gs.command(m.MAV_CMD_DO_PAUSE_CONTINUE, 0)[0] == m.MAV_RESULT_ACCEPTED
    gs.wait_sim_s(5.0)                                             # braking
    x0 = gs.seen.north_m
    gs.wait_sim_s(5.0)
    assert abs(gs.seen.north_m - x0) < 0.5 and x0 < 12.0           # holding, short of the waypoint
    hb = gs.wait_message("HEARTBEAT")
    assert ((hb.custom_mode >> 16) & 0xFF, (hb.custom_mode >> 24) & 0xFF) == (4, 3)   # PX4 AUTO.LOITER
    assert gs.command(m.MAV_CMD_DO_PAUSE_CONTINUE, 1)[0] == m.MAV_RESULT_ACCEPTED
    assert gs.command(m.MAV_CMD_DO_CHANGE_SPEED, 1, 3.0)[0] == m.MAV_RESULT_ACCEPTED
    gs.wait_until(lambda s: 1 in s.reached, "mission item 1 reached", timeout_s=60)
    assert abs(gs.wait_message("LOCAL_POSITION_NED").x - 14.0) < 1.0
    n_texts = len(gs.texts)
    assert gs.command(m.MAV_CMD_DO_FLIGHTTERMINATION, 1)[0] == m.MAV_RESULT_ACCEPTED
    gs.wait_until(lambda s: not s.armed, "disarmed by the termination", timeout_s=10)
    gs.wait_text("flight termination", timeout_s=5, since=n_texts)    # (may come after the heartbeat)
