"""The navigation filter against ground truth: flights of the real model, sensors synthesized with seeded
noise from the true trajectory (GPS delayed by 150 ms), scored on the truth the filter never sees (how
``heli-sitl fly`` scores an estimate against truth: tests/test_fly_metrics.py)."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).parent))
from _flight_harness import closed_loop, hold_at, run_estimator, sensors, truncate

from autopilot import control as C
from autopilot.estimator import Estimator, EstimatorConfig
from heli_sitl.model import state as S
from heli_sitl.model.frames import quat_to_euler
from heli_sitl.model.trim import trim


def _maneuver(t: float, sp: np.ndarray) -> None:
    hold_at(0.0, 0.0, -10.0, 0.0)(t, sp)
    if t > 8:
        sp[C.SP_PN] = 20.0
    if t > 14:
        sp[C.SP_PE], sp[C.SP_PSI] = 15.0, 1.5
    if t > 22:
        sp[C.SP_PN] = sp[C.SP_PE] = 0.0


@pytest.fixture(scope="module")
def flight(helion):
    x0 = trim(helion).x.copy()
    x0[S.Z_N] = -10.0
    return closed_loop(helion, 40.0, _maneuver, x0=x0)


def _errors(f, out, t0: float):
    m = (f.t > t0) & np.isfinite(out[:, 0])
    eul = np.array([quat_to_euler(q) for q in out[m, 0:4]])
    ea = eul - f.x[m, S.PHI : S.PSI + 1]
    ea[:, 2] = (ea[:, 2] + np.pi) % (2 * np.pi) - np.pi
    ev = out[m, 4:7] - f.v_ned[m]
    ep = out[m, 7:10] - f.x[m, 0:3]
    return m, ea, ev, ep


def test_filter_meets_accuracy_targets_in_maneuvering_flight(flight, helion):
    est = Estimator(EstimatorConfig(g=helion["g"]))
    out = run_estimator(est, sensors(flight, seed=3))
    _, ea, ev, ep = _errors(flight, out, 6.0)
    att_rms = np.degrees(np.sqrt(np.mean(np.sum(ea**2, axis=1))))
    assert att_rms < 0.5
    assert np.sqrt(np.mean(np.sum(ev**2, axis=1))) < 0.15
    assert np.sqrt(np.mean(np.sum(ep**2, axis=1))) < 0.5
    ok, why = est.converged()
    assert ok, why
    # the gyro biases of the synthetic IMU are found
    np.testing.assert_allclose(est.gyro_bias, [0.003, -0.002, 0.001], atol=5e-4)


def test_not_converged_before_initialisation_and_settling(flight, helion):
    est = Estimator(EstimatorConfig(g=helion["g"]))
    assert est.converged() == (False, "estimator initialising")
    s = sensors(flight, seed=4)
    run_estimator(est, truncate(s, 250 * 2))
    ok, why = est.converged()
    assert not ok and why in ("estimator settling", "estimator initialising")


def test_gps_outage_dead_reckons_then_recovers(flight, helion):
    est = Estimator(EstimatorConfig(g=helion["g"]))
    outage = (15.0, 25.0)
    out = run_estimator(est, sensors(flight, seed=5), gps_ok=lambda t: not outage[0] <= t < outage[1])
    m, ea, _ev, ep = _errors(flight, out, 6.0)
    t = flight.t[m]
    perr = np.linalg.norm(ep, axis=1)
    during = (t > outage[0] + 1.0) & (t < outage[1])
    after = t > outage[1] + 5.0
    # ten seconds of inertial dead reckoning in manoeuvring flight: metres, not tens of metres
    assert perr[during].max() < 5.0
    # the attitude stays good without GPS (gyro integration, the accelerometer bias is held)
    assert np.degrees(np.abs(ea[during, :2]).max()) < 2.0
    # and the fixes pull it back
    assert perr[after].max() < 1.0


def test_outage_reports_not_converged(flight, helion):
    est = Estimator(EstimatorConfig(g=helion["g"]))
    s = sensors(flight, seed=6)
    run_estimator(est, s, gps_ok=lambda t: t < 10.0)
    assert est.converged() == (False, "no GPS")


def test_magnetometer_disturbance_is_gated_out(flight, helion):
    """A 60-degree heading disturbance of the field for 5 s is rejected by the innovation check."""
    est = Estimator(EstimatorConfig(g=helion["g"]))
    c, s_ = np.cos(np.radians(60)), np.sin(np.radians(60))

    def disturbed(t, m):
        if 20.0 <= t < 25.0:
            return np.array([c * m[0] - s_ * m[1], s_ * m[0] + c * m[1], m[2]])
        return m

    out = run_estimator(est, sensors(flight, seed=7), mag_field=disturbed)
    _m, ea, _, _ = _errors(flight, out, 6.0)
    assert est.rejected["mag"] > 400  # most of the 500 disturbed samples
    assert np.degrees(np.abs(ea[:, 2]).max()) < 3.0


def test_gps_outlier_is_rejected(flight, helion):
    est = Estimator(EstimatorConfig(g=helion["g"]))
    s = sensors(flight, seed=8)
    k = int(np.searchsorted(s.gps_t_valid, 20.0))
    s.gps_pos[k] += np.array([40.0, -30.0, 0.0])  # a 50 m jump in one fix
    out = run_estimator(est, s)
    _, _, _, ep = _errors(flight, out, 6.0)
    assert est.rejected["gps"] >= 2
    assert np.linalg.norm(ep, axis=1).max() < 1.0


def test_a_turn_separates_the_accelerometer_bias_from_the_tilt(flight, helion):
    """Levelled at rest, a horizontal accelerometer bias b is a tilt error b / g that straight flight
    cannot tell apart; the heading change of the flight (90 deg at 14 s) rotates the bias with the body
    and not the tilt, so the filter finds both. A bias of 0.05, -0.04 m/s^2 (0.3 and 0.2 deg of tilt,
    2.5 and 2 times the residual of a level calibration)."""
    bias = (0.05, -0.04, 0.03)
    est = Estimator(EstimatorConfig(g=helion["g"]))
    out = run_estimator(est, sensors(flight, seed=9, accel_bias=bias))
    m, ea, _, _ = _errors(flight, out, 6.0)
    late = flight.t[m] > 30.0
    assert np.degrees(np.sqrt(np.mean(np.sum(ea[late, :2] ** 2, axis=1)))) < 0.15
    np.testing.assert_allclose(est.accel_bias, bias, atol=0.015)
