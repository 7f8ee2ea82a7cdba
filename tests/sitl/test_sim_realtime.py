"""The simulator's link in real time and its peer (issue 14), with the real processes over
loopback UDP: a simulator stopped for 5 s (SIGSTOP) resumes without bursting frames to catch up
(it used to: the vehicle crashed at 5 m/s); the ESCs' command timeout cuts the rotors when the
commands stop; and with a session key the simulator takes as its peer only the autopilot that
holds it, not the first process to write to its port."""
from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
from mcap.reader import make_reader

from simpeer import Peer, finish, mavlink, start_sim
from tandem_common.children import stop as stop_children

pytestmark = pytest.mark.sitl

HOVER_AIR = str(Path(__file__).resolve().parents[1] / "data" / "hover-air.toml")
HOVER_U = 5.0 * 9.81 / 2 / 80.0   # Table I hover command, fraction of T_max


def _records(log: str, topic: str) -> list[dict]:
    with open(log, "rb") as fh:
        return [json.loads(m.data) for _, _, m in make_reader(fh).iter_messages(topics=[topic])]


def _autopilot(sim_port: int, env: dict | None = None, *args: str) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "autopilot.app", "--sim", f"127.0.0.1:{sim_port}", "--scenario",
                             HOVER_AIR, "--gcs", "none", "--json", *args],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)


def _stop(*procs) -> None:
    for p in procs:
        if p.poll() is None:
            p.send_signal(signal.SIGCONT)       # a stopped process would not see the SIGTERM
    stop_children(*procs, wait_s=20)


def test_a_simulator_stopped_for_5_s_in_hover_resumes_without_a_time_jump(tmp_path):
    """Before: the resumed simulator ran the 1,250 frames it had missed as fast as it could, the
    autopilot's replies lagged the burst, and the vehicle fell from 5 m and crashed at 5.1 m/s.
    Now it counts a pacing reset and flies on from where it was: the hover holds."""
    log = str(tmp_path / "sim.mcap")
    sim, port = start_sim("--scenario", HOVER_AIR, "--realtime", "--duration-s", "0", "--log", log)
    ap = _autopilot(port)
    try:
        line = sim.stderr.readline()
        assert "connected" in line, line
        time.sleep(2.0)                   # hovering
        sim.send_signal(signal.SIGSTOP)
        time.sleep(5.0)
        sim.send_signal(signal.SIGCONT)
        time.sleep(4.0)
    finally:
        _stop(sim, ap)
    out, err = sim.communicate()
    summary = json.loads([line for line in out.splitlines() if line.startswith("{")][-1])
    behind = [float(line.split("reset: ")[1].split()[0]) for line in err.splitlines() if "pacing reset" in line]
    assert any(4.5 < b < 6.0 for b in behind), err     # (a loaded machine may add short ones: 0.25 s and more)
    assert summary["pacing_resets"] == len(behind) and not summary["crashed"], summary
    truth = _records(log, "/sim/truth")
    dev = max(abs(r["z_m"] - 5.0) + abs(r["x_m"]) for r in truth)
    assert truth[-1]["t_s"] > 3.5 and dev < 0.5, (truth[-1]["t_s"], dev)
    steps = [b["t_s"] - a["t_s"] for a, b in zip(truth, truth[1:])]
    assert max(steps) < 0.03              # no simulated time skipped (records at 50 Hz)
    assert any("pacing reset" in r["message"] for r in _records(log, "/sim/log"))


def _esc_run(tmp_path, *sets: str) -> tuple[dict, list[dict]]:
    """Real time at 2x, at 10 m: a peer answers the first 250 frames (1 s) with the hover command,
    then none for 250 frames, then answers again."""
    log = str(tmp_path / "sim.mcap")
    p, port = start_sim("--scenario", "hover", "--duration-s", "3", "--realtime", "--speed", "2", "--log", log,
                        "--set", "initial.z_m=10", *[a for s in sets for a in ("--set", s)])
    peer = Peer(port)
    peer.run(lambda k, msgs, s: [peer.actuators(s.time_usec, HOVER_U, HOVER_U)] if k < 250 or k >= 500 else [])
    code, summary, err = finish(p)
    peer.close()
    assert code == 0, err
    return summary, _records(log, "/sim/truth")


def test_the_esc_timeout_cuts_the_rotors_when_the_commands_stop_and_they_come_back_with_them(tmp_path):
    """simulation.esc_timeout_s (0.5 s of simulated time): the last command is held that long,
    then the rotors are commanded zero until the next command."""
    summary, truth = _esc_run(tmp_path)
    assert summary["esc_timeouts"] == 1
    u = {round(r["t_s"], 2): r["u_L"] for r in truth}
    assert u[1.2] == pytest.approx(HOVER_U, abs=1e-5) and u[1.4] == pytest.approx(HOVER_U, abs=1e-5)   # held for 0.5 s
    assert u[1.6] == 0.0 and u[1.9] == 0.0                                          # then cut
    assert u[2.4] == pytest.approx(HOVER_U, abs=1e-5)                                         # back with the commands


def test_an_esc_timeout_of_0_holds_the_last_command(tmp_path):
    summary, truth = _esc_run(tmp_path, "simulation.esc_timeout_s=0")
    assert summary["esc_timeouts"] == 0
    assert all(r["u_L"] == pytest.approx(HOVER_U, abs=1e-5) for r in truth if 0.1 < r["t_s"])


def _keyed_env() -> dict:
    from tandem_common.signing import with_hil_key
    return with_hil_key(dict(os.environ))


def test_with_a_session_key_a_stranger_writing_first_is_ignored_and_the_autopilot_flies():
    """Without a key the first process to write to the simulator's port became its peer. With
    one, a stranger on 127.0.0.1 that writes first (an unsigned heartbeat, a heartbeat signed
    with another key, garbage, actuator commands) is counted and never answered, and the
    autopilot holding the key flies its hover."""
    env = _keyed_env()
    sim, port = start_sim("--scenario", HOVER_AIR, "--duration-s", "3", env=env)
    stranger = Peer(port)
    stranger.sock.settimeout(0.5)
    other = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    other.signing.secret_key, other.signing.sign_outgoing, other.signing.timestamp = os.urandom(32), True, 1 << 40
    stranger.heartbeat()
    stranger.send_raw(mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_GENERIC,
                                                        0, 0, mavlink.MAV_STATE_STANDBY, 3).pack(other))
    stranger.send_raw(b"\xfd\x09garbage")
    stranger.send(stranger.actuators(0, 1.0, 0.0))
    time.sleep(0.3)
    ap = _autopilot(port, env)
    try:
        code, summary, err = finish(sim, 60)
        ap.wait(30)
        heard = []
        while True:                       # the stranger was never sent a frame
            try:
                heard.append(stranger.sock.recv(65535))
            except (socket.timeout, ConnectionRefusedError):
                break
    finally:
        _stop(sim, ap)
        stranger.close()
    assert code == 0, err
    assert summary["refused_peers"] == 4 and summary["frames"] == 750 and not summary["crashed"], summary
    assert not heard
    ap_summary = json.loads([line for line in ap.stdout.read().splitlines() if line.startswith("{")][-1])
    assert ap_summary["frames"] == 750 and ap_summary["faults"] == 0


def test_with_a_session_key_an_autopilot_without_it_is_not_taken():
    env = _keyed_env()
    sim, port = start_sim("--scenario", HOVER_AIR, "--duration-s", "3", "--wait-s", "8", env=env)
    ap = _autopilot(port, None, "--wait-s", "10")     # no key: its heartbeats are not signed
    try:
        code, summary, err = finish(sim, 60)
    finally:
        _stop(sim, ap)
    assert code == 3 and "no autopilot within 8 s" in err and "not a heartbeat signed with the session key" in err
    assert summary["refused_peers"] >= 3 and summary["frames"] == 0


def test_a_bad_session_key_in_the_environment_is_a_usage_error():
    env = dict(os.environ, TANDEM_HIL_KEY="12ab")
    for prog in ("simulator.app", "autopilot.app"):
        p = subprocess.run([sys.executable, "-m", prog, "--scenario", "hover", "--wait-s", "1"], env=env,
                           capture_output=True, text=True, timeout=60)
        assert p.returncode == 2 and "TANDEM_HIL_KEY" in p.stderr and "Traceback" not in p.stderr, p.stderr
