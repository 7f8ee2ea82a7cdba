"""A scripted autopilot stand-in for simulator tests: real process, real UDP, pymavlink."""
from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import common as mavlink  # noqa: E402
from tandem_common.children import stop as stop_children  # noqa: E402


def start_sim(*args: str, env: dict | None = None) -> tuple[subprocess.Popen, int]:
    """Start tandem-sim on a free port (``env``: its environment); returns the process and its port."""
    p = subprocess.Popen([sys.executable, "-m", "simulator.app", "--port", "0", "--json", *args],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    line = p.stdout.readline()
    if "listening on udp" not in line:
        _, err = stop_children(p, sig=signal.SIGKILL, collect=True)[0]
        raise RuntimeError(f"simulator did not start: {line!r} {err}")
    port = int(line.split()[4].rsplit(":", 1)[1])
    return p, port


def sim_truth(path) -> list:
    """The ``/sim/truth`` records of a simulator log, (log time, bytes), for bit-for-bit comparisons."""
    from mcap.reader import make_reader
    with open(path, "rb") as f:
        return [(m.log_time, m.data) for _, _, m in make_reader(f).iter_messages(topics=["/sim/truth"])]


def finish(p: subprocess.Popen, timeout: float = 30.0) -> tuple[int, dict | None, str]:
    out, err = p.communicate(timeout=timeout)
    lines = [l for l in out.splitlines() if l.startswith("{")]
    return p.returncode, (json.loads(lines[-1]) if lines else None), err


class Peer:
    def __init__(self, port: int):
        self.addr = ("127.0.0.1", port)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.settimeout(5.0)
        self.mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
        self.mav.robust_parsing = True

    def send(self, msg) -> None:
        self.sock.sendto(msg.pack(self.mav), self.addr)
        self.mav.seq = (self.mav.seq + 1) % 256

    def send_raw(self, data: bytes) -> None:
        self.sock.sendto(data, self.addr)

    def heartbeat(self) -> None:
        self.send(mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_GENERIC,
                                                    0, 0, mavlink.MAV_STATE_STANDBY, 3))

    def actuators(self, time_usec: int, left: float, right: float, armed: bool = True):
        return mavlink.MAVLink_hil_actuator_controls_message(
            time_usec, [left, right] + [0.0] * 14, mavlink.MAV_MODE_FLAG_SAFETY_ARMED if armed else 0, 0)

    def recv(self) -> list | None:
        """Messages of one datagram, or None when the simulator fell silent or ended."""
        try:
            data, _ = self.sock.recvfrom(65535)
        except socket.timeout:
            return None
        return self.mav.parse_buffer(data) or []

    def run(self, policy, max_frames: int = 10**9) -> list:
        """Answer frames with policy(frame_index, msgs) -> list of messages/bytes to send.

        Returns the list of received datagrams' messages, until the simulator's end heartbeat.
        """
        self.heartbeat()
        got = []
        k = 0
        while k < max_frames:
            msgs = self.recv()
            if msgs is None:
                break
            got.append(msgs)
            if any(m.get_type() == "HEARTBEAT" and m.system_status == mavlink.MAV_STATE_POWEROFF for m in msgs):
                break
            sensor = [m for m in msgs if m.get_type() == "HIL_SENSOR"]
            if not sensor:
                continue
            for out in policy(k, msgs, sensor[0]):
                if isinstance(out, (bytes, bytearray)):
                    self.send_raw(out)
                else:
                    self.send(out)
            k += 1
        return got

    def close(self) -> None:
        self.sock.close()
