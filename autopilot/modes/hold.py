"""Hold (PX4 AUTO.LOITER, also AUTO.READY): hold a point; DO_REPOSITION flies a track to a new one."""

from __future__ import annotations

import math

import numpy as np

from autopilot import mission as M
from autopilot.modes.base import MAIN_AUTO, SUB_LOITER, SUB_READY, FlightMode, register


@register
class Hold(FlightMode):
    name = "HOLD"
    main, sub = MAIN_AUTO, SUB_LOITER
    also = ((MAIN_AUTO, SUB_READY),)

    def __init__(self, ap) -> None:
        super().__init__(ap)
        self.track: M.Track | None = None  # a reposition under way
        self.goto_yaw = 0.0

    def enter(self, previous) -> None:
        self.track = None
        self.ap.brake_point()

    def goto(self, target: np.ndarray, yaw: float | None) -> None:
        """Fly to ``target`` (NED) at the mission speed and hold there (DO_REPOSITION)."""
        ap = self.ap
        start = ap.ref_pos.copy() if ap.flying else ap.est.pos.copy()
        self.track = ap.new_track(start, np.asarray(target, dtype=float), ap.mission.speed)
        d = self.track.b - start
        if yaw is not None and math.isfinite(yaw):
            self.goto_yaw = float(yaw)
        elif math.hypot(d[0], d[1]) > 2.0:
            self.goto_yaw = math.atan2(d[1], d[0])
        else:
            self.goto_yaw = ap.hold_yaw
        ap.hold_point = self.track.b.copy()
        ap.hold_yaw = self.goto_yaw

    def setpoint(self, dt: float) -> None:
        ap, tr = self.ap, self.track
        if tr is None:
            ap.put(ap.hold_point, ap.zero3, ap.hold_yaw)
            return
        pos, vel = tr.step(dt)
        ap.put(pos, vel, self.goto_yaw, acc=tr.accel_ned(), track=tr)
        if tr.done:
            self.track = None

    def holding(self) -> bool:
        return self.track is None
