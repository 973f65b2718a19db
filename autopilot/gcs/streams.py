"""Telemetry streams: each message the link sends on its own, its default period and its encoder.

Rates are in simulated time. A period of 0 means on request only (MAV_CMD_REQUEST_MESSAGE) until a
MAV_CMD_SET_MESSAGE_INTERVAL gives it one. The streams sent several times a second are framed without
pymavlink's message objects (``heli_sitl.mavlink.framing.Framer``); the others are packed by pymavlink.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import TYPE_CHECKING

from autopilot.estimator import P0, V0
from autopilot.modes import Mode
from autopilot.modes.mission import MissionStage
from heli_sitl.mavlink import mavlink
from heli_sitl.mavlink.framing import Framer

if TYPE_CHECKING:
    from autopilot.gcs.link import GcsLink

SENSOR_TIMEOUT = 1.0  # s (simulated) without a sample before a sensor is reported unhealthy
# SYS_STATUS sensor bits this vehicle has: gyro, accel, mag, baro, GPS; and the pre-arm bit
S_GYRO, S_ACCEL, S_MAG, S_BARO, S_GPS = 1, 2, 4, 8, 32
S_PREARM = 0x10000000
SENSORS = {"imu": S_GYRO | S_ACCEL, "mag": S_MAG, "baro": S_BARO, "gps": S_GPS}
CAPABILITIES = (
    mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_INT
    | mavlink.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
    | mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
    | mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
    | mavlink.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
    | mavlink.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
    | mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE
    | mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_RALLY
    | mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2
)  # fmt: skip
ATTITUDE = Framer(mavlink.MAVLink_attitude_message)
ATTITUDE_QUATERNION = Framer(mavlink.MAVLink_attitude_quaternion_message)
LOCAL_POSITION_NED = Framer(mavlink.MAVLink_local_position_ned_message)
GLOBAL_POSITION_INT = Framer(mavlink.MAVLink_global_position_int_message)
GPS_RAW_INT = Framer(mavlink.MAVLink_gps_raw_int_message)
VFR_HUD = Framer(mavlink.MAVLink_vfr_hud_message)
HIGHRES_IMU = Framer(mavlink.MAVLink_highres_imu_message)
HIGHRES_FIELDS = 0x1FFF  # accel, gyro, mag, abs pressure, pressure altitude, temperature updated


def _t_ms(link: GcsLink) -> int:
    return int(link.ap.t * 1000) & 0xFFFFFFFF


def heartbeat(link: GcsLink) -> None:
    ap = link.ap
    base = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | ap.flight.flags
    if ap.armed:
        base |= mavlink.MAV_MODE_FLAG_SAFETY_ARMED
    if ap.armed:
        state = mavlink.MAV_STATE_ACTIVE
    elif ap.est.initialised:
        state = mavlink.MAV_STATE_STANDBY
    else:
        state = mavlink.MAV_STATE_BOOT
    link.send(
        link.mav.heartbeat_encode(
            mavlink.MAV_TYPE_HELICOPTER, mavlink.MAV_AUTOPILOT_PX4, base, int(ap.mode), state
        )
    )


def sensor_bits(link: GcsLink) -> tuple[int, int, int]:
    """SYS_STATUS (present, enabled, health): a sensor is healthy while its samples arrive; the GPS bit
    also needs the estimator's global position valid and the pre-arm bit arming allowed, as in PX4, so
    that the bits, is_armable and an arm command tell one story."""
    ap = link.ap
    present = S_GYRO | S_ACCEL | S_MAG | S_BARO | S_GPS
    health = 0
    for name, bits in SENSORS.items():
        if ap.t - ap.sensor_t[name] <= SENSOR_TIMEOUT:
            health |= bits
    if not ap.global_position_valid():
        health &= ~S_GPS
    if not ap.prearm():
        health |= S_PREARM
    return present | S_PREARM, present | S_PREARM, health


def sys_status(link: GcsLink) -> None:
    present, enabled, health = sensor_bits(link)
    # no battery is modelled: voltage, current and remaining are "unknown" as MAVLink spells it
    link.send(link.mav.sys_status_encode(present, enabled, health, 0, 0xFFFF, -1, -1, 0, 0, 0, 0, 0, 0))


def gps_raw(link: GcsLink) -> None:
    g = link.gps_raw
    if g is None:
        return
    link.send_fields(
        GPS_RAW_INT,
        g.time_usec,
        g.fix_type,
        g.lat,
        g.lon,
        g.alt,
        g.eph,
        g.epv,
        g.vel,
        g.cog,
        g.satellites_visible,
    )


def attitude(link: GcsLink) -> None:
    ap = link.ap
    if not ap.est.initialised:
        return
    phi, theta, psi = ap.est.euler()
    rates = ap.gyro - ap.est.gyro_bias
    link.send_fields(ATTITUDE, _t_ms(link), phi, theta, psi, *rates.tolist())


def attitude_quaternion(link: GcsLink) -> None:
    ap = link.ap
    if not ap.est.initialised:
        return
    rates = ap.gyro - ap.est.gyro_bias
    q = ap.est.q.tolist()  # w, x, y, z: body to NED
    link.send_fields(ATTITUDE_QUATERNION, _t_ms(link), *q, *rates.tolist())


def local_position(link: GcsLink) -> None:
    ap = link.ap
    if not ap.est.initialised:
        return
    x = ap.est.x.tolist()
    link.send_fields(LOCAL_POSITION_NED, _t_ms(link), *x[P0 : P0 + 3], *x[V0 : V0 + 3])


def global_position(link: GcsLink) -> None:
    ap = link.ap
    if not ap.est.initialised or ap.est.origin is None:
        return
    v = ap.est.vel
    lat, lon, alt = ap.geodetic()
    _, _, psi = ap.est.euler()
    hdg = round(math.degrees(psi) % 360.0 * 100) % 36000 if math.isfinite(psi) else 65535  # unknown
    # integer fields given as floats: the MAVLink layer rounds them and holds each to its range
    link.send_fields(
        GLOBAL_POSITION_INT, _t_ms(link), lat * 1e7, lon * 1e7, alt * 1000.0, ap.height() * 1000.0,
        v[0] * 100.0, v[1] * 100.0, v[2] * 100.0, hdg,
    )  # fmt: skip


def mission_current(link: GcsLink) -> None:
    ap = link.ap
    ms = ap.mission
    total = len(ms.items)
    if total == 0:
        state = 0
    elif ms.stage == MissionStage.DONE:
        state = 5
    else:
        state = 2 if ap.mode == Mode.MISSION else 4
    link.send(link.mav.mission_current_encode(min(ms.current, max(total - 1, 0)), total, state, 0))


def vfr_hud(link: GcsLink) -> None:
    ap = link.ap
    if not ap.est.initialised:
        return
    v = ap.est.vel
    _, _, psi = ap.est.euler()
    gs = float(math.hypot(v[0], v[1]))
    # no airspeed sensor: airspeed 0; throttle: main-rotor thrust from the collective, 50 % = hover
    col0 = ap.ctl.col0
    thrust = (col0 - float(ap.controls[2])) / (col0 - ap.col_hover) if ap.armed else 0.0
    throttle = max(0.0, min(100.0, 50.0 * thrust)) if math.isfinite(thrust) else 0.0
    alt = ap.geodetic()[2]
    hdg = round(math.degrees(psi)) % 360 if math.isfinite(psi) else 0
    link.send_fields(VFR_HUD, 0.0, gs, hdg, throttle, alt, -float(v[2]))


def highres_imu(link: GcsLink) -> None:
    """HIGHRES_IMU from the last sensor frame (body frame FRD, SI units; magnetic field [gauss])."""
    s = link.sensor
    if s is None:
        return
    link.send_fields(
        HIGHRES_IMU, s.time_usec, s.xacc, s.yacc, s.zacc, s.xgyro, s.ygyro, s.zgyro, s.xmag, s.ymag, s.zmag,
        s.abs_pressure, s.diff_pressure, s.pressure_alt, s.temperature, HIGHRES_FIELDS, 0,
    )  # fmt: skip


def battery(link: GcsLink) -> None:
    # an engine-driven helicopter: the avionics battery is not modelled, so every value is unknown
    link.send(
        link.mav.battery_status_encode(
            0, mavlink.MAV_BATTERY_FUNCTION_AVIONICS, mavlink.MAV_BATTERY_TYPE_UNKNOWN, 0x7FFF,
            [0xFFFF] * 10, -1, -1, -1, -1,
        )
    )  # fmt: skip


def autopilot_version(link: GcsLink) -> None:
    link.send(
        link.mav.autopilot_version_encode(
            CAPABILITIES, 0x01000000, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0, 1, [0] * 18,
        )
    )  # fmt: skip


def home(link: GcsLink) -> None:
    """HOME_POSITION once home is set (the first valid global position, then arming), as PX4."""
    ap = link.ap
    h = ap.home_geodetic()
    if h is None:
        return
    link.send(
        link.mav.home_position_encode(
            h[0] * 1e7, h[1] * 1e7, h[2] * 1000.0, *(float(x) for x in ap.home),
            [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0,
        )
    )  # fmt: skip


def ext_state(link: GcsLink) -> None:
    link.send(link.mav.extended_sys_state_encode(mavlink.MAV_VTOL_STATE_UNDEFINED, int(link.ap.landed_state)))


# name -> (MAVLink message id, default period [s of simulated time]; 0 = on request, encoder)
STREAMS: dict[str, tuple[int, float, Callable[[GcsLink], None]]] = {
    "heartbeat": (0, 1.0, heartbeat),
    "sys_status": (1, 1.0, sys_status),
    "gps_raw": (24, 0.2, gps_raw),
    "attitude": (30, 0.1, attitude),
    "attitude_quaternion": (31, 0.1, attitude_quaternion),
    "local_position": (32, 0.1, local_position),
    "global_position": (33, 0.1, global_position),
    "mission_current": (42, 1.0, mission_current),
    "vfr_hud": (74, 0.25, vfr_hud),
    "highres_imu": (105, 0.0, highres_imu),
    "battery": (147, 1.0, battery),
    "autopilot_version": (148, 0.0, autopilot_version),
    "home": (242, 1.0, home),
    "ext_state": (245, 1.0, ext_state),
}
BY_ID = {mid: name for name, (mid, _, _) in STREAMS.items()}
