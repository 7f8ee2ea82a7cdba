"""The ground-station link: MAVLink 2 over UDP towards QGroundControl, MAVProxy, MAVSDK, scripts.

It sends to a default address (``127.0.0.1:14550``) and to whoever talks to it. Rates are in
wall time whatever the simulation speed: that is what a ground station expects, and the one
place where the autopilot reads the wall clock (link timing only, never control).

This file is the socket, the peers, the dispatch of what comes in, the command protocol (one
``COMMAND_ACK`` per command, a resend acknowledged again, not run twice, unknown commands
``UNSUPPORTED``), ``STATUSTEXT`` (the tick's events, and refusals' reasons), and two timers: a
ground station that sent heartbeats and went quiet for ``COM_GCS_TO`` (``GcsLost``), offboard
setpoints older than ``COM_OF_LOSS_T`` in OFFBOARD (``OffboardLost``); what to do about either is
the commander's. The rest is in its own files: ``telemetry.py`` (``VehicleStatus`` to messages, at
PX4's rates, changeable with ``MAV_CMD_SET_MESSAGE_INTERVAL``), ``commands.py`` (``COMMAND_LONG``,
``COMMAND_INT`` and ``SET_MODE`` to typed commands), ``param_proto.py`` (the parameter protocol),
``mission_proto.py`` (missions, fences, rally points). The link holds a ``VehicleHandle`` (check and
submit commands, the latest status, the parameter store), never the core.

``PROTOCOL_VERSION`` (300; not in pymavlink's common dialect, declared in ``link/mav.py``) answers
``MAV_CMD_REQUEST_PROTOCOL_VERSION`` and ``MAV_CMD_REQUEST_MESSAGE(300)``: MAVLink 2 only (version
and max 200, min 200), as QGroundControl asks before it settles on MAVLink 2. MAVLink FTP is
answered with NAKs (not served). Messages for another system id are ignored, as MAVLink routing
says.

The standard-modes messages (not in pymavlink's common dialect either, declared in ``link/mav.py``):
``CURRENT_MODE`` (436) is streamed at 1 Hz and sent at once on each mode change;
``AVAILABLE_MODES`` (435) answers ``MAV_CMD_REQUEST_MESSAGE(435, index)``, every mode for index 0.
Mode numbers and names: ``tandem_common/modes.py``.
"""
from __future__ import annotations

import math
import socket
import struct
import time
from dataclasses import dataclass

from .. import messages as C
from . import commands as CMD
from . import telemetry as T
from .mav import (MAVLINK_MSG_ID_AVAILABLE_MODES, MAVLINK_MSG_ID_PROTOCOL_VERSION, MAVLink_protocol_version_message,
                  mavlink, new_parser, pack, parse_datagram)
from .mission_proto import MissionProto
from .param_proto import ParamProto
from .telemetry import DEFAULT_INTERVALS

m = mavlink
CAPABILITIES = (m.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT | m.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
                | m.MAV_PROTOCOL_CAPABILITY_MISSION_INT | m.MAV_PROTOCOL_CAPABILITY_MAVLINK2
                | m.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE | m.MAV_PROTOCOL_CAPABILITY_MISSION_RALLY)
_SEVERITY = {"info": m.MAV_SEVERITY_INFO, "notice": m.MAV_SEVERITY_NOTICE, "warning": m.MAV_SEVERITY_WARNING,
             "error": m.MAV_SEVERITY_ERROR}
# MAVLink FTP (the header of FILE_TRANSFER_PROTOCOL's payload): opcodes and error codes used
FTP_TERMINATE_SESSION, FTP_RESET_SESSIONS, FTP_ACK, FTP_NAK = 1, 2, 128, 129
FTP_OPENS_AND_LISTS = (3, 4, 11, 16)          # ListDirectory, OpenFileRO, OpenFileWO, ListDirectoryWithTime
FTP_ERR_UNKNOWN_COMMAND, FTP_ERR_FILE_NOT_FOUND = 7, 10


class GcsStats:
    datagrams_in: int = 0
    bad_packets: int = 0
    other_system: int = 0
    commands: int = 0
    command_resends: int = 0
    params_set: int = 0
    params_refused: int = 0
    ftp_refused: int = 0          # MAVLink FTP requests answered with a NAK (not served)
    handler_errors: int = 0

    def as_dict(self) -> dict:
        return dict(self.__dict__)


@dataclass
class _Cached:
    key: tuple
    result: int
    confirmation: int
    wall_s: float


class GcsLink:
    def __init__(self, vehicle, home, system_id: int = 1, bind: tuple[str, int] = ("0.0.0.0", 0),
                 target: tuple[str, int] | None = ("127.0.0.1", 14550)):
        self.vehicle = vehicle          # a core.VehicleHandle
        self.home = home
        self.sysid = system_id
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setblocking(False)
        self.sock.bind(bind)
        self.address = self.sock.getsockname()
        self.peers: list[tuple] = [target] if target else []
        self.mav = new_parser(system_id, m.MAV_COMP_ID_AUTOPILOT1)
        self.stats = GcsStats()
        self.intervals = dict(DEFAULT_INTERVALS)
        self.last_rx_s = -1e9          # wall time (perf_counter) of the last datagram from a ground station
        self._next: dict[int, float] = {}
        self._cache: dict[tuple, _Cached] = {}
        self._events: list = []        # events of ticks, to go out as STATUSTEXT (and MISSION_ITEM_REACHED)
        self._text_id = 0
        self._after_ack: list = []
        self.missions = MissionProto(self, vehicle)
        self.params = ParamProto(self, vehicle)
        self.last_gcs_heartbeat_s: float | None = None
        self.gcs_lost = False
        self.setpoint_wall_s = -1e9    # when the last offboard setpoint came (monotonic)
        self._boot = time.monotonic()
        self._mode_sent = None         # the mode the last CURRENT_MODE said (one more at each change)

    def fileno(self) -> int:
        return self.sock.fileno()

    def close(self) -> None:
        self.sock.close()

    # -- sending --------------------------------------------------------------------------------
    def _send(self, msg, to: tuple | None = None) -> None:
        data = pack(self.mav, msg)
        for peer in ([to] if to else self.peers):
            try:
                self.sock.sendto(data, peer)
            except OSError:
                pass

    def statustext(self, text: str, severity: str = "info") -> None:
        """One STATUSTEXT, or MAVLink 2 chunks (same ``id``, ``chunk_seq`` 0, 1, ...) past 50 characters."""
        data = text.encode(errors="replace")
        if len(data) <= 50:
            self._send(m.MAVLink_statustext_message(_SEVERITY[severity], data, 0, 0))
            return
        self._text_id = self._text_id % 65535 + 1
        for seq, i in enumerate(range(0, len(data), 50)):
            self._send(m.MAVLink_statustext_message(_SEVERITY[severity], data[i:i + 50], self._text_id, seq))
        if len(data) % 50 == 0:       # a chunk shorter than 50 ends the text
            self._send(m.MAVLink_statustext_message(_SEVERITY[severity], b"", self._text_id, seq + 1))

    def post(self, events) -> None:
        """A tick's events: sent at the next service call."""
        self._events.extend(events)

    def service(self, now_s: float | None = None) -> None:
        """Answer what came in, send what is due: call often (every tick, and while waiting)."""
        now = time.monotonic() if now_s is None else now_s
        self.poll()
        st = self.vehicle.status
        if st.mode != self._mode_sent:
            self._mode_sent = st.mode
            self._send(T.current_mode(st.mode))
        for mid, period in self.intervals.items():
            if period <= 0.0:
                continue
            if now >= self._next.get(mid, 0.0):
                self._next[mid] = now + period
                msg = T.message(mid, st, self.home)
                if msg is not None:
                    self._send(msg)
        events, self._events = self._events, []
        for ev in events:
            self.statustext(ev.text, "warning" if "fault" in ev.text or "refused" in ev.text else "info")
        self.params.service()
        self.missions.service(now)
        self._check_gcs_loss(now)
        self._check_offboard_loss(now)
        for ev in events:
            if ev.kind == C.EventKind.ITEM_REACHED:
                self._send(m.MAVLink_mission_item_reached_message(ev.fields["seq"]))

    def _setpoint(self, msg) -> None:
        """Offboard: a LOCAL_NED position, velocity and acceleration target, projected onto the plane."""
        if msg.coordinate_frame != m.MAV_FRAME_LOCAL_NED:
            self.statustext(f"setpoint ignored: frame {msg.coordinate_frame} (only LOCAL_NED, 1)", "warning")
            return
        mask = msg.type_mask
        psi = math.radians(self.home.heading_deg)
        c, s = math.cos(psi), math.sin(psi)

        def along(n, e, d, bit):
            if mask & bit or not all(map(math.isfinite, (n, e, d))):
                return None, None
            return n * c + e * s, -d
        vs = self.vehicle.status.state
        x, z = along(msg.x, msg.y, msg.z, m.POSITION_TARGET_TYPEMASK_X_IGNORE)
        xd, zd = along(msg.vx, msg.vy, msg.vz, m.POSITION_TARGET_TYPEMASK_VX_IGNORE)
        xdd, zdd = along(msg.afx, msg.afy, msg.afz, m.POSITION_TARGET_TYPEMASK_AX_IGNORE)
        here = (vs.x_m, vs.z_m) if vs is not None else (0.0, 0.0)
        v = self.vehicle.submit(C.OffboardSetpoint(x, z, xd, zd, xdd, zdd, here))
        if not v.accepted:                 # bounded as a reposition is: the last good one stays
            if v.text != getattr(self, "_setpoint_refused", None):   # said once per reason
                self._setpoint_refused = v.text
                self.statustext(v.text, "warning")
            return
        self._setpoint_refused = None
        self.setpoint_wall_s = time.monotonic()

    def _check_offboard_loss(self, now: float) -> None:
        """Offboard setpoints older than COM_OF_LOSS_T in OFFBOARD: the commander reacts."""
        if self.vehicle.status.mode == C.Mode.OFFBOARD and now - self.setpoint_wall_s > self.vehicle.params["COM_OF_LOSS_T"]:
            self.vehicle.submit(C.OffboardLost())
            self.setpoint_wall_s = now + 1e9     # once

    def _check_gcs_loss(self, now: float) -> None:
        """A ground station that sent heartbeats and went quiet for COM_GCS_TO is lost (wall time:
        the one place the autopilot's behaviour depends on it); the commander reacts (COM_GCSL_ACT)."""
        last = self.last_gcs_heartbeat_s
        if last is None or self.gcs_lost or now - last < self.vehicle.params["COM_GCS_TO"]:
            return
        self.gcs_lost = True
        self.vehicle.submit(C.GcsLost())

    # -- receiving ------------------------------------------------------------------------------
    def poll(self) -> None:
        while True:
            try:
                data, addr = self.sock.recvfrom(65535)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:
                return
            self.stats.datagrams_in += 1
            self.last_rx_s = time.perf_counter()
            if addr not in self.peers:
                self.peers.append(addr)
            msgs, bad = parse_datagram(self.mav, data)
            self.stats.bad_packets += bad
            for msg in msgs:
                try:
                    self._handle(msg, addr)
                except Exception as e:   # a message the link cannot handle must never stop the autopilot
                    self.stats.handler_errors += 1
                    self.statustext(f"{msg.get_type()} not handled: {type(e).__name__}: {e}", "error")

    def _for_us(self, msg) -> bool:
        ts = getattr(msg, "target_system", 0)
        if ts not in (0, self.sysid):
            self.stats.other_system += 1
            return False
        return True

    def _handle(self, msg, addr) -> None:
        t = msg.get_type()
        if t == "HEARTBEAT":
            if msg.type == m.MAV_TYPE_GCS:
                self.last_gcs_heartbeat_s = time.monotonic()
                if self.gcs_lost:
                    self.gcs_lost = False
                    self.vehicle.submit(C.GcsRegained())
                    self.statustext("ground station regained")
            return
        if not self._for_us(msg):
            return
        if t in ("COMMAND_LONG", "COMMAND_INT"):
            self._command(msg, addr, t == "COMMAND_INT")
        elif t == "SET_MODE":
            got = CMD.mode_command(msg.custom_mode, self._setpoint_age())
            why = got.text if isinstance(got, CMD.Reply) else self._submit(got)
            if why:
                self.statustext(why, "warning")
        elif t == "PARAM_REQUEST_LIST":
            self.params.on_request_list(msg, addr)
        elif t == "PARAM_REQUEST_READ":
            self.params.on_request_read(msg, addr)
        elif t == "PARAM_SET":
            self.params.on_set(msg, addr)
        elif t == "SET_POSITION_TARGET_LOCAL_NED":
            self._setpoint(msg)
        elif t == "MISSION_COUNT":
            self.missions.on_count(msg, addr)
        elif t in ("MISSION_ITEM_INT", "MISSION_ITEM"):
            self.missions.on_item(msg, addr, t == "MISSION_ITEM_INT")
        elif t == "MISSION_REQUEST_LIST":
            self.missions.on_request_list(msg, addr)
        elif t in ("MISSION_REQUEST_INT", "MISSION_REQUEST"):
            self.missions.on_request(msg, addr, t == "MISSION_REQUEST_INT")
        elif t == "MISSION_CLEAR_ALL":
            self.missions.on_clear(msg, addr)
        elif t == "FILE_TRANSFER_PROTOCOL":
            self._ftp(msg, addr)
        elif t == "MISSION_SET_CURRENT":
            why = self._submit(C.SetCurrent(msg.seq))
            if why:
                self.statustext(why, "warning")
            self._send(T.mission_current(self.vehicle.status), addr)

    def _ftp(self, msg, addr) -> None:
        """MAVLink FTP is not served: every request is answered at once with a NAK (FileNotFound
        for an open or a listing, UnknownCommand otherwise; sessions are acknowledged closed), so
        clients that try it first (MAVProxy's parameter download, QGroundControl's metadata) fall
        back to the plain protocols without waiting out their timeouts."""
        data = bytes(msg.payload)
        if len(data) < 12:
            return
        seq, session, opcode = struct.unpack_from("<HBB", data)
        offset = struct.unpack_from("<I", data, 8)[0]
        if opcode in (FTP_TERMINATE_SESSION, FTP_RESET_SESSIONS):
            reply, size, body = FTP_ACK, 0, b""
        else:
            err = FTP_ERR_FILE_NOT_FOUND if opcode in FTP_OPENS_AND_LISTS else FTP_ERR_UNKNOWN_COMMAND
            reply, size, body = FTP_NAK, 1, bytes([err])
        payload = struct.pack("<HBBBBBBI", (seq + 1) & 0xFFFF, session, reply, size, opcode, 0, 0, offset) + body
        self.stats.ftp_refused += 1
        self._send(m.MAVLink_file_transfer_protocol_message(0, msg.get_srcSystem(), msg.get_srcComponent(),
                                                            payload.ljust(251, b"\0")), addr)

    # -- commands -------------------------------------------------------------------------------
    def _setpoint_age(self) -> float:
        return time.monotonic() - self.setpoint_wall_s

    def _submit(self, command) -> str | None:
        """Submit a command to the vehicle: None if accepted, else the reason."""
        v = self.vehicle.submit(command)
        return None if v.accepted else v.text

    def _ack(self, msg, command: int, result: int, addr) -> None:
        self._send(m.MAVLink_command_ack_message(command, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent()), addr)

    def _command(self, msg, addr, is_int: bool) -> None:
        self.stats.commands += 1
        cmd = msg.command
        params = (msg.param1, msg.param2, msg.param3, msg.param4,
                  (msg.x, msg.y, msg.z) if is_int else (msg.param5, msg.param6, msg.param7))
        key = (msg.get_srcSystem(), msg.get_srcComponent(), cmd)
        conf = 0 if is_int else msg.confirmation
        now = time.monotonic()
        c = self._cache.get(key)
        if c is not None and c.key == params and conf > c.confirmation and now - c.wall_s < 5.0:
            self.stats.command_resends += 1       # a retransmission of a command already done
            c.confirmation = conf
            self._ack(msg, cmd, c.result, addr)
            return
        self._after_ack = []
        result = self._run_command(msg, (*params[:4], *params[4]), is_int)
        self._cache[key] = _Cached(params, result, conf, now)
        self._ack(msg, cmd, result, addr)
        for out in self._after_ack:     # REQUEST_MESSAGE: the ACK first, then the message
            self._send(out)

    def _refuse(self, why: str) -> int:
        self.statustext(why, "warning")
        return m.MAV_RESULT_DENIED

    def _run_command(self, msg, p: tuple, is_int: bool) -> int:
        got = CMD.decode(msg, p, is_int, self.home, self._setpoint_age())
        if isinstance(got, CMD.Reply):
            if got.text:
                self.statustext(got.text, "warning")
            return got.result
        if isinstance(got, CMD.LinkRequest):
            return self._link_request(got)
        why = self._submit(got)
        return m.MAV_RESULT_ACCEPTED if why is None else self._refuse(why)

    def _link_request(self, req) -> int:
        if req.kind == "capabilities":
            self._after_ack.append(self._autopilot_version())
            return m.MAV_RESULT_ACCEPTED
        if req.kind == "interval":
            mid, us = req.message_id, req.interval_us
            if mid not in DEFAULT_INTERVALS:
                return self._refuse(f"message interval: message {mid} is not streamed")
            self.intervals[mid] = DEFAULT_INTERVALS[mid] if us == 0 else (0.0 if us < 0 else us / 1e6)
            self._next[mid] = 0.0        # the new rate from now, not after the old period
            return m.MAV_RESULT_ACCEPTED
        return self._request_message(req.message_id, req.index)

    def _request_message(self, mid: int, index: int = 0) -> int:
        if mid == MAVLINK_MSG_ID_AVAILABLE_MODES:
            modes = T.available_modes(index)
            if not modes:
                return self._refuse(f"AVAILABLE_MODES: no mode {index} (1 to {len(T.available_modes())}, or 0 for every mode)")
            self._after_ack.extend(modes)
        elif mid == m.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            self._after_ack.append(self._autopilot_version())
        elif mid == MAVLINK_MSG_ID_PROTOCOL_VERSION:
            self._after_ack.append(MAVLink_protocol_version_message(200, 200, 200))
        elif mid == m.MAVLINK_MSG_ID_HOME_POSITION:
            self._after_ack.append(T.home_position(self.home))
        elif mid in DEFAULT_INTERVALS:
            out = T.message(mid, self.vehicle.status, self.home)
            if out is None:
                return m.MAV_RESULT_TEMPORARILY_REJECTED
            self._after_ack.append(out)
        else:
            return m.MAV_RESULT_UNSUPPORTED
        return m.MAV_RESULT_ACCEPTED

    def _autopilot_version(self):
        return m.MAVLink_autopilot_version_message(CAPABILITIES, 0x00010000, 0, 0, 0, bytes(8), bytes(8), bytes(8),
                                                   0, 0, 0, bytes(18))
