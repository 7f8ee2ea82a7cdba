"""The ground-station link: MAVLink 2 over UDP towards QGroundControl, MAVProxy, MAVSDK, scripts.

It sends to a default address (``127.0.0.1:14550``) and to whoever talks to it. Rates are in
wall time whatever the simulation speed: that is what a ground station expects, and the one
place where the autopilot reads the wall clock (link timing only, never control).

``PROTOCOL_VERSION`` (300; not in pymavlink's common dialect, declared in ``link/mav.py``) answers
``MAV_CMD_REQUEST_PROTOCOL_VERSION`` and ``MAV_CMD_REQUEST_MESSAGE(300)``: MAVLink 2 only (version
and max 200, min 200), as QGroundControl asks before it settles on MAVLink 2.

Served: heartbeat; telemetry (``SYS_STATUS``, ``EXTENDED_SYS_STATE``, ``ATTITUDE``,
``LOCAL_POSITION_NED``, ``GLOBAL_POSITION_INT``, ``HOME_POSITION``, ``MISSION_CURRENT``,
``GPS_RAW_INT``, ``VFR_HUD``) at PX4's rates, changeable with ``MAV_CMD_SET_MESSAGE_INTERVAL``; ``STATUSTEXT`` on events; the command
protocol (one ``COMMAND_ACK`` per command, a resend acknowledged again, not run twice, unknown
commands ``UNSUPPORTED``); ``SET_MODE``; the parameter protocol over the one registry. Messages
for another system id are ignored, as MAVLink routing says.
"""
from __future__ import annotations

import math
import socket
import struct
import time
from dataclasses import dataclass

from .. import params as P
from tandem_common import modes as M
from ..commander.sequencer import LAND, LANDED, STANDBY, TAKEOFF
from .mav import (MAVLINK_MSG_ID_PROTOCOL_VERSION, MAVLink_protocol_version_message, mavlink, new_parser, pack,
                  parse_datagram)
from .mission_link import MissionLink

m = mavlink
CAPABILITIES = (m.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT | m.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
                | m.MAV_PROTOCOL_CAPABILITY_MISSION_INT | m.MAV_PROTOCOL_CAPABILITY_MAVLINK2
                | m.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE | m.MAV_PROTOCOL_CAPABILITY_MISSION_RALLY)
# telemetry intervals in seconds (PX4's normal rates as a guide)
DEFAULT_INTERVALS = {
    m.MAVLINK_MSG_ID_HEARTBEAT: 1.0, m.MAVLINK_MSG_ID_SYS_STATUS: 1.0, m.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 1.0,
    m.MAVLINK_MSG_ID_ATTITUDE: 1 / 15, m.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 0.2,
    m.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 0.2, m.MAVLINK_MSG_ID_HOME_POSITION: 2.0,
    m.MAVLINK_MSG_ID_MISSION_CURRENT: 1.0, m.MAVLINK_MSG_ID_GPS_RAW_INT: 0.2, m.MAVLINK_MSG_ID_VFR_HUD: 0.25,
}
_SEVERITY = {"info": m.MAV_SEVERITY_INFO, "notice": m.MAV_SEVERITY_NOTICE, "warning": m.MAV_SEVERITY_WARNING,
             "error": m.MAV_SEVERITY_ERROR}
# MAVLink FTP (the header of FILE_TRANSFER_PROTOCOL's payload): opcodes and error codes used
FTP_TERMINATE_SESSION, FTP_RESET_SESSIONS, FTP_ACK, FTP_NAK = 1, 2, 128, 129
FTP_OPENS_AND_LISTS = (3, 4, 11, 16)          # ListDirectory, OpenFileRO, OpenFileWO, ListDirectoryWithTime
FTP_ERR_UNKNOWN_COMMAND, FTP_ERR_FILE_NOT_FOUND = 7, 10
FORCE_MAGIC = 21196   # MAV_CMD_COMPONENT_ARM_DISARM param2: force


@dataclass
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


def _int(v: float, default: int = 0) -> int:
    """A command parameter as a whole number; NaN (MAVSDK's 'unused') and inf give the default."""
    return int(round(v)) if math.isfinite(v) else default


def _param_type(p: P.Param) -> int:
    return m.MAV_PARAM_TYPE_REAL32 if p.kind == "float" else m.MAV_PARAM_TYPE_INT32


class GcsLink:
    def __init__(self, ap, home, system_id: int = 1, bind: tuple[str, int] = ("0.0.0.0", 0),
                 target: tuple[str, int] | None = ("127.0.0.1", 14550)):
        self.ap = ap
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
        self._param_queue: list[int] = []
        self._events_sent = 0
        self._text_id = 0
        self._after_ack: list = []
        self.missions = MissionLink(self)
        self._reached_sent = 0
        self.last_gcs_heartbeat_s: float | None = None
        self.gcs_lost = False
        self._boot = time.monotonic()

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

    def _time_boot_ms(self) -> int:
        """Simulated time since the start (the autopilot boots with the simulation)."""
        return int(self.ap.t_us // 1000) & 0xFFFFFFFF

    def heartbeat(self):
        c = self.ap.commander
        base = m.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (m.MAV_MODE_FLAG_SAFETY_ARMED if c.armed else 0)
        if c.mode not in (STANDBY,):
            base |= m.MAV_MODE_FLAG_AUTO_ENABLED | m.MAV_MODE_FLAG_GUIDED_ENABLED | m.MAV_MODE_FLAG_STABILIZE_ENABLED
        state = m.MAV_STATE_ACTIVE if c.armed else m.MAV_STATE_STANDBY
        if self.ap.last is None:
            state = m.MAV_STATE_BOOT          # no frame from the simulator yet
        if self.ap.faults and c.armed:
            state = m.MAV_STATE_CRITICAL
        return m.MAVLink_heartbeat_message(m.MAV_TYPE_QUADROTOR, m.MAV_AUTOPILOT_GENERIC, base,
                                           M.REPORTED.get(c.mode, 0), state, 3)

    def _telemetry_message(self, mid: int):
        ap = self.ap
        vs = ap.last.state if ap.last is not None else None
        tb = self._time_boot_ms()
        if mid == m.MAVLINK_MSG_ID_HEARTBEAT:
            return self.heartbeat()
        if mid == m.MAVLINK_MSG_ID_SYS_STATUS:
            present = (m.MAV_SYS_STATUS_SENSOR_3D_GYRO | m.MAV_SYS_STATUS_SENSOR_3D_ACCEL
                       | m.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE | m.MAV_SYS_STATUS_SENSOR_GPS)
            h = ap.ekf.health()
            healthy = m.MAV_SYS_STATUS_SENSOR_3D_GYRO | m.MAV_SYS_STATUS_SENSOR_3D_ACCEL
            healthy |= m.MAV_SYS_STATUS_SENSOR_GPS if h.gps_fresh else 0
            healthy |= m.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE if h.baro_fresh else 0
            present |= m.MAV_SYS_STATUS_PREARM_CHECK          # QGroundControl's "ready to fly"
            healthy |= m.MAV_SYS_STATUS_PREARM_CHECK if ap.last is not None and ap.pre_arm_failure() is None else 0
            # no geofence is enforced (fence items are obstacles), so none can fail: healthy, as ArduPilot
            # reports an absent fence; a 0 here is read by MAVProxy as "fence breach"
            healthy |= m.MAV_SYS_STATUS_GEOFENCE
            return m.MAVLink_sys_status_message(present, present, healthy, 0, 16000, -1, -1, 0, 0, 0, 0, 0, 0)
        if mid == m.MAVLINK_MSG_ID_EXTENDED_SYS_STATE:
            c = ap.commander
            landed = (m.MAV_LANDED_STATE_ON_GROUND if not c.armed or c.mode == LANDED or not ap.airborne() and c.mode != TAKEOFF
                      else m.MAV_LANDED_STATE_TAKEOFF if c.mode == TAKEOFF
                      else m.MAV_LANDED_STATE_LANDING if c.mode == LAND else m.MAV_LANDED_STATE_IN_AIR)
            return m.MAVLink_extended_sys_state_message(m.MAV_VTOL_STATE_MC, landed)
        if mid == m.MAVLINK_MSG_ID_GPS_RAW_INT:
            g = ap.gps_raw
            if g is None:
                return None
            return m.MAVLink_gps_raw_int_message(g.time_usec, g.fix_type, g.lat, g.lon, g.alt, g.eph, g.epv,
                                                 g.vel, g.cog, g.satellites_visible)
        if vs is None:
            return None
        if mid == m.MAVLINK_MSG_ID_VFR_HUD:      # no airspeed sensor: ground speed in both fields
            gs = abs(vs.xd_mps)
            hdg = int(round(self.home.heading_deg + (180.0 if vs.xd_mps < -0.1 else 0.0))) % 360
            out = ap.last
            throttle = int(round(50.0 * (out.left + out.right))) if out is not None and out.armed else 0
            return m.MAVLink_vfr_hud_message(gs, gs, hdg, throttle, self.home.alt_m + vs.z_m, vs.zd_mps)
        if mid == m.MAVLINK_MSG_ID_ATTITUDE:
            return m.MAVLink_attitude_message(tb, 0.0, vs.th_rad, math.radians(self.home.heading_deg), 0.0, vs.thd_radps, 0.0)
        n, e, d = self.home.vel_to_ned(vs.x_m, vs.z_m)   # position: the same rotation as velocity
        vn, ve, vd = self.home.vel_to_ned(vs.xd_mps, vs.zd_mps)
        if mid == m.MAVLINK_MSG_ID_LOCAL_POSITION_NED:
            return m.MAVLink_local_position_ned_message(tb, n, e, d, vn, ve, vd)
        if mid == m.MAVLINK_MSG_ID_GLOBAL_POSITION_INT:
            lat, lon, alt = self.home.to_global(vs.x_m, vs.z_m)
            hdg = int(round(self.home.heading_deg % 360.0 * 100)) % 36000
            return m.MAVLink_global_position_int_message(tb, int(round(lat * 1e7)), int(round(lon * 1e7)),
                                                         int(round(alt * 1000)), int(round(vs.z_m * 1000)),
                                                         int(round(vn * 100)), int(round(ve * 100)),
                                                         int(round(vd * 100)), hdg)
        if mid == m.MAVLINK_MSG_ID_HOME_POSITION:
            return self.home_position()
        if mid == m.MAVLINK_MSG_ID_MISSION_CURRENT:
            return self.missions.current_message()
        return None

    def home_position(self):
        h = self.home
        return m.MAVLink_home_position_message(int(round(h.lat_deg * 1e7)), int(round(h.lon_deg * 1e7)),
                                               int(round(h.alt_m * 1000)), 0.0, 0.0, 0.0, [1.0, 0.0, 0.0, 0.0],
                                               0.0, 0.0, 0.0)

    def service(self, now_s: float | None = None) -> None:
        """Answer what came in, send what is due: call often (every tick, and while waiting)."""
        now = time.monotonic() if now_s is None else now_s
        self.poll()
        for mid, period in self.intervals.items():
            if period <= 0.0:
                continue
            if now >= self._next.get(mid, 0.0):
                self._next[mid] = now + period
                msg = self._telemetry_message(mid)
                if msg is not None:
                    self._send(msg)
        evs = self.ap.commander.events + self.ap.events
        if len(evs) > self._events_sent:
            for _, text in sorted(evs)[self._events_sent:]:
                self.statustext(text, "warning" if "fault" in text or "refused" in text else "info")
            self._events_sent = len(evs)
        for _ in range(min(len(self._param_queue), 20)):   # paced: twenty PARAM_VALUEs per call
            self._send_param(self._param_queue.pop(0))
        self.missions.service(now)
        self._check_gcs_loss(now)
        self._check_offboard_loss(now)
        reached = self.ap.commander.reached
        while self._reached_sent < len(reached):
            self._send(m.MAVLink_mission_item_reached_message(reached[self._reached_sent][1]))
            self._reached_sent += 1

    def _setpoint(self, msg) -> None:
        """Offboard: a LOCAL_NED position, velocity and acceleration target, projected onto the plane."""
        if msg.coordinate_frame != m.MAV_FRAME_LOCAL_NED:
            self.statustext(f"setpoint ignored: frame {msg.coordinate_frame} (only LOCAL_NED, 1)", "warning")
            return
        mask = msg.type_mask
        home = self.home
        psi = math.radians(home.heading_deg)
        c, s = math.cos(psi), math.sin(psi)

        def along(n, e, d, bit):
            if mask & bit or not all(map(math.isfinite, (n, e, d))):
                return None, None
            return n * c + e * s, -d
        from ..core import OffboardSetpoint
        vs = self.ap.last.state if self.ap.last is not None else None
        x, z = along(msg.x, msg.y, msg.z, m.POSITION_TARGET_TYPEMASK_X_IGNORE)
        xd, zd = along(msg.vx, msg.vy, msg.vz, m.POSITION_TARGET_TYPEMASK_VX_IGNORE)
        xdd, zdd = along(msg.afx, msg.afy, msg.afz, m.POSITION_TARGET_TYPEMASK_AX_IGNORE)
        here = (vs.x_m, vs.z_m) if vs is not None else (0.0, 0.0)
        sp = OffboardSetpoint(x, z, xd, zd, xdd, zdd, here)
        if self.ap.offboard_sp is not None and self.ap.commander.mode == "OFFBOARD" and x is None:
            sp = OffboardSetpoint(x, z, xd, zd, xdd, zdd, self.ap.offboard_sp.here)
        self.ap.offboard_sp = sp
        self.ap.offboard_wall_s = time.monotonic()
        if self.ap.commander.mode == "OFFBOARD":
            self.ap.commander.source = sp     # the new setpoint takes over at once

    def _check_offboard_loss(self, now: float) -> None:
        ap = self.ap
        if ap.commander.mode == "OFFBOARD" and now - ap.offboard_wall_s > ap.store["COM_OF_LOSS_T"]:
            ok, why = ap.request("hold") if ap.airborne() else ap.request("land")
            ap._event(ap.t_us / 1e6, "offboard setpoints lost: hold" if ok else f"offboard setpoints lost ({why})")
            ap.offboard_wall_s = now + 1e9     # once

    def _check_gcs_loss(self, now: float) -> None:
        """A ground station that sent heartbeats and went quiet for COM_GCS_TO is lost (wall time:
        the one place the autopilot's behaviour depends on it); COM_GCSL_ACT says what to do."""
        last = self.last_gcs_heartbeat_s
        if last is None or self.gcs_lost or now - last < self.ap.store["COM_GCS_TO"]:
            return
        self.gcs_lost = True
        act = int(self.ap.store["COM_GCSL_ACT"])
        what = ("nothing", "hold", "rtl", "land")[act]
        if act and self.ap.airborne():
            ok, why = self.ap.request(what)
            self.ap._event(self.ap.t_us / 1e6, f"ground station lost: {what}" + ("" if ok else f" refused ({why})"))
        else:
            self.ap._event(self.ap.t_us / 1e6, "ground station lost")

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
                    self.statustext("ground station regained")
            return
        if not self._for_us(msg):
            return
        if t in ("COMMAND_LONG", "COMMAND_INT"):
            self._command(msg, addr, t == "COMMAND_INT")
        elif t == "SET_MODE":
            ok, why = self._set_mode(msg.custom_mode)
            if not ok:
                self.statustext(why, "warning")
        elif t == "PARAM_REQUEST_LIST":
            self._param_queue = list(range(len(P.PARAMS)))
        elif t == "PARAM_REQUEST_READ":
            idx = msg.param_index
            if idx < 0:
                name = msg.param_id if isinstance(msg.param_id, str) else msg.param_id.decode(errors="replace")
                name = name.rstrip("\x00")
                if name not in P.BY_NAME:
                    self.statustext(f"PARAM_REQUEST_READ: no parameter {name!r}", "warning")
                    return
                idx = [p.name for p in P.PARAMS].index(name)
            if 0 <= idx < len(P.PARAMS):
                self._send_param(idx, addr)
        elif t == "PARAM_SET":
            self._param_set(msg, addr)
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
            ok, why = self.missions.set_current(msg.seq)
            if not ok:
                self.statustext(why, "warning")
            self._send(self.missions.current_message(), addr)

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
        result = self._run_command(msg, cmd, params, is_int)
        self._cache[key] = _Cached(params, result, conf, now)
        self._ack(msg, cmd, result, addr)
        for out in self._after_ack:     # REQUEST_MESSAGE: the ACK first, then the message
            self._send(out)

    def _refuse(self, why: str) -> int:
        self.statustext(why, "warning")
        return m.MAV_RESULT_DENIED

    def _request(self, action: str, **kw) -> int:
        ok, why = self.ap.request(action, **kw)
        return m.MAV_RESULT_ACCEPTED if ok else self._refuse(why)

    def _run_command(self, msg, cmd: int, p, is_int: bool) -> int:
        p1, p2, p3, p4, (x, y, z) = p
        if cmd == m.MAV_CMD_COMPONENT_ARM_DISARM:
            force = _int(p2) == FORCE_MAGIC
            return self._request("arm" if _int(p1) == 1 else "disarm", force=force)
        if cmd == m.MAV_CMD_NAV_TAKEOFF:
            alt = None
            if z is not None and math.isfinite(z) and z != 0.0:
                relative = is_int and msg.frame in (m.MAV_FRAME_GLOBAL_RELATIVE_ALT, m.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT)
                # an altitude above the home's AMSL altitude is AMSL (PX4, MAVSDK); below it, relative (ArduPilot, MAVProxy)
                alt = z if relative or z < self.home.alt_m - 100.0 else z - self.home.alt_m
            if alt is not None and not 0.5 <= alt <= 500.0:
                return self._refuse(f"takeoff refused: altitude {alt:.1f} m above home outside [0.5, 500]")
            return self._request("takeoff", alt_m=alt)
        if cmd == m.MAV_CMD_NAV_LAND:
            return self._request("land")
        if cmd == m.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            return self._request("rtl")
        if cmd == m.MAV_CMD_NAV_LOITER_UNLIM:
            return self._request("hold")
        if cmd == m.MAV_CMD_DO_SET_HOME:
            return self._refuse("set home refused: home is the origin of the flight plane, fixed at start-up "
                                "(the scenario's [home])")
        if cmd == m.MAV_CMD_DO_FLIGHTTERMINATION:  # rotors off at once, wherever the vehicle is (PX4)
            if not (math.isfinite(p1) and p1 > 0.5):
                return m.MAV_RESULT_ACCEPTED
            self.ap._event(self.ap.t_us / 1e6, "flight termination: rotors off")
            return self._request("disarm", force=True)
        if cmd == m.MAV_CMD_DO_REPOSITION:
            return self._reposition(msg, p1, x, y, z, is_int)
        if cmd == m.MAV_CMD_DO_PAUSE_CONTINUE:     # PX4: pause holds, continue resumes the mission
            if _int(p1, -1) == 0:
                return self._request("hold")
            if _int(p1, -1) == 1:
                return self._request("mission_start")
            return self._refuse(f"pause/continue refused: param1 = {p1} (0 pause, 1 continue)")
        if cmd == m.MAV_CMD_DO_CHANGE_SPEED:
            if not math.isfinite(p2) or p2 == -2:
                return m.MAV_RESULT_ACCEPTED      # "no change"
            return self._request("change_speed", speed_mps=None if p2 == -1 else float(p2))
        if cmd == m.MAV_CMD_MISSION_START:
            return self._request("mission_start")
        if cmd == m.MAV_CMD_DO_SET_MISSION_CURRENT:
            ok, why = self.missions.set_current(_int(p1, -1))
            return m.MAV_RESULT_ACCEPTED if ok else self._refuse(why)
        if cmd == m.MAV_CMD_DO_SET_MODE:
            main, sub = _int(p2), _int(p3)
            # PX4 (main, sub) when a sub mode is given or the base mode carries the armed flag (MAVSDK
            # sends 1|128 when armed); otherwise an ArduCopter number (pymavlink and MAVProxy send 1)
            px4_style = sub != 0 or (_int(p1) & m.MAV_MODE_FLAG_SAFETY_ARMED)
            custom = M.px4(main, sub) if px4_style else main
            ok, why = self._set_mode(custom)
            return m.MAV_RESULT_ACCEPTED if ok else self._refuse(why)
        if cmd == m.MAV_CMD_REQUEST_MESSAGE:
            return self._request_message(_int(p1, -1), msg)
        if cmd == m.MAV_CMD_REQUEST_PROTOCOL_VERSION:
            return self._request_message(MAVLINK_MSG_ID_PROTOCOL_VERSION, msg)
        if cmd == m.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            self._after_ack.append(self._autopilot_version())
            return m.MAV_RESULT_ACCEPTED
        if cmd == m.MAV_CMD_SET_MESSAGE_INTERVAL:
            mid, us = _int(p1, -1), p2 if math.isfinite(p2) else 0.0
            if mid not in DEFAULT_INTERVALS:
                return self._refuse(f"message interval: message {mid} is not streamed")
            self.intervals[mid] = DEFAULT_INTERVALS[mid] if us == 0 else (0.0 if us < 0 else us / 1e6)
            self._next[mid] = 0.0        # the new rate from now, not after the old period
            return m.MAV_RESULT_ACCEPTED
        return m.MAV_RESULT_UNSUPPORTED

    def _reposition(self, msg, speed, x, y, z, is_int: bool) -> int:
        """DO_REPOSITION: fly to a global position projected onto the plane, then hold (PX4)."""
        lat, lon = (x * 1e-7, y * 1e-7) if is_int else (x, y)
        tx = tz = None
        if math.isfinite(lat) and math.isfinite(lon) and not (lat == 0.0 and lon == 0.0):
            px, cross, _ = self.home.to_plane(lat, lon, self.home.alt_m)
            tol = self.ap.store["NAV_XTRACK_TOL"]
            if abs(cross) > tol:
                return self._refuse(f"reposition refused: {abs(cross):.1f} m off the flight plane (tolerance {tol:g} m)")
            tx = px
        if z is not None and math.isfinite(z):
            relative = is_int and msg.frame in (m.MAV_FRAME_GLOBAL_RELATIVE_ALT, m.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT)
            tz = z if relative or z < self.home.alt_m - 100.0 else z - self.home.alt_m   # as for take-off
        sp = float(speed) if math.isfinite(speed) and speed > 0.0 else None
        return self._request("goto", x_m=tx, z_m=tz, speed_mps=sp)

    def _request_message(self, mid: int, msg) -> int:
        if mid == m.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            self._after_ack.append(self._autopilot_version())
        elif mid == MAVLINK_MSG_ID_PROTOCOL_VERSION:
            self._after_ack.append(MAVLink_protocol_version_message(200, 200, 200))
        elif mid == m.MAVLINK_MSG_ID_HOME_POSITION:
            self._after_ack.append(self.home_position())
        elif mid in DEFAULT_INTERVALS:
            out = self._telemetry_message(mid)
            if out is None:
                return m.MAV_RESULT_TEMPORARILY_REJECTED
            self._after_ack.append(out)
        else:
            return m.MAV_RESULT_UNSUPPORTED
        return m.MAV_RESULT_ACCEPTED

    def _autopilot_version(self):
        return m.MAVLink_autopilot_version_message(CAPABILITIES, 0x00010000, 0, 0, 0, bytes(8), bytes(8), bytes(8),
                                                   0, 0, 0, bytes(18))

    def _set_mode(self, custom_mode: int) -> tuple[bool, str]:
        want = M.requested_mode(custom_mode)
        if want is None:
            return False, f"mode change refused: custom mode {custom_mode} is not a mode of this vehicle"
        if want == M.MISSION:
            return self.ap.request("mission_start")
        if want == M.OFFBOARD:
            return self.ap.request("offboard", now_s=time.monotonic())
        action = {M.TAKEOFF: "takeoff", M.HOLD: "hold", M.RTL: "rtl", M.LAND: "land"}[want]
        return self.ap.request(action)

    # -- parameters -----------------------------------------------------------------------------
    def _send_param(self, idx: int, to=None) -> None:
        p = P.PARAMS[idx]
        self._send(m.MAVLink_param_value_message(p.name.encode(), float(self.ap.store[p.name]), _param_type(p),
                                                 len(P.PARAMS), idx), to)

    def _param_set(self, msg, addr) -> None:
        name = msg.param_id if isinstance(msg.param_id, str) else msg.param_id.decode(errors="replace")
        name = name.rstrip("\x00")
        if name not in P.BY_NAME:
            self.stats.params_refused += 1
            self.statustext(f"PARAM_SET refused: no parameter {name!r}", "warning")
            return
        idx = [p.name for p in P.PARAMS].index(name)
        if name in P.BOOT_ONLY:
            self.stats.params_refused += 1
            self.statustext(f"PARAM_SET refused: {name} is read at start-up only (give it with --param or in the scenario)",
                            "warning")
            self._send_param(idx)
            return
        if name == "CTL_TYPE" and self.ap.commander.armed:
            self.stats.params_refused += 1
            self.statustext("PARAM_SET refused: CTL_TYPE cannot change while armed", "warning")
            self._send_param(idx)
            return
        try:
            self.ap.store.set(name, msg.param_value)
            self.stats.params_set += 1
        except P.ParamError as e:
            self.stats.params_refused += 1
            self.statustext(f"PARAM_SET refused: {e}", "warning")
        self._send_param(idx)          # the value now in force, also after a refusal
