"""State, input and exogenous-vector layouts (Table 1).

State x (15): NED position P_n, body velocity V_b (the NED velocity of the CG projected onto the body
frame), body rates omega_b/n, Euler angles (roll, pitch, yaw; 3-2-1), TPP flapping a_s (pitch-up
positive) and b_s (roll-right positive), and the yaw-rate gyro integrator delta_ped_int.

Input u (4): normalized servo inputs delta_lat, delta_lon, delta_col, delta_ped in [-1, 1].

Exogenous vector e (N_EXT): quantities that the environment or optional physics components feed into
the equations without changing them. The base model reads the wind, a rotor-speed ratio, a thrust
factor per rotor and additive body force, moment and flapping-rate terms; with ``ext_neutral()`` the
equations are exactly the paper's.
"""

from __future__ import annotations

import numpy as np

STATE_NAMES: tuple[str, ...] = (
    "x_n", "y_n", "z_n",
    "u", "v", "w",
    "p", "q", "r",
    "phi", "theta", "psi",
    "a_s", "b_s",
    "delta_ped_int",
)  # fmt: skip
INPUT_NAMES: tuple[str, ...] = ("delta_lat", "delta_lon", "delta_col", "delta_ped")

N_STATES = len(STATE_NAMES)
N_INPUTS = len(INPUT_NAMES)

X_N, Y_N, Z_N, U, V, W, P, Q, R, PHI, THETA, PSI, A_S, B_S, DELTA_PED_INT = range(N_STATES)
DELTA_LAT, DELTA_LON, DELTA_COL, DELTA_PED = range(N_INPUTS)

EXT_NAMES: tuple[str, ...] = (
    "wind_n", "wind_e", "wind_d",  # steady + turbulent wind, NED frame [m/s]
    "omega_ratio",  # Omega_mr / nominal Omega_mr (rotor spool-up, droop); Omega_tr follows
    "k_T_mr",  # main rotor thrust factor (1 nominal; ground effect and the like)
    "k_T_tr",  # tail rotor thrust factor
    "dX", "dY", "dZ",  # additional body-frame force [N] (ground contact, extra components)
    "dL", "dM", "dN",  # additional body-frame moment [N*m]
    "da_s", "db_s",  # additional flapping rates [rad/s] (flapback and the like)
)  # fmt: skip
N_EXT = len(EXT_NAMES)
(
    WIND_N, WIND_E, WIND_D, OMEGA_RATIO, K_T_MR, K_T_TR,
    DX, DY, DZ, DL, DM, DN, DA_S, DB_S,
) = range(N_EXT)  # fmt: skip

# Auxiliary outputs written by the dynamics next to x_dot.
OUT_NAMES: tuple[str, ...] = (
    "X", "Y", "Z",  # total aerodynamic (and additional) force, body [N]
    "L", "M", "N",  # total moment, body [N*m]
    "T_mr", "v_i_mr", "T_tr", "v_i_tr",
    "P_mr",  # main rotor power [W]
    "delta_ped_bar",  # rudder servo deflection from the yaw gyro [rad]
    "a_x", "a_y", "a_z",  # accelerometer specific force F_b/m, body [m/s^2]
)  # fmt: skip
N_OUT = len(OUT_NAMES)
(
    O_X, O_Y, O_Z, O_L, O_M, O_N, O_T_MR, O_V_I_MR, O_T_TR, O_V_I_TR, O_P_MR,
    O_DELTA_PED_BAR, O_A_X, O_A_Y, O_A_Z,
) = range(N_OUT)  # fmt: skip


def ext_neutral() -> np.ndarray:
    """Exogenous vector that leaves the paper's equations unchanged (no wind, nominal rotor)."""
    e = np.zeros(N_EXT)
    e[OMEGA_RATIO] = 1.0
    e[K_T_MR] = 1.0
    e[K_T_TR] = 1.0
    return e


def state_from(**values: float) -> np.ndarray:
    """A state vector with the named entries set and the rest zero."""
    x = np.zeros(N_STATES)
    for name, value in values.items():
        x[STATE_NAMES.index(name)] = value
    return x
