"""Vertical fin and horizontal stabilizer with stall, Eqs 33-38. Body frame, SI units.

The stall test is written without division: a surface is attached when
|v| <= tan(alpha_st) |u_a|, so u_a = 0 (hover) counts as stalled.
"""

from __future__ import annotations

from heli_sitl.compiled import kernel


@kernel
def vertical_fin(
    u_a: float,
    v_a: float,
    r: float,
    v_i_tr: float,
    D_vf: float,
    H_vf: float,
    S_vf: float,
    C_la_vf: float,
    lambda_vf: float,
    tan_alpha_st: float,
    rho: float,
) -> tuple[float, float, float]:
    """Vertical fin side force and moments (Y_vf, L_vf, N_vf), Eqs 33-35."""  # fmt: skip
    v_vf = v_a - r * D_vf - lambda_vf * v_i_tr  # Eq 33
    if abs(v_vf) <= tan_alpha_st * abs(u_a):
        Y_vf = -rho / 2.0 * C_la_vf * S_vf * v_vf * abs(u_a)  # Eq 34, attached
    else:
        Y_vf = -rho / 2.0 * S_vf * v_vf * abs(v_vf)  # Eq 34, stalled
    return Y_vf, Y_vf * H_vf, -Y_vf * D_vf  # Eq 35


@kernel
def horizontal_stabilizer(
    u_a: float,
    w_a: float,
    q: float,
    v_i_mr: float,
    D_hf: float,
    S_hf: float,
    C_la_hf: float,
    tan_alpha_st: float,
    rho: float,
) -> tuple[float, float]:
    """Horizontal stabilizer lift and pitch moment (Z_hf, M_hf), Eqs 36-38."""  # fmt: skip
    w_hf = w_a + q * D_hf - v_i_mr  # Eq 36
    if abs(w_hf) <= tan_alpha_st * abs(u_a):
        Z_hf = -rho / 2.0 * C_la_hf * S_hf * w_hf * abs(u_a)  # Eq 37, attached
    else:
        Z_hf = -rho / 2.0 * S_hf * w_hf * abs(w_hf)  # Eq 37, stalled
    return Z_hf, Z_hf * D_hf  # Eq 38
