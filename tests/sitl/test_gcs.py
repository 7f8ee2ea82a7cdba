"""The ground-station link over real UDP: tandem sitl, pymavlink as a ground station would use it,
and the project's own client (tandem arm, takeoff, param ...). The vehicle and the waits are the
tandem pytest plugin's (gcs_tools/pytest_plugin.py): waits count simulated time, so a loaded
machine makes them slower, not fail."""
import math
import os
import subprocess
import sys
import time

import pytest

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import common as m  # noqa: E402

from autopilot import params as P  # noqa: E402


@pytest.fixture(scope="module")
def sitl(tandem_sitl_module):
    """(ground station, its port, the first heartbeat): the tandem plugin's vehicle, a silent
    ground station (no heartbeat of its own: the tests that need one send it)."""
    gs = tandem_sitl_module("ground", gcs_heartbeat=False)
    yield gs, gs.run.gcs_port, gs.wait_message("HEARTBEAT")


def test_heartbeat_and_identity(sitl):
    gs, _, hb = sitl
    assert hb.type == m.MAV_TYPE_QUADROTOR and hb.autopilot == m.MAV_AUTOPILOT_PX4   # see modes.py
    assert hb.get_srcSystem() == 1 and hb.get_srcComponent() == m.MAV_COMP_ID_AUTOPILOT1
    assert hb.base_mode & m.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED and not hb.base_mode & m.MAV_MODE_FLAG_SAFETY_ARMED
    assert (hb.custom_mode >> 16) & 0xFF == 4                      # PX4 layout: AUTO
    assert gs.command(m.MAV_CMD_REQUEST_MESSAGE, m.MAVLINK_MSG_ID_AUTOPILOT_VERSION)[0] == m.MAV_RESULT_ACCEPTED
    v = gs.wait_message("AUTOPILOT_VERSION")
    assert v.capabilities & m.MAV_PROTOCOL_CAPABILITY_MAVLINK2 and v.capabilities & m.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
    assert v.capabilities & m.MAV_PROTOCOL_CAPABILITY_MISSION_INT            # MAVSDK needs it for missions
    assert v.capabilities & m.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE and v.capabilities & m.MAV_PROTOCOL_CAPABILITY_MISSION_RALLY
    import autopilot.link.mav  # noqa: F401  (declares PROTOCOL_VERSION, which pymavlink's dialect lacks)
    assert gs.command(m.MAV_CMD_REQUEST_PROTOCOL_VERSION)[0] == m.MAV_RESULT_ACCEPTED
    pv = gs.wait_message("PROTOCOL_VERSION")
    assert (pv.version, pv.min_version, pv.max_version) == (200, 200, 200)
    gps = gs.wait_message("GPS_RAW_INT", timeout_s=5.0)          # what QGroundControl and MAVProxy show
    assert gps.fix_type >= 3 and gps.satellites_visible > 0
    assert abs(gps.lat * 1e-7 - 47.397742) < 1e-4 and abs(gps.lon * 1e-7 - 8.545594) < 1e-4
    hud = gs.wait_message("VFR_HUD", timeout_s=5.0)
    assert abs(hud.alt - 488.0) < 1.0 and hud.throttle == 0
    for kind in ("SYS_STATUS", "EXTENDED_SYS_STATE", "ATTITUDE", "LOCAL_POSITION_NED", "GLOBAL_POSITION_INT",
                 "HOME_POSITION"):
        gs.wait_message(kind, timeout_s=5.0)


def test_commands_ack_once_unknown_unsupported_and_other_systems_ignored(sitl):
    gs, _, _ = sitl
    assert gs.command(31999)[0] == m.MAV_RESULT_UNSUPPORTED
    gs.conn.mav.command_long_send(7, 1, m.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
    assert gs.wait_message("COMMAND_ACK", timeout_s=1.5, missing_ok=True) is None   # for system 7: not ours
    assert not gs.wait_message("HEARTBEAT").base_mode & m.MAV_MODE_FLAG_SAFETY_ARMED


def _param_value(gs, name):
    return gs.wait_message("PARAM_VALUE", lambda v: v.param_id == name).param_value


def test_parameter_protocol(sitl):
    gs, _, _ = sitl
    conn = gs.conn
    conn.mav.param_request_list_send(1, 1)
    got = {}
    while len(got) < len(P.PARAMS):
        v = gs.wait_message("PARAM_VALUE", timeout_s=5.0)
        assert v.param_count == len(P.PARAMS)
        got[v.param_index] = v.param_id
    assert [got[i] for i in range(len(P.PARAMS))] == [p.name for p in P.PARAMS]
    conn.mav.param_request_read_send(1, 1, b"CTL_LAM_TH", -1)
    assert _param_value(gs, "CTL_LAM_TH") == pytest.approx(6.0)
    conn.mav.param_set_send(1, 1, b"CTL_K_X", 7.5, m.MAV_PARAM_TYPE_REAL32)
    assert _param_value(gs, "CTL_K_X") == 7.5
    for bad, why in ((-3.0, "out of range"), (math.nan, "finite")):   # refused: the old value, and why
        n = len(gs.texts)
        conn.mav.param_set_send(1, 1, b"CTL_K_X", bad, m.MAV_PARAM_TYPE_REAL32)
        assert _param_value(gs, "CTL_K_X") == 7.5
        text = gs.wait_text("CTL_K_X", timeout_s=5.0, since=n)
        assert "refused" in text and why in text
    n = len(gs.texts)
    conn.mav.param_set_send(1, 1, b"NO_SUCH_PARAM", 1.0, m.MAV_PARAM_TYPE_REAL32)
    assert "NO_SUCH_PARAM" in gs.wait_text("NO_SUCH", since=n)


def test_arm_take_off_hold_land_and_disarm(sitl):
    gs, _, _ = sitl
    conn = gs.conn
    # --lockstep-max runs simulated time ~25x faster than the wall clock: keep the vehicle armed
    # while this script (in wall time) gets to its take-off
    gs.param_set("COM_DISARM_PRFLT", -1.0)
    gs.arm()                                           # once the pre-arm checks pass (SYS_STATUS)
    conn.mav.command_long_send(1, 1, m.MAV_CMD_COMPONENT_ARM_DISARM, 1, 1, 0, 0, 0, 0, 0, 0)   # a resend
    ack = gs.wait_message("COMMAND_ACK", lambda a: a.command == m.MAV_CMD_COMPONENT_ARM_DISARM)
    assert ack.result == m.MAV_RESULT_ACCEPTED                                 # acked again
    gs.wait_message("HEARTBEAT", lambda h: h.base_mode & m.MAV_MODE_FLAG_SAFETY_ARMED)
    gs.takeoff(4.0)
    gs.wait_altitude(4.0, tol_m=0.3, timeout_s=30)
    gs.wait_message("EXTENDED_SYS_STATE", lambda e: e.landed_state == m.MAV_LANDED_STATE_IN_AIR)
    assert gs.disarm(check=False)[0] == m.MAV_RESULT_DENIED                   # disarm in flight: refused
    n = len(gs.texts)
    conn.mav.set_mode_send(1, m.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 9)         # ArduCopter LAND, as MAVProxy sends
    gs.wait_text("disarmed", timeout_s=60, since=n)
    texts = gs.texts[n:]
    assert "mode HOLD -> LAND" in texts and "landed" in texts and "disarmed" in texts
    assert texts.index("mode HOLD -> LAND") < texts.index("landed") < texts.index("disarmed")
    gs.wait_message("HEARTBEAT", lambda h: not h.base_mode & m.MAV_MODE_FLAG_SAFETY_ARMED)
    gs.wait_message("EXTENDED_SYS_STATE", lambda e: e.landed_state == m.MAV_LANDED_STATE_ON_GROUND)


def test_message_interval_is_honoured(sitl):
    gs, _, _ = sitl
    assert gs.command(m.MAV_CMD_SET_MESSAGE_INTERVAL, m.MAVLINK_MSG_ID_ATTITUDE, 20_000)[0] == m.MAV_RESULT_ACCEPTED
    n, end = 0, time.monotonic() + 1.0                # (the vehicle streams on the wall clock)
    while time.monotonic() < end:
        if gs.client.recv(["ATTITUDE"], 0.1) is not None:
            n += 1
    assert n >= 30                                    # 50 Hz asked (15 Hz by default)
    gs.command(m.MAV_CMD_SET_MESSAGE_INTERVAL, m.MAVLINK_MSG_ID_ATTITUDE, 0)


def test_the_tandem_client_commands(sitl, tmp_path):
    _, port, _ = sitl
    base = [sys.executable, "-m", "gcs_tools.cli"]
    c = ["--connect", f"udpin:127.0.0.1:{port}"]

    def run(*args):
        return subprocess.run(base + list(args) + c, capture_output=True, text=True, timeout=60)
    r = run("param", "set", "CTL_K_X", "-1")
    assert r.returncode == 1 and "refused" in r.stdout and "range" in r.stdout
    r = run("param", "get", "CTL_LAM_X")
    assert r.returncode == 0 and r.stdout.split() == ["CTL_LAM_X", "2"]
    f = tmp_path / "p.txt"
    assert run("param", "save", str(f)).returncode == 0 and "CTL_K_TH" in f.read_text()
    f.write_text("CTL_K_Z 6.5\nCTL_K_X bad\n")
    r = run("param", "load", str(f))
    assert r.returncode == 1 and "expected 'NAME VALUE'" in r.stderr
    assert run("param", "get", "CTL_K_Z").stdout.split() == ["CTL_K_Z", "6.5"]
    r = run("mode", "MISSION")
    assert r.returncode == 1 and "denied" in r.stdout and "not armed" in r.stdout
    r = run("land")
    assert r.returncode == 1 and "not flying" in r.stdout


def test_offboard_setpoints_fly_the_vehicle_and_their_loss_holds(sitl):
    gs, _, _ = sitl
    conn = gs.conn
    for name, value in (("COM_DISARM_PRFLT", -1.0), ("COM_OF_LOSS_T", 0.5)):
        gs.param_set(name, value)

    def setpoint(x, z):
        conn.mav.set_position_target_local_ned_send(0, 1, 1, m.MAV_FRAME_LOCAL_NED, 0b0000_1111_1111_1000,
                                                    x, 0.0, -z, 0, 0, 0, 0, 0, 0, 0, 0)
    conn.mav.heartbeat_send(m.MAV_TYPE_GCS, m.MAV_AUTOPILOT_INVALID, 0, 0, m.MAV_STATE_ACTIVE)
    assert gs.command(m.MAV_CMD_DO_SET_MODE, 1 | 128, 6, 0)[0] == m.MAV_RESULT_DENIED   # no setpoints yet
    gs.arm()
    setpoint(0.0, 3.0)
    assert gs.command(m.MAV_CMD_DO_SET_MODE, 1 | 128, 6, 0)[0] == m.MAV_RESULT_ACCEPTED   # PX4 OFFBOARD
    # the setpoint stream and its loss (COM_OF_LOSS_T) are wall time: ~20 Hz of setpoints, 3 m up,
    # then 2 m ahead
    end = time.monotonic() + 20
    reached = False
    while time.monotonic() < end and not reached:
        target = (0.0, 3.0) if time.monotonic() < end - 15 else (2.0, 3.0)
        setpoint(*target)
        conn.mav.heartbeat_send(m.MAV_TYPE_GCS, m.MAV_AUTOPILOT_INVALID, 0, 0, m.MAV_STATE_ACTIVE)
        p = gs.client.recv(["LOCAL_POSITION_NED"], 0.05)
        reached = p is not None and target == (2.0, 3.0) and abs(p.x - 2.0) < 0.3 and abs(p.z + 3.0) < 0.3
    assert reached, gs.seen.describe()
    n = len(gs.texts)                                          # the stream stops: hold
    gs.wait_text("offboard setpoints lost: hold", since=n)
    gs.land()
    gs.wait_until(lambda s: not s.armed, "disarmed after the landing", timeout_s=60)


def test_ground_station_loss_while_flying_returns_to_launch(sitl):
    gs, _, _ = sitl
    # the ground station beats once a second (as MAVSDK does): lost after 2 s without (wall time)
    for name, value in (("COM_GCS_TO", 2.0), ("COM_GCSL_ACT", 2.0), ("COM_DISARM_PRFLT", -1.0)):
        gs.param_set(name, value)
    gs.gcs_heartbeat = True                       # a ground station that beats while it reads
    gs.arm()
    gs.takeoff(3.0)
    gs.wait_altitude(3.0, timeout_s=30)           # the climb (simulated time), the heartbeat going
    gs.gcs_heartbeat = False                      # now silence: lost after 2 s (wall time), then RTL and landing
    n = len(gs.texts)
    gs.wait_text("disarmed", timeout_s=300, since=n, wall_timeout_s=180)
    texts = gs.texts[n:]
    assert "ground station lost: rtl" in texts, texts
    assert any(t.startswith("mode ") and t.endswith(" -> RTL") for t in texts), texts
    gs.gcs_heartbeat = True
    gs.wait_text("ground station regained")
    gs.gcs_heartbeat = False
    gs.param_set("COM_GCSL_ACT", 0)


def test_mavlink_ftp_is_refused_at_once(sitl):
    """MAVLink FTP is not served: an open is answered with a NAK (FileNotFound) straight away, so
    clients that try FTP first fall back without waiting for their timeout."""
    import struct
    gs, _, _ = sitl
    req = struct.pack("<HBBBBBBI", 41, 0, 4, 0, 0, 0, 0, 0) + b"@PARAM/param.pck"   # OpenFileRO
    gs.conn.mav.file_transfer_protocol_send(0, 1, 1, list(req.ljust(251, b"\0")))
    reply = gs.wait_message("FILE_TRANSFER_PROTOCOL", timeout_s=3.0)
    assert reply.target_system == 255
    seq, session, opcode, size, req_opcode = struct.unpack_from("<HBBBB", bytes(reply.payload))
    assert (seq, opcode, size, req_opcode, bytes(reply.payload)[12]) == (42, 129, 1, 4, 10)
