"""Return (PX4 AUTO.RTL): climb to RTL_RETURN_ALT, fly home (or to the nearest rally point), land."""

from __future__ import annotations

import math
from enum import IntEnum

from autopilot import mission as M
from autopilot.modes.base import MAIN_AUTO, SUB_RTL, FlightMode, register
from autopilot.modes.land import descend


class RtlStage(IntEnum):
    CLIMB = 0
    RETURN = 1
    LAND = 2


class ReturnPath:
    """The return's three stages; flown by the RTL mode and by a mission's RETURN_TO_LAUNCH item."""

    def __init__(self, ap) -> None:
        self.ap = ap
        self.stage = RtlStage.CLIMB
        self.track: M.Track | None = None

    def start(self) -> None:
        self.stage = RtlStage.CLIMB
        self.track = None

    def setpoint(self, dt: float) -> None:
        ap = self.ap
        P = ap.params
        if self.stage == RtlStage.CLIMB:
            alt = max(P["RTL_RETURN_ALT"], ap.height())
            if self.track is None:
                a = ap.est.pos.copy()
                b = a.copy()
                b[2] = ap.home[2] - alt
                self.track = ap.new_track(a, b, 10.0)
            pos, vel = self.track.step(dt)
            ap.put(pos, vel, ap.hold_yaw)
            if self.track.done:
                self.stage = RtlStage.RETURN
                self.track = None
        elif self.stage == RtlStage.RETURN:
            if self.track is None:
                a = ap.ref_pos.copy()
                b = ap.return_point().copy()
                b[2] = a[2]
                self.track = ap.new_track(a, b, P["MPC_XY_CRUISE"])
                d = b - a
                if math.hypot(d[0], d[1]) > 2.0:
                    ap.hold_yaw = math.atan2(d[1], d[0])
            pos, vel = self.track.step(dt)
            ap.put(pos, vel, ap.hold_yaw, acc=self.track.accel_ned(), track=self.track)
            e = ap.est.pos - self.track.b
            if self.track.done and math.hypot(e[0], e[1]) < P["NAV_ACC_RAD"]:
                self.stage = RtlStage.LAND
                ap.hold_point = self.track.b.copy()
                self.track = None
                ap.event("rtl_home")
        else:
            descend(ap)

    @property
    def landing(self) -> bool:
        return self.stage == RtlStage.LAND


@register
class Rtl(FlightMode):
    name = "RTL"
    main, sub = MAIN_AUTO, SUB_RTL

    def __init__(self, ap) -> None:
        super().__init__(ap)
        self.path = ReturnPath(ap)

    def allowed(self) -> str:
        ap = self.ap
        return "" if ap.armed and ap.home is not None else "not armed"

    def enter(self, previous) -> None:
        self.path.start()

    def setpoint(self, dt: float) -> None:
        self.path.setpoint(dt)

    def landing(self) -> bool:
        return self.path.landing
