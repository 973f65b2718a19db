"""Main rotor: thrust and induced velocity by momentum theory, forces, moments and power.

Eqs 9-21. Body frame, SI units. The rotor turns clockwise seen from above, so its reaction torque
yaws the fuselage nose-left (N_mr < 0).
"""

from __future__ import annotations

import math

from heli_sitl.compiled import kernel

N_LOOPS = 10  # the paper's fixed number of recursion loops


@kernel
def theta_col(delta_col: float, K_col: float, theta_col_0: float) -> float:
    """Main rotor collective pitch theta_col = K_col delta_col + theta_col,0, Eq 14 [rad]."""
    return K_col * delta_col + theta_col_0


@kernel
def inflow_setup(
    u_a: float,
    v_a: float,
    w_a: float,
    a_s: float,
    b_s: float,
    theta_col: float,
    Omega_mr: float,
    R_mr: float,
    C_la_mr: float,
    b_mr: float,
    c_mr: float,
    rho: float,
    k_T: float,
) -> tuple[float, float, float, float, float]:
    """Constants (k, w_bl, c_plane, w_r, q_T) of the main rotor recursion, Eqs 9 and 11-13.

    In the recursion T = k (w_bl - v_i) (Eq 9) and v_hat^2 = c_plane + w_r (w_r - 2 v_i) (Eq 11),
    with c_plane = u_a^2 + v_a^2, w_r from Eq 12, w_bl from Eq 13 and q_T = 1 / (2 rho pi R^2).
    ``k_T`` scales Eq 9 (1 for the paper's rotor). A stopped rotor (Omega_mr <= 0) gives all zeros,
    for which the recursion returns no thrust and no inflow.
    """  # fmt: skip
    if Omega_mr <= 0.0:
        return 0.0, 0.0, 0.0, 0.0, 0.0
    k = k_T * rho * Omega_mr * R_mr * R_mr * C_la_mr * b_mr * c_mr / 4.0  # Eq 9 gain
    w_r = w_a + a_s * u_a - b_s * v_a  # Eq 12
    w_bl = w_r + 2.0 / 3.0 * Omega_mr * R_mr * theta_col  # Eq 13
    q_T = 1.0 / (2.0 * rho * math.pi * R_mr * R_mr)
    return k, w_bl, u_a * u_a + v_a * v_a, w_r, q_T


@kernel
def inflow_step(v_i: float, k: float, w_bl: float, c_plane: float, w_r: float, q_T: float) -> float:
    """One loop of the recursion: T by Eq 9, v_hat^2 by Eq 11, the new v_i by Eq 10 [m/s].

    The tail rotor's Eqs 22-24 have the same form and use this step too. The non-negative root of
    Eq 10 is taken.
    """
    T = k * (w_bl - v_i)  # Eq 9
    h = 0.5 * (c_plane + w_r * (w_r - 2.0 * v_i))  # v_hat^2 / 2, Eq 11
    t = T * q_T
    return math.sqrt(max(math.sqrt(h * h + t * t) - h, 0.0))  # Eq 10


@kernel
def recursion(
    v_i_0: float, k: float, w_bl: float, c_plane: float, w_r: float, q_T: float
) -> tuple[float, float]:
    """(T, v_i) after N_LOOPS loops from v_i_0; the thrust is recomputed from the final v_i."""
    v_i = v_i_0
    for _ in range(N_LOOPS):
        v_i = inflow_step(v_i, k, w_bl, c_plane, w_r, q_T)
    return k * (w_bl - v_i), v_i


@kernel
def thrust_inflow(
    u_a: float,
    v_a: float,
    w_a: float,
    a_s: float,
    b_s: float,
    theta_col: float,
    Omega_mr: float,
    R_mr: float,
    C_la_mr: float,
    b_mr: float,
    c_mr: float,
    rho: float,
    v_i_mr_0: float,
    k_T: float,
) -> tuple[float, float]:
    """Thrust T_mr [N] and induced velocity v_i_mr [m/s] by the 10-loop recursion, Eqs 9-13.

    The recursion starts from v_i_mr_0 (the hover trim value) and runs N_LOOPS times; the returned
    thrust is recomputed from the final v_i_mr.
    """  # fmt: skip
    k, w_bl, c_plane, w_r, q_T = inflow_setup(
        u_a, v_a, w_a, a_s, b_s, theta_col, Omega_mr, R_mr, C_la_mr, b_mr, c_mr, rho, k_T
    )
    return recursion(v_i_mr_0, k, w_bl, c_plane, w_r, q_T)


@kernel
def forces(T_mr: float, a_s: float, b_s: float) -> tuple[float, float, float]:
    """Main rotor force (X_mr, Y_mr, Z_mr), Eq 15 [N]."""
    return -T_mr * math.sin(a_s), T_mr * math.sin(b_s), -T_mr * math.cos(a_s) * math.cos(b_s)


@kernel
def flapping_moments(T_mr: float, a_s: float, b_s: float, K_beta: float, H_mr: float) -> tuple[float, float]:
    """Main rotor roll and pitch moments (L_mr, M_mr), Eq 16 [N*m]."""
    k = K_beta + T_mr * H_mr
    return k * math.sin(b_s), k * math.sin(a_s)


@kernel
def power(
    T_mr: float,
    v_i_mr: float,
    u_a: float,
    v_a: float,
    w_a: float,
    X_fus: float,
    Y_fus: float,
    Z_fus: float,
    Omega_mr: float,
    R_mr: float,
    C_D0: float,
    b_mr: float,
    c_mr: float,
    rho: float,
    m: float,
    g: float,
) -> float:
    """Total main rotor power P_mr = P_pr + P_i + P_pa + P_c, Eqs 17-21 [W]."""  # fmt: skip
    tip = Omega_mr * R_mr
    P_pr = (
        rho * Omega_mr * R_mr * R_mr * C_D0 * b_mr * c_mr / 8.0 * (tip * tip + 4.6 * (u_a * u_a + v_a * v_a))
    )  # Eq 18
    P_i = T_mr * v_i_mr  # Eq 19
    P_pa = abs(X_fus * u_a) + abs(Y_fus * v_a) + abs(Z_fus * (w_a - v_i_mr))  # Eq 20
    P_c = -m * g * w_a if w_a < 0.0 else 0.0  # Eq 21
    return P_pr + P_i + P_pa + P_c


@kernel
def yaw_moment(P_mr: float, Omega_mr: float) -> float:
    """Main rotor reaction torque N_mr = -P_mr / Omega_mr, Eq 16 [N*m]; zero when stopped."""
    if Omega_mr <= 0.0:
        return 0.0
    return -P_mr / Omega_mr
