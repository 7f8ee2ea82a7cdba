"""The autopilot's one import of pymavlink: the MAVLink 2 common dialect and a parser helper."""
from __future__ import annotations

import os

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import common as mavlink  # noqa: E402,F401


class MAVLink_protocol_version_message(mavlink.MAVLink_message):
    """``PROTOCOL_VERSION`` (300): the MAVLink versions this vehicle speaks. Defined by the MAVLink
    spec (id 300, 22 bytes, CRC extra 217: version, min_version, max_version as uint16, then the
    first 8 bytes of the spec's and the library's git hashes) but missing from pymavlink's common
    dialect, so declared here in the generated classes' form and registered for decoding."""

    id = 300
    msgname = "PROTOCOL_VERSION"
    fieldnames = ["version", "min_version", "max_version", "spec_version_hash", "library_version_hash"]
    ordered_fieldnames = fieldnames
    fieldtypes = ["uint16_t", "uint16_t", "uint16_t", "uint8_t", "uint8_t"]
    fielddisplays_by_name: dict = {}
    fieldenums_by_name: dict = {}
    fieldunits_by_name: dict = {}
    native_format = bytearray(b"<HHHBB")
    orders = [0, 1, 2, 3, 4]
    lengths = [1, 1, 1, 8, 8]
    array_lengths = [0, 0, 0, 8, 8]
    crc_extra = 217
    unpacker = __import__("struct").Struct("<HHH8B8B")
    instance_field = None
    instance_offset = -1

    def __init__(self, version: int, min_version: int, max_version: int, spec_version_hash=bytes(8),
                 library_version_hash=bytes(8)):
        mavlink.MAVLink_message.__init__(self, self.id, self.msgname)
        self._fieldnames = self.fieldnames
        self._instance_field = self.instance_field
        self._instance_offset = self.instance_offset
        self.version, self.min_version, self.max_version = version, min_version, max_version
        self.spec_version_hash, self.library_version_hash = spec_version_hash, library_version_hash

    def pack(self, mav, force_mavlink1: bool = False) -> bytes:
        return self._pack(mav, self.crc_extra, self.unpacker.pack(self.version, self.min_version, self.max_version,
                                                                  *self.spec_version_hash, *self.library_version_hash),
                          force_mavlink1=force_mavlink1)


mavlink.mavlink_map.setdefault(MAVLink_protocol_version_message.id, MAVLink_protocol_version_message)
MAVLINK_MSG_ID_PROTOCOL_VERSION = MAVLink_protocol_version_message.id


def new_parser(system_id: int, component_id: int):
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
    except Exception:
        return [], 1
    bad = sum(1 for m in msgs if m.get_msgId() == mavlink.MAVLINK_MSG_ID_BAD_DATA)
    if mav.buf_len() > 0:
        bad += 1
    return [m for m in msgs if m.get_msgId() != mavlink.MAVLINK_MSG_ID_BAD_DATA], bad


def pack(mav, msg) -> bytes:
    data = msg.pack(mav)
    mav.seq = (mav.seq + 1) % 256
    return data


class FastDecoder:
    """A quick path for the few message kinds that arrive 250 times a simulated second.

    pymavlink's generic parser costs about 15 us a message; this one reads MAVLink 2 packets of
    the given kinds with the dialect's own struct layout and CRC extra (the CRC is checked with
    pymavlink's CRC), in a few microseconds. A datagram holding anything else, or anything it
    cannot vouch for (signed packets, MAVLink 1, a bad CRC), returns None so that the caller
    falls back to pymavlink for the whole datagram.
    """

    def __init__(self, classes):
        from collections import namedtuple
        self._kinds = {}
        for c in classes:
            fields = c.ordered_fieldnames
            lengths = c.array_lengths
            nt = namedtuple(c.__name__, fields)
            kind = type(c.__name__ + "_fast", (nt,), {"__slots__": (), "_id": c.id,
                                                     "get_msgId": lambda self: self._id})
            self._kinds[c.id] = (c.crc_extra, c.unpacker, c.unpacker.size, kind,
                                 any(lengths), tuple(lengths))

    def decode(self, data: bytes) -> list | None:
        out = []
        i, n = 0, len(data)
        kinds = self._kinds
        crc = mavlink.x25crc
        while i < n:
            if data[i] != 0xFD or i + 12 > n:
                return None
            plen, incompat = data[i + 1], data[i + 2]
            msgid = data[i + 7] | (data[i + 8] << 8) | (data[i + 9] << 16)
            end = i + 10 + plen + 2
            spec = kinds.get(msgid)
            if spec is None or incompat != 0 or end > n:
                return None
            extra, unpacker, size, kind, has_arrays, lengths = spec
            c = crc(data[i + 1:i + 10 + plen])
            c.accumulate(bytes((extra,)))
            if c.crc != (data[end - 2] | (data[end - 1] << 8)):
                return None
            payload = data[i + 10:i + 10 + plen]
            if plen < size:
                payload = payload + bytes(size - plen)
            vals = unpacker.unpack(payload[:size])
            if has_arrays:
                grouped, k = [], 0
                for L in lengths:
                    if L:
                        grouped.append(list(vals[k:k + L]))
                        k += L
                    else:
                        grouped.append(vals[k])
                        k += 1
                vals = grouped
            out.append(kind(*vals))
            i = end
        return out
