"""The simulator's side of the MAVLink 2 HIL link over UDP (the simulator's one user of ``tandem_common.mavlink``).

Each frame goes out as one datagram holding ``HIL_STATE_QUATERNION`` (ground truth), ``HIL_GPS``
when a fix is delivered, and ``HIL_SENSOR`` last; a MAVLink parser reads the three in turn. The
peer is the sender of the first packet (the autopilot's ``HEARTBEAT``) or, with a session key
(``HilServer(peer_key=...)``: ``tandem fly`` and ``tandem sitl`` give both programs one), the
sender of the first ``HEARTBEAT`` signed with that key: until then every other datagram is
counted (``refused_peers``) and ignored. Packets from elsewhere than the peer are counted and
ignored. Replies are ``HIL_ACTUATOR_CONTROLS``; a datagram that does not parse,
or a message of another kind, is counted and ignored.
"""
from __future__ import annotations

import math
import os
import socket
import struct
import time
from dataclasses import dataclass

from tandem_common.mavlink import FastDecoder, Packer, mavlink, new_parser, pack, parse_datagram
from tandem_common.signing import SIGNATURE_LEN, Verifier

from .sensors import BaroSample, GpsFix, ImuSample

SIM_SYSTEM_ID = 1
SIM_COMPONENT_ID = mavlink.MAV_COMP_ID_USER1  # not the autopilot's component 1

FIELDS_IMU = 0x3F             # xacc..zgyro
FIELDS_BARO = 0x200 | 0x800 | 0x1000  # abs_pressure, pressure_alt, temperature
GRAVITY_MG = 1000.0 / 9.80665


END_REPEATS = 3   # the end of the session is said this many times (it is never answered)


@dataclass
class LinkStats:
    datagrams_in: int = 0
    bad_packets: int = 0          # did not parse (bad CRC, truncated, garbage)
    other_messages: int = 0       # parsed, but not HIL_ACTUATOR_CONTROLS (heartbeats excepted)
    foreign_datagrams: int = 0    # from an address that is not the peer
    refused_peers: int = 0        # before the peer: datagrams that were not a heartbeat signed with the session key
    datagrams_out: int = 0

    def as_dict(self) -> dict:
        return dict(self.__dict__)


class HilCodec:
    """The frame encoding and reply decoding of the HIL link, without a socket: ``HilServer``
    adds the socket, and the tests' in-process lockstep harness uses this alone."""

    def __init__(self, heading_deg: float = 0.0):
        self.peer_ended = False        # the autopilot sent HEARTBEAT in MAV_STATE_POWEROFF
        self.stats = LinkStats()
        self.mav = new_parser(SIM_SYSTEM_ID, SIM_COMPONENT_ID)
        self._yaw = math.radians(heading_deg)
        self._half_yaw_cs = (math.cos(0.5 * self._yaw), math.sin(0.5 * self._yaw))   # the attitude's yaw half
        self._cog_cdeg = int(round((heading_deg % 360.0) * 100.0))
        # precompiled packing of the three frame messages (the bytes pymavlink's encoder gives), and
        # the fast reading of the replies (pymavlink's parser for any datagram it cannot vouch for)
        self._p_truth = Packer(mavlink.MAVLink_hil_state_quaternion_message)
        self._p_gps = Packer(mavlink.MAVLink_hil_gps_message)
        self._p_sensor = Packer(mavlink.MAVLink_hil_sensor_message)
        self._st_truth, self._st_gps, self._st_sensor = (
            mavlink.MAVLink_hil_state_quaternion_message.unpacker, mavlink.MAVLink_hil_gps_message.unpacker,
            mavlink.MAVLink_hil_sensor_message.unpacker)   # frame_carried's layouts (the packers')
        self._baro = (0.0, 0.0, 0.0)   # HIL_SENSOR's baro fields keep the last reading between readings
        f3 = struct.Struct("<3f")
        self._p3, self._u3 = f3.pack, f3.unpack     # three floats to float32: u3(p3(a, b, c))
        self._fast = FastDecoder([mavlink.MAVLink_hil_actuator_controls_message, mavlink.MAVLink_heartbeat_message])

    def _parse(self, data: bytes) -> list:
        msgs, bad = parse_datagram(self.mav, data)   # each datagram stands alone
        self.stats.bad_packets += bad
        return msgs

    def replies(self, data: bytes) -> list[tuple[int, list, int]]:
        """One datagram's actuator replies as (time_usec, controls, mode); a HEARTBEAT in
        MAV_STATE_POWEROFF sets ``peer_ended``; any other message is counted."""
        msgs = self._fast.decode(data)
        return self._replies_of(self._parse(data) if msgs is None else msgs)

    def _replies_of(self, msgs: list) -> list[tuple[int, list, int]]:
        out = []
        for msg in msgs:
            mid = msg.get_msgId()
            if mid == mavlink.MAVLINK_MSG_ID_HIL_ACTUATOR_CONTROLS:
                out.append((msg.time_usec, msg.controls, msg.mode))
            elif mid == mavlink.MAVLINK_MSG_ID_HEARTBEAT:
                if msg.system_status == mavlink.MAV_STATE_POWEROFF:
                    self.peer_ended = True     # the autopilot ends the session
            else:
                self.stats.other_messages += 1
        return out

    def encode_frame(self, t_us: int, state: tuple, f_body: tuple[float, float], imu: ImuSample,
                     baro: BaroSample | None, gps: GpsFix | None, truth_global: tuple[float, float, float],
                     truth_vel_ned: tuple[float, float, float]) -> bytes:
        """The frame's datagram: ``HIL_STATE_QUATERNION``, ``HIL_GPS`` with a fix, ``HIL_SENSOR``."""
        mav = self.mav
        return b"".join([p.pack(mav, *v) for p, v in self._frame_values(
            t_us, state, f_body, imu, baro, gps, truth_global, truth_vel_ned)])

    def _frame_values(self, t_us, state, f_body, imu, baro, gps, truth_global, truth_vel_ned) -> list:
        """The frame's messages as (packer, field values in wire order)."""
        parts = [(self._p_truth, self._truth_values(t_us, state, f_body, truth_global, truth_vel_ned))]
        if gps is not None:
            parts.append((self._p_gps, self._gps_values(gps)))
        parts.append((self._p_sensor, self._sensor_values(t_us, imu, baro)))
        return parts

    def frame_carried(self, t_us: int, state: tuple, f_body: tuple[float, float], imu: ImuSample,
                      baro: BaroSample | None, gps: GpsFix | None, home, truth: bool = True) -> tuple:
        """The in-process lockstep's frame: ``encode_frame``'s messages as ``(truth, gps, sensor)``,
        each the tuple of values the receiver unpacks (one ``struct`` pack and unpack a message,
        through the message's own layout: float32, integer ranges checked), None for a message
        not in the frame. ``home``: the ``PlaneFrame`` the truth's position and velocity go out
        in (``frame_fields``' geodesy). ``truth=False`` leaves ``HIL_STATE_QUATERNION`` out, and
        its geodesy: for a receiver that does not read it on this frame (the autopilot reads it for
        its log's samples and for truth feedback only). ``mav.seq`` advances as for the datagram
        ``encode_frame`` would send (the messages left out counted).

        ``HIL_SENSOR``, every frame, is built from its float fields' float32 values (``_p3``, ``_u3``:
        the IMU's three, and the baro's three, the last reading's between readings)
        and its constant fields, the tuple its layout's unpack gives: only its time and
        ``fields_updated`` are integers, and both are in range by construction."""
        mav = self.mav
        mav.seq = (mav.seq + (2 if gps is None else 3)) % 256
        tv = gv = None
        if truth:
            st = self._st_truth
            tv = st.unpack(st.pack(*self._truth_values(t_us, state, f_body, home.to_global(state[0], state[1]),
                                                       home.vel_to_ned(state[3], state[4], 0.0))))
        if gps is not None:
            st = self._st_gps
            gv = st.unpack(st.pack(*self._gps_values(gps)))
        p3, u3 = self._p3, self._u3
        if baro is None:
            fields = FIELDS_IMU
        else:
            fields = FIELDS_IMU | FIELDS_BARO
            self._baro = (baro.pressure_hpa, baro.alt_m, baro.temperature_degc)
        pa = u3(p3(*self._baro))
        fx, fz, gy = u3(p3(imu.fx_mps2, imu.fz_mps2, imu.gyro_y_radps))
        return tv, gv, (t_us, fx, 0.0, fz, 0.0, gy, 0.0, 0.0, 0.0, 0.0, pa[0], 0.0, pa[1], pa[2], fields, 0)

    def _truth_values(self, t_us, state, f_body, truth_global, truth_vel_ned) -> tuple:
        """``HIL_STATE_QUATERNION``'s field values in wire order: ground truth, the attitude
        yaw(heading) then pitch(th)."""
        th = 0.5 * state[2]
        cy, sy = self._half_yaw_cs
        cp, sp = _cos(th), _sin(th)
        lat, lon, alt = truth_global
        vn, ve, vd = truth_vel_ned
        airspeed = min(int(_sqrt(vn * vn + ve * ve + vd * vd) * 100.0), 65535)
        return (t_us, cy * cp, -sy * sp, cy * sp, sy * cp, 0.0, state[5], 0.0,
                round(lat * 1e7), round(lon * 1e7), round(alt * 1000.0),
                _i16(vn * 100.0), _i16(ve * 100.0), _i16(vd * 100.0), airspeed, airspeed,
                _i16(f_body[0] * GRAVITY_MG), 0, _i16(f_body[1] * GRAVITY_MG))

    def _gps_values(self, gps: GpsFix) -> tuple:
        """``HIL_GPS``'s field values in wire order."""
        vn, ve, vd = gps.vel_ned_mps
        gs = math.hypot(vn, ve)
        cog = int(round(math.degrees(math.atan2(ve, vn)) % 360.0 * 100.0)) % 36000 if gs > 0.2 else self._cog_cdeg
        return (gps.sample_time_us, int(round(gps.lat_deg * 1e7)),
                int(round(gps.lon_deg * 1e7)), int(round(gps.alt_m * 1000.0)),
                min(int(round(gps.eph_m * 100.0)), 65534),
                min(int(round(gps.epv_m * 100.0)), 65534), min(int(round(gs * 100.0)), 65534),
                _i16(vn * 100.0), _i16(ve * 100.0), _i16(vd * 100.0), cog, 3, 10, 0, 0)

    def _sensor_values(self, t_us, imu: ImuSample, baro: BaroSample | None) -> tuple:
        """``HIL_SENSOR``'s field values in wire order; the baro fields keep the last reading
        between readings (``fields_updated`` says when they are new)."""
        fields = FIELDS_IMU
        if baro is not None:
            self._baro = (baro.pressure_hpa, baro.alt_m, baro.temperature_degc)
            fields |= FIELDS_BARO
        abs_pressure, pressure_alt, temperature = self._baro
        return (t_us, imu.fx_mps2, 0.0, imu.fz_mps2, 0.0, imu.gyro_y_radps, 0.0,
                0.0, 0.0, 0.0, abs_pressure, 0.0, pressure_alt, temperature, fields, 0)


class HilServer(HilCodec):
    def __init__(self, host: str = "127.0.0.1", port: int = 4560, heading_deg: float = 0.0, spin_s: float = 0.0,
                 peer_key: bytes | None = None):
        """``spin_s``: how long ``recv`` polls before it blocks (lockstep: the reply comes within
        a few hundred microseconds, and waking a blocked process costs tens of them).
        ``peer_key``: the session key; the peer is then the sender of a ``HEARTBEAT`` signed with
        it (None: the sender of the first datagram)."""
        super().__init__(heading_deg)
        self._hello_check = Verifier(peer_key) if peer_key is not None else None
        self.spin_s = spin_s
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind((host, port))
        self.address = self.sock.getsockname()
        self.peer: tuple | None = None
        self._last = b""

    def close(self) -> None:
        self.sock.close()

    # -- receiving -----------------------------------------------------------------------
    def recv(self, timeout_s: float | None) -> list[tuple[int, list, int]] | None:
        """One datagram's actuator replies as (time_usec, controls, mode); None on timeout.

        The first datagram ever received chooses the peer; with a session key, the first that is
        a ``HEARTBEAT`` signed with it (``[]`` for the others).
        """
        try:
            got = self._recvfrom(timeout_s)
        except ConnectionResetError:  # ICMP port unreachable from a vanished peer
            return []
        if got is None:
            return None
        data, addr = got
        self.stats.datagrams_in += 1
        if self.peer is None:
            if self._hello_check is not None and not self._signed_hello(data):
                self.stats.refused_peers += 1
                return []
            self.peer = addr
        elif addr != self.peer:
            self.stats.foreign_datagrams += 1
            return []
        return self.replies(data)

    def _signed_hello(self, data: bytes) -> bool:
        """The datagram is one MAVLink 2 ``HEARTBEAT`` signed with the session key (and not a
        replay of an earlier one)."""
        return (len(data) == 12 + data[1] + SIGNATURE_LEN and data[0] == 0xFD and data[7:10] == b"\0\0\0"
                and self._hello_check.check(data) is None)

    def _recvfrom(self, timeout_s: float | None):
        sock = self.sock
        if self.spin_s > 0.0 and timeout_s:
            sock.setblocking(False)
            end = time.perf_counter() + min(self.spin_s, timeout_s)
            while True:
                try:
                    return sock.recvfrom(65535)
                except BlockingIOError:
                    if time.perf_counter() >= end:
                        break
                    os.sched_yield()   # an oversubscribed machine: let the peer run
            timeout_s -= self.spin_s
            if timeout_s <= 0.0:
                return None
        sock.settimeout(timeout_s)
        try:
            return sock.recvfrom(65535)
        except (socket.timeout, BlockingIOError):
            return None

    # -- sending -------------------------------------------------------------------------
    def send(self, datagram: bytes) -> None:
        self._last = datagram
        self._sendto(datagram)

    def resend(self) -> None:
        if self._last:
            self._sendto(self._last)

    def _sendto(self, datagram: bytes) -> None:
        try:
            self.sock.sendto(datagram, self.peer)
            self.stats.datagrams_out += 1
        except OSError:
            pass  # peer gone for now; the silence timeout decides

    def send_end(self, text: str) -> None:
        """Tell the peer the run is over: a STATUSTEXT and a HEARTBEAT in POWEROFF state, sent
        ``END_REPEATS`` times (nothing answers it: one lost datagram left the autopilot waiting out
        its silence timeout, and exit 3, on a lossy link)."""
        if self.peer is None:
            return
        mav = self.mav
        st = mavlink.MAVLink_statustext_message(mavlink.MAV_SEVERITY_NOTICE, text[:50].encode(), 0, 0)
        hb = mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_GENERIC, mavlink.MAV_AUTOPILOT_INVALID, 0, 0,
                                               mavlink.MAV_STATE_POWEROFF, 3)
        data = pack(mav, st) + pack(mav, hb)
        for _ in range(END_REPEATS):
            self._sendto(data)


_cos, _sin, _sqrt = math.cos, math.sin, math.sqrt


def _i16(v: float) -> int:
    v = int(round(v))
    return -32768 if v < -32768 else 32767 if v > 32767 else v
