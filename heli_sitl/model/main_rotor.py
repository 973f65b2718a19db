"""Main rotor: thrust and induced velocity by momentum theory, forces, moments and power.

Eqs 9-21. Body frame, SI units. The rotor turns clockwise seen from above, so its reaction torque
yaws the fuselage nose-left (N_mr < 0).
"""

from __future__ import annotations

import math

from heli_sitl.model._jit import kernel

N_LOOPS = 10  # the paper's fixed number of recursion loops


@kernel
def theta_col(delta_col: float, K_col: float, theta_col_0: float) -> float:
    """Main rotor collective pitch theta_col = K_col delta_col + theta_col,0, Eq 14 [rad]."""
    return K_col * delta_col + theta_col_0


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
    thrust is recomputed from the final v_i_mr. ``k_T`` scales Eq 9 (1 for the paper's rotor).
    A stopped rotor (Omega_mr <= 0) gives no thrust and no inflow.
    """  # fmt: skip
    if Omega_mr <= 0.0:
        return 0.0, 0.0
    k = k_T * rho * Omega_mr * R_mr * R_mr * C_la_mr * b_mr * c_mr / 4.0  # Eq 9 gain
    w_r = w_a + a_s * u_a - b_s * v_a  # Eq 12
    w_bl = w_r + 2.0 / 3.0 * Omega_mr * R_mr * theta_col  # Eq 13
    two_rho_A = 2.0 * rho * math.pi * R_mr * R_mr
    v_i = v_i_mr_0
    for _ in range(N_LOOPS):
        T = k * (w_bl - v_i)  # Eq 9
        v_hat2 = u_a * u_a + v_a * v_a + w_r * (w_r - 2.0 * v_i)  # Eq 11
        h = v_hat2 / 2.0
        t = T / two_rho_A
        v_i2 = math.sqrt(h * h + t * t) - h  # Eq 10
        v_i = math.sqrt(max(v_i2, 0.0))
    T = k * (w_bl - v_i)
    return T, v_i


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
