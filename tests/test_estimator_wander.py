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

WANDER = (0.5, 0.5, 0.8)  # m, Gauss-Markov sigma per axis (NED), tau 300 s: the receiver class's
DRIFT = 0.4  # m, the barometer's thermal drift, tau 300 s
TAU = 300.0
SEEDS = range(6)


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


def _rms(a: np.ndarray) -> float:
    return float(np.sqrt(np.mean(a**2)))


@pytest.fixture(scope="module")
def scored(hover):
    """Per seed: (horizontal error of the estimate, of the fix, of the estimated wander; vertical
    error of the estimate, the barometer's drift), RMS over the hover, all from the instant 5 s
    after the filter started (converged, as when a vehicle arms: the origin took the first fix's
    error), scored after 5 s more."""
    f = hover
    n = len(f.t)
    rows = []
    for seed in SEEDS:
        s = sensors(f, seed)
        rng = np.random.default_rng(100 + seed)
        wander = np.stack([_gauss_markov(rng, n, DT, TAU, sd) for sd in WANDER], axis=1)
        drift = _gauss_markov(rng, n, DT, TAU, DRIFT)
        s.gps_pos = s.gps_pos + wander[np.round(s.gps_t_valid / DT).astype(int)]
        s.baro = s.baro + drift  # NaN rows stay NaN
        out = _run(f, s, Estimator(EstimatorConfig()))
        k0 = int(np.argmax(np.isfinite(out[:, 0]))) + round(5.0 / DT)
        m = np.arange(n) > k0 + round(5.0 / DT)
        err = (out[:, 0:3] - f.x[:, 0:3]) - (out[k0, 0:3] - f.x[k0, 0:3])
        fix_err = wander - wander[k0]
        miss = (out[m, 3:5] - out[k0, 3:5]) - fix_err[m, 0:2]
        rows.append((
            _rms(np.hypot(err[m, 0], err[m, 1])), _rms(np.hypot(fix_err[m, 0], fix_err[m, 1])),
            _rms(np.hypot(miss[:, 0], miss[:, 1])), _rms(err[m, 2]), _rms(drift[m] - drift[k0]),
        ))  # fmt: skip
    return np.array(rows)


def test_the_estimate_does_not_follow_the_fix_s_wander(scored):
    h_est, h_fix, h_miss = scored[:, 0], scored[:, 1], scored[:, 2]
    assert np.all(h_fix > 0.15)  # the fix wandered on every seed
    # a filter that trusts the fix follows all of it (ratio about 1); this one less than 0.6 of it
    ratio = h_est / h_fix
    assert ratio.mean() < 0.6 and ratio.max() < 0.8, ratio
    # what it does not follow it attributes to the fix: the estimated wander tracks the true one
    assert np.all(h_miss < 0.8 * h_fix), h_miss / h_fix


def test_the_height_drifts_less_than_the_barometer(scored):
    # GPS altitude (its own wander, 0.8 m) and Doppler climb rate against the barometer's drift:
    # over the seeds the height drifts less than the barometer alone would make it
    v_est, drift = scored[:, 3], scored[:, 4]
    assert _rms(v_est) < 0.9 * _rms(drift), (v_est, drift)
