"""MAVLink 2 as the simulator and the autopilot speak it: pymavlink's common dialect and the few
helpers both sides of a UDP link need (a parser, one datagram's messages, packing).

With ``gcs_tools.client`` (the ground station's connections, pymavlink's ``mavutil``) this is
the only module that imports pymavlink (tests/test_architecture.py); the programs' link
modules take the dialect from here.
"""
from __future__ import annotations

import functools
import os
import struct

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


if mavlink.mcrf4xx is not None:
    _crc16 = mavlink.mcrf4xx                                 # (bytes, initial) -> CRC-16/MCRF4XX
else:                                                        # pymavlink without fastcrc: its own CRC
    def _crc16(buf: bytes, initial: int) -> int:
        c = mavlink.x25crc()
        c.crc = initial
        c.accumulate(buf)
        return c.crc


class Packer:
    """One message kind's MAVLink 2 bytes from its field values, precompiled: the dialect's own
    struct layout and CRC extra, the header and the trailing-zero trimming of pymavlink's
    ``MAVLink_message._pack``, so the bytes are pymavlink's (``msg.pack(mav)``) to the last byte
    (tests/unit/test_hil_codec.py), in about a fifth of the time. ``pack(mav, *values)`` takes
    the values in wire order (``ordered_fieldnames``, arrays spread out) and advances ``mav.seq``
    as ``pack`` does. Unsigned links only (the HIL link): a signing parser is refused."""

    __slots__ = ("cls", "id", "_st", "_id", "_extra")

    def __init__(self, cls):
        self.cls = cls
        self.id = cls.id
        self._st = cls.unpacker
        self._id = bytes((cls.id & 0xFF, (cls.id >> 8) & 0xFF, cls.id >> 16))
        self._extra = bytes((cls.crc_extra,))

    def pack(self, mav, *values) -> bytes:
        if mav.signing.sign_outgoing:
            raise ValueError(f"{self.cls.msgname}: a signed link is packed by pymavlink, not by Packer")
        payload = self._st.pack(*values).rstrip(b"\x00") or b"\x00"   # MAVLink 2 trims trailing zeros, keeps one byte
        seq = mav.seq
        body = bytes((len(payload), 0, 0, seq, mav.srcSystem, mav.srcComponent)) + self._id + payload
        mav.seq = (seq + 1) % 256
        c = _crc16(body + self._extra, 0xFFFF)
        return b"\xfd" + body + bytes((c & 0xFF, c >> 8))


@functools.lru_cache(maxsize=None)
def _kind_spec(c) -> tuple:
    """``FastDecoder``'s entry for the message class ``c`` (its CRC extra, unpacker, size, named-tuple
    kind and builder), made once a process and shared by every decoder: a new named-tuple class a
    decoder, a codec a flight, was garbage in reference cycles."""
    from collections import namedtuple
    fields = c.ordered_fieldnames
    lengths = tuple(c.array_lengths)
    nt = namedtuple(c.__name__, fields)
    kind = type(c.__name__ + "_fast", (nt,), {"__slots__": (), "_id": c.id,
                                             "get_msgId": lambda self: self._id})
    segments, k = [], 0           # runs of scalar fields, and the arrays, as slices of the unpacked values
    for L in lengths:
        n = L or 1
        if not L and segments and not segments[-1][2]:
            segments[-1] = (segments[-1][0], k + 1, False)
        else:
            segments.append((k, k + n, bool(L)))
        k += n
    return (bytes((c.crc_extra,)), c.unpacker, c.unpacker.size, kind,
            _builder(kind, segments) if any(lengths) else None)


class FastDecoder:
    """A quick path for the few message kinds that arrive 250 times a simulated second.

    pymavlink's generic parser costs about 15 us a message; this one reads MAVLink 2 packets of
    the given kinds with the dialect's own struct layout and CRC extra (the CRC is checked with
    pymavlink's CRC), in a few microseconds. A datagram holding anything else, or anything it
    cannot vouch for (signed packets, MAVLink 1, a bad CRC), returns None so that the caller
    falls back to pymavlink for the whole datagram. The messages are named tuples with the
    dialect's field names (arrays as lists) and ``get_msgId()``.
    """

    def __init__(self, classes):
        self._kinds = {c.id: _kind_spec(c) for c in classes}

    def decode(self, data: bytes) -> list | None:
        out = []
        i, n = 0, len(data)
        kinds = self._kinds
        crc = _crc16
        while i < n:
            if data[i] != 0xFD or i + 12 > n or data[i + 2] != 0:    # MAVLink 2, no incompat flags (unsigned)
                return None
            plen = data[i + 1]
            end = i + 12 + plen
            spec = kinds.get(data[i + 7] | (data[i + 8] << 8) | (data[i + 9] << 16))
            if spec is None or end > n:
                return None
            extra, unpacker, size, kind, build = spec
            body = data[i + 1:end - 2]
            if crc(body + extra, 0xFFFF) != data[end - 2] | (data[end - 1] << 8):
                return None
            payload = body[9:]
            if plen != size:
                payload = payload + bytes(size - plen) if plen < size else payload[:size]
            vals = unpacker.unpack(payload)
            out.append(kind(*vals) if build is None else build(vals))
            i = end
        return out

def _grouped(vals: tuple, segments: tuple) -> list:
    """Unpacked payload values with each array field gathered into a list (what ``_builder``'s
    functions pass the message kind; the specification they are tested against)."""
    grouped = []
    for a, b, array in segments:
        if array:
            grouped.append(list(vals[a:b]))
        else:
            grouped.extend(vals[a:b])
    return grouped


def _builder(kind, segments):
    """``vals -> kind(*_grouped(vals, segments))`` written out for this kind's layout: each
    field's value taken by its index, each array's as a list of them (one call a message
    instead of a loop over the segments; tests/unit/test_hil_codec.py compares the two)."""
    args = []
    for a, b, array in segments:
        if array:
            args.append("[" + ", ".join(f"v[{i}]" for i in range(a, b)) + "]")
        else:
            args.extend(f"v[{i}]" for i in range(a, b))
    return eval(f"lambda v: kind({', '.join(args)})", {"kind": kind})   # noqa: S307 - our own source


def frame_spans(data: bytes):
    """``(start, end, message id)`` of each MAVLink 2 frame of a datagram, read from the headers
    alone (no CRC check): for relays and test taps that route, drop or rewrite whole frames. The
    walk ends at the first byte that starts no MAVLink 2 frame."""
    i, n = 0, len(data)
    while i + 10 <= n and data[i] == 0xFD:
        end = i + 12 + data[i + 1] + (13 if data[i + 2] & 1 else 0)
        yield i, end, data[i + 7] | data[i + 8] << 8 | data[i + 9] << 16
        i = end


def leading_u64(data: bytes, start: int) -> int:
    """The first 8 payload bytes of the frame at ``start`` as a uint64 (a ``time_usec`` sent
    first), zero-padded: MAVLink 2 trims a payload's trailing zeros."""
    length = data[start + 1]
    return struct.unpack("<Q", data[start + 10:start + 10 + min(length, 8)].ljust(8, b"\0"))[0]
