"""The hot codecs: the messages of every lockstep frame, packed and unpacked in compiled code.

Each ``*_pack`` writes one message's payload at ``buf[off + 10:]`` from its fields (the message's
types and units: integers where the message has integers) and frames it (``framing.finish_frame``),
returning the frame's length; ``hil_actuator_controls_unpack`` reads a checked frame. What the
fields mean for the SITL (units, rounding of physical values into integer fields) is decided by
the SITL's message builder (``heli_sitl.sim.messages``), not here. Byte-identical to pymavlink
(tests/test_mavlink.py). The ``pack_*`` functions are the same codecs for Python callers.
"""

from __future__ import annotations

import threading
from collections.abc import Sequence
from typing import Any

import numpy as np

from heli_sitl.compiled import kernel
from heli_sitl.mavlink.dialect import (
    MSG_HEARTBEAT,
    MSG_HIL_ACTUATOR_CONTROLS,
    MSG_HIL_GPS,
    MSG_HIL_SENSOR,
    MSG_HIL_STATE_QUATERNION,
    MSG_RAW_RPM,
    crc_extra,
)
from heli_sitl.mavlink.framing import HEADER_LEN, finish_frame, get_f32, get_int, put_f32, put_uint

HIL_SENSOR_EXTRA = crc_extra(MSG_HIL_SENSOR)
HIL_GPS_EXTRA = crc_extra(MSG_HIL_GPS)
HIL_STATE_QUATERNION_EXTRA = crc_extra(MSG_HIL_STATE_QUATERNION)
HIL_ACTUATOR_CONTROLS_EXTRA = crc_extra(MSG_HIL_ACTUATOR_CONTROLS)
RAW_RPM_EXTRA = crc_extra(MSG_RAW_RPM)
HEARTBEAT_EXTRA = crc_extra(MSG_HEARTBEAT)

F32_MAX_PACKABLE = 3.4028235677973366e38  # the smallest double that rounds to float32 infinity
HIL_ACTUATOR_CONTROLS_PAYLOAD = 81  # <QQ16fB: time_usec, flags, controls[16], mode


@kernel
def hil_sensor_pack(
    buf: np.ndarray,
    off: int,
    time_usec: int,
    values: np.ndarray,
    fields: int,
    sensor_id: int,
    seq: int,
    sysid: int,
    compid: int,
    scratch: np.ndarray,
) -> int:
    """HIL_SENSOR: ``values`` = xacc .. temperature (13, the message's order and units).

    A finite value beyond float32 (which pymavlink's ``struct.pack`` refuses) clips every value to
    +-3e38 (NaN stays NaN, infinities stay infinite).
    """
    clip = False
    for i in range(13):
        v = values[i]
        if abs(v) >= F32_MAX_PACKABLE and abs(v) != np.inf:
            clip = True
    p = off + HEADER_LEN
    put_uint(buf, p, time_usec, 8)
    for i in range(13):
        v = values[i]
        if clip:
            if v > 3e38:
                v = 3e38
            elif v < -3e38:
                v = -3e38
        put_f32(buf, p + 8 + 4 * i, v, scratch)
    put_uint(buf, p + 60, fields, 4)
    buf[p + 64] = sensor_id
    return finish_frame(buf, off, 65, MSG_HIL_SENSOR, HIL_SENSOR_EXTRA, seq, sysid, compid)


@kernel
def hil_gps_pack(
    buf: np.ndarray,
    off: int,
    time_usec: int,
    fix_type: int,
    lat: int,
    lon: int,
    alt: int,
    eph: int,
    epv: int,
    vel: int,
    vn: int,
    ve: int,
    vd: int,
    cog: int,
    satellites: int,
    gps_id: int,
    yaw: int,
    seq: int,
    sysid: int,
    compid: int,
) -> int:
    """HIL_GPS (wire order: time_usec, lat, lon, alt, eph, epv, vel, vn, ve, vd, cog, fix_type,
    satellites_visible, id, yaw)."""
    p = off + HEADER_LEN
    put_uint(buf, p, time_usec, 8)
    put_uint(buf, p + 8, lat, 4)
    put_uint(buf, p + 12, lon, 4)
    put_uint(buf, p + 16, alt, 4)
    put_uint(buf, p + 20, eph, 2)
    put_uint(buf, p + 22, epv, 2)
    put_uint(buf, p + 24, vel, 2)
    put_uint(buf, p + 26, vn, 2)
    put_uint(buf, p + 28, ve, 2)
    put_uint(buf, p + 30, vd, 2)
    put_uint(buf, p + 32, cog, 2)
    buf[p + 34] = fix_type
    buf[p + 35] = satellites & 0xFF
    buf[p + 36] = gps_id
    put_uint(buf, p + 37, yaw, 2)
    return finish_frame(buf, off, 39, MSG_HIL_GPS, HIL_GPS_EXTRA, seq, sysid, compid)


@kernel
def hil_state_quaternion_pack(
    buf: np.ndarray,
    off: int,
    time_usec: int,
    floats: np.ndarray,
    ints: np.ndarray,
    seq: int,
    sysid: int,
    compid: int,
    scratch: np.ndarray,
) -> int:
    """HIL_STATE_QUATERNION: ``floats`` = attitude quaternion (w, x, y, z), rollspeed, pitchspeed,
    yawspeed (7); ``ints`` = lat, lon, alt, vx, vy, vz, ind_airspeed, true_airspeed, xacc, yacc,
    zacc (11), the message's order, types and units."""
    p = off + HEADER_LEN
    put_uint(buf, p, time_usec, 8)
    for i in range(7):
        put_f32(buf, p + 8 + 4 * i, floats[i], scratch)
    for i in range(3):
        put_uint(buf, p + 36 + 4 * i, ints[i], 4)
    for i in range(8):
        put_uint(buf, p + 48 + 2 * i, ints[3 + i], 2)
    return finish_frame(
        buf, off, 64, MSG_HIL_STATE_QUATERNION, HIL_STATE_QUATERNION_EXTRA, seq, sysid, compid
    )


@kernel
def raw_rpm_pack(
    buf: np.ndarray, off: int, index: int, frequency: float, seq: int, sysid: int, compid: int, scratch
) -> int:
    """RAW_RPM: rotation rate ``frequency`` [rpm] of sensor ``index``."""
    p = off + HEADER_LEN
    put_f32(buf, p, frequency, scratch)
    buf[p + 4] = index
    return finish_frame(buf, off, 5, MSG_RAW_RPM, RAW_RPM_EXTRA, seq, sysid, compid)


@kernel
def heartbeat_pack(
    buf: np.ndarray,
    off: int,
    mav_type: int,
    autopilot: int,
    base_mode: int,
    custom_mode: int,
    system_status: int,
    seq: int,
    sysid: int,
    compid: int,
) -> int:
    """HEARTBEAT (wire order: custom_mode, type, autopilot, base_mode, system_status,
    mavlink_version 3)."""
    p = off + HEADER_LEN
    put_uint(buf, p, custom_mode, 4)
    buf[p + 4] = mav_type
    buf[p + 5] = autopilot
    buf[p + 6] = base_mode
    buf[p + 7] = system_status
    buf[p + 8] = 3
    return finish_frame(buf, off, 9, MSG_HEARTBEAT, HEARTBEAT_EXTRA, seq, sysid, compid)


@kernel
def hil_actuator_controls_pack(
    buf: np.ndarray,
    off: int,
    time_usec: int,
    controls: np.ndarray,
    mode: int,
    flags: int,
    seq: int,
    sysid: int,
    compid: int,
    scratch: np.ndarray,
) -> int:
    """HIL_ACTUATOR_CONTROLS with 16 ``controls`` (wire order: time_usec, flags, controls, mode)."""
    p = off + HEADER_LEN
    put_uint(buf, p, time_usec, 8)
    put_uint(buf, p + 8, flags, 8)
    for i in range(16):
        put_f32(buf, p + 16 + 4 * i, controls[i], scratch)
    buf[p + 80] = mode
    return finish_frame(
        buf, off, HIL_ACTUATOR_CONTROLS_PAYLOAD, MSG_HIL_ACTUATOR_CONTROLS, HIL_ACTUATOR_CONTROLS_EXTRA,
        seq, sysid, compid,
    )  # fmt: skip


@kernel
def hil_actuator_controls_unpack(
    frame: np.ndarray, off: int, controls: np.ndarray, scratch: np.ndarray
) -> tuple[int, int, int]:
    """The checked HIL_ACTUATOR_CONTROLS frame at ``frame[off:]``: ``controls`` (16) filled, returns
    (time_usec, flags, mode); time_usec and flags as signed 64-bit integers (beyond 2^63 they come out
    negative). The payload's trimmed trailing zeros read as zeros."""
    length = frame[off + 1]
    pay = np.zeros(HIL_ACTUATOR_CONTROLS_PAYLOAD, dtype=np.uint8)
    for i in range(min(length, HIL_ACTUATOR_CONTROLS_PAYLOAD)):
        pay[i] = frame[off + HEADER_LEN + i]
    for i in range(16):
        controls[i] = get_f32(pay, 16 + 4 * i, scratch)
    return get_int(pay, 0, 8), get_int(pay, 8, 8), pay[80]


# --- the same codecs for Python callers ----------------------------------------------------------------
class _Scratch(threading.local):
    """Per-thread buffers of the Python callers (no allocation per message)."""

    def __init__(self) -> None:
        self.buf = np.empty(96, dtype=np.uint8)
        self.f32 = np.empty(1, dtype=np.float32)
        self.values = np.empty(16)


_scratch = _Scratch()


def pack_hil_sensor(
    sender: Any, time_usec: int, values: Sequence[float], fields: int, sensor_id: int = 0
) -> bytes:
    """HIL_SENSOR: ``values`` = xacc .. temperature (13 floats, the message's field order)."""
    sc = _scratch
    v = sc.values[:13]
    v[:] = values
    n = hil_sensor_pack(
        sc.buf, 0, time_usec, v, fields, sensor_id, sender.seq, sender.srcSystem, sender.srcComponent, sc.f32
    )
    sender.seq = (sender.seq + 1) & 0xFF
    return sc.buf[:n].tobytes()


def pack_hil_actuator_controls(
    sender: Any, time_usec: int, controls: Sequence[float], mode: int, flags: int = 0
) -> bytes:
    """HIL_ACTUATOR_CONTROLS with 16 controls."""
    sc = _scratch
    c = sc.values
    c[:] = controls
    n = hil_actuator_controls_pack(
        sc.buf, 0, time_usec, c, mode, flags, sender.seq, sender.srcSystem, sender.srcComponent, sc.f32
    )
    sender.seq = (sender.seq + 1) & 0xFF
    return sc.buf[:n].tobytes()


def _load() -> None:
    """Load the compiled code of the Python callers' codecs now (from numba's cache, else
    compiling): a client's first answer must not wait for it, or the SITL freewheels ahead of it."""
    from heli_sitl.mavlink.framing import Sender

    pack_hil_actuator_controls(Sender(0, 0), 0, [0.0] * 16, 0, 0)
    pack_hil_sensor(Sender(0, 0), 0, [0.0] * 13, 0)


_load()
