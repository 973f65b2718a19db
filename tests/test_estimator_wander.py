"""The navigation filter's time-correlated measurement errors: the wander of the GPS fix and the
barometer's drift, estimated as Gauss-Markov states.

A hover of the real model with a closed-loop controller, its sensors synthesized from the true
trajectory (tests/_flight_harness.py) and, on top of their white noise, a wander added to every fix
and a drift added to the barometer by seeded Gauss-Markov processes generated here. The filter
never sees the truth; it is scored on it.
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).parent))
from _flight_harness import DT, closed_loop, hold_at, sensors

from autopilot.estimator import Estimator, EstimatorConfig
from heli_sitl.model import state as S
from heli_sitl.model.trim import trim

TAU = 60.0  # s: shorter than the receiver default, so that a one-minute hover sees it wander
WANDER = (0.5, 0.5, 0.8)  # m, Gauss-Markov sigma per axis (NED)
DRIFT = 0.4  # m, the barometer's


def _gauss_markov(rng: np.random.Generator, n: int, dt: float, tau: float, sigma: float) -> np.ndarray:
    """b_k+1 = a b_k + sigma sqrt(1 - a^2) w_k from b_0 = 0 (the start absorbed by the origin)."""
    a = math.exp(-dt / tau)
    q = sigma * math.sqrt(1.0 - a * a)
    b = np.zeros(n)
    w = rng.standard_normal(n)
    for k in range(1, n):
        b[k] = a * b[k - 1] + q * w[k]
    return b


@pytest.fixture(scope="module")
def hover(helion):
    x0 = trim(helion).x.copy()
    x0[S.Z_N] = -10.0
    return closed_loop(helion, 70.0, hold_at(0.0, 0.0, -10.0, 0.0), x0=x0)


def _run(f, s, est: Estimator):
    """Feed the frames; rows of (position estimate (3), the estimated GPS error (3), baro error)."""
    n = len(s.t)
    out = np.full((n, 7), np.nan)
    gi = 0
    for k in range(n):
        while gi < len(s.gps_t_arrive) and s.gps_t_arrive[gi] == k:
            est.gps(s.gps_t_valid[gi], s.gps_pos[gi], s.gps_vel[gi])
            gi += 1
        est.imu(s.t[k], s.gyro[k], s.accel[k])
        if not math.isnan(s.baro[k]):
            est.baro(s.baro[k])
        if not math.isnan(s.mag[k, 0]):
            est.mag(s.mag[k])
        if est.initialised:
            out[k, 0:3] = est.pos
            out[k, 3:6] = est.gps_wander
            out[k, 6] = est.baro_error
    return out


@pytest.mark.parametrize("seed", [3, 4])
def test_a_wandering_fix_and_a_drifting_barometer_are_not_followed(hover, seed):
    f = hover
    s = sensors(f, seed)
    rng = np.random.default_rng(100 + seed)
    n = len(f.t)
    wander = np.stack([_gauss_markov(rng, n, DT, TAU, sd) for sd in WANDER], axis=1)
    drift = _gauss_markov(rng, n, DT, 300.0, DRIFT)
    gps_idx = np.round(s.gps_t_valid / DT).astype(int)
    s.gps_pos = s.gps_pos + wander[gps_idx]
    s.baro = s.baro + drift  # NaN rows stay NaN
    cfg = EstimatorConfig(gps_wander_tau=TAU, gps_wander_h=WANDER[0], gps_wander_v=WANDER[2])
    out = _run(f, s, Estimator(cfg))
    k0 = int(np.argmax(np.isfinite(out[:, 0])))  # the filter starts: the origin takes the fix's error
    m = np.arange(n) > k0 + round(10.0 / DT)
    # the estimate's error and the fix's error, both from where they stood when the filter started
    err = (out[:, 0:3] - f.x[:, 0:3]) - (out[k0, 0:3] - f.x[k0, 0:3])
    fix_err = wander - wander[k0]
    baro_err = -(drift - drift[k0])  # the barometer's error as a down position

    def rms(a):
        return float(np.sqrt(np.mean(a**2)))

    h_est, h_fix = rms(np.hypot(err[m, 0], err[m, 1])), rms(np.hypot(fix_err[m, 0], fix_err[m, 1]))
    # the fix wanders; the estimate, held by the Doppler velocity, follows less than half of it
    assert h_fix > 0.3
    assert h_est < 0.5 * h_fix, (h_est, h_fix)
    # what it does not follow it attributes to the fix: the estimated wander tracks the true one,
    # up to a constant (the white noise of the first fix, which the origin took)
    miss = out[m, 3:5] - fix_err[m, 0:2]
    miss -= miss.mean(axis=0)
    assert rms(np.hypot(miss[:, 0], miss[:, 1])) < 0.5 * h_fix
    # vertically the barometer drifts less than the fix (its prior says so): the estimate does not
    # follow the fix's wander in altitude
    v_est, v_fix = rms(err[m, 2]), rms(fix_err[m, 2])
    assert v_est < 0.5 * v_fix, (v_est, v_fix, rms(baro_err[m]))
