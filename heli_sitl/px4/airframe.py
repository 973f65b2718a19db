"""The PX4 SITL airframe of a vehicle: its parameters derived from the model, and the script.

PX4's helicopter mixing (``ActuatorEffectivenessHelicopter``, ``CA_AIRFRAME`` 11: the tail is a
servo) sends, in ``PWM_MAIN_FUNCn`` order, the main motor's throttle (Motor1, 0..1), the tail servo
(Servo1) and the swashplate servos (Servo2..). The airframe places them so that the SITL's
``px4-helicopter-servos`` input map reads them back:

- outputs: ``PWM_MAIN_FUNC1`` 101 (main rotor), 2: 201 (tail), 3..5: 202..204 (plate);
- swashplate: H3-120, the odd servo aft (``CA_SP0_ANGn`` 60, 180, 300 deg clockwise from the
  front), unit arms, no trims, no servo linearisation (``CA_MAX_SVO_THROW`` 0);
- collective curve ``CA_HELI_PITCH_C0..4``: the collective (``-delta_col``) at which the main
  rotor's thrust at standstill is proportional to PX4's thrust setpoint, the hover trim's thrust
  at ``MPC_THR_HOVER`` (0.5): zero thrust at 0, twice the hover thrust at 1 (Eqs 9-14 solved for
  the collective, :func:`collective_for_thrust`);
- throttle curve 1 (the governor holds the nominal speed once PX4's spool-up is done);
- rate and attitude gains of the bundled autopilot's hover linearization (roll/pitch LQR written
  as a cascade; yaw: feed-forward through the model's yaw gyro, steady ``r = K_a delta_ped``);
- ``EKF2_GPS_DELAY`` the SITL's GPS latency [ms].

PX4's SITL start-up sources the airframe, then ``px4-rc.simulator``, whose ``param set-default
EKF2_GPS_DELAY 10`` would replace a default set here: the delay is therefore ``param set``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

from heli_sitl.model import state as S
from heli_sitl.model.params import Vehicle

SWASH_ANGLES_DEG = (60.0, 180.0, 300.0)  # H3-120, odd servo aft; PX4: clockwise from the front
THR_HOVER = 0.5  # MPC_THR_HOVER: PX4's thrust setpoint at hover
CURVE_POINTS = 5  # CA_HELI_PITCH_C0..4, equally spaced over thrust 0..1

# (name, value, comment) lines that do not depend on the vehicle
_FIXED: tuple[tuple[str, float, str], ...] = (
    ("CA_AIRFRAME", 11, "helicopter, tail servo (the tail rotor is driven from the main rotor)"),
    ("PWM_MAIN_FUNC1", 101, "Motor 1: main rotor throttle (the SITL's governor setpoint)"),
    ("PWM_MAIN_FUNC2", 201, "Servo 1: tail rotor pitch"),
    ("PWM_MAIN_FUNC3", 202, "Servo 2: swashplate servo 0"),
    ("PWM_MAIN_FUNC4", 203, "Servo 3: swashplate servo 1"),
    ("PWM_MAIN_FUNC5", 204, "Servo 4: swashplate servo 2"),
    ("CA_SP0_COUNT", 3, "three swashplate servos (H3-120)"),
    *((f"CA_SP0_ANG{i}", a, "") for i, a in enumerate(SWASH_ANGLES_DEG)),
    *((f"CA_SP0_ARM_L{i}", 1.0, "") for i in range(3)),
    *((f"CA_SV_CS{i}_TRIM", 0.0, "") for i in range(3)),
    ("CA_MAX_SVO_THROW", 0.0, "no servo linearisation"),
    *((f"CA_HELI_THR_C{i}", 1.0, "") for i in range(CURVE_POINTS)),
    ("CA_HELI_YAW_CP_S", 0.0, "no collective-to-tail feed-forward: the model's yaw gyro holds r"),
    ("CA_HELI_YAW_TH_S", 0.0, ""),
    ("MPC_THR_HOVER", THR_HOVER, ""),
    ("COM_SPOOLUP_TIME", 10.0, "PX4's helicopter default; the SITL's rotor follows the throttle ramp"),
)


def collective_for_thrust(vehicle: Vehicle, T_mr: float) -> float:
    """PX4's collective (``-delta_col``) at which the main rotor gives ``T_mr`` [N] at standstill
    and nominal speed: Eqs 9, 10 and 13 solved for theta_col with no inflow from motion
    (``v_i = sqrt(T / (2 rho pi R^2))``, ``w_bl = 2/3 Omega R theta_col``), then Eq 14."""
    rho, R, Om = vehicle["rho"], vehicle["R_mr"], vehicle["Omega_mr"]
    k = rho * Om * R * R * vehicle["C_la_mr"] * vehicle["b_mr"] * vehicle["c_mr"] / 4.0  # Eq 9
    v_i = math.sqrt(T_mr / (2.0 * rho * math.pi * R * R))  # Eq 10 at hover
    theta = 1.5 * (T_mr / k + v_i) / (Om * R)  # Eqs 9, 13
    return -(theta - vehicle["theta_col_0"]) / vehicle["K_col"]  # Eq 14, collective = -delta_col


def hover_thrust(vehicle: Vehicle) -> float:
    """The main rotor's thrust [N] at the hover trim's collective, at standstill (Eqs 9-14)."""
    from heli_sitl.model import main_rotor
    from heli_sitl.model.trim import trim

    tr = trim(vehicle)
    theta = main_rotor.theta_col(float(tr.u[S.DELTA_COL]), vehicle["K_col"], vehicle["theta_col_0"])
    T, _ = main_rotor.thrust_inflow(
        0.0, 0.0, 0.0, 0.0, 0.0, theta, vehicle["Omega_mr"], vehicle["R_mr"], vehicle["C_la_mr"],
        vehicle["b_mr"], vehicle["c_mr"], vehicle["rho"], vehicle["v_i_mr_0"], 1.0,
    )  # fmt: skip
    return float(T)


def derive(vehicle: Vehicle, gps_latency_s: float = 0.15) -> dict[str, float]:
    """The airframe's parameters for ``vehicle`` (see the module docstring), in script order."""
    from autopilot.control import derive_gains

    T_hover = hover_thrust(vehicle)
    g = derive_gains(vehicle)
    out: dict[str, float] = {k: float(v) for k, v, _ in _FIXED}
    for i in range(CURVE_POINTS):  # thrust setpoint i / 4: thrust proportional, hover at THR_HOVER
        thrust = i / (CURVE_POINTS - 1)
        out[f"CA_HELI_PITCH_C{i}"] = collective_for_thrust(vehicle, T_hover * thrust / THR_HOVER)
    out.update(
        MC_ROLLRATE_P=g["MC_ROLLRATE_P"],
        MC_PITCHRATE_P=g["MC_PITCHRATE_P"],
        MC_ROLL_P=g["MC_ROLL_P"],
        MC_PITCH_P=g["MC_PITCH_P"],
        MC_YAWRATE_P=0.0,
        MC_YAWRATE_I=0.0,
        MC_YAWRATE_FF=abs(g["HELI_PED_FF"]),
        EKF2_GPS_DELAY=round(gps_latency_s * 1000.0),
    )
    return out


def _fmt(v: float) -> str:
    return str(int(v)) if float(v).is_integer() else f"{v:.4g}"


def render(params: Mapping[str, float], vehicle_name: str = "HeLion") -> str:
    """The airframe script (PX4 posix ``init.d-posix/airframes`` form) for ``params``."""
    notes = {k: c for k, _, c in _FIXED if c}
    lines = [
        "#!/bin/sh",
        "#",
        f"# @name {vehicle_name} (heli-sitl)",
        "#",
        "# @type Helicopter",
        "# @class Copter",
        "#",
        "# @output Motor1 main rotor throttle",
        "# @output Servo1 tail rotor pitch servo",
        "# @output Servo2 swashplate servo 0 (60 deg)",
        "# @output Servo3 swashplate servo 1 (180 deg)",
        "# @output Servo4 swashplate servo 2 (300 deg)",
        "#",
        "# The heli-sitl model of this helicopter, flown by PX4 over its simulator protocol",
        "# (heli-sitl sim --inputs px4-helicopter-servos). Written by heli_sitl.px4.airframe from the",
        "# model; the SITL reads the outputs and the swashplate from this file.",
        "#",
        "",
        ". ${R}etc/init.d/rc.heli_defaults",
        "",
    ]
    for k, v in params.items():
        if k == "EKF2_GPS_DELAY":
            lines.append(
                "# px4-rc.simulator sets its default to 10 ms after this script: set, not set-default"
            )
            lines.append(f"param set {k} {_fmt(v)}  # the SITL's GPS latency [ms]")
            continue
        note = f"  # {notes[k]}" if k in notes else ""
        lines.append(f"param set-default {k} {_fmt(v)}{note}")
    return "\n".join(lines) + "\n"
