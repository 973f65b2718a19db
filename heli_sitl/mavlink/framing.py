"""MAVLink 2 framing: the one routine that frames a payload, and the byte-level field writers.

An unsigned MAVLink 2 frame is

    0xFD, len, incompat 0, compat 0, seq, sysid, compid, msgid (3 bytes LE), payload[len], crc (LE)

where the payload is the message's fields in wire order (little-endian, largest types first),
with its trailing zero bytes stripped (at least one byte kept), and the checksum is
CRC-16/MCRF4XX (the X.25 CRC: polynomial 0x1021 reflected, initial 0xFFFF, no final XOR) over the
frame after the magic byte, followed by the message's ``crc_extra`` byte. Byte-identical to
pymavlink's encoder on an unsigned link (tests/test_mavlink.py).

The compiled writers put fields at byte offsets of a ``uint8`` array (floats through a ``float32``
scratch array and its ``uint32`` view: rounded to nearest, as C's cast and ``struct.pack`` do);
:func:`finish_frame` frames what they wrote. From Python, :func:`frame_v2` frames a payload given
as bytes and :func:`pack` any message object of the dialect, both through :func:`finish_frame`;
:class:`Framer` frames a message type from its field values. Every field packed from Python is held
to its wire type's range by :class:`FieldGuard` (rounded, saturated, or refused with FieldError).
A sender is anything with ``seq``, ``srcSystem`` and ``srcComponent`` (a :class:`Sender`, or a
pymavlink ``MAVLink`` object); packing advances its ``seq``.
"""

from __future__ import annotations

import inspect
import math
import struct
from typing import Any

import numpy as np

from heli_sitl.compiled import kernel
from heli_sitl.mavlink.dialect import mavlink

HEADER_LEN = 10  # magic .. msgid
FRAME_OVERHEAD = 12  # header and checksum
SIGNATURE_LEN = 13
MAX_FRAME = FRAME_OVERHEAD + 255 + SIGNATURE_LEN


@kernel
def crc_x25(buf: np.ndarray, start: int, end: int, crc_extra: int) -> int:
    """CRC-16/MCRF4XX of ``buf[start:end]`` followed by the byte ``crc_extra``."""
    crc = 0xFFFF
    for i in range(start, end + 1):
        b = buf[i] if i < end else crc_extra
        tmp = (b ^ (crc & 0xFF)) & 0xFF
        tmp = (tmp ^ (tmp << 4)) & 0xFF
        crc = ((crc >> 8) ^ (tmp << 8) ^ (tmp << 3) ^ (tmp >> 4)) & 0xFFFF
    return crc


@kernel
def put_uint(buf: np.ndarray, off: int, value: int, nbytes: int) -> None:
    """An unsigned (or two's-complement signed) integer of ``nbytes`` bytes, little-endian."""
    v = np.uint64(np.int64(value))
    for k in range(nbytes):
        buf[off + k] = np.uint8((v >> np.uint64(8 * k)) & np.uint64(0xFF))


@kernel
def put_f32(buf: np.ndarray, off: int, value: float, scratch: np.ndarray) -> None:
    """``value`` as an IEEE-754 float32, little-endian (``scratch``: float32 array of one or more)."""
    scratch[0] = value
    bits = scratch.view(np.uint32)[0]
    buf[off] = bits & 0xFF
    buf[off + 1] = (bits >> 8) & 0xFF
    buf[off + 2] = (bits >> 16) & 0xFF
    buf[off + 3] = (bits >> 24) & 0xFF


@kernel
def get_f32(data: np.ndarray, off: int, scratch: np.ndarray) -> float:
    """The little-endian float32 at ``data[off:off+4]``, as float64."""
    bits = scratch.view(np.uint32)
    bits[0] = (
        np.uint32(data[off])
        | (np.uint32(data[off + 1]) << 8)
        | (np.uint32(data[off + 2]) << 16)
        | (np.uint32(data[off + 3]) << 24)
    )
    return float(scratch[0])


@kernel
def get_int(data: np.ndarray, off: int, nbytes: int) -> int:
    """The little-endian integer at ``data[off:off+nbytes]`` as a signed 64-bit integer (an unsigned
    64-bit value beyond 2^63 comes out negative)."""
    v = np.int64(0)
    for k in range(nbytes):
        v |= np.int64(data[off + k]) << (8 * k)
    return v


@kernel
def finish_frame(
    buf: np.ndarray,
    off: int,
    payload_len: int,
    msg_id: int,
    crc_extra: int,
    seq: int,
    sysid: int,
    compid: int,
) -> int:
    """Frame the payload already written at ``buf[off + 10 : off + 10 + payload_len]``; returns the
    frame's length. Trailing zero bytes of the payload are stripped as pymavlink does."""
    n = payload_len
    while n > 1 and buf[off + HEADER_LEN + n - 1] == 0:
        n -= 1
    buf[off] = 0xFD
    buf[off + 1] = n
    buf[off + 2] = 0
    buf[off + 3] = 0
    buf[off + 4] = seq & 0xFF
    buf[off + 5] = sysid & 0xFF
    buf[off + 6] = compid & 0xFF
    buf[off + 7] = msg_id & 0xFF
    buf[off + 8] = (msg_id >> 8) & 0xFF
    buf[off + 9] = (msg_id >> 16) & 0xFF
    end = off + HEADER_LEN + n
    crc = crc_x25(buf, off + 1, end, crc_extra)
    buf[end] = crc & 0xFF
    buf[end + 1] = crc >> 8
    return n + FRAME_OVERHEAD


class Sender:
    """The sending side of a link: system and component id, and the sequence number of the next
    frame (the attribute names of pymavlink's ``MAVLink``, so either can be passed)."""

    __slots__ = ("seq", "srcComponent", "srcSystem")

    def __init__(self, sysid: int, compid: int, seq: int = 0) -> None:
        self.srcSystem = sysid
        self.srcComponent = compid
        self.seq = seq


def frame_v2(seq: int, sysid: int, compid: int, msg_id: int, crc_extra: int, payload: bytes) -> bytes:
    """One unsigned MAVLink 2 frame of ``payload`` (:func:`finish_frame`)."""
    n = len(payload)
    buf = np.zeros(n + FRAME_OVERHEAD, dtype=np.uint8)
    buf[HEADER_LEN : HEADER_LEN + n] = np.frombuffer(payload, dtype=np.uint8)
    size = finish_frame(buf, 0, n, msg_id, crc_extra, seq, sysid, compid)
    return buf[:size].tobytes()


def pack_frame(sender: Any, msg_id: int, crc_extra: int, payload: bytes) -> bytes:
    """:func:`frame_v2` with ``sender``'s sequence number and ids; advances ``sender.seq``."""
    buf = frame_v2(sender.seq, sender.srcSystem, sender.srcComponent, msg_id, crc_extra, payload)
    sender.seq = (sender.seq + 1) & 0xFF
    return buf


# ------------------------------------------------------------------------------------------------------
# the range guard of every field packed from Python
# ------------------------------------------------------------------------------------------------------
F32_MAX = 3.4028234663852886e38  # the largest finite float32
_INT_RANGES = {
    "int8_t": (-(2**7), 2**7 - 1), "uint8_t": (0, 2**8 - 1),
    "int16_t": (-(2**15), 2**15 - 1), "uint16_t": (0, 2**16 - 1),
    "int32_t": (-(2**31), 2**31 - 1), "uint32_t": (0, 2**32 - 1),
    "int64_t": (-(2**63), 2**63 - 1), "uint64_t": (0, 2**64 - 1),
}  # fmt: skip


class FieldError(ValueError):
    """A value no wire field of its type can carry (NaN or an infinity in an integer field): the
    message is refused rather than sent wrong."""


class FieldGuard:
    """Each wire field of one message type held to its type's range, in one place for every packer.

    Integer fields: a float is rounded (half to even, as ``round``), a value beyond the type's range
    saturates at its end, NaN and infinities raise :class:`FieldError` (no integer stands for them).
    ``float`` fields: a finite value beyond float32 saturates at +-3.4e38 (``struct`` refuses it);
    NaN and infinities travel as they are. ``double`` and ``char`` fields pass as they are (``char``
    arrays are cut to their length by the packing).
    """

    def __init__(self, cls: type[mavlink.MAVLink_message]) -> None:
        self.name = cls.msgname
        types = dict(zip(cls.fieldnames, cls.fieldtypes, strict=True))
        ints, floats = [], []
        k = 0
        for name, count in zip(cls.ordered_fieldnames, cls.array_lengths, strict=True):
            t = types[name]
            slots = 1 if (count == 0 or t == "char") else count
            for j in range(slots):
                label = name if slots == 1 else f"{name}[{j}]"
                if t in _INT_RANGES:
                    ints.append((k + j, label, *_INT_RANGES[t]))
                elif t == "float":
                    floats.append(k + j)
            k += slots
        self._ints = tuple(ints)
        self._floats = tuple(floats)

    def apply(self, values: list) -> list:
        """``values`` (the payload's slots in wire order, arrays flattened) guarded in place."""
        for i, label, lo, hi in self._ints:
            v = values[i]
            if v.__class__ is not int:
                if v != v or v in (math.inf, -math.inf):
                    raise FieldError(f"{self.name}.{label} = {v}: not a number its integer field can carry")
                v = round(v)
            values[i] = lo if v < lo else hi if v > hi else v
        for i in self._floats:
            v = values[i]
            if v > F32_MAX and v != math.inf:
                values[i] = F32_MAX
            elif v < -F32_MAX and v != -math.inf:
                values[i] = -F32_MAX
        return values


_GUARDS: dict[int, FieldGuard] = {}


def guard_of(cls: type[mavlink.MAVLink_message]) -> FieldGuard:
    """The :class:`FieldGuard` of a message class (made once)."""
    g = _GUARDS.get(cls.id)
    if g is None:
        g = _GUARDS[cls.id] = FieldGuard(cls)
    return g


def payload(msg: mavlink.MAVLink_message) -> bytes:
    """The wire payload of a message object of the dialect (its fields in wire order, untrimmed),
    every field range-guarded (:class:`FieldGuard`; FieldError when one cannot be carried)."""
    cls = type(msg)
    types = dict(zip(cls.fieldnames, cls.fieldtypes, strict=True))
    values: list = []
    for name, count in zip(cls.ordered_fieldnames, cls.array_lengths, strict=True):
        if types[name] == "char":
            raw = getattr(msg, f"_{name}_raw", None)
            v = raw if raw is not None else getattr(msg, name)
            values.append(v.encode() if isinstance(v, str) else bytes(v))
        elif count:
            values.extend(getattr(msg, name))
        else:
            values.append(getattr(msg, name))
    return cls.unpacker.pack(*guard_of(cls).apply(values))


def pack(sender: Any, msg: mavlink.MAVLink_message) -> bytes:
    """A message object of the dialect framed with ``sender``'s ids; advances ``sender.seq``."""
    cls = type(msg)  # (an instance's ``id`` may be a field: STATUSTEXT has one)
    return pack_frame(sender, cls.id, cls.crc_extra, payload(msg))


def frame_message(sender: Any, msg: mavlink.MAVLink_message) -> bytes:
    """:func:`pack` reading ``sender.seq`` without advancing it (as pymavlink's ``pack`` does)."""
    cls = type(msg)
    return frame_v2(sender.seq, sender.srcSystem, sender.srcComponent, cls.id, cls.crc_extra, payload(msg))


class Framer:
    """Packs messages of the pymavlink class ``cls`` from their field values (in the order of
    pymavlink's ``<name>_encode``) without making message objects: the bytes
    ``<name>_encode(...).pack(mav)`` gives on an unsigned link, every field range-guarded
    (:class:`FieldGuard`). The sender's sequence number is read, not advanced, as ``pack`` does.
    """

    def __init__(self, cls: type[mavlink.MAVLink_message]) -> None:
        self.cls = cls
        self.msg_id: int = cls.id
        self._crc_extra: int = cls.crc_extra
        self._payload = struct.Struct(cls.unpacker.format)
        self._guard = guard_of(cls)
        names = list(cls.fieldnames)
        # the extension fields' defaults, as the constructor supplies them when they are left out
        params = list(inspect.signature(cls.__init__).parameters.values())[1:]
        if [p.name for p in params] != names:
            raise ValueError(f"{cls.__name__}: constructor parameters differ from the fields")
        self._required = sum(p.default is inspect.Parameter.empty for p in params)
        self._defaults = tuple(p.default for p in params[self._required :])
        length = dict(zip(cls.ordered_fieldnames, cls.array_lengths, strict=True))
        types = dict(zip(cls.fieldnames, cls.fieldtypes, strict=True))
        self._order = tuple(names.index(n) for n in cls.ordered_fieldnames)
        self._arrays = tuple(length[names[i]] > 0 and types[names[i]] != "char" for i in self._order)
        # the fast case: wire order is the encode order and every field a scalar
        self._direct = self._order == tuple(range(len(names))) and not any(self._arrays)

    def pack(self, mav: Any, *fields: Any) -> bytes:
        """The frame of one message with ``fields``; omitted trailing extension fields take their
        defaults."""
        n = len(fields)
        if n < self._required:
            raise TypeError(f"{self.cls.__name__}: {self._required} fields needed, {n} given")
        if n < self._required + len(self._defaults):
            fields = fields + self._defaults[n - self._required :]
        if self._direct:
            args = list(fields)
        else:
            args = []
            for i, is_array in zip(self._order, self._arrays, strict=True):
                if is_array:
                    args.extend(fields[i])
                else:
                    args.append(fields[i])
        payload = self._payload.pack(*self._guard.apply(args))
        return frame_v2(mav.seq, mav.srcSystem, mav.srcComponent, self.msg_id, self._crc_extra, payload)

    def message(self, *fields: Any) -> mavlink.MAVLink_message:
        """The pymavlink message with ``fields``."""
        return self.cls(*fields)
