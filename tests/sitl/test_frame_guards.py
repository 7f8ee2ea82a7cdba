"""The autopilot's guards on its simulator link, with the real processes over loopback UDP and a
relay between them that can tamper with a frame or hold the frames back: a frame stamped far
ahead is rejected (not adopted), and a vehicle that gets no frames says at once that it is not
controlling (HEARTBEAT state, SYS_STATUS, STATUSTEXT)."""
from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time

import pytest

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import common as mavlink  # noqa: E402

from simpeer import start_sim  # noqa: E402
from tandem_common.children import stop as stop_children  # noqa: E402

pytestmark = pytest.mark.sitl


class Relay(threading.Thread):
    """autopilot <-> relay <-> simulator. ``tamper(k, data) -> [datagrams]`` rewrites the k-th
    datagram from the simulator; ``hold`` (an Event) set: the simulator's datagrams are dropped."""

    def __init__(self, sim_port: int, tamper=None):
        super().__init__(daemon=True)
        self.sim = ("127.0.0.1", sim_port)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.2)
        self.up = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.up.bind(("127.0.0.1", 0))
        self.up.settimeout(0.0)
        self.port = self.sock.getsockname()[1]
        self.tamper = tamper
        self.hold = threading.Event()
        self.stop = threading.Event()
        self.peer = None
        self.k = 0

    def run(self):
        import selectors
        sel = selectors.DefaultSelector()
        sel.register(self.sock, selectors.EVENT_READ, "ap")
        sel.register(self.up, selectors.EVENT_READ, "sim")
        while not self.stop.is_set():
            for key, _ in sel.select(0.2):
                try:
                    data, addr = key.fileobj.recvfrom(65535)
                except (BlockingIOError, ConnectionRefusedError, socket.timeout):
                    continue
                if key.data == "ap":
                    self.peer = addr
                    self.up.sendto(data, self.sim)
                elif self.peer is not None and not self.hold.is_set():
                    out = [data] if self.tamper is None else self.tamper(self.k, data)
                    self.k += 1
                    for d in out:
                        self.sock.sendto(d, self.peer)


def _shifted(data: bytes, dt_us: int) -> bytes:
    """The datagram's HIL messages re-encoded with ``time_usec`` moved by ``dt_us``."""
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=51)
    out = b""
    for m in mavlink.MAVLink(None).parse_buffer(data) or []:
        if hasattr(m, "time_usec"):
            m.time_usec += dt_us
        out += m.pack(mav)
    return out


def _autopilot(relay_port: int, gcs_port: int, *extra: str) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "autopilot.app", "--sim", f"127.0.0.1:{relay_port}",
                             "--scenario", "hover", "--gcs", f"127.0.0.1:{gcs_port}", "--json", *extra],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _summary(p: subprocess.Popen, timeout: float = 120.0) -> tuple[dict, str]:
    out, err = p.communicate(timeout=timeout)
    lines = [l for l in out.splitlines() if l.startswith("{")]
    assert lines, err
    return json.loads(lines[-1]), err


def _gcs_socket():
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    s.settimeout(0.1)
    return s


def test_a_frame_stamped_1000_s_ahead_is_rejected_and_the_flight_goes_on():
    """One simulator frame stamped 1,000 s ahead made every later frame "stale": control stopped
    and the vehicle crashed. It is rejected now (``jump_frames``), and the flight ends as usual."""
    sim, sim_port = start_sim("--scenario", "hover", "--duration-s", "14")

    def tamper(k, data):
        return [data, _shifted(data, 1_000_000_000)] if k == 2500 else [data]   # at 10 s, in the hover

    relay = Relay(sim_port, tamper)
    relay.start()
    gcs = _gcs_socket()
    ap = _autopilot(relay.port, gcs.getsockname()[1])
    try:
        summary, err = _summary(ap)
        sim_out, _ = sim.communicate(timeout=60)
    finally:
        relay.stop.set()
        stop_children(ap, sim, sig=signal.SIGKILL)
        gcs.close()
    sim_summary = json.loads([l for l in sim_out.splitlines() if l.startswith("{")][-1])
    assert summary["jump_frames"] == 1 and summary["stale_frames"] == 0, summary
    assert summary["outcome"] == "simulator ended the session" and summary["sim_time_s"] > 13.9
    assert not sim_summary["crashed"] and summary["mode"] == "HOLD"
    assert any("frame" in e["text"] and "ahead" in e["text"] for e in summary["events"]), summary["events"]


def test_a_paused_simulator_is_reported_at_once_and_its_return_too():
    """A silent simulator used to give 10 s of frozen "active" telemetry. Now, 0.5 s after the
    last frame: STATUSTEXT "not controlling", HEARTBEAT MAV_STATE_CRITICAL and no sensor healthy
    in SYS_STATUS, sent at once (not at the next 1 Hz heartbeat); and when frames come back, a
    STATUSTEXT and the heartbeat state as before."""
    sim, sim_port = start_sim("--scenario", "hover", "--duration-s", "0")
    relay = Relay(sim_port)
    relay.start()
    gcs = _gcs_socket()
    ap = _autopilot(relay.port, gcs.getsockname()[1])
    mav = mavlink.MAVLink(None)
    mav.robust_parsing = True

    def listen(seconds, until=None):
        got = []
        end = time.monotonic() + seconds
        while time.monotonic() < end and not (until and any(until(m) for _, m in got)):
            try:
                data = gcs.recv(65535)
            except socket.timeout:
                continue
            got += [(time.monotonic(), m) for m in mav.parse_buffer(data) or []]
        return got

    try:
        listen(30.0, until=lambda m: m.get_type() == "HEARTBEAT")     # the autopilot is up
        before = listen(2.0)
        states = {m.system_status for _, m in before if m.get_type() == "HEARTBEAT"}
        assert states and mavlink.MAV_STATE_CRITICAL not in states, states
        t_hold = time.monotonic()
        relay.hold.set()                      # the frames stop
        during = listen(2.5)
        relay.hold.clear()
        after = listen(2.0)
    finally:
        relay.stop.set()
        stop_children(ap, sim, wait_s=10, collect=True)
        gcs.close()
    texts = [(t, m.text) for t, m in during if m.get_type() == "STATUSTEXT"]
    said = [t for t, text in texts if "not controlling" in text]
    assert said and said[0] - t_hold < 0.9, texts
    hb = [(t, m) for t, m in during if m.get_type() == "HEARTBEAT"]
    assert hb and hb[-1][1].system_status == mavlink.MAV_STATE_CRITICAL
    critical = [t for t, m in hb if m.system_status == mavlink.MAV_STATE_CRITICAL]
    assert critical[0] - t_hold < 0.9, (critical[0] - t_hold, said[0] - t_hold)
    sys_status = [m for _, m in during if m.get_type() == "SYS_STATUS"]
    assert sys_status and not sys_status[-1].onboard_control_sensors_health & mavlink.MAV_SYS_STATUS_SENSOR_3D_GYRO
    assert any("sensor frames back" in m.text for _, m in after if m.get_type() == "STATUSTEXT")
    hb = [m for _, m in after if m.get_type() == "HEARTBEAT"]      # (the flight may have landed meanwhile)
    assert hb and hb[-1].system_status in (mavlink.MAV_STATE_STANDBY, mavlink.MAV_STATE_ACTIVE)


def test_frames_that_come_back_after_a_real_gap_are_followed_not_rejected_for_ever():
    """A real-time simulator goes on while the autopilot gets none of its frames (here the relay
    drops them for 1.5 s; a starved autopilot's socket buffer does the same). The frames that come
    back are 1.5 s ahead of the last one run: the first few are rejected as a jump, then the
    autopilot follows the simulator's clock and controls again (it used to reject every later
    frame for ever). The gap is on the ground, before the hover's take-off: in the air 1.5 s
    without control tumbles the vehicle whatever the autopilot does next (measured: 5 rad of pitch
    in 1 s with the last command held). That it then takes off and hovers is the proof that it
    controls again."""
    sim, sim_port = start_sim("--scenario", "hover", "--duration-s", "16", "--realtime", "--speed", "2")
    relay = Relay(sim_port)
    relay.start()
    gcs = _gcs_socket()
    ap = _autopilot(relay.port, gcs.getsockname()[1])
    try:
        end = time.monotonic() + 60
        while relay.k < 100 and time.monotonic() < end:     # 0.4 s simulated, on the ground
            time.sleep(0.005)
        relay.hold.set()
        time.sleep(0.75)                      # 1.5 s simulated of frames dropped
        relay.hold.clear()
        summary, err = _summary(ap)
        sim_out, _ = sim.communicate(timeout=60)
    finally:
        relay.stop.set()
        for p in (ap, sim):
            if p.poll() is None:
                p.kill()
        gcs.close()
    texts = [e["text"] for e in summary["events"]]
    assert summary["resync_frames"] == 1, (summary, texts)
    assert 1 <= summary["jump_frames"] <= 4, summary
    assert any("time moved on" in t and "following it" in t for t in texts), texts
    assert summary["outcome"] == "simulator ended the session" and summary["sim_time_s"] > 15.9, summary
    assert summary["mode"] == "HOLD", texts                      # took off and holds
    sim_summary = json.loads([l for l in sim_out.splitlines() if l.startswith("{")][-1])
    assert not sim_summary["crashed"], sim_summary
