"""The streamed setpoints: offboard position/velocity/yaw-rate (SET_POSITION_TARGET_LOCAL_NED and
_GLOBAL_INT), offboard attitude (SET_ATTITUDE_TARGET), sticks (MANUAL_CONTROL), FOLLOW_TARGET."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from heli_sitl.mavlink import mavlink
from heli_sitl.model.frames import quat_to_euler

if TYPE_CHECKING:
    from autopilot.gcs.link import GcsLink

LOCAL_FRAMES = (
    mavlink.MAV_FRAME_LOCAL_NED, mavlink.MAV_FRAME_LOCAL_OFFSET_NED, mavlink.MAV_FRAME_BODY_NED,
    mavlink.MAV_FRAME_BODY_OFFSET_NED,
)  # fmt: skip
GLOBAL_FRAMES = (
    mavlink.MAV_FRAME_GLOBAL_INT, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, mavlink.MAV_FRAME_GLOBAL,
    mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT,
)  # fmt: skip
POS_IGNORE, VEL_IGNORE, YAW_IGNORE, YAW_RATE_IGNORE = 0b111, 0b111000, 1 << 10, 1 << 11
ATT_RATES_IGNORE, ATT_THRUST_IGNORE, ATT_IGNORE = 0b111, 1 << 6, 1 << 7


def _finite(*arrays) -> bool:
    return all(a is None or bool(np.all(np.isfinite(a))) for a in arrays)


def _yaws(m) -> tuple[float | None, float | None]:
    tm = m.type_mask
    yaw = None if tm & YAW_IGNORE or not math.isfinite(m.yaw) else float(m.yaw)
    rate = None if tm & YAW_RATE_IGNORE or not math.isfinite(m.yaw_rate) else float(m.yaw_rate)
    return yaw, (rate if yaw is None else None)


def local_ned(link: GcsLink, m) -> None:
    """SET_POSITION_TARGET_LOCAL_NED by its type_mask, in the local or the body (heading) frames.

    MAV_FRAME_LOCAL_NED: NED about the origin. MAV_FRAME_BODY_NED: positions as in LOCAL_NED,
    velocities along the vehicle's heading (x forward, y right, z down). The OFFSET frames: positions
    relative to the vehicle (LOCAL_OFFSET_NED in NED, BODY_OFFSET_NED along the heading). A yaw rate
    (yaw ignored, yaw rate given) turns the heading at that rate.
    """
    frame = m.coordinate_frame
    if frame not in LOCAL_FRAMES:
        return
    tm = m.type_mask
    pos = None if tm & POS_IGNORE == POS_IGNORE else np.array([m.x, m.y, m.z], dtype=float)
    vel = None if tm & VEL_IGNORE == VEL_IGNORE else np.array([m.vx, m.vy, m.vz], dtype=float)
    if (pos is None and vel is None) or not _finite(pos, vel):
        return
    ap = link.ap
    psi = ap.est.euler()[2]
    c, s_ = math.cos(psi), math.sin(psi)
    heading = np.array([[c, -s_, 0.0], [s_, c, 0.0], [0.0, 0.0, 1.0]])  # heading frame -> NED
    body = frame in (mavlink.MAV_FRAME_BODY_NED, mavlink.MAV_FRAME_BODY_OFFSET_NED)
    if vel is not None and body:
        vel = heading @ vel
    if pos is not None and frame == mavlink.MAV_FRAME_BODY_OFFSET_NED:
        pos = ap.est.pos + heading @ pos
    elif pos is not None and frame == mavlink.MAV_FRAME_LOCAL_OFFSET_NED:
        pos = ap.est.pos + pos
    ap.offboard_setpoint(pos, vel, *_yaws(m))


def global_int(link: GcsLink, m) -> None:
    """SET_POSITION_TARGET_GLOBAL_INT: a position (degE7, altitude AMSL or above home) and velocity."""
    ap = link.ap
    if m.coordinate_frame not in GLOBAL_FRAMES or ap.est.origin is None or ap.home is None:
        return
    tm = m.type_mask
    pos = None
    if tm & POS_IGNORE != POS_IGNORE:
        lat, lon, alt = m.lat_int * 1e-7, m.lon_int * 1e-7, float(m.alt)
        if not (math.isfinite(alt) and abs(lat) <= 90 and abs(lon) <= 180):
            return
        if m.coordinate_frame in (
            mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
            mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT,
        ):
            alt += ap.home_geodetic()[2]
        pos = ap.to_ned(lat, lon, alt)
    vel = None if tm & VEL_IGNORE == VEL_IGNORE else np.array([m.vx, m.vy, m.vz], dtype=float)
    if (pos is None and vel is None) or not _finite(pos, vel):
        return
    ap.offboard_setpoint(pos, vel, *_yaws(m))


def attitude_target(link: GcsLink, m) -> None:
    """SET_ATTITUDE_TARGET: the quaternion (body to NED) and thrust (0..1); a body yaw rate when the
    attitude's yaw is to be turned at a rate."""
    tm = m.type_mask
    if tm & ATT_IGNORE or tm & ATT_THRUST_IGNORE:
        return
    q = np.array(m.q, dtype=float)
    if not (np.all(np.isfinite(q)) and math.isfinite(m.thrust)) or abs(np.linalg.norm(q) - 1.0) > 0.1:
        return
    roll, pitch, yaw = quat_to_euler(q / np.linalg.norm(q))
    rate = (
        None if tm & 0b100 or not math.isfinite(m.body_yaw_rate) or m.body_yaw_rate == 0 else m.body_yaw_rate
    )
    link.ap.offboard_attitude(float(roll), float(pitch), float(yaw), float(m.thrust), rate)


def manual_control(link: GcsLink, m) -> None:
    """MANUAL_CONTROL: x, y, r in -1000..1000, z (throttle) 0..1000, as PX4 reads them."""
    if m.target not in (0, 1):
        return
    vals = (m.x, m.y, m.z, m.r)
    if any(v == 0x7FFF or not -1000 <= v <= 1000 for v in vals):  # INT16_MAX: axis invalid
        return
    link.ap.manual_control(m.x / 1000.0, m.y / 1000.0, min(max(m.z, 0), 1000) / 1000.0, m.r / 1000.0)


def follow_target(link: GcsLink, m) -> None:
    """FOLLOW_TARGET: the target's position (degE7, altitude AMSL) and NED velocity."""
    ap = link.ap
    if ap.est.origin is None:
        return
    lat, lon, alt = m.lat * 1e-7, m.lon * 1e-7, float(m.alt)
    vel = np.array(m.vel, dtype=float)
    if not (math.isfinite(alt) and abs(lat) <= 90 and abs(lon) <= 180) or not np.all(np.isfinite(vel)):
        return
    if not m.est_capabilities & 2:  # velocity not estimated
        vel[:] = 0.0
    ap.follow_target(ap.to_ned(lat, lon, alt), vel)


HANDLERS = {
    "SET_POSITION_TARGET_LOCAL_NED": local_ned, "SET_POSITION_TARGET_GLOBAL_INT": global_int,
    "SET_ATTITUDE_TARGET": attitude_target, "MANUAL_CONTROL": manual_control, "FOLLOW_TARGET": follow_target,
}  # fmt: skip
