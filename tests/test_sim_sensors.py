"""Sensor statistics over the real link match the configuration (vehicle at rest on the ground); the
GPS and accelerometer error models of :mod:`heli_sitl.sim.sensors` against their stated statistics."""

from __future__ import annotations

import math

import numpy as np
import pytest

from heli_sitl.harness.client import SimClient
from heli_sitl.harness.launch import start_sitl
from heli_sitl.mavlink.dialect import BARO_BITS, MAG_BITS, MSG_HIL_GPS
from heli_sitl.model.frames import geodetic_to_ned
from heli_sitl.sim.sensors import GPS_ABSOLUTE_WANDER, GpsConfig, ImuConfig, SensorConfig, Sensors

SCENARIO = """
[start]
heading_deg = 30.0
[sensors.imu]
gyro_noise_density = 0.0002
accel_noise_density = 0.004
gyro_bias_instability = 0.0
accel_bias_instability = 0.0
gyro_turn_on = 0.0
accel_turn_on = 0.0
[sensors.mag]
noise = 0.004
field_nT = 41800.0
declination_deg = 0.2
inclination_deg = -15.5
[sensors.baro]
noise_hpa = 0.05
drift_hpa = 0.0
[sensors.gps]
offset_h = 0.0
offset_v = 0.0
wander_h = 0.0
wander_v = 0.0
noise_h = 1.5
noise_v = 2.5
vel_noise_h = 0.1
vel_noise_v = 0.2
latency_s = 0.2
"""


@pytest.fixture(scope="module")
def at_rest(tmp_path_factory):
    path = tmp_path_factory.mktemp("scen") / "noise.toml"
    path.write_text(SCENARIO)
    p = start_sitl("--speed", "max", "--no-zenoh", "--scenario", str(path), "--seed", "3")
    try:
        c = SimClient(port=p.port)
        sensors, gps = [], []
        _, hs = c.frame()
        for _ in range(5000):  # 20 s
            c.send_controls(hs.time_usec, (0.0, 0.0, 0.45, 0.0), False)
            others, hs = c.frame(hs.time_usec)
            sensors.append(hs)
            gps += [(m, hs.time_usec) for m in others if m.get_msgId() == MSG_HIL_GPS]
        c.close()
    finally:
        p.kill()
    return sensors, gps


def test_imu_white_noise_matches_the_noise_density(at_rest):
    sensors, _ = at_rest
    gyro = np.array([[m.xgyro, m.ygyro, m.zgyro] for m in sensors])
    acc = np.array([[m.xacc, m.yacc, m.zacc] for m in sensors])
    rate = 250.0
    # a white-noise density N sampled at f: sigma = N sqrt(f)
    assert np.std(gyro, axis=0) == pytest.approx([0.0002 * math.sqrt(rate)] * 3, rel=0.05)
    assert np.std(acc, axis=0) == pytest.approx([0.004 * math.sqrt(rate)] * 3, rel=0.05)
    # no bias configured: the means are the truth at rest (specific force -g up the z axis)
    n = len(sensors)
    assert np.all(np.abs(gyro.mean(axis=0)) < 4 * 0.0002 * math.sqrt(rate) / math.sqrt(n))
    assert acc.mean(axis=0) == pytest.approx(
        [0.0, 0.0, -9.781], abs=4 * 0.004 * math.sqrt(rate) / math.sqrt(n)
    )


def test_magnetometer_field_declination_inclination_and_noise(at_rest):
    sensors, _ = at_rest
    mag = np.array([[m.xmag, m.ymag, m.zmag] for m in sensors if m.fields_updated & MAG_BITS])
    assert len(mag) == 2000  # 100 Hz over 20 s
    mean = mag.mean(axis=0)
    assert np.linalg.norm(mean) == pytest.approx(0.418, abs=0.001)  # 41800 nT in gauss
    # level, heading 30 deg: the horizontal field points 30 deg left of the nose, plus the declination
    heading = math.degrees(math.atan2(-mean[1], mean[0]))
    assert heading == pytest.approx(30.0 - 0.2, abs=0.1)
    incl = math.degrees(math.atan2(mean[2], math.hypot(mean[0], mean[1])))
    assert incl == pytest.approx(-15.5, abs=0.1)
    assert np.std(mag, axis=0) == pytest.approx([0.004] * 3, rel=0.08)


def test_barometer_follows_the_standard_atmosphere(at_rest):
    sensors, _ = at_rest
    baro = [m for m in sensors if m.fields_updated & BARO_BITS]
    assert len(baro) == 1000  # 50 Hz
    p = np.array([m.abs_pressure for m in baro])
    # ICAO standard atmosphere at the CG: 25 m home plus the 0.29 m CG height on the skids
    h = 25.0 + 0.292
    p_isa = 1013.25 * (1 - 0.0065 * h / 288.15) ** 5.25588
    assert p.mean() == pytest.approx(p_isa, abs=0.01)
    assert np.std(p) == pytest.approx(0.05, rel=0.08)
    assert np.mean([m.pressure_alt for m in baro]) == pytest.approx(h, abs=0.2)
    assert np.mean([m.temperature for m in baro]) == pytest.approx(15.0 - 0.0065 * h, abs=0.01)


def test_gps_noise_rate_and_latency(at_rest):
    _, sent = at_rest
    gps = [g for g, _ in sent]
    assert len(gps) == 100  # 5 Hz
    lat = np.array([g.lat for g in gps]) * 1e-7
    alt = np.array([g.alt for g in gps]) * 1e-3
    north = (
        np.radians(lat - 1.2966) * 6335439.0 / (1 - 6.69438e-3 * math.sin(math.radians(1.2966)) ** 2) ** 1.5
    )
    assert np.std(north) == pytest.approx(1.5, rel=0.2)
    assert np.std(alt) == pytest.approx(2.5, rel=0.2)
    assert abs(np.mean(north)) < 4 * 1.5 / 10
    vn = np.array([g.vn for g in gps]) / 100.0
    assert np.std(vn) == pytest.approx(0.1, rel=0.25)
    assert all(g.fix_type == 3 and g.eph == 212 for g in gps)  # sqrt(2) * 1.5 m, in cm
    # latency: each report is stamped with the time of its measurement, 0.2 s before it is sent
    assert all(t_sent - g.time_usec == 200000 for g, t_sent in sent[2:])


def _gps_errors(gps: GpsConfig, seed: int, n: int) -> np.ndarray:
    """NED errors [m] of ``n`` fixes of a vehicle resting at home (the SITL's own sensor model)."""
    home = (1.2966, 103.7764, 25.0)
    sens = Sensors(SensorConfig(gps=gps), 4000, home, np.random.default_rng(seed))
    out = np.empty((n, 3))
    for k in range(n):
        sens.record_truth(np.zeros(3), (0.0, 0.0, 0.0))
        f = sens.sample_gps((k + 1) * 200000)
        out[k] = geodetic_to_ned(f.lat_deg, f.lon_deg, f.alt_m, *home)
    return out


def test_gps_offset_is_constant_over_a_run_and_has_its_sigma_across_runs():
    only_offset = GpsConfig(offset_h=2.0, offset_v=3.0, wander_h=0.0, wander_v=0.0, noise_h=0.0, noise_v=0.0)
    runs = np.array([_gps_errors(only_offset, seed, 50) for seed in range(400)])
    # one constant per run: the fixes of a run do not move (beyond the 1e-7 deg of lat/lon)
    assert np.abs(runs - runs[:, :1]).max() < 0.01
    # across runs it has the configured sigma per axis (400 runs: the sample sigma within 12 %)
    assert np.std(runs[:, 0], axis=0) == pytest.approx([2.0, 2.0, 3.0], rel=0.12)


def test_gps_wander_is_gauss_markov_with_its_sigma_and_correlation_time():
    """Stationary sigma and the lag-tau autocorrelation exp(-1) of the default wander (offset and
    white noise off), over 40 correlation times."""
    g = GpsConfig(offset_h=0.0, offset_v=0.0, noise_h=0.0, noise_v=0.0)
    e = _gps_errors(g, 5, int(40 * g.wander_tau * g.rate_hz))
    assert np.std(e, axis=0) == pytest.approx([g.wander_h, g.wander_h, g.wander_v], rel=0.3)
    lag = int(g.wander_tau * g.rate_hz)
    x = e[:, :2] - e[:, :2].mean(axis=0)
    rho = np.mean(x[lag:] * x[:-lag], axis=0) / np.var(x, axis=0)
    assert rho == pytest.approx([math.exp(-1.0)] * 2, abs=0.2)
    # short-term: over one minute the wander moves by sigma sqrt(2 (1 - exp(-60/tau))), 0.30 m
    m = int(60 * g.rate_hz)
    step = np.std(e[m:, 0] - e[:-m, 0])
    assert step == pytest.approx(g.wander_h * math.sqrt(2 * (1 - math.exp(-60 / g.wander_tau))), rel=0.25)


def test_gps_accuracy_reports_the_whole_error_budget():
    """eph/epv (1 sigma, radial and vertical) are the datasheet's absolute accuracy, offset included:
    the default budget is 2.4 m CEP (u-blox NEO-M8N: 2.5 m); the absolute-wander profile likewise."""
    home = (1.2966, 103.7764, 25.0)
    for g in (GpsConfig(), GPS_ABSOLUTE_WANDER):
        s = Sensors(SensorConfig(gps=g), 4000, home, np.random.default_rng(1))
        per_axis = math.sqrt(g.offset_h**2 + g.wander_h**2 + g.noise_h**2)
        assert s.eph == pytest.approx(math.sqrt(2.0) * per_axis)
        assert s.epv == pytest.approx(math.sqrt(g.offset_v**2 + g.wander_v**2 + g.noise_v**2))
    assert Sensors(SensorConfig(), 4000, home, np.random.default_rng(1)).eph == pytest.approx(2.93, abs=0.01)


def test_accelerometer_turn_on_bias_has_the_calibrated_residual_sigma():
    """Across runs, the mean of one second at rest is off by the turn-on residual (0.02 m/s^2 per
    axis, docs/sim.md), plus the small Gauss-Markov and white parts."""
    imu = ImuConfig()
    home = (1.2966, 103.7764, 25.0)
    from heli_sitl.model import state as S

    x, y, zero = np.zeros(S.N_STATES), np.zeros(S.N_OUT), np.zeros(6)
    y[S.O_A_Z] = -9.781
    f_rest = y[S.O_A_X : S.O_A_Z + 1]
    means = []
    for seed in range(300):
        s = Sensors(SensorConfig(), 4000, home, np.random.default_rng(seed))
        frames = [s.frame(x, y, zero, np.zeros(3), True, False, False)[:3].copy() for _ in range(250)]
        means.append(np.mean(frames, axis=0) - f_rest)
    expected = math.sqrt(imu.accel_turn_on**2 + imu.accel_bias_instability**2 + 0.062**2 / 250)
    assert imu.accel_turn_on == 0.02
    assert np.std(means, axis=0) == pytest.approx([expected] * 3, rel=0.15)


def _twins(config: SensorConfig, seed: int) -> tuple[Sensors, Sensors]:
    home = (1.2966, 103.7764, 25.0)
    return (Sensors(config, 4000, home, np.random.default_rng(seed)) for _ in range(2))  # type: ignore[return-value]


def test_noiseless_frame_reads_the_truth_through_the_standard_formulas():
    """With every error off, a frame reads: the specific force and body rates plus the sensor_bias
    effect's offsets; the earth field rotated into body axes (R_n_b^T f, Eq 2); the ICAO standard
    atmosphere's pressure, its inverse and its temperature at the CG's altitude (table values:
    1013.25 hPa and 15 C at sea level, 898.746 hPa and 8.5 C at 1000 m, 794.952 hPa at 2000 m)."""
    from heli_sitl.model import state as S
    from heli_sitl.model.frames import R_n_b
    from heli_sitl.sim.sensors import BaroConfig, MagConfig

    imu = ImuConfig(gyro_noise_density=0.0, accel_noise_density=0.0, gyro_bias_instability=0.0,
                    accel_bias_instability=0.0, gyro_turn_on=0.0, accel_turn_on=0.0)  # fmt: skip
    mag = MagConfig(noise=0.0, field_nT=41800.0, declination_deg=0.2, inclination_deg=-15.5)
    cfg = SensorConfig(imu=imu, mag=mag, baro=BaroConfig(noise_hpa=0.0, drift_hpa=0.0))
    home = (1.2966, 103.7764, 0.0)
    s = Sensors(cfg, 4000, home, np.random.default_rng(5))
    rng = np.random.default_rng(6)
    f = cfg.mag.field_ned()
    assert np.allclose(f, 0.418 * np.array([math.cos(math.radians(-15.5)) * math.cos(math.radians(0.2)),
                                            math.cos(math.radians(-15.5)) * math.sin(math.radians(0.2)),
                                            math.sin(math.radians(-15.5))]))  # fmt: skip
    table = {0.0: (1013.25, 15.0), 1000.0: (898.746, 8.5), 2000.0: (794.952, 2.0)}
    for h, (p_hpa, t_c) in table.items():
        x, y, bias = rng.normal(size=S.N_STATES), rng.normal(size=S.N_OUT), rng.normal(0.0, 0.01, 6)
        x[S.Z_N] = -h
        v = s.frame(x, y, bias, np.zeros(3), True, True, True)
        assert np.allclose(v[0:3], y[S.O_A_X : S.O_A_Z + 1] + bias[3:6], rtol=0, atol=1e-12)
        assert np.allclose(v[3:6], x[S.P : S.R + 1] + bias[0:3], rtol=0, atol=1e-12)
        R = R_n_b(x[S.PHI], x[S.THETA], x[S.PSI])
        assert np.allclose(v[6:9], R.T @ f, rtol=0, atol=1e-12)
        assert v[9] == pytest.approx(p_hpa, abs=0.002) and v[11] == pytest.approx(h, abs=1e-6)
        assert v[12] == pytest.approx(t_c, abs=1e-9) and v[10] == 0.0


def test_compiled_frame_noise_has_the_configured_sigmas():
    """White noise of the compiled frame at rest: sigma = N sqrt(f) for the IMU, the configured
    sigmas for the magnetometer [gauss] and the barometer [hPa] (drift and biases off)."""
    from heli_sitl.model import state as S
    from heli_sitl.sim.sensors import BaroConfig, MagConfig

    imu = ImuConfig(
        gyro_bias_instability=0.0, accel_bias_instability=0.0, gyro_turn_on=0.0, accel_turn_on=0.0
    )
    cfg = SensorConfig(imu=imu, mag=MagConfig(noise=0.003), baro=BaroConfig(noise_hpa=0.04, drift_hpa=0.0))
    s = Sensors(cfg, 4000, (1.2966, 103.7764, 25.0), np.random.default_rng(8))
    x, y, zero = np.zeros(S.N_STATES), np.zeros(S.N_OUT), np.zeros(6)
    y[S.O_A_Z] = -9.81
    v = np.array([s.frame(x, y, zero, np.zeros(3), True, True, True).copy() for _ in range(20000)])
    f = 250.0
    assert np.std(v[:, 0:3], axis=0) == pytest.approx([imu.accel_noise_density * math.sqrt(f)] * 3, rel=0.03)
    assert np.std(v[:, 3:6], axis=0) == pytest.approx([imu.gyro_noise_density * math.sqrt(f)] * 3, rel=0.03)
    assert np.mean(v[:, 2]) == pytest.approx(-9.81, abs=4 * imu.accel_noise_density * math.sqrt(f / 20000))
    assert np.std(v[:, 6:9], axis=0) == pytest.approx([0.003] * 3, rel=0.03)
    assert np.std(v[:, 9]) == pytest.approx(0.04, rel=0.03)
    # the mean field of a level vehicle heading north is the NED field itself
    assert np.mean(v[:, 6:9], axis=0) == pytest.approx(s.mag_config.field_ned(), abs=1e-4)
    # readings are independent frame to frame (white)
    g = v[:, 3] - v[:, 3].mean()
    assert abs(np.dot(g[1:], g[:-1]) / np.dot(g, g)) < 0.03


def test_compiled_sensor_message_is_pymavlinks_hil_sensor_of_the_frame():
    """Sensors.frame_message (readings and framing in one call) gives pymavlink's HIL_SENSOR of
    the readings :meth:`Sensors.frame` gives from the same seed."""
    from _mavlink_ref import link, ref_pack

    from heli_sitl.mavlink import dialect as mio
    from heli_sitl.model import state as S

    a, b = _twins(SensorConfig(), 13)
    ref = link(1, 51)
    buf, f32 = np.zeros(128, dtype=np.uint8), np.zeros(1, dtype=np.float32)
    rng = np.random.default_rng(3)
    for k in range(1500):
        x, y, bias, v = (rng.normal(size=n) for n in (S.N_STATES, S.N_OUT, 6, 3))
        mag, baro = k % 5 < 2, k % 5 == 0
        flags = mio.ACCEL_BITS | mio.GYRO_BITS | (mio.MAG_BITS if mag else 0) | (mio.BARO_BITS if baro else 0)
        values = a.frame(x, y, bias, v, True, mag, baro)
        n = b.frame_message(x, y, bias, v, True, mag, baro, buf, k * 4000, flags, ref.seq, 1, 51, f32)
        want = ref_pack(ref, ref.hil_sensor_encode(k * 4000, *values.tolist(), flags, 0))
        assert buf[:n].tobytes() == want
