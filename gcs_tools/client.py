"""A small MAVLink ground-station client (pymavlink), the library under ``tandem arm``, ``param``...

Every call has a timeout and retries, and turns result codes into words.
"""
from __future__ import annotations

import math
import os
import time

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402
from pymavlink.dialects.v20 import common as m  # noqa: E402

RESULTS = {m.MAV_RESULT_ACCEPTED: "accepted", m.MAV_RESULT_TEMPORARILY_REJECTED: "temporarily rejected",
           m.MAV_RESULT_DENIED: "denied", m.MAV_RESULT_UNSUPPORTED: "unsupported", m.MAV_RESULT_FAILED: "failed",
           m.MAV_RESULT_IN_PROGRESS: "in progress", 6: "cancelled"}
# the vehicle's modes in PX4's custom-mode layout (main, sub)
MODES = {"TAKEOFF": (4, 2), "HOLD": (4, 3), "LOITER": (4, 3), "MISSION": (4, 4), "AUTO": (4, 4), "RTL": (4, 5),
         "LAND": (4, 6), "OFFBOARD": (6, 0), "POSCTL": (3, 0)}
MODE_NAMES = {(4, 1): "READY", (4, 2): "TAKEOFF", (4, 3): "HOLD", (4, 4): "MISSION", (4, 5): "RTL", (4, 6): "LAND",
              (6, 0): "OFFBOARD"}


class ClientError(RuntimeError):
    pass


def mode_name(custom_mode: int) -> str:
    return MODE_NAMES.get(((custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF), f"custom {custom_mode}")


def open_connection(connect: str, source_system: int = 255):
    try:
        return mavutil.mavlink_connection(connect, source_system=source_system, source_component=190, dialect="common")
    except Exception as e:  # pymavlink raises bare exceptions on bad connection strings
        raise ClientError(f"--connect {connect!r}: {e}") from None


def local_port(conn) -> int:
    """The UDP port a ``udpin:HOST:0`` connection was given."""
    return conn.port.getsockname()[1]


class Vehicle:
    def __init__(self, connect: str = "udpin:0.0.0.0:14550", timeout_s: float = 10.0, source_system: int = 255,
                 conn=None, alive=None):
        """``conn``: an open connection (from ``open_connection``) instead of ``connect``; ``alive()``:
        while waiting for the heartbeat, False gives up early (the vehicle's process ended)."""
        self.timeout_s = timeout_s
        self.conn = conn if conn is not None else open_connection(connect, source_system)
        hb = self._wait_heartbeat(timeout_s, alive)
        if hb is None:
            raise ClientError(f"no vehicle heartbeat on {connect} within {timeout_s:g} s")
        self.target_system, self.target_component = hb.get_srcSystem(), hb.get_srcComponent()
        self.texts: list[str] = []
        self._chunks: dict = {}

    def _wait_heartbeat(self, timeout_s: float, alive=None):
        end = time.monotonic() + timeout_s
        while time.monotonic() < end and (alive is None or alive()):
            msg = self.conn.recv_match(type="HEARTBEAT", blocking=True, timeout=0.5)
            if msg is not None and msg.type != m.MAV_TYPE_GCS and msg.autopilot != m.MAV_AUTOPILOT_INVALID:
                return msg
            self._heartbeat()
        return None

    def _heartbeat(self) -> None:
        self.conn.mav.heartbeat_send(m.MAV_TYPE_GCS, m.MAV_AUTOPILOT_INVALID, 0, 0, m.MAV_STATE_ACTIVE)

    def recv(self, types, timeout_s: float):
        """The next message of the given types, keeping any STATUSTEXT seen on the way."""
        end = time.monotonic() + timeout_s
        while True:
            left = end - time.monotonic()
            if left <= 0:
                return None
            msg = self.conn.recv_match(type=list(types) + ["STATUSTEXT"], blocking=True, timeout=min(left, 0.5))
            if msg is None:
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
    for _ in range(5):
        conn.mav.mission_request_list_send(v.target_system, v.target_component, mission_type)
        msg = v.recv(["MISSION_COUNT"], 1.0)
        if msg is not None and getattr(msg, "mission_type", 0) == mission_type:
            count = msg.count
            break
    if count is None:
        raise ClientError("download: no MISSION_COUNT")
    items = []
    end = time.monotonic() + timeout_s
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
