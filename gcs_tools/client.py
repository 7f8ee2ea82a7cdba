"""A small MAVLink ground-station client (pymavlink), the library under ``tandem arm``, ``param``...

Every call has a timeout and retries, and turns result codes into words.

Ground-station heartbeats: a vehicle that has heard a ground station's ``HEARTBEAT``
(``MAV_TYPE_GCS``) and then hears none for ``COM_GCS_TO`` takes it for lost (``COM_GCSL_ACT``).
A one-shot command (``tandem arm``, ``start``, ``param set``, ``mission upload`` ...) is not a
ground station that stays: it sends no GCS heartbeat, so its exit is no ground-station loss. To be
heard over a ``udpout:`` connection before the vehicle's first heartbeat it sends ``PING``
instead, which the vehicle does not count (and again every 3 s while it listens: the vehicle streams
only to senders heard in the last 10 s). ``Vehicle(..., gcs_heartbeat=True)`` (``tandem watch``)
is a ground station for as long as it runs: it sends a GCS heartbeat once a second, and the
vehicle's ground-station failsafe applies when it stops.

Which vehicle: the first autopilot heartbeat names it (system id, address), unless ``sysid`` asks
for one; when two vehicles answer on the same connection and no ``sysid`` was given, the client
refuses to guess (``ClientError`` naming both).

Signing: ``signing_key`` (``--signing-key FILE``) signs everything sent and takes only what is
signed with that key (pymavlink's MAVLink 2 signing); the vehicle must have the same key.

Parameter names are upper-cased (as MAVProxy does): ``param get mav_sys_id`` asks for
``MAV_SYS_ID``. Mode names are ``tandem_common.modes.Mode``'s, the vehicle's own vocabulary.
"""
from __future__ import annotations

import math
import os
import time

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402
from pymavlink.dialects.v20 import common as m  # noqa: E402

from tandem_common import modes as M  # noqa: E402

RESULTS = {m.MAV_RESULT_ACCEPTED: "accepted", m.MAV_RESULT_TEMPORARILY_REJECTED: "temporarily rejected",
           m.MAV_RESULT_DENIED: "denied", m.MAV_RESULT_UNSUPPORTED: "unsupported", m.MAV_RESULT_FAILED: "failed",
           m.MAV_RESULT_IN_PROGRESS: "in progress", 6: "cancelled"}


def _main_sub(custom_mode: int) -> tuple[int, int]:
    return (custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF


# the modes a ground station can ask for (``tandem mode NAME``, aliases included), in PX4's
# custom-mode layout (main, sub), from the vehicle's own vocabulary
MODES = {name: _main_sub(M.REPORTED[mode]) for name, mode in M.NAMES.items()}
# what the vehicle reports: PX4 (main, sub) -> Mode; AUTO.READY is STANDBY when disarmed and LANDED
# when armed on the ground; a built-in REFERENCE has its own (AUTO, external sub-mode 11)
MODE_NAMES = {_main_sub(M.REPORTED[mode]): mode
              for mode in (M.TAKEOFF, M.HOLD, M.REFERENCE, M.MISSION, M.RTL, M.LAND, M.OFFBOARD)}


class ClientError(RuntimeError):
    pass


def mode_name(custom_mode: int, armed: bool | None = None) -> str:
    """The ``Mode`` name of a HEARTBEAT's ``custom_mode`` (``armed``: its base_mode's armed flag,
    which tells STANDBY, disarmed on the ground, from LANDED, armed on the ground)."""
    if custom_mode == M.REPORTED[M.STANDBY]:
        return str(M.LANDED if armed else M.STANDBY)
    mode = MODE_NAMES.get(_main_sub(custom_mode))
    return str(mode) if mode is not None else f"custom {custom_mode}"


def load_signing_key(path: str | None) -> bytes | None:
    """The key of ``--signing-key FILE`` (None for none); ClientError naming the file."""
    if not path:
        return None
    from tandem_common.signing import SigningKeyError, load_key
    try:
        return load_key(path)
    except SigningKeyError as e:
        raise ClientError(f"--signing-key: {e}") from None


def open_connection(connect: str, source_system: int = 255, signing_key: bytes | None = None):
    """A pymavlink connection; with ``signing_key`` every message it sends is signed and only
    messages signed with that key are taken (pymavlink's MAVLink 2 signing)."""
    try:
        conn = mavutil.mavlink_connection(connect, source_system=source_system, source_component=190, dialect="common")
    except Exception as e:  # pymavlink raises bare exceptions on bad connection strings
        raise ClientError(f"--connect {connect!r}: {e}") from None
    if signing_key is not None:
        conn.setup_signing(signing_key, sign_outgoing=True)
    return conn


def local_port(conn) -> int:
    """The UDP port a ``udpin:HOST:0`` connection was given."""
    return conn.port.getsockname()[1]


class Vehicle:
    def __init__(self, connect: str = "udpin:0.0.0.0:14550", timeout_s: float = 10.0, source_system: int = 255,
                 conn=None, alive=None, sysid: int | None = None, gcs_heartbeat: bool = False,
                 others_s: float = 0.0, signing_key: bytes | None = None):
        """``conn``: an open connection (from ``open_connection``) instead of ``connect``; ``alive()``:
        while waiting for the heartbeat, False gives up early (the vehicle's process ended).
        ``sysid``: talk to this system id only. ``gcs_heartbeat``: be a ground station (see the
        module's docstring). ``others_s``: after the first vehicle heartbeat, listen this long
        for a second vehicle on the same connection (an error without ``sysid``)."""
        self.timeout_s = timeout_s
        self.gcs_heartbeat = gcs_heartbeat
        self._last_hb_s = 0.0
        self._last_ping_s = 0.0
        self.conn = conn if conn is not None else open_connection(connect, source_system, signing_key)
        hb = self._wait_heartbeat(timeout_s, alive, sysid)
        if hb is None:
            sig = self.conn.mav.signing
            hint = ""
            if sig.secret_key is not None and sig.reject_count + sig.badsig_count:
                hint = (f" ({sig.reject_count + sig.badsig_count} messages not signed with this key were dropped: "
                        "does the vehicle have the key?)")
            self.conn.close()
            raise ClientError(f"no vehicle heartbeat on {connect}"
                              + (f" from system id {sysid}" if sysid is not None else "") + f" within {timeout_s:g} s"
                              + hint)
        self.target_system, self.target_component = hb.get_srcSystem(), hb.get_srcComponent()
        self.address = self._source_address()
        self.texts: list[str] = []
        self._chunks: dict = {}
        if sysid is None and others_s > 0:
            other = self._other_vehicle(others_s)
            if other is not None:
                self.conn.close()
                raise ClientError(f"two vehicles answer on {connect}: system id {self.target_system} "
                                  f"({self.address}) and system id {other[0]} ({other[1]}); "
                                  f"say which with --sysid {self.target_system} or --sysid {other[0]}")

    def describe(self) -> str:
        return f"system id {self.target_system} at {self.address}"

    def _source_address(self) -> str:
        """Where the last message came from (pymavlink's UDP server keeps its senders' addresses)."""
        alive = getattr(self.conn, "clients_last_alive", None)
        addr = max(alive, key=alive.get) if getattr(self.conn, "udp_server", False) and alive else \
            getattr(self.conn, "destination_addr", None)
        if isinstance(addr, tuple) and len(addr) == 2:
            return f"{addr[0]}:{addr[1]}"
        return str(getattr(self.conn, "address", "?"))

    @staticmethod
    def _is_vehicle(msg) -> bool:
        return msg.type != m.MAV_TYPE_GCS and msg.autopilot != m.MAV_AUTOPILOT_INVALID

    def _wait_heartbeat(self, timeout_s: float, alive=None, sysid: int | None = None):
        end = time.monotonic() + timeout_s
        while time.monotonic() < end and (alive is None or alive()):
            msg = self.conn.recv_match(type="HEARTBEAT", blocking=True, timeout=0.5)
            if msg is not None and self._is_vehicle(msg) and (sysid is None or msg.get_srcSystem() == sysid):
                return msg
            self._announce()
        return None

    def _other_vehicle(self, listen_s: float):
        """(system id, address) of a second vehicle heard within ``listen_s`` (any message from
        another system's autopilot component: telemetry comes several times a second), or None."""
        end = time.monotonic() + listen_s
        while time.monotonic() < end:
            msg = self.conn.recv_match(blocking=True, timeout=max(0.01, end - time.monotonic()))
            if msg is None or msg.get_type() == "BAD_DATA" or msg.get_srcSystem() == self.target_system:
                continue
            if msg.get_type() == "HEARTBEAT" and not self._is_vehicle(msg):
                continue
            if msg.get_srcComponent() == self.target_component:     # another vehicle's autopilot
                return msg.get_srcSystem(), self._source_address()
        return None

    def _announce(self) -> None:
        """Be heard (a ``udpout:`` connection): a GCS heartbeat if this is a ground station, else PING."""
        if self.gcs_heartbeat:
            self._heartbeat()
        else:
            self.conn.mav.ping_send(int(time.time() * 1e6), 0, 0, 0)

    def _heartbeat(self) -> None:
        self._last_hb_s = time.monotonic()
        self.conn.mav.heartbeat_send(m.MAV_TYPE_GCS, m.MAV_AUTOPILOT_INVALID, 0, 0, m.MAV_STATE_ACTIVE)

    def keep_alive(self) -> None:
        """A ground station's heartbeat, once a second; otherwise a PING every 3 s, so that the
        vehicle, which streams only to senders heard in the last 10 s, keeps streaming to it."""
        now = time.monotonic()
        if self.gcs_heartbeat:
            if now - self._last_hb_s >= 1.0:
                self._heartbeat()
        elif now - self._last_ping_s >= 3.0:
            self._last_ping_s = now
            self.conn.mav.ping_send(int(time.time() * 1e6), 0, 0, 0)

    def recv(self, types, timeout_s: float):
        """The next message of the given types, keeping any STATUSTEXT seen on the way."""
        end = time.monotonic() + timeout_s
        while True:
            left = end - time.monotonic()
            if left <= 0:
                return None
            msg = self.conn.recv_match(type=list(types) + ["STATUSTEXT"], blocking=True, timeout=min(left, 0.5))
            self.keep_alive()
            if msg is None:
                continue
            if msg.get_srcSystem() != self.target_system:
                continue
            if msg.get_type() == "STATUSTEXT" and "STATUSTEXT" not in types:
                self._text(msg)
                continue
            return msg

    def _text(self, msg) -> None:
        """Keep a STATUSTEXT, joining MAVLink 2 chunks (same id) into one text."""
        tid = getattr(msg, "id", 0)
        if tid and self._chunks.get("id") == tid and self.texts:
            self.texts[-1] += msg.text
        else:
            self.texts.append(msg.text)
        self._chunks["id"] = tid

    def command(self, command: int, *params: float, retries: int = 3, ack_timeout_s: float = 1.0) -> tuple[int, str]:
        """COMMAND_LONG with retransmissions (confirmation counts up); (result, in words)."""
        p = list(params) + [0.0] * (7 - len(params))
        for confirmation in range(retries + 1):
            self.conn.mav.command_long_send(self.target_system, self.target_component, command, confirmation, *p)
            end = time.monotonic() + ack_timeout_s
            while time.monotonic() < end:
                ack = self.recv(["COMMAND_ACK"], end - time.monotonic())
                if ack is not None and ack.command == command:
                    why = f": {self.texts[-1]}" if ack.result != m.MAV_RESULT_ACCEPTED and self.texts else ""
                    return ack.result, RESULTS.get(ack.result, f"result {ack.result}") + why
        raise ClientError(f"command {command}: no COMMAND_ACK after {retries + 1} tries")

    def arm(self, force: bool = False):
        return self.command(m.MAV_CMD_COMPONENT_ARM_DISARM, 1, 21196 if force else 0)

    def disarm(self, force: bool = False):
        return self.command(m.MAV_CMD_COMPONENT_ARM_DISARM, 0, 21196 if force else 0)

    def takeoff(self, alt_m: float):
        return self.command(m.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, alt_m)

    def land(self):
        return self.command(m.MAV_CMD_NAV_LAND)

    def rtl(self):
        return self.command(m.MAV_CMD_NAV_RETURN_TO_LAUNCH)

    def start(self):
        return self.command(m.MAV_CMD_MISSION_START)

    def set_mode(self, name: str):
        key = name.upper()
        if key not in MODES:
            raise ClientError(f"mode {name!r}: unknown (known: {', '.join(MODES)})")
        main, sub = MODES[key]
        return self.command(m.MAV_CMD_DO_SET_MODE, m.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, main, sub)

    def set_interval(self, message_id: int, rate_hz: float):
        """MAV_CMD_SET_MESSAGE_INTERVAL (rate 0: the default, below 0: off)."""
        us = 0.0 if rate_hz == 0 else (-1.0 if rate_hz < 0 else 1e6 / rate_hz)
        return self.command(m.MAV_CMD_SET_MESSAGE_INTERVAL, message_id, us)

    # -- parameters ---------------------------------------------------------------------------
    def param_list(self, timeout_s: float = 10.0) -> dict[str, float]:
        got: dict[int, tuple[str, float]] = {}
        count = None
        for _ in range(3):
            self.conn.mav.param_request_list_send(self.target_system, self.target_component)
            end = time.monotonic() + timeout_s
            while time.monotonic() < end and (count is None or len(got) < count):
                msg = self.recv(["PARAM_VALUE"], min(1.0, end - time.monotonic()))
                if msg is None:
                    break
                count = msg.param_count
                got[msg.param_index] = (msg.param_id, msg.param_value)
            if count is not None and len(got) >= count:
                break
            for idx in range(count or 0):          # fetch what was lost, one by one
                if idx not in got:
                    self.conn.mav.param_request_read_send(self.target_system, self.target_component, b"", idx)
        if count is None or len(got) < count:
            raise ClientError(f"parameter list incomplete: {len(got)} of {count}")
        return {name: value for name, value in got.values()}

    def param_get(self, name: str, timeout_s: float = 3.0) -> float:
        name = name.upper()
        for _ in range(3):
            self.conn.mav.param_request_read_send(self.target_system, self.target_component, name.encode(), -1)
            end = time.monotonic() + timeout_s / 3
            while time.monotonic() < end:
                msg = self.recv(["PARAM_VALUE"], end - time.monotonic())
                if msg is not None and msg.param_id == name:
                    return msg.param_value
        raise ClientError(f"parameter {name}: no answer" + (f" ({self.texts[-1]})" if self.texts else ""))

    def param_set(self, name: str, value: float, timeout_s: float = 3.0) -> tuple[bool, float, str]:
        """(accepted, value now in force, why not)."""
        name = name.upper()
        for _ in range(3):
            n_texts = len(self.texts)
            self.conn.mav.param_set_send(self.target_system, self.target_component, name.encode(), float(value),
                                         m.MAV_PARAM_TYPE_REAL32)
            end = time.monotonic() + timeout_s / 3
            while time.monotonic() < end:
                msg = self.recv(["PARAM_VALUE"], end - time.monotonic())
                if msg is not None and msg.param_id == name:
                    ok = math.isclose(msg.param_value, float(value), rel_tol=1e-6, abs_tol=1e-9)
                    return ok, msg.param_value, ("" if ok else (self.texts[-1] if len(self.texts) > n_texts else "refused"))
        raise ClientError(f"parameter {name}: no PARAM_VALUE after PARAM_SET")

    def close(self) -> None:
        self.conn.close()


MISSION_RESULTS = {0: "accepted", 1: "error", 2: "unsupported frame", 3: "unsupported command", 4: "no space",
                   5: "invalid", 6: "invalid param1", 7: "invalid param2", 8: "invalid param3", 9: "invalid param4",
                   10: "invalid param5/x", 11: "invalid param6/y", 12: "invalid param7/z", 13: "invalid sequence",
                   14: "denied", 15: "operation cancelled"}


def _mission_scale(frame: int) -> float:
    return 1.0 if frame == 2 else 1e7       # MAV_FRAME_MISSION carries x, y as they are


def _mission_int(v: float, scale: float) -> int:
    """x or y for MISSION_ITEM_INT: NaN (PX4's "here") cannot be an integer; 0/0 means the same."""
    return int(round(v * scale)) if math.isfinite(v) else 0


def mission_upload(v: Vehicle, items, mission_type: int = 0, timeout_s: float = 30.0) -> tuple[int, str]:
    """The ground station's side of an upload: answer the vehicle's requests until its ACK."""
    conn = v.conn
    n_texts = len(v.texts)
    conn.mav.mission_count_send(v.target_system, v.target_component, len(items), mission_type)
    end = time.monotonic() + timeout_s
    last_heard = time.monotonic()
    last_sent = None                 # the last item sent: sent again when the final ACK seems lost
    while time.monotonic() < end:
        msg = v.recv(["MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK"], 0.2)
        if msg is None:
            if time.monotonic() - last_heard > 0.5:
                if last_sent is not None and last_sent[0] == len(items) - 1:
                    conn.mav.send(last_sent[1])      # the vehicle answers the last item with its ACK again
                else:                                # the count may have been lost: send it again
                    conn.mav.mission_count_send(v.target_system, v.target_component, len(items), mission_type)
                last_heard = time.monotonic()
            continue
        last_heard = time.monotonic()
        if getattr(msg, "mission_type", 0) != mission_type:
            continue
        if msg.get_type() == "MISSION_ACK":
            why = f": {v.texts[-1]}" if msg.type and len(v.texts) > n_texts else ""
            return msg.type, MISSION_RESULTS.get(msg.type, f"result {msg.type}") + why
        if not 0 <= msg.seq < len(items):
            continue
        it = items[msg.seq]
        if msg.get_type() == "MISSION_REQUEST_INT":
            s = _mission_scale(it.frame)
            out = m.MAVLink_mission_item_int_message(v.target_system, v.target_component, msg.seq, it.frame,
                                                     it.command, 1 if msg.seq == 0 else 0, it.autocontinue,
                                                     *it.params, _mission_int(it.x, s), _mission_int(it.y, s), it.z,
                                                     mission_type)
        else:
            out = m.MAVLink_mission_item_message(v.target_system, v.target_component, msg.seq, it.frame, it.command,
                                                 1 if msg.seq == 0 else 0, it.autocontinue, *it.params, it.x, it.y,
                                                 it.z, mission_type)
        conn.mav.send(out)
        last_sent = (msg.seq, out)
    raise ClientError(f"upload of {len(items)} items: no MISSION_ACK within {timeout_s:g} s")


def mission_download(v: Vehicle, mission_type: int = 0, timeout_s: float = 30.0) -> list:
    from .missionfile import Item
    conn = v.conn
    count = None
    end = time.monotonic() + timeout_s        # the whole download, the count included
    while count is None and time.monotonic() < end:   # asked again each second (a lossy link loses either way)
        conn.mav.mission_request_list_send(v.target_system, v.target_component, mission_type)
        msg = v.recv(["MISSION_COUNT"], 1.0)
        if msg is not None and getattr(msg, "mission_type", 0) == mission_type:
            count = msg.count
    if count is None:
        raise ClientError(f"download: no MISSION_COUNT within {timeout_s:g} s")
    items = []
    while len(items) < count:
        if time.monotonic() > end:
            raise ClientError(f"download: {len(items)} of {count} items within {timeout_s:g} s")
        conn.mav.mission_request_int_send(v.target_system, v.target_component, len(items), mission_type)
        msg = v.recv(["MISSION_ITEM_INT"], 0.3)
        if msg is None or msg.seq != len(items) or getattr(msg, "mission_type", 0) != mission_type:
            continue
        s = _mission_scale(msg.frame)
        items.append(Item(msg.frame, msg.command, (msg.param1, msg.param2, msg.param3, msg.param4),
                          msg.x / s, msg.y / s, msg.z, msg.autocontinue, msg.current))
    conn.mav.mission_ack_send(v.target_system, v.target_component, 0, mission_type)
    return items


def mission_clear(v: Vehicle, mission_type: int = 0, timeout_s: float = 3.0) -> tuple[int, str]:
    for _ in range(3):
        v.conn.mav.mission_clear_all_send(v.target_system, v.target_component, mission_type)
        msg = v.recv(["MISSION_ACK"], timeout_s / 3)
        if msg is not None:
            return msg.type, MISSION_RESULTS.get(msg.type, f"result {msg.type}")
    raise ClientError("clear: no MISSION_ACK")
