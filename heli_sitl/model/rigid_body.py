"""Six-degree-of-freedom rigid-body dynamics (Newton-Euler), Eqs 6-7, body frame."""

from __future__ import annotations

from heli_sitl.compiled import kernel
from heli_sitl.model.frames import gravity_body


@kernel
def translational(
    u: float,
    v: float,
    w: float,
    p: float,
    q: float,
    r: float,
    X: float,
    Y: float,
    Z: float,
    m: float,
    g: float,
    phi: float,
    theta: float,
) -> tuple[float, float, float]:
    """V_b_dot = -omega x V_b + F_b/m + F_b,g/m, Eq 6 [m/s^2]."""  # fmt: skip
    g_x, g_y, g_z = gravity_body(g, phi, theta)
    u_dot = -(q * w - r * v) + X / m + g_x
    v_dot = -(r * u - p * w) + Y / m + g_y
    w_dot = -(p * v - q * u) + Z / m + g_z
    return u_dot, v_dot, w_dot


@kernel
def rotational(
    p: float,
    q: float,
    r: float,
    L: float,
    M: float,
    N: float,
    J_xx: float,
    J_yy: float,
    J_zz: float,
) -> tuple[float, float, float]:
    """omega_dot = J^-1 (M_b - omega x J omega), J = diag(J_xx, J_yy, J_zz), Eq 7 [rad/s^2]."""  # fmt: skip
    p_dot = (L - (q * r * J_zz - r * q * J_yy)) / J_xx
    q_dot = (M - (r * p * J_xx - p * r * J_zz)) / J_yy
    r_dot = (N - (p * q * J_yy - q * p * J_xx)) / J_zz
    return p_dot, q_dot, r_dot
