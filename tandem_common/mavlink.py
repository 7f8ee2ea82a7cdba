"""MAVLink 2 as the simulator and the autopilot speak it: pymavlink's common dialect and the few
helpers both sides of a UDP link need (a parser, one datagram's messages, packing).

With ``gcs_tools.client`` (the ground station's connections, pymavlink's ``mavutil``) this is
the only module that imports pymavlink (tests/test_architecture.py); the programs' link
modules take the dialect from here.
"""
from __future__ import annotations

import os

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import common as mavlink  # noqa: E402


def new_parser(system_id: int, component_id: int):
    """A MAVLink 2 encoder/parser with this identity, robust to garbage."""
    mav = mavlink.MAVLink(None, srcSystem=system_id, srcComponent=component_id)
    mav.robust_parsing = True
    return mav


def parse_datagram(mav, data: bytes) -> tuple[list, int]:
    """Messages of one UDP datagram and the number of bad packets in it (never raises).

    Each datagram stands alone: a truncated packet must not swallow the next datagram.
    """
    mav.buf = bytearray()
    mav.buf_index = 0
    mav.expected_length = mavlink.HEADER_LEN_V1 + 2
    try:
        msgs = mav.parse_buffer(data) or []
    except Exception:   # pymavlink raises on some malformed input even in robust mode
        return [], 1
    bad = sum(1 for m in msgs if m.get_msgId() == mavlink.MAVLINK_MSG_ID_BAD_DATA)
    if mav.buf_len() > 0:   # a truncated packet left behind
        bad += 1
    return [m for m in msgs if m.get_msgId() != mavlink.MAVLINK_MSG_ID_BAD_DATA], bad


def pack(mav, msg) -> bytes:
    """The message's bytes, with the sender's sequence number advanced."""
    data = msg.pack(mav)
    mav.seq = (mav.seq + 1) % 256
    return data
