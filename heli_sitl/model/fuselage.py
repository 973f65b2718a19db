"""Fuselage drag as a three-dimensional flat plate in the main rotor downwash, Eqs 30-32.

Body frame, SI units. The fuselage moments are neglected, as in the paper.
"""

from __future__ import annotations

from heli_sitl.compiled import kernel


@kernel
def drag(
    u_a: float,
    v_a: float,
    w_a: float,
    v_i_mr: float,
    S_fx: float,
    S_fy: float,
    S_fz: float,
    rho: float,
) -> tuple[float, float, float]:
    """Fuselage drag forces (X_fus, Y_fus, Z_fus), Eqs 30-32 [N].

    Horizontally the downwash v_i_mr sets the dynamic pressure while |u_a| (|v_a|) is below it.
    """  # fmt: skip
    q_half = rho / 2.0
    if abs(u_a) <= v_i_mr:
        X_fus = -q_half * S_fx * u_a * v_i_mr  # Eq 30
    else:
        X_fus = -q_half * S_fx * u_a * abs(u_a)
    if abs(v_a) <= v_i_mr:
        Y_fus = -q_half * S_fy * v_a * v_i_mr  # Eq 31
    else:
        Y_fus = -q_half * S_fy * v_a * abs(v_a)
    w_rel = w_a - v_i_mr
    Z_fus = -q_half * S_fz * w_rel * abs(w_rel)  # Eq 32
    return X_fus, Y_fus, Z_fus
