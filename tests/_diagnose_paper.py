"""A second, independent generator of recordings for the diagnosis' proofs.

The HeLion model written again from the paper (Cai, Chen, Lee, Lum, JAHS 2012: Eqs 1-50, Tables 2-3
and 5) and from the effect modules' documented equations, without importing the project's model,
effects, trim, linearization or flight generator; only the parameter values are read from the
vehicle file (data). What differs from ``heli_sitl.diagnose.flight`` on purpose:

- the equations: Eq 7 with the full inertia tensor inverted (the product of inertia in place), the
  rotor speed ratio scaling the flapping time constants (Eqs 40, 43), a first-order servo and a pure
  command delay at the physics step, the inflow lag through the thrust itself;
- the integration: RK4 at 2 ms, commands from a controller at the recording rate (or slower);
- the controller: a discrete LQR at the control rate on this model's own numerical linearization,
  with its own weights, tracking each manoeuvre's reference;
- the excitation: one-axis frequency sweeps, 3211 sequences, doublets or multisines, by manoeuvre;
- the air: a steady wind plus Dryden turbulence (MIL-F-8785C low-altitude forms, u first order,
  v and w second order, driven by the airspeed with a floor);
- the sensors: white noise of its own levels, the accelerometer's specific force, optional biases,
  and, on request, physics that no catalog effect describes (``OUTSIDE``).

Every random source is seeded.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numba import njit
from scipy.linalg import solve_discrete_are
from scipy.optimize import fsolve

VEHICLE_FILE = Path(__file__).resolve().parents[1] / "heli_sitl" / "vehicles" / "helion.toml"

# parameter vector layout (this module's own)
PNAMES = (
    "I_beta_mr I_beta_sb R_mr R_sb_in R_sb_out R_tr S_fx S_fy S_fz S_hf S_vf b_mr b_tr c_mr c_sb c_tr "
    "e_mr g m n_tr Omega_mr rho D_hf D_tr D_vf H_mr H_tr H_vf J_xx J_yy J_zz A_lon B_lat C_lon D_lat "
    "K_sb K_col K_ped theta_col_0 theta_ped_0 C_D0 C_la_hf C_la_vf K_beta K_a K_P K_I C_la_mr C_la_tr "
    "C_la_sb A_bs B_as alpha_st lambda_vf v_i_mr_0 v_i_tr_0"
).split()
PI = {n: i for i, n in enumerate(PNAMES)}

# effect vector layout: what is concealed in the helicopter (sensor effects are applied when recording)
ENAMES = (
    "tau_lat tau_lon tau_col tau_ped k_ge K_gov J_rot P_0 k_mu tau_lambda x_cp z_cp J_xz dx dy dz "
    "tr_loss cyc_dead lat_gain_nl"
).split()
EI = {n: i for i, n in enumerate(ENAMES)}

# state layout: the paper's 15, four servo positions, rotor speed ratio, lagged induced velocity
NZ = 21
XN, YN, ZN, U_, V_, W_, P_, Q_, R_, PHI, THETA, PSI, AS, BS, DINT = range(15)
SERVO = 15
OMEGA = 19
VLAG = 20


def load_parameters(path: Path = VEHICLE_FILE, **changes: float) -> np.ndarray:
    """The vehicle file's values in this module's layout (``changes`` override them)."""
    data = tomllib.loads(Path(path).read_text(encoding="utf-8"))["parameters"]
    vals = {k: float(v["value"]) for k, v in data.items()}
    vals.update(changes)
    return np.array([vals[n] for n in PNAMES])


@njit(cache=True)
def _recursion(k: float, w_bl: float, uv2: float, w_r: float, qT: float, v0: float) -> tuple[float, float]:
    """The paper's 10-loop recursion of Eqs 9-11 (22-24): (T, v_i), from the start value v0."""
    v = v0
    for _ in range(10):
        T = k * (w_bl - v)
        vh2 = uv2 + w_r * (w_r - 2.0 * v)
        vi2 = math.sqrt(0.25 * vh2 * vh2 + (T * qT) ** 2) - 0.5 * vh2
        v = math.sqrt(max(vi2, 0.0))
    return k * (w_bl - v), v


# parameter indices (compile-time constants of the kernels)
_I_beta_mr = 0
_I_beta_sb = 1
_R_mr = 2
_R_sb_in = 3
_R_sb_out = 4
_R_tr = 5
_S_fx = 6
_S_fy = 7
_S_fz = 8
_S_hf = 9
_S_vf = 10
_b_mr = 11
_b_tr = 12
_c_mr = 13
_c_sb = 14
_c_tr = 15
_e_mr = 16
_g = 17
_m = 18
_n_tr = 19
_Omega_mr = 20
_rho = 21
_D_hf = 22
_D_tr = 23
_D_vf = 24
_H_mr = 25
_H_tr = 26
_H_vf = 27
_J_xx = 28
_J_yy = 29
_J_zz = 30
_A_lon = 31
_B_lat = 32
_C_lon = 33
_D_lat = 34
_K_sb = 35
_K_col = 36
_K_ped = 37
_theta_col_0 = 38
_theta_ped_0 = 39
_C_D0 = 40
_C_la_hf = 41
_C_la_vf = 42
_K_beta = 43
_K_a = 44
_K_P = 45
_K_I = 46
_C_la_mr = 47
_C_la_tr = 48
_C_la_sb = 49
_A_bs = 50
_B_as = 51
_alpha_st = 52
_lambda_vf = 53
_v_i_mr_0 = 54
_v_i_tr_0 = 55


_E_tau_lat = 0
_E_tau_lon = 1
_E_tau_col = 2
_E_tau_ped = 3
_E_k_ge = 4
_E_K_gov = 5
_E_J_rot = 6
_E_P_0 = 7
_E_k_mu = 8
_E_tau_lambda = 9
_E_x_cp = 10
_E_z_cp = 11
_E_J_xz = 12
_E_dx = 13
_E_dy = 14
_E_dz = 15
_E_tr_loss = 16
_E_cyc_dead = 17
_E_lat_gain_nl = 18


@njit(cache=True)
def derivs(
    z: np.ndarray, cmd: np.ndarray, wind: np.ndarray, P: np.ndarray, E: np.ndarray, out: np.ndarray
) -> np.ndarray:
    """dz/dt of the helicopter with the concealed effects ``E``; ``cmd`` the (delayed) commands,
    ``wind`` the NED air velocity. ``out`` receives the specific force F/m (body) and T_mr, P_mr."""
    zd = np.zeros(NZ)
    u, v, w = z[U_], z[V_], z[W_]
    p, q, r = z[P_], z[Q_], z[R_]
    phi, th, psi = z[PHI], z[THETA], z[PSI]
    a_s, b_s = z[AS], z[BS]
    sp, cp = math.sin(phi), math.cos(phi)
    st, ct = math.sin(th), math.cos(th)
    ss, cs = math.sin(psi), math.cos(psi)
    # Eq 2: body to NED
    R11, R12, R13 = ct * cs, sp * st * cs - cp * ss, cp * st * cs + sp * ss
    R21, R22, R23 = ct * ss, sp * st * ss + cp * cs, cp * st * ss - sp * cs
    R31, R32, R33 = -st, sp * ct, cp * ct
    zd[XN] = R11 * u + R12 * v + R13 * w  # Eq 1
    zd[YN] = R21 * u + R22 * v + R23 * w
    zd[ZN] = R31 * u + R32 * v + R33 * w
    zd[PHI] = p + sp * st / ct * q + cp * st / ct * r  # Eqs 3-4
    zd[THETA] = cp * q - sp * r
    zd[PSI] = sp / ct * q + cp / ct * r
    # Eq 5: air velocity in body axes
    ua = u - (R11 * wind[0] + R21 * wind[1] + R31 * wind[2])
    va = v - (R12 * wind[0] + R22 * wind[1] + R32 * wind[2])
    wa = w - (R13 * wind[0] + R23 * wind[1] + R33 * wind[2])
    # servos: first-order lag where a time constant is given
    d = np.empty(4)
    for i in range(4):
        tau = E[_E_tau_lat + i]
        if tau > 0.0:
            d[i] = z[SERVO + i]
            zd[SERVO + i] = (cmd[i] - z[SERVO + i]) / tau
        else:
            d[i] = cmd[i]
    # outside the catalog: a dead band of the cyclic linkage, a nonlinear lateral linkage gain
    db = E[_E_cyc_dead]
    if db > 0.0:
        for i in range(2):
            x = d[i]
            d[i] = 0.0 if abs(x) < db else x - db * (1.0 if x > 0 else -1.0)
    if E[_E_lat_gain_nl] != 0.0:
        d[0] = d[0] * (1.0 + E[_E_lat_gain_nl] * abs(d[0]))
    rho = P[_rho]
    m = P[_m]
    g = P[_g]
    # rotor speed
    K_gov = E[_E_K_gov]
    om = z[OMEGA] if K_gov > 0.0 else 1.0
    Om = P[_Omega_mr] * om
    Om_tr = P[_n_tr] * Om
    R = P[_R_mr]
    # flapping time constants, Eqs 40-44, at the current rotor speed
    gam_mr = rho * P[_c_mr] * P[_C_la_mr] * R**4 / P[_I_beta_mr]
    tau_mr = 16.0 / (gam_mr * Om) / (1.0 - 8.0 * P[_e_mr] / (3.0 * R))
    gam_sb = rho * P[_c_sb] * P[_C_la_sb] * (P[_R_sb_out] ** 4 - P[_R_sb_in] ** 4) / P[_I_beta_sb]
    tau_sb = 16.0 / (gam_sb * Om)
    te = tau_mr + tau_sb
    # main rotor, Eqs 9-14, with ground effect on the Eq 9 gain
    th_col = P[_K_col] * d[2] + P[_theta_col_0]
    w_r = wa + a_s * ua - b_s * va
    w_bl = w_r + 2.0 / 3.0 * Om * R * th_col
    kT = rho * Om * R * R * P[_C_la_mr] * P[_b_mr] * P[_c_mr] / 4.0
    k_ge = E[_E_k_ge]
    if k_ge > 0.0:
        zr = max(-z[ZN] + P[_H_mr], 0.05 * R)
        s = k_ge * (R / (4.0 * zr)) ** 2
        kT = kT / (1.0 - min(s, 0.5))
    qT = 1.0 / (2.0 * rho * math.pi * R * R)
    T_qs, vi = _recursion(kT, w_bl, ua * ua + va * va, w_r, qT, P[_v_i_mr_0])
    T = T_qs
    if E[_E_tau_lambda] > 0.0:  # dynamic inflow: the thrust follows the lagged induced velocity
        T = kT * (w_bl - z[VLAG])
        zd[VLAG] = (vi - z[VLAG]) / E[_E_tau_lambda]
    X_mr = -T * math.sin(a_s)  # Eq 15
    Y_mr = T * math.sin(b_s)
    Z_mr = -T * math.cos(a_s) * math.cos(b_s)
    L_mr = (P[_K_beta] + T * P[_H_mr]) * math.sin(b_s)  # Eq 16
    M_mr = (P[_K_beta] + T * P[_H_mr]) * math.sin(a_s)
    # fuselage, Eqs 30-32
    c = 0.5 * rho
    X_f = -c * P[_S_fx] * ua * vi if abs(ua) <= vi else -c * P[_S_fx] * ua * abs(ua)
    Y_f = -c * P[_S_fy] * va * vi if abs(va) <= vi else -c * P[_S_fy] * va * abs(va)
    Z_f = -c * P[_S_fz] * (wa - vi) * abs(wa - vi)
    # power, Eqs 17-21, and the main rotor torque
    P_pr = (
        rho * Om * R * R * P[_C_D0] * P[_b_mr] * P[_c_mr] / 8.0 * ((Om * R) ** 2 + 4.6 * (ua * ua + va * va))
    )
    P_i = T_qs * vi
    P_pa = abs(X_f * ua) + abs(Y_f * va) + abs(Z_f * (wa - vi))
    P_c = -m * g * wa if wa < 0.0 else 0.0
    P_mr = P_pr + P_i + P_pa + P_c
    N_mr = -P_mr / Om
    # yaw gyro, Eqs 49-50
    err = P[_K_a] * d[3] - r
    zd[DINT] = err
    dped = P[_K_P] * err + P[_K_I] * z[DINT]
    th_ped = P[_K_ped] * dped + P[_theta_ped_0]
    # tail rotor, Eqs 22-29 (outside the catalog: a thrust loss growing with the sideslip speed)
    D_tr, H_tr, R_tr = P[_D_tr], P[_H_tr], P[_R_tr]
    w_rt = va - r * D_tr + p * H_tr
    w_blt = w_rt + 2.0 / 3.0 * Om_tr * R_tr * th_ped
    kt = rho * Om_tr * R_tr * R_tr * P[_C_la_tr] * P[_b_tr] * P[_c_tr] / 4.0
    if E[_E_tr_loss] > 0.0:
        kt = kt / (1.0 + E[_E_tr_loss] * va * va)
    qTt = 1.0 / (2.0 * rho * math.pi * R_tr * R_tr)
    T_tr, vi_tr = _recursion(kt, w_blt, (wa + q * D_tr) ** 2 + ua * ua, w_rt, qTt, P[_v_i_tr_0])
    Y_tr = -T_tr
    L_tr = Y_tr * H_tr
    N_tr = -Y_tr * D_tr
    # vertical fin, Eqs 33-35; horizontal fin, Eqs 36-38 (attached when |v| <= tan(alpha_st) |u_a|)
    tan_st = math.tan(P[_alpha_st])
    v_vf = va - r * P[_D_vf] - P[_lambda_vf] * vi_tr
    if abs(v_vf) <= tan_st * abs(ua):
        Y_vf = -c * P[_C_la_vf] * P[_S_vf] * v_vf * abs(ua)
    else:
        Y_vf = -c * P[_S_vf] * v_vf * abs(v_vf)
    L_vf = Y_vf * P[_H_vf]
    N_vf = -Y_vf * P[_D_vf]
    w_hf = wa + q * P[_D_hf] - vi
    if abs(w_hf) <= tan_st * abs(ua):
        Z_hf = -c * P[_C_la_hf] * P[_S_hf] * w_hf * abs(ua)
    else:
        Z_hf = -c * P[_S_hf] * w_hf * abs(w_hf)
    M_hf = Z_hf * P[_D_hf]
    # totals, Eq 8
    X = X_mr + X_f
    Y = Y_mr + Y_f + Y_tr + Y_vf
    Z = Z_mr + Z_f + Z_hf
    L = L_mr + L_vf + L_tr
    M = M_mr + M_hf
    N = N_mr + N_vf + N_tr
    # fuselage drag at a centre of pressure (free-stream part of Eqs 30-32)
    x_cp, z_cp = E[_E_x_cp], E[_E_z_cp]
    if x_cp != 0.0 or z_cp != 0.0:
        Xs = -c * P[_S_fx] * abs(ua) * ua
        Ys = -c * P[_S_fy] * abs(va) * va
        Zs = -c * P[_S_fz] * abs(wa) * wa
        L += -z_cp * Ys
        M += z_cp * Xs - x_cp * Zs
        N += x_cp * Ys
    # moments of the forces about a displaced CG
    dx, dy, dz = E[_E_dx], E[_E_dy], E[_E_dz]
    if dx != 0.0 or dy != 0.0 or dz != 0.0:
        L += -(dy * Z - dz * Y)
        M += -(dz * X - dx * Z)
        N += -(dx * Y - dy * X)
    # Eq 6
    zd[U_] = r * v - q * w + X / m - g * st
    zd[V_] = p * w - r * u + Y / m + g * sp * ct
    zd[W_] = q * u - p * v + Z / m + g * cp * ct
    # Eq 7 with the full inertia tensor J = [[Jxx, 0, -Jxz], [0, Jyy, 0], [-Jxz, 0, Jzz]]
    Jxx, Jyy, Jzz, Jxz = P[_J_xx], P[_J_yy], P[_J_zz], E[_E_J_xz]
    Hx = Jxx * p - Jxz * r
    Hy = Jyy * q
    Hz = Jzz * r - Jxz * p
    bx = L - (q * Hz - r * Hy)
    by = M - (r * Hx - p * Hz)
    bz = N - (p * Hy - q * Hx)
    det = Jxx * Jzz - Jxz * Jxz
    zd[P_] = (Jzz * bx + Jxz * bz) / det
    zd[Q_] = by / Jyy
    zd[R_] = (Jxz * bx + Jxx * bz) / det
    # flapping, Eqs 47-48, with flapback from the advance ratio
    da = 0.0
    dbs = 0.0
    if E[_E_k_mu] != 0.0:
        tip = Om * R
        da = E[_E_k_mu] * (ua / tip) / te
        dbs = -E[_E_k_mu] * (va / tip) / te
    k1 = (tau_mr + P[_K_sb] * tau_sb) / te
    zd[AS] = (
        -k1 * q
        - a_s / te
        + tau_mr * P[_A_bs] / te * b_s
        + (P[_A_lon] + P[_K_sb] * P[_C_lon]) / te * d[1]
        + da
    )
    zd[BS] = (
        -k1 * p
        + tau_mr * P[_B_as] / te * a_s
        - b_s / te
        + (P[_B_lat] + P[_K_sb] * P[_D_lat]) / te * d[0]
        + dbs
    )
    # rotor speed with a proportional governor
    if K_gov > 0.0:
        P_e = E[_E_P_0] + K_gov * (1.0 - om)
        zd[OMEGA] = (P_e - P_mr) / (E[_E_J_rot] * P[_Omega_mr] ** 2 * max(om, 0.2))
    out[0] = X / m
    out[1] = Y / m
    out[2] = Z / m
    out[3] = T
    out[4] = P_mr
    return zd


@njit(cache=True)
def _rk4(
    z: np.ndarray, cmd: np.ndarray, wind: np.ndarray, P: np.ndarray, E: np.ndarray, h: float, out: np.ndarray
) -> np.ndarray:
    k1 = derivs(z, cmd, wind, P, E, out)
    scratch = np.empty(5)
    k2 = derivs(z + 0.5 * h * k1, cmd, wind, P, E, scratch)
    k3 = derivs(z + 0.5 * h * k2, cmd, wind, P, E, scratch)
    k4 = derivs(z + h * k3, cmd, wind, P, E, scratch)
    return z + h / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)


@njit(cache=True)
def advance(
    z: np.ndarray,
    U: np.ndarray,
    k: int,
    Tc: float,
    delay: np.ndarray,
    wind: np.ndarray,
    P: np.ndarray,
    E: np.ndarray,
    nsub: int,
    out: np.ndarray,
) -> np.ndarray:
    """One control period [k Tc, (k + 1) Tc) in ``nsub`` RK4 steps; the commands ``U`` (held from
    each control instant) reach the helicopter ``delay`` [s] later, per channel."""
    h = Tc / nsub
    cmd = np.empty(4)
    for j in range(nsub):
        t = k * Tc + j * h
        for i in range(4):
            idx = int(math.floor((t - delay[i]) / Tc + 1e-9))  # noqa: RUF046 (numba)
            cmd[i] = U[max(idx, 0), i]
        z = _rk4(z, cmd, wind, P, E, h, out if j == 0 else np.empty(5))
    return z


def _f(z: np.ndarray, u: np.ndarray, P: np.ndarray, E: np.ndarray) -> np.ndarray:
    return derivs(z, u, np.zeros(3), P, E, np.empty(5))


def trim_hover(
    P: np.ndarray, E: np.ndarray | None = None, height: float = 3.0
) -> tuple[np.ndarray, np.ndarray]:
    """(z, u): hover at ``height`` m with zero rates (fsolve on Eqs 6-7 and 47-48; delta_ped = 0,
    the yaw gyro's integrator holding the tail-rotor pitch)."""
    E = np.zeros(len(ENAMES)) if E is None else E

    def state(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        z = np.zeros(NZ)
        z[ZN] = -height
        z[PHI], z[THETA], z[AS], z[BS], z[DINT] = x[3], x[4], x[5], x[6], x[7]
        u = np.array([x[0], x[1], x[2], 0.0])
        z[SERVO : SERVO + 4] = u
        z[OMEGA] = 1.0
        return z, u

    def res(x: np.ndarray) -> np.ndarray:
        z, u = state(x)
        d = _f(z, u, P, E)
        return d[[U_, V_, W_, P_, Q_, R_, AS, BS]]

    x = fsolve(res, np.array([0.0, 0.0, -0.17, 0.04, 0.0, 0.0, 0.0, 0.02]), xtol=1e-12)
    z, u = state(x)
    out = np.empty(5)
    derivs(z, u, np.zeros(3), P, E, out)
    z[VLAG] = 0.0
    return z, u


def lqr(P: np.ndarray, Tc: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(K, z_trim, u_trim): a discrete LQR at the control period on this model's linearization about
    hover (the flapping angles and the gyro integrator, which are not measured, come from an
    observer running the nominal Eqs 47-48 and 50 on the measurements)."""
    from scipy.linalg import expm

    z0, u0 = trim_hover(P)
    E = np.zeros(len(ENAMES))
    idx = list(range(15))
    n, m = len(idx), 4
    A = np.zeros((n, n))
    B = np.zeros((n, m))
    for j, s in enumerate(idx):
        dz = np.zeros(NZ)
        dz[s] = 1e-5
        A[:, j] = (_f(z0 + dz, u0, P, E) - _f(z0 - dz, u0, P, E))[idx] / 2e-5
    for j in range(m):
        du = np.zeros(4)
        du[j] = 1e-5
        zp, zm = z0.copy(), z0.copy()
        zp[SERVO + j] += 1e-5
        zm[SERVO + j] -= 1e-5
        B[:, j] = (_f(zp, u0 + du, P, E) - _f(zm, u0 - du, P, E))[idx] / 2e-5
    M = expm(np.block([[A, B], [np.zeros((m, n + m))]]) * Tc)
    Ad, Bd = M[:n, :n], M[:n, n:]
    q = np.array([1.0, 1.0, 5.0, 0.6, 0.6, 1.5, 0.05, 0.05, 0.1, 4.0, 4.0, 2.0, 0.02, 0.02, 0.02])
    Rw = np.diag([40.0, 40.0, 40.0, 40.0])
    X = solve_discrete_are(Ad, Bd, np.diag(q), Rw)
    K = np.linalg.solve(Rw + Bd.T @ X @ Bd, Bd.T @ X @ Ad)
    return K, z0, u0


# --- manoeuvres -----------------------------------------------------------------------------------


def _chirp(t: np.ndarray, t0: float, dur: float, w0: float, w1: float, amp: float) -> np.ndarray:
    """A logarithmic frequency sweep from w0 to w1 rad/s over [t0, t0 + dur], faded in and out."""
    s = np.clip((t - t0) / dur, 0.0, 1.0)
    k = math.log(w1 / w0)
    phase = w0 * dur * (np.exp(k * s) - 1.0) / k
    fade = np.clip(np.minimum(s, 1.0 - s) * 10.0, 0.0, 1.0)
    inside = (t >= t0) & (t <= t0 + dur)
    return np.where(inside, amp * fade * np.sin(phase), 0.0)


def _3211(t: np.ndarray, t0: float, unit: float, amp: float) -> np.ndarray:
    """A 3-2-1-1 sequence (Koehler) of ``unit`` s steps starting at t0."""
    edges = t0 + unit * np.cumsum([0, 3, 2, 1, 1])
    signs = (1.0, -1.0, 1.0, -1.0)
    out = np.zeros_like(t)
    for a, b, s in zip(edges[:-1], edges[1:], signs, strict=True):
        out[(t >= a) & (t < b)] = s * amp
    return out


def _multisine(
    rng: np.random.Generator, t: np.ndarray, amp: float, w_lo: float, w_hi: float, n: int
) -> np.ndarray:
    w = np.exp(rng.uniform(math.log(w_lo), math.log(w_hi), n))
    ph = rng.uniform(0.0, 2.0 * math.pi, n)
    s = np.sin(np.outer(t, w) + ph).sum(axis=1)
    return amp * s / (np.std(s) + 1e-12)


@dataclass(frozen=True)
class Plan:
    """A manoeuvre of this generator: its reference and excitation, the air, the sensors."""

    kind: str = "mixed"  # hover_sweeps | forward | sideslip | low_hover | mixed | pirouette
    duration_s: float = 60.0
    rate_hz: float = 100.0
    control_hz: float = 100.0
    turbulence_m_s: float = 0.2
    amplitude: float = 1.0  # excitation scale
    speed_m_s: float = 5.0
    height_m: float = 3.0
    noise: float = 1.0  # sensor noise scale
    flapping: bool = False  # record a_s, b_s (real logs do not)
    wind_n_m_s: float = 0.0  # a steady wind that is no effect but the air (not concealed)
    wind_e_m_s: float = 0.0


def _integral(y: np.ndarray, t: np.ndarray) -> np.ndarray:
    return np.concatenate([[0.0], np.cumsum(0.5 * (y[1:] + y[:-1]) * np.diff(t))])


def reference(
    plan: Plan, t: np.ndarray, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """NED position (n, 3), NED velocity (n, 3) and heading (n,) references of the manoeuvre."""
    n = t.size
    pos = np.zeros((n, 3))
    vel = np.zeros((n, 3))
    psi = np.zeros(n)
    h = plan.height_m
    V = plan.speed_m_s
    if plan.kind in ("hover_sweeps", "pirouette"):
        pos[:, 2] = -h
        if plan.kind == "pirouette":
            rate = 0.6 * np.sin(2 * math.pi * t / 30.0)
            psi = _integral(rate, t)
    elif plan.kind == "low_hover":
        w = 2 * math.pi / 14.0
        pos[:, 2] = -(h + 0.5 * h * (1 - np.cos(w * t)))
        vel[:, 2] = -0.5 * h * w * np.sin(w * t)
        pos[:, 0] = 1.0 * np.sin(2 * math.pi * t / 23.0)
        vel[:, 0] = 1.0 * 2 * math.pi / 23.0 * np.cos(2 * math.pi * t / 23.0)
    elif plan.kind in ("forward", "sideslip"):
        axis = 0 if plan.kind == "forward" else 1
        # accelerate for 8 s, cruise, decelerate, back the other way, repeated
        per = 30.0
        s = (t % per) / per
        prof = np.where(
            s < 0.5,
            np.sin(math.pi * np.clip(s / 0.5, 0, 1)),
            -np.sin(math.pi * np.clip((s - 0.5) / 0.5, 0, 1)),
        )
        prof = np.clip(1.6 * prof, -1.0, 1.0)
        vel[:, axis] = V * prof
        pos[:, axis] = _integral(vel[:, axis], t)
        pos[:, 2] = -h
    else:  # mixed: a figure eight with climbs and descents
        w1, w2 = 2 * math.pi / 19.0, 2 * math.pi / 13.0
        pos[:, 0] = V / w1 * np.sin(w1 * t)
        vel[:, 0] = V * np.cos(w1 * t)
        pos[:, 1] = 0.6 * V / w2 * np.sin(w2 * t)
        vel[:, 1] = 0.6 * V * np.cos(w2 * t)
        w3 = 2 * math.pi / 25.0
        pos[:, 2] = -(h + 1.5 * np.sin(w3 * t))
        vel[:, 2] = -1.5 * w3 * np.cos(w3 * t)
        psi = 0.5 * np.sin(2 * math.pi * t / 21.0)
    return pos, vel, psi


def excitation(plan: Plan, t: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Per-input excitation (n, 4) added to the controller's commands."""
    A = plan.amplitude
    ex = np.zeros((t.size, 4))
    T = plan.duration_s
    if plan.kind == "hover_sweeps":
        amps = (0.10, 0.10, 0.08, 0.16)
        order = (3, 0, 1, 2)  # pedal, lateral, longitudinal, collective
        seg = T / 4
        for j, i in enumerate(order):
            ex[:, i] += _chirp(t, j * seg + 0.5, seg - 1.0, 0.6, 14.0, A * amps[i])
        for i in range(4):
            ex[:, i] += _multisine(rng, t, 0.15 * A * amps[i], 0.5, 12.0, 12)
    elif plan.kind in ("forward", "sideslip", "pirouette"):
        amps = (0.05, 0.05, 0.05, 0.08)
        for i in range(4):
            ex[:, i] += _multisine(rng, t, A * amps[i], 0.4, 14.0, 20)
            for t0 in np.arange(2.0 + 1.7 * i, T - 8.0, 17.0):
                ex[:, i] += _3211(t, t0, 0.25, 1.2 * A * amps[i])
    elif plan.kind == "low_hover":
        amps = (0.05, 0.05, 0.07, 0.07)
        for i in range(4):
            ex[:, i] += _multisine(rng, t, A * amps[i], 0.3, 14.0, 20)
    else:
        amps = (0.05, 0.05, 0.05, 0.07)
        for i in range(4):
            ex[:, i] += _multisine(rng, t, A * amps[i], 0.3, 15.0, 24)
            for t0 in np.arange(5.0 + 2.3 * i, T - 5.0, 23.0):
                ex[:, i] += _3211(t, t0, 0.2, A * amps[i])
    return ex


def dryden(plan: Plan, t: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Dryden turbulence (n, 3) NED [m/s] at the plan's height and speed (MIL-F-8785C low altitude:
    L_w = h, L_u = L_v = h / (0.177 + 0.000823 h)^1.2 with h in ft; u first order, v and w second
    order), bilinear-discretized, scaled to the plan's rms per axis."""
    from scipy.signal import bilinear, lfilter

    sigma = plan.turbulence_m_s
    out = np.zeros((t.size, 3))
    if sigma <= 0:
        return out
    dt = float(t[1] - t[0])
    h_ft = max(plan.height_m, 0.5) / 0.3048
    L_w = h_ft * 0.3048
    L_uv = h_ft / (0.177 + 0.000823 * h_ft) ** 1.2 * 0.3048
    V = max(plan.speed_m_s * (0.0 if plan.kind in ("hover_sweeps", "pirouette", "low_hover") else 0.7), 1.5)
    for i, L in enumerate((L_uv, L_uv, L_w)):
        T = L / V
        if i == 0:
            b, a = [1.0], [T, 1.0]
        else:
            b, a = [math.sqrt(3.0) * T, 1.0], [T * T, 2 * T, 1.0]
        bd, ad = bilinear(b, a, 1.0 / dt)
        x = lfilter(bd, ad, rng.standard_normal(t.size + 4000))[4000:]
        out[:, i] = sigma * x / (np.std(x) + 1e-12)
    return out


# measurement noise (1 sigma, at plan.noise = 1): this generator's own levels
NOISE = {
    "pos": 0.03,
    "vel": 0.04,
    "rate": 0.004,
    "att": 0.003,
    "psi": 0.004,
    "flap": 0.001,
    "acc": 0.08,
}

# physics outside the catalog, applied on the recording side (sensor) or in the helicopter (E)
OUTSIDE_SENSOR = ("gyro_lag_s", "imu_roll_rad", "imu_pitch_rad", "vibration_m_s2")


@dataclass
class Flight:
    """What to conceal: catalog effects (their documented parameters), sensor biases, physics no
    catalog effect describes, and the parameters the helicopter really has."""

    effects: dict[str, dict[str, float]] = field(default_factory=dict)
    outside: dict[str, float] = field(default_factory=dict)
    params: dict[str, float] = field(default_factory=dict)
    vehicle_file: Path = VEHICLE_FILE
    fbl_rate_gain: float = 0.0  # > 0: the recorded cyclic inputs are rate commands of a flybarless unit


def effect_vector(
    P: np.ndarray, effects: dict[str, dict[str, float]]
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(E, delays (4), sensor biases (6)) of the concealed catalog effects, from their documented
    parameters."""
    E = np.zeros(len(ENAMES))
    delay = np.zeros(4)
    bias = np.zeros(6)
    ch = ("lat", "lon", "col", "ped")
    for name, v in effects.items():
        if name == "actuator_delay":
            delay[:] = [v.get(f"delta_{c}_s", 0.0) for c in ch]
        elif name == "servo_lag":
            E[:4] = [v.get(f"tau_{c}_s", 0.0) for c in ch]
        elif name == "ground_effect":
            E[EI["k_ge"]] = v.get("k_ge", 0.0)
        elif name == "rotor_speed_droop":
            E[EI["K_gov"]] = v["K_gov_W"]
            E[EI["J_rot"]] = v.get("J_rot_kgm2", 0.3)
            E[EI["P_0"]] = v.get("P_0_W", 0.0)
        elif name == "flapback":
            E[EI["k_mu"]] = v["k_mu_rad"]
        elif name == "dynamic_inflow":
            E[EI["tau_lambda"]] = v["tau_lambda_s"]
        elif name == "fuselage_moment":
            E[EI["x_cp"]] = v.get("x_cp_m", 0.0)
            E[EI["z_cp"]] = v.get("z_cp_m", 0.0)
        elif name == "inertia_product":
            E[EI["J_xz"]] = v["J_xz_kgm2"]
        elif name == "cg_offset":
            E[EI["dx"]], E[EI["dy"]], E[EI["dz"]] = v.get("dx_m", 0.0), v.get("dy_m", 0.0), v.get("dz_m", 0.0)
        elif name == "sensor_bias":
            names = (
                "gyro_p_rad_s",
                "gyro_q_rad_s",
                "gyro_r_rad_s",
                "accel_x_m_s2",
                "accel_y_m_s2",
                "accel_z_m_s2",
            )
            bias[:] = [v.get(k, 0.0) for k in names]
        elif name != "wind":
            raise KeyError(name)
    return E, delay, bias


def _row_means(U: np.ndarray, keep: np.ndarray, step: int) -> np.ndarray:
    """The commands of each recorded row: their mean over the row's period (the controller may run
    faster than the log; a log reader resamples them this way, with anti-aliasing, not by picking
    the nearest sample)."""
    if step == 1:
        return U[keep].copy()
    return np.stack([U[k : k + step].mean(axis=0) for k in keep])


def fly(flight: Flight, plan: Plan, seed: int):
    """Fly ``plan`` with ``flight`` concealed; the Recording of what the sensors saw (a_s, b_s NaN
    unless the plan records them). Raises RuntimeError when the closed loop loses the helicopter."""
    from heli_sitl.recording import Recording

    rng = np.random.default_rng(seed)
    P_true = load_parameters(flight.vehicle_file, **flight.params)
    P_design = P_true  # the autopilot is tuned for the helicopter it flies
    Tc = 1.0 / plan.control_hz
    nsub = max(1, round(Tc / 0.002))
    K, z_trim, u_trim = lqr(P_design, Tc)
    E, delay, bias = effect_vector(P_true, flight.effects)
    for k, v in flight.outside.items():
        if k in EI:
            E[EI[k]] = v
    if E[EI["K_gov"]] > 0.0 and E[EI["P_0"]] <= 0.0:
        z0, u0 = trim_hover(P_true)
        out = np.empty(5)
        derivs(z0, u0, np.zeros(3), P_true, np.zeros(len(ENAMES)), out)
        E[EI["P_0"]] = out[4]
    steady = np.zeros(3)
    if "wind" in flight.effects:
        w = flight.effects["wind"]
        steady = np.array([w.get("wind_n_m_s", 0.0), w.get("wind_e_m_s", 0.0), w.get("wind_d_m_s", 0.0)])
    steady += np.array([plan.wind_n_m_s, plan.wind_e_m_s, 0.0])
    settle = 4.0
    n = round((plan.duration_s + settle) / Tc)
    t = np.arange(n) * Tc
    pos_r, vel_r, psi_r = reference(plan, np.maximum(t - settle, 0.0), rng)
    exc = excitation(plan, t - settle, rng) * (t >= settle)[:, None]
    gust = dryden(plan, t, rng)
    # turbulence is the fluctuation about the air's steady motion (a steady wind is the catalog's
    # wind effect, or the plan's): zero mean over the recorded part of the flight
    gust -= gust[t >= settle].mean(axis=0)
    z = z_trim.copy()
    z[ZN] = pos_r[0, 2]
    z[OMEGA] = 1.0
    out = np.empty(5)
    U = np.zeros((n, 4))  # the recorded commands
    Us = np.zeros((n, 4))  # what drives the servos (the same, but for a flybarless unit's cyclic)
    Z = np.zeros((n, NZ))
    A = np.zeros((n, 3))
    fbl_int = np.zeros(2)
    E0 = np.zeros(len(ENAMES))
    obs = z_trim[[AS, BS, DINT]].copy()  # the controller's observer of a_s, b_s and the integrator
    sd = (
        0.5
        * plan.noise
        * np.array([NOISE["pos"]] * 3 + [NOISE["vel"]] * 3 + [NOISE["rate"]] * 3 + [NOISE["att"]] * 3)
    )
    for k in range(n):
        Z[k] = z
        # the controller sees noisy states, and its observer's flapping and integrator
        meas = np.zeros(NZ)
        meas[:12] = z[:12] + sd * rng.standard_normal(12)
        meas[[AS, BS, DINT]] = obs
        meas[OMEGA] = 1.0
        meas = meas[:15]
        ref = z_trim[:15].copy()
        ref[XN : ZN + 1] = pos_r[k]
        c, s = math.cos(meas[PSI]), math.sin(meas[PSI])
        ref[U_] = c * vel_r[k, 0] + s * vel_r[k, 1]
        ref[V_] = -s * vel_r[k, 0] + c * vel_r[k, 1]
        ref[W_] = vel_r[k, 2]
        ref[PSI] = psi_r[k]
        err = meas - ref
        err[PSI] = (err[PSI] + math.pi) % (2 * math.pi) - math.pi
        u = u_trim - K @ err + exc[k]
        if flight.fbl_rate_gain > 0.0:
            # a flybarless unit between the sticks and the cyclic servos: servo = K (e + 2 int e),
            # e = 3 stick - (p, q) the rate error; the log records the sticks that gave these servos
            Us[k] = np.clip(u, -1.0, 1.0)
            gyro = meas[[P_, Q_]]
            e_r = (Us[k, :2] / flight.fbl_rate_gain - 2.0 * fbl_int) / (1.0 + 2.0 * Tc)
            fbl_int += Tc * e_r
            U[k] = Us[k]
            U[k, :2] = (e_r + gyro) / 3.0
        else:
            U[k] = np.clip(u, -1.0, 1.0)
            Us[k] = U[k]
        wind = steady + gust[k]
        zo = np.zeros(NZ)
        zo[:15] = meas
        zo[OMEGA] = 1.0
        zo[SERVO : SERVO + 4] = U[k]
        d_obs = derivs(zo, U[k], np.zeros(3), P_design, E0, np.empty(5))
        obs += Tc * d_obs[[AS, BS, DINT]]
        z = advance(z, Us, k, Tc, delay, wind, P_true, E, nsub, out)
        A[k] = out[:3]
        if not np.all(np.isfinite(z)) or z[ZN] > 0.0 or abs(z[PHI]) > 1.2 or abs(z[THETA]) > 1.2:
            raise RuntimeError(f"flight lost at t = {t[k]:.2f} s")
    # recording: every (control rate / recording rate)-th sample after the settling
    step = max(1, round(plan.control_hz / plan.rate_hz))
    keep = np.arange(round(settle / Tc), n, step)
    Zr = Z[keep]
    m = keep.size
    nz = plan.noise
    X = np.empty((m, 14))
    X[:, 0:3] = Zr[:, 0:3] + nz * NOISE["pos"] * rng.standard_normal((m, 3))
    X[:, 3:6] = Zr[:, 3:6] + nz * NOISE["vel"] * rng.standard_normal((m, 3))
    rates = Zr[:, 6:9].copy()
    acc = A[keep].copy()
    o = flight.outside
    if o.get("imu_roll_rad", 0.0) or o.get("imu_pitch_rad", 0.0):
        a, b = o.get("imu_roll_rad", 0.0), o.get("imu_pitch_rad", 0.0)
        Rx = np.array([[1, 0, 0], [0, math.cos(a), math.sin(a)], [0, -math.sin(a), math.cos(a)]])
        Ry = np.array([[math.cos(b), 0, -math.sin(b)], [0, 1, 0], [math.sin(b), 0, math.cos(b)]])
        Rm = Ry @ Rx
        rates = rates @ Rm.T
        acc = acc @ Rm.T
    if o.get("gyro_lag_s", 0.0) > 0.0:
        dt_r = step * Tc
        a = math.exp(-dt_r / o["gyro_lag_s"])
        from scipy.signal import lfilter

        rates = lfilter([1 - a], [1, -a], rates, axis=0, zi=np.outer([a], rates[0]).reshape(1, 3))[0]
    if o.get("vibration_m_s2", 0.0) > 0.0:
        tt = t[keep]
        f = 2 * math.pi * 17.3  # a structural mode aliased into the band (17.3 Hz at 100 Hz sampling)
        acc[:, 2] += o["vibration_m_s2"] * np.sin(f * tt)
        acc[:, 0] += 0.5 * o["vibration_m_s2"] * np.sin(f * tt + 1.0)
        rates[:, 1] += 0.05 * o["vibration_m_s2"] * np.sin(f * tt + 0.3)
    X[:, 6:9] = rates + bias[:3] + nz * NOISE["rate"] * rng.standard_normal((m, 3))
    X[:, 9:11] = Zr[:, 9:11] + nz * NOISE["att"] * rng.standard_normal((m, 2))
    X[:, 11] = Zr[:, 11] + nz * NOISE["psi"] * rng.standard_normal(m)
    if plan.flapping:
        X[:, 12:14] = Zr[:, 12:14] + nz * NOISE["flap"] * rng.standard_normal((m, 2))
    else:
        X[:, 12:14] = np.nan
    acc = acc + bias[3:] + nz * NOISE["acc"] * rng.standard_normal((m, 3))
    return Recording(
        time=np.round(t[keep] - t[keep[0]], 9),
        inputs=_row_means(U, keep, step),
        states=X,
        accel=acc,
        extra={"true_delta_ped_int": Zr[:, DINT].copy(), "true_omega": Zr[:, OMEGA].copy()},
        source=f"paper-generator {plan.kind} seed {seed}",
    )
