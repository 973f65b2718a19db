"""Land (PX4 AUTO.LAND): descend over the point where it was entered; touchdown disarms."""

from __future__ import annotations

import numpy as np

from autopilot.modes.base import MAIN_AUTO, SUB_LAND, FlightMode, register


def descend(ap) -> None:
    """Descend over the hold point: fast above MPC_LAND_ALT1, then at MPC_LAND_SPEED."""
    P = ap.params
    vd = P["MPC_Z_VEL_MAX_DN"] if ap.height() > P["MPC_LAND_ALT1"] else P["MPC_LAND_SPEED"]
    ap.put(ap.hold_point, np.array([0.0, 0.0, vd]), ap.hold_yaw, pos_z=False)


@register
class Land(FlightMode):
    name = "LAND"
    main, sub = MAIN_AUTO, SUB_LAND
    needs_position = False  # the failsafe landing of a diverged estimate flies it

    def enter(self, previous) -> None:
        ap = self.ap
        ap.hold_point = ap.est.pos.copy()
        ap.hold_yaw = ap.est.euler()[2]

    def setpoint(self, dt: float) -> None:
        descend(self.ap)

    def landing(self) -> bool:
        return True
