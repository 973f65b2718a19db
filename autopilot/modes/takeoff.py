"""Takeoff (PX4 AUTO.TAKEOFF): climb vertically to the takeoff height, then Hold (or what was asked
meanwhile: a reposition or an orbit given during the run-up or the climb is flown from the top)."""

from __future__ import annotations

from collections.abc import Callable

from autopilot import mission as M
from autopilot.modes.base import MAIN_AUTO, SUB_TAKEOFF, FlightMode, register


def climb(ap, mode: FlightMode, alt: float, dt: float) -> bool:
    """Climb to ``alt`` above home over the lift-off point along ``mode.track``; True when there."""
    if mode.track is None:
        b = ap.hold_point.copy()
        b[2] = ap.home[2] - alt
        a = ap.est.pos.copy()
        a[:2] = b[:2]
        mode.track = ap.new_track(a, b, 10.0, v_up=ap.params["MPC_TKO_SPEED"])
    pos, vel = mode.track.step(dt)
    ap.put(pos, vel, ap.hold_yaw)
    return mode.track.done and abs(ap.height() - alt) < 0.5


@register
class Takeoff(FlightMode):
    name = "TAKEOFF"
    main, sub = MAIN_AUTO, SUB_TAKEOFF
    takes_off = True

    def __init__(self, ap) -> None:
        super().__init__(ap)
        self.track: M.Track | None = None
        self.alt = 0.0  # [m] above home (0: MIS_TAKEOFF_ALT)
        self.then: Callable[[], None] | None = None  # what to fly from the top

    def enter(self, previous) -> None:
        self.track = None

    def exit(self) -> None:
        self.then = None

    def setpoint(self, dt: float) -> None:
        ap = self.ap
        if climb(ap, self, self.alt or ap.params["MIS_TAKEOFF_ALT"], dt):
            target = self.track.b.copy()
            self.track = None
            then = self.then
            ap.event("takeoff_done")
            ap.switch("HOLD")
            ap.hold_point[2] = target[2]  # hold at the takeoff altitude, as PX4 does
            if then is not None:
                then()

    def taking_off(self) -> bool:
        return True
