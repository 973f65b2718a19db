"""Follow target (PX4 AUTO.FOLLOW_TARGET): follow FOLLOW_TARGET positions at a distance and height.

The vehicle keeps FLW_TGT_DST [m] from the target, at the angle FLW_TGT_FA [deg] from the target's
course (0 in front, 90 to its right, 180 behind: PX4's convention and default), at FLW_TGT_HT [m]
above home (FLW_TGT_ALT_M 0) or above the target's own altitude (FLW_TGT_ALT_M 2: its GPS
altitude), never lower than FOLLOW_MIN_HEIGHT above home; the target's position is smoothed with
the time constant FLW_TGT_RS [s] and predicted with its velocity, and the vehicle's speed is limited
to FLW_TGT_MAX_VEL.
Without a target message for 2 s it holds where it is.
"""

from __future__ import annotations

import math

import numpy as np

from autopilot.modes.base import MAIN_AUTO, FlightMode, register

SUB_FOLLOW_TARGET = 8
FOLLOW_MIN_HEIGHT = 3.0  # [m] above home: a target below the vehicle's start is not followed into the ground
TARGET_TIMEOUT = 2.0  # [s]


@register
class Follow(FlightMode):
    name = "FOLLOW"
    main, sub = MAIN_AUTO, SUB_FOLLOW_TARGET

    def __init__(self, ap) -> None:
        super().__init__(ap)
        self.filtered: np.ndarray | None = None
        self.course = 0.0

    def enter(self, previous) -> None:
        self.filtered = None
        self.ap.brake_point()

    def setpoint(self, dt: float) -> None:
        ap = self.ap
        P = ap.params
        tg = ap.target
        if tg is None or ap.t - tg.t > TARGET_TIMEOUT:
            ap.put(ap.hold_point, ap.zero3, ap.hold_yaw)
            return
        pos = tg.pos + tg.vel * max(0.0, ap.t - tg.t)
        if self.filtered is None:
            self.filtered = pos.copy()
        else:
            k = min(1.0, dt / max(P["FLW_TGT_RS"], 1e-3))
            self.filtered += (pos - self.filtered) * k
        if math.hypot(tg.vel[0], tg.vel[1]) > 0.5:
            self.course = math.atan2(tg.vel[1], tg.vel[0])
        bearing = self.course + math.radians(P["FLW_TGT_FA"])
        want = self.filtered.copy()
        want[0] += P["FLW_TGT_DST"] * math.cos(bearing)
        want[1] += P["FLW_TGT_DST"] * math.sin(bearing)
        height = P["FLW_TGT_HT"] + (ap.home[2] - tg.pos[2] if int(P["FLW_TGT_ALT_M"]) == 2 else 0.0)
        want[2] = ap.home[2] - max(height, FOLLOW_MIN_HEIGHT)
        d = self.filtered[:2] - ap.est.pos[:2]
        yaw = math.atan2(d[1], d[0]) if math.hypot(*d) > 1.0 else ap.hold_yaw
        ap.hold_point, ap.hold_yaw = want, yaw
        # the point the position loop chases, no farther than its gain allows at FLW_TGT_MAX_VEL
        vmax = P["FLW_TGT_MAX_VEL"]
        reach = vmax / max(P["MPC_XY_P"], 1e-3)
        e = want[:2] - ap.est.pos[:2]
        dist = math.hypot(e[0], e[1])
        chase = want.copy()
        if dist > reach:
            chase[:2] = ap.est.pos[:2] + e * (reach / dist)
        v = tg.vel.copy()
        vh = math.hypot(v[0], v[1])
        if vh > vmax:
            v[:2] *= vmax / vh
        v[2] = 0.0
        ap.put(chase, v, yaw)
