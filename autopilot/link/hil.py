"""The autopilot's side of the HIL link: one UDP socket towards the simulator.

It opens the session with a ``HEARTBEAT``, receives the frames (``HIL_STATE_QUATERNION``,
``HIL_GPS``, ``HIL_SENSOR``) and answers each ``HIL_SENSOR`` with ``HIL_ACTUATOR_CONTROLS``
carrying the frame's ``time_usec``; ``controls[0]`` is rotor L (front), ``controls[1]`` rotor R
(rear), fractions of T_max.

``recv`` decodes each datagram into a ``HilInput``: the ``SensorFrame`` (None if the datagram
has no ``HIL_SENSOR``), the GPS fixes it carried (``GpsFix``: in the flight plane and as sent),
and whether the simulator ended the session (``HEARTBEAT`` in ``MAV_STATE_POWEROFF``). Latitude
and longitude become plane coordinates here and nowhere else in the autopilot's HIL path.
"""
from __future__ import annotations

import os
import select
import socket
import struct
import time
from dataclasses import dataclass

from tandem_common.geo import PlaneFrame, pitch_from_quaternion
from tandem_common.signing import now_timestamp
from tandem_common.quickinit import quick_init

from ..control.interface import VehicleState
from ..messages import GpsFix, SensorFrame
from .mav import FastDecoder, Packer, mavlink, new_parser, pack, parse_datagram

_FIELDS_BARO_ALT = 0x800
_ID_SENSOR, _ID_TRUTH = mavlink.MAVLINK_MSG_ID_HIL_SENSOR, mavlink.MAVLINK_MSG_ID_HIL_STATE_QUATERNION
_ID_GPS, _ID_HEARTBEAT = mavlink.MAVLINK_MSG_ID_HIL_GPS, mavlink.MAVLINK_MSG_ID_HEARTBEAT


@quick_init
@dataclass(frozen=True, slots=True)
class HilInput:
    frame: SensorFrame | None         # None: the datagram carried no HIL_SENSOR
    gps: tuple = ()                   # GpsFix es in this datagram (any fix type)
    end: bool = False                 # the simulator ended the session


NOTHING = HilInput(None)
_NO_CONTROLS = (0.0,) * 14   # HIL_ACTUATOR_CONTROLS controls[2:16]
_REPLY = struct.Struct("<Q2fB")   # HIL_ACTUATOR_CONTROLS' time_usec, controls[0:2], mode: their codes in "<QQ16fB"


def decode(msgs: list, home: PlaneFrame) -> HilInput:
    """The frame in one datagram's messages, its GPS fixes, and the end flag. The frame's own
    ``gps`` is empty: the caller hands it the fixes received since the last frame."""
    sensor = truth = None
    gps = []
    end = False
    for m in msgs:
        mid = m.get_msgId()
        if mid == _ID_SENSOR:
            sensor = m
        elif mid == _ID_TRUTH:
            truth = m
        elif mid == _ID_GPS:
            gps.append(gps_fix(home, m.time_usec, m.lat, m.lon, m.alt, m.eph, m.epv, m.vel, m.vn, m.ve, m.vd,
                               m.cog, m.fix_type, m.satellites_visible))
        elif mid == _ID_HEARTBEAT and m.system_status == mavlink.MAV_STATE_POWEROFF:
            end = True
    if sensor is None:
        return HilInput(None, tuple(gps), end)
    vs = None
    if truth is not None:
        vs = truth_state(home, truth.lat, truth.lon, truth.alt, truth.vx, truth.vy, truth.vz,
                         truth.attitude_quaternion, truth.pitchspeed)
    baro = sensor.pressure_alt - home.alt_m if sensor.fields_updated & _FIELDS_BARO_ALT else None
    return HilInput(SensorFrame(sensor.time_usec, sensor.ygyro, sensor.xacc, sensor.zacc, baro, (), vs), tuple(gps), end)


def gps_fix(home: PlaneFrame, time_usec, lat, lon, alt, eph, epv, vel, vn, ve, vd, cog, fix_type, sats) -> GpsFix:
    """A ``HIL_GPS``'s fields as a ``GpsFix``: in the flight plane, and as sent."""
    x, _, z = home.to_plane(lat * 1e-7, lon * 1e-7, alt * 1e-3)
    xd, _, zd = home.vel_to_plane(vn * 0.01, ve * 0.01, vd * 0.01)
    return GpsFix(time_usec, x, z, xd, zd, fix_type, lat, lon, alt, eph, epv, vel, cog, sats)


def truth_state(home: PlaneFrame, lat, lon, alt, vx, vy, vz, q, pitchspeed) -> VehicleState:
    """A ``HIL_STATE_QUATERNION``'s ground truth as a ``VehicleState`` in the flight plane."""
    x, _, z = home.to_plane(lat * 1e-7, lon * 1e-7, alt * 1e-3)
    xd, _, zd = home.vel_to_plane(vx * 0.01, vy * 0.01, vz * 0.01)
    return VehicleState(x, z, pitch_from_quaternion(*q), xd, zd, pitchspeed)


def decode_carried(carried: tuple, home: PlaneFrame) -> SensorFrame:
    """``decode`` of a frame handed across in-process (``simulator.link.HilCodec.frame_carried``:
    ``(truth, gps, sensor)``, each message's values in wire order or None): the ``SensorFrame``
    with its GPS fix, if any, already in (what the lockstep's ``replace`` of ``decode``'s frame
    gave), read by index instead of through message objects; the same arithmetic (``gps_fix``,
    ``truth_state``), the same values (tests/unit/test_hil_codec.py)."""
    tv, gv, sv = carried
    vs = None if tv is None else truth_state(home, tv[8], tv[9], tv[10], tv[11], tv[12], tv[13], tv[1:5], tv[6])
    baro = sv[12] - home.alt_m if sv[14] & _FIELDS_BARO_ALT else None
    gps = () if gv is None else (gps_fix(home, gv[0], gv[1], gv[2], gv[3], gv[4], gv[5], gv[6], gv[7], gv[8],
                                         gv[9], gv[10], gv[11], gv[12]),)
    return SensorFrame(sv[0], sv[5], sv[1], sv[3], baro, gps, vs)


@dataclass
class HilStats:
    frames: int = 0
    duplicate_frames: int = 0     # a frame resent by the simulator: answered again, not re-run
    stale_frames: int = 0         # older than the last one handled: ignored
    jump_frames: int = 0          # more than frameclock.MAX_FRAME_STEP_US ahead of the last one run: rejected
    resync_frames: int = 0        # the clock followed a run of frames past such a gap (frameclock.py)
    bad_packets: int = 0
    datagrams_in: int = 0

    def as_dict(self) -> dict:
        return dict(self.__dict__)


class HilCodec:
    """The HIL link's decoding of frames and encoding of replies, without a socket: ``HilClient``
    adds the socket, and the tests' in-process lockstep harness uses this alone."""

    def __init__(self, home: PlaneFrame, system_id: int = 1):
        self.home = home
        self.mav = new_parser(system_id, mavlink.MAV_COMP_ID_AUTOPILOT1)
        self.stats = HilStats()
        self._fast = FastDecoder([mavlink.MAVLink_hil_state_quaternion_message, mavlink.MAVLink_hil_gps_message,
                                  mavlink.MAVLink_hil_sensor_message, mavlink.MAVLink_heartbeat_message])
        self._act = Packer(mavlink.MAVLink_hil_actuator_controls_message)   # pymavlink's bytes, precompiled

    def decode_datagram(self, data: bytes) -> HilInput:
        """One datagram from the simulator, decoded (the fast path for the three HIL messages)."""
        self.stats.datagrams_in += 1
        msgs = self._fast.decode(data)
        if msgs is None:
            msgs, bad = parse_datagram(self.mav, data)
            self.stats.bad_packets += bad
        return decode(msgs, self.home)

    def actuators(self, time_usec: int, left: float, right: float, armed: bool) -> bytes:
        # wire order: time_usec, flags, controls[16], mode
        return self._act.pack(self.mav, time_usec, 0, left, right, *_NO_CONTROLS,
                              mavlink.MAV_MODE_FLAG_SAFETY_ARMED if armed else 0)

    def decode_carried(self, carried: tuple) -> SensorFrame:
        """``decode_datagram`` of an in-process frame (``decode_carried``), counted as a datagram."""
        self.stats.datagrams_in += 1
        return decode_carried(carried, self.home)

    def actuators_carried(self, time_usec: int, left: float, right: float, armed: bool) -> tuple:
        """The in-process lockstep's reply: ``(time_usec, (controls[0], controls[1]), mode)`` as the
        simulator unpacks them from ``actuators``' message (float32 through the fields' struct
        codes; the zero fields are left out, which cannot fail to pack); ``mav.seq`` advances."""
        mav = self.mav
        mav.seq = (mav.seq + 1) % 256
        t, left, right, mode = _REPLY.unpack(_REPLY.pack(time_usec, left, right,
                                                         mavlink.MAV_MODE_FLAG_SAFETY_ARMED if armed else 0))
        return t, (left, right), mode


class HilClient(HilCodec):
    """``spin_s``: how long ``recv`` polls the socket before it blocks. Lockstep frames come back
    within a few hundred microseconds, and a blocked process takes tens of microseconds to wake
    on each of the two hops, so a short poll is what lets the two-process SITL run tens of times
    faster than real time; it costs the CPU time of the poll (0 turns it off)."""

    def __init__(self, host: str, port: int, home: PlaneFrame, system_id: int = 1, spin_s: float = 0.002,
                 session_key: bytes | None = None):
        """``session_key``: the HIL session key; the ``HEARTBEAT`` that opens the session is signed
        with it, and a simulator given the same key takes only such a sender as its peer."""
        super().__init__(home, system_id)
        self._hello_mav = None
        if session_key is not None:      # a parser of its own: the frames' replies stay unsigned
            self._hello_mav = new_parser(system_id, mavlink.MAV_COMP_ID_AUTOPILOT1)
            sg = self._hello_mav.signing
            sg.secret_key, sg.sign_outgoing, sg.link_id = bytes(session_key), True, 0
        self.sim = (host, port)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("0.0.0.0" if host not in ("127.0.0.1", "localhost") else "127.0.0.1", 0))
        self.sock.connect(self.sim)      # one peer: no address lookup per datagram
        self.spin_s = spin_s

    def hello(self) -> None:
        hb = mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_GENERIC,
                                               0, 0, mavlink.MAV_STATE_BOOT, 3)
        if self._hello_mav is None:
            self.send(pack(self.mav, hb))
            return
        sg = self._hello_mav.signing             # the signing timestamps follow the wall clock
        sg.timestamp = max(sg.timestamp, now_timestamp())
        self.send(pack(self._hello_mav, hb))

    def end(self) -> None:
        """End the session from this side: a HEARTBEAT in MAV_STATE_POWEROFF (the simulator stops
        after the frame it has just been answered for), sent three times: it is never answered,
        and on a lossy link one copy may be lost."""
        hb = mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_GENERIC,
                                               0, 0, mavlink.MAV_STATE_POWEROFF, 3)
        data = pack(self.mav, hb)
        for _ in range(3):
            self.send(data)

    def _recv_bytes(self, timeout_s: float, idle=None, talk=None) -> bytes | None:
        """One datagram, polling first for ``spin_s``; ``idle()`` is called about every 5 ms of
        waiting (the ground-station link is served from there). ``talk``: a second link served as
        its datagrams come while this one waits, whenever ``talk.wants_reading(now)`` says so (the
        ground-station link during a transfer: an upload is a round trip per item, and a round
        trip per tick is a tick per item); ``talk.poll()`` reads it, ``talk.fileno()`` is its
        socket."""
        sock = self.sock
        now = time.perf_counter()
        end = now + timeout_s
        next_idle = now + 0.005
        if self.spin_s > 0.0:
            sock.setblocking(False)
            spin_end = now + min(self.spin_s, timeout_s)
            while True:
                try:
                    return sock.recv(65535)
                except BlockingIOError:
                    now = time.perf_counter()
                    if now >= spin_end:
                        break
                    if idle is not None and now >= next_idle:
                        idle()
                        next_idle = now + 0.005
                    elif talk is not None and talk.wants_reading(now):
                        talk.poll()
                    os.sched_yield()   # an oversubscribed machine: let the peer run
        while True:
            now = time.perf_counter()
            if now >= end:
                return None
            if idle is not None and now >= next_idle:
                idle()
                next_idle = now + 0.005
            wait = max(min(end - now, 0.005 if idle is not None else end - now), 1e-4)
            if talk is not None and talk.wants_reading(now):    # whichever comes first
                ready, _, _ = select.select([sock, talk], [], [], wait)
                if sock in ready:
                    sock.setblocking(False)
                    try:
                        return sock.recv(65535)
                    except BlockingIOError:
                        pass
                if talk not in ready or talk.poll():
                    continue
                wait = max(min(end - time.perf_counter(), wait), 1e-4)   # read nothing: do not spin on it
            sock.settimeout(wait)
            try:
                return sock.recv(65535)
            except socket.timeout:
                continue

    def recv(self, timeout_s: float, idle=None, talk=None) -> HilInput | None:
        """One datagram from the simulator, decoded; None on timeout, ``NOTHING`` (no frame, no
        fix) when the simulator is not there (yet) or the datagram held nothing it knows.
        ``idle``, ``talk``: as ``_recv_bytes``."""
        try:
            data = self._recv_bytes(timeout_s, idle, talk)
        except ConnectionRefusedError:   # simulator not there (yet)
            return NOTHING
        if data is None:
            return None
        return self.decode_datagram(data)

    def send(self, data: bytes) -> None:
        try:
            self.sock.send(data)
        except OSError:
            pass

    def close(self) -> None:
        self.sock.close()
