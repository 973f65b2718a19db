"""Tail rotor: thrust and induced velocity by momentum theory, side force and moments, Eqs 22-29.

Body frame, SI units. The tail rotor thrust points to the left (Y_tr = -T_tr) to counter the
clockwise main rotor.
"""

from __future__ import annotations

import math

from heli_sitl.compiled import kernel
from heli_sitl.model.main_rotor import recursion


@kernel
def theta_ped(delta_ped_bar: float, K_ped: float, theta_ped_0: float) -> float:
    """Tail rotor collective pitch theta_ped = K_ped delta_ped_bar + theta_ped,0, Eq 27 [rad]."""
    return K_ped * delta_ped_bar + theta_ped_0


@kernel
def inflow_setup(
    u_a: float,
    v_a: float,
    w_a: float,
    p: float,
    q: float,
    r: float,
    theta_ped: float,
    Omega_tr: float,
    R_tr: float,
    C_la_tr: float,
    b_tr: float,
    c_tr: float,
    rho: float,
    D_tr: float,
    H_tr: float,
    k_T: float,
) -> tuple[float, float, float, float, float]:
    """Constants (k, w_bl, c_plane, w_r, q_T) of the tail rotor recursion, Eqs 22 and 24-26.

    T_tr = k (w_bl - v_i) (Eq 22), v_hat^2 = c_plane + w_r (w_r - 2 v_i) (Eq 24) with
    c_plane = (w_a + q D_tr)^2 + u_a^2; q_T = 1 / (2 rho pi R_tr^2). ``k_T`` scales Eq 22.
    All zeros for a stopped rotor.
    """  # fmt: skip
    if Omega_tr <= 0.0:
        return 0.0, 0.0, 0.0, 0.0, 0.0
    k = k_T * rho * Omega_tr * R_tr * R_tr * C_la_tr * b_tr * c_tr / 4.0  # Eq 22 gain
    w_r = v_a - r * D_tr + p * H_tr  # Eq 25
    w_bl = w_r + 2.0 / 3.0 * Omega_tr * R_tr * theta_ped  # Eq 26
    w_in = w_a + q * D_tr
    q_T = 1.0 / (2.0 * rho * math.pi * R_tr * R_tr)
    return k, w_bl, w_in * w_in + u_a * u_a, w_r, q_T


@kernel
def thrust_inflow(
    u_a: float,
    v_a: float,
    w_a: float,
    p: float,
    q: float,
    r: float,
    theta_ped: float,
    Omega_tr: float,
    R_tr: float,
    C_la_tr: float,
    b_tr: float,
    c_tr: float,
    rho: float,
    D_tr: float,
    H_tr: float,
    v_i_tr_0: float,
    k_T: float,
) -> tuple[float, float]:
    """Thrust T_tr [N] and induced velocity v_i_tr [m/s] by the 10-loop recursion, Eqs 22-26.

    Started from v_i_tr_0; each loop is Eqs 22-24 (the same step as the main rotor's); the thrust
    is recomputed from the final v_i_tr.
    """  # fmt: skip
    k, w_bl, c_plane, w_r, q_T = inflow_setup(
        u_a, v_a, w_a, p, q, r, theta_ped, Omega_tr, R_tr, C_la_tr, b_tr, c_tr, rho, D_tr, H_tr, k_T
    )
    return recursion(v_i_tr_0, k, w_bl, c_plane, w_r, q_T)


@kernel
def force_moments(T_tr: float, D_tr: float, H_tr: float) -> tuple[float, float, float]:
    """Tail rotor side force and moments (Y_tr, L_tr, N_tr), Eqs 28-29."""
    Y_tr = -T_tr
    return Y_tr, Y_tr * H_tr, -Y_tr * D_tr
