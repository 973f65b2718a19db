"""COMMAND_LONG and COMMAND_INT: one handler per MAV_CMD, each answered with a COMMAND_ACK.

A handler returns (MAV_RESULT, reason); a command without a handler is UNSUPPORTED, absurd parameters
(NaN or inf where a number is needed) are DENIED, never silence. NaN in an optional parameter means
"unchanged", as MAVLink specifies.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np

from autopilot.core import ACCEPTED, DENIED, FORCE_MAGIC, UNSUPPORTED
from autopilot.gcs.streams import BY_ID, STREAMS
from autopilot.modes import decode, mode_from
from autopilot.params import BY_NAME
from heli_sitl.mavlink import mavlink

if TYPE_CHECKING:
    from autopilot.gcs.link import GcsLink

FAILURE_UNITS = {
    mavlink.FAILURE_UNIT_SENSOR_GPS: "gps", mavlink.FAILURE_UNIT_SENSOR_MAG: "mag",
    mavlink.FAILURE_UNIT_SENSOR_BARO: "baro",
}  # fmt: skip


def _position(m, is_int: bool) -> tuple[float, float, float]:
    """(lat, lon [deg], alt [m]) of params 5-7: degE7 integers in COMMAND_INT (0: unset)."""
    if is_int:
        return (m.x * 1e-7 if m.x else math.nan), (m.y * 1e-7 if m.y else math.nan), m.z
    return m.param5, m.param6, m.param7


def _target(link: GcsLink, m, is_int: bool) -> tuple[np.ndarray | None, str]:
    """Where a command that moves the vehicle in flight goes: the NED of params 5-7 (NaN: the
    present position's value), or (None, why) while disarmed or with no position."""
    ap = link.ap
    if not ap.armed:
        return None, "not armed"
    if ap.est.origin is None:
        return None, "no position"
    lat, lon, alt = _position(m, is_int)
    cur = ap.geodetic()
    lat = lat if math.isfinite(lat) else cur[0]
    lon = lon if math.isfinite(lon) else cur[1]
    alt = alt if math.isfinite(alt) else cur[2]
    if not (-90.0 <= lat <= 90.0 and -180.0 <= lon <= 180.0):
        return None, "latitude/longitude out of range"
    return ap.to_ned(lat, lon, alt), ""


def arm_disarm(link: GcsLink, m, is_int: bool) -> tuple[int, str]:
    p1, p2 = m.param1, m.param2
    force = int(p2) == FORCE_MAGIC if math.isfinite(p2) else False
    if p1 == 1.0:
        return link.ap.arm(force)
    if p1 == 0.0:
        return link.ap.disarm(force)
    return DENIED, "param1 must be 0 or 1"


def takeoff(link: GcsLink, m, is_int: bool) -> tuple[int, str]:
    ap = link.ap
    alt = m.z if is_int else m.param7
    rel = None
    if math.isfinite(alt) and ap.est.origin is not None:
        home = ap.home_geodetic()
        rel = alt - home[2] if home else None
    if rel is not None and rel > BY_NAME["MIS_TAKEOFF_ALT"].hi:
        return DENIED, f"takeoff altitude {rel:.0f} m above home out of range"
    return ap.takeoff(rel)


def set_mode(link: GcsLink, m, is_int: bool) -> tuple[int, str]:
    ap = link.ap
    if not math.isfinite(m.param2):  # main mode NaN: unchanged
        return ACCEPTED, ""
    sub = int(m.param3) if math.isfinite(m.param3) else decode(int(ap.mode))[1]
    mode = mode_from(int(m.param2), sub)
    return (UNSUPPORTED, "mode") if mode is None else ap.set_mode(mode)


def mission_start(link: GcsLink, m, is_int: bool) -> tuple[int, str]:
    return link.ap.mission_start(int(m.param1) if math.isfinite(m.param1) else 0)


def set_mission_current(link: GcsLink, m, is_int: bool) -> tuple[int, str]:
    return link.ap.mission_set_current(int(m.param1)) if math.isfinite(m.param1) else (ACCEPTED, "")


def reposition(link: GcsLink, m, is_int: bool) -> tuple[int, str]:
    ap = link.ap
    ned, why = _target(link, m, is_int)
    if ned is None:
        return DENIED, why
    yaw = math.radians(m.param4) if math.isfinite(m.param4) else None
    if math.isfinite(m.param1) and m.param1 > 0:
        res = ap.change_speed(m.param1)
        if res[0] != ACCEPTED:
            return res
    return ap.reposition(ned, yaw)


def orbit(link: GcsLink, m, is_int: bool) -> tuple[int, str]:
    """MAV_CMD_DO_ORBIT: p1 radius [m] (< 0 counter-clockwise), p2 speed [m/s] (NaN: 2), p3 yaw
    behaviour (NaN: 0, front to the centre), p4 orbits (0 or NaN: for ever), p5-7 the centre."""
    ap = link.ap
    ned, why = _target(link, m, is_int)
    if ned is None:
        return DENIED, why
    radius = m.param1 if math.isfinite(m.param1) else 10.0
    speed = abs(m.param2) if math.isfinite(m.param2) and m.param2 != 0 else 2.0
    yaw_mode = int(m.param3) if math.isfinite(m.param3) else 0
    turns = m.param4 if math.isfinite(m.param4) and m.param4 > 0 else 0.0
    return ap.orbit(ned, radius, speed, yaw_mode, turns)


def set_interval(link: GcsLink, m, is_int: bool) -> tuple[int, str]:
    """MAV_CMD_SET_MESSAGE_INTERVAL: -1 off, 0 default, else the period [us of simulated time]."""
    msg_id, interval_us = m.param1, m.param2
    if not (math.isfinite(msg_id) and math.isfinite(interval_us)):
        return DENIED, "NaN message id or interval"
    name = BY_ID.get(int(msg_id))
    if name is None:
        return DENIED, f"message {int(msg_id)} not streamed"
    if interval_us == -1:
        period = 0.0
    elif interval_us == 0:
        period = STREAMS[name][1]
    elif interval_us < 1000 or interval_us > 60e6:  # 1 kHz .. once a minute
        return DENIED, "interval out of range"
    else:
        period = interval_us * 1e-6
    link.set_period(name, period)
    return ACCEPTED, ""


def request_message(link: GcsLink, m, is_int: bool) -> tuple[int, str]:
    """MAV_CMD_REQUEST_MESSAGE: one message now (after the COMMAND_ACK, as the protocol orders them)."""
    if not math.isfinite(m.param1):
        return DENIED, "NaN message id"
    name = BY_ID.get(int(m.param1))
    if name is None:
        return DENIED, f"message {int(m.param1)} not available"
    link.after_ack.append(name)
    return ACCEPTED, ""


def capabilities(link: GcsLink, m, is_int: bool) -> tuple[int, str]:
    link.after_ack.append("autopilot_version")
    return ACCEPTED, ""


def inject_failure(link: GcsLink, m, is_int: bool) -> tuple[int, str]:
    """MAV_CMD_INJECT_FAILURE (behind SYS_FAILURE_EN): GPS, magnetometer, barometer off or back."""
    if not (math.isfinite(m.param1) and math.isfinite(m.param2)):
        return DENIED, "NaN failure unit or type"
    unit = FAILURE_UNITS.get(int(m.param1))
    kind = int(m.param2)
    if unit is None or kind not in (mavlink.FAILURE_TYPE_OK, mavlink.FAILURE_TYPE_OFF):
        return UNSUPPORTED, "failure not simulated"
    return link.ap.inject_failure(unit, off=kind == mavlink.FAILURE_TYPE_OFF)


Handler = Callable[["GcsLink", object, bool], tuple[int, str]]
HANDLERS: dict[int, Handler] = {
    mavlink.MAV_CMD_COMPONENT_ARM_DISARM: arm_disarm,
    mavlink.MAV_CMD_NAV_TAKEOFF: takeoff,
    mavlink.MAV_CMD_NAV_LAND: lambda link, m, i: link.ap.land(),
    mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH: lambda link, m, i: link.ap.rtl(),
    mavlink.MAV_CMD_DO_SET_MODE: set_mode,
    mavlink.MAV_CMD_MISSION_START: mission_start,
    mavlink.MAV_CMD_DO_SET_MISSION_CURRENT: set_mission_current,
    mavlink.MAV_CMD_DO_CHANGE_SPEED: lambda link, m, i: link.ap.change_speed(m.param2),
    mavlink.MAV_CMD_DO_REPOSITION: reposition,
    mavlink.MAV_CMD_DO_ORBIT: orbit,
    mavlink.MAV_CMD_SET_MESSAGE_INTERVAL: set_interval,
    mavlink.MAV_CMD_REQUEST_MESSAGE: request_message,
    mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: capabilities,
    mavlink.MAV_CMD_INJECT_FAILURE: inject_failure,
}


def command(link: GcsLink, m) -> None:
    """One COMMAND_LONG or COMMAND_INT: always answered with a COMMAND_ACK."""
    is_int = m.get_type() == "COMMAND_INT"
    cmd = m.command
    handler = HANDLERS.get(cmd)
    try:
        result, why = handler(link, m, is_int) if handler else (UNSUPPORTED, "")
    except (ValueError, OverflowError) as exc:  # absurd parameters (e.g. inf where an int goes)
        result, why = DENIED, str(exc)
    if result not in (ACCEPTED, UNSUPPORTED) and why and cmd != mavlink.MAV_CMD_COMPONENT_ARM_DISARM:
        link.statustext(4, f"Command {cmd} denied: {why}")
    link.send(link.mav.command_ack_encode(cmd, result, 0, 0, m.get_srcSystem(), m.get_srcComponent()))
    while link.after_ack:
        link.stream_now(link.after_ack.pop(0))


HANDLERS_BY_TYPE = {"COMMAND_LONG": command, "COMMAND_INT": command}
