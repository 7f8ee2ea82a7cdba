"""Who may command the vehicle and a link no input can starve, end to end: ``tandem sitl`` with a
signing key and the ``tandem`` client with and without it, and a flood of valid commands against
a hovering vehicle (``bench/flood.py``), all on loopback."""
import importlib.util
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402
from pymavlink.dialects.v20 import common as m  # noqa: E402

from tests.conftest import free_udp_port  # noqa: E402
from tandem_common.children import stop as stop_children  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
_spec = importlib.util.spec_from_file_location("flood", ROOT / "bench" / "flood.py")
flood = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(flood)


def test_a_flood_of_valid_commands_leaves_the_hover_and_the_telemetry_alone(tmp_path):
    """20,000 COMMAND_LONG a second for 5 s (100,000 commands) from 64 ports, in real time."""
    r = flood.run(rate=20_000, seconds=5.0, out=str(tmp_path / "run"), say=lambda *a: None)
    assert r["sent"] > 80_000, r
    assert r["max_deviation_m"] < 0.5, r["track"]
    assert r["max_telemetry_gap_s"] < 0.5, r
    assert r["rss_end_mb"] - r["rss_start_mb"] < 5.0, r          # memory flat over 100,000 commands
    assert r["vehicle_dropped"] > 0                               # what was not handled was counted


@pytest.fixture(scope="module")
def signed_sitl(tmp_path_factory):
    """(conn signed with the key, port, key file): tandem sitl --signing-key, lockstep."""
    d = tmp_path_factory.mktemp("signed")
    key = d / "gcs.key"
    r = subprocess.run([sys.executable, "-m", "gcs_tools.cli", "keygen", str(key)], capture_output=True, text=True)
    assert r.returncode == 0 and "32-byte" in r.stdout, r.stderr
    again = subprocess.run([sys.executable, "-m", "gcs_tools.cli", "keygen", str(key)], capture_output=True, text=True)
    assert again.returncode == 2 and "exists" in again.stderr
    port = free_udp_port()
    p = subprocess.Popen([sys.executable, "-m", "gcs_tools.cli", "sitl", "ground", "--lockstep-max", "--gcs",
                          f"127.0.0.1:{port}", "--sim-port", "0", "--vehicle-port", "0", "--signing-key", str(key),
                          "--out", str(d / "run")], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    line = p.stdout.readline()
    assert "ready" in line and "(signed)" in line and "answers on udp 127.0.0.1:" in line, line + p.stderr.read()
    conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=255, dialect="common")
    from tandem_common.signing import load_key
    conn.setup_signing(load_key(str(key)), sign_outgoing=True)
    conn.vehicle_port = int(line.split("answers on udp ", 1)[1].split()[0].rsplit(":", 1)[1])
    yield conn, port, key
    conn.close()
    (out, err), = stop_children(p, wait_s=30, collect=True)
    assert p.returncode == 0, err


def test_signed_sitl_obeys_the_key_holder_only(signed_sitl, tmp_path):
    conn, port, key = signed_sitl
    hb = conn.wait_heartbeat(timeout=10)
    assert hb is not None and hb._signed                           # checked by pymavlink with the key
    base = [sys.executable, "-m", "gcs_tools.cli"]
    c = ["--connect", f"udpin:127.0.0.1:{port}", "--timeout", "5"]
    r = subprocess.run(base + ["param", "set", "CTL_K_Z", "6.5", *c, "--signing-key", str(key)],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stdout + r.stderr
    r = subprocess.run(base + ["param", "set", "CTL_K_Z", "7.5", *c], capture_output=True, text=True, timeout=60)
    assert r.returncode == 1 and "refused" in r.stdout + r.stderr, r.stdout + r.stderr    # unsigned: refused
    r = subprocess.run(base + ["param", "get", "CTL_K_Z", *c], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0 and r.stdout.split() == ["CTL_K_Z", "6.5"], r.stdout + r.stderr   # reads stay open
    other = tmp_path / "other.key"
    other.write_bytes(bytes(range(32)))
    r = subprocess.run(base + ["param", "get", "CTL_K_Z", *c, "--signing-key", str(other)],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "does the vehicle have the key?" in r.stderr, r.stderr
    bad = tmp_path / "bad.key"
    bad.write_text("not a key")
    r = subprocess.run(base + ["arm", *c, "--signing-key", str(bad)], capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "bad.key: not a key" in r.stderr and "Traceback" not in r.stderr


def test_a_signed_force_disarm_with_nan_is_refused_and_the_unsigned_one_too(signed_sitl):
    conn, _, _ = signed_sitl
    stranger = mavutil.mavlink_connection(f"udpout:127.0.0.1:{conn.vehicle_port}", source_system=255,
                                          dialect="common")
    try:
        stranger.mav.command_long_send(1, 1, m.MAV_CMD_COMPONENT_ARM_DISARM, 0, 0, 21196, 0, 0, 0, 0, 0)
        text = stranger.recv_match(type="STATUSTEXT", blocking=True, timeout=3)     # the reason, to the sender
        ack = stranger.recv_match(type="COMMAND_ACK", blocking=True, timeout=3)
        assert text is not None and "not signed" in text.text
        assert ack is not None and ack.result == m.MAV_RESULT_DENIED
    finally:
        stranger.close()
    conn.mav.command_long_send(1, 1, m.MAV_CMD_COMPONENT_ARM_DISARM, 0, float("nan"), 21196, 0, 0, 0, 0, 0)
    end = time.monotonic() + 3
    ack = None
    while ack is None and time.monotonic() < end:
        ack = conn.recv_match(type="COMMAND_ACK", blocking=True, timeout=0.5)
    assert ack is not None and ack.result == m.MAV_RESULT_DENIED
