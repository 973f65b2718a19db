"""The one table of the autopilot's gains and limits, PX4 parameter names where PX4 has one.

Each entry: name, default, minimum, maximum, unit, description. Gains whose default is ``None`` are
derived from the vehicle's linearized model by :func:`autopilot.control.derive_gains` (see
docs/autopilot.md); a value set by the user replaces the derived one. ``ParamTable`` keeps the values,
range-checks every set and packs the controller's float64 array, so the MAVLink PARAM protocol can
list, read and set exactly these names.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Param:
    name: str
    default: float | None
    lo: float
    hi: float
    unit: str
    doc: str
    integer: bool = False  # INT32 where PX4 has an integer parameter (else REAL32)


def Int(name: str, default: int, lo: int, hi: int, unit: str, doc: str) -> Param:
    """An integer parameter (MAV_PARAM_TYPE_INT32, as PX4 types it)."""
    return Param(name, float(default), float(lo), float(hi), unit, doc, integer=True)


TABLE: tuple[Param, ...] = (
    # --- body rate -> cyclic ---------------------------------------------------------------------
    Param("MC_ROLLRATE_P", None, 0.0, 1.0, "1/(rad/s)", "roll-rate error to delta_lat"),
    Param("MC_PITCHRATE_P", None, 0.0, 1.0, "1/(rad/s)", "pitch-rate error to delta_lon"),
    Param(
        "HELI_FLAP_LAT_B",
        None,
        0.0,
        50.0,
        "1/rad",
        "estimated b_s flapping to delta_lat (rotor-mode damping)",
    ),
    Param("HELI_FLAP_LAT_A", None, -20.0, 20.0, "1/rad", "estimated a_s flapping to delta_lat"),
    Param(
        "HELI_FLAP_LON_A",
        None,
        0.0,
        50.0,
        "1/rad",
        "estimated a_s flapping to delta_lon (rotor-mode damping)",
    ),
    Param("HELI_FLAP_LON_B", None, -20.0, 20.0, "1/rad", "estimated b_s flapping to delta_lon"),
    # --- attitude -> body rate -------------------------------------------------------------------
    Param("MC_ROLL_P", None, 0.0, 40.0, "1/s", "roll error to roll-rate setpoint"),
    Param("MC_PITCH_P", None, 0.0, 40.0, "1/s", "pitch error to pitch-rate setpoint"),
    Param("HELI_ATT_I", None, 0.0, 5.0, "1/(rad*s)", "attitude-error integrator to cyclic (trim error)"),
    Param("HELI_ATT_I_MAX", 0.1, 0.0, 0.5, "1", "cyclic authority of the attitude integrator"),
    Param("MC_ROLLRATE_MAX", 90.0, 5.0, 360.0, "deg/s", "body roll-rate limit"),
    Param("MC_PITCHRATE_MAX", 90.0, 5.0, 360.0, "deg/s", "body pitch-rate limit"),
    # --- heading -> yaw rate -> pedal (the helicopter's yaw gyro closes the rate loop, Eq 49) ------
    Param("MC_YAW_P", 2.0, 0.0, 10.0, "1/s", "heading error to yaw-rate setpoint"),
    Param("MC_YAWRATE_MAX", 60.0, 5.0, 200.0, "deg/s", "yaw-rate limit"),
    Param("HELI_PED_FF", None, -1.0, 1.0, "1/(rad/s)", "yaw-rate setpoint to delta_ped (1 / K_a)"),
    # --- velocity -> attitude and collective -----------------------------------------------------
    Param("MPC_XY_VEL_P_ACC", None, 0.0, 10.0, "1/s", "horizontal velocity error to acceleration"),
    Param("MPC_XY_VEL_I_ACC", None, 0.0, 10.0, "1/s^2", "horizontal velocity integrator"),
    Param("MPC_XY_VEL_I_MAX", 3.0, 0.0, 10.0, "m/s^2", "horizontal integrator limit"),
    Param("MPC_Z_VEL_P_ACC", None, 0.0, 1.0, "1/(m/s)", "vertical velocity error to delta_col"),
    Param("MPC_Z_VEL_I_ACC", None, 0.0, 2.0, "1/m", "vertical velocity integrator to delta_col"),
    Param("MPC_Z_VEL_I_MAX", 0.25, 0.0, 1.0, "1", "collective authority of the vertical integrator"),
    Param("MPC_TILTMAX_AIR", 30.0, 5.0, 45.0, "deg", "tilt limit"),
    # --- position -> velocity --------------------------------------------------------------------
    Param("MPC_XY_P", None, 0.0, 5.0, "1/s", "horizontal position error to velocity"),
    Param("MPC_Z_P", None, 0.0, 5.0, "1/s", "vertical position error to climb rate"),
    Param("MPC_XY_VEL_MAX", 16.0, 0.5, 20.0, "m/s", "horizontal speed limit"),
    Param("MPC_XY_CRUISE", 5.0, 0.5, 20.0, "m/s", "default mission speed"),
    Param("MPC_ACC_HOR", 3.0, 0.5, 8.0, "m/s^2", "horizontal setpoint acceleration"),
    Param("MPC_Z_VEL_MAX_UP", 3.0, 0.2, 5.0, "m/s", "climb-rate limit"),
    Param("MPC_Z_VEL_MAX_DN", 1.5, 0.2, 4.0, "m/s", "descent-rate limit"),
    Param("MPC_ACC_UP_MAX", 2.0, 0.2, 8.0, "m/s^2", "vertical setpoint acceleration"),
    Param("MPC_TKO_SPEED", 1.0, 0.2, 3.0, "m/s", "takeoff climb rate"),
    Param("MPC_LAND_SPEED", 0.35, 0.1, 1.5, "m/s", "final descent rate"),
    Param("MPC_LAND_ALT1", 3.0, 0.5, 20.0, "m", "height below which landing slows to MPC_LAND_SPEED"),
    # --- missions, modes, arming -----------------------------------------------------------------
    Param("MIS_TAKEOFF_ALT", 5.0, 1.0, 100.0, "m", "takeoff height above home"),
    Param("RTL_RETURN_ALT", 10.0, 1.0, 100.0, "m", "return height above home"),
    Param("RTL_DESCEND_ALT", 5.0, 1.0, 100.0, "m", "height to descend to over home before landing"),
    Param("NAV_ACC_RAD", 1.0, 0.1, 20.0, "m", "default waypoint acceptance radius"),
    Param("COM_SPOOLUP_TIME", 8.5, 0.0, 30.0, "s", "rotor run-up before lift-off (the SITL governor: 8 s)"),
    Param("COM_DISARM_LAND", 1.0, 0.0, 20.0, "s", "time on the ground after touchdown before disarming"),
    Param("COM_ARM_EKF_POS", 1.5, 0.1, 5.0, "m", "pre-arm: position standard deviation limit"),
    Param("COM_OF_LOSS_T", 1.0, 0.1, 60.0, "s", "offboard setpoint loss timeout (then Hold)"),
    Int("COM_DL_LOSS_T", 10, 1, 300, "s", "GCS heartbeat loss timeout (then Hold)"),
    Param("HELI_DLL_RTL_T", 10.0, 0.0, 300.0, "s", "Hold time after a GCS link loss before RTL"),
    Int("COM_POS_FS_DELAY", 1, 1, 100, "s", "GPS fix loss timeout (then level and descend)"),
    Param("COM_RC_LOSS_T", 0.5, 0.0, 35.0, "s", "manual control (sticks) loss timeout: then centred"),
    # --- stick modes (Position, Altitude) and offboard thrust -----------------------------------
    Param("MPC_VEL_MANUAL", 5.0, 1.0, 20.0, "m/s", "horizontal speed at full stick in Position mode"),
    Param("MPC_HOLD_DZ", 0.1, 0.0, 0.5, "1", "stick dead zone around centre"),
    Param("MPC_THR_HOVER", 0.5, 0.1, 0.8, "1", "offboard thrust that hovers (SET_ATTITUDE_TARGET)"),
    # --- geofence (PX4 GF_*): breach action 0 none, 1 warning, 2 Hold, 3 RTL, 5 Land ----------
    Int("GF_ACTION", 2, 0, 5, "", "geofence breach action"),
    Param("GF_MAX_HOR_DIST", 0.0, 0.0, 10000.0, "m", "maximum horizontal distance from home (0: off)"),
    Param("GF_MAX_VER_DIST", 0.0, 0.0, 1000.0, "m", "maximum height above home (0: off)"),
    # --- follow target (PX4 FLW_TGT_*) -----------------------------------------------------------
    Param("FLW_TGT_HT", 8.0, 1.0, 100.0, "m", "follow height"),
    Param("FLW_TGT_DST", 8.0, 1.0, 100.0, "m", "follow distance from the target"),
    Param("FLW_TGT_FA", 180.0, -180.0, 180.0, "deg", "follow angle from the target's course (180 behind)"),
    Int("FLW_TGT_ALT_M", 0, 0, 2, "", "follow altitude: 0 height above home, 2 above the target's"),
    Param("FLW_TGT_RS", 0.1, 0.0, 1.0, "s", "target position smoothing time constant"),
    Param("FLW_TGT_MAX_VEL", 5.0, 0.0, 20.0, "m/s", "follow speed limit"),
    # --- system ------------------------------------------------------------------------------------
    Int("SYS_FAILURE_EN", 0, 0, 1, "", "failure injection (MAV_CMD_INJECT_FAILURE) enabled"),
    # --- estimator divergence (then Land without horizontal position control) -------------------
    Param(
        "HELI_EKF_REJ_T",
        2.0,
        0.4,
        30.0,
        "s",
        "GPS innovations failing the estimator's gate on every fix, with a 3D fix, for this long",
    ),
    Param("COM_POS_FS_EPH", 5.0, 0.5, 100.0, "m", "horizontal position standard deviation limit"),
    Param("COM_VEL_FS_EVH", 1.0, 0.1, 20.0, "m/s", "horizontal velocity standard deviation limit"),
)

INDEX: dict[str, int] = {p.name: i for i, p in enumerate(TABLE)}
BY_NAME: dict[str, Param] = {p.name: p for p in TABLE}


class ParamError(ValueError):
    """A parameter name or value the table does not accept."""


class ParamTable:
    """Values of :data:`TABLE`; ``derived`` supplies the defaults the table leaves to the model."""

    def __init__(
        self, derived: dict[str, float], check: Callable[[dict[str, float]], str] | None = None,
        checked: frozenset[str] = frozenset(),
    ) -> None:  # fmt: skip
        """``check(values by name)`` says why a set of values cannot be flown ("" when it can): asked
        before any of the ``checked`` parameters changes (e.g. that the loops stay stable)."""
        self.check = check
        self.checked = checked
        self.values = np.empty(len(TABLE))
        for i, p in enumerate(TABLE):
            v = p.default if p.default is not None else derived[p.name]
            self.values[i] = v
        self.defaults = self.values.copy()
        self.version = 0
        # the values as Python floats by name: read every sensor frame, so kept apart from the array
        self._by_name: dict[str, float] = dict(zip(INDEX, self.values.tolist(), strict=True))

    def __getitem__(self, name: str) -> float:
        return self._by_name[name]

    def set(self, name: str, value: float) -> float:
        """Set ``name`` to ``value`` after checking the name, finiteness and range; returns it."""
        if name not in INDEX:
            raise ParamError(f"unknown parameter {name!r}")
        p = BY_NAME[name]
        if not math.isfinite(value) or not p.lo <= value <= p.hi:
            raise ParamError(f"{name} = {value:g} outside [{p.lo:g}, {p.hi:g}] {p.unit}")
        if p.integer and value != int(value):
            raise ParamError(f"{name} = {value:g} is not an integer")
        if self.check is not None and name in self.checked:
            why = self.check({**self._by_name, name: float(value)})
            if why:
                raise ParamError(f"{name}={value:g} unstable ({why})")
        self.values[INDEX[name]] = float(value)
        self._by_name[name] = float(value)
        self.version += 1
        return float(value)

    def items(self) -> list[tuple[str, float]]:
        return [(p.name, float(self.values[i])) for i, p in enumerate(TABLE)]
