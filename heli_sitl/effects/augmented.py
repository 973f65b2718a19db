"""The augmented model: the paper's model (``dynamics.derivatives``, unchanged) plus the effects.

Pure compiled functions of (x, xa, u, p, e, q): x the 15 model states, xa the N_XA effect states,
u the (already delayed) inputs, p the vehicle vector, e the exogenous vector of the environment,
q the effect parameters (``layout``). Effects enter in three ways, in this order:

1. before the model: servo lag (the model sees the lagged servo positions), wind, rotor speed
   ratio, ground-effect thrust factor, flapback flapping rates and fuselage moments, all through
   the exogenous vector;
2. after the model, as additive forces and moments on the rigid body (Eqs 6-7 are linear in them):
   dynamic-inflow thrust correction, CG-offset moments, the product of inertia;
3. the effect-state rates: servo positions, rotor speed, lagged inflow.

With ``q = layout.q_neutral()`` the result equals ``dynamics.derivatives`` exactly.
"""

from __future__ import annotations

import numpy as np
from numba import prange

from heli_sitl.compiled import kernel, parallel_kernel
from heli_sitl.effects import (
    cg_offset,
    dynamic_inflow,
    flapback,
    fuselage_moment,
    ground_effect,
    inertia_product,
    rotor_speed_droop,
    servo_lag,
)
from heli_sitl.effects import layout as Lq
from heli_sitl.model import params as P
from heli_sitl.model import state as S
from heli_sitl.model.dynamics import derivatives
from heli_sitl.model.kinematics import air_velocity

NZ = S.N_STATES + Lq.N_XA
WORK_LEN = S.N_EXT + S.N_INPUTS + 6


@kernel
def aug_derivatives(
    x: np.ndarray,
    xa: np.ndarray,
    u: np.ndarray,
    p: np.ndarray,
    e0: np.ndarray,
    q: np.ndarray,
    x_dot: np.ndarray,
    xa_dot: np.ndarray,
    out: np.ndarray,
    work: np.ndarray,
) -> None:
    """Rates of the model states (x_dot) and the effect states (xa_dot); outputs into ``out``.

    ``work`` is scratch space of WORK_LEN elements (no allocation on the hot path).
    """
    e = work[: S.N_EXT]
    u_eff = work[S.N_EXT : S.N_EXT + S.N_INPUTS]
    for i in range(S.N_INPUTS):
        tau = q[Lq.Q_TAU_LAT + i]
        if tau > 0.0:
            u_eff[i] = xa[Lq.XA_LAT + i]
        else:
            u_eff[i] = u[i]
        xa_dot[Lq.XA_LAT + i] = servo_lag.lag_rate(u[i], xa[Lq.XA_LAT + i], tau)
    e[:] = e0
    e[S.WIND_N] += q[Lq.Q_WIND_N]
    e[S.WIND_E] += q[Lq.Q_WIND_E]
    e[S.WIND_D] += q[Lq.Q_WIND_D]
    droop = q[Lq.Q_DROOP_ON] > 0.0
    if droop:
        e[S.OMEGA_RATIO] = e0[S.OMEGA_RATIO] * xa[Lq.XA_OMEGA]
    e[S.K_T_MR] *= ground_effect.thrust_factor(x[S.Z_N], p[P.R_MR], p[P.H_MR], q[Lq.Q_K_GE])
    u_a, v_a, w_a = air_velocity(
        x[S.U], x[S.V], x[S.W], e[S.WIND_N], e[S.WIND_E], e[S.WIND_D], x[S.PHI], x[S.THETA], x[S.PSI]
    )
    Omega = p[P.OMEGA_MR] * e[S.OMEGA_RATIO]
    da, db = flapback.flapping_rates(u_a, v_a, Omega, p[P.R_MR], p[P.TAU_MR] + p[P.TAU_SB], q[Lq.Q_K_MU])
    e[S.DA_S] += da
    e[S.DB_S] += db
    if q[Lq.Q_X_CP] != 0.0 or q[Lq.Q_Z_CP] != 0.0:
        dL, dM, dN = fuselage_moment.moments(
            u_a, v_a, w_a, p[P.S_FX], p[P.S_FY], p[P.S_FZ], p[P.RHO], q[Lq.Q_X_CP], q[Lq.Q_Z_CP]
        )
        e[S.DL] += dL
        e[S.DM] += dM
        e[S.DN] += dN

    derivatives(x, u_eff, p, e, x_dot, out)

    m = p[P.M]
    J_xx, J_yy, J_zz = p[P.J_XX], p[P.J_YY], p[P.J_ZZ]
    dF = work[S.N_EXT + S.N_INPUTS : S.N_EXT + S.N_INPUTS + 3]
    dMom = work[S.N_EXT + S.N_INPUTS + 3 : WORK_LEN]
    dF[:] = 0.0
    dMom[:] = 0.0
    tau_l = q[Lq.Q_TAU_LAMBDA]
    if tau_l > 0.0:
        v_qs = out[S.O_V_I_MR]
        k = dynamic_inflow.thrust_gain(p[P.RHO], Omega, p[P.R_MR], p[P.C_LA_MR], p[P.B_MR], p[P.C_MR])
        dT = k * e[S.K_T_MR] * (v_qs - xa[Lq.XA_VI])
        cX, cY, cZ, cL, cM = dynamic_inflow.thrust_correction(dT, x[S.A_S], x[S.B_S], p[P.H_MR])
        dF[0] += cX
        dF[1] += cY
        dF[2] += cZ
        dMom[0] += cL
        dMom[1] += cM
        out[S.O_T_MR] += dT
        xa_dot[Lq.XA_VI] = (v_qs - xa[Lq.XA_VI]) / tau_l
    else:
        xa_dot[Lq.XA_VI] = 0.0
    if q[Lq.Q_CG_X] != 0.0 or q[Lq.Q_CG_Y] != 0.0 or q[Lq.Q_CG_Z] != 0.0:
        gL, gM, gN = cg_offset.moments(
            out[S.O_X] + dF[0],
            out[S.O_Y] + dF[1],
            out[S.O_Z] + dF[2],
            q[Lq.Q_CG_X],
            q[Lq.Q_CG_Y],
            q[Lq.Q_CG_Z],
        )
        dMom[0] += gL
        dMom[1] += gM
        dMom[2] += gN
    x_dot[S.U] += dF[0] / m
    x_dot[S.V] += dF[1] / m
    x_dot[S.W] += dF[2] / m
    x_dot[S.P] += dMom[0] / J_xx
    x_dot[S.Q] += dMom[1] / J_yy
    x_dot[S.R] += dMom[2] / J_zz
    J_xz = q[Lq.Q_J_XZ]
    if J_xz != 0.0:
        p_d, q_d, r_d = inertia_product.rates(
            x[S.P], x[S.Q], x[S.R], x_dot[S.P], x_dot[S.Q], x_dot[S.R], J_xx, J_yy, J_zz, J_xz
        )
        dMom[0] += J_xx * (p_d - x_dot[S.P])
        dMom[1] += J_yy * (q_d - x_dot[S.Q])
        dMom[2] += J_zz * (r_d - x_dot[S.R])
        x_dot[S.P], x_dot[S.Q], x_dot[S.R] = p_d, q_d, r_d
    for i in range(3):
        out[S.O_X + i] += dF[i]
        out[S.O_L + i] += dMom[i]
        out[S.O_A_X + i] += dF[i] / m
    if droop:
        xa_dot[Lq.XA_OMEGA] = rotor_speed_droop.omega_rate(
            xa[Lq.XA_OMEGA], out[S.O_P_MR], q[Lq.Q_J_ROT], q[Lq.Q_K_GOV], q[Lq.Q_P_0], p[P.OMEGA_MR]
        )
    else:
        xa_dot[Lq.XA_OMEGA] = 0.0


@kernel
def initial_effect_states(
    x: np.ndarray, u: np.ndarray, p: np.ndarray, e0: np.ndarray, q: np.ndarray
) -> np.ndarray:
    """Effect states in equilibrium with (x, u): servos at the commands, steady rotor speed, inflow."""
    xa = np.zeros(Lq.N_XA)
    for i in range(S.N_INPUTS):
        xa[Lq.XA_LAT + i] = u[i]
    xa[Lq.XA_OMEGA] = 1.0
    x_dot = np.empty(S.N_STATES)
    xa_dot = np.empty(Lq.N_XA)
    out = np.empty(S.N_OUT)
    work = np.empty(WORK_LEN)
    q0 = q.copy()
    q0[Lq.Q_TAU_LAMBDA] = 0.0
    if q[Lq.Q_DROOP_ON] > 0.0:
        for _ in range(60):  # fixed point of omega = 1 - (P_mr(omega) - P_0) / K_gov, damped
            aug_derivatives(x, xa, u, p, e0, q0, x_dot, xa_dot, out, work)
            w = 1.0 - (out[S.O_P_MR] - q[Lq.Q_P_0]) / q[Lq.Q_K_GOV]
            w_new = min(max(0.5 * (w + xa[Lq.XA_OMEGA]), 0.5), 1.2)
            if abs(w_new - xa[Lq.XA_OMEGA]) < 1e-10:
                xa[Lq.XA_OMEGA] = w_new
                break
            xa[Lq.XA_OMEGA] = w_new
    aug_derivatives(x, xa, u, p, e0, q0, x_dot, xa_dot, out, work)
    xa[Lq.XA_VI] = out[S.O_V_I_MR]
    return xa


@kernel
def aug_rk4_step(
    x: np.ndarray,
    xa: np.ndarray,
    u: np.ndarray,
    p: np.ndarray,
    e0: np.ndarray,
    q: np.ndarray,
    h: float,
    out: np.ndarray,
) -> None:
    """One RK4 step of (x, xa) in place; inputs and e held over the step; ``out`` at the start."""
    nx = S.N_STATES
    na = Lq.N_XA
    k = np.empty((4, nx + na))
    xt = np.empty(nx)
    at = np.empty(na)
    scratch = np.empty(S.N_OUT)
    xd = np.empty(nx)
    ad = np.empty(na)
    work = np.empty(WORK_LEN)
    for stage in range(4):
        if stage == 0:
            xt[:] = x
            at[:] = xa
        else:
            c = 1.0 if stage == 3 else 0.5
            for i in range(nx):
                xt[i] = x[i] + c * h * k[stage - 1, i]
            for i in range(na):
                at[i] = xa[i] + c * h * k[stage - 1, nx + i]
        aug_derivatives(xt, at, u, p, e0, q, xd, ad, out if stage == 0 else scratch, work)
        k[stage, :nx] = xd
        k[stage, nx:] = ad
    for i in range(nx):
        x[i] += h / 6.0 * (k[0, i] + 2.0 * k[1, i] + 2.0 * k[2, i] + k[3, i])
    for i in range(na):
        xa[i] += h / 6.0 * (k[0, nx + i] + 2.0 * k[1, nx + i] + 2.0 * k[2, nx + i] + k[3, nx + i])


@kernel
def aug_step(
    x: np.ndarray,
    xa: np.ndarray,
    u: np.ndarray,
    p: np.ndarray,
    e0: np.ndarray,
    q: np.ndarray,
    dt: float,
    substeps: int,
    out: np.ndarray,
) -> None:
    """Advance (x, xa) in place by one sample period ``dt`` in ``substeps`` RK4 steps."""
    scratch = np.empty(S.N_OUT)
    h = dt / substeps
    for j in range(substeps):
        aug_rk4_step(x, xa, u, p, e0, q, h, out if j == 0 else scratch)


@parallel_kernel
def replay_batch(
    X0: np.ndarray,
    XA0: np.ndarray,
    U: np.ndarray,
    p: np.ndarray,
    e0: np.ndarray,
    q: np.ndarray,
    dt: float,
    substeps: int,
) -> np.ndarray:
    """B short replays from X0 (B, 15), XA0 (B, N_XA) through U (B, n, 4); states (B, n + 1, 15)."""
    B = X0.shape[0]
    n = U.shape[1]
    Xs = np.empty((B, n + 1, S.N_STATES))
    for b in prange(B):
        x = X0[b].copy()
        xa = XA0[b].copy()
        out = np.empty(S.N_OUT)
        Xs[b, 0] = x
        for k in range(n):
            aug_step(x, xa, U[b, k], p, e0, q, dt, substeps, out)
            Xs[b, k + 1] = x
    return Xs


@kernel
def along_recording(
    X: np.ndarray,
    U: np.ndarray,
    Uh: np.ndarray,
    t: np.ndarray,
    p: np.ndarray,
    e0: np.ndarray,
    q: np.ndarray,
    int0: float,
    flap_recorded: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Model rates at the recorded states (equation error), with the unrecorded states filtered.

    U (n, 4) are the (delayed) commands, held over each sample period: they drive the effect states.
    Uh are the commands the rate at a sample sees where they act directly (the held commands averaged
    over the half periods either side, see ``diagnose.core``).
    X (n, 15) are recorded states; their yaw-gyro integrator (Eq 50, not recorded) and the effect
    states are integrated along the recording from ``int0`` and their equilibrium. Returns the
    model's state rates (n, 15), outputs (n, N_OUT), the filtered integrator (n,) and the filtered
    effect states (n, N_XA). Where ``flap_recorded`` (n,) is False the TPP angles a_s, b_s (Eqs
    47-48, stable first-order dynamics) are not taken from X (not recorded there) but integrated
    along the recording from the last recorded (or zero) values. Also returned: the TPP angles used
    (n, 2).
    """
    n = X.shape[0]
    XD = np.empty((n, S.N_STATES))
    OUT = np.empty((n, S.N_OUT))
    INT = np.empty(n)
    XA = np.empty((n, Lq.N_XA))
    FL = np.empty((n, 2))
    x = X[0].copy()
    x[S.DELTA_PED_INT] = int0
    xa = initial_effect_states(x, U[0], p, e0, q)
    xd = np.empty(S.N_STATES)
    ad = np.empty(Lq.N_XA)
    out = np.empty(S.N_OUT)
    work = np.empty(WORK_LEN)
    integ = int0
    fa = 0.0
    fb = 0.0
    for k in range(n):
        x[:] = X[k]
        x[S.DELTA_PED_INT] = integ
        if flap_recorded[k]:
            fa = X[k, S.A_S]
            fb = X[k, S.B_S]
        else:
            x[S.A_S] = fa
            x[S.B_S] = fb
        aug_derivatives(x, xa, Uh[k], p, e0, q, xd, ad, out, work)
        XD[k] = xd
        OUT[k] = out
        INT[k] = integ
        XA[k] = xa
        FL[k, 0] = x[S.A_S]
        FL[k, 1] = x[S.B_S]
        if k + 1 < n:
            h = t[k + 1] - t[k]
            # Eq 50 integrated exactly for held commands (or the servo's exponential path), with the
            # recorded yaw rate averaged over the step
            tau_p = q[Lq.Q_TAU_PED]
            u_p = U[k, S.DELTA_PED]
            if tau_p > 0.0:
                s_p = xa[Lq.XA_PED]
                d_mean = u_p + (s_p - u_p) * (tau_p / h) * (1.0 - np.exp(-h / tau_p))
            else:
                d_mean = u_p
            integ += h * (p[P.K_A] * min(max(d_mean, -1.0), 1.0) - 0.5 * (X[k, S.R] + X[k + 1, S.R]))
            # exponential update of lag-type states keeps the filter stable for any step
            for i in range(Lq.N_XA):
                tau = 0.0
                if i < 4:
                    tau = q[Lq.Q_TAU_LAT + i]
                elif i == Lq.XA_VI:
                    tau = q[Lq.Q_TAU_LAMBDA]
                if tau > 0.0:
                    target = U[k, i] if i < 4 else xa[i] + tau * ad[i]
                    xa[i] = target + (xa[i] - target) * np.exp(-h / tau)
                else:
                    xa[i] += h * ad[i]
            fa += h * xd[S.A_S]
            fb += h * xd[S.B_S]
    return XD, OUT, INT, XA, FL
