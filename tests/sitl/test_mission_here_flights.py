"""Latitude/longitude 0/0 (ArduPilot, MAVProxy) or NaN (PX4) in a take-off, land or loiter item
mean "where the vehicle is when the item starts"; in a waypoint they are refused, and why.

A WPL 110 file flown over real UDP: take off and land where the vehicle is, at home and away
from it (the validation on its own is in unit/test_mission_here.py). The vehicle and the waits are
the tandem pytest plugin's."""
import math
import os
import time

import pytest

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import common as m  # noqa: E402

from gcs_tools import missionfile as MF  # noqa: E402
from gcs_tools.client import mission_download, mission_upload  # noqa: E402
from tandem_common.geo import PlaneFrame  # noqa: E402

HOME_LAT, HOME_LON, HOME_ALT = 47.397742, 8.545594, 488.0
HOME = PlaneFrame(HOME_LAT, HOME_LON, HOME_ALT, 0.0)
HERE_TEXT = "latitude/longitude 0/0 means 'here' only for take-off, land and loiter items"


def lat_of(x_m):
    return HOME.to_global(x_m, 0.0)[0]


# -- a WPL 110 file flown over real UDP ---------------------------------------------------------

def wpl(path, rows):
    """rows: (command, p1, latitude, longitude, altitude), GLOBAL_RELATIVE_ALT, as MAVProxy writes them."""
    lines = ["QGC WPL 110"]
    for i, (cmd, p1, lat, lon, alt) in enumerate(rows):
        lines.append("\t".join(str(v) for v in (i, 0, 3, cmd, f"{p1:.8f}", "0.00000000", "0.00000000",
                                                  "0.00000000", f"{lat:.8f}", f"{lon:.8f}", f"{alt:.6f}", 1)))
    path.write_text("\n".join(lines) + "\n")
    return str(path)


@pytest.fixture(scope="module")
def ground(tandem_sitl_module):
    """The tandem plugin's vehicle: a ground station (it beats while it reads) whose waits count
    simulated time."""
    return tandem_sitl_module("ground")


@pytest.fixture(scope="module")
def vehicle(ground):
    return ground.client


def _fly(gs, n_items, timeout_s=180.0):
    """Arm, start the mission, follow it until disarmed (simulated time); (items reached, [(x north, z up)])."""
    gs.param_set("COM_DISARM_PRFLT", -1)                 # lockstep-max: simulated time runs fast
    assert gs.command(m.MAV_CMD_SET_MESSAGE_INTERVAL, m.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 20000)[0] == 0   # 50 Hz
    track = []

    def follow(conn, msg):
        if msg.get_type() == "LOCAL_POSITION_NED":
            track.append((msg.x, -msg.z))
    gs.conn.message_hooks.append(follow)
    try:
        gs.arm()
        gs.start_mission()
        reached = gs.wait_mission_complete(timeout_s=timeout_s, disarmed=True)
    finally:
        gs.conn.message_hooks.remove(follow)
    assert sorted(reached) == list(range(n_items)), (reached, gs.texts[-5:])
    return reached, track


def test_wpl_file_with_takeoff_and_land_at_zero_flies_from_and_to_where_the_vehicle_is(vehicle, ground, tmp_path):
    v = vehicle
    # take off here to 4 m, 6 m ahead at 4 m, loiter here 5 s at 5 m (long enough for the track, sampled
    # at 50 Hz of wall time while lockstep runs some 20 times faster, to see it), land here
    rows = [(22, 0.0, 0.0, 0.0, 4.0),
            (16, 0.0, lat_of(6.0), HOME_LON, 4.0),
            (19, 5.0, 0.0, 0.0, 5.0),
            (21, 0.0, 0.0, 0.0, 0.0)]
    items = MF.load(wpl(tmp_path / "here.waypoints", rows))[MF.MISSION]
    assert [(it.x, it.y) for it in items if it.command != 16] == [(0.0, 0.0)] * 3
    assert mission_upload(v, items) == (0, "accepted")
    back = mission_download(v)                               # kept as sent: 0/0, not a computed place
    assert [(b.command, b.x, b.y) for b in back if b.command != 16] == [(22, 0.0, 0.0), (19, 0.0, 0.0),
                                                                        (21, 0.0, 0.0)]
    _, track = _fly(ground, len(rows))
    first_leg = next(i for i, (x, z) in enumerate(track) if x > 1.0)       # towards the waypoint
    x_stood = track[0][0]                      # where it stood (the estimate: GPS noise moves it off 0 on the ground)
    climb = [x for x, z in track[:first_leg] if 0.3 < z < 3.5]              # below the take-off altitude, 4 m
    assert climb and max(abs(x - x_stood) for x in climb) < 0.3, (x_stood, track[:first_leg])   # straight up from there
    assert max(z for x, z in track) == pytest.approx(5.0, abs=0.5)   # the loiter's altitude, here
    x_end, z_end = track[-1]
    assert abs(x_end - 6.0) < 1.0 and z_end < 0.3                # landed where it was, 6 m ahead

    # again from there (not home), PX4's way: NaN latitude/longitude sent as legacy MISSION_ITEM
    nan_items = [MF.Item(3, 22, (0.0, 0.0, 0.0, 0.0), math.nan, math.nan, 3.0),
                 MF.Item(3, 21, (0.0, 0.0, 0.0, 0.0), math.nan, math.nan, 0.0)]
    conn = v.conn
    conn.mav.mission_count_send(1, 1, len(nan_items), 0)
    end = time.monotonic() + 10
    while time.monotonic() < end:
        msg = conn.recv_match(type=["MISSION_REQUEST", "MISSION_REQUEST_INT", "MISSION_ACK"], blocking=True, timeout=5)
        assert msg is not None
        if msg.get_type() == "MISSION_ACK":
            assert msg.type == m.MAV_MISSION_ACCEPTED, v.texts[-3:]
            break
        it = nan_items[msg.seq]
        conn.mav.mission_item_send(1, 1, msg.seq, it.frame, it.command, 0, 1, *it.params, it.x, it.y, it.z, 0)
    _, track = _fly(ground, len(nan_items))
    assert max(z for x, z in track) > 2.5
    x0 = track[0][0]                                               # where it stood: 6 m ahead of home
    assert abs(x0 - 6.0) < 1.0
    assert all(abs(x - x0) < 1.0 for x, z in track), (x0, min(track), max(track))   # up and down there (home: 6 m off)


def test_wpl_file_with_a_waypoint_at_zero_is_refused_with_the_reason(vehicle, tmp_path):
    v = vehicle
    rows = [(22, 0.0, 0.0, 0.0, 4.0), (16, 0.0, 0.0, 0.0, 5.0)]
    code, text = mission_upload(v, MF.load(wpl(tmp_path / "wp0.waypoints", rows))[MF.MISSION])
    assert code == m.MAV_MISSION_INVALID_PARAM5_X and HERE_TEXT in text and "item 1" in text


def test_wpl_file_with_nan_positions_uploads_through_mission_item_int(vehicle, tmp_path):
    """MISSION_ITEM_INT cannot carry NaN: the client sends 0/0, which means the same to the vehicle."""
    v = vehicle
    path = tmp_path / "nan.waypoints"
    path.write_text("QGC WPL 110\n0\t0\t3\t22\t0\t0\t0\t0\tnan\tnan\t4\t1\n1\t0\t3\t21\t0\t0\t0\t0\tnan\tnan\t0\t1\n")
    items = MF.load(str(path))[MF.MISSION]
    assert all(math.isnan(it.x) and math.isnan(it.y) for it in items)
    assert mission_upload(v, items) == (0, "accepted")
    assert [(b.command, b.x, b.y, b.z) for b in mission_download(v)] == [(22, 0.0, 0.0, 4.0), (21, 0.0, 0.0, 0.0)]
    items[1] = MF.Item(3, 16, (0.0, 0.0, 0.0, 0.0), math.nan, math.nan, 5.0)      # a waypoint there: refused
    code, text = mission_upload(v, items)
    assert code == m.MAV_MISSION_INVALID_PARAM5_X and HERE_TEXT in text
