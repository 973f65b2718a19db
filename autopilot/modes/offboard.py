"""Offboard (PX4 OFFBOARD): position, velocity, yaw and yaw-rate setpoints (SET_POSITION_TARGET_*),
or attitude and thrust (SET_ATTITUDE_TARGET), streamed by the ground station; Hold when they stop.

On the ground, as in PX4, the vehicle lifts off when the setpoint asks to go up (a position 0.2 m
above, a climb faster than 0.3 m/s, thrust). A setpoint that asked to go up during the rotor run-up is
a takeoff request too: it is remembered and flown once the rotor is at speed; if the setpoint by then
no longer climbs (a script that timed its climb for a quick spool-up), the vehicle first climbs to
MIS_TAKEOFF_ALT over the lift-off point (reported as TAKEOFF) and then follows the setpoints.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from autopilot import mission as M
from autopilot.modes.base import FLAG_GUIDED, FLAG_STABILIZE, MAIN_OFFBOARD, ON_GROUND, FlightMode, register
from autopilot.modes.takeoff import climb


@dataclass
class Setpoint:
    """The last offboard setpoint (NED): position and/or velocity, yaw or yaw rate, or an attitude."""

    pos: np.ndarray | None = None
    vel: np.ndarray | None = None
    yaw: float | None = None
    yaw_rate: float | None = None  # [rad/s]
    attitude: tuple[float, float, float] | None = None  # (roll, pitch, yaw) [rad]
    thrust: float = 0.0  # 0..1 of full thrust, MPC_THR_HOVER hovers (with ``attitude``)
    t: float = -1e9


@register
class Offboard(FlightMode):
    name = "OFFBOARD"
    main = MAIN_OFFBOARD
    flags = FLAG_GUIDED | FLAG_STABILIZE

    def __init__(self, ap) -> None:
        super().__init__(ap)
        self.yaw = 0.0  # the heading a yaw-rate setpoint integrates
        self.asked_up = False  # a setpoint asked to go up during the run-up
        self.climb_first = False  # lifting off on that request: climb to MIS_TAKEOFF_ALT first
        self.track: M.Track | None = None

    def allowed(self) -> str:
        ap = self.ap
        return "" if ap.t - ap.offboard.t <= ap.params["COM_OF_LOSS_T"] else "no offboard setpoint"

    def enter(self, previous) -> None:
        self.yaw = self.ap.est.euler()[2]
        self.asked_up = self.climb_first = False
        self.track = None

    def asks_up(self, sp: Setpoint) -> bool:
        """As PX4's takeoff check: a position above, a climb, or thrust to lift off."""
        ap = self.ap
        if sp.attitude is not None:
            return sp.thrust > 0.5 * ap.params["MPC_THR_HOVER"]
        if sp.pos is not None and sp.pos[2] < ap.est.pos[2] - 0.2:
            return True
        return sp.vel is not None and sp.pos is None and sp.vel[2] < -0.3

    def new_setpoint(self, sp: Setpoint) -> None:
        """A setpoint arrived: remember a request to go up made during the run-up."""
        if self.ap.phase in ON_GROUND and self.ap.armed and self.asks_up(sp):
            self.asked_up = True

    def wants_flight(self) -> bool:
        up = self.asks_up(self.ap.offboard)
        if up or self.asked_up:
            self.climb_first = not up and self.ap.offboard.attitude is None
            self.asked_up = False
            return True
        return False

    def taking_off(self) -> bool:
        return self.climb_first

    def setpoint(self, dt: float) -> None:
        ap = self.ap
        sp = ap.offboard
        if ap.t - sp.t > ap.params["COM_OF_LOSS_T"]:
            ap.say(4, "Offboard setpoint lost: Hold")
            ap.switch("HOLD")
            ap.put(ap.hold_point, ap.zero3, ap.hold_yaw)
            return
        if self.climb_first:
            if climb(ap, self, ap.params["MIS_TAKEOFF_ALT"], dt):
                self.climb_first, self.track = False, None
                ap.event("takeoff_done")
            return
        rate = 0.0
        if sp.yaw_rate is not None:  # the heading turns at the rate; the heading loop follows it
            rate = sp.yaw_rate
            self.yaw = (self.yaw + rate * dt + math.pi) % (2.0 * math.pi) - math.pi
            yaw = self.yaw
        else:
            yaw = sp.yaw if sp.yaw is not None else ap.hold_yaw
            self.yaw = yaw
        if sp.attitude is not None:
            roll, pitch, yaw_att = sp.attitude
            ap.put(ap.est.pos, ap.zero3, yaw_att if sp.yaw_rate is None else yaw, pos_xy=False, pos_z=False,
                   yaw_rate=rate, attitude=(roll, pitch, ap.thrust_collective(sp.thrust)))  # fmt: skip
        elif sp.pos is not None:
            ap.put(sp.pos, sp.vel if sp.vel is not None else ap.zero3, yaw, yaw_rate=rate)
        else:
            # velocity control: the reference integrates the velocity setpoint, position loop off
            ap.put(ap.est.pos, sp.vel, yaw, pos_xy=False, pos_z=False, yaw_rate=rate)
