"""The ground-station link: MAVLink 2 over UDP towards QGroundControl, MAVProxy, MAVSDK, scripts.

It sends to a default address (``127.0.0.1:14550``) and to whoever talked to it lately. Rates are in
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

The controller's estimates go out as ``NAMED_VALUE_FLOAT`` (251) at 1 Hz: one message id, one
message per value, all of them each period (``telemetry.py`` names them); its interval, as any
streamed message's, is set per peer.

Who may command the vehicle (docs/security.md): the socket binds 127.0.0.1 unless opened up. With
a signing key (``--signing-key``, or ``SETUP_SIGNING`` unsigned while there is none) what goes out
is signed, and every unsigned message that changes anything (``changes_something``) is refused;
frames with a wrong signature or an old timestamp are dropped unanswered (``Verifier``, in
``tandem_common/signing.py``); without a key, signed frames are dropped. ``MAV_GCS_ENFORCE``
refuses changes from every system id but ``MAV_GCS_SYSID``, whose heartbeats alone feed the
ground-station-loss timer. Message intervals are each peer's own; refusals go to their sender,
within its rate.

A link no input can starve: ``poll`` spends at most ``LINK_SHARE`` of the wall time (and
``POLL_BUDGET_S``, ``POLL_MESSAGES``, ``POLL_PER_SENDER`` a poll); past it datagrams wait in the
socket's queue or are dropped, and counted. Transfers (a mission upload or download: a round trip
per item) are served as their messages come: the message a transfer awaits (``awaiting``) is let
past its sender's share of a poll and never drained, a poll that finds the socket empty waits up
to ``LINGER_S`` for it, and during a conversation (``in_conversation``: a datagram handled in the
last ``CONVERSATION_S``) the autopilot also polls while it waits for the simulator's next frame
(``wants_reading``; ``link/hil.py``). The share is charged for reading and handling datagrams and
for those waits, not for the read that finds the socket empty. The peer table (streamed to) is
bounded and expires, the command-resend cache is bounded.
"""
from __future__ import annotations

import math
import os
import platform
import socket
import struct
import sys
import time
from collections import OrderedDict
from dataclasses import dataclass, field

from tandem_common.signing import Verifier, is_signed, now_timestamp

from .. import messages as C
from . import commands as CMD
from . import telemetry as T
from .mav import (MAVLINK_MSG_ID_AVAILABLE_MODES, MAVLINK_MSG_ID_PROTOCOL_VERSION, MAVLink_protocol_version_message,
                  decode_frames, mavlink, new_parser, pack)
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

# The link's budget: what one poll may spend, so that the control tick never waits on the link
# (a flood is read and dropped, counted, past it; the kernel drops what is not read).
LINK_SHARE = 0.15              # CPU seconds a wall second, at most, for the link's incoming work
LINK_BURST_S = 0.02            # and at most this much at once (a 100-item upload fits; a poll still takes at most POLL_BUDGET_S)
POLL_BUDGET_S = 0.001          # handling time (CPU) per poll; polls come every tick or 5 ms, and as datagrams come in a conversation
POLL_MIN_S = 0.00005           # a poll starts with at least this much of the share left (else it reads nothing, no system call)
CONVERSATION_S = 0.05          # a datagram handled this recently: a conversation (an upload, a download) is going on
LINGER_S = 0.0003              # a poll that finds the socket empty waits this long for a transfer's next message (awaited)
POLL_MESSAGES = 32             # messages handled per poll
POLL_PER_SENDER = 8            # of which from one address (a flooding sender cannot take the others' share)
DRAIN_DATAGRAMS = 512          # datagrams read and dropped per poll past the budget
DRAIN_S = 0.0005               # and the CPU time that may take
PEERS_MAX = 16                 # ground stations streamed to (the --gcs target and live senders)
PEER_EXPIRY_S = 10.0           # a sender silent this long is no longer streamed to
CACHE_MAX = 64                 # command results kept for resends (oldest dropped first)
CACHE_S = 5.0                  # and for how long
TEXT_RATE = 5.0                # refusal STATUSTEXTs a second to one sender (and to all unlisted senders together)
TEXT_BURST = 20.0
# Linux machines whose socket options have the kernel's generic numbers (asm-generic/socket.h) and
# a 64-bit time_t: there an option Python does not name may be set by its number. Elsewhere (alpha,
# mips, parisc, sparc number them their own way; 32-bit machines pack a shorter timespec) an unnamed
# option is left off: the link then works without it.
GENERIC_SOCKOPT_MACHINES = ("x86_64", "amd64", "aarch64", "arm64", "riscv64", "ppc64le", "s390x")


def _linux_sockopt(name: str, generic: int) -> int | None:
    """Socket option ``name``: Python's number, else the generic one on GENERIC_SOCKOPT_MACHINES."""
    if not sys.platform.startswith("linux"):
        return None
    if hasattr(socket, name):
        return getattr(socket, name)
    return generic if platform.machine().lower() in GENERIC_SOCKOPT_MACHINES and struct.calcsize("P") == 8 else None


# the count of datagrams the kernel's queue dropped comes with each datagram
SO_RXQ_OVFL = _linux_sockopt("SO_RXQ_OVFL", 40)
# and its arrival time (CLOCK_REALTIME, ns): a transfer's awaited message is one that came after it was asked for
SO_TIMESTAMPNS = _linux_sockopt("SO_TIMESTAMPNS", 35)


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
    # the link's budget (a datagram or message not read, so that the control tick never waits)
    dropped_datagrams: int = 0    # read and dropped past a poll's budget (time, messages, per sender)
    dropped_messages: int = 0     # messages past the per-datagram limit, not decoded
    kernel_dropped: int = 0       # datagrams the socket's queue had no room for (SO_RXQ_OVFL)
    # who may command the vehicle
    bad_signatures: int = 0       # signed frames whose signature is wrong (dropped, not answered)
    replays: int = 0              # signed frames not newer than their stream's last, or a stale new stream
    signed_without_key: int = 0   # signed frames while the vehicle has no key: cannot be checked, dropped
    unsigned_refused: int = 0     # unsigned messages refused while signing is on
    sysid_refused: int = 0        # refused: not from MAV_GCS_SYSID while MAV_GCS_ENFORCE is 1
    peers_refused: int = 0        # senders not taken into the peer table (full): answered, no telemetry
    peers_expired: int = 0
    texts_suppressed: int = 0     # refusal STATUSTEXTs over a sender's rate

    def as_dict(self) -> dict:
        return dict(self.__dict__)

    def refused(self) -> int:
        return self.bad_signatures + self.replays + self.signed_without_key + self.unsigned_refused + self.sysid_refused

    def dropped(self) -> int:
        return self.dropped_datagrams + self.dropped_messages + self.kernel_dropped


@dataclass
class _Cached:
    key: tuple
    result: int
    confirmation: int
    wall_s: float


@dataclass
class Peer:
    """A ground station the vehicle streams to: the --gcs target (permanent) or a sender heard in
    the last PEER_EXPIRY_S. Message intervals are its own (SET_MESSAGE_INTERVAL changes the
    sender's), and so is its allowance of refusal STATUSTEXTs."""
    addr: tuple
    heard_s: float
    permanent: bool = False
    intervals: dict = field(default_factory=lambda: dict(DEFAULT_INTERVALS))
    next: dict = field(default_factory=dict)
    tokens: float = TEXT_BURST
    tokens_s: float = 0.0


# messages that change nothing (reads): answered unsigned while signing is on when MAV_SIGN_READS is 1
READ_MESSAGES = frozenset(("HEARTBEAT", "PING", "PARAM_REQUEST_LIST", "PARAM_REQUEST_READ", "MISSION_REQUEST_LIST",
                           "MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK", "FILE_TRANSFER_PROTOCOL"))
READ_COMMANDS = frozenset((m.MAV_CMD_REQUEST_MESSAGE, m.MAV_CMD_REQUEST_PROTOCOL_VERSION,
                           m.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES))


def changes_something(msg) -> bool:
    """True for a message that changes the vehicle or its link: every command but the three
    requests for a message, modes, parameters, missions, fence, rally, offboard setpoints,
    SETUP_SIGNING, and anything not known to be a read."""
    t = msg.get_type()
    if t in ("COMMAND_LONG", "COMMAND_INT"):
        return msg.command not in READ_COMMANDS
    return t not in READ_MESSAGES


class GcsLink:
    def __init__(self, vehicle, home, system_id: int = 1, bind: tuple[str, int] = ("127.0.0.1", 0),
                 target: tuple[str, int] | None = ("127.0.0.1", 14550), signing_key: bytes | None = None):
        self.vehicle = vehicle          # a core.VehicleHandle
        self.home = home
        self.sysid = system_id
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setblocking(False)
        self.sock.bind(bind)
        self.address = self.sock.getsockname()
        self._anc_size = 0              # not Linux: no count of the kernel's drops
        if SO_RXQ_OVFL is not None:
            try:
                self.sock.setsockopt(socket.SOL_SOCKET, SO_RXQ_OVFL, 1)
                self._anc_size = socket.CMSG_SPACE(4)
            except OSError:
                pass
        self._stamped = False           # arrival times: without them no message is let past its sender's share
        if SO_TIMESTAMPNS is not None:
            try:
                self.sock.setsockopt(socket.SOL_SOCKET, SO_TIMESTAMPNS, 1)
                self._anc_size += socket.CMSG_SPACE(16)
                self._stamped = True
            except OSError:
                pass
        self._tokens_s, self._tokens_t = LINK_BURST_S, time.perf_counter()
        self.target = target
        self.peers: dict[tuple, Peer] = {}
        if target:
            self.peers[target] = Peer(target, 0.0, permanent=True)
        self.mav = new_parser(system_id, m.MAV_COMP_ID_AUTOPILOT1)      # packs (and signs) what goes out
        self.rx = new_parser(system_id, m.MAV_COMP_ID_AUTOPILOT1)       # decodes; signatures: self.verifier
        self.verifier: Verifier | None = None
        self.stats = GcsStats()
        self.last_rx_s = -1e9          # wall time (perf_counter) of the last datagram from a ground station
        self._cache: OrderedDict[tuple, _Cached] = OrderedDict()
        self._events: list = []        # events of ticks, to go out as STATUSTEXT (and MISSION_ITEM_REACHED)
        self._text_id = 0
        self._after_ack: list = []
        self._sender: tuple | None = None   # the address of the message being handled (refusals go there only)
        self._awaited: tuple | None = None  # a transfer's next message: (address, perf_counter until which a poll
        #                                     waits for it, time_ns when it was asked for)
        self._others_text = Peer(("", 0), 0.0)   # the text allowance of senders not in the peer table
        self.missions = MissionProto(self, vehicle)
        self.params = ParamProto(self, vehicle)
        self.last_gcs_heartbeat_s: float | None = None
        self.gcs_lost = False
        self.setpoint_wall_s = -1e9    # when the last offboard setpoint came (monotonic)
        self._boot = time.monotonic()
        self._mode_sent = None         # the mode the last CURRENT_MODE said (one more at each change)
        self._controlling_sent = True  # whether the vehicle was controlling at the last status sent
        if signing_key is not None:
            self.set_key(signing_key)

    @property
    def intervals(self) -> dict:
        """The message intervals of the --gcs target (the default stream)."""
        p = self.peers.get(self.target) if self.target else None
        return p.intervals if p is not None else dict(DEFAULT_INTERVALS)

    @property
    def signing(self) -> bool:
        return self.verifier is not None

    def set_key(self, key: bytes | None, initial_timestamp: int = 0) -> None:
        """Sign what goes out and check what comes in with ``key`` (None: signing off)."""
        s = self.mav.signing
        if key is None:
            self.verifier = None
            s.secret_key, s.sign_outgoing, s.timestamp = None, False, 0
            return
        self.verifier = Verifier(key)
        self.verifier.timestamp = max(self.verifier.timestamp, initial_timestamp)
        s.secret_key, s.sign_outgoing, s.link_id = bytes(key), True, 0
        s.timestamp = max(now_timestamp(), initial_timestamp)

    def fileno(self) -> int:
        return self.sock.fileno()

    def close(self) -> None:
        self.sock.close()

    # -- sending --------------------------------------------------------------------------------
    def _pack(self, msg) -> bytes:
        if self.verifier is not None:      # signing timestamps follow the wall clock (the spec's rule)
            self.mav.signing.timestamp = max(self.mav.signing.timestamp, now_timestamp())
        return pack(self.mav, msg)

    def _send(self, msg, to: tuple | None = None) -> None:
        """To ``to``, or to every peer streamed to."""
        self._sendto(self._pack(msg), [to] if to else list(self.peers))

    def _sendto(self, data: bytes, addrs) -> None:
        for addr in addrs:
            try:
                self.sock.sendto(data, addr)
            except OSError:
                pass

    def _text_allowed(self, addr, now: float) -> bool:
        """A refusal STATUSTEXT to ``addr`` within its rate (TEXT_RATE a second, TEXT_BURST at once)."""
        p = self.peers.get(addr, self._others_text)
        p.tokens = min(TEXT_BURST, p.tokens + (now - p.tokens_s) * TEXT_RATE)
        p.tokens_s = now
        if p.tokens < 1.0:
            self.stats.texts_suppressed += 1
            return False
        p.tokens -= 1.0
        return True

    def statustext(self, text: str, severity: str = "info", to: tuple | None = None) -> None:
        """One STATUSTEXT, or MAVLink 2 chunks (same ``id``, ``chunk_seq`` 0, 1, ...) past 50 characters.
        A warning or error said while a message is handled (a refusal's reason) goes to its sender
        only, within the sender's rate; the rest to every peer."""
        refusal = severity in ("warning", "error")
        if to is None and self._sender is not None and refusal:
            to = self._sender
        if to is not None and refusal and not self._text_allowed(to, time.monotonic()):
            return
        data = text.encode(errors="replace")
        if len(data) <= 50:
            self._send(m.MAVLink_statustext_message(_SEVERITY[severity], data, 0, 0), to)
            return
        self._text_id = self._text_id % 65535 + 1
        for seq, i in enumerate(range(0, len(data), 50)):
            self._send(m.MAVLink_statustext_message(_SEVERITY[severity], data[i:i + 50], self._text_id, seq), to)
        if len(data) % 50 == 0:       # a chunk shorter than 50 ends the text
            self._send(m.MAVLink_statustext_message(_SEVERITY[severity], b"", self._text_id, seq + 1), to)

    def post(self, events) -> None:
        """A tick's events: sent at the next service call."""
        self._events.extend(events)

    def _telemetry(self, mid: int, st) -> list:
        """What ``mid`` has to say now (several ``NAMED_VALUE_FLOAT`` s a period, one of the rest)."""
        msgs = T.messages(mid, st, self.home)
        if mid == m.MAVLINK_MSG_ID_SYS_STATUS and msgs:
            # the link's own counts: dropped past its budget (errors_comm), refused for who sent
            # it (errors_count1: bad signatures, replays, unsigned, another system id)
            msgs[0].errors_comm = min(self.stats.dropped(), 65535)
            msgs[0].errors_count1 = min(self.stats.refused(), 65535)
        return msgs

    def service(self, now_s: float | None = None) -> None:
        """Answer what came in, send what is due: call often (every tick, and while waiting)."""
        now = time.monotonic() if now_s is None else now_s
        self.poll()
        self._expire(now)
        st = self.vehicle.status
        if st.mode != self._mode_sent:
            self._mode_sent = st.mode
            self._send(T.current_mode(st.mode))
        if st.controlling != self._controlling_sent:    # it stopped (or resumed) controlling: the
            self._controlling_sent = st.controlling     # HEARTBEAT state and SYS_STATUS say so now
            for peer in self.peers.values():
                for mid in (m.MAVLINK_MSG_ID_HEARTBEAT, m.MAVLINK_MSG_ID_SYS_STATUS):
                    if peer.intervals.get(mid, 0.0) > 0.0:
                        peer.next[mid] = now
        due: dict[int, list] = {}
        for peer in self.peers.values():
            for mid, period in peer.intervals.items():
                if period > 0.0 and now >= peer.next.get(mid, 0.0):
                    peer.next[mid] = now + period
                    due.setdefault(mid, []).append(peer.addr)
        for mid, addrs in due.items():
            for msg in self._telemetry(mid, st):
                self._sendto(self._pack(msg), addrs)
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

    def _expire(self, now: float) -> None:
        """Senders silent for PEER_EXPIRY_S are no longer streamed to (the --gcs target always is)."""
        old = [a for a, p in self.peers.items() if not p.permanent and now - p.heard_s > PEER_EXPIRY_S]
        for a in old:
            del self.peers[a]
        self.stats.peers_expired += len(old)

    def _admit(self, addr, now: float) -> Peer | None:
        """The sender's peer entry (taken in if there is room), or None: the table is full."""
        p = self.peers.get(addr)
        if p is None:
            if len(self.peers) >= PEERS_MAX:
                self._expire(now)
                if len(self.peers) >= PEERS_MAX:
                    self.stats.peers_refused += 1
                    return None
            p = self.peers[addr] = Peer(addr, now)
        p.heard_s = now
        return p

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
    def in_conversation(self, now: float) -> bool:
        """A datagram was handled in the last CONVERSATION_S (``now``: ``time.perf_counter``)."""
        return now - self.last_rx_s < CONVERSATION_S

    def _refill(self, now: float) -> float:
        return min(LINK_BURST_S, self._tokens_s + (now - self._tokens_t) * LINK_SHARE)

    def wants_reading(self, now: float) -> bool:
        """Whether to read the socket as datagrams come (while the autopilot waits for a frame):
        a conversation is going on and the link's share is not spent."""
        return now - self.last_rx_s < CONVERSATION_S and self._refill(now) >= POLL_MIN_S

    def awaiting(self, addr) -> None:
        """A transfer's next message from ``addr`` is on its way (the vehicle has just asked for an
        item, or sent one of a download): that one datagram is let past its sender's share of a
        poll (a transfer that keeps pace is a round trip per message, not a flood), and a poll
        that finds the socket empty waits up to LINGER_S for it. Only a datagram that arrived after
        this call counts (its kernel time stamp, SO_TIMESTAMPNS): a sender's backlog, queued
        before, is a flood and keeps to its share. One sender at a time (the latest)."""
        if self._stamped:
            self._awaited = (addr, time.perf_counter() + LINGER_S, time.time_ns())

    def _is_awaited(self, addr, anc, awaited) -> bool:
        """Whether this datagram (``addr``, its ancillary data) is the awaited one: from the
        awaited sender, and arrived after it was asked for."""
        if awaited is None or addr != awaited[0]:
            return False
        for level, kind, value in anc:
            if level == socket.SOL_SOCKET and kind == SO_TIMESTAMPNS and len(value) >= 16:
                sec, ns = struct.unpack_from("qq", value)
                return sec * 1_000_000_000 + ns >= awaited[2]
        return False

    def poll(self) -> int:
        """Read and handle what came in, within the link's budget: at most LINK_SHARE of a CPU over
        any stretch of wall time (a bucket of at most LINK_BURST_S), at most POLL_BUDGET_S and
        POLL_MESSAGES a poll, at most POLL_PER_SENDER of them from one address. Past a sender's
        share its datagrams are read and dropped (counted, up to DRAIN_DATAGRAMS and DRAIN_S a
        poll); once the poll's budget is spent, the first datagram from anyone else is left queued
        for the next poll (what the kernel's queue cannot hold it drops: counted too, from the
        socket's SO_RXQ_OVFL). A flood cannot push the others' share out, and the control tick
        never waits on the link for more than its share. The datagram a transfer awaits
        (``awaiting``) is handled past its sender's share, or left queued once the budget is spent,
        never dropped; when the socket is empty the poll waits up to LINGER_S for it. The share is
        charged for the CPU time of reading, handling and those waits, not for the read that finds
        the socket empty or the peek that leaves a datagram queued; with less than POLL_MIN_S of it
        left a poll returns at once. Returns the datagrams read."""
        wall = time.perf_counter()
        self._tokens_s = self._refill(wall)
        self._tokens_t = wall
        if self._tokens_s < POLL_MIN_S:
            return 0
        linger_end = wall + POLL_BUDGET_S   # waits for an awaited message end within the poll's budget of wall time
        cpu = time.thread_time           # the work is counted in CPU time: on a loaded machine the
        c0 = c = cpu()                   # wall clock also counts the time other processes ran
        end = c0 + min(POLL_BUDGET_S, self._tokens_s)
        worked = c0                      # the CPU clock at the end of the last datagram read (or wait)
        handled = drained = read = 0
        per_sender: dict = {}
        sock = self.sock
        try:
            while True:
                spent = handled >= POLL_MESSAGES or c >= end
                awaited = self._awaited
                try:
                    if spent:
                        _, anc, _, addr = sock.recvmsg(1, self._anc_size, socket.MSG_PEEK)
                        if per_sender.get(addr, 0) < POLL_PER_SENDER or self._is_awaited(addr, anc, awaited):
                            return read                  # its turn comes at the next poll
                    data, anc, _, addr = sock.recvmsg(65535, self._anc_size)
                except (BlockingIOError, InterruptedError):
                    if not spent and awaited and time.perf_counter() < min(awaited[1], linger_end):
                        os.sched_yield()                 # a transfer's next message is on its way
                        c = worked = cpu()
                        continue
                    return read
                except OSError:
                    return read
                read += 1
                if anc:
                    self._kernel_drops(anc)
                self.stats.datagrams_in += 1
                mine = per_sender.get(addr, 0)
                share = True                     # counted in its sender's share
                if self._is_awaited(addr, anc, awaited):
                    self._awaited = None         # the one message awaited: not counted, never dropped
                    share = False
                elif spent or mine >= POLL_PER_SENDER:
                    self.stats.dropped_datagrams += 1
                    drained += 1
                    c = worked = cpu()
                    if drained >= DRAIN_DATAGRAMS or c >= end + DRAIN_S:
                        return read
                    continue
                self.last_rx_s = time.perf_counter()
                n = self._datagram(data, addr, min(POLL_MESSAGES - handled, POLL_PER_SENDER - mine if share else 1))
                handled += n
                if share:
                    per_sender[addr] = mine + n
                c = worked = cpu()
        finally:
            self._tokens_s -= worked - c0

    def _kernel_drops(self, anc) -> None:
        for level, kind, value in anc:
            if level == socket.SOL_SOCKET and kind == SO_RXQ_OVFL and len(value) >= 4:
                self.stats.kernel_dropped = struct.unpack("I", value[:4])[0]

    def _datagram(self, data: bytes, addr, limit: int) -> int:
        """Check and handle the messages of one datagram (at most ``limit``); how many were read."""
        items, bad, left = decode_frames(self.rx, data, max(limit, 1))
        self.stats.bad_packets += bad
        self.stats.dropped_messages += left
        now = time.monotonic()
        for msg, frame in items:
            signed = is_signed(frame)
            if signed:
                if self.verifier is None:        # a signature that cannot be checked is no signature
                    self.stats.signed_without_key += 1
                    continue
                why = self.verifier.check(frame)
                if why is not None:              # dropped unanswered: nothing is reflected to a forger
                    if why == "bad signature":
                        self.stats.bad_signatures += 1
                    else:
                        self.stats.replays += 1
                    continue
            if not self._for_us(msg):
                continue
            self._sender = addr
            try:
                if not self._allowed(msg, signed, addr, now):
                    continue
                self._admit(addr, now)
                self._handle(msg, addr, signed)
            except Exception as e:   # a message the link cannot handle must never stop the autopilot
                self.stats.handler_errors += 1
                self.statustext(f"{msg.get_type()} not handled: {type(e).__name__}: {e}", "error")
            finally:
                self._sender = None
        return len(items) + left

    def _allowed(self, msg, signed: bool, addr, now: float) -> bool:
        """Who may send this: with a key, a message that changes anything must be signed (a read
        too when MAV_SIGN_READS is 0); with MAV_GCS_ENFORCE 1, a message that changes anything
        must come from MAV_GCS_SYSID. A refused command is answered DENIED (to its sender), with
        a STATUSTEXT within the sender's rate."""
        changing = changes_something(msg)
        params = self.vehicle.params
        why = None
        if self.verifier is not None and not signed and (changing or not params["MAV_SIGN_READS"]):
            self.stats.unsigned_refused += 1
            why = f"{msg.get_type()} refused: not signed (message signing is on)"
        elif changing and params["MAV_GCS_ENFORCE"] and msg.get_srcSystem() != int(params["MAV_GCS_SYSID"]):
            self.stats.sysid_refused += 1
            why = (f"{msg.get_type()} refused: system id {msg.get_srcSystem()} is not the ground station's "
                   f"(MAV_GCS_SYSID {int(params['MAV_GCS_SYSID'])}, MAV_GCS_ENFORCE 1)")
        if why is None:
            return True
        if changing:             # a read refused (MAV_SIGN_READS 0) is dropped unanswered
            t = msg.get_type()   # the reason first, then the answer the protocol expects
            self.statustext(why, "warning", addr)
            if t in ("COMMAND_LONG", "COMMAND_INT"):
                self._ack(msg, msg.command, m.MAV_RESULT_DENIED, addr)
            elif t in ("MISSION_COUNT", "MISSION_CLEAR_ALL", "MISSION_ITEM_INT", "MISSION_ITEM"):
                self._send(m.MAVLink_mission_ack_message(msg.get_srcSystem(), msg.get_srcComponent(),
                                                         m.MAV_MISSION_DENIED, getattr(msg, "mission_type", 0)), addr)
            elif t == "PARAM_SET":
                self.params.on_refused(msg, addr)
        return False

    def _for_us(self, msg) -> bool:
        ts = getattr(msg, "target_system", 0)
        if ts not in (0, self.sysid):
            self.stats.other_system += 1
            return False
        return True

    def _heartbeat(self, msg, signed: bool) -> None:
        """A ground station's HEARTBEAT feeds the ground-station-loss failsafe only if it comes
        from MAV_GCS_SYSID (as ArduPilot's SYSID_MYGCS), and, with a key, only if it is signed: a
        stranger's heartbeats cannot keep the failsafe from firing."""
        if msg.type != m.MAV_TYPE_GCS or msg.get_srcSystem() != int(self.vehicle.params["MAV_GCS_SYSID"]):
            return
        if self.verifier is not None and not signed:
            return
        self.last_gcs_heartbeat_s = time.monotonic()
        if self.gcs_lost:
            self.gcs_lost = False
            self.vehicle.submit(C.GcsRegained())
            self.statustext("ground station regained")

    def _setup_signing(self, msg, signed: bool) -> None:
        """SETUP_SIGNING: the key is taken unsigned only while the vehicle has none (the trust
        rule: give the first key over a trusted link; the link binds loopback by default); with a
        key set it must come signed with it (the policy has checked), and an all-zero key with a
        zero timestamp turns signing off. It must name this vehicle (``target_system``: not 0, the
        broadcast a stray message may carry), and it is refused while armed, as a key changed in
        flight can lock the ground station out of the vehicle it flies (a fuzz burst did that)."""
        if msg.target_system != self.sysid:
            self.stats.other_system += 1
            return
        if self.vehicle.status.armed:
            self.statustext(f"SETUP_SIGNING from system {msg.get_srcSystem()} refused: armed "
                            "(set the key on the ground)", "warning")
            return
        key = bytes(msg.secret_key)
        if not any(key):
            if msg.initial_timestamp == 0 and self.verifier is not None:
                self.set_key(None)
                self.statustext(f"message signing off (SETUP_SIGNING from system {msg.get_srcSystem()})", "notice")
            return
        self.set_key(key, msg.initial_timestamp)
        self.statustext(f"message signing on: key set by system {msg.get_srcSystem()} (SETUP_SIGNING)", "notice")

    def _handle(self, msg, addr, signed: bool = False) -> None:
        t = msg.get_type()
        if t == "HEARTBEAT":
            self._heartbeat(msg, signed)
            return
        if t == "SETUP_SIGNING":
            self._setup_signing(msg, signed)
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
        if c is not None and c.key == params and conf > c.confirmation and now - c.wall_s < CACHE_S:
            self.stats.command_resends += 1       # a retransmission of a command already done
            c.confirmation = conf
            self._ack(msg, cmd, c.result, addr)
            return
        self._after_ack = []
        result = self._run_command(msg, (*params[:4], *params[4]), is_int)
        self._cache[key] = _Cached(params, result, conf, now)
        self._cache.move_to_end(key)
        while len(self._cache) > CACHE_MAX:       # bounded: the oldest results go first
            self._cache.popitem(last=False)
        self._ack(msg, cmd, result, addr)
        for out in self._after_ack:     # REQUEST_MESSAGE: the ACK first, then the message (to the asker)
            self._send(out, addr)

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
        if req.kind == "interval":       # the sender's own stream: no one else's rates change
            mid, us = req.message_id, req.interval_us
            if mid not in DEFAULT_INTERVALS:
                return self._refuse(f"message interval: message {mid} is not streamed")
            peer = self.peers.get(self._sender) if self._sender is not None else None
            if peer is None:
                return self._refuse(f"message interval: no room for another ground station ({PEERS_MAX} streamed to)")
            peer.intervals[mid] = DEFAULT_INTERVALS[mid] if us == 0 else (0.0 if us < 0 else us / 1e6)
            peer.next[mid] = 0.0         # the new rate from now, not after the old period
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
            out = T.messages(mid, self.vehicle.status, self.home)
            if not out:
                return m.MAV_RESULT_TEMPORARILY_REJECTED
            self._after_ack.extend(out)
        else:
            return m.MAV_RESULT_UNSUPPORTED
        return m.MAV_RESULT_ACCEPTED

    def _autopilot_version(self):
        return m.MAVLink_autopilot_version_message(CAPABILITIES, 0x00010000, 0, 0, 0, bytes(8), bytes(8), bytes(8),
                                                   0, 0, 0, bytes(18))
