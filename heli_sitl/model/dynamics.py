"""The composed flight-dynamics model x_dot = f(x, u, p, e): the paper's Eq 8 force and moment sum.

``derivatives`` is pure: it reads the state ``x`` (15), the inputs ``u`` (4, clipped to [-1, 1]),
the parameter vector ``p`` (see ``params``) and the exogenous vector ``e`` (see ``state``), and
writes the state derivative and the auxiliary outputs (forces, moments, thrusts, inflows, power,
accelerometer specific force) into the arrays it is given. It allocates nothing.
"""

from __future__ import annotations

import numpy as np

from heli_sitl.compiled import kernel
from heli_sitl.model import (
    fins,
    flapping,
    fuselage,
    kinematics,
    main_rotor,
    rigid_body,
    tail_rotor,
    yaw_gyro,
)
from heli_sitl.model import params as P
from heli_sitl.model import state as S


@kernel
def _clip1(v: float) -> float:
    return -1.0 if v < -1.0 else (1.0 if v > 1.0 else v)


@kernel
def rotor_setup(x: np.ndarray, u: np.ndarray, p: np.ndarray, e: np.ndarray) -> tuple:
    """First stage of the derivative: air velocity, yaw gyro and the rotor recursion constants.

    Returns (u_a, v_a, w_a, delta_ped_int_dot, delta_ped_bar, k, w_bl, c_plane, w_r, q_T of the main
    rotor, the same five of the tail rotor), Eqs 5, 9-14, 22-27 and 49-50.
    """
    phi, theta, psi = x[S.PHI], x[S.THETA], x[S.PSI]
    rho = p[P.RHO]
    # Eq 5: velocity relative to the air, body frame
    u_a, v_a, w_a = kinematics.air_velocity(
        x[S.U], x[S.V], x[S.W], e[S.WIND_N], e[S.WIND_E], e[S.WIND_D], phi, theta, psi
    )
    # Eqs 49-50: yaw-rate gyro
    int_dot, delta_ped_bar = yaw_gyro.gyro(
        _clip1(u[S.DELTA_PED]), x[S.R], x[S.DELTA_PED_INT], p[P.K_A], p[P.K_P], p[P.K_I]
    )
    # Eqs 9-14: main rotor
    th_col = main_rotor.theta_col(_clip1(u[S.DELTA_COL]), p[P.K_COL], p[P.THETA_COL_0])
    mr = main_rotor.inflow_setup(
        u_a, v_a, w_a, x[S.A_S], x[S.B_S], th_col, p[P.OMEGA_MR] * e[S.OMEGA_RATIO], p[P.R_MR],
        p[P.C_LA_MR], p[P.B_MR], p[P.C_MR], rho, e[S.K_T_MR],
    )  # fmt: skip
    # Eqs 22-27: tail rotor
    th_ped = tail_rotor.theta_ped(delta_ped_bar, p[P.K_PED], p[P.THETA_PED_0])
    tr = tail_rotor.inflow_setup(
        u_a, v_a, w_a, x[S.P], x[S.Q], x[S.R], th_ped, p[P.OMEGA_TR] * e[S.OMEGA_RATIO], p[P.R_TR],
        p[P.C_LA_TR], p[P.B_TR], p[P.C_TR], rho, p[P.D_TR], p[P.H_TR], e[S.K_T_TR],
    )  # fmt: skip
    return (u_a, v_a, w_a, int_dot, delta_ped_bar, *mr, *tr)


@kernel
def assemble(
    x: np.ndarray,
    u: np.ndarray,
    p: np.ndarray,
    e: np.ndarray,
    u_a: float,
    v_a: float,
    w_a: float,
    int_dot: float,
    delta_ped_bar: float,
    T_mr: float,
    v_i_mr: float,
    T_tr: float,
    v_i_tr: float,
    x_dot: np.ndarray,
    out: np.ndarray,
) -> None:
    """Last stage of the derivative: forces, moments (Eq 8) and the state derivative (Eqs 1-7, 47-50).

    The air velocity and gyro values come from ``rotor_setup``; T and v_i from the rotor recursions.
    """  # fmt: skip
    u_b, v_b, w_b = x[S.U], x[S.V], x[S.W]
    p_b, q_b, r_b = x[S.P], x[S.Q], x[S.R]
    phi, theta, psi = x[S.PHI], x[S.THETA], x[S.PSI]
    a_s, b_s = x[S.A_S], x[S.B_S]
    rho = p[P.RHO]
    m = p[P.M]
    g = p[P.G]
    Omega_mr = p[P.OMEGA_MR] * e[S.OMEGA_RATIO]

    X_mr, Y_mr, Z_mr = main_rotor.forces(T_mr, a_s, b_s)  # Eq 15
    L_mr, M_mr = main_rotor.flapping_moments(T_mr, a_s, b_s, p[P.K_BETA], p[P.H_MR])  # Eq 16

    # Eqs 30-32: fuselage
    X_fus, Y_fus, Z_fus = fuselage.drag(u_a, v_a, w_a, v_i_mr, p[P.S_FX], p[P.S_FY], p[P.S_FZ], rho)

    # Eqs 17-21: main rotor power and torque (none while the rotor is stopped)
    P_mr = 0.0
    if Omega_mr > 0.0:
        P_mr = main_rotor.power(
            T_mr, v_i_mr, u_a, v_a, w_a, X_fus, Y_fus, Z_fus, Omega_mr, p[P.R_MR], p[P.C_D0],
            p[P.B_MR], p[P.C_MR], rho, m, g,
        )  # fmt: skip
    N_mr = main_rotor.yaw_moment(P_mr, Omega_mr)

    # Eqs 28-29: tail rotor force and moments
    Y_tr, L_tr, N_tr = tail_rotor.force_moments(T_tr, p[P.D_TR], p[P.H_TR])

    # Eqs 33-38: fins
    Y_vf, L_vf, N_vf = fins.vertical_fin(
        u_a, v_a, r_b, v_i_tr, p[P.D_VF], p[P.H_VF], p[P.S_VF], p[P.C_LA_VF], p[P.LAMBDA_VF],
        p[P.TAN_ALPHA_ST], rho,
    )  # fmt: skip
    Z_hf, M_hf = fins.horizontal_stabilizer(
        u_a, w_a, q_b, v_i_mr, p[P.D_HF], p[P.S_HF], p[P.C_LA_HF], p[P.TAN_ALPHA_ST], rho
    )

    # Eq 8: force and moment sums (plus additional terms from the exogenous vector)
    X = X_mr + X_fus + e[S.DX]
    Y = Y_mr + Y_fus + Y_tr + Y_vf + e[S.DY]
    Z = Z_mr + Z_fus + Z_hf + e[S.DZ]
    L = L_mr + L_vf + L_tr + e[S.DL]
    M = M_mr + M_hf + e[S.DM]
    N = N_mr + N_vf + N_tr + e[S.DN]

    # Eqs 1, 3-4: kinematics
    x_dot[S.X_N], x_dot[S.Y_N], x_dot[S.Z_N] = kinematics.position_rate(u_b, v_b, w_b, phi, theta, psi)
    x_dot[S.PHI], x_dot[S.THETA], x_dot[S.PSI] = kinematics.attitude_rate(p_b, q_b, r_b, phi, theta)
    # Eqs 6-7: rigid body
    x_dot[S.U], x_dot[S.V], x_dot[S.W] = rigid_body.translational(
        u_b, v_b, w_b, p_b, q_b, r_b, X, Y, Z, m, g, phi, theta
    )
    x_dot[S.P], x_dot[S.Q], x_dot[S.R] = rigid_body.rotational(
        p_b, q_b, r_b, L, M, N, p[P.J_XX], p[P.J_YY], p[P.J_ZZ]
    )
    # Eqs 47-48: flapping
    a_s_dot, b_s_dot = flapping.tpp_rates(
        a_s, b_s, p_b, q_b, _clip1(u[S.DELTA_LAT]), _clip1(u[S.DELTA_LON]), p[P.TAU_MR],
        p[P.TAU_SB], p[P.A_BS], p[P.B_AS], p[P.K_SB], p[P.A_LON], p[P.B_LAT], p[P.C_LON], p[P.D_LAT],
    )  # fmt: skip
    x_dot[S.A_S] = a_s_dot + e[S.DA_S]
    x_dot[S.B_S] = b_s_dot + e[S.DB_S]
    # Eq 50
    x_dot[S.DELTA_PED_INT] = int_dot

    out[S.O_X], out[S.O_Y], out[S.O_Z] = X, Y, Z
    out[S.O_L], out[S.O_M], out[S.O_N] = L, M, N
    out[S.O_T_MR], out[S.O_V_I_MR] = T_mr, v_i_mr
    out[S.O_T_TR], out[S.O_V_I_TR] = T_tr, v_i_tr
    out[S.O_P_MR] = P_mr
    out[S.O_DELTA_PED_BAR] = delta_ped_bar
    out[S.O_A_X], out[S.O_A_Y], out[S.O_A_Z] = X / m, Y / m, Z / m


@kernel
def derivatives(
    x: np.ndarray, u: np.ndarray, p: np.ndarray, e: np.ndarray, x_dot: np.ndarray, out: np.ndarray
) -> None:
    """State derivative of the 15-state HeLion model (Eqs 1-50) into ``x_dot``; outputs into ``out``."""
    pre = rotor_setup(x, u, p, e)
    T_mr, v_i_mr = main_rotor.recursion(p[P.V_I_MR_0], pre[5], pre[6], pre[7], pre[8], pre[9])
    T_tr, v_i_tr = main_rotor.recursion(p[P.V_I_TR_0], pre[10], pre[11], pre[12], pre[13], pre[14])
    assemble(x, u, p, e, pre[0], pre[1], pre[2], pre[3], pre[4], T_mr, v_i_mr, T_tr, v_i_tr, x_dot, out)


LANES = 8  # trajectories evaluated together by ``derivatives_lanes``
REC_ROWS = 17  # rows of its scratch: 5 + 5 recursion constants, 2 inflows, 5 first-stage values


@kernel
def derivatives_lanes(
    X: np.ndarray,
    U: np.ndarray,
    Pm: np.ndarray,
    Em: np.ndarray,
    n: int,
    X_dot: np.ndarray,
    OUT: np.ndarray,
    rec: np.ndarray,
) -> None:
    """``derivatives`` for rows 0..n-1 of X (LANES, 15) at once, with parameters Pm and Em per row.

    The same stages as ``derivatives``; the two 10-loop recursions run across the rows together
    (independent chains that the processor overlaps and vectorizes). ``rec`` is scratch (REC_ROWS, LANES).
    """  # fmt: skip
    for lane in range(n):
        pre = rotor_setup(X[lane], U[lane], Pm[lane], Em[lane])
        for j in range(5):
            rec[j, lane] = pre[5 + j]
            rec[5 + j, lane] = pre[10 + j]
            rec[12 + j, lane] = pre[j]
        rec[10, lane] = Pm[lane, P.V_I_MR_0]
        rec[11, lane] = Pm[lane, P.V_I_TR_0]
    for _ in range(main_rotor.N_LOOPS):
        for lane in range(n):
            rec[10, lane] = main_rotor.inflow_step(
                rec[10, lane], rec[0, lane], rec[1, lane], rec[2, lane], rec[3, lane], rec[4, lane]
            )
            rec[11, lane] = main_rotor.inflow_step(
                rec[11, lane], rec[5, lane], rec[6, lane], rec[7, lane], rec[8, lane], rec[9, lane]
            )
    for lane in range(n):
        v_mr, v_tr = rec[10, lane], rec[11, lane]
        T_mr = rec[0, lane] * (rec[1, lane] - v_mr)  # Eq 9 with the final inflow
        T_tr = rec[5, lane] * (rec[6, lane] - v_tr)  # Eq 22 with the final inflow
        assemble(
            X[lane], U[lane], Pm[lane], Em[lane], rec[12, lane], rec[13, lane], rec[14, lane],
            rec[15, lane], rec[16, lane], T_mr, v_mr, T_tr, v_tr, X_dot[lane], OUT[lane],
        )  # fmt: skip


def evaluate(
    x: np.ndarray, u: np.ndarray, p: np.ndarray, e: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """(x_dot, out) for one state; allocates, so use ``derivatives`` on hot paths."""
    x_dot = np.empty(S.N_STATES)
    out = np.empty(S.N_OUT)
    ext = S.ext_neutral() if e is None else np.ascontiguousarray(e, dtype=np.float64)
    derivatives(
        np.ascontiguousarray(x, dtype=np.float64),
        np.ascontiguousarray(u, dtype=np.float64),
        p,
        ext,
        x_dot,
        out,
    )
    return x_dot, out


def f(x: np.ndarray, u: np.ndarray, p: np.ndarray, e: np.ndarray | None = None) -> np.ndarray:
    """State derivative x_dot = f(x, u, p, e)."""
    return evaluate(x, u, p, e)[0]


def outputs(x: np.ndarray, u: np.ndarray, p: np.ndarray, e: np.ndarray | None = None) -> dict[str, float]:
    """Auxiliary outputs (forces, thrusts, inflows, power, accelerometer) by name."""
    out = evaluate(x, u, p, e)[1]
    return dict(zip(S.OUT_NAMES, (float(v) for v in out), strict=True))
