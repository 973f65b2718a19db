"""In-process flights of the real nonlinear model for the autopilot's estimator and control tests.

``closed_loop`` flies the model (heli_sitl.model.integrate.rk4_step_into, 4 ms) with the cascade
controller fed the TRUE state, so a control test measures the control loops alone. ``sensors``
synthesizes IMU, magnetometer, barometer and GPS readings from a true trajectory with seeded noise
(GPS delayed by its latency), so an estimator test knows the truth exactly.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from autopilot import control as C
from autopilot.params import ParamTable
from heli_sitl.model import state as S
from heli_sitl.model.frames import R_n_b, body_to_ned
from heli_sitl.model.integrate import WORK_SHAPE, rk4_step_into
from heli_sitl.model.params import Vehicle
from heli_sitl.model.trim import trim

DT = 0.004


@dataclass
class Flight:
    t: np.ndarray  # (n,)
    x: np.ndarray  # (n, 15) model states
    v_ned: np.ndarray  # (n, 3)
    accel: np.ndarray  # (n, 3) specific force, body [m/s^2]
    u: np.ndarray  # (n, 4)
    diag: np.ndarray  # (n, N_DIAG) controller diagnostics
    integ: np.ndarray  # (n, N_I) controller integrators


def controller(vehicle: Vehicle) -> C.Controller:
    return C.Controller(vehicle, ParamTable(C.derive_gains(vehicle)))


def closed_loop(
    vehicle: Vehicle,
    duration: float,
    setpoint: Callable[[float, np.ndarray], None],
    x0: np.ndarray | None = None,
    wind: Callable[[float], np.ndarray] | None = None,
    ctl: C.Controller | None = None,
) -> Flight:
    """Fly ``duration`` s; ``setpoint(t, sp)`` fills the controller's setpoint vector each step."""
    ctl = ctl or controller(vehicle)
    x = trim(vehicle).x.copy() if x0 is None else x0.copy()
    e = S.ext_neutral()
    work = np.zeros(WORK_SHAPE)
    out = np.zeros(S.N_OUT)
    xn = np.zeros(S.N_STATES)
    n = round(duration / DT)
    T = np.arange(n) * DT
    X = np.zeros((n, S.N_STATES))
    V = np.zeros((n, 3))
    A = np.zeros((n, 3))
    U = np.zeros((n, 4))
    D = np.zeros((n, C.N_DIAG))
    INT = np.zeros((n, C.N_I))
    sp = ctl.sp
    for k in range(n):
        t = T[k]
        if wind is not None:
            e[S.WIND_N : S.WIND_D + 1] = wind(t)
        vn, ve, vd = body_to_ned(x[S.U], x[S.V], x[S.W], x[S.PHI], x[S.THETA], x[S.PSI])
        est = ctl.est
        est[0:3] = x[0:3]
        est[3:6] = (vn, ve, vd)
        est[6:9] = x[S.PHI : S.PSI + 1]
        est[9:12] = x[S.P : S.R + 1]
        setpoint(t, sp)
        u = ctl.step(DT).copy()
        rk4_step_into(x, u, vehicle.p, e, DT, xn, work, out)
        X[k], V[k], A[k], U[k] = x, (vn, ve, vd), out[S.O_A_X : S.O_A_Z + 1], u
        D[k], INT[k] = ctl.diag, ctl.I
        x[:] = xn
    return Flight(T, X, V, A, U, D, INT)


def hold_at(pn: float = 0.0, pe: float = 0.0, pd: float = -10.0, psi: float = 0.0):
    def f(t: float, sp: np.ndarray) -> None:
        sp[:] = 0.0
        sp[C.SP_PN], sp[C.SP_PE], sp[C.SP_PD], sp[C.SP_PSI] = pn, pe, pd, psi
        sp[C.SP_POS_XY] = sp[C.SP_POS_Z] = 1.0
        sp[C.SP_INTEGRATE] = 2.0

    return f


# --- sensors ------------------------------------------------------------------------------------------
MAG_NED = np.array([0.4028, 0.0014, -0.1117])  # gauss: 41800 nT, inclination -15.5 deg, declination 0.2 deg


@dataclass
class Sensors:
    t: np.ndarray
    gyro: np.ndarray
    accel: np.ndarray
    mag: np.ndarray  # NaN rows when no sample
    baro: np.ndarray  # NaN when no sample
    gps_t_arrive: np.ndarray  # arrival index per GPS sample
    gps_t_valid: np.ndarray
    gps_pos: np.ndarray
    gps_vel: np.ndarray


def sensors(
    f: Flight,
    seed: int,
    latency: float = 0.15,
    gyro_bias=(0.003, -0.002, 0.001),
    accel_bias=(0.03, -0.02, 0.02),
) -> Sensors:
    """Seeded sensor readings of a flight: IMU 250 Hz, mag 100 Hz, baro 50 Hz, GPS 5 Hz delayed."""
    rng = np.random.default_rng(seed)
    n = len(f.t)
    gyro = f.x[:, S.P : S.R + 1] + np.asarray(gyro_bias) + rng.normal(0, 0.0014, (n, 3))
    accel = f.accel + np.asarray(accel_bias) + rng.normal(0, 0.06, (n, 3))
    mag = np.full((n, 3), np.nan)
    baro = np.full(n, np.nan)
    for k in range(n):
        if k == 0 or (k * 100) // 250 != ((k - 1) * 100) // 250:  # 100 Hz in 250 Hz frames
            R = R_n_b(f.x[k, S.PHI], f.x[k, S.THETA], f.x[k, S.PSI])
            mag[k] = R.T @ MAG_NED + rng.normal(0, 0.002, 3)
        if k % 5 == 0:
            baro[k] = 25.0 - f.x[k, S.Z_N] + rng.normal(0, 0.25)
    idx = np.arange(0, n, 50)  # 5 Hz validity instants
    lag = round(latency / DT)
    arrive = idx + lag
    keep = arrive < n
    idx, arrive = idx[keep], arrive[keep]
    pos = f.x[idx, 0:3] + rng.normal(0, [0.2, 0.2, 0.4], (len(idx), 3))
    vel = f.v_ned[idx] + rng.normal(0, [0.05, 0.05, 0.1], (len(idx), 3))
    return Sensors(f.t, gyro, accel, mag, baro, arrive, f.t[idx], pos, vel)


def run_estimator(est, s: Sensors, gps_ok: Callable[[float], bool] | None = None, mag_field=None):
    """Feed ``s`` to the estimator frame by frame; returns (n, 10) rows: q (4), v (3), p (3)."""
    n = len(s.t)
    out = np.full((n, 10), np.nan)
    gi = 0
    for k in range(n):
        t = s.t[k]
        while gi < len(s.gps_t_arrive) and s.gps_t_arrive[gi] == k:
            if gps_ok is None or gps_ok(s.gps_t_valid[gi]):
                est.gps(s.gps_t_valid[gi], s.gps_pos[gi], s.gps_vel[gi])
            gi += 1
        est.imu(t, s.gyro[k], s.accel[k])
        if not math.isnan(s.baro[k]):
            est.baro(s.baro[k])
        if not math.isnan(s.mag[k, 0]):
            m = s.mag[k] if mag_field is None else mag_field(t, s.mag[k])
            est.mag(m)
        if est.initialised:
            out[k, 0:4] = est.q
            out[k, 4:7] = est.vel
            out[k, 7:10] = est.pos
    return out


def truncate(s: Sensors, n: int) -> Sensors:
    """The first ``n`` frames of ``s``."""
    j = s.gps_t_arrive < n
    return Sensors(
        s.t[:n], s.gyro[:n], s.accel[:n], s.mag[:n], s.baro[:n], s.gps_t_arrive[j], s.gps_t_valid[j],
        s.gps_pos[j], s.gps_vel[j],
    )  # fmt: skip
