"""The autopilot's MAVLink: the dialect and datagram helpers of ``tandem_common.mavlink`` (the
autopilot's one import of it: its fast decoder and precompiled packer for the HIL link's frequent
messages among them), and the messages pymavlink's common dialect lacks (``PROTOCOL_VERSION``,
and the standard-modes ``AVAILABLE_MODES`` and ``CURRENT_MODE``)."""
from __future__ import annotations

from tandem_common.mavlink import FastDecoder, Packer, mavlink, new_parser, pack, parse_datagram  # noqa: F401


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


class MAVLink_available_modes_message(mavlink.MAVLink_message):
    """``AVAILABLE_MODES`` (435): one of the vehicle's modes, for a ground station to list and name.
    MAVLink spec (id 435; fields number_modes, mode_index, standard_mode as uint8, custom_mode and
    properties as uint32, mode_name char[35]; wire order by size: custom_mode, properties,
    number_modes, mode_index, standard_mode, mode_name; 46 bytes; CRC extra 134, the spec's hash of
    that field list). Missing from pymavlink's common dialect: declared here as PROTOCOL_VERSION."""

    id = 435
    msgname = "AVAILABLE_MODES"
    fieldnames = ["number_modes", "mode_index", "standard_mode", "custom_mode", "properties", "mode_name"]
    ordered_fieldnames = ["custom_mode", "properties", "number_modes", "mode_index", "standard_mode", "mode_name"]
    fieldtypes = ["uint8_t", "uint8_t", "uint8_t", "uint32_t", "uint32_t", "char"]
    fielddisplays_by_name: dict = {"properties": "bitmask"}
    fieldenums_by_name: dict = {"standard_mode": "MAV_STANDARD_MODE", "properties": "MAV_MODE_PROPERTY"}
    fieldunits_by_name: dict = {}
    native_format = bytearray(b"<IIBBBc")
    orders = [2, 3, 4, 0, 1, 5]
    lengths = [1, 1, 1, 1, 1, 1]
    array_lengths = [0, 0, 0, 0, 0, 35]
    crc_extra = 134
    unpacker = __import__("struct").Struct("<IIBBB35s")
    instance_field = None
    instance_offset = -1

    def __init__(self, number_modes: int, mode_index: int, standard_mode: int, custom_mode: int, properties: int,
                 mode_name: bytes):
        mavlink.MAVLink_message.__init__(self, self.id, self.msgname)
        self._fieldnames = self.fieldnames
        self._instance_field = self.instance_field
        self._instance_offset = self.instance_offset
        self.number_modes, self.mode_index, self.standard_mode = number_modes, mode_index, standard_mode
        self.custom_mode, self.properties = custom_mode, properties
        self._mode_name_raw = mode_name
        self.mode_name = mode_name.split(b"\x00", 1)[0].decode("ascii", errors="replace")

    def pack(self, mav, force_mavlink1: bool = False) -> bytes:
        return self._pack(mav, self.crc_extra, self.unpacker.pack(self.custom_mode, self.properties, self.number_modes,
                                                                  self.mode_index, self.standard_mode,
                                                                  self._mode_name_raw),
                          force_mavlink1=force_mavlink1)


class MAVLink_current_mode_message(mavlink.MAVLink_message):
    """``CURRENT_MODE`` (436): the mode now. MAVLink spec (id 436; standard_mode uint8, custom_mode
    and intended_custom_mode uint32, 0 for "not known"; wire order custom_mode,
    intended_custom_mode, standard_mode; 9 bytes; CRC extra 193). Declared here as PROTOCOL_VERSION."""

    id = 436
    msgname = "CURRENT_MODE"
    fieldnames = ["standard_mode", "custom_mode", "intended_custom_mode"]
    ordered_fieldnames = ["custom_mode", "intended_custom_mode", "standard_mode"]
    fieldtypes = ["uint8_t", "uint32_t", "uint32_t"]
    fielddisplays_by_name: dict = {}
    fieldenums_by_name: dict = {"standard_mode": "MAV_STANDARD_MODE"}
    fieldunits_by_name: dict = {}
    native_format = bytearray(b"<IIB")
    orders = [2, 0, 1]
    lengths = [1, 1, 1]
    array_lengths = [0, 0, 0]
    crc_extra = 193
    unpacker = __import__("struct").Struct("<IIB")
    instance_field = None
    instance_offset = -1

    def __init__(self, standard_mode: int, custom_mode: int, intended_custom_mode: int = 0):
        mavlink.MAVLink_message.__init__(self, self.id, self.msgname)
        self._fieldnames = self.fieldnames
        self._instance_field = self.instance_field
        self._instance_offset = self.instance_offset
        self.standard_mode, self.custom_mode, self.intended_custom_mode = standard_mode, custom_mode, intended_custom_mode

    def pack(self, mav, force_mavlink1: bool = False) -> bytes:
        return self._pack(mav, self.crc_extra, self.unpacker.pack(self.custom_mode, self.intended_custom_mode,
                                                                  self.standard_mode),
                          force_mavlink1=force_mavlink1)


for _cls in (MAVLink_available_modes_message, MAVLink_current_mode_message):
    mavlink.mavlink_map.setdefault(_cls.id, _cls)
MAVLINK_MSG_ID_AVAILABLE_MODES = MAVLink_available_modes_message.id
MAVLINK_MSG_ID_CURRENT_MODE = MAVLink_current_mode_message.id
MAV_MODE_PROPERTY_NOT_USER_SELECTABLE = 2     # MAV_MODE_PROPERTY (development dialect): not to be offered


def _next_magic(data: bytes, start: int) -> int:
    """The index of the next MAVLink start byte (0xFD or 0xFE) from ``start``, or len(data)."""
    a, b = data.find(b"\xfd", start), data.find(b"\xfe", start)
    if a < 0:
        return b if b >= 0 else len(data)
    return a if b < 0 else min(a, b)


def decode_frames(mav, data: bytes, limit: int) -> tuple[list, int, int]:
    """At most ``limit`` messages of one UDP datagram, each with its frame's bytes (the signing
    check needs them): ``([(msg, frame), ...], bad packets, messages left out past the limit)``.
    Never raises. Frames are cut by their header's length (a signed MAVLink 2 frame is 13 bytes
    longer); one that does not decode (bad CRC, unknown message, truncated) counts as bad and the
    search goes on from the byte after its start, as pymavlink's robust parsing does. A datagram
    with more than ``limit`` messages (a 64 KB datagram holds about 1,400) is not read further:
    the rest count as one left out, so a datagram's cost is bounded."""
    out: list = []
    bad = left = 0
    i, n = 0, len(data)
    unknown = mavlink.MAVLink_unknown
    while i < n:
        b = data[i]
        if b == 0xFD and i + 10 <= n:
            size = 12 + data[i + 1] + (13 if data[i + 2] & 0x01 else 0)
        elif b == 0xFE and i + 6 <= n:
            size = 8 + data[i + 1]
        elif b in (0xFD, 0xFE):          # a header cut short: the end of the datagram
            bad += 1
            break
        else:                            # garbage up to the next start byte: one bad packet
            bad += 1
            i = _next_magic(data, i + 1)
            continue
        if len(out) >= limit:
            left += 1
            break
        frame = data[i:i + size]
        msg = None
        if i + size <= n:
            try:
                msg = mav.decode(bytearray(frame))
            except Exception:            # pymavlink's MAVError, and anything a malformed frame raises
                msg = None
        if msg is None or isinstance(msg, unknown):
            bad += 1
            i = _next_magic(data, i + 1)
            continue
        out.append((msg, frame))
        i += size
    return out, bad, left
