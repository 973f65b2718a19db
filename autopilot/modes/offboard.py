"""Offboard (PX4 OFFBOARD): position, velocity, yaw and yaw-rate setpoints (SET_POSITION_TARGET_*),
or attitude and thrust (SET_ATTITUDE_TARGET), streamed by the ground station; Hold when they stop."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from autopilot.modes.base import FLAG_GUIDED, FLAG_STABILIZE, MAIN_OFFBOARD, FlightMode, register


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

    def allowed(self) -> str:
        ap = self.ap
        return "" if ap.t - ap.offboard.t <= ap.params["COM_OF_LOSS_T"] else "no offboard setpoint"

    def enter(self, previous) -> None:
        self.yaw = self.ap.est.euler()[2]

    def wants_flight(self) -> bool:
        """As PX4: lift off when the setpoint asks to go up (a position above, a climb, thrust)."""
        ap, sp = self.ap, self.ap.offboard
        if sp.attitude is not None:
            return sp.thrust > 0.5 * ap.params["MPC_THR_HOVER"]
        if sp.pos is not None and sp.pos[2] < ap.est.pos[2] - 0.2:
            return True
        return sp.vel is not None and sp.pos is None and sp.vel[2] < -0.3

    def setpoint(self, dt: float) -> None:
        ap = self.ap
        sp = ap.offboard
        if ap.t - sp.t > ap.params["COM_OF_LOSS_T"]:
            ap.say(4, "Offboard setpoint lost: Hold")
            ap.switch("HOLD")
            ap.put(ap.hold_point, ap.zero3, ap.hold_yaw)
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
