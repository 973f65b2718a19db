"""Kinematics: position and attitude rates and the air-relative velocity, Eqs 1-5."""

from __future__ import annotations

from heli_sitl.compiled import kernel
from heli_sitl.model.frames import body_to_ned, euler_rates, ned_to_body


@kernel
def position_rate(
    u: float, v: float, w: float, phi: float, theta: float, psi: float
) -> tuple[float, float, float]:
    """NED position rate P_n_dot = R_n/b V_b, Eq 1 [m/s]."""
    return body_to_ned(u, v, w, phi, theta, psi)


@kernel
def attitude_rate(p: float, q: float, r: float, phi: float, theta: float) -> tuple[float, float, float]:
    """Euler angle rates (phi, theta, psi)_dot = S omega_b/n, Eqs 3-4 [rad/s]."""
    return euler_rates(p, q, r, phi, theta)


@kernel
def air_velocity(
    u: float,
    v: float,
    w: float,
    wind_n: float,
    wind_e: float,
    wind_d: float,
    phi: float,
    theta: float,
    psi: float,
) -> tuple[float, float, float]:
    """Body-frame velocity relative to the air V_a = V_b - V_wind, Eq 5 [m/s].

    The wind is given in NED and projected onto the body frame here.
    """  # fmt: skip
    u_wind, v_wind, w_wind = ned_to_body(wind_n, wind_e, wind_d, phi, theta, psi)
    return u - u_wind, v - v_wind, w - w_wind
