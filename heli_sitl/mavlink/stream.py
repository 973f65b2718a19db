"""The checked stream decoder: MAVLink frames out of a byte stream, garbage skipped and counted.

:func:`scan` (compiled) is the one splitter: at each position it takes a whole frame of a known
message id whose checksum is good (MAVLink 2, signed or not, and MAVLink 1), and otherwise skips
one byte (counted as bad), so garbage never swallows the frames after it; a frame cut at the end
of the data waits for its rest. The SITL calls it from its compiled lockstep loop;
:class:`StreamDecoder` is the same splitter for Python callers, with the frequent messages
(``fast_ids``) decoded directly into light objects that carry pymavlink's field names and values,
and every other frame decoded by pymavlink (which also checks signatures where signing is set up).
"""

from __future__ import annotations

import struct
from typing import Any

import numpy as np

from heli_sitl.compiled import kernel
from heli_sitl.mavlink.dialect import CRC_EXTRAS, mavlink
from heli_sitl.mavlink.framing import FRAME_OVERHEAD, SIGNATURE_LEN, crc_x25


@kernel
def scan(
    buf: np.ndarray, start: int, end: int, extras: np.ndarray, frames: np.ndarray
) -> tuple[int, int, int]:
    """The checked frames of ``buf[start:end]`` into ``frames`` (rows of start, length), at most as
    many as it has rows; returns (frames found, where to continue, bytes skipped as bad).

    ``extras``: the CRC extra of each message id, -1 for unknown ids (``dialect.CRC_EXTRAS``).
    """
    i = start
    count = 0
    bad = 0
    cap = frames.shape[0]
    n_ids = extras.shape[0]
    while i < end and count < cap:
        magic = buf[i]
        if magic == 0xFD:
            if end - i < FRAME_OVERHEAD:
                break
            length = np.int64(buf[i + 1])
            incompat = buf[i + 2]
            total = FRAME_OVERHEAD + length + (SIGNATURE_LEN if incompat & 1 else 0)
            if end - i < total:
                break
            msg_id = np.int64(buf[i + 7]) | (np.int64(buf[i + 8]) << 8) | (np.int64(buf[i + 9]) << 16)
            extra = extras[msg_id] if msg_id < n_ids else -1
            e = i + 10 + length
            if (
                extra < 0
                or incompat & 0xFE
                or crc_x25(buf, i + 1, e, extra) != (np.int64(buf[e]) | (np.int64(buf[e + 1]) << 8))
            ):
                bad += 1  # not a frame: resynchronise at the next byte
                i += 1
                continue
            frames[count, 0] = i
            frames[count, 1] = total
            count += 1
            i += total
        elif magic == 0xFE:  # MAVLink 1
            if end - i < 8 or end - i < 8 + np.int64(buf[i + 1]):
                break
            e = i + 6 + np.int64(buf[i + 1])
            extra = extras[buf[i + 5]]
            if extra < 0 or crc_x25(buf, i + 1, e, extra) != (np.int64(buf[e]) | (np.int64(buf[e + 1]) << 8)):
                bad += 1
                i += 1
                continue
            frames[count, 0] = i
            frames[count, 1] = e + 2 - i
            count += 1
            i = e + 2
        else:
            bad += 1
            i += 1
    return count, i, bad


def split(buf: bytes, frames: np.ndarray) -> tuple[list[bytes], int, int]:
    """The whole checked frames of ``buf`` (:func:`scan` over all of it; ``frames``: its scratch
    rows), where the rest begins (a frame cut short at the end waits there), and the bytes skipped."""
    arr = np.frombuffer(buf, dtype=np.uint8)
    n = len(buf)
    out: list[bytes] = []
    i = bad = 0
    while True:
        count, i, skipped = scan(arr, i, n, CRC_EXTRAS, frames)
        bad += skipped
        for k in range(count):
            s = int(frames[k, 0])
            out.append(buf[s : s + int(frames[k, 1])])
        if count < frames.shape[0]:
            return out, i, bad


def decode_frame(mav: mavlink.MAVLink, frame: bytes) -> Any | None:
    """One checked frame decoded by pymavlink (``mav``: its parser state and signing set-up); None
    when pymavlink rejects it (e.g. a bad signature)."""
    try:
        msgs = mav.parse_buffer(frame)
    except Exception:  # pymavlink raises on some malformed frames even when robust
        msgs = None
    if mav.buf_len():  # a frame pymavlink rejected: start its parser clean
        mav.buf = bytearray()
        mav.buf_index = 0
    for m in msgs or ():
        if m.get_msgId() >= 0:
            return m
    return None


class FastMessage:
    """A message decoded by :class:`StreamDecoder`: the fields as pymavlink's attributes."""

    __slots__ = ("_buf",)
    msg_id = -1
    msg_name = ""

    def get_msgId(self) -> int:
        return self.msg_id

    def get_type(self) -> str:
        return self.msg_name

    def get_msgbuf(self) -> bytes:
        return self._buf


def _fast_class(cls: type) -> type:
    """A light class of pymavlink message class ``cls`` (fields in pymavlink's wire order).

    Its ``assign(m, values)`` sets the fields from the unpacked payload in one statement (arrays
    as lists, as pymavlink gives them).
    """
    names = tuple(cls.ordered_fieldnames)
    targets, sources, k = [], [], 0
    for name, count in zip(names, cls.array_lengths, strict=True):
        targets.append(f"m.{name}")
        sources.append(f"list(v[{k}:{k + count}])" if count else f"v[{k}]")
        k += count or 1
    namespace: dict = {}
    exec(f"def assign(m, v):\n    {', '.join(targets)} = {', '.join(sources)}\n", namespace)
    return type(
        f"Fast{cls.msgname.title().replace('_', '')}",
        (FastMessage,),
        {
            "__slots__": names,
            "msg_id": cls.id,
            "msg_name": cls.msgname,
            "assign": staticmethod(namespace["assign"]),
            "unpacker": struct.Struct(cls.unpacker.format),
        },
    )


class StreamDecoder:
    """MAVLink from a byte stream (:func:`scan`), the frequent messages decoded directly.

    The SITL link carries HIL_SENSOR 250 times a simulated second; pymavlink's per-byte parser
    costs about 10 us a message, this path about 2 us. Unsigned MAVLink 2 frames of ``fast_ids``
    become :class:`FastMessage` objects with pymavlink's field names and values; every other
    checked frame goes to pymavlink (``decode_frame``). ``bad`` counts the bytes skipped.
    """

    def __init__(self, mav: mavlink.MAVLink, fast_ids: tuple[int, ...]) -> None:
        self.mav = mav
        self._fast = {i: _fast_class(mavlink.mavlink_map[i]) for i in fast_ids}
        self._rest = b""
        self._frames = np.zeros((64, 2), dtype=np.int64)
        self.bad = 0

    def feed(self, data: bytes) -> list:
        """The messages completed by ``data``, in stream order."""
        buf = self._rest + data if self._rest else data
        n = len(buf)
        out: list = []
        fast = self._fast
        frames, i, bad = split(buf, self._frames)
        self.bad += bad
        for frame in frames:
            cls = fast.get(frame[7] | frame[8] << 8 | frame[9] << 16) if frame[0] == 0xFD else None
            if cls is None or frame[2]:
                m = decode_frame(self.mav, frame)
                if m is None:
                    self.bad += 1
                else:
                    out.append(m)
            else:
                out.append(_decode_fast(cls, frame))
        self._rest = buf[i:] if i < n else b""
        return out


def _decode_fast(cls: type, frame: bytes) -> FastMessage:
    """A :class:`FastMessage` from one whole checked frame (MAVLink 2 trims trailing zeros)."""
    size = cls.unpacker.size
    payload = frame[10:-2]
    if len(payload) < size:
        payload = payload + bytes(size - len(payload))
    m = cls.__new__(cls)
    m._buf = frame
    cls.assign(m, cls.unpacker.unpack_from(payload))
    return m


def _load() -> None:
    """Load the splitter's compiled code now (from numba's cache, else compiling): a client's first
    frames must not wait for it, or the SITL freewheels ahead of its first answer."""
    received = np.frombuffer(bytes(FRAME_OVERHEAD), dtype=np.uint8)  # read-only, as received bytes
    scan(received, 0, 0, CRC_EXTRAS, np.zeros((1, 2), dtype=np.int64))


_load()
