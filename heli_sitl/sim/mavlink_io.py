"""MAVLink 2 helpers of the SITL link: the ``common`` dialect, message encoding, the telemetry log.

Importing this module selects MAVLink 2 and the ``common`` dialect for pymavlink (it otherwise
loads the much larger ``all`` dialect).
"""

from __future__ import annotations

import os

os.environ["MAVLINK20"] = "1"
os.environ.setdefault("MAVLINK_DIALECT", "common")

import socket
import struct
from pathlib import Path
from typing import BinaryIO

from pymavlink.dialects.v20 import common as mavlink
from pymavlink.dialects.v20.common import mcrf4xx

# HIL_SENSOR_UPDATED_FLAGS
ACCEL_BITS = (
    mavlink.HIL_SENSOR_UPDATED_XACC | mavlink.HIL_SENSOR_UPDATED_YACC | mavlink.HIL_SENSOR_UPDATED_ZACC
)
GYRO_BITS = (
    mavlink.HIL_SENSOR_UPDATED_XGYRO | mavlink.HIL_SENSOR_UPDATED_YGYRO | mavlink.HIL_SENSOR_UPDATED_ZGYRO
)
MAG_BITS = mavlink.HIL_SENSOR_UPDATED_XMAG | mavlink.HIL_SENSOR_UPDATED_YMAG | mavlink.HIL_SENSOR_UPDATED_ZMAG
BARO_BITS = (
    mavlink.HIL_SENSOR_UPDATED_ABS_PRESSURE
    | mavlink.HIL_SENSOR_UPDATED_PRESSURE_ALT
    | mavlink.HIL_SENSOR_UPDATED_TEMPERATURE
)
ARMED = mavlink.MAV_MODE_FLAG_SAFETY_ARMED

MSG_HIL_SENSOR = mavlink.MAVLINK_MSG_ID_HIL_SENSOR
MSG_HIL_GPS = mavlink.MAVLINK_MSG_ID_HIL_GPS
MSG_HIL_STATE_QUATERNION = mavlink.MAVLINK_MSG_ID_HIL_STATE_QUATERNION
MSG_HIL_ACTUATOR_CONTROLS = mavlink.MAVLINK_MSG_ID_HIL_ACTUATOR_CONTROLS


def link(sysid: int, compid: int) -> mavlink.MAVLink:
    """A MAVLink 2 encoder/decoder that tolerates garbage (bad bytes become BAD_DATA messages)."""
    m = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=compid)
    m.robust_parsing = True
    return m


# --- the hot path: framing of the lockstep messages, byte-identical to pymavlink's --------------------
_crc16 = mcrf4xx  # CRC-16/MCRF4XX, MAVLink's X.25 checksum
_HDR = struct.Struct("<BBBBBBBHB")
_CRC = struct.Struct("<H")
_SENSOR = mavlink.MAVLink_hil_sensor_message
_ACT = mavlink.MAVLink_hil_actuator_controls_message
_SENSOR_PAYLOAD = struct.Struct(_SENSOR.unpacker.format)
_ACT_PAYLOAD = struct.Struct(_ACT.unpacker.format)
_STATE = mavlink.MAVLink_hil_state_quaternion_message
_STATE_PAYLOAD = struct.Struct(_STATE.unpacker.format)
_ACT_TAIL = bytes([MSG_HIL_ACTUATOR_CONTROLS & 0xFF, (MSG_HIL_ACTUATOR_CONTROLS >> 8) & 0xFF, 0])


def kernel_timeout(sock: socket.socket, seconds: float) -> None:
    """Blocking socket whose receive and send give up after ``seconds`` (the kernel's timers).

    A Python socket timeout polls before every call: two system calls per message instead of one.
    With this, a receive that times out raises ``BlockingIOError``.
    """
    sock.settimeout(None)
    sec = int(seconds)
    tv = struct.pack("ll", sec, round((seconds - sec) * 1e6))
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVTIMEO, tv)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_SNDTIMEO, tv)


def frame_v2(seq: int, sysid: int, compid: int, msg_id: int, crc_extra: int, payload: bytes) -> bytes:
    """One unsigned MAVLink 2 frame of ``payload`` (its trailing zero bytes stripped, one kept, as
    pymavlink does): header, payload, X.25 checksum with the message's CRC extra."""
    n = len(payload)
    while n > 1 and payload[n - 1] == 0:
        n -= 1
    head = _HDR.pack(0xFD, n, 0, 0, seq, sysid, compid, msg_id & 0xFFFF, msg_id >> 16)
    body = head + payload[:n]
    return body + _CRC.pack(_crc16(body[1:] + bytes([crc_extra])))


def pack_frame(mav: mavlink.MAVLink, msg_id: int, crc_extra: int, payload: bytes) -> bytes:
    """:func:`frame_v2` with ``mav``'s sequence number and ids; advances ``mav.seq``."""
    buf = frame_v2(mav.seq, mav.srcSystem, mav.srcComponent, msg_id, crc_extra, payload)
    mav.seq = (mav.seq + 1) & 0xFF
    return buf


def pack(mav: mavlink.MAVLink, msg: mavlink.MAVLink_message) -> bytes:
    """A pymavlink message packed with ``mav``, advancing its sequence number."""
    buf = msg.pack(mav)
    mav.seq = (mav.seq + 1) & 0xFF
    return buf


def pack_hil_sensor(
    mav: mavlink.MAVLink, time_usec: int, values: tuple[float, ...], fields: int, sid: int = 0
) -> bytes:
    """HIL_SENSOR: ``values`` = xacc..temperature (13 floats, the message's field order)."""
    return pack_frame(
        mav, MSG_HIL_SENSOR, _SENSOR.crc_extra, _SENSOR_PAYLOAD.pack(time_usec, *values, fields, sid)
    )


def pack_hil_actuator_controls(
    mav: mavlink.MAVLink, time_usec: int, controls: list[float], mode: int, flags: int = 0
) -> bytes:
    """HIL_ACTUATOR_CONTROLS with 16 controls."""
    return pack_frame(
        mav, MSG_HIL_ACTUATOR_CONTROLS, _ACT.crc_extra, _ACT_PAYLOAD.pack(time_usec, flags, *controls, mode)
    )


_RPM = mavlink.MAVLink_raw_rpm_message
_RPM_PAYLOAD = struct.Struct(_RPM.unpacker.format)


def pack_raw_rpm(mav: mavlink.MAVLink, index: int, frequency: float) -> bytes:
    """RAW_RPM: rotation rate ``frequency`` [rpm] of sensor ``index``."""
    return pack_frame(mav, _RPM.id, _RPM.crc_extra, _RPM_PAYLOAD.pack(frequency, index))


def pack_hil_state_quaternion(mav: mavlink.MAVLink, time_usec: int, fields: tuple) -> bytes:
    """HIL_STATE_QUATERNION: ``fields`` = attitude_quaternion (4), rollspeed .. zacc (14 values),
    in the message's field order and types (integers where the message has them)."""
    return pack_frame(
        mav,
        mavlink.MAVLINK_MSG_ID_HIL_STATE_QUATERNION,
        _STATE.crc_extra,
        _STATE_PAYLOAD.pack(time_usec, *fields),
    )


class ActuatorFrame:
    """A decoded HIL_ACTUATOR_CONTROLS (the attributes the SITL reads, as pymavlink's message)."""

    __slots__ = ("_buf", "controls", "flags", "mode", "time_usec")

    def __init__(self, buf: bytes, values: tuple) -> None:
        self._buf = buf
        self.time_usec = values[0]
        self.flags = values[1]
        self.controls = values[2:18]
        self.mode = values[18]

    def get_msgId(self) -> int:
        return MSG_HIL_ACTUATOR_CONTROLS

    def get_msgbuf(self) -> bytes:
        return self._buf


def decode_actuator_frame(data: bytes) -> ActuatorFrame | None:
    """``data`` decoded if it is exactly one valid unsigned MAVLink 2 HIL_ACTUATOR_CONTROLS frame."""
    n = len(data)
    if n < 12 or data[0] != 0xFD or data[2] != 0 or n != data[1] + 12 or data[7:10] != _ACT_TAIL:
        return None
    if _crc16(data[1:-2] + bytes([_ACT.crc_extra])) != _CRC.unpack_from(data, n - 2)[0]:
        return None
    payload = data[10:-2]
    if len(payload) > _ACT_PAYLOAD.size:
        return None
    payload = payload + bytes(_ACT_PAYLOAD.size - len(payload))
    return ActuatorFrame(data, _ACT_PAYLOAD.unpack(payload))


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
            "crc_extra": cls.crc_extra,
            "assign": staticmethod(namespace["assign"]),
            "unpacker": struct.Struct(cls.unpacker.format),
        },
    )


_CRC_EXTRA = {i: c.crc_extra for i, c in mavlink.mavlink_map.items()}


class StreamDecoder:
    """MAVLink 2 from a byte stream, the frequent messages decoded directly (``fast_ids``).

    The SITL link carries HIL_SENSOR 250 times a simulated second; pymavlink's per-byte parser
    costs about 10 us a message, this path about 2 us. Whole unsigned frames of ``fast_ids`` with a
    good checksum become :class:`FastMessage` objects with pymavlink's field names and values;
    every other frame with a good checksum (signed, other ids) and MAVLink 1 go to the pymavlink
    parser ``mav``. Bytes outside a frame, unknown ids and bad checksums are skipped one byte at a
    time (``bad`` counts them), so garbage never swallows the frames after it. A frame split
    across chunks waits for its rest.
    """

    def __init__(self, mav: mavlink.MAVLink, fast_ids: tuple[int, ...]) -> None:
        self.mav = mav
        self._fast = {i: _fast_class(mavlink.mavlink_map[i]) for i in fast_ids}
        self._rest = b""
        self.bad = 0

    def feed(self, data: bytes) -> list:
        """The messages completed by ``data``, in stream order."""
        buf = self._rest + data if self._rest else data
        n = len(buf)
        out: list = []
        i = 0
        fast = self._fast
        while i < n:
            magic = buf[i]
            if magic == 0xFD:
                if n - i < 12:
                    break
                incompat = buf[i + 2]
                length = buf[i + 1]
                total = 12 + length + (13 if incompat & 1 else 0)
                if n - i < total:
                    break
                msg_id = buf[i + 7] | buf[i + 8] << 8 | buf[i + 9] << 16
                cls = fast.get(msg_id)
                extra = cls.crc_extra if cls is not None else _CRC_EXTRA.get(msg_id)
                end = i + 10 + length
                if (
                    extra is None
                    or incompat & ~1
                    or _crc16(buf[i + 1 : end] + bytes([extra])) != buf[end] | buf[end + 1] << 8
                ):
                    self.bad += 1  # not a frame: resynchronise at the next byte
                    i += 1
                    continue
                frame = buf[i : i + total]
                if cls is None or incompat:
                    self._slow(frame, out)
                else:
                    out.append(_decode_fast(cls, frame))
                i += total
            elif magic == 0xFE:  # MAVLink 1: checked the same way, decoded by pymavlink
                if n - i < 8 or n - i < 8 + buf[i + 1]:
                    break
                end = i + 6 + buf[i + 1]
                extra = _CRC_EXTRA.get(buf[i + 5])
                if extra is None or _crc16(buf[i + 1 : end] + bytes([extra])) != buf[end] | buf[end + 1] << 8:
                    self.bad += 1
                    i += 1
                    continue
                self._slow(buf[i : end + 2], out)
                i = end + 2
            else:
                self.bad += 1
                i += 1
        self._rest = buf[i:] if i < n else b""
        return out

    def _slow(self, frame: bytes, out: list) -> None:
        try:
            msgs = self.mav.parse_buffer(frame)
        except Exception:  # pymavlink raises on some malformed frames even when robust
            msgs = None
        if self.mav.buf_len():  # a frame pymavlink rejected: start its parser clean
            self.mav.buf = bytearray()
            self.mav.buf_index = 0
        for m in msgs or ():
            if m.get_msgId() < 0:
                self.bad += 1
            else:
                out.append(m)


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


class TlogWriter:
    """A telemetry log as pymavlink writes it: each message prefixed by a big-endian uint64 time [us].

    The time is ``base_us`` plus the simulated time, so the log replays at simulated speed and
    its times are the SITL's clock.
    """

    def __init__(self, path: str | Path, base_us: int) -> None:
        self.path = Path(path)
        self._fh: BinaryIO = open(self.path, "wb")
        self.base_us = int(base_us)
        self._pack = struct.Struct(">Q").pack

    def write(self, t_us: int, buf: bytes) -> None:
        self._fh.write(self._pack(self.base_us + t_us))
        self._fh.write(buf)

    def close(self) -> None:
        if not self._fh.closed:
            self._fh.close()


class SimClient:
    """A minimal autopilot-side client of the SITL link: frames in, actuator messages out.

    Used by tests, benchmarks and tools; an autopilot has its own link code.
    """

    def __init__(
        self,
        host: str = "127.0.0.1",
        port: int = 4560,
        timeout: float = 10.0,
        sysid: int = 255,
        compid: int = 1,
    ) -> None:
        import socket
        import time

        deadline = time.monotonic() + timeout
        while True:
            try:
                self.sock = socket.create_connection((host, port), timeout=timeout)
                break
            except OSError:
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.05)
        self.sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self.sock.settimeout(timeout)
        self.timeout = timeout
        self.mav = link(sysid, compid)
        self._queue: list = []
        self.closed = False
        self.last_sensor = None  # the last HIL_SENSOR received

    def recv(self) -> list:
        """The messages of the next chunk received (waits up to the timeout); [] when closed."""
        if self._queue:
            out, self._queue = self._queue, []
            return out
        data = self.sock.recv(65536)
        if not data:
            self.closed = True
            return []
        return [m for m in (self.mav.parse_buffer(data) or []) if m.get_msgId() >= 0]

    def frame(self) -> tuple[list, object]:
        """Messages up to and including the next HIL_SENSOR: (others, hil_sensor)."""
        others: list = []
        while True:
            msgs = self.recv()
            if not msgs and self.closed:
                raise ConnectionError("the SITL closed the connection")
            for i, m in enumerate(msgs):
                if m.get_msgId() == MSG_HIL_SENSOR:
                    self._queue = msgs[i + 1 :] + self._queue
                    self.last_sensor = m
                    return others, m
                others.append(m)

    def controls_message(
        self,
        time_usec: int,
        u: tuple[float, float, float, float] | list[float],
        run: bool,
        armed: bool = True,
    ) -> bytes:
        c = [float(v) for v in u] + [1.0 if run else 0.0] + [0.0] * 11
        return pack_hil_actuator_controls(self.mav, time_usec, c, ARMED if armed else 0)

    def send_controls(
        self,
        time_usec: int,
        u: tuple[float, float, float, float] | list[float],
        run: bool,
        armed: bool = True,
    ) -> None:
        self.sock.sendall(self.controls_message(time_usec, u, run, armed))

    def command_long(self, command: int, *params: float, target: int = 1) -> None:
        p = [float(v) for v in params] + [0.0] * (7 - len(params))
        self.sock.sendall(pack(self.mav, self.mav.command_long_encode(target, 0, command, 0, *p)))

    def close(self) -> None:
        self.sock.close()
