"""Follow target (PX4 AUTO.FOLLOW_TARGET): follow FOLLOW_TARGET positions at a distance and height.

The vehicle keeps FLW_TGT_DST [m] from the target, at the angle FLW_TGT_FA [deg] from the target's
course (0 in front, 90 to its right, 180 behind: PX4's convention and default), at FLW_TGT_HT [m]
above home (FLW_TGT_ALT_M 0) or above the target's own altitude (FLW_TGT_ALT_M 2: its GPS
altitude), never lower than FOLLOW_MIN_HEIGHT above home; the target's position is smoothed with
the time constant FLW_TGT_RS [s] and predicted with its velocity, and the vehicle's speed is limited
to FLW_TGT_MAX_VEL.
Without a target message for 2 s it holds where it is. As in PX4 the mode takes off by itself: on
entry, on the ground too, it first climbs over where it is to within FOLLOW_CLIMB_BAND of the follow
height, and only then moves horizontally.
"""

from __future__ import annotations

import math

import numpy as np

from autopilot.modes.base import MAIN_AUTO, FlightMode, register

SUB_FOLLOW_TARGET = 8
FOLLOW_MIN_HEIGHT = 3.0  # [m] above home: a target below the vehicle's start is not followed into the ground
TARGET_TIMEOUT = 2.0  # [s]
FOLLOW_CLIMB_BAND = 3.0  # [m] below the follow height the vehicle climbs vertically first


@register
class Follow(FlightMode):
    name = "FOLLOW"
    main, sub = MAIN_AUTO, SUB_FOLLOW_TARGET
    takes_off = True

    def __init__(self, ap) -> None:
        super().__init__(ap)
        self.filtered: np.ndarray | None = None
        self.course = 0.0

    def enter(self, previous) -> None:
        self.filtered = None
        self.ap.brake_point()

    def _height(self) -> float:
        """The follow height above home [m] (FLW_TGT_ALT_M 2: above the target's altitude)."""
        ap, tg = self.ap, self.ap.target
        h = ap.params["FLW_TGT_HT"]
        if int(ap.params["FLW_TGT_ALT_M"]) == 2 and tg is not None:
            h += ap.home[2] - tg.pos[2]
        return max(h, FOLLOW_MIN_HEIGHT)

    def setpoint(self, dt: float) -> None:
        ap = self.ap
        P = ap.params
        tg = ap.target
        height = self._height()
        if ap.height() < height - FOLLOW_CLIMB_BAND or tg is None or ap.t - tg.t > TARGET_TIMEOUT:
            climb = ap.hold_point.copy()  # over where it is, up to the follow height first
            climb[2] = min(climb[2], ap.home[2] - height) if ap.height() < height else climb[2]
            ap.hold_point = climb
            ap.put(climb, ap.zero3, ap.hold_yaw)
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
        want[2] = ap.home[2] - height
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
