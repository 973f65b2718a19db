"""Position (PX4 POSCTL) and Altitude (PX4 ALTCTL): MANUAL_CONTROL sticks.

Sticks (x forward, y right, r yaw: -1..1; z throttle 0..1, 0.5 centre) within MPC_HOLD_DZ of centre
hold: in Position the vehicle brakes and holds the point, in Altitude it holds the height and lets the
horizontal velocity decay. Out of the dead zone x, y command a horizontal velocity in the heading frame
(up to MPC_VEL_MANUAL), z a climb or descent (up to MPC_Z_VEL_MAX_UP / _DN) and r a yaw rate (up to
MC_YAWRATE_MAX). On the ground, throttle above centre lifts off (PX4's stick takeoff). Without sticks
for COM_RC_LOSS_T the mode holds as with centred sticks. A throttle above centre during the rotor
run-up is remembered and lifts off once the rotor is at speed.
"""

from __future__ import annotations

import math

import numpy as np

from autopilot.modes.base import (
    FLAG_MANUAL,
    FLAG_STABILIZE,
    MAIN_ALTCTL,
    MAIN_POSCTL,
    ON_GROUND,
    FlightMode,
    register,
)


class Sticks(FlightMode):
    flags = FLAG_MANUAL | FLAG_STABILIZE
    hold_xy = True

    def __init__(self, ap) -> None:
        super().__init__(ap)
        self.yaw = 0.0
        self.was_moving = False
        self.asked_up = False

    def enter(self, previous) -> None:
        self.ap.brake_point()
        self.yaw = self.ap.hold_yaw
        self.was_moving = False

    def _sticks(self) -> tuple[float, float, float, float]:
        ap = self.ap
        st = ap.sticks
        if st is None or ap.t - st[4] > ap.params["COM_RC_LOSS_T"]:
            return 0.0, 0.0, 0.0, 0.0
        dz = ap.params["MPC_HOLD_DZ"]

        def shape(v: float) -> float:
            return 0.0 if abs(v) < dz else math.copysign((abs(v) - dz) / (1.0 - dz), v)

        return shape(st[0]), shape(st[1]), shape(2.0 * st[2] - 1.0), shape(st[3])

    def wants_flight(self) -> bool:
        up = self._sticks()[2] > 0.0 or self.asked_up
        self.asked_up = False
        return up

    def new_sticks(self) -> None:
        """Sticks arrived: a throttle above centre during the run-up is remembered (a takeoff request)."""
        ap = self.ap
        if ap.phase in ON_GROUND and ap.armed and self._sticks()[2] > 0.0:
            self.asked_up = True

    def setpoint(self, dt: float) -> None:
        ap = self.ap
        P = ap.params
        x, y, z, r = self._sticks()
        rate = r * math.radians(P["MC_YAWRATE_MAX"])
        self.yaw = (self.yaw + rate * dt + math.pi) % (2.0 * math.pi) - math.pi
        psi = ap.est.euler()[2]
        c, s = math.cos(psi), math.sin(psi)
        v_max = P["MPC_VEL_MANUAL"]
        vn, ve = v_max * (c * x - s * y), v_max * (s * x + c * y)
        vd = -z * P["MPC_Z_VEL_MAX_UP"] if z > 0 else -z * P["MPC_Z_VEL_MAX_DN"]
        moving_xy = x != 0.0 or y != 0.0
        if moving_xy or not self.hold_xy:
            ap.hold_point[:2] = ap.est.pos[:2]
        elif self.was_moving:  # sticks released: brake and hold where the vehicle comes to rest
            ap.brake_point(keep_height=True)
        self.was_moving = moving_xy
        if z != 0.0:
            ap.hold_point[2] = ap.est.pos[2]
        ap.hold_yaw = self.yaw
        pos_xy = self.hold_xy and not moving_xy
        ap.put(ap.hold_point, np.array([vn, ve, vd]), self.yaw, pos_xy=pos_xy, pos_z=z == 0.0, yaw_rate=rate)


@register
class Position(Sticks):
    name = "POSCTL"
    main = MAIN_POSCTL


@register
class Altitude(Sticks):
    name = "ALTCTL"
    main = MAIN_ALTCTL
    hold_xy = False
