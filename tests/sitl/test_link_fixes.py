"""Ground-station link details from the first-hour issue, over the real UDP link: parameter names
in any case, SIGTERM while the autopilot waits for the simulator, and the mission-upload bench
reporting a failed trial instead of a traceback."""
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402
from pymavlink.dialects.v20 import common as m  # noqa: E402

from conftest import free_udp_port  # noqa: E402
from tandem_common.children import stop as stop_children  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent.parent


def _flood(port: int, stop: threading.Event) -> None:
    """A busy ground station: parameter reads as fast as they go (the link is handling a message
    most of the time, where a signal used to be swallowed)."""
    c = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=253, dialect="common")
    while not stop.is_set():
        for _ in range(20):
            c.mav.param_request_read_send(1, 1, b"", 0)
            c.mav.command_long_send(1, 1, m.MAV_CMD_REQUEST_MESSAGE, 0, m.MAVLINK_MSG_ID_AUTOPILOT_VERSION,
                                    0, 0, 0, 0, 0, 0)
        time.sleep(0.001)
    c.close()


@pytest.mark.parametrize("busy", [False, True])
def test_sigterm_while_waiting_for_the_simulator_ends_within_a_second(busy):
    for trial in range(3):
        gport = free_udp_port()
        p = subprocess.Popen([sys.executable, "-m", "autopilot.app", "--sim", f"127.0.0.1:{free_udp_port()}",
                              "--gcs", f"127.0.0.1:{free_udp_port()}", "--gcs-bind", f"127.0.0.1:{gport}",
                              "--wait-s", "30"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT)
        stop = threading.Event()
        flood = threading.Thread(target=_flood, args=(gport, stop), daemon=True)
        try:
            assert "ground-station link" in p.stderr.readline()
            if busy:
                flood.start()
            time.sleep(0.3 + 0.2 * trial)
            t0 = time.monotonic()
            p.send_signal(signal.SIGTERM)
            stop.set()                  # the CPU to the autopilot (a shared machine)
            try:
                p.wait(timeout=5.0)
            except subprocess.TimeoutExpired:
                pytest.fail(f"trial {trial}: still running 5 s after SIGTERM")
            took = time.monotonic() - t0
            assert took < 1.0, f"trial {trial}: {took:.2f} s after SIGTERM"
            err = p.stderr.read()
            assert p.returncode == 0 and "stopped by signal" in err, err
        finally:
            stop.set()
            stop_children(p, sig=signal.SIGKILL)


def test_sigterm_during_set_up_is_a_clean_stop():
    """Before the links exist (the scenario is being read), SIGTERM still ends the process at once
    with its 'stopped by signal' line, not a traceback."""
    p = subprocess.Popen([sys.executable, "-c",
                          "import os, signal, sys; from autopilot import app; "
                          "orig = app._configure\n"
                          "def slow(args):\n"
                          "    print('configuring', flush=True); import time; time.sleep(5); return orig(args)\n"
                          "app._configure = slow; sys.exit(app.main(['--gcs', 'none', '--sim', '127.0.0.1:9']))"],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT)
    assert p.stdout.readline().strip() == "configuring"
    t0 = time.monotonic()
    p.send_signal(signal.SIGTERM)
    p.wait(timeout=2.0)
    assert time.monotonic() - t0 < 1.0
    err = p.stderr.read()
    assert p.returncode == 0 and "stopped by signal" in err and "Traceback" not in err, err


def test_bench_reports_a_failed_trial_as_missed_and_exits_1():
    """A trial whose exchange is given up (here the relay loses everything) is printed as a failed
    trial and MISSED, and the bench exits 1, with no traceback."""
    r = subprocess.run([sys.executable, "bench/mission_upload.py", "--items", "3", "--repeat", "1", "--loss", "1",
                        "--timeout-s", "1.5"], capture_output=True, text=True, cwd=ROOT, timeout=60)
    assert r.returncode == 1, r.stdout + r.stderr
    assert "Traceback" not in r.stderr, r.stderr
    assert "FAILED" in r.stdout and "MISSED: trial failed: 100% loss each way 1/1" in r.stdout, r.stdout
    assert "loopback: median" in r.stdout


@pytest.fixture(scope="module")
def sitl(sitl_process):
    _, port = sitl_process
    conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=254, dialect="common")
    assert conn.wait_heartbeat(timeout=10) is not None
    yield conn
    conn.close()


def _param(conn, name: str, timeout=3.0):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        msg = conn.recv_match(type="PARAM_VALUE", blocking=True, timeout=0.3)
        if msg is not None and msg.param_id == name:
            return msg
    return None


def test_param_request_read_and_set_accept_any_case(sitl):
    conn = sitl
    conn.mav.param_request_read_send(1, 1, b"mpc_xy_vel_max", -1)
    got = _param(conn, "MPC_XY_VEL_MAX")            # answered with the registry's spelling
    assert got is not None
    old = got.param_value
    new = 3.0 if abs(old - 3.0) > 0.1 else 4.0
    conn.mav.param_set_send(1, 1, b"Mpc_Xy_Vel_Max", new, m.MAV_PARAM_TYPE_REAL32)
    got = _param(conn, "MPC_XY_VEL_MAX")
    assert got is not None and got.param_value == pytest.approx(new)
    conn.mav.param_request_read_send(1, 1, b"MPC_XY_VEL_MAX", -1)
    assert _param(conn, "MPC_XY_VEL_MAX").param_value == pytest.approx(new)
    conn.mav.param_set_send(1, 1, b"MPC_XY_VEL_MAX", old, m.MAV_PARAM_TYPE_REAL32)
    assert _param(conn, "MPC_XY_VEL_MAX").param_value == pytest.approx(old)
    # a name that is no parameter in any case is still refused, by name
    conn.mav.param_set_send(1, 1, b"no_such_param", 1.0, m.MAV_PARAM_TYPE_REAL32)
    end = time.monotonic() + 3.0
    text = None
    while time.monotonic() < end and text is None:
        st = conn.recv_match(type="STATUSTEXT", blocking=True, timeout=0.3)
        if st is not None and "no_such_param" in st.text:
            text = st.text
    assert text is not None and "refused" in text


def test_px4_parameter_aliases_read_and_set_the_registry_s_parameter(sitl):
    """MIS_TAKEOFF_ALT (what MAVSDK's set_takeoff_altitude sets on a PX4 autopilot) is NAV_TKO_ALT,
    answered under the name asked for; it is not a parameter of its own in the list."""
    conn = sitl
    conn.mav.param_request_read_send(1, 1, b"NAV_TKO_ALT", -1)
    old = _param(conn, "NAV_TKO_ALT").param_value
    conn.mav.param_set_send(1, 1, b"MIS_TAKEOFF_ALT", old + 1.0, m.MAV_PARAM_TYPE_REAL32)
    got = _param(conn, "MIS_TAKEOFF_ALT")
    assert got is not None and got.param_value == pytest.approx(old + 1.0)
    conn.mav.param_request_read_send(1, 1, b"NAV_TKO_ALT", -1)
    assert _param(conn, "NAV_TKO_ALT").param_value == pytest.approx(old + 1.0)
    conn.mav.param_request_read_send(1, 1, b"mis_takeoff_alt", -1)
    assert _param(conn, "MIS_TAKEOFF_ALT").param_value == pytest.approx(old + 1.0)
    conn.mav.param_set_send(1, 1, b"NAV_TKO_ALT", old, m.MAV_PARAM_TYPE_REAL32)
    assert _param(conn, "NAV_TKO_ALT").param_value == pytest.approx(old)
