"""The ground-station link over real UDP: tandem sitl, pymavlink as a ground station would use it,
and the project's own client (tandem arm, takeoff, param ...)."""
import math
import os
import subprocess
import sys
import time

import pytest

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402
from pymavlink.dialects.v20 import common as m  # noqa: E402

from autopilot import params as P  # noqa: E402


@pytest.fixture(scope="module")
def sitl(sitl_process):
    _, port = sitl_process
    conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=255, dialect="common")
    hb = conn.wait_heartbeat(timeout=10)
    assert hb is not None
    yield conn, port, hb
    conn.close()


def _wait(conn, kind, cond=lambda msg: True, timeout=10.0):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        msg = conn.recv_match(type=kind, blocking=True, timeout=0.5)
        if msg is not None and cond(msg):
            return msg
    return None


def _command(conn, cmd, *params, confirmation=0, target=1):
    p = list(params) + [0.0] * (7 - len(params))
    conn.mav.command_long_send(target, 1, cmd, confirmation, *p)
    return _wait(conn, "COMMAND_ACK", lambda a: a.command == cmd, 3.0)


def _arm(conn, timeout=20.0):
    """Arm as a careful ground station does: wait until SYS_STATUS says the pre-arm checks pass
    (on a loaded machine the estimator may still be settling after the previous test's landing),
    then send the command; a refusal fails with the vehicle's reason."""
    ready = _wait(conn, "SYS_STATUS", lambda s: s.onboard_control_sensors_health & m.MAV_SYS_STATUS_PREARM_CHECK,
                  timeout)
    assert ready is not None, f"pre-arm checks did not pass within {timeout:g} s"
    conn.mav.command_long_send(1, 1, m.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
    ack, texts = None, []
    end = time.monotonic() + 3.0
    while ack is None and time.monotonic() < end:
        msg = conn.recv_match(type=["COMMAND_ACK", "STATUSTEXT"], blocking=True, timeout=0.5)
        if msg is not None and msg.get_type() == "STATUSTEXT":
            texts.append(msg.text)
        elif msg is not None and msg.command == m.MAV_CMD_COMPONENT_ARM_DISARM:
            ack = msg
    assert ack is not None and ack.result == m.MAV_RESULT_ACCEPTED, f"arm: {ack} {texts}"
    return ack


def test_heartbeat_and_identity(sitl):
    conn, _, hb = sitl
    assert hb.type == m.MAV_TYPE_QUADROTOR and hb.autopilot == m.MAV_AUTOPILOT_PX4   # see modes.py
    assert hb.get_srcSystem() == 1 and hb.get_srcComponent() == m.MAV_COMP_ID_AUTOPILOT1
    assert hb.base_mode & m.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED and not hb.base_mode & m.MAV_MODE_FLAG_SAFETY_ARMED
    assert (hb.custom_mode >> 16) & 0xFF == 4                      # PX4 layout: AUTO
    ack = _command(conn, m.MAV_CMD_REQUEST_MESSAGE, m.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
    assert ack.result == m.MAV_RESULT_ACCEPTED
    v = _wait(conn, "AUTOPILOT_VERSION")
    assert v.capabilities & m.MAV_PROTOCOL_CAPABILITY_MAVLINK2 and v.capabilities & m.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
    assert v.capabilities & m.MAV_PROTOCOL_CAPABILITY_MISSION_INT            # MAVSDK needs it for missions
    assert v.capabilities & m.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE and v.capabilities & m.MAV_PROTOCOL_CAPABILITY_MISSION_RALLY
    import autopilot.link.mav  # noqa: F401  (declares PROTOCOL_VERSION, which pymavlink's dialect lacks)
    assert _command(conn, m.MAV_CMD_REQUEST_PROTOCOL_VERSION).result == m.MAV_RESULT_ACCEPTED
    pv = _wait(conn, "PROTOCOL_VERSION")
    assert pv is not None and (pv.version, pv.min_version, pv.max_version) == (200, 200, 200)
    gps = _wait(conn, "GPS_RAW_INT", timeout=5.0)                 # what QGroundControl and MAVProxy show
    assert gps is not None and gps.fix_type >= 3 and gps.satellites_visible > 0
    assert abs(gps.lat * 1e-7 - 47.397742) < 1e-4 and abs(gps.lon * 1e-7 - 8.545594) < 1e-4
    hud = _wait(conn, "VFR_HUD", timeout=5.0)
    assert hud is not None and abs(hud.alt - 488.0) < 1.0 and hud.throttle == 0
    for kind in ("SYS_STATUS", "EXTENDED_SYS_STATE", "ATTITUDE", "LOCAL_POSITION_NED", "GLOBAL_POSITION_INT",
                 "HOME_POSITION"):
        assert _wait(conn, kind, timeout=5.0) is not None, kind


def test_commands_ack_once_unknown_unsupported_and_other_systems_ignored(sitl):
    conn, _, _ = sitl
    assert _command(conn, 31999).result == m.MAV_RESULT_UNSUPPORTED
    conn.mav.command_long_send(7, 1, m.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
    assert _wait(conn, "COMMAND_ACK", timeout=1.5) is None            # for system 7: not ours, no answer
    assert not _wait(conn, "HEARTBEAT").base_mode & m.MAV_MODE_FLAG_SAFETY_ARMED


def test_parameter_protocol(sitl):
    conn, _, _ = sitl
    conn.mav.param_request_list_send(1, 1)
    got = {}
    while len(got) < len(P.PARAMS):
        v = _wait(conn, "PARAM_VALUE", timeout=5.0)
        assert v is not None, f"{len(got)} of {len(P.PARAMS)}"
        assert v.param_count == len(P.PARAMS)
        got[v.param_index] = v.param_id
    assert [got[i] for i in range(len(P.PARAMS))] == [p.name for p in P.PARAMS]
    conn.mav.param_request_read_send(1, 1, b"CTL_LAM_TH", -1)
    assert _wait(conn, "PARAM_VALUE", lambda v: v.param_id == "CTL_LAM_TH").param_value == pytest.approx(6.0)
    conn.mav.param_set_send(1, 1, b"CTL_K_X", 7.5, m.MAV_PARAM_TYPE_REAL32)
    assert _wait(conn, "PARAM_VALUE", lambda v: v.param_id == "CTL_K_X").param_value == 7.5
    for bad, why in ((-3.0, "out of range"), (math.nan, "finite")):   # refused: the old value, and why
        conn.mav.param_set_send(1, 1, b"CTL_K_X", bad, m.MAV_PARAM_TYPE_REAL32)
        value = text = None
        end = time.monotonic() + 5.0
        while (value is None or text is None) and time.monotonic() < end:
            msg = conn.recv_match(type=["PARAM_VALUE", "STATUSTEXT"], blocking=True, timeout=0.5)
            if msg is not None and msg.get_type() == "PARAM_VALUE" and msg.param_id == "CTL_K_X":
                value = msg.param_value
            elif msg is not None and msg.get_type() == "STATUSTEXT" and "CTL_K_X" in msg.text:
                text = msg.text
        assert value == 7.5 and "refused" in text and why in text
    conn.mav.param_set_send(1, 1, b"NO_SUCH_PARAM", 1.0, m.MAV_PARAM_TYPE_REAL32)
    assert "NO_SUCH_PARAM" in _wait(conn, "STATUSTEXT", lambda t: "NO_SUCH" in t.text).text


def test_arm_take_off_hold_land_and_disarm(sitl):
    conn, _, _ = sitl
    # --lockstep-max runs simulated time ~25x faster than the wall clock: keep the vehicle armed
    # while this script (in wall time) gets to its take-off
    conn.mav.param_set_send(1, 1, b"COM_DISARM_PRFLT", -1.0, m.MAV_PARAM_TYPE_REAL32)
    assert _wait(conn, "PARAM_VALUE", lambda v: v.param_id == "COM_DISARM_PRFLT").param_value == -1.0
    _arm(conn)
    ack = _command(conn, m.MAV_CMD_COMPONENT_ARM_DISARM, 1, confirmation=1)   # a resend: acked again
    assert ack.result == m.MAV_RESULT_ACCEPTED
    assert _wait(conn, "HEARTBEAT", lambda h: h.base_mode & m.MAV_MODE_FLAG_SAFETY_ARMED) is not None
    assert _command(conn, m.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, 4.0).result == m.MAV_RESULT_ACCEPTED
    assert _wait(conn, "LOCAL_POSITION_NED", lambda p: abs(p.z + 4.0) < 0.3, timeout=20) is not None
    assert _wait(conn, "EXTENDED_SYS_STATE", lambda e: e.landed_state == m.MAV_LANDED_STATE_IN_AIR) is not None
    ack = _command(conn, m.MAV_CMD_COMPONENT_ARM_DISARM, 0)                   # disarm in flight: refused
    assert ack.result == m.MAV_RESULT_DENIED
    conn.mav.set_mode_send(1, m.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 9)         # ArduCopter LAND, as MAVProxy sends
    texts = []
    end = time.monotonic() + 30.0
    while time.monotonic() < end and "disarmed" not in texts:   # (a few simulated seconds: well under one of wall time)
        t = conn.recv_match(type="STATUSTEXT", blocking=True, timeout=0.5)
        if t is not None:
            texts.append(t.text)
    assert "mode HOLD -> LAND" in texts and "landed" in texts and "disarmed" in texts
    assert texts.index("mode HOLD -> LAND") < texts.index("landed") < texts.index("disarmed")
    assert _wait(conn, "HEARTBEAT", lambda h: not h.base_mode & m.MAV_MODE_FLAG_SAFETY_ARMED) is not None
    assert _wait(conn, "EXTENDED_SYS_STATE", lambda e: e.landed_state == m.MAV_LANDED_STATE_ON_GROUND) is not None


def test_message_interval_is_honoured(sitl):
    conn, _, _ = sitl
    assert _command(conn, m.MAV_CMD_SET_MESSAGE_INTERVAL, m.MAVLINK_MSG_ID_ATTITUDE, 20_000).result == m.MAV_RESULT_ACCEPTED
    n, end = 0, time.monotonic() + 1.0
    while time.monotonic() < end:
        if conn.recv_match(type="ATTITUDE", blocking=True, timeout=0.1) is not None:
            n += 1
    assert n >= 30                                    # 50 Hz asked (15 Hz by default)
    _command(conn, m.MAV_CMD_SET_MESSAGE_INTERVAL, m.MAVLINK_MSG_ID_ATTITUDE, 0)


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
    conn, _, _ = sitl
    for name, value in ((b"COM_DISARM_PRFLT", -1.0), (b"COM_OF_LOSS_T", 0.5)):
        conn.mav.param_set_send(1, 1, name, value, m.MAV_PARAM_TYPE_REAL32)
        assert _wait(conn, "PARAM_VALUE", lambda v: v.param_id == name.decode()).param_value == value

    def setpoint(x, z):
        conn.mav.set_position_target_local_ned_send(0, 1, 1, m.MAV_FRAME_LOCAL_NED, 0b0000_1111_1111_1000,
                                                    x, 0.0, -z, 0, 0, 0, 0, 0, 0, 0, 0)
    conn.mav.heartbeat_send(m.MAV_TYPE_GCS, m.MAV_AUTOPILOT_INVALID, 0, 0, m.MAV_STATE_ACTIVE)
    assert _command(conn, m.MAV_CMD_DO_SET_MODE, 1 | 128, 6, 0).result == m.MAV_RESULT_DENIED   # no setpoints yet
    _arm(conn)
    setpoint(0.0, 3.0)
    assert _command(conn, m.MAV_CMD_DO_SET_MODE, 1 | 128, 6, 0).result == m.MAV_RESULT_ACCEPTED   # PX4 OFFBOARD
    end = time.monotonic() + 20
    reached = False
    while time.monotonic() < end and not reached:          # stream setpoints at ~20 Hz: 3 m up, then 2 m ahead
        target = (0.0, 3.0) if time.monotonic() < end - 15 else (2.0, 3.0)
        setpoint(*target)
        conn.mav.heartbeat_send(m.MAV_TYPE_GCS, m.MAV_AUTOPILOT_INVALID, 0, 0, m.MAV_STATE_ACTIVE)
        p = conn.recv_match(type="LOCAL_POSITION_NED", blocking=True, timeout=0.05)
        reached = p is not None and target == (2.0, 3.0) and abs(p.x - 2.0) < 0.3 and abs(p.z + 3.0) < 0.3
    assert reached
    texts = []
    end = time.monotonic() + 5                              # the stream stops: hold
    while time.monotonic() < end and "offboard setpoints lost: hold" not in texts:
        conn.mav.heartbeat_send(m.MAV_TYPE_GCS, m.MAV_AUTOPILOT_INVALID, 0, 0, m.MAV_STATE_ACTIVE)
        t = conn.recv_match(type="STATUSTEXT", blocking=True, timeout=0.2)
        if t is not None:
            texts.append(t.text)
    assert "offboard setpoints lost: hold" in texts
    assert _command(conn, m.MAV_CMD_NAV_LAND).result == m.MAV_RESULT_ACCEPTED
    assert _wait(conn, "HEARTBEAT", lambda h: not h.base_mode & m.MAV_MODE_FLAG_SAFETY_ARMED, timeout=30) is not None


def test_ground_station_loss_while_flying_returns_to_launch(sitl):
    conn, _, _ = sitl
    for name, value in ((b"COM_GCS_TO", 1.0), (b"COM_GCSL_ACT", 2.0), (b"COM_DISARM_PRFLT", -1.0)):
        conn.mav.param_set_send(1, 1, name, value, m.MAV_PARAM_TYPE_REAL32)
        assert _wait(conn, "PARAM_VALUE", lambda v: v.param_id == name.decode()).param_value == value

    def beat():
        conn.mav.heartbeat_send(m.MAV_TYPE_GCS, m.MAV_AUTOPILOT_INVALID, 0, 0, m.MAV_STATE_ACTIVE)
    beat()
    _arm(conn)
    beat()
    assert _command(conn, m.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, 3.0).result == m.MAV_RESULT_ACCEPTED
    end = time.monotonic() + 20
    while time.monotonic() < end:                 # climb while the ground station keeps beating (on a loaded
                                                  # machine the silence may begin before the climb ends)
        beat()
        p = conn.recv_match(type="LOCAL_POSITION_NED", blocking=True, timeout=0.3)
        if p is not None and abs(p.z + 3.0) < 0.3:
            break
    texts, last = [], {}
    end = time.monotonic() + 60                   # now silence: lost after 1 s, then RTL and landing
    while time.monotonic() < end and "disarmed" not in texts:
        msg = conn.recv_match(type=["STATUSTEXT", "LOCAL_POSITION_NED", "HEARTBEAT"], blocking=True, timeout=0.5)
        if msg is None:
            continue
        last[msg.get_type()] = msg
        if msg.get_type() == "STATUSTEXT":
            texts.append(msg.text)
    seen = {k: v.to_dict() for k, v in last.items() if k != "STATUSTEXT"}
    assert "ground station lost: rtl" in texts and "disarmed" in texts, (texts, seen)
    assert any(t.startswith("mode ") and t.endswith(" -> RTL") for t in texts), texts
    beat()
    assert _wait(conn, "STATUSTEXT", lambda t: t.text == "ground station regained") is not None
    conn.mav.param_set_send(1, 1, b"COM_GCSL_ACT", 0.0, m.MAV_PARAM_TYPE_REAL32)


def test_mavlink_ftp_is_refused_at_once(sitl):
    """MAVLink FTP is not served: an open is answered with a NAK (FileNotFound) straight away, so
    clients that try FTP first fall back without waiting for their timeout."""
    import struct
    conn, _, _ = sitl
    req = struct.pack("<HBBBBBBI", 41, 0, 4, 0, 0, 0, 0, 0) + b"@PARAM/param.pck"   # OpenFileRO
    conn.mav.file_transfer_protocol_send(0, 1, 1, list(req.ljust(251, b"\0")))
    reply = _wait(conn, "FILE_TRANSFER_PROTOCOL", timeout=3.0)
    assert reply is not None and reply.target_system == 255
    seq, session, opcode, size, req_opcode = struct.unpack_from("<HBBBB", bytes(reply.payload))
    assert (seq, opcode, size, req_opcode, bytes(reply.payload)[12]) == (42, 129, 1, 4, 10)
