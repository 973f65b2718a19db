"""Navigation filter: an error-state extended Kalman filter on IMU, GPS, barometer and magnetometer.

Nominal state (20): attitude quaternion q (w, x, y, z, body to NED), NED velocity v [m/s], NED
position p [m] about the origin (the first GPS fix), gyro bias b_g [rad/s], accelerometer bias b_a
[m/s^2], the GPS position error b_p [m] (NED) and the barometer's altitude error b_b [m]. Error
state (19): body-frame attitude error dtheta (R_true = R (I + [dtheta]x)), dv, dp, db_g, db_a,
db_p, db_b, with covariance P.

- Prediction at every IMU sample (250 Hz): strapdown integration of the bias-corrected gyro and
  accelerometer, P = F P F^T + Q with F the first-order error-state transition.
- Time-correlated measurement errors as states (the augmented-state treatment of coloured
  measurement noise: Bryson and Henrikson, J. Spacecraft 1968; Groves, *Principles of GNSS,
  Inertial, and Multisensor Integrated Navigation Systems*, 2nd ed., 14.3): the wander of the GPS
  fix (multipath, the geometry moving) and the barometer's thermal drift are first-order
  Gauss-Markov processes, b_k+1 = a b_k + w_k, a = exp(-dt / tau). The fix observes p + b_p, the
  barometer -p_d + b_b. The origin and the barometer's offset absorb both errors' values at
  initialisation, so both start near zero and grow towards their stationary sigma. The GPS
  velocity (Doppler) does not share the wander, so a slow drift of the fix that the integrated
  velocity does not follow is read as wander, not as motion.
- GPS position and velocity (5 Hz) arrive ``latency`` seconds after they were valid: the innovation
  is formed against the state stored in a ring buffer at the time of validity, and the correction is
  applied to the current state (the delayed-measurement approximation, errors change slowly).
- Barometric altitude (50 Hz) observes -p_d through an offset fixed at initialisation.
- Magnetometer (100 Hz) observes heading only: the field is levelled with the estimated roll and
  pitch, so the field's inclination and strength do not matter and a disturbed field cannot tilt the
  attitude.
- Every update is scalar and gated: an innovation beyond ``gate`` standard deviations is rejected and
  counted, so outliers do not enter the state.
- Initialisation levels the attitude from 1 s of still accelerometer data, so a horizontal
  accelerometer bias b is then a tilt error b / g; the initial covariance correlates the two. Only a
  heading change (a turn) separates them (the bias turns with the body, the tilt does not).

The kernels below work on plain float64 arrays and never allocate in the hot path; the
:class:`Estimator` class holds the arrays and the bookkeeping (initialisation, convergence).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from heli_sitl.compiled import kernel

N_X = 20
N_E = 19
# nominal-state slices
Q0, V0, P0, BG0, BA0, BP0, BB0 = 0, 4, 7, 10, 13, 16, 19
# error-state slices
E_TH, E_V, E_P, E_BG, E_BA, E_BP, E_BB = 0, 3, 6, 9, 12, 15, 18

HIST = 128  # ring buffer of past positions/velocities: 128 IMU samples = 0.512 s at 250 Hz


def _f_pattern() -> tuple[np.ndarray, np.ndarray]:
    """Columns of each row of the error-state transition F (:func:`predict`) that can be non-zero, in
    increasing order: attitude rows the attitude and their gyro bias; velocity rows the attitude,
    themselves and the accelerometer biases; position rows their velocity and themselves; the IMU
    biases' and the measurement errors' rows themselves."""
    rows = []
    for i in range(N_E):
        if i < E_V:
            cols = [E_TH, E_TH + 1, E_TH + 2, E_BG + i]
        elif i < E_P:
            cols = [E_TH, E_TH + 1, E_TH + 2, i, E_BA, E_BA + 1, E_BA + 2]
        elif i < E_BG:
            cols = [E_V + i - E_P, i]
        else:
            cols = [i]
        rows.append(cols)
    nz = np.zeros((N_E, max(len(c) for c in rows)), dtype=np.int64)
    for i, cols in enumerate(rows):
        nz[i, : len(cols)] = cols
    return nz, np.array([len(c) for c in rows], dtype=np.int64)


F_NZ, F_NZ_COUNT = _f_pattern()


@kernel
def quat_R(q: np.ndarray, R: np.ndarray) -> None:
    """Rotation matrix body to NED from the quaternion (w, x, y, z) into ``R``."""
    w, x, y, z = q[0], q[1], q[2], q[3]
    R[0, 0] = 1 - 2 * (y * y + z * z)
    R[0, 1] = 2 * (x * y - w * z)
    R[0, 2] = 2 * (x * z + w * y)
    R[1, 0] = 2 * (x * y + w * z)
    R[1, 1] = 1 - 2 * (x * x + z * z)
    R[1, 2] = 2 * (y * z - w * x)
    R[2, 0] = 2 * (x * z - w * y)
    R[2, 1] = 2 * (y * z + w * x)
    R[2, 2] = 1 - 2 * (x * x + y * y)


@kernel
def quat_mul_rotvec(q: np.ndarray, rx: float, ry: float, rz: float) -> None:
    """q <- q * exp(r / 2) for a body-frame rotation vector r [rad], normalised."""
    ang = math.sqrt(rx * rx + ry * ry + rz * rz)
    if ang < 1e-12:
        dw, dx, dy, dz = 1.0, 0.5 * rx, 0.5 * ry, 0.5 * rz
    else:
        s = math.sin(0.5 * ang) / ang
        dw, dx, dy, dz = math.cos(0.5 * ang), rx * s, ry * s, rz * s
    w, x, y, z = q[0], q[1], q[2], q[3]
    nw = w * dw - x * dx - y * dy - z * dz
    nx = w * dx + x * dw + y * dz - z * dy
    ny = w * dy - x * dz + y * dw + z * dx
    nz = w * dz + x * dy - y * dx + z * dw
    n = math.sqrt(nw * nw + nx * nx + ny * ny + nz * nz)
    q[0], q[1], q[2], q[3] = nw / n, nx / n, ny / n, nz / n


@kernel
def quat_euler(q: np.ndarray) -> tuple[float, float, float]:
    """3-2-1 Euler angles (phi, theta, psi) of the quaternion."""
    w, x, y, z = q[0], q[1], q[2], q[3]
    phi = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    s = 2 * (w * y - z * x)
    s = min(1.0, max(-1.0, s))
    theta = math.asin(s)
    psi = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return phi, theta, psi


@kernel
def predict(
    x: np.ndarray,
    P: np.ndarray,
    gyro: np.ndarray,
    accel: np.ndarray,
    dt: float,
    g: float,
    noise: np.ndarray,
    R: np.ndarray,
    F: np.ndarray,
    T: np.ndarray,
) -> None:
    """Strapdown propagation and covariance prediction over ``dt`` [s].

    ``noise`` = (gyro white [rad/s], accel white [m/s^2], gyro bias walk [rad/s/sqrt(s)],
    accel bias walk [m/s^2/sqrt(s)], GPS wander sigma horizontal, vertical [m], its tau [s],
    barometer drift sigma [m], its tau [s]); ``R``, ``F``, ``T`` are scratch. The measurement
    errors (b_p, b_b) are driven by nothing the IMU senses: their block of F is diagonal, a = exp(-dt
    / tau) (F_NZ: only the entries F can have apart from zero are multiplied out).
    """
    wx = gyro[0] - x[BG0]
    wy = gyro[1] - x[BG0 + 1]
    wz = gyro[2] - x[BG0 + 2]
    ax = accel[0] - x[BA0]
    ay = accel[1] - x[BA0 + 1]
    az = accel[2] - x[BA0 + 2]
    quat_R(x[Q0 : Q0 + 4], R)
    an = R[0, 0] * ax + R[0, 1] * ay + R[0, 2] * az
    ae = R[1, 0] * ax + R[1, 1] * ay + R[1, 2] * az
    ad = R[2, 0] * ax + R[2, 1] * ay + R[2, 2] * az + g
    x[P0] += x[V0] * dt + 0.5 * an * dt * dt
    x[P0 + 1] += x[V0 + 1] * dt + 0.5 * ae * dt * dt
    x[P0 + 2] += x[V0 + 2] * dt + 0.5 * ad * dt * dt
    x[V0] += an * dt
    x[V0 + 1] += ae * dt
    x[V0 + 2] += ad * dt
    quat_mul_rotvec(x[Q0 : Q0 + 4], wx * dt, wy * dt, wz * dt)

    # F = I + A dt with the error-state Jacobian A
    for i in range(N_E):
        for j in range(N_E):
            F[i, j] = 0.0
        F[i, i] = 1.0
    # dtheta_dot = -[w]x dtheta - db_g
    F[0, 1] = wz * dt
    F[0, 2] = -wy * dt
    F[1, 0] = -wz * dt
    F[1, 2] = wx * dt
    F[2, 0] = wy * dt
    F[2, 1] = -wx * dt
    for i in range(3):
        F[E_TH + i, E_BG + i] = -dt
    # dv_dot = -R [a]x dtheta - R db_a ; [a]x = [[0,-az,ay],[az,0,-ax],[-ay,ax,0]]
    for i in range(3):
        r0, r1, r2 = R[i, 0], R[i, 1], R[i, 2]
        F[E_V + i, 0] = -(r1 * az - r2 * ay) * dt
        F[E_V + i, 1] = -(-r0 * az + r2 * ax) * dt
        F[E_V + i, 2] = -(r0 * ay - r1 * ax) * dt
        for j in range(3):
            F[E_V + i, E_BA + j] = -R[i, j] * dt
        F[E_P + i, E_V + i] = dt
    # the measurement errors' transition: a diagonal block, a_k = exp(-dt / tau_k)
    a_p = math.exp(-dt / noise[6])
    a_b = math.exp(-dt / noise[8])
    for i in range(3):
        x[BP0 + i] *= a_p
        F[E_BP + i, E_BP + i] = a_p
    x[BB0] *= a_b
    F[E_BB, E_BB] = a_b
    # P <- F P F^T + Q over the entries F can have apart from zero (F_NZ): the same products summed
    # in the same order as the full products, whose other terms are exact zeros
    for i in range(N_E):
        n = F_NZ_COUNT[i]
        for j in range(N_E):
            s = 0.0
            for m in range(n):
                k = F_NZ[i, m]
                s += F[i, k] * P[k, j]
            T[i, j] = s
    for j in range(N_E):
        n = F_NZ_COUNT[j]
        for i in range(j + 1):
            s = 0.0
            for m in range(n):
                k = F_NZ[j, m]
                s += T[i, k] * F[j, k]
            P[i, j] = s
            P[j, i] = s
    qg = noise[0] * noise[0] * dt * dt
    qa = noise[1] * noise[1] * dt * dt
    qbg = noise[2] * noise[2] * dt
    qba = noise[3] * noise[3] * dt
    for i in range(3):
        P[E_TH + i, E_TH + i] += qg
        P[E_V + i, E_V + i] += qa
        P[E_P + i, E_P + i] += 0.25 * qa * dt * dt
        P[E_BG + i, E_BG + i] += qbg
        P[E_BA + i, E_BA + i] += qba
    # Gauss-Markov driving noise: sigma^2 (1 - a^2) keeps the stationary variance sigma^2
    q_ph = noise[4] * noise[4] * (1.0 - a_p * a_p)
    P[E_BP, E_BP] += q_ph
    P[E_BP + 1, E_BP + 1] += q_ph
    P[E_BP + 2, E_BP + 2] += noise[5] * noise[5] * (1.0 - a_p * a_p)
    P[E_BB, E_BB] += noise[7] * noise[7] * (1.0 - a_b * a_b)


@kernel
def predict_and_record(
    x: np.ndarray, P: np.ndarray, gyro: np.ndarray, accel: np.ndarray, dt: float, g: float,
    noise: np.ndarray, R: np.ndarray, F: np.ndarray, T: np.ndarray, t: float, hist_t: np.ndarray,
    hist_p: np.ndarray, hist_v: np.ndarray, i: int,
) -> None:  # fmt: skip
    """:func:`predict`, then the predicted position and velocity into slot ``i`` of the history."""
    predict(x, P, gyro, accel, dt, g, noise, R, F, T)
    hist_t[i] = t
    for k in range(3):
        hist_p[i, k] = x[P0 + k]
        hist_v[i, k] = x[V0 + k]


@kernel
def scalar_update(
    x: np.ndarray,
    P: np.ndarray,
    H: np.ndarray,
    innov: float,
    r_var: float,
    gate: float,
    K: np.ndarray,
    PH: np.ndarray,
) -> float:
    """Gated scalar update: innovation ``innov`` with measurement row ``H`` and variance ``r_var``.

    Returns the normalised innovation (innov / sqrt(S)); the state is only corrected when its
    magnitude is below ``gate``. The error state is injected into the nominal state and reset.
    """
    for i in range(N_E):
        s = 0.0
        for j in range(N_E):
            s += P[i, j] * H[j]
        PH[i] = s
    S = r_var
    for i in range(N_E):
        S += H[i] * PH[i]
    ratio = innov / math.sqrt(S)
    if abs(ratio) > gate:
        return ratio
    for i in range(N_E):
        K[i] = PH[i] / S
    for i in range(N_E):
        for j in range(i, N_E):
            v = P[i, j] - K[i] * PH[j]
            P[i, j] = v
            P[j, i] = v
    # inject the error state
    quat_mul_rotvec(x[Q0 : Q0 + 4], K[0] * innov, K[1] * innov, K[2] * innov)
    for i in range(3):
        x[V0 + i] += K[E_V + i] * innov
        x[P0 + i] += K[E_P + i] * innov
        x[BG0 + i] += K[E_BG + i] * innov
        x[BA0 + i] += K[E_BA + i] * innov
        x[BP0 + i] += K[E_BP + i] * innov
    x[BB0] += K[E_BB] * innov
    return ratio


@kernel
def fuse_gps(
    x: np.ndarray,
    P: np.ndarray,
    pos: np.ndarray,
    vel: np.ndarray,
    past_p: np.ndarray,
    past_v: np.ndarray,
    var_pos_h: float,
    var_pos_v: float,
    var_vel_h: float,
    var_vel_v: float,
    gate: float,
    H: np.ndarray,
    K: np.ndarray,
    PH: np.ndarray,
    ratios: np.ndarray,
) -> int:
    """Six scalar updates (N, E, D position and velocity) against the delayed state; returns rejects.

    The fix observes the position plus its wander (p + b_p, b_p varying slowly: its current value);
    the velocity observes v.
    """
    rejected = 0
    for i in range(3):
        for j in range(N_E):
            H[j] = 0.0
        H[E_P + i] = 1.0
        H[E_BP + i] = 1.0
        var = var_pos_h if i < 2 else var_pos_v
        # the correction so far moved the current state; apply the same shift to the past state
        innov = pos[i] - past_p[i] - x[BP0 + i]
        r = scalar_update(x, P, H, innov, var, gate, K, PH)
        ratios[i] = r
        if abs(r) > gate:
            rejected += 1
        else:
            for k in range(3):
                past_p[k] += K[E_P + k] * innov
                past_v[k] += K[E_V + k] * innov
    for i in range(3):
        for j in range(N_E):
            H[j] = 0.0
        H[E_V + i] = 1.0
        innov = vel[i] - past_v[i]
        r = scalar_update(x, P, H, innov, var_vel_h if i < 2 else var_vel_v, gate, K, PH)
        ratios[3 + i] = r
        if abs(r) > gate:
            rejected += 1
        else:
            for k in range(3):
                past_p[k] += K[E_P + k] * innov
                past_v[k] += K[E_V + k] * innov
    return rejected


@kernel
def mag_heading(q: np.ndarray, m: np.ndarray, declination: float) -> float:
    """Heading [rad] from the body-frame field ``m``, levelled with the roll and pitch of ``q``."""
    phi, theta, _ = quat_euler(q)
    cp, sp = math.cos(phi), math.sin(phi)
    ct, st = math.cos(theta), math.sin(theta)
    mx = m[0] * ct + (m[1] * sp + m[2] * cp) * st
    my = m[1] * cp - m[2] * sp
    return math.atan2(-my, mx) + declination


@kernel
def fuse_heading(
    x: np.ndarray,
    P: np.ndarray,
    psi_meas: float,
    var: float,
    gate: float,
    H: np.ndarray,
    K: np.ndarray,
    PH: np.ndarray,
) -> float:
    """Heading update; d psi / d dtheta = (0, sin phi / cos theta, cos phi / cos theta)."""
    phi, theta, psi = quat_euler(x[Q0 : Q0 + 4])
    innov = psi_meas - psi
    innov = (innov + math.pi) % (2.0 * math.pi) - math.pi
    for j in range(N_E):
        H[j] = 0.0
    ct = max(math.cos(theta), 0.2)
    H[1] = math.sin(phi) / ct
    H[2] = math.cos(phi) / ct
    return scalar_update(x, P, H, innov, var, gate, K, PH)


@kernel
def fuse_mag(
    x: np.ndarray, P: np.ndarray, m: np.ndarray, declination: float, var: float, gate: float, H: np.ndarray,
    K: np.ndarray, PH: np.ndarray,
) -> float:  # fmt: skip
    """:func:`fuse_heading` of the :func:`mag_heading` of the body-frame field ``m``."""
    psi_m = mag_heading(x[Q0 : Q0 + 4], m, declination)
    return fuse_heading(x, P, psi_m, var, gate, H, K, PH)


@kernel
def fuse_down(
    x: np.ndarray, P: np.ndarray, p_d: float, var: float, gate: float, H: np.ndarray, K: np.ndarray,
    PH: np.ndarray,
) -> float:  # fmt: skip
    """Barometric update of the down position [m]: the barometer observes p_d - b_b."""
    for j in range(N_E):
        H[j] = 0.0
    H[E_P + 2] = 1.0
    H[E_BB] = -1.0
    return scalar_update(x, P, H, p_d - x[P0 + 2] + x[BB0], var, gate, K, PH)


@kernel
def _diag_sqrt(P: np.ndarray, out: np.ndarray) -> None:
    """out <- sqrt(max(diag(P), 0))."""
    for i in range(out.shape[0]):
        out[i] = math.sqrt(max(P[i, i], 0.0))


@kernel
def _horizontal_sd(P: np.ndarray) -> tuple[float, float, float, float]:
    """The north and east entries of :func:`_diag_sqrt` for position and velocity."""
    return (
        math.sqrt(max(P[E_P, E_P], 0.0)),
        math.sqrt(max(P[E_P + 1, E_P + 1], 0.0)),
        math.sqrt(max(P[E_V, E_V], 0.0)),
        math.sqrt(max(P[E_V + 1, E_V + 1], 0.0)),
    )


@dataclass
class EstimatorConfig:
    """Noise and gate settings (standard deviations in SI units)."""

    gyro_noise: float = 0.01  # rad/s per sample
    accel_noise: float = 0.35  # m/s^2 per sample (PX4 EKF2_ACC_NOISE); the sensor's white noise is 0.06
    gyro_bias_walk: float = 5e-5  # rad/s/sqrt(s); sensor: 15 deg/h Gauss-Markov, tau 100 s: 1e-5
    accel_bias_walk: float = 3e-4  # m/s^2/sqrt(s); sensor: 0.2 mg Gauss-Markov, tau 100 s: 2.8e-4
    # the receiver class's error budget (u-blox NEO-M8N, docs/sim.md): white part of each fix, the
    # wander within a flight (Gauss-Markov sigma and correlation time), Doppler velocity noise
    gps_pos_h: float = 0.3  # m white per fix, horizontal (the budget's 0.2 m with a margin)
    gps_pos_v: float = 0.5  # m vertical (0.4 m)
    gps_wander_h: float = 0.5  # m Gauss-Markov sigma per horizontal axis
    gps_wander_v: float = 0.8  # m vertical
    gps_wander_tau: float = 300.0  # s
    gps_vel_h: float = 0.05  # m/s per axis: the data sheet's velocity accuracy (Doppler)
    gps_vel_v: float = 0.1  # m/s
    gps_latency: float = 0.1  # s, used when the GPS message carries no time of validity
    # MS5611 class barometer (docs/sim.md): white noise and the thermal drift within a flight
    baro: float = 0.3  # m white (0.03 hPa, 0.25 m)
    baro_drift: float = 0.4  # m Gauss-Markov sigma (0.05 hPa)
    baro_drift_tau: float = 300.0  # s
    mag_heading: float = 0.05  # rad
    declination: float = 0.0035  # rad, east positive (0.2 deg at the NUS campus, Singapore; the
    # autopilot sets the World Magnetic Model's at its first GPS fix)
    gate: float = 5.0  # standard deviations
    g: float = 9.781  # m/s^2, the vehicle file's g
    init_time: float = 1.0  # s of level, still sensor data averaged before the filter starts
    level_sd: float = 0.01  # rad, tilt uncertainty of the levelling apart from the accelerometer bias
    # m/s^2, prior of the accelerometer bias at initialisation: 2.5 x the residual of a level
    # calibration (docs/sim.md); wider, the unobservable horizontal bias drifts in straight flight
    accel_bias_sd: float = 0.05


class Estimator:
    """The filter with its bookkeeping: initialisation from still data, GPS origin, convergence."""

    def __init__(self, config: EstimatorConfig | None = None) -> None:
        self.cfg = config or EstimatorConfig()
        c = self.cfg
        self.noise = np.array([
            c.gyro_noise, c.accel_noise, c.gyro_bias_walk, c.accel_bias_walk,
            c.gps_wander_h, c.gps_wander_v, c.gps_wander_tau, c.baro_drift, c.baro_drift_tau,
        ])  # fmt: skip
        self.x = np.zeros(N_X)
        self.x[Q0] = 1.0
        self.P = np.zeros((N_E, N_E))
        self._R = np.zeros((3, 3))
        self._F = np.zeros((N_E, N_E))
        self._T = np.zeros((N_E, N_E))
        self._H = np.zeros(N_E)
        self._K = np.zeros(N_E)
        self._PH = np.zeros(N_E)
        self._ratios = np.zeros(6)
        self.hist_t = np.full(HIST, -1.0)
        self.hist_p = np.zeros((HIST, 3))
        self.hist_v = np.zeros((HIST, 3))
        self._hi = 0
        self.initialised = False
        self.t = -1.0
        self.t_init = 0.0
        self._acc_sum = np.zeros(3)
        self._mag_sum = np.zeros(3)
        self._n_acc = 0
        self._n_mag = 0
        self._t_first = -1.0
        self._baro_sum = 0.0
        self._n_baro = 0
        self.baro_offset = 0.0  # baro altitude at p_d = 0
        self.origin: tuple[float, float, float] | None = None  # lat, lon [deg], alt [m MSL]
        self.gps_ok = False
        self.t_last_gps = -1.0
        self.rejected = {"gps": 0, "baro": 0, "mag": 0}
        self.accepted = {"gps": 0, "baro": 0, "mag": 0}
        self.last_gps_ratio = 0.0

    # --- the filter -----------------------------------------------------------------------------
    def imu(self, t: float, gyro: np.ndarray, accel: np.ndarray) -> None:
        """Predict with one IMU sample at simulated time ``t`` [s]."""
        if not self.initialised:
            if self._t_first < 0:
                self._t_first = t
            self._acc_sum += accel
            self._n_acc += 1
            self.t = t
            return
        dt = t - self.t
        self.t = t
        if dt <= 0.0 or dt > 0.1:
            return
        i = self._hi
        predict_and_record(
            self.x, self.P, gyro, accel, dt, self.cfg.g, self.noise, self._R, self._F, self._T, t,
            self.hist_t, self.hist_p, self.hist_v, i,
        )  # fmt: skip
        self._hi = (i + 1) % HIST

    def mag(self, m_body: np.ndarray) -> None:
        """Magnetometer sample (body frame, any unit)."""
        if not self.initialised:
            self._mag_sum += m_body
            self._n_mag += 1
            self._try_init()
            return
        c = self.cfg
        r = fuse_mag(
            self.x, self.P, m_body, c.declination, c.mag_heading**2, c.gate, self._H, self._K, self._PH
        )
        self._count("mag", r)

    def baro(self, alt: float) -> None:
        """Barometric altitude [m]."""
        if not self.initialised:
            self._baro_sum += alt
            self._n_baro += 1
            return
        r = fuse_down(
            self.x, self.P, -(alt - self.baro_offset), self.cfg.baro**2, self.cfg.gate, self._H, self._K,
            self._PH,
        )  # fmt: skip
        self._count("baro", r)

    def gps(self, t_valid: float, ned: np.ndarray, vel: np.ndarray) -> None:
        """GPS position (NED about the origin) [m] and velocity [m/s], valid at ``t_valid`` [s]."""
        self.t_last_gps = self.t
        if not self.initialised:
            self._gps_first = (ned.copy(), vel.copy())
            self._try_init()
            return
        j = self._lookup(t_valid)
        past_p = self.hist_p[j].copy() if j >= 0 else self.x[P0 : P0 + 3].copy()
        past_v = self.hist_v[j].copy() if j >= 0 else self.x[V0 : V0 + 3].copy()
        c = self.cfg
        n_rej = fuse_gps(
            self.x, self.P, ned, vel, past_p, past_v, c.gps_pos_h**2, c.gps_pos_v**2,
            c.gps_vel_h**2, c.gps_vel_v**2,
            c.gate, self._H, self._K, self._PH, self._ratios,
        )  # fmt: skip
        self.last_gps_ratio = float(np.max(np.abs(self._ratios)))
        self.rejected["gps"] += n_rej
        self.accepted["gps"] += 6 - n_rej
        self.gps_ok = n_rej < 6

    def _lookup(self, t_valid: float) -> int:
        d = np.abs(self.hist_t - t_valid)
        j = int(np.argmin(d))
        return j if d[j] < 0.01 and self.hist_t[j] >= 0 else -1

    def _count(self, name: str, ratio: float) -> None:
        if abs(ratio) > self.cfg.gate:
            self.rejected[name] += 1
        else:
            self.accepted[name] += 1

    def _try_init(self) -> None:
        """Start the filter once ``init_time`` of accelerometer, a magnetometer and a GPS fix exist."""
        if self._n_acc == 0 or self._n_mag == 0 or not hasattr(self, "_gps_first"):
            return
        if self.t - self._t_first < self.cfg.init_time:
            return
        a = self._acc_sum / self._n_acc
        m = self._mag_sum / self._n_mag
        phi = math.atan2(-a[1], -a[2])
        theta = math.atan2(a[0], math.hypot(a[1], a[2]))
        q = np.array([1.0, 0.0, 0.0, 0.0])
        q[:] = _euler_quat(phi, theta, 0.0)
        psi = float(mag_heading(q, m, self.cfg.declination))
        self.x[:] = 0.0
        self.x[Q0 : Q0 + 4] = _euler_quat(phi, theta, psi)
        ned, vel = self._gps_first
        self.x[P0 : P0 + 3] = ned
        self.x[V0 : V0 + 3] = vel
        if self._n_baro:
            self.baro_offset = self._baro_sum / self._n_baro + ned[2]
        c = self.cfg
        # the measurement errors start at what one fix and the averaged barometer leave unknown (the
        # origin and the offset took their values at this instant) and grow by their processes
        n_baro = max(self._n_baro, 1)
        sd = np.array(
            [c.level_sd] * 2 + [0.1] + [0.3] * 3 + [1.0] * 3 + [0.005] * 3 + [c.accel_bias_sd] * 3
            + [c.gps_pos_h] * 2 + [c.gps_pos_v] + [c.baro / math.sqrt(n_baro)]
        )  # fmt: skip
        self.P[:] = np.diag(sd**2)
        # Levelled from the accelerometer, the tilt error is the horizontal bias over g:
        # dtheta_x = b_y / g, dtheta_y = -b_x / g (still, level; the specific force is (0, 0, -g)).
        var_b, g = c.accel_bias_sd**2, c.g
        for i, j, sign in ((E_TH, E_BA + 1, 1.0), (E_TH + 1, E_BA, -1.0)):
            self.P[i, i] += var_b / g**2
            self.P[i, j] = self.P[j, i] = sign * var_b / g
        self.initialised = True
        self.t_init = self.t

    # --- outputs --------------------------------------------------------------------------------
    def euler(self) -> tuple[float, float, float]:
        return quat_euler(self.x[Q0 : Q0 + 4])

    @property
    def q(self) -> np.ndarray:
        return self.x[Q0 : Q0 + 4]

    @property
    def vel(self) -> np.ndarray:
        return self.x[V0 : V0 + 3]

    @property
    def pos(self) -> np.ndarray:
        return self.x[P0 : P0 + 3]

    @property
    def gyro_bias(self) -> np.ndarray:
        return self.x[BG0 : BG0 + 3]

    @property
    def accel_bias(self) -> np.ndarray:
        return self.x[BA0 : BA0 + 3]

    @property
    def gps_wander(self) -> np.ndarray:
        """The estimated error of the GPS fix now (NED) [m]."""
        return self.x[BP0 : BP0 + 3]

    @property
    def baro_error(self) -> float:
        """The estimated error of the barometric altitude now [m]."""
        return float(self.x[BB0])

    def std(self) -> np.ndarray:
        """Standard deviations of the error state (the square roots of the covariance diagonal)."""
        out = np.empty(N_E)
        _diag_sqrt(self.P, out)
        return out

    def horizontal_std(self) -> tuple[float, float, float, float]:
        """Standard deviations (north, east position [m]; north, east velocity [m/s]), as :meth:`std`."""
        return _horizontal_sd(self.P)

    def converged(self) -> tuple[bool, str]:
        """(ok, reason): the filter runs, has GPS, and its attitude, velocity and position are known."""
        if not self.initialised:
            return False, "estimator initialising"
        if self.t - self.t_init < 3.0:
            return False, "estimator settling"
        if self.t - self.t_last_gps > 1.0 or not self.gps_ok:
            return False, "no GPS"
        sd = self.std()
        if max(sd[0], sd[1]) > 0.02:
            return False, "attitude not converged"
        if sd[2] > 0.08:
            return False, "heading not converged"
        if max(sd[3:6]) > 0.3:
            return False, "velocity not converged"
        if max(sd[6:9]) > 1.5:
            return False, "position not converged"
        return True, ""


def _euler_quat(phi: float, theta: float, psi: float) -> np.ndarray:
    from heli_sitl.model.frames import euler_to_quat

    return euler_to_quat(phi, theta, psi)
