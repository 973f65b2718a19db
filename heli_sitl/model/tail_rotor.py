"""Tail rotor: thrust and induced velocity by momentum theory, side force and moments, Eqs 22-29.

Body frame, SI units. The tail rotor thrust points to the left (Y_tr = -T_tr) to counter the
clockwise main rotor.
"""

from __future__ import annotations

import math

from heli_sitl.model._jit import kernel
from heli_sitl.model.main_rotor import N_LOOPS


@kernel
def theta_ped(delta_ped_bar: float, K_ped: float, theta_ped_0: float) -> float:
    """Tail rotor collective pitch theta_ped = K_ped delta_ped_bar + theta_ped,0, Eq 27 [rad]."""
    return K_ped * delta_ped_bar + theta_ped_0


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

    Started from v_i_tr_0; the thrust is recomputed from the final v_i_tr. ``k_T`` scales Eq 22.
    """  # fmt: skip
    if Omega_tr <= 0.0:
        return 0.0, 0.0
    k = k_T * rho * Omega_tr * R_tr * R_tr * C_la_tr * b_tr * c_tr / 4.0  # Eq 22 gain
    w_r = v_a - r * D_tr + p * H_tr  # Eq 25
    w_bl = w_r + 2.0 / 3.0 * Omega_tr * R_tr * theta_ped  # Eq 26
    w_in = w_a + q * D_tr
    in_plane2 = w_in * w_in + u_a * u_a
    two_rho_A = 2.0 * rho * math.pi * R_tr * R_tr
    v_i = v_i_tr_0
    for _ in range(N_LOOPS):
        T = k * (w_bl - v_i)  # Eq 22
        v_hat2 = in_plane2 + w_r * (w_r - 2.0 * v_i)  # Eq 24
        h = v_hat2 / 2.0
        t = T / two_rho_A
        v_i2 = math.sqrt(h * h + t * t) - h  # Eq 23
        v_i = math.sqrt(max(v_i2, 0.0))
    T = k * (w_bl - v_i)
    return T, v_i


@kernel
def force_moments(T_tr: float, D_tr: float, H_tr: float) -> tuple[float, float, float]:
    """Tail rotor side force and moments (Y_tr, L_tr, N_tr), Eqs 28-29."""
    Y_tr = -T_tr
    return Y_tr, Y_tr * H_tr, -Y_tr * D_tr
