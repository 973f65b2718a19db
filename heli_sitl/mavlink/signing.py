"""MAVLink 2 message signing as the protocol specifies it (mavlink.io, "Message Signing").

A signed frame sets bit 0 of the incompatibility flags and carries 13 more bytes after its checksum:
the link id (1 byte), a timestamp (6 bytes, little-endian, 10 us units since 2015-01-01 GMT) and
the first 6 bytes of SHA-256 over the secret key, the frame and those 7 bytes.

:class:`Signing` is one system's signing state, shared by every peer it talks to over one link:

- its own clock: the wall clock in the protocol's units, never behind the last timestamp it sent or
  accepted (so a restart, which reads the wall clock again, never repeats one);
- a frame is accepted only when its signature is good, and then only when its timestamp is later
  than the last accepted one of the same stream, the (link id, system id, component id) of the
  signature and the header, whatever address it came from; the first frame of a stream is accepted
  only when its timestamp is at most one minute behind this system's clock;
- only a frame whose signature is good moves a stream's timestamp or this clock (a forged frame
  with a far future timestamp cannot lock a stream).
"""

from __future__ import annotations

import hashlib
import hmac
import time
from collections.abc import Callable

import numpy as np

from heli_sitl.mavlink.dialect import CRC_EXTRAS
from heli_sitl.mavlink.framing import SIGNATURE_LEN, crc_x25

EPOCH_2015 = 1420070400  # the protocol's epoch [s of Unix time]
UNITS_PER_S = 100_000  # 10 us
NEW_STREAM_WINDOW = 60 * UNITS_PER_S  # a new stream's first timestamp: at most a minute behind our clock
KEY_LEN = 32


def wall_timestamp(now: float | None = None) -> int:
    """The wall clock (Unix time, default now) in the protocol's units."""
    return int(((time.time() if now is None else now) - EPOCH_2015) * UNITS_PER_S)


class Signing:
    """One system's signing: its secret key, link id, clock and the streams it has accepted."""

    def __init__(self, key: bytes, link_id: int = 0, clock: Callable[[], float] = time.time) -> None:
        if len(key) != KEY_LEN:
            raise ValueError("the MAVLink 2 signing key must be 32 bytes (64 hex digits)")
        self.key = bytes(key)
        self.link_id = link_id & 0xFF
        self._clock = clock
        self.timestamp = wall_timestamp(clock())  # the next timestamp is at least this
        self.streams: dict[tuple[int, int, int], int] = {}  # (link, system, component) -> last accepted

    def now(self) -> int:
        """This system's clock: the wall clock, or later when a timestamp sent or accepted was."""
        return max(self.timestamp, wall_timestamp(self._clock()))

    def sign(self, frame: bytes) -> bytes:
        """The signed form of one unsigned MAVLink 2 frame (the flag set, the checksum redone)."""
        if frame[0] != 0xFD or frame[2] & 1:
            raise ValueError("only an unsigned MAVLink 2 frame can be signed")
        head = bytearray(frame[:-2])
        head[2] |= 1
        msg_id = head[7] | head[8] << 8 | head[9] << 16
        crc = crc_x25(np.frombuffer(bytes(head), dtype=np.uint8), 1, len(head), int(CRC_EXTRAS[msg_id]))
        head += bytes((crc & 0xFF, crc >> 8))
        ts = self.now()
        self.timestamp = ts + 1
        head += bytes((self.link_id,)) + ts.to_bytes(6, "little")
        return bytes(head) + hashlib.sha256(self.key + head).digest()[:6]

    def check(self, frame: bytes) -> str:
        """Why a received MAVLink frame is not accepted ("" when it is; then its stream moves on)."""
        if len(frame) < 12 + SIGNATURE_LEN or frame[0] != 0xFD or not frame[2] & 1:
            return "unsigned"
        if not hmac.compare_digest(hashlib.sha256(self.key + frame[:-6]).digest()[:6], frame[-6:]):
            return "bad signature"
        ts = int.from_bytes(frame[-12:-6], "little")
        stream = (frame[-13], frame[5], frame[6])
        last = self.streams.get(stream)
        if last is not None and ts <= last:
            return "replayed (timestamp not after the stream's last)"
        if last is None and ts + NEW_STREAM_WINDOW < self.now():
            return "timestamp more than a minute behind the vehicle's clock"
        self.streams[stream] = ts
        if ts >= self.timestamp:
            self.timestamp = ts + 1
        return ""
