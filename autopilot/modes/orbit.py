"""Orbit (MAV_CMD_DO_ORBIT; PX4 reports it as POSCTL sub mode ORBIT): circle a centre.

The vehicle first flies to the nearest point of the circle at the orbit's altitude, then a reference
point runs round the circle at the commanded speed (radius > 0 clockwise seen from above, < 0
counter-clockwise), with the centripetal acceleration and the tangential velocity fed forward. Yaw
(param3, ORBIT_YAW_BEHAVIOUR): 0 front to the centre, 1 the initial heading, 2 uncontrolled (kept),
3 along the tangent. Orbits (param4): 0 for ever; after that many the vehicle holds.
"""

from __future__ import annotations

import math

import numpy as np

from autopilot import mission as M
from autopilot.modes.base import FLAG_GUIDED, FLAG_STABILIZE, MAIN_POSCTL, FlightMode, register

SUB_ORBIT = 1


@register
class Orbit(FlightMode):
    name = "ORBIT"
    main, sub = MAIN_POSCTL, SUB_ORBIT
    flags = FLAG_GUIDED | FLAG_STABILIZE

    def __init__(self, ap) -> None:
        super().__init__(ap)
        self.centre = np.zeros(3)
        self.radius = 10.0
        self.speed = 2.0
        self.yaw_mode = 0
        self.turns = 0.0
        self.angle = 0.0
        self.swept = 0.0
        self.approach: M.Track | None = None
        self.yaw0 = 0.0

    def set(self, centre: np.ndarray, radius: float, speed: float, yaw_mode: int, turns: float) -> None:
        ap = self.ap
        self.centre = np.asarray(centre, dtype=float).copy()
        self.radius, self.speed, self.yaw_mode, self.turns = radius, speed, yaw_mode, turns
        p = ap.est.pos
        d = p[:2] - self.centre[:2]
        self.angle = math.atan2(d[1], d[0]) if math.hypot(*d) > 0.1 else 0.0
        r = abs(radius)
        on = np.array([self.centre[0] + r * math.cos(self.angle), self.centre[1] + r * math.sin(self.angle),
                       self.centre[2]])  # fmt: skip
        start = ap.ref_pos.copy() if ap.flying else p.copy()
        self.approach = ap.new_track(start, on, ap.mission.speed)
        self.swept = 0.0
        self.yaw0 = ap.est.euler()[2]

    def _yaw(self, pos: np.ndarray, direction: float) -> float:
        if self.yaw_mode == 0:
            d = self.centre[:2] - pos[:2]
            return math.atan2(d[1], d[0])
        if self.yaw_mode == 3:
            return self.angle + direction * math.pi / 2
        return self.yaw0 if self.yaw_mode == 1 else self.ap.hold_yaw

    def setpoint(self, dt: float) -> None:
        ap = self.ap
        direction = 1.0 if self.radius > 0 else -1.0
        if self.approach is not None:
            pos, vel = self.approach.step(dt)
            ap.put(pos, vel, self._yaw(pos, direction), acc=self.approach.accel_ned(), track=self.approach)
            if self.approach.done:
                self.approach = None
            return
        r = abs(self.radius)
        w = direction * self.speed / r
        if self.turns <= 0 or self.swept < 2 * math.pi * self.turns:
            self.angle += w * dt
            self.swept += abs(w) * dt
        else:
            w = 0.0
        ca, sa = math.cos(self.angle), math.sin(self.angle)
        pos = np.array([self.centre[0] + r * ca, self.centre[1] + r * sa, self.centre[2]])
        vel = np.array([-r * w * sa, r * w * ca, 0.0])
        acc = np.array([-r * w * w * ca, -r * w * w * sa, 0.0])
        yaw = self._yaw(pos, direction)
        ap.hold_point, ap.hold_yaw = pos, yaw
        ap.put(pos, vel, yaw, acc=acc, yaw_rate=w if self.yaw_mode in (0, 3) else 0.0)
