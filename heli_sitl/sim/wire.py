"""Compiled MAVLink 2 framing of the SITL's per-frame messages, into preallocated byte buffers.

Byte-identical to pymavlink's encoder (tests/test_sim_units.py checks it against pymavlink): an
unsigned MAVLink 2 frame is

    0xFD, len, incompat 0, compat 0, seq, sysid, compid, msgid (3 bytes LE), payload[len], crc (LE)

where the payload is the message's fields in wire order (little-endian, largest types first),
with its trailing zero bytes stripped (at least one byte kept), and the checksum is
CRC-16/MCRF4XX (the X.25 CRC: polynomial 0x1021 reflected, initial 0xFFFF, no final XOR) over the
frame after the magic byte, followed by the message's ``crc_extra`` byte.

The writers put fields at byte offsets of a ``uint8`` array; floats go through a ``float32``
scratch array and its ``uint32`` view (rounded to nearest, as C's cast and ``struct.pack`` do).
"""

from __future__ import annotations

import math

import numpy as np

from heli_sitl.compiled import kernel
from heli_sitl.model import state as S
from heli_sitl.model.frames import euler_to_wxyz, ned_to_geodetic_at

HEADER_LEN = 10  # magic .. msgid
FRAME_OVERHEAD = 12  # header and checksum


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


F32_MAX_PACKABLE = 3.4028235677973366e38  # the smallest double that rounds to float32 infinity


@kernel
def hil_sensor_frame(
    buf: np.ndarray,
    off: int,
    time_usec: int,
    values: np.ndarray,
    fields: int,
    seq: int,
    sysid: int,
    compid: int,
    msg_id: int,
    crc_extra: int,
    scratch: np.ndarray,
) -> int:
    """HIL_SENSOR (``values``: xacc .. temperature, 13, SI units as the message) at ``buf[off:]``;
    returns the frame length.

    A finite value beyond float32 (which ``struct.pack`` refuses) clips every value to +-3e38, as
    the server's Python path does (NaN stays NaN).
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
    buf[p + 64] = 0  # id
    return finish_frame(buf, off, 65, msg_id, crc_extra, seq, sysid, compid)


@kernel
def clamp_round(v: float, lo: int, hi: int) -> int:
    """A finite value rounded (half to even) and clamped into an integer field's range; NaN and
    infinities become 0 (the server's ``_i``)."""
    if not np.isfinite(v):
        return 0
    if v < lo:
        return lo
    if v > hi:
        return hi
    return round(v)


I32_MIN, I32_MAX = -(2**31), 2**31 - 1
G_TO_MILLI_G = 1000.0 / 9.80665


@kernel
def hil_state_quaternion_frame(
    buf: np.ndarray,
    off: int,
    time_usec: int,
    x: np.ndarray,
    v_ned: np.ndarray,
    e: np.ndarray,
    acc: np.ndarray,
    geo: np.ndarray,
    seq: int,
    sysid: int,
    compid: int,
    msg_id: int,
    crc_extra: int,
    scratch: np.ndarray,
) -> int:
    """HIL_STATE_QUATERNION of the true state at ``buf[off:]``; returns the frame length.

    Attitude: the quaternion (w, x, y, z), body to NED, of the 3-2-1 Euler angles
    (``frames.euler_to_wxyz``); body rates [rad/s]; position: flat-earth NED around the home to
    geodetic (``frames.ned_to_geodetic_at``; ``geo`` = ``frames.home_frame`` of the home) in 1e-7 deg
    and mm; NED velocity ``v_ned`` [cm/s];
    airspeed |v_ned - wind| (``e[WIND_N:WIND_D+1]``) [cm/s] as both indicated and true; specific
    force ``acc`` (body axes) [milli-g].
    """
    qw, qx, qy, qz = euler_to_wxyz(x[S.PHI], x[S.THETA], x[S.PSI])
    p = off + HEADER_LEN
    put_uint(buf, p, time_usec, 8)
    put_f32(buf, p + 8, qw, scratch)
    put_f32(buf, p + 12, qx, scratch)
    put_f32(buf, p + 16, qy, scratch)
    put_f32(buf, p + 20, qz, scratch)
    put_f32(buf, p + 24, x[S.P], scratch)
    put_f32(buf, p + 28, x[S.Q], scratch)
    put_f32(buf, p + 32, x[S.R], scratch)
    lat, lon, alt = ned_to_geodetic_at(x[S.X_N], x[S.Y_N], x[S.Z_N], geo)
    put_uint(buf, p + 36, clamp_round(lat * 1e7, I32_MIN, I32_MAX), 4)
    put_uint(buf, p + 40, clamp_round(lon * 1e7, I32_MIN, I32_MAX), 4)
    put_uint(buf, p + 44, clamp_round(alt * 1000.0, I32_MIN, I32_MAX), 4)
    for i in range(3):
        put_uint(buf, p + 48 + 2 * i, clamp_round(v_ned[i] * 100.0, -32768, 32767), 2)
    an = v_ned[0] - e[S.WIND_N]
    ae = v_ned[1] - e[S.WIND_E]
    ad = v_ned[2] - e[S.WIND_D]
    tas = clamp_round(math.sqrt(an * an + ae * ae + ad * ad) * 100.0, 0, 65535)
    put_uint(buf, p + 54, tas, 2)
    put_uint(buf, p + 56, tas, 2)
    for i in range(3):
        put_uint(buf, p + 58 + 2 * i, clamp_round(acc[i] * G_TO_MILLI_G, -32768, 32767), 2)
    return finish_frame(buf, off, 64, msg_id, crc_extra, seq, sysid, compid)


# HIL_ACTUATOR_CONTROLS: payload <QQ16fB (time_usec, flags, controls[16], mode), 81 bytes
ACT_PAYLOAD = 81
# actuator_in's results in ``io``: non-finite controls, clamped controls, run command, mode
IO_NONFINITE, IO_CLAMPED, IO_RUN, IO_MODE = range(4)
ACT_NOT_FAST, ACT_STALE, ACT_APPLIED = -1, 0, 1


@kernel
def _get_f32(data: np.ndarray, off: int, scratch: np.ndarray) -> float:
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
def actuator_in(
    data: bytes,
    msg_id: int,
    crc_extra: int,
    pending_us: int,
    period_us: int,
    u: np.ndarray,
    io: np.ndarray,
    scratch: np.ndarray,
) -> int:
    """One received chunk ``data`` (bytes) that is exactly one unsigned MAVLink 2 HIL_ACTUATOR_CONTROLS
    frame with a good checksum, applied to the held servo inputs ``u`` (4).

    Returns ``ACT_NOT_FAST`` (anything else: nothing done), ``ACT_STALE`` (the answer to an older
    frame: its time_usec on a period boundary before ``pending_us`` and within 1 s of it), or
    ``ACT_APPLIED``: controls 0-3 into ``u``, non-finite ones skipped (counted in
    ``io[IO_NONFINITE]``), those beyond +-1 clamped (``io[IO_CLAMPED]``); ``io[IO_RUN]`` the rotor
    run command (control 4 >= 0.5; -1: not finite, unchanged), ``io[IO_MODE]`` the mode byte.
    """
    n = len(data)
    if n < FRAME_OVERHEAD or data[0] != 0xFD or data[2] != 0 or n != data[1] + FRAME_OVERHEAD:
        return ACT_NOT_FAST
    if data[7] != (msg_id & 0xFF) or data[8] != ((msg_id >> 8) & 0xFF) or data[9] != (msg_id >> 16):
        return ACT_NOT_FAST
    if crc_x25(data, 1, n - 2, crc_extra) != (data[n - 2] | (np.int64(data[n - 1]) << 8)):
        return ACT_NOT_FAST
    length = n - FRAME_OVERHEAD
    if length > ACT_PAYLOAD:
        return ACT_NOT_FAST
    pay = np.zeros(ACT_PAYLOAD, dtype=np.uint8)  # MAVLink 2 trims trailing zeros: pad them back
    for i in range(length):
        pay[i] = data[HEADER_LEN + i]
    t = np.int64(0)  # time_usec as a signed integer: beyond 2^63 it is negative, never stale
    for k in range(8):
        t |= np.int64(pay[k]) << (8 * k)
    if 0 < t < pending_us and t % period_us == 0 and pending_us - t <= 1_000_000:
        return ACT_STALE
    nonfinite = 0
    clamped = 0
    for i in range(4):
        v = _get_f32(pay, 16 + 4 * i, scratch)
        if not np.isfinite(v):
            nonfinite += 1
        elif v > 1.0 or v < -1.0:
            clamped += 1
            u[i] = 1.0 if v > 1.0 else -1.0
        else:
            u[i] = v
    v = _get_f32(pay, 32, scratch)
    if np.isfinite(v):
        io[IO_RUN] = 1 if v >= 0.5 else 0
    else:
        nonfinite += 1
        io[IO_RUN] = -1
    io[IO_NONFINITE] = nonfinite
    io[IO_CLAMPED] = clamped
    io[IO_MODE] = pay[80]
    return ACT_APPLIED


@kernel
def hil_gps_frame(
    buf: np.ndarray,
    off: int,
    time_usec: int,
    fix: bool,
    lat_deg: float,
    lon_deg: float,
    alt_m: float,
    eph_m: float,
    epv_m: float,
    vn: float,
    ve: float,
    vd: float,
    satellites: int,
    seq: int,
    sysid: int,
    compid: int,
    msg_id: int,
    crc_extra: int,
) -> int:
    """HIL_GPS of one report at ``buf[off:]``; returns the frame length.

    Position in 1e-7 deg and mm, accuracies (eph, epv) in cm (65535 without a fix), NED velocity
    and ground speed in cm/s, course over ground in cdeg from north (65535 below 0.5 m/s),
    fix type 3 (3D) or 1 (none), id and yaw 0. Payload order: time_usec, lat, lon, alt, eph, epv,
    vel, vn, ve, vd, cog, fix_type, satellites_visible, id, yaw.
    """
    gs = math.hypot(vn, ve)
    cog = 65535
    if gs > 0.5:
        cog = clamp_round((math.atan2(ve, vn) * (180.0 / math.pi)) % 360.0 * 100.0, 0, 35999)
    p = off + HEADER_LEN
    put_uint(buf, p, time_usec, 8)
    put_uint(buf, p + 8, clamp_round(lat_deg * 1e7, I32_MIN, I32_MAX), 4)
    put_uint(buf, p + 12, clamp_round(lon_deg * 1e7, I32_MIN, I32_MAX), 4)
    put_uint(buf, p + 16, clamp_round(alt_m * 1000.0, I32_MIN, I32_MAX), 4)
    put_uint(buf, p + 20, clamp_round(eph_m * 100.0, 0, 65535) if fix else 65535, 2)
    put_uint(buf, p + 22, clamp_round(epv_m * 100.0, 0, 65535) if fix else 65535, 2)
    put_uint(buf, p + 24, clamp_round(gs * 100.0, 0, 65534), 2)
    put_uint(buf, p + 26, clamp_round(vn * 100.0, -32768, 32767), 2)
    put_uint(buf, p + 28, clamp_round(ve * 100.0, -32768, 32767), 2)
    put_uint(buf, p + 30, clamp_round(vd * 100.0, -32768, 32767), 2)
    put_uint(buf, p + 32, cog, 2)
    buf[p + 34] = 3 if fix else 1
    buf[p + 35] = satellites & 0xFF
    buf[p + 36] = 0  # id
    put_uint(buf, p + 37, 0, 2)  # yaw: not given
    return finish_frame(buf, off, 39, msg_id, crc_extra, seq, sysid, compid)


def warm_up() -> None:
    """Load the compiled code of the per-frame kernels now (from numba's cache, else compiling),
    so that the first frames of a run are not held up by it: a stall there lets a freewheeling
    server run ahead of its client's first answer."""
    buf, f32, io = np.zeros(128, dtype=np.uint8), np.zeros(1, dtype=np.float32), np.zeros(4, dtype=np.int64)
    actuator_in(b"", 93, 47, 0, 4000, np.zeros(4), io, f32)  # as the server calls it: on bytes
    hil_sensor_frame(buf, 0, 0, np.zeros(13), 0, 0, 1, 1, 107, 108, f32)
    z3 = np.zeros(3)
    hil_state_quaternion_frame(
        buf, 0, 0, np.zeros(S.N_STATES), z3, np.zeros(S.N_EXT), z3, np.ones(5), 0, 1, 1, 115, 4, f32
    )
    hil_gps_frame(buf, 0, 0, True, 0.0, 0.0, 0.0, 1.0, 1.0, 0.0, 0.0, 0.0, 10, 0, 1, 1, 113, 124)
