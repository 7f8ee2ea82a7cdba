"""The MAVLink mission protocol for the mission, fence and rally lists (one transfer at a time).

Upload is driven by the vehicle: after ``MISSION_COUNT`` it requests each item with
``MISSION_REQUEST_INT`` (``MISSION_REQUEST`` once the ground station has answered with legacy
``MISSION_ITEM``), drops an out-of-order item and asks again for the one it expects, and asks
again after ``MIS_RETRY_S`` of silence, up to ``RETRIES`` times; then it gives up with
``MAV_MISSION_OPERATION_CANCELLED``. The list is validated whole when the last item arrives and
replaces the old one only if every item is valid (atomic): an error ACK names the result
(``UNSUPPORTED_FRAME``, ``INVALID_PARAM*``, ...) and a ``STATUSTEXT`` says what was wrong. A second
``MISSION_COUNT`` from the same sender (system, component and address) during an upload starts
that upload again; one from anyone else is refused (``MAV_MISSION_DENIED``) until the upload ends:
an upload belongs to its sender, and its items are taken from that sender only. Download, clear, set current are
answered as the protocol says.

The retry is faster than the spec's guideline (1.5 s, then 0.25 s per item, 5 retries): 0.02 s and
20 retries keep a 100-item upload over a link that loses one packet in five each way to about two
seconds; a loopback or LAN answers in well under a millisecond (raise ``MIS_RETRY_S`` on a slow
radio link). Each item asked for (and a download's next request) is awaited (``gcs.awaiting``):
the link serves it as it comes, past its sender's share of a poll, and while a conversation is
going on (a datagram from the ground station in the last 50 ms) the autopilot reads its link
every tick and while it waits for the next frame, so a fast station's upload takes a fraction of
a tick per item. If the final ACK is lost, the ground station's repeated last item is answered
with it again.

The protocol keeps the lists as uploaded (for download); validation and what the vehicle does
with a list are the commander's (``SetList``, checked and taken at once).
"""
from __future__ import annotations

import time

from .. import messages as C
from ..commander import mission as MI
from .mav import mavlink as m
from .telemetry import fit, to_int

RETRIES = 20
OPERATION_CANCELLED = 15
_TYPES = {MI.MISSION: "mission", MI.FENCE: "fence", MI.RALLY: "rally"}


def _raw_from_int(msg) -> MI.RawItem:
    scale = 1.0 if msg.frame == MI.F_MISSION else 1e-7       # what every ground station sends
    return MI.RawItem(msg.seq, msg.frame, msg.command, msg.current, msg.autocontinue,
                      (msg.param1, msg.param2, msg.param3, msg.param4), msg.x * scale, msg.y * scale, msg.z)


def _raw_from_float(msg) -> MI.RawItem:
    return MI.RawItem(msg.seq, msg.frame, msg.command, msg.current, msg.autocontinue,
                      (msg.param1, msg.param2, msg.param3, msg.param4), msg.x, msg.y, msg.z)


class MissionProto:
    def __init__(self, gcs, vehicle):
        self.gcs = gcs
        self.vehicle = vehicle    # the VehicleHandle
        self.lists = {MI.MISSION: [], MI.FENCE: [], MI.RALLY: []}   # as uploaded (raw items), for download
        self.up = None            # the upload in progress: dict(type, count, items, peer, src, tries, legacy, deadline)
        self.done = None          # the last finished upload (src, type, count, result): its ACK may be lost

    def _send(self, msg, to=None):
        self.gcs._send(msg, to)

    def _ack(self, sysid, comp, result, mtype, to):
        self._send(m.MAVLink_mission_ack_message(sysid, comp, result, mtype), to)

    # -- upload ---------------------------------------------------------------------------------
    def on_count(self, msg, addr) -> None:
        mtype = getattr(msg, "mission_type", 0)
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        if mtype not in _TYPES:
            self._ack(*src, m.MAV_MISSION_UNSUPPORTED, mtype, addr)
            self.gcs.statustext(f"mission type {mtype} is not supported (0 mission, 1 fence, 2 rally)", "warning")
            return
        if msg.count > MI.MAX_ITEMS:
            self._ack(*src, m.MAV_MISSION_NO_SPACE, mtype, addr)
            self.gcs.statustext(f"{_TYPES[mtype]} upload refused: {msg.count} items, at most {MI.MAX_ITEMS}", "warning")
            return
        u = self.up
        if u is not None and (u["src"], u["peer"]) != (src, addr):
            # an upload in progress belongs to its sender: another system (or address) cannot
            # replace it; it is free again once that upload ends or is abandoned (MIS_RETRY_S x RETRIES)
            self._ack(*src, m.MAV_MISSION_DENIED, mtype, addr)
            self.gcs.statustext(f"{_TYPES[mtype]} upload refused: an upload from system {u['src'][0]} is in progress",
                                "warning")
            return
        if msg.count == 0:
            self._commit(mtype, [], src, addr)
            return
        self.up = {"type": mtype, "count": msg.count, "items": [], "peer": addr, "src": src, "tries": 0,
                   "legacy": False, "deadline": 0.0}
        self._request_next()

    def _request_next(self) -> None:
        u = self.up
        seq = len(u["items"])
        cls = m.MAVLink_mission_request_message if u["legacy"] else m.MAVLink_mission_request_int_message
        self.gcs.awaiting(u["peer"])        # the item asked for (from now on): served as it comes (gcs.py)
        self._send(cls(*u["src"], seq, u["type"]), u["peer"])
        u["deadline"] = time.monotonic() + self.vehicle.params["MIS_RETRY_S"]

    def on_item(self, msg, addr, is_int: bool) -> None:
        u = self.up
        mtype = getattr(msg, "mission_type", 0)
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        if u is None or mtype != u["type"] or src != u["src"] or addr != u["peer"]:
            d = self.done                   # the last item again: our ACK was lost, send it again
            if u is None and d is not None and d[:2] == (src, mtype) and msg.seq == d[2] - 1:
                self._ack(*src, d[3], mtype, addr)
            return                          # otherwise not part of an upload: a late duplicate
        if not is_int:
            u["legacy"] = True
        expected = len(u["items"])
        if msg.seq != expected:             # out of sequence: drop it and ask again for the expected one
            if msg.seq > expected:
                self._request_next()
            return
        u["items"].append(_raw_from_int(msg) if is_int else _raw_from_float(msg))
        u["tries"] = 0
        if len(u["items"]) == u["count"]:
            self.up = None
            self._commit(u["type"], u["items"], u["src"], u["peer"])
        else:
            self._request_next()

    def _store(self, mtype, items) -> tuple[int, str]:
        """Hand a whole list to the vehicle; keep it for download if it took it."""
        v = self.vehicle.submit(C.SetList(mtype, tuple(items)))
        if v.accepted:
            self.lists[mtype] = list(items)
        return v.result, v.text

    def _commit(self, mtype, items, src, addr) -> None:
        result, text = self._store(mtype, items)
        self.gcs.statustext(text, "info" if result == MI.ACCEPTED else "warning")   # the reason first, then the ACK
        self._ack(*src, result, mtype, addr)
        self.done = (src, mtype, len(items), result)

    def service(self, now: float) -> None:
        u = self.up
        if u is None or now < u["deadline"]:
            return
        u["tries"] += 1
        if u["tries"] > RETRIES:
            self.up = None
            self._ack(*u["src"], OPERATION_CANCELLED, u["type"], u["peer"])
            self.gcs.statustext(f"{_TYPES[u['type']]} upload abandoned at item {len(u['items'])} of {u['count']}: "
                                "the previous list stays", "warning")
            return
        self._request_next()

    # -- download, clear, current ---------------------------------------------------------------
    def on_request_list(self, msg, addr) -> None:
        mtype = getattr(msg, "mission_type", 0)
        n = len(self.lists.get(mtype, []))
        if n:
            self.gcs.awaiting(addr)         # the first item's request is on its way
        self._send(m.MAVLink_mission_count_message(msg.get_srcSystem(), msg.get_srcComponent(), n, mtype), addr)

    def on_request(self, msg, addr, is_int: bool) -> None:
        mtype = getattr(msg, "mission_type", 0)
        items = self.lists.get(mtype, [])
        if not 0 <= msg.seq < len(items):
            self._ack(msg.get_srcSystem(), msg.get_srcComponent(), m.MAV_MISSION_INVALID_SEQUENCE, mtype, addr)
            return
        r = items[msg.seq]
        cur = 1 if mtype == MI.MISSION and msg.seq == self.vehicle.status.mission_index else 0
        common = (msg.get_srcSystem(), msg.get_srcComponent(), r.seq, r.frame, r.command, cur, r.autocontinue,
                  *r.params)
        self.gcs.awaiting(addr)             # the next request (or the closing ACK) is on its way
        if is_int:
            scale = 1.0 if r.frame == MI.F_MISSION else 1e7
            # a NaN ("here", from a legacy MISSION_ITEM) goes out as 0, the INT form's "here"
            self._send(fit(m.MAVLink_mission_item_int_message(*common, to_int(r.x * scale), to_int(r.y * scale),
                                                              r.z, mtype)), addr)
        else:
            self._send(m.MAVLink_mission_item_message(*common, r.x, r.y, r.z, mtype), addr)

    def on_clear(self, msg, addr) -> None:
        mtype = getattr(msg, "mission_type", 0)
        types = list(_TYPES) if mtype == m.MAV_MISSION_TYPE_ALL else [mtype]
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        for t in types:
            if t not in _TYPES:
                self._ack(*src, m.MAV_MISSION_UNSUPPORTED, mtype, addr)
                return
            result, text = self._store(t, [])
            if result != MI.ACCEPTED:
                self._ack(*src, result, mtype, addr)
                self.gcs.statustext(text.replace("upload", "clear"), "warning")
                return
        self._ack(*src, m.MAV_MISSION_ACCEPTED, mtype, addr)
