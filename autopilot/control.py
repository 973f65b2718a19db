"""Cascade flight control: position -> velocity -> attitude/collective -> body rate -> cyclic, and
heading -> yaw rate -> pedal.

Frames: NED for position and velocity, the heading frame (x forward along the nose projected on the
horizontal, y right) for the horizontal acceleration, 3-2-1 Euler angles for attitude, body axes for
rates. Inputs follow the model: delta_lat (+ roll right), delta_lon (+ pitch up), delta_col (+ less
thrust: K_col < 0), delta_ped (+ nose-left yaw rate: K_a < 0, Eqs 49-50).

Loops (each a pure function of its inputs, integrators held in one array ``I``):

- position: v_sp = v_ff + K_xy (p_sp - p), limited in speed and climb rate;
- velocity: a_sp = K_v (v_sp - v) + I_v; theta_sp = theta_trim - a_fwd / g, phi_sp = phi_trim +
  a_right / g, tilt-limited; collective delta_col = delta_col_trim + K_w (v_d,sp - v_d) + I_w,
  divided by cos(tilt) about the zero-thrust collective;
- attitude: body-rate setpoint from the Euler-angle error (Euler-rate to body-rate, Eq 3 inverse);
  an attitude-error integrator trims the cyclic;
- body rate: delta = delta_trim + FF omega_sp + K_rate (omega_sp - omega);
- yaw: r_sp = K_psi wrap(psi_sp - psi), limited; delta_ped = r_sp / K_a (the helicopter's yaw gyro
  holds the rate, Eq 50, and its own integrator removes the steady error).

Every integrator is clamped and stops integrating while its output saturates (anti-windup).

Gains come from the linearized model (:func:`derive_gains`): the steady body rate per unit cyclic,
the heave derivatives Z_w and Z_delta_col, and chosen loop bandwidths nested by a factor of about
four; the closed loop of the full 15-state linear model with these gains is checked in the tests.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from autopilot import estimator as E
from heli_sitl.compiled import kernel
from heli_sitl.model import state as S
from heli_sitl.model.linearize import linearize
from heli_sitl.model.params import Vehicle
from heli_sitl.model.trim import trim

# --- gain vector layout (the controller's float64 array, SI units) ----------------------------------
(
    G_RATE_P_ROLL, G_RATE_P_PITCH, G_FLAP_LAT_B, G_FLAP_LAT_A, G_FLAP_LON_A, G_FLAP_LON_B,
    G_ATT_P_ROLL, G_ATT_P_PITCH,
    G_ATT_I, G_ATT_I_MAX, G_RATE_MAX_ROLL, G_RATE_MAX_PITCH, G_YAW_P, G_YAWRATE_MAX, G_PED_FF,
    G_V_P, G_V_I, G_V_I_MAX, G_W_P, G_W_I, G_W_I_MAX, G_TILT_MAX, G_XY_P, G_Z_P, G_V_MAX,
    G_Z_UP_MAX, G_Z_DN_MAX, G_GRAV, G_COL0,
    G_LAT0, G_LON0,  # hover-trim cyclic, the flapping observer's operating point
    G_OBS,  # 12 observer coefficients follow: rows a_s, b_s; columns p, q, a_s, b_s, delta_lat, delta_lon
) = range(32)  # fmt: skip
N_GAINS = G_OBS + 12

# --- setpoint vector ----------------------------------------------------------------------------------
# p_n, p_e, p_d, v_n, v_e, v_d (feed-forward), psi, pos_xy (1: position control), pos_z, integrate (2 in
# flight: all integrators run; 1 lifting off: only the vertical one; 0 on the ground: all held)
# ... the reference's horizontal acceleration a_n, a_e (feed-forward) [m/s^2], and the track direction
# (unit n, e) with the weight of the along-track position error (1: full; below 1 while cruising, so the
# speed follows the velocity loop and not the slow wander of the position fix); the yaw-rate feed-forward
# [rad/s] added to the heading loop's rate; and the attitude setpoint (SP_ATT 1: roll phi, pitch theta
# [rad] and the collective delta_col given, the position and velocity loops bypassed)
(
    SP_PN, SP_PE, SP_PD, SP_VN, SP_VE, SP_VD, SP_PSI, SP_POS_XY, SP_POS_Z, SP_INTEGRATE, SP_AN, SP_AE,
    SP_UN, SP_UE, SP_ALONG, SP_YAWRATE, SP_ATT, SP_PHI, SP_THETA, SP_COL,
) = range(20)  # fmt: skip
N_SP = 20

# --- estimate vector ----------------------------------------------------------------------------------
EST_PN, EST_PE, EST_PD, EST_VN, EST_VE, EST_VD, EST_PHI, EST_THETA, EST_PSI, EST_P, EST_Q, EST_R = range(12)
N_EST = 12

# --- integrators and diagnostics ----------------------------------------------------------------------
# I_AS, I_BS: the flapping observer's states (deviation from the hover trim) [rad]
I_VN, I_VE, I_W, I_PHI, I_THETA, I_AS, I_BS = range(7)
N_I = 7
# diagnostics written by the controller: v_sp (3), phi_sp, theta_sp, r_sp, p_sp, q_sp
DIAG_VN_SP, DIAG_VE_SP, DIAG_VD_SP, DIAG_PHI_SP, DIAG_THETA_SP, DIAG_R_SP, DIAG_P_SP, DIAG_Q_SP = range(8)
N_DIAG = 8

# --- trim table: over forward speed u (rows) and side speed v, and climb rate --------------------------
# columns: phi, theta, delta_lat, delta_lon, delta_col
TRIM_COLS = 5


@kernel
def _interp(grid: np.ndarray, table: np.ndarray, x: float, col: int) -> float:
    n = grid.shape[0]
    if x <= grid[0]:
        return table[0, col]
    if x >= grid[n - 1]:
        return table[n - 1, col]
    i = 0
    while grid[i + 1] < x:
        i += 1
    f = (x - grid[i]) / (grid[i + 1] - grid[i])
    return table[i, col] * (1.0 - f) + table[i + 1, col] * f


@kernel
def _clip(x: float, lo: float, hi: float) -> float:
    return min(hi, max(lo, x))


@kernel
def trim_feedforward(
    u_b: float, v_b: float, climb: float, grid_u: np.ndarray, tab_u: np.ndarray, grid_v: np.ndarray,
    tab_v: np.ndarray, grid_c: np.ndarray, tab_c: np.ndarray, ff: np.ndarray,
) -> None:  # fmt: skip
    """Trim (phi, theta, delta_lat, delta_lon, delta_col) at heading-frame speeds and climb rate.

    The hover trim plus the changes along each axis (forward speed, side speed, climb), taken as
    additive; each table row holds the trim at one grid value, row 0 of ``tab_u`` is the hover.
    """
    for c in range(TRIM_COLS):
        h = tab_u[0, c]
        ff[c] = (
            _interp(grid_u, tab_u, u_b, c)
            + _interp(grid_v, tab_v, v_b, c)
            - h
            + _interp(grid_c, tab_c, climb, c)
            - h
        )


@kernel
def cascade(
    est: np.ndarray,
    sp: np.ndarray,
    G: np.ndarray,
    ist: np.ndarray,
    ff: np.ndarray,
    dt: float,
    u: np.ndarray,
    diag: np.ndarray,
) -> None:
    """One control step: estimate, setpoint, gains, integrators, trim feed-forward -> inputs ``u``."""
    g = G[G_GRAV]
    integ = sp[SP_INTEGRATE] > 1.5
    integ_z = sp[SP_INTEGRATE] > 0.5
    psi = est[EST_PSI]
    cpsi, spsi = math.cos(psi), math.sin(psi)
    # --- position -> velocity
    vn_sp, ve_sp, vd_sp = sp[SP_VN], sp[SP_VE], sp[SP_VD]
    if sp[SP_POS_XY] > 0.5:
        epn = sp[SP_PN] - est[EST_PN]
        epe = sp[SP_PE] - est[EST_PE]
        along = (1.0 - sp[SP_ALONG]) * (epn * sp[SP_UN] + epe * sp[SP_UE])
        vn_sp += G[G_XY_P] * (epn - along * sp[SP_UN])
        ve_sp += G[G_XY_P] * (epe - along * sp[SP_UE])
    vh = math.hypot(vn_sp, ve_sp)
    if vh > G[G_V_MAX]:
        vn_sp *= G[G_V_MAX] / vh
        ve_sp *= G[G_V_MAX] / vh
    if sp[SP_POS_Z] > 0.5:
        vd_sp += G[G_Z_P] * (sp[SP_PD] - est[EST_PD])
    vd_sp = _clip(vd_sp, -G[G_Z_UP_MAX], G[G_Z_DN_MAX])
    diag[0], diag[1], diag[2] = vn_sp, ve_sp, vd_sp
    # --- horizontal velocity -> acceleration (NED) -> attitude in the heading frame
    en = vn_sp - est[EST_VN]
    ee = ve_sp - est[EST_VE]
    an = G[G_V_P] * en + ist[I_VN] + sp[SP_AN]
    ae = G[G_V_P] * ee + ist[I_VE] + sp[SP_AE]
    a_fwd = cpsi * an + spsi * ae
    a_rgt = -spsi * an + cpsi * ae
    theta_sp = ff[1] - a_fwd / g
    phi_sp = ff[0] + a_rgt / g
    attitude = sp[SP_ATT] > 0.5
    if attitude:  # the attitude and collective given (offboard attitude): no velocity integration
        phi_sp, theta_sp = sp[SP_PHI], sp[SP_THETA]
    tmax = G[G_TILT_MAX]
    tilt = math.hypot(theta_sp, phi_sp)
    saturated = tilt > tmax
    if saturated:
        theta_sp *= tmax / tilt
        phi_sp *= tmax / tilt
    if integ and not saturated and not attitude:
        lim = G[G_V_I_MAX]
        ist[I_VN] = _clip(ist[I_VN] + G[G_V_I] * en * dt, -lim, lim)
        ist[I_VE] = _clip(ist[I_VE] + G[G_V_I] * ee * dt, -lim, lim)
    # --- vertical velocity -> collective (positive delta_col reduces thrust)
    ew = vd_sp - est[EST_VD]
    col_trim = ff[4]
    c_tilt = max(math.cos(est[EST_PHI]) * math.cos(est[EST_THETA]), 0.5)
    col0 = G[G_COL0]
    col = col0 + (col_trim - col0) / c_tilt + G[G_W_P] * ew + ist[I_W]
    if attitude:
        col = sp[SP_COL]
    col_sat = col > 1.0 or col < -1.0
    if integ_z and not col_sat and not attitude:
        lim = G[G_W_I_MAX]
        ist[I_W] = _clip(ist[I_W] + G[G_W_I] * ew * dt, -lim, lim)
    u[2] = _clip(col, -1.0, 1.0)
    # --- heading -> yaw rate
    e_psi = sp[SP_PSI] - psi
    e_psi = (e_psi + math.pi) % (2.0 * math.pi) - math.pi
    r_sp = _clip(G[G_YAW_P] * e_psi + sp[SP_YAWRATE], -G[G_YAWRATE_MAX], G[G_YAWRATE_MAX])
    # --- attitude -> body rates (inverse of the Euler kinematics, Eq 3, with psi_dot = r_sp)
    phi, theta = est[EST_PHI], est[EST_THETA]
    e_phi = phi_sp - phi
    e_theta = theta_sp - theta
    phi_dot = G[G_ATT_P_ROLL] * e_phi
    theta_dot = G[G_ATT_P_PITCH] * e_theta
    sph, cph = math.sin(phi), math.cos(phi)
    sth, cth = math.sin(theta), math.cos(theta)
    psi_dot = r_sp
    p_sp = phi_dot - sth * psi_dot
    q_sp = cph * theta_dot + sph * cth * psi_dot
    p_sp = _clip(p_sp, -G[G_RATE_MAX_ROLL], G[G_RATE_MAX_ROLL])
    q_sp = _clip(q_sp, -G[G_RATE_MAX_PITCH], G[G_RATE_MAX_PITCH])
    diag[3], diag[4], diag[5], diag[6], diag[7] = phi_sp, theta_sp, r_sp, p_sp, q_sp
    # --- body rate -> cyclic, with the flapping feedback that damps the rotor-fuselage modes; the
    # attitude integrator trims the cyclic
    a_s, b_s = ist[I_AS], ist[I_BS]
    lat = (
        ff[2]
        + G[G_RATE_P_ROLL] * (p_sp - est[EST_P])
        - G[G_FLAP_LAT_B] * b_s
        - G[G_FLAP_LAT_A] * a_s
        + ist[I_PHI]
    )
    lon = (
        ff[3] + G[G_RATE_P_PITCH] * (q_sp - est[EST_Q]) - G[G_FLAP_LON_A] * a_s - G[G_FLAP_LON_B] * b_s
        + ist[I_THETA]
    )  # fmt: skip
    if integ:
        lim = G[G_ATT_I_MAX]
        if abs(lat) < 1.0:
            ist[I_PHI] = _clip(ist[I_PHI] + G[G_ATT_I] * e_phi * dt, -lim, lim)
        if abs(lon) < 1.0:
            ist[I_THETA] = _clip(ist[I_THETA] + G[G_ATT_I] * e_theta * dt, -lim, lim)
    u[0] = _clip(lat, -1.0, 1.0)
    u[1] = _clip(lon, -1.0, 1.0)
    # --- flapping observer: the linear flapping equations (Eqs 28-35 linearized at hover) driven by
    # the measured body rates and the cyclic just commanded
    o = G_OBS
    d_lat, d_lon = u[0] - G[G_LAT0], u[1] - G[G_LON0]
    p_m, q_m = est[EST_P], est[EST_Q]
    da = G[o] * p_m + G[o + 1] * q_m + G[o + 2] * a_s + G[o + 3] * b_s + G[o + 4] * d_lat + G[o + 5] * d_lon
    db = (
        G[o + 6] * p_m
        + G[o + 7] * q_m
        + G[o + 8] * a_s
        + G[o + 9] * b_s
        + G[o + 10] * d_lat
        + G[o + 11] * d_lon
    )
    ist[I_AS] = a_s + da * dt
    ist[I_BS] = b_s + db * dt
    # --- yaw rate -> pedal through the yaw gyro: steady r = K_a delta_ped
    u[3] = _clip(G[G_PED_FF] * r_sp, -1.0, 1.0)


@kernel
def step_from_state(
    x: np.ndarray, gyro: np.ndarray, est: np.ndarray, sp: np.ndarray, G: np.ndarray, ist: np.ndarray,
    ff: np.ndarray, grid_u: np.ndarray, tab_u: np.ndarray, grid_v: np.ndarray, tab_v: np.ndarray,
    grid_c: np.ndarray, tab_c: np.ndarray, dt: float, u: np.ndarray, diag: np.ndarray,
    controls: np.ndarray,
) -> None:  # fmt: skip
    """One control step from the estimator's nominal state ``x`` and the raw ``gyro``.

    Fills the estimate vector (position, velocity, 3-2-1 Euler angles, bias-corrected body rates),
    takes the trim feed-forward at the heading-frame speeds and runs :func:`cascade`; the inputs go
    to ``u`` and to ``controls[0:4]``, with ``controls[4]`` (rotor run) 1.
    """
    for k in range(3):
        est[EST_PN + k] = x[E.P0 + k]
        est[EST_VN + k] = x[E.V0 + k]
        est[EST_P + k] = gyro[k] - x[E.BG0 + k]
    est[EST_PHI], est[EST_THETA], est[EST_PSI] = E.quat_euler(x[E.Q0 : E.Q0 + 4])
    psi = est[EST_PSI]
    cpsi, spsi = math.cos(psi), math.sin(psi)
    u_h = cpsi * est[EST_VN] + spsi * est[EST_VE]
    v_h = -spsi * est[EST_VN] + cpsi * est[EST_VE]
    trim_feedforward(u_h, v_h, -est[EST_VD], grid_u, tab_u, grid_v, tab_v, grid_c, tab_c, ff)
    cascade(est, sp, G, ist, ff, dt, u, diag)
    for k in range(4):
        controls[k] = u[k]
    controls[4] = 1.0


# ------------------------------------------------------------------------------------------------------
# gains from the linear model
# ------------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Bandwidths:
    """Chosen bandwidths [rad/s] of the outer loops (each about 3-4x below the loop it commands)."""

    velocity_xy: float = 1.5
    position_xy: float = 0.6
    velocity_z: float = 3.0
    position_z: float = 1.0


def attitude_lqr(
    A: np.ndarray, B: np.ndarray, att_sd: float = 0.03, rate_sd: float = 0.3, cyc_sd: float = 0.1
):
    """LQR gain (2 x 6) of the roll/pitch subsystem (phi, theta, p, q, a_s, b_s) -> (delta_lat, delta_lon).

    Bryson weights: attitude error ``att_sd`` [rad], rate ``rate_sd`` [rad/s], cyclic ``cyc_sd``.
    """
    from scipy.linalg import solve_continuous_are

    Ar, Br = attitude_block(A, B)
    Q = np.diag([att_sd**-2] * 2 + [rate_sd**-2] * 2 + [0.0, 0.0])
    R = np.diag([cyc_sd**-2] * 2)
    P = solve_continuous_are(Ar, Br, Q, R)
    return np.linalg.solve(R, Br.T @ P)


def attitude_block(A: np.ndarray, B: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The roll/pitch block of a linearization: states (phi, theta, p, q, a_s, b_s), inputs
    (delta_lat, delta_lon)."""
    xs = [S.PHI, S.THETA, S.P, S.Q, S.A_S, S.B_S]
    return A[np.ix_(xs, xs)], B[np.ix_(xs, [S.DELTA_LAT, S.DELTA_LON])]


def hover_attitude_block(vehicle: Vehicle) -> tuple[np.ndarray, np.ndarray]:
    """:func:`attitude_block` of the hover linearization."""
    lin = linearize(trim(vehicle), vehicle.p)
    return attitude_block(lin.A, lin.B)


# the gains of the roll/pitch cascade, and the margins a set of them must keep on the hover model
ATTITUDE_GAINS = frozenset(
    {"MC_ROLL_P", "MC_PITCH_P", "MC_ROLLRATE_P", "MC_PITCHRATE_P", "HELI_FLAP_LAT_A", "HELI_FLAP_LAT_B",
     "HELI_FLAP_LON_A", "HELI_FLAP_LON_B"}
)  # fmt: skip
ATTITUDE_DECAY_MIN = 0.5  # [1/s] every closed-loop pole's real part at most -0.5 (a 2 s time constant)
ATTITUDE_DAMPING_MIN = 0.1  # every oscillatory pole's damping ratio at least 0.1


def attitude_loop_unstable(Ar: np.ndarray, Br: np.ndarray, gains) -> str:
    """Why the cascade's roll/pitch loop with ``gains`` (by parameter name) is not stable enough on
    the hover model (Ar, Br of :func:`attitude_block`), "" when it is.

    The cascade as :func:`step` closes it near hover (small angles, no saturation): delta_lat =
    -MC_ROLLRATE_P (MC_ROLL_P phi + p) - HELI_FLAP_LAT_A a_s - HELI_FLAP_LAT_B b_s, delta_lon
    likewise, i.e. u = -K x; the poles are the eigenvalues of Ar - Br K.
    """
    kp, kq = gains["MC_ROLLRATE_P"], gains["MC_PITCHRATE_P"]
    K = np.array(
        [[kp * gains["MC_ROLL_P"], 0.0, kp, 0.0, gains["HELI_FLAP_LAT_A"], gains["HELI_FLAP_LAT_B"]],
         [0.0, kq * gains["MC_PITCH_P"], 0.0, kq, gains["HELI_FLAP_LON_A"], gains["HELI_FLAP_LON_B"]]]
    )  # fmt: skip
    poles = np.linalg.eigvals(Ar - Br @ K)
    worst = poles[np.argmax(poles.real)]
    if not worst.real <= -ATTITUDE_DECAY_MIN:
        return f"pole {worst.real:.2f}{worst.imag:+.1f}j 1/s"
    for z in poles:
        if abs(z.imag) > 1e-9 and -z.real / abs(z) < ATTITUDE_DAMPING_MIN:
            return f"damping {-z.real / abs(z):.2f} at {abs(z.imag):.1f} rad/s"
    return ""


def derive_gains(vehicle: Vehicle, bw: Bandwidths | None = None) -> dict[str, float]:
    """Gains of the parameter table derived from the hover linearization (docs/autopilot.md).

    Roll/pitch: LQR on the (phi, theta, p, q, a_s, b_s) block of A and B, written as a cascade: the
    attitude gain is K_phi / K_p (attitude error -> rate setpoint), the rate gain K_p, and the
    flapping gains feed back the observer's a_s, b_s. Heave: pole placement on w_dot = Z_w w +
    Z_delta_col delta_col. Velocity and position: bandwidths nested below the attitude loop.
    """
    bw = bw or Bandwidths()
    tr = trim(vehicle)
    lin = linearize(tr, vehicle.p)
    A, B = lin.A, lin.B
    K = attitude_lqr(A, B)
    Z_w = A[S.W, S.W]
    Z_col = B[S.W, S.DELTA_COL]
    K_w = (bw.velocity_z + Z_w) / Z_col  # places the heave pole at -velocity_z
    return {
        "MC_ROLLRATE_P": K[0, 2],
        "MC_PITCHRATE_P": K[1, 3],
        "HELI_FLAP_LAT_B": K[0, 5],
        "HELI_FLAP_LAT_A": K[0, 4],
        "HELI_FLAP_LON_A": K[1, 4],
        "HELI_FLAP_LON_B": K[1, 5],
        "MC_ROLL_P": K[0, 0] / K[0, 2],
        "MC_PITCH_P": K[1, 1] / K[1, 3],
        "HELI_ATT_I": 0.5 * K[0, 0],
        "HELI_PED_FF": 1.0 / vehicle["K_a"],
        "MPC_XY_VEL_P_ACC": bw.velocity_xy,
        "MPC_XY_VEL_I_ACC": bw.velocity_xy**2 / 4.0,
        "MPC_Z_VEL_P_ACC": K_w,
        "MPC_Z_VEL_I_ACC": K_w * bw.velocity_z / 4.0,
        "MPC_XY_P": bw.position_xy,
        "MPC_Z_P": bw.position_z,
    }


def observer_coefficients(vehicle: Vehicle) -> tuple[np.ndarray, np.ndarray]:
    """Rows a_s, b_s of the hover linearization over (p, q, a_s, b_s, delta_lat, delta_lon), and the
    hover-trim cyclic (delta_lat, delta_lon)."""
    tr = trim(vehicle)
    lin = linearize(tr, vehicle.p)
    c = np.zeros(12)
    for k, row in enumerate((S.A_S, S.B_S)):
        c[6 * k : 6 * k + 4] = lin.A[row, [S.P, S.Q, S.A_S, S.B_S]]
        c[6 * k + 4 : 6 * k + 6] = lin.B[row, [S.DELTA_LAT, S.DELTA_LON]]
    return c, tr.u[:2].copy()


def zero_thrust_collective(vehicle: Vehicle) -> float:
    """delta_col at which the hover-linearized main-rotor thrust vanishes (Z linear in delta_col)."""
    tr = trim(vehicle)
    lin = linearize(tr, vehicle.p)
    Z_col = lin.B[S.W, S.DELTA_COL]
    return float(tr.u[S.DELTA_COL] + vehicle["g"] / Z_col)


@dataclass
class TrimTable:
    grid_u: np.ndarray
    tab_u: np.ndarray
    grid_v: np.ndarray
    tab_v: np.ndarray
    grid_c: np.ndarray
    tab_c: np.ndarray


def trim_table(vehicle: Vehicle) -> TrimTable:
    """Trims over forward speed (0..16 m/s), side speed (-8..8 m/s) and climb rate (-3..3 m/s)."""

    def row(t) -> list[float]:
        return [t.x[S.PHI], t.x[S.THETA], t.u[0], t.u[1], t.u[2]]

    grid_u = np.arange(0.0, 16.01, 2.0)
    grid_v = np.arange(-8.0, 8.01, 2.0)
    grid_c = np.arange(-3.0, 3.01, 1.0)
    tab_u = np.array([row(trim(vehicle, u=float(x))) for x in grid_u])
    tab_v = np.array([row(trim(vehicle, v=float(x))) for x in grid_v])
    tab_c = np.array([row(trim(vehicle, climb=float(x))) for x in grid_c])
    return TrimTable(grid_u, tab_u, grid_v, tab_v, grid_c, tab_c)


def gain_vector(params, vehicle: Vehicle, col0: float, obs: tuple[np.ndarray, np.ndarray]) -> np.ndarray:
    """The controller's gain array from a :class:`autopilot.params.ParamTable` (degrees -> rad)."""
    d = math.radians
    G = np.zeros(N_GAINS)
    G[G_RATE_P_ROLL] = params["MC_ROLLRATE_P"]
    G[G_RATE_P_PITCH] = params["MC_PITCHRATE_P"]
    G[G_FLAP_LAT_B] = params["HELI_FLAP_LAT_B"]
    G[G_FLAP_LAT_A] = params["HELI_FLAP_LAT_A"]
    G[G_FLAP_LON_A] = params["HELI_FLAP_LON_A"]
    G[G_FLAP_LON_B] = params["HELI_FLAP_LON_B"]
    G[G_ATT_P_ROLL] = params["MC_ROLL_P"]
    G[G_ATT_P_PITCH] = params["MC_PITCH_P"]
    G[G_ATT_I] = params["HELI_ATT_I"]
    G[G_ATT_I_MAX] = params["HELI_ATT_I_MAX"]
    G[G_RATE_MAX_ROLL] = d(params["MC_ROLLRATE_MAX"])
    G[G_RATE_MAX_PITCH] = d(params["MC_PITCHRATE_MAX"])
    G[G_YAW_P] = params["MC_YAW_P"]
    G[G_YAWRATE_MAX] = d(params["MC_YAWRATE_MAX"])
    G[G_PED_FF] = params["HELI_PED_FF"]
    G[G_V_P] = params["MPC_XY_VEL_P_ACC"]
    G[G_V_I] = params["MPC_XY_VEL_I_ACC"]
    G[G_V_I_MAX] = params["MPC_XY_VEL_I_MAX"]
    G[G_W_P] = params["MPC_Z_VEL_P_ACC"]
    G[G_W_I] = params["MPC_Z_VEL_I_ACC"]
    G[G_W_I_MAX] = params["MPC_Z_VEL_I_MAX"]
    G[G_TILT_MAX] = d(params["MPC_TILTMAX_AIR"])
    G[G_XY_P] = params["MPC_XY_P"]
    G[G_Z_P] = params["MPC_Z_P"]
    G[G_V_MAX] = params["MPC_XY_VEL_MAX"]
    G[G_Z_UP_MAX] = params["MPC_Z_VEL_MAX_UP"]
    G[G_Z_DN_MAX] = params["MPC_Z_VEL_MAX_DN"]
    G[G_GRAV] = vehicle["g"]
    G[G_COL0] = col0
    G[G_LAT0], G[G_LON0] = obs[1]
    G[G_OBS : G_OBS + 12] = obs[0]
    return G


class Controller:
    """The cascade with its arrays: trim table, gains, integrators; ``step_from_state`` (the autopilot,
    each sensor frame) and ``step`` (an estimate vector filled by the caller) are the hot path."""

    def __init__(self, vehicle: Vehicle, params) -> None:
        self.vehicle = vehicle
        self.params = params
        self.trim = trim_table(vehicle)
        self.col0 = zero_thrust_collective(vehicle)
        self.obs = observer_coefficients(vehicle)
        self.G = gain_vector(params, vehicle, self.col0, self.obs)
        self._version = params.version
        self.I = np.zeros(N_I)
        self.ff = np.zeros(TRIM_COLS)
        self.u = np.zeros(4)
        self.diag = np.zeros(N_DIAG)
        self.est = np.zeros(N_EST)
        self.sp = np.zeros(N_SP)

    def reset(self) -> None:
        self.I[:] = 0.0

    def _refresh_gains(self) -> None:
        if self.params.version != self._version:
            self.G = gain_vector(self.params, self.vehicle, self.col0, self.obs)
            self._version = self.params.version

    def step(self, dt: float) -> np.ndarray:
        """Inputs from ``self.est`` and ``self.sp`` (filled by the caller) over ``dt`` [s]."""
        self._refresh_gains()
        est = self.est
        cpsi, spsi = math.cos(est[EST_PSI]), math.sin(est[EST_PSI])
        u_h = cpsi * est[EST_VN] + spsi * est[EST_VE]
        v_h = -spsi * est[EST_VN] + cpsi * est[EST_VE]
        t = self.trim
        trim_feedforward(
            u_h, v_h, -est[EST_VD], t.grid_u, t.tab_u, t.grid_v, t.tab_v, t.grid_c, t.tab_c, self.ff
        )
        cascade(est, self.sp, self.G, self.I, self.ff, dt, self.u, self.diag)
        return self.u

    def step_from_state(self, x: np.ndarray, gyro: np.ndarray, dt: float, controls: np.ndarray) -> np.ndarray:
        """:meth:`step` with ``self.est`` filled from the estimator's nominal state ``x`` and the raw
        ``gyro`` [rad/s]; the inputs also go to ``controls[0:4]``, and 1 (rotor run) to ``controls[4]``."""
        self._refresh_gains()
        t = self.trim
        step_from_state(
            x, gyro, self.est, self.sp, self.G, self.I, self.ff, t.grid_u, t.tab_u, t.grid_v, t.tab_v,
            t.grid_c, t.tab_c, dt, self.u, self.diag, controls,
        )  # fmt: skip
        return self.u
