"""MAVLink 2 message signing, as the MAVLink spec defines it and PX4 and ArduPilot use it: the key
file, and the check of a signed frame (pure: no socket, no pymavlink).

A signed MAVLink 2 frame has the ``MAVLINK_IFLAG_SIGNED`` bit (1) set in its incompatibility
flags and 13 more bytes: the link id (1 byte), a timestamp (6 bytes, little-endian, in 10 us units
since 1 January 2015 UTC) and the signature, the first 6 bytes of
``SHA-256(key + header + payload + CRC + link id + timestamp)``.

``Verifier.check`` accepts a frame only if its signature is right, and then only if its timestamp
is newer than the last one accepted from the same stream (link id, system id, component id); a
stream never seen before is accepted if its timestamp is at most one minute behind the newest
timestamp the verifier knows (the spec's rule). The signature is checked *before* the stream's
timestamp is looked at or recorded: a frame with a forged signature can neither move a stream's
timestamp forward (which would shut the real sender out) nor add a stream (memory). pymavlink's
own check records the timestamp first, which is why the autopilot does not use it.

The simulator's HIL link has a session key of its own (``HIL_KEY_ENV``): ``tandem fly`` and
``tandem sitl`` put a fresh one in both children's environment (``with_hil_key``), the autopilot
signs the ``HEARTBEAT`` that opens the session with it, and the simulator takes as its peer only
the sender of such a heartbeat (``hil_key_from_env``).

Key files: ``write_key`` writes 32 random bytes (mode 0600, never over an existing file);
``load_key`` reads 32 raw bytes, or 64 hexadecimal digits (a key pasted into a text file).
"""
from __future__ import annotations

import hashlib
import hmac
import os
import time
from collections import OrderedDict

KEY_LEN = 32
SIGNATURE_LEN = 13             # link id, timestamp (6), signature (6)
IFLAG_SIGNED = 0x01
EPOCH_2015_S = 1420070400      # the signing timestamps' origin, 1 January 2015 UTC, in Unix time
NEW_STREAM_SLACK = 6_000_000   # a new stream may be this far behind (10 us units: 60 s)
MAX_STREAMS = 256              # streams remembered (least recently heard dropped first)


HIL_KEY_ENV = "TANDEM_HIL_KEY"   # the HIL session key, 64 hexadecimal digits, in both programs' environment


class SigningKeyError(ValueError):
    pass


def hil_key_from_env(environ=os.environ) -> bytes | None:
    """The HIL session key in ``HIL_KEY_ENV`` (None: not set); SigningKeyError if it is not a key."""
    text = environ.get(HIL_KEY_ENV)
    if not text:
        return None
    try:
        key = bytes.fromhex(text.strip())
    except ValueError:
        key = b""
    if len(key) != KEY_LEN or not any(key):
        raise SigningKeyError(f"environment variable {HIL_KEY_ENV}: not a key (64 hexadecimal digits, not all zero)")
    return key


def with_hil_key(env: dict) -> dict:
    """``env`` with a fresh random HIL session key (for the simulator and the autopilot it starts)."""
    return dict(env, **{HIL_KEY_ENV: os.urandom(KEY_LEN).hex()})


def now_timestamp(unix_s: float | None = None) -> int:
    """The signing timestamp of this moment (10 us units since 2015)."""
    t = time.time() if unix_s is None else unix_s
    return max(int((t - EPOCH_2015_S) * 100_000), 0)


def load_key(path: str) -> bytes:
    """The 32-byte key in ``path``; SigningKeyError naming the file and what is wrong."""
    try:
        with open(path, "rb") as f:
            data = f.read(4096)
    except OSError as e:
        raise SigningKeyError(f"signing key {path}: {e.strerror or e}") from None
    key = data
    if len(data) != KEY_LEN:
        text = data.strip()
        try:
            key = bytes.fromhex(text.decode("ascii"))
        except (UnicodeDecodeError, ValueError):
            key = b""
        if len(key) != KEY_LEN:
            raise SigningKeyError(f"signing key {path}: not a key (32 bytes, or 64 hexadecimal digits; this file "
                                  f"holds {len(data)} bytes): write one with `tandem keygen {path}`")
    if not any(key):
        raise SigningKeyError(f"signing key {path}: all zeros (that is MAVLink's 'signing off', not a key)")
    return key


def write_key(path: str) -> bytes:
    """A new random key written to ``path`` (mode 0600); SigningKeyError if the file exists."""
    key = os.urandom(KEY_LEN)
    try:
        fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    except FileExistsError:
        raise SigningKeyError(f"signing key {path}: the file exists (a key is not overwritten: remove it first)") from None
    except OSError as e:
        raise SigningKeyError(f"signing key {path}: {e.strerror or e}") from None
    with os.fdopen(fd, "wb") as f:
        f.write(key)
    return key


def is_signed(frame: bytes) -> bool:
    """True for a MAVLink 2 frame flagged signed."""
    return len(frame) > 2 and frame[0] == 0xFD and bool(frame[2] & IFLAG_SIGNED)


def signature(key: bytes, signed_part: bytes) -> bytes:
    """The 6 signature bytes of a frame whose bytes up to (and with) the timestamp are ``signed_part``."""
    return hashlib.sha256(key + signed_part).digest()[:6]


def sign(key: bytes, frame: bytes, link_id: int, timestamp: int) -> bytes:
    """A frame (already flagged signed, its CRC computed with the flag set) with its signature block."""
    part = bytes(frame) + bytes((link_id & 0xFF,)) + (timestamp & 0xFFFF_FFFF_FFFF).to_bytes(6, "little")
    return part + signature(key, part)


class Verifier:
    """The receiving side's signing state: the key and the last timestamp of each stream."""

    def __init__(self, key: bytes, max_streams: int = MAX_STREAMS):
        if len(key) != KEY_LEN:
            raise SigningKeyError(f"a signing key is {KEY_LEN} bytes, not {len(key)}")
        self.key = bytes(key)
        self.max_streams = max_streams
        self.streams: OrderedDict[tuple[int, int, int], int] = OrderedDict()
        self.timestamp = now_timestamp()     # the newest timestamp known (ours or a stream's)

    def check(self, frame: bytes, now_ts: int | None = None) -> str | None:
        """None if ``frame`` (one whole signed MAVLink 2 frame) is to be accepted, else why not:
        "bad signature", "replay" (not newer than its stream's last), "old" (a new stream more
        than a minute behind)."""
        if not is_signed(frame) or len(frame) < 12 + SIGNATURE_LEN:
            return "not signed"
        if not hmac.compare_digest(signature(self.key, bytes(frame[:-6])), bytes(frame[-6:])):
            return "bad signature"
        link_id = frame[-13]
        ts = int.from_bytes(frame[-12:-6], "little")
        stream = (link_id, frame[5], frame[6])          # link id, system id, component id
        self.timestamp = max(self.timestamp, now_ts if now_ts is not None else now_timestamp())
        last = self.streams.get(stream)
        if last is not None:
            if ts <= last:
                return "replay"
        elif ts + NEW_STREAM_SLACK < self.timestamp:
            return "old"
        self.streams[stream] = ts
        self.streams.move_to_end(stream)
        while len(self.streams) > self.max_streams:
            self.streams.popitem(last=False)
        self.timestamp = max(self.timestamp, ts)
        return None
