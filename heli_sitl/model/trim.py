"""Trim: the full-state equilibrium of the nonlinear model, and the paper's hover fine-tuning.

``trim`` solves x_dot = 0 for steady, level (or climbing), unaccelerated, non-turning flight at given
body speeds u and v. With r = 0 the yaw gyro integrator can only be at rest with delta_ped = 0
(Eq 50), so the yaw-channel unknown is the integrator state delta_ped_int, which sets the servo
deflection delta_ped_bar.

``fine_tune`` is the paper's last parameter-determination step: the 10-equation hover balance
(Eqs 6-7, 9-10, 22-23) with the lift-curve slopes C_la_mr and C_la_tr unknown, given the hover
inputs delta_col and delta_ped (the latter as the rudder servo deflection).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares, root

from heli_sitl.model import dynamics, fins, fuselage, main_rotor, rigid_body, tail_rotor
from heli_sitl.model import state as S
from heli_sitl.model.params import Vehicle


class TrimError(RuntimeError):
    """No equilibrium found (the condition is outside the model's envelope)."""


@dataclass(frozen=True)
class Trim:
    """A trimmed flight condition: the state, the inputs and the rotor quantities there."""

    x: np.ndarray
    u: np.ndarray
    outputs: dict[str, float]
    residual: float

    def as_dict(self) -> dict[str, float]:
        """Named values in SI units (rad, m/s, N), the JSON of ``heli-sitl trim``."""
        d: dict[str, float] = {}
        for name in ("u", "v", "w", "phi", "theta", "psi", "a_s", "b_s", "delta_ped_int"):
            d[name] = float(self.x[S.STATE_NAMES.index(name)])
        for i, name in enumerate(S.INPUT_NAMES):
            d[name] = float(self.u[i])
        for name in ("T_mr", "T_tr", "v_i_mr", "v_i_tr", "P_mr", "delta_ped_bar"):
            d[name] = self.outputs[name]
        v_n, v_e, v_d = _ned_velocity(self.x)
        d["V_n"], d["V_e"], d["V_d"] = v_n, v_e, v_d
        d["climb_rate"] = -v_d
        d["residual"] = self.residual
        return d


def _ned_velocity(x: np.ndarray) -> tuple[float, float, float]:
    from heli_sitl.model.frames import body_to_ned

    return body_to_ned(x[S.U], x[S.V], x[S.W], x[S.PHI], x[S.THETA], x[S.PSI])


# unknowns of the trim problem
_Z_NAMES = ("phi", "theta", "a_s", "b_s", "delta_lat", "delta_lon", "delta_col", "delta_ped_int", "w")
_BALANCED = (S.U, S.V, S.W, S.P, S.Q, S.R, S.A_S, S.B_S)


def _assemble(z: np.ndarray, u_b: float, v_b: float, psi: float) -> tuple[np.ndarray, np.ndarray]:
    phi, theta, a_s, b_s, d_lat, d_lon, d_col, d_int, w_b = z
    x = S.state_from(u=u_b, v=v_b, w=w_b, phi=phi, theta=theta, psi=psi, a_s=a_s, b_s=b_s)
    x[S.DELTA_PED_INT] = d_int
    return x, np.array([d_lat, d_lon, d_col, 0.0])


def trim(
    vehicle: Vehicle,
    u: float = 0.0,
    v: float = 0.0,
    climb: float = 0.0,
    psi: float = 0.0,
    e: np.ndarray | None = None,
    tol: float = 1e-10,
) -> Trim:
    """Trim at body speeds ``u``, ``v`` [m/s] and climb rate ``climb`` [m/s, up positive].

    The body-axis w follows from the climb rate and the attitude. ``e`` is the exogenous vector
    (default: still air, nominal rotor). Raises :class:`TrimError` when no equilibrium exists.
    """
    p = vehicle.p
    ext = S.ext_neutral() if e is None else np.asarray(e, dtype=np.float64)
    x_dot = np.empty(S.N_STATES)
    out = np.empty(S.N_OUT)

    def residual(z: np.ndarray) -> np.ndarray:
        x, inp = _assemble(z, u, v, psi)
        dynamics.derivatives(x, inp, p, ext, x_dot, out)
        res = np.empty(len(_BALANCED) + 1)
        res[:-1] = x_dot[list(_BALANCED)]
        res[-1] = x_dot[S.Z_N] + climb  # NED down-rate equals minus the climb rate
        return res

    z0 = np.array([0.039, 0.0, 0.0, 0.005, 0.0, 0.0, -0.17, 0.0, 0.0])
    # Powell's hybrid (trust-region dogleg) method; a least-squares polish where it stalls
    z = root(residual, z0, method="hybr", tol=1e-14).x
    if not np.linalg.norm(residual(z)) < tol:
        z = least_squares(residual, z, xtol=1e-15, ftol=1e-15, gtol=1e-15, max_nfev=2000).x
    res_norm = float(np.linalg.norm(residual(z)))
    x, inp = _assemble(z, u, v, psi)
    if res_norm > tol or np.any(np.abs(inp) > 1.0):
        raise TrimError(
            f"no trim at u={u} m/s, v={v} m/s, climb={climb} m/s "
            f"(residual {res_norm:.2e}, inputs {np.round(inp, 3).tolist()})"
        )
    return Trim(x=x, u=inp, outputs=dynamics.outputs(x, inp, p, ext), residual=res_norm)


@dataclass(frozen=True)
class FineTune:
    """Result of the hover fine-tuning step (the paper's 10 unknowns)."""

    values: dict[str, float]
    residual: float


_FT_NAMES = ("phi", "theta", "a_s", "b_s", "T_mr", "T_tr", "v_i_mr", "v_i_tr", "C_la_mr", "C_la_tr")


def hover_balance(z: np.ndarray, vehicle: Vehicle, delta_col: float, delta_ped_bar: float) -> np.ndarray:
    """Residuals of the 10-equation hover balance: Eqs 6-7 (6), 9, 10, 22 and 23."""
    phi, theta, a_s, b_s, T_mr, T_tr, v_i_mr, v_i_tr, C_la_mr, C_la_tr = z
    v = vehicle
    rho, m, g = v["rho"], v["m"], v["g"]
    Omega_mr, Omega_tr = v["Omega_mr"], v["Omega_tr"]
    # hover: no motion relative to the air, no body rates
    X_mr, Y_mr, Z_mr = main_rotor.forces(T_mr, a_s, b_s)
    L_mr, M_mr = main_rotor.flapping_moments(T_mr, a_s, b_s, v["K_beta"], v["H_mr"])
    X_fus, Y_fus, Z_fus = fuselage.drag(0.0, 0.0, 0.0, v_i_mr, v["S_fx"], v["S_fy"], v["S_fz"], rho)
    P_mr = main_rotor.power(
        T_mr, v_i_mr, 0.0, 0.0, 0.0, X_fus, Y_fus, Z_fus, Omega_mr, v["R_mr"], v["C_D0"],
        v["b_mr"], v["c_mr"], rho, m, g,
    )  # fmt: skip
    N_mr = main_rotor.yaw_moment(P_mr, Omega_mr)
    Y_tr, L_tr, N_tr = tail_rotor.force_moments(T_tr, v["D_tr"], v["H_tr"])
    Y_vf, L_vf, N_vf = fins.vertical_fin(
        0.0, 0.0, 0.0, v_i_tr, v["D_vf"], v["H_vf"], v["S_vf"], v["C_la_vf"], v["lambda_vf"],
        v["tan_alpha_st"], rho,
    )  # fmt: skip
    Z_hf, M_hf = fins.horizontal_stabilizer(
        0.0, 0.0, 0.0, v_i_mr, v["D_hf"], v["S_hf"], v["C_la_hf"], v["tan_alpha_st"], rho
    )
    X = X_mr + X_fus
    Y = Y_mr + Y_fus + Y_tr + Y_vf
    Z = Z_mr + Z_fus + Z_hf
    L = L_mr + L_vf + L_tr
    M = M_mr + M_hf
    N = N_mr + N_vf + N_tr
    du, dv, dw = rigid_body.translational(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, X, Y, Z, m, g, phi, theta)
    dp, dq, dr = rigid_body.rotational(0.0, 0.0, 0.0, L, M, N, v["J_xx"], v["J_yy"], v["J_zz"])
    # Eq 9 and Eq 10 (hover: w_r = 0, v_hat^2 = 0)
    R_mr, R_tr = v["R_mr"], v["R_tr"]
    th_col = main_rotor.theta_col(delta_col, v["K_col"], v["theta_col_0"])
    w_bl_mr = 2.0 / 3.0 * Omega_mr * R_mr * th_col
    eq9 = T_mr - rho * Omega_mr * R_mr**2 * C_la_mr * v["b_mr"] * v["c_mr"] / 4.0 * (w_bl_mr - v_i_mr)
    eq10 = v_i_mr**2 - abs(T_mr) / (2.0 * rho * math.pi * R_mr**2)
    # Eq 22 and Eq 23
    th_ped = tail_rotor.theta_ped(delta_ped_bar, v["K_ped"], v["theta_ped_0"])
    w_bl_tr = 2.0 / 3.0 * Omega_tr * R_tr * th_ped
    eq22 = T_tr - rho * Omega_tr * R_tr**2 * C_la_tr * v["b_tr"] * v["c_tr"] / 4.0 * (w_bl_tr - v_i_tr)
    eq23 = v_i_tr**2 - abs(T_tr) / (2.0 * rho * math.pi * R_tr**2)
    # scale moments and rotor equations to comparable magnitudes
    return np.array([du, dv, dw, dp, dq, dr, eq9 / m, eq10, eq22 / m, eq23])


def fine_tune(vehicle: Vehicle, delta_col: float = -0.1746, delta_ped: float = 0.0) -> FineTune:
    """Solve the hover balance for the 10 unknowns of the paper's fine-tuning step.

    ``delta_ped`` is the hover rudder input; at hover (r = 0) with the yaw-gyro integrator at rest
    it is taken as the servo deflection delta_ped_bar. Initialized from T_mr = m g as the paper says.
    """
    m, g, rho = vehicle["m"], vehicle["g"], vehicle["rho"]
    T0 = m * g
    v0 = math.sqrt(T0 / (2 * rho * math.pi * vehicle["R_mr"] ** 2))
    T_tr0 = T0 * v0 / vehicle["Omega_mr"] / vehicle["D_tr"] * 1.6  # torque balance, rough
    v_tr0 = math.sqrt(T_tr0 / (2 * rho * math.pi * vehicle["R_tr"] ** 2))
    z0 = np.array([0.0, 0.0, 0.0, 0.0, T0, T_tr0, v0, v_tr0, vehicle["C_la_mr"], vehicle["C_la_tr"]])
    # Powell's hybrid (trust-region dogleg) method, as the paper's MATLAB solve
    sol = root(hover_balance, z0, args=(vehicle, delta_col, delta_ped), method="hybr", tol=1e-14)
    res = float(np.linalg.norm(hover_balance(sol.x, vehicle, delta_col, delta_ped)))
    if res > 1e-8:
        raise TrimError(f"hover balance did not converge (residual {res:.2e})")
    return FineTune(values=dict(zip(_FT_NAMES, map(float, sol.x), strict=True)), residual=res)
