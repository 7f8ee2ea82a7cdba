"""Mode names as ground stations show them, and the MAVLink standard-modes messages.

The vehicle says MAV_AUTOPILOT_PX4 (why: tandem_common/modes.py). Checked here: the declared
AVAILABLE_MODES and CURRENT_MODE against the spec's field list (CRC extra computed with
pymavlink's generator, and decoded by pymavlink's own development dialect); pymavlink's
mode_string_v10 (MAVProxy's) naming our heartbeats; a reference flight over real UDP read by a
pymavlink script (CURRENT_MODE on each change, AVAILABLE_MODES naming REFERENCE apart from
MISSION, tandem fly's progress note); MAVProxy printing the mode names of a flight it commands.
"""
import os
import re
import shutil
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402
from pymavlink.dialects.v20 import common as m  # noqa: E402
from pymavlink.dialects.v20 import development as dev  # noqa: E402

from autopilot.link import mav as MAV  # noqa: E402
from autopilot.link import telemetry as T  # noqa: E402
from conftest import free_udp_port  # noqa: E402
from tandem_common import modes as M  # noqa: E402
from tandem_common.children import stop as stop_children  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent.parent
DEV_XML = Path(dev.__file__).with_suffix(".xml")


def test_declared_messages_follow_the_spec_field_lists_and_crc_extra():
    from pymavlink.generator import mavparse
    spec = {msg.id: msg for msg in mavparse.MAVXML(str(DEV_XML), mavparse.PROTOCOL_2_0).message}
    for ours in (MAV.MAVLink_available_modes_message, MAV.MAVLink_current_mode_message):
        s = spec[ours.id]
        assert s.name == ours.msgname
        assert ours.crc_extra == s.crc_extra                               # computed from the field list
        assert ours.fieldnames == s.fieldnames and ours.ordered_fieldnames == s.ordered_fieldnames
        assert ours.unpacker.size == s.wire_length
        gen = dev.mavlink_map[ours.id]                                     # pymavlink's generated class
        assert (ours.crc_extra, ours.unpacker.format, ours.orders) == (gen.crc_extra, gen.unpacker.format, gen.orders)
    assert m.mavlink_map[435] is MAV.MAVLink_available_modes_message     # registered for decoding


def test_declared_messages_round_trip_through_pymavlink_s_own_decoder():
    sender = MAV.new_parser(1, 1)
    a = MAV.MAVLink_available_modes_message(8, 5, 0, M.REPORTED[M.REFERENCE], 2, b"REFERENCE")
    c = MAV.MAVLink_current_mode_message(6, M.REPORTED[M.MISSION], 0)
    data = bytes(a.pack(sender)) + bytes(c.pack(sender))
    theirs = dev.MAVLink(None)
    got = theirs.parse_buffer(data)
    assert [g.get_type() for g in got] == ["AVAILABLE_MODES", "CURRENT_MODE"]
    assert (got[0].number_modes, got[0].mode_index, got[0].standard_mode, got[0].custom_mode, got[0].properties,
            got[0].mode_name) == (8, 5, 0, M.REPORTED[M.REFERENCE], 2, "REFERENCE")
    assert (got[1].standard_mode, got[1].custom_mode, got[1].intended_custom_mode) == (6, M.REPORTED[M.MISSION], 0)
    back = MAV.new_parser(2, 1).parse_buffer(data)                        # and the vehicle's own dialect
    assert back[0].mode_name == "REFERENCE" and back[1].custom_mode == M.REPORTED[M.MISSION]


def test_mode_numbers_standard_modes_and_the_names_pymavlink_gives():
    assert M.STANDARD == {M.HOLD: m.MAV_STANDARD_MODE_POSITION_HOLD, M.RTL: m.MAV_STANDARD_MODE_SAFE_RECOVERY,
                          M.MISSION: m.MAV_STANDARD_MODE_MISSION, M.LAND: m.MAV_STANDARD_MODE_LAND,
                          M.TAKEOFF: m.MAV_STANDARD_MODE_TAKEOFF}
    assert M.REPORTED[M.REFERENCE] != M.REPORTED[M.MISSION]
    reported = [M.REPORTED[mode] for mode, _ in M.AVAILABLE]
    assert len(set(reported)) == len(reported) == len(set(M.REPORTED.values()))    # one entry per custom mode
    for mode in M.Mode:
        want = M.LANDED if mode == M.LANDED else mode
        assert M.by_custom_mode(M.REPORTED[mode], armed=mode == M.LANDED) == want
    # pymavlink's mode_string_v10 (MAVProxy's flight mode) on the vehicle's heartbeat
    names = {M.TAKEOFF: "TAKEOFF", M.HOLD: "LOITER", M.MISSION: "MISSION", M.RTL: "RTL", M.LAND: "LAND",
             M.OFFBOARD: "OFFBOARD"}
    for mode, name in names.items():
        hb = m.MAVLink_heartbeat_message(m.MAV_TYPE_QUADROTOR, m.MAV_AUTOPILOT_PX4, 1 | 128, M.REPORTED[mode], 4, 3)
        assert mavutil.mode_string_v10(hb) == name
    # the standard-modes answers: every mode, by index, names and selectability
    allm = T.available_modes(0)
    assert [a.mode_name for a in allm] == [str(mode) for mode, _ in M.AVAILABLE]
    assert [a.mode_index for a in allm] == list(range(1, len(allm) + 1)) and {a.number_modes for a in allm} == {8}
    ref = next(a for a in allm if a.mode_name == "REFERENCE")
    mis = next(a for a in allm if a.mode_name == "MISSION")
    assert (ref.standard_mode, ref.properties) == (m.MAV_STANDARD_MODE_NON_STANDARD, 2)
    assert (mis.standard_mode, mis.properties) == (m.MAV_STANDARD_MODE_MISSION, 0)
    assert [a.mode_name for a in T.available_modes(ref.mode_index)] == ["REFERENCE"]
    assert T.available_modes(99) == []
    cm = T.current_mode(M.REFERENCE)
    assert (cm.standard_mode, cm.custom_mode) == (0, ref.custom_mode)


def test_fly_progress_names_a_reference_flight_reference():
    from gcs_tools.fly import _Follow
    f = _Follow(0)
    f.see(m.MAVLink_heartbeat_message(m.MAV_TYPE_QUADROTOR, m.MAV_AUTOPILOT_PX4, 1 | 128, M.REPORTED[M.REFERENCE], 4, 3))
    assert f.note() == "REFERENCE armed"
    f.see(m.MAVLink_heartbeat_message(m.MAV_TYPE_QUADROTOR, m.MAV_AUTOPILOT_PX4, 1 | 128, M.REPORTED[M.MISSION], 4, 3))
    assert f.note() == "MISSION armed"


def _sitl(scenario: str, port: int, out: Path, *extra: str) -> subprocess.Popen:
    p = subprocess.Popen([sys.executable, "-m", "gcs_tools.cli", "sitl", scenario, *extra, "--gcs", f"127.0.0.1:{port}",
                          "--sim-port", "0", "--vehicle-port", "0", "--out", str(out)],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT)
    line = p.stdout.readline()
    assert "ready" in line, line + p.stderr.read()
    return p


def _stop(p: subprocess.Popen) -> None:
    stop_children(p, wait_s=30, collect=True)


def _command(conn, cmd, *params, timeout=3.0):
    p = list(params) + [0.0] * (7 - len(params))
    conn.mav.command_long_send(1, 1, cmd, 0, *p)
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        a = conn.recv_match(type="COMMAND_ACK", blocking=True, timeout=0.3)
        if a is not None and a.command == cmd:
            return a
    return None


def test_a_reference_flight_read_by_a_pymavlink_script(tmp_path):
    """The short step scenario (take off to 3 m, a 2 m step at 8 s: a built-in reference), at
    lockstep speed, read by a script with pymavlink's development dialect (which has the
    standard-modes messages)."""
    port = free_udp_port()
    conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=250, dialect="development")
    p = _sitl(str(ROOT / "tests" / "data" / "step.toml"), port, tmp_path / "run", "--lockstep-max")
    try:
        # what the vehicle said from its start (the socket was bound before): CURRENT_MODE at each
        # change, the heartbeats with pymavlink's names (MAVProxy's), until the reference starts
        current, beats = [], []
        end = time.monotonic() + 60
        while time.monotonic() < end and not any(c.custom_mode == M.REPORTED[M.REFERENCE] for c in current):
            msg = conn.recv_match(type=["CURRENT_MODE", "HEARTBEAT"], blocking=True, timeout=0.5)
            if msg is None:
                continue
            if msg.get_type() == "HEARTBEAT":
                assert msg.autopilot == m.MAV_AUTOPILOT_PX4
                beats.append(conn.flightmode)
            else:
                current.append(msg)
        # AVAILABLE_MODES: all of them (param2 0), one by index, and a refusal
        assert _command(conn, m.MAV_CMD_REQUEST_MESSAGE, 435, 0).result == m.MAV_RESULT_ACCEPTED
        modes = {}
        end = time.monotonic() + 5
        while len(modes) < 8 and time.monotonic() < end:
            a = conn.recv_match(type="AVAILABLE_MODES", blocking=True, timeout=0.5)
            if a is not None:
                modes[a.mode_index] = a
        assert sorted(a.mode_name for a in modes.values()) == sorted(str(mode) for mode, _ in M.AVAILABLE)
        by_custom = {a.custom_mode: a for a in modes.values()}
        assert len(by_custom) == 8                       # REFERENCE and MISSION apart
        assert _command(conn, m.MAV_CMD_REQUEST_MESSAGE, 435, 5).result == m.MAV_RESULT_ACCEPTED
        one = conn.recv_match(type="AVAILABLE_MODES", blocking=True, timeout=3)
        assert one is not None and one.mode_index == 5 and one.mode_name == modes[5].mode_name
        assert _command(conn, m.MAV_CMD_REQUEST_MESSAGE, 435, 99).result == m.MAV_RESULT_DENIED
        assert _command(conn, m.MAV_CMD_REQUEST_MESSAGE, 436).result == m.MAV_RESULT_ACCEPTED
        # the flight's modes in order, named through AVAILABLE_MODES: each change was sent at once
        # (at lockstep speed the take-off lasts well under the 1 s of the stream)
        seen = []
        for c in current:
            entry = by_custom[c.custom_mode]
            assert c.standard_mode == entry.standard_mode
            if not seen or seen[-1] != entry.mode_name:
                seen.append(entry.mode_name)
        assert seen == ["STANDBY", "TAKEOFF", "HOLD", "REFERENCE"], seen
        ref = next(a for a in modes.values() if a.mode_name == "REFERENCE")
        mis = next(a for a in modes.values() if a.mode_name == "MISSION")
        assert ref.standard_mode == 0 and mis.standard_mode == m.MAV_STANDARD_MODE_MISSION
        assert beats and not any("Mode(" in b for b in beats), beats
        # streamed at 1 Hz besides the changes
        n, t0 = 0, time.monotonic()
        while time.monotonic() - t0 < 2.6:
            if conn.recv_match(type="CURRENT_MODE", blocking=True, timeout=0.3) is not None:
                n += 1
        assert n >= 2
    finally:
        conn.close()
        _stop(p)


def _mavproxy_exe() -> str | None:
    beside = Path(sys.executable).parent / "mavproxy.py"
    return str(beside) if beside.exists() else shutil.which("mavproxy.py")


@pytest.mark.skipif(_mavproxy_exe() is None, reason="MAVProxy is not installed (pip install -e '.[test]')")
def test_mavproxy_prints_the_mode_names(tmp_path, tandem_sitl):
    """MAVProxy run without a terminal (commands on a pipe), in real time: it names the modes of
    a take-off, hold and landing it commands (before the change it printed Mode(17039360)). The
    vehicle is the pytest plugin's (``tandem sitl ground`` in real time; MAVProxy is the ground
    station, so the waits are on what it prints)."""
    run = tandem_sitl("ground", lockstep="realtime", connect=False)
    mon = mavutil.mavlink_connection(f"udpin:127.0.0.1:{run.gcs_port}", source_system=251, dialect="common")
    lines: list[str] = []
    cv = threading.Condition()
    mp = None
    try:
        assert mon.wait_heartbeat(timeout=15) is not None
        vport = next(iter(mon.clients))[1]              # where the vehicle sends from: it answers there
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        mp = subprocess.Popen([_mavproxy_exe(), f"--master=udpout:127.0.0.1:{vport}", "--no-state"],
                              stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                              cwd=str(tmp_path), env=env)

        def read():
            for line in mp.stdout:
                with cv:
                    lines.append(line.rstrip("\n"))
                    cv.notify_all()
        threading.Thread(target=read, daemon=True).start()

        def expect(pattern, timeout=30.0, since=0):
            rx = re.compile(pattern)
            end = time.monotonic() + timeout
            with cv:
                while True:
                    for line in lines[since:]:
                        if rx.search(line):
                            return line
                    left = end - time.monotonic()
                    if left <= 0:
                        raise AssertionError(f"MAVProxy never printed /{pattern}/:\n" + "\n".join(lines[since:]))
                    cv.wait(left)

        def send(cmd):
            with cv:
                k = len(lines)
            mp.stdin.write(cmd + "\n")
            mp.stdin.flush()
            return k

        expect(r"Received \d+ parameters", timeout=90)
        assert not any("Mode(" in line for line in lines), lines
        send("param set COM_DISARM_PRFLT -1")
        k = send("arm throttle")
        expect(r"ARMED", since=k)
        k = send("takeoff 3")
        expect(r"Got COMMAND_ACK: NAV_TAKEOFF: ACCEPTED", since=k)
        expect(r"Mode TAKEOFF", since=k)
        expect(r"Mode LOITER", since=k)                 # HOLD, PX4's AUTO.LOITER
        k = send("long NAV_LAND")
        expect(r"Mode LAND", since=k)
        assert not any("Mode(" in line or "Traceback" in line for line in lines), "\n".join(lines)
    finally:
        if mp is not None:
            try:
                mp.stdin.close()
            except OSError:
                pass
            stop_children(mp, grace_s=20)
        mon.close()


def test_tandem_fly_progress_bar_says_reference_on_a_terminal(tmp_path):
    """`tandem fly` of a [start] reference scenario, on a pseudo-terminal (the bar shows only on a
    terminal): the bar's note names the reference REFERENCE, never MISSION."""
    import pty
    import select
    master, slave = pty.openpty()
    p = subprocess.Popen([sys.executable, "-m", "gcs_tools.cli", "fly", str(ROOT / "tests" / "data" / "step.toml"),
                          "--no-plots", "--out", str(tmp_path / "run"),
                          "--set", "scenario.duration_s=60"],       # 52 s in REFERENCE: several bar updates
                         stdin=slave, stdout=slave, stderr=slave, close_fds=True, cwd=ROOT)
    os.close(slave)
    out = b""
    end = time.monotonic() + 120
    while time.monotonic() < end:
        ready, _, _ = select.select([master], [], [], 1.0)
        if ready:
            try:
                data = os.read(master, 4096)
            except OSError:                          # the terminal closed: the process ended
                break
            if not data:
                break
            out += data
        elif p.poll() is not None:
            break
    os.close(master)
    p.wait(30)
    text = out.decode(errors="replace")
    assert p.returncode == 0, text
    assert re.search(r"flying step \[.*REFERENCE armed", text), text
    assert "MISSION" not in text, text
