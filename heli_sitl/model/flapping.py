"""Main rotor flapping with the stabilizer bar lumped in, Eqs 39-48.

a_s is the longitudinal TPP flapping angle (pitch-up positive), b_s the lateral one (roll-right
positive), both in rad. The time constants follow Eqs 40-41 and 43-44.
"""

from __future__ import annotations

from heli_sitl.compiled import kernel


def lock_number_mr(rho: float, c_mr: float, C_la_mr: float, R_mr: float, I_beta_mr: float) -> float:
    """Main rotor blade Lock number gamma_mr, Eq 44."""
    return rho * c_mr * C_la_mr * R_mr**4 / I_beta_mr


def tau_mr_of(gamma_mr: float, Omega_mr: float, e_mr: float, R_mr: float) -> float:
    """Main rotor flapping time constant tau_mr [s], Eq 43."""
    return 16.0 / (gamma_mr * Omega_mr) / (1.0 - 8.0 * e_mr / (3.0 * R_mr))


def lock_number_sb(
    rho: float, c_sb: float, C_la_sb: float, R_sb_out: float, R_sb_in: float, I_beta_sb: float
) -> float:
    """Stabilizer bar Lock number gamma_sb, Eq 41."""
    return rho * c_sb * C_la_sb * (R_sb_out**4 - R_sb_in**4) / I_beta_sb


def tau_sb_of(gamma_sb: float, Omega_mr: float) -> float:
    """Stabilizer bar flapping time constant tau_sb [s], Eq 40."""
    return 16.0 / (gamma_sb * Omega_mr)


@kernel
def tpp_rates(
    a_s: float,
    b_s: float,
    p: float,
    q: float,
    delta_lat: float,
    delta_lon: float,
    tau_mr: float,
    tau_sb: float,
    A_bs: float,
    B_as: float,
    K_sb: float,
    A_lon: float,
    B_lat: float,
    C_lon: float,
    D_lat: float,
) -> tuple[float, float]:
    """Complete TPP flapping dynamics (a_s_dot, b_s_dot), Eqs 47-48 [rad/s]."""  # fmt: skip
    tau_e = tau_mr + tau_sb
    k_rate = (tau_mr + K_sb * tau_sb) / tau_e
    a_s_dot = (
        -k_rate * q - a_s / tau_e + tau_mr * A_bs / tau_e * b_s + (A_lon + K_sb * C_lon) / tau_e * delta_lon
    )  # Eq 47
    b_s_dot = (
        -k_rate * p + tau_mr * B_as / tau_e * a_s - b_s / tau_e + (B_lat + K_sb * D_lat) / tau_e * delta_lat
    )  # Eq 48
    return a_s_dot, b_s_dot
