"""The SITL flies the optional physics of a vehicle file (the effects a diagnosis writes)."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from heli_sitl.effects import EffectSet
from heli_sitl.harness.launch import start_sitl
from heli_sitl.model import state as S
from heli_sitl.model.params import DEFAULT_VEHICLE
from heli_sitl.sim.environment import WindConfig
from heli_sitl.sim.vehicle_sim import PhysicsConfig, VehicleSim


def _airborne(sim: VehicleSim, tr) -> None:
    """Put the simulated vehicle in the air at the hover trim with the rotor at speed."""
    sim.x[:] = tr.x
    sim.x[S.Z_N] = -30.0
    sim.omega = 1.0
    sim.run = True
    sim.u[:] = tr.u


def _fly(sim: VehicleSim, n: int) -> np.ndarray:
    X = np.empty((n, S.N_STATES))
    for k in range(n):
        sim.advance()
        X[k] = sim.x
    return X


def test_neutral_effects_are_the_paper_model(helion, hover_trim):
    # no effects: the vehicle holds the model's hover trim in the air (derivative zero there)
    sim = VehicleSim(helion, PhysicsConfig(), np.random.default_rng(1))
    _airborne(sim, hover_trim)
    X = _fly(sim, 250)
    assert np.max(np.abs(X[-1, [S.U, S.V, S.W, S.P, S.Q, S.R]])) < 1e-6


def test_wind_effect_flies_like_scenario_wind(helion, hover_trim):
    wind = (3.0, -1.0, 0.0)
    eff = EffectSet.from_spec(
        [{"name": "wind", "wind_n_m_s": wind[0], "wind_e_m_s": wind[1], "wind_d_m_s": 0.0}]
    )
    a = VehicleSim(helion, PhysicsConfig(), np.random.default_rng(1), effect_set=eff)
    b = VehicleSim(helion, PhysicsConfig(wind=WindConfig(steady_ned=wind)), np.random.default_rng(1))
    for sim in (a, b):
        _airborne(sim, hover_trim)
    Xa, Xb = _fly(a, 300), _fly(b, 300)
    assert np.max(np.abs(Xb[-1, [S.U, S.V]])) > 0.1  # the wind does push the vehicle
    assert np.allclose(Xa, Xb, rtol=0, atol=1e-9)


def test_actuator_delay_shifts_the_response(helion, hover_trim):
    delay = 0.06
    eff = EffectSet.from_spec([{"name": "actuator_delay", "delta_lon_s": delay}])
    a = VehicleSim(helion, PhysicsConfig(), np.random.default_rng(1), effect_set=eff)
    b = VehicleSim(helion, PhysicsConfig(), np.random.default_rng(1))
    for sim in (a, b):
        _airborne(sim, hover_trim)
        _fly(sim, 20)  # the delay line fills with the trim commands
        sim.x[:] = hover_trim.x
        sim.x[S.Z_N] = -30.0
    step = hover_trim.u.copy()
    step[S.DELTA_LON] += 0.05
    for sim in (a, b):
        sim.u[:] = step
    Xa, Xb = _fly(a, 100), _fly(b, 100)
    k = round(delay / a.dt)  # 15 periods of 4 ms
    assert np.max(np.abs(Xa[: k - 1, S.Q] - hover_trim.x[S.Q])) < 1e-9  # nothing before the delay
    assert np.max(np.abs(Xb[: k - 1, S.Q] - hover_trim.x[S.Q])) > 1e-3  # the undelayed one pitches
    assert np.allclose(Xa[k + 10, S.A_S], Xb[10, S.A_S], atol=2e-4)


def test_sensor_bias_reaches_the_imu_not_the_truth(helion, hover_trim):
    eff = EffectSet.from_spec([{"name": "sensor_bias", "gyro_q_rad_s": 0.02, "accel_x_m_s2": -0.1}])
    sim = VehicleSim(helion, PhysicsConfig(), np.random.default_rng(1), effect_set=eff)
    _airborne(sim, hover_trim)
    sim.advance()
    accel, rates = sim.imu_truth()
    assert rates[1] == pytest.approx(sim.x[S.Q] + 0.02)
    assert accel[0] == pytest.approx(sim.accel[0] - 0.1)


def test_sim_command_flies_the_effects_of_its_vehicle_file(tmp_path):
    path = tmp_path / "fitted.toml"
    path.write_text(
        DEFAULT_VEHICLE.read_text() + '\n[[effects]]\nname = "actuator_delay"\ndelta_lon_s = 0.05\n'
    )
    sim = start_sitl("--vehicle", str(path), "--no-zenoh", console=tmp_path / "sitl.out")
    try:
        assert "flying with effects: actuator_delay" in sim.console_text()
        summary = sim.stop()
        assert isinstance(summary, dict)
    finally:
        sim.kill()
    bad = tmp_path / "bad.toml"
    bad.write_text(DEFAULT_VEHICLE.read_text() + '\n[[effects]]\nname = "warp_drive"\n')
    proc = subprocess.run(
        [sys.executable, "-m", "heli_sitl", "sim", "--vehicle", str(bad), "--port", "0", "--no-zenoh"],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert proc.returncode == 2
    assert "warp_drive" in proc.stderr and "Traceback" not in proc.stderr
