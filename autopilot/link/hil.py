"""The autopilot's side of the HIL link: one UDP socket towards the simulator.

It opens the session with a ``HEARTBEAT``, receives the frames (``HIL_STATE_QUATERNION``,
``HIL_GPS``, ``HIL_SENSOR``) and answers each ``HIL_SENSOR`` with ``HIL_ACTUATOR_CONTROLS``
carrying the frame's ``time_usec``; ``controls[0]`` is rotor L (front), ``controls[1]`` rotor R
(rear), fractions of T_max.
"""
from __future__ import annotations

import socket
from dataclasses import dataclass

from .mav import mavlink, new_parser, pack, parse_datagram


@dataclass
class HilStats:
    frames: int = 0
    duplicate_frames: int = 0     # a frame resent by the simulator: answered again, not re-run
    stale_frames: int = 0         # older than the last one handled: ignored
    bad_packets: int = 0
    datagrams_in: int = 0

    def as_dict(self) -> dict:
        return dict(self.__dict__)


class HilClient:
    def __init__(self, host: str, port: int, system_id: int = 1):
        self.sim = (host, port)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("0.0.0.0" if host not in ("127.0.0.1", "localhost") else "127.0.0.1", 0))
        self.mav = new_parser(system_id, mavlink.MAV_COMP_ID_AUTOPILOT1)
        self.stats = HilStats()
        self._act = mavlink.MAVLink_hil_actuator_controls_message(0, [0.0] * 16, 0, 0)

    def hello(self) -> None:
        hb = mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_GENERIC,
                                               0, 0, mavlink.MAV_STATE_BOOT, 3)
        self.sock.sendto(pack(self.mav, hb), self.sim)

    def recv(self, timeout_s: float) -> list | None:
        """The messages of one datagram from the simulator; None on timeout."""
        self.sock.settimeout(timeout_s)
        try:
            data, addr = self.sock.recvfrom(65535)
        except socket.timeout:
            return None
        except ConnectionRefusedError:   # simulator not there (yet)
            return []
        self.stats.datagrams_in += 1
        msgs, bad = parse_datagram(self.mav, data)
        self.stats.bad_packets += bad
        return msgs

    def actuators(self, time_usec: int, left: float, right: float, armed: bool) -> bytes:
        a = self._act
        a.time_usec = time_usec
        a.controls = [left, right] + [0.0] * 14
        a.mode = mavlink.MAV_MODE_FLAG_SAFETY_ARMED if armed else 0
        return pack(self.mav, a)

    def send(self, data: bytes) -> None:
        try:
            self.sock.sendto(data, self.sim)
        except OSError:
            pass

    def close(self) -> None:
        self.sock.close()
