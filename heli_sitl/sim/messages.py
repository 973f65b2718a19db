"""The SITL's messages: what the simulated vehicle's truth and sensor readings become on the wire.

Each builder turns physical values (SI units, the frames named) into the message's fields (its
units and integer types, rounded and clamped into range) and packs them with the MAVLink layer's
codec (:mod:`heli_sitl.mavlink.codecs`). No sensor model and no physics here: the readings come
from :mod:`heli_sitl.sim.sensors`, the state from :mod:`heli_sitl.sim.vehicle_sim`.
"""

from __future__ import annotations

import math

import numpy as np

from heli_sitl.compiled import kernel
from heli_sitl.mavlink import codecs
from heli_sitl.mavlink.dialect import mavlink
from heli_sitl.model import state as S
from heli_sitl.model.frames import euler_to_wxyz, ned_to_geodetic_at

I32_MIN, I32_MAX = -(2**31), 2**31 - 1
MAV_TYPE_HELICOPTER = mavlink.MAV_TYPE_HELICOPTER
MAV_AUTOPILOT_INVALID = mavlink.MAV_AUTOPILOT_INVALID
MAV_STATE_ACTIVE = mavlink.MAV_STATE_ACTIVE
G_TO_MILLI_G = 1000.0 / 9.80665


@kernel
def clamp_round(v: float, lo: int, hi: int) -> int:
    """A finite value rounded (half to even) and clamped into an integer field's range; NaN and
    infinities become 0."""
    if not np.isfinite(v):
        return 0
    if v < lo:
        return lo
    if v > hi:
        return hi
    return round(v)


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
    scratch: np.ndarray,
) -> int:
    """HIL_SENSOR of the readings ``values`` (xacc .. temperature, 13, SI units as the message:
    m/s^2, rad/s, gauss, hPa, m, degC), sensor id 0; returns the frame length."""
    return codecs.hil_sensor_pack(buf, off, time_usec, values, fields, 0, seq, sysid, compid, scratch)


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
    scratch: np.ndarray,
) -> int:
    """HIL_STATE_QUATERNION of the true state at ``buf[off:]``; returns the frame length.

    Attitude: the quaternion (w, x, y, z), body to NED, of the 3-2-1 Euler angles
    (``frames.euler_to_wxyz``); body rates [rad/s]; position: flat-earth NED around the home to
    geodetic (``frames.ned_to_geodetic_at``; ``geo`` = ``frames.home_frame`` of the home) in 1e-7 deg
    and mm; NED velocity ``v_ned`` [cm/s]; airspeed |v_ned - wind| (``e[WIND_N:WIND_D+1]``) [cm/s]
    as both indicated and true; specific force ``acc`` (body axes) [milli-g].
    """
    floats = np.empty(7)
    ints = np.empty(11, dtype=np.int64)
    qw, qx, qy, qz = euler_to_wxyz(x[S.PHI], x[S.THETA], x[S.PSI])
    floats[0], floats[1], floats[2], floats[3] = qw, qx, qy, qz
    floats[4], floats[5], floats[6] = x[S.P], x[S.Q], x[S.R]
    lat, lon, alt = ned_to_geodetic_at(x[S.X_N], x[S.Y_N], x[S.Z_N], geo)
    ints[0] = clamp_round(lat * 1e7, I32_MIN, I32_MAX)
    ints[1] = clamp_round(lon * 1e7, I32_MIN, I32_MAX)
    ints[2] = clamp_round(alt * 1000.0, I32_MIN, I32_MAX)
    for i in range(3):
        ints[3 + i] = clamp_round(v_ned[i] * 100.0, -32768, 32767)
    an = v_ned[0] - e[S.WIND_N]
    ae = v_ned[1] - e[S.WIND_E]
    ad = v_ned[2] - e[S.WIND_D]
    tas = clamp_round(math.sqrt(an * an + ae * ae + ad * ad) * 100.0, 0, 65535)
    ints[6] = tas
    ints[7] = tas
    for i in range(3):
        ints[8 + i] = clamp_round(acc[i] * G_TO_MILLI_G, -32768, 32767)
    return codecs.hil_state_quaternion_pack(buf, off, time_usec, floats, ints, seq, sysid, compid, scratch)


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
) -> int:
    """HIL_GPS of one report at ``buf[off:]``; returns the frame length.

    Position in 1e-7 deg and mm, accuracies (eph, epv) in cm (65535 without a fix), NED velocity
    and ground speed in cm/s, course over ground in cdeg from north (65535 below 0.5 m/s),
    fix type 3 (3D) or 1 (none), id and yaw 0.
    """
    gs = math.hypot(vn, ve)
    cog = 65535
    if gs > 0.5:
        cog = clamp_round((math.atan2(ve, vn) * (180.0 / math.pi)) % 360.0 * 100.0, 0, 35999)
    return codecs.hil_gps_pack(
        buf, off, time_usec, 3 if fix else 1,
        clamp_round(lat_deg * 1e7, I32_MIN, I32_MAX),
        clamp_round(lon_deg * 1e7, I32_MIN, I32_MAX),
        clamp_round(alt_m * 1000.0, I32_MIN, I32_MAX),
        clamp_round(eph_m * 100.0, 0, 65535) if fix else 65535,
        clamp_round(epv_m * 100.0, 0, 65535) if fix else 65535,
        clamp_round(gs * 100.0, 0, 65534),
        clamp_round(vn * 100.0, -32768, 32767),
        clamp_round(ve * 100.0, -32768, 32767),
        clamp_round(vd * 100.0, -32768, 32767),
        cog, satellites, 0, 0, seq, sysid, compid,
    )  # fmt: skip


@kernel
def raw_rpm_frame(
    buf: np.ndarray, off: int, rpm: float, seq: int, sysid: int, compid: int, scratch: np.ndarray
) -> int:
    """RAW_RPM of the main rotor (index 0) [rpm]."""
    return codecs.raw_rpm_pack(buf, off, 0, rpm, seq, sysid, compid, scratch)


@kernel
def heartbeat_frame(buf: np.ndarray, off: int, seq: int, sysid: int, compid: int) -> int:
    """The SITL's HEARTBEAT: a helicopter (``MAV_TYPE_HELICOPTER``), no autopilot of its own
    (``MAV_AUTOPILOT_INVALID``), base and custom mode 0, ``MAV_STATE_ACTIVE``."""
    return codecs.heartbeat_pack(
        buf, off, MAV_TYPE_HELICOPTER, MAV_AUTOPILOT_INVALID, 0, 0, MAV_STATE_ACTIVE, seq, sysid, compid
    )
