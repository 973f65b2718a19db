"""SITL physics and environment components, in-process: frames, atmosphere, Dryden, rotor, skids."""

from __future__ import annotations

import math

import numpy as np
import pytest

from heli_sitl.model import state as S
from heli_sitl.model.frames import geodetic_to_ned, ned_to_geodetic
from heli_sitl.sim import environment as env
from heli_sitl.sim import rotor
from heli_sitl.sim.ground import SkidConfig
from heli_sitl.sim.scenario import ScenarioError, load_scenario, scenario_from_dict
from heli_sitl.sim.vehicle_sim import PhysicsConfig, VehicleSim


def _sim(vehicle, **kw) -> VehicleSim:
    return VehicleSim(vehicle, PhysicsConfig(**kw), np.random.default_rng(0))


# --- geodetic <-> NED ----------------------------------------------------------------------------------


def test_geodetic_round_trip():
    rng = np.random.default_rng(3)
    home = (1.2966, 103.7764, 25.0)
    for n, e, d in rng.uniform(-5000, 5000, (200, 3)):
        lat, lon, alt = ned_to_geodetic(n, e, d, *home)
        n2, e2, d2 = geodetic_to_ned(lat, lon, alt, *home)
        assert abs(n2 - n) < 1e-6 and abs(e2 - e) < 1e-6 and abs(d2 - d) < 1e-9


def test_geodetic_scale_at_the_equator():
    # WGS-84 at the equator: one degree of latitude is 110574.3 m, one degree of longitude 111319.5 m
    lat, lon, alt = ned_to_geodetic(110574.3, 111319.5, -10.0, 0.0, 0.0, 0.0)
    assert lat == pytest.approx(1.0, abs=2e-6)
    assert lon == pytest.approx(1.0, abs=2e-6)
    assert alt == 10.0
    # across the antimeridian the east offset stays small
    assert geodetic_to_ned(0.0, -179.9999, 0.0, 0.0, 179.9999, 0.0)[1] == pytest.approx(22.26, abs=0.01)


# --- atmosphere -----------------------------------------------------------------------------------------


def test_isa_matches_the_icao_table():
    # ICAO standard atmosphere table values
    T, p, rho = env.isa(0.0)
    assert (T, p) == (288.15, 101325.0) and rho == pytest.approx(1.2250, abs=1e-4)
    T, p, rho = env.isa(1000.0)
    assert T == pytest.approx(281.65) and p == pytest.approx(89874.6, abs=1.0)
    assert rho == pytest.approx(1.1117, abs=1e-4)
    assert env.isa_altitude(89874.6) == pytest.approx(1000.0, abs=0.1)


# --- Dryden turbulence -----------------------------------------------------------------------------------


def test_dryden_intensity_and_correlation_match_mil_f_8785c():
    h_m, V, W20, dt = 10.0, 20.0, 15.0, 0.05
    h_ft = h_m / 0.3048
    k = 0.177 + 0.000823 * h_ft
    sigma_w = 0.1 * W20
    sigma_u = sigma_w / k**0.4
    L_u = h_ft / k**1.2 * 0.3048
    L_w = h_m
    d = env.Dryden(W20, dt, np.random.default_rng(11))
    n = 40000
    g = np.array([d.step(h_m, V) for _ in range(n)])
    u, w = g[:, 0], g[:, 2]
    assert np.std(u) == pytest.approx(sigma_u, rel=0.12)
    assert np.std(w) == pytest.approx(sigma_w, rel=0.08)
    assert np.std(g[:, 1]) == pytest.approx(sigma_u, rel=0.12)

    def rho(x: np.ndarray, lag: int) -> float:
        x = x - x.mean()
        return float(np.dot(x[:-lag], x[lag:]) / np.dot(x, x))

    # R_u(tau) / sigma^2 = exp(-V tau / L_u)
    lag_u = round(L_u / V / dt)
    assert rho(u, lag_u) == pytest.approx(math.exp(-lag_u * dt * V / L_u), abs=0.08)
    # R_w(tau) / sigma^2 = (1 - V tau / (2 L_w)) exp(-V tau / L_w): 0.18 at tau = L/V, 0 at 2 L/V
    lag_w = round(L_w / V / dt)
    tau = lag_w * dt
    assert rho(w, lag_w) == pytest.approx((1 - V * tau / (2 * L_w)) * math.exp(-V * tau / L_w), abs=0.05)
    assert abs(rho(w, 2 * lag_w)) < 0.05


def test_dryden_is_seeded():
    a = env.Dryden(10.0, 0.004, np.random.default_rng(5))
    b = env.Dryden(10.0, 0.004, np.random.default_rng(5))
    c = env.Dryden(10.0, 0.004, np.random.default_rng(6))
    ga = [a.step(20.0, 3.0) for _ in range(100)]
    gb = [b.step(20.0, 3.0) for _ in range(100)]
    gc = [c.step(20.0, 3.0) for _ in range(100)]
    assert np.array_equal(ga, gb) and not np.array_equal(ga, gc)


# --- rotor ------------------------------------------------------------------------------------------------


def test_rotor_run_up_and_spool_down_times():
    cfg = rotor.RotorConfig(run_up_s=8.0, spool_down_s=12.0)
    w, dt = 0.0, 0.004
    for _ in range(1000):  # 4 s
        w = rotor.spool(w, True, *cfg.steps(dt))
    assert w == pytest.approx(0.5)
    for _ in range(1000):
        w = rotor.spool(w, True, *cfg.steps(dt))
    assert w == pytest.approx(1.0)
    for _ in range(100):
        w = rotor.spool(w, True, *cfg.steps(dt))
    assert w == 1.0
    for _ in range(1500):  # 6 s of 12
        w = rotor.spool(w, False, *cfg.steps(dt))
    assert w == pytest.approx(0.5)


# --- ground and lift-off ----------------------------------------------------------------------


def test_resting_on_the_skids(helion):
    sim = _sim(helion)
    m, g = helion["m"], helion["g"]
    skids = SkidConfig()
    assert sim.x[S.Z_N] == pytest.approx(-(skids.height - m * g / (4 * skids.stiffness)))
    x0 = sim.x.copy()
    for _ in range(500):
        sim.advance()
    assert sim.on_ground and sim.touching == 4
    assert np.allclose(sim.x, x0, atol=1e-9)
    # an accelerometer at rest reads the ground reaction: -g on z
    assert np.allclose(sim.accel, [0.0, 0.0, -g], atol=1e-9)


def test_stopped_rotor_cannot_lift_off_even_at_full_collective(helion):
    sim = _sim(helion)
    z0 = sim.x[S.Z_N]
    sim.set_inputs(np.array([1.0, -1.0, -1.0, 1.0]), run=False)  # full cyclic, full up collective
    for _ in range(1250):
        sim.advance()
    assert sim.omega == 0.0 and sim.touching == 4
    assert abs(sim.x[S.Z_N] - z0) < 1e-6
    assert abs(sim.x[S.PHI]) < 1e-6 and abs(sim.x[S.THETA]) < 1e-6


def test_lift_off_only_near_full_rotor_speed(helion, hover_trim):
    # thrust grows with the rotor speed: at the hover collective, the weight is carried only near 100 %
    sim = _sim(helion, rotor=rotor.RotorConfig(run_up_s=4.0))
    sim.set_inputs(hover_trim.u - np.array([0, 0, 0.03, 0]), run=True)
    lift_off = None
    for _ in range(2000):
        sim.advance()
        if not sim.on_ground and lift_off is None:
            lift_off = sim.omega
    assert lift_off is not None and lift_off > 0.9
    assert -sim.x[S.Z_N] > SkidConfig().height + 0.05


@pytest.mark.parametrize(("drop", "hard"), [(1.0, True), (0.05, False)])
def test_touchdown_speed_and_hard_landing(helion, drop, hard):
    sim = _sim(helion)
    sim.x[S.Z_N] = -(SkidConfig().height + drop)
    for _ in range(750):
        sim.advance()
    assert len(sim.touchdowns) >= 1
    first = sim.touchdowns[0]
    # free fall from the drop height: sqrt(2 g h) (fuselage drag is below 1 % at these speeds)
    assert first.sink_rate == pytest.approx(math.sqrt(2 * helion["g"] * drop), rel=0.03)
    assert first.hard is hard
    assert sim.on_ground and np.linalg.norm(sim.accel - [0, 0, -helion["g"]]) < 0.05


class _Push:
    """An effect pushing forward with a body force, counting its calls."""

    def __init__(self, force: float) -> None:
        self.force = force
        self.steps = 0

    def apply(self, t, x, u, e):
        e[S.DX] += self.force
        return u, e

    def advance(self, t, dt, x, u):
        self.steps += 1


def test_effects_hook_and_skid_friction(helion):
    m, g, mu = helion["m"], helion["g"], SkidConfig().friction
    weak, strong = _Push(0.3 * mu * m * g), _Push(100.0)
    a = VehicleSim(helion, PhysicsConfig(), np.random.default_rng(0), effects=[weak])
    b = VehicleSim(helion, PhysicsConfig(), np.random.default_rng(0), effects=[strong])
    for _ in range(250):
        a.advance()
        b.advance()
    assert weak.steps == strong.steps == 250
    # below the friction limit the skids hold (creep under the regularization speed only)
    assert a.x[S.U] < SkidConfig().slip_speed
    # above it, the vehicle slides with (F - mu m g) / m
    assert b.x[S.U] == pytest.approx((100.0 - mu * m * g) / m * 1.0, rel=0.05)


# --- scenario files --------------------------------------------------------------------------


def test_scenario_defaults_and_values(tmp_path):
    p = tmp_path / "s.toml"
    p.write_text(
        "seed = 4\n[home]\nlat_deg = 1.3\n[wind]\nspeed = 3.0\nfrom_deg = 270.0\n"
        '[turbulence]\nintensity = "light"\n'
        "[sensors.imu]\nrate_hz = 200.0\n[sensors.mag]\ninclination_deg = -20.0\n"
        "[[gps_outage]]\nstart_s = 5.0\nduration_s = 2.0\n"
    )
    s = load_scenario(p)
    assert s.seed == 4 and s.home[0] == 1.3 and s.home[1] == 103.7764
    assert np.allclose(s.physics.wind.steady_ned, [0.0, 3.0, 0.0], atol=1e-12)  # from the west: blows east
    assert s.physics.wind.turbulence_W20 == pytest.approx(15 * 0.514444)
    assert s.physics.period_us == 5000 and s.sensors.mag.inclination_deg == -20.0
    assert s.sensors.gps_outages[0].start_s == 5.0


@pytest.mark.parametrize(
    ("data", "words"),
    [
        ({"wnd": {}}, "unknown top-level key(s) wnd"),
        ({"sensors": {"imu": {"gyro_noise": 1.0}}}, "[sensors.imu] unknown key(s) gyro_noise"),
        ({"sensors": {"gps": {"noise_h": -1.0}}}, "'noise_h' = -1.0 is below 0"),
        ({"sensors": {"imu": {"rate_hz": 333.0}}}, "whole-microsecond"),
        ({"sensors": {"baro": {"rate_hz": 500.0}}}, "exceeds the IMU rate"),
        ({"home": {"lat_deg": "north"}}, "'lat_deg' must be a number"),
        ({"turbulence": {"intensity": "stormy"}}, "intensity 'stormy' unknown"),
        ({"wind": {"north": 1.0, "speed": 2.0}}, "not both"),
        ({"gps_outage": [{"start_s": 1.0}]}, "needs start_s and duration_s"),
        ({"physics": {"substeps": 0}}, "'substeps' must be an integer"),
    ],
)
def test_scenario_errors_name_the_problem(data, words):
    with pytest.raises(ScenarioError, match=None) as info:
        scenario_from_dict(data, "my.toml")
    assert words in str(info.value) and str(info.value).startswith("my.toml")


def test_scenario_file_errors(tmp_path):
    with pytest.raises(ScenarioError, match="no such file"):
        load_scenario(tmp_path / "absent.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("[home\n")
    with pytest.raises(ScenarioError, match="not valid TOML"):
        load_scenario(bad)


# --- MAVLink framing and telemetry logs -----------------------------------------------------------


def test_read_tlog_estimate_states(tmp_path):
    from heli_sitl.logs.tlog import read_tlog
    from heli_sitl.mavlink.codecs import pack_hil_actuator_controls
    from heli_sitl.mavlink.dialect import link
    from heli_sitl.mavlink.framing import pack
    from heli_sitl.mavlink.tlog import TlogWriter

    path = tmp_path / "ap.tlog"
    mav = link(1, 1)
    log = TlogWriter(path, 1_700_000_000_000_000)
    for k in range(50):
        t = k * 20000
        c = [0.1 * k / 50, -0.2, float("nan") if k == 10 else 0.3, 2.0, 1.0] + [0.0] * 11
        log.write(t, pack_hil_actuator_controls(mav, t, c, 128))
        log.write(t, pack(mav, mav.local_position_ned_encode(t // 1000, 1.0 + k, 2.0, -3.0, 1.0, 0.0, -0.5)))
        log.write(t, pack(mav, mav.attitude_encode(t // 1000, 0.0, 0.0, math.pi / 2, 0.01, 0.02, 0.03)))
    log.close()
    rec = read_tlog(path, "estimate")
    assert len(rec) == 50 and np.allclose(np.diff(rec.time), 0.02)
    assert np.allclose(rec.column("x_n"), 1.0 + np.arange(50))
    # NED velocity (1, 0, -0.5) seen from a vehicle heading east: body v = -1 (to the left)
    assert np.allclose(rec.column("u"), 0.0, atol=1e-6) and np.allclose(rec.column("v"), -1.0, atol=1e-6)
    assert np.allclose(rec.column("w"), -0.5, atol=1e-6)
    assert rec.column("delta_ped")[5] == 1.0  # clamped as the SITL does
    assert rec.column("delta_col")[10] == pytest.approx(0.3)  # NaN: the last good value holds
    assert np.all(np.isnan(rec.column("a_s"))) and rec.accel is None
    assert np.all(rec.extra["rotor_run"] == 1.0) and np.all(rec.extra["armed"] == 1.0)


def test_compiled_period_is_the_step_by_step_period(helion, hover_trim):
    """VehicleSim.advance in one compiled call (rotor spool, Dryden wind, physics) flies exactly as
    the step-by-step path (rotor.spool, Wind.step, step_vehicle called from Python) does, in
    turbulence, through the run-up, lift-off and the re-discretizations of the Dryden filters."""
    cfg = PhysicsConfig(wind=env.WindConfig(steady_ned=(2.0, -1.0, 0.0), turbulence_W20=8.0))
    a = VehicleSim(helion, cfg, np.random.default_rng(4))
    b = VehicleSim(helion, cfg, np.random.default_rng(4))
    assert a.fast and b.fast
    b.fast = False  # the Python composition of the same steps
    for sim in (a, b):
        sim.set_inputs(hover_trim.u + np.array([0.0, 0.0, 0.02, 0.0]), run=True)
    keys, top = set(), 0.0
    for k in range(3000):
        if k == 2500:
            for sim in (a, b):
                sim.run = False
        ea, eb = a.advance(), b.advance()
        assert (ea is None) == (eb is None)
        keys.add(tuple(a.wind.dryden._key))
        top = max(top, -a.x[S.Z_N])
    assert np.array_equal(a.z, b.z) and np.array_equal(a.out, b.out) and np.array_equal(a.e, b.e)
    assert a.omega == b.omega < 1.0 and a.touchdowns == b.touchdowns
    assert top > SkidConfig().height + 0.2  # it lifted off
    assert len(keys) > 3  # the filters were re-discretized as the height and airspeed changed
    assert np.max(np.abs(a.wind.value - a.wind.steady)) > 0.0


def test_compiled_state_message_is_pymavlinks_of_the_true_state():
    """heli_sitl.sim.messages' HIL_STATE_QUATERNION equals pymavlink's encoding of the fields computed
    with the frames module (euler_to_quat, ned_to_geodetic), over random states, far positions and
    out-of-range values (clamped; NaN to 0)."""
    from _mavlink_ref import link, ref_pack

    from heli_sitl.model.frames import earth_radii, euler_to_quat
    from heli_sitl.sim import messages

    def i(v, lo, hi):
        return 0 if not math.isfinite(v) else (lo if v < lo else (hi if v > hi else round(v)))

    home = (1.2966, 103.7764, 25.0)
    lat0 = math.radians(home[0])
    R_N, R_E = earth_radii(lat0)
    geo = np.array([*home, R_N + home[2], (R_E + home[2]) * math.cos(lat0)])
    ref = link(1, 51)
    buf, f32 = np.zeros(128, dtype=np.uint8), np.zeros(1, dtype=np.float32)
    rng = np.random.default_rng(30)
    for k in range(500):
        x = rng.normal(size=S.N_STATES) * 10.0 ** rng.integers(-2, 3)
        x[S.X_N : S.Z_N + 1] = rng.normal(size=3) * 10.0 ** rng.integers(0, 8)
        v, e, acc = rng.normal(size=3) * 10.0 ** rng.integers(-1, 4), S.ext_neutral(), rng.normal(size=3) * 30
        e[S.WIND_N : S.WIND_D + 1] = rng.normal(size=3) * 5
        if k % 17 == 0:
            v[int(rng.integers(0, 3))] = np.nan
        t = int(rng.integers(0, 1 << 62))
        n = messages.hil_state_quaternion_frame(buf, 0, t, x, v, e, acc, geo, ref.seq, 1, 51, f32)
        q = [float(c) for c in euler_to_quat(x[S.PHI], x[S.THETA], x[S.PSI])]
        lat, lon, alt = ned_to_geodetic(x[S.X_N], x[S.Y_N], x[S.Z_N], *home)
        air = math.hypot(v[0] - e[S.WIND_N], v[1] - e[S.WIND_E], v[2] - e[S.WIND_D])
        tas = i(air * 100.0, 0, 65535)
        g = 1000.0 / 9.80665
        msg = ref.hil_state_quaternion_encode(
            t, q, float(x[S.P]), float(x[S.Q]), float(x[S.R]),
            i(lat * 1e7, -(2**31), 2**31 - 1), i(lon * 1e7, -(2**31), 2**31 - 1),
            i(alt * 1000.0, -(2**31), 2**31 - 1),
            *(i(c * 100.0, -32768, 32767) for c in v), tas, tas, *(i(c * g, -32768, 32767) for c in acc),
        )  # fmt: skip
        assert buf[:n].tobytes() == ref_pack(ref, msg)


def test_actuator_rules_on_messages_and_on_arrays():
    """The documented rules (docs/sim.md, "autopilot -> SITL"), case by case: beyond +-1 clamped
    and counted, non-finite refused (the channel holds) and counted, rotor run at >= 0.5, armed
    from mode bit 128; the array form applies them in order, as the SITL does message by message."""
    from heli_sitl.sim import actuators

    nan, inf = math.nan, math.inf
    cases = [  # controls 0-4, mode, held u before -> held u after, run_cmd, armed, nonfinite, clamped
        ([0.1, -0.2, 0.3, -0.4, 1.0], 128, [0, 0, 0, 0], [0.1, -0.2, 0.3, -0.4], True, True, 0, 0),
        ([1.5, -7.0, nan, 0.3, 0.5], 129, [0.1, 0.2, 0.3, 0.4], [1, -1, 0.3, 0.3], True, True, 1, 2),
        ([inf, -inf, 1.0, -1.0, 0.4999], 0, [0.5, 0.5, 0, 0], [0.5, 0.5, 1, -1], False, False, 2, 0),
        ([0.0, 0.0, 0.0, 0.0, nan], 127, [0.2, 0.2, 0.2, 0.2], [0, 0, 0, 0], False, False, 1, 0),  # run held
    ]
    cmd = np.zeros(1, dtype=actuators.ACTUATOR_STATE)
    cmd[0]["rotor_sp"] = 1.0
    for c, mode, u0, u1, run, armed, nonfinite, clamped in cases:
        u = np.array(u0, dtype=float)
        controls = np.zeros(16)
        controls[:5] = c
        actuators.apply_controls(controls, mode, actuators.DIRECT, u, cmd)
        assert np.array_equal(u, np.array(u1, dtype=float))
        assert (cmd[0]["rotor_sp"] == 1.0, bool(cmd[0]["armed"])) == (run, armed)
        assert actuators.rotor_setpoint(cmd) == (1.0 if run and armed else 0.0)
        assert (cmd[0]["nonfinite"], cmd[0]["clamped"]) == (nonfinite, clamped)
        assert bool(actuators.rotor_run(cmd)) == (run and armed)
    # the same messages in sequence from centred inputs and a stopped rotor
    out = actuators.held_inputs(np.array([c[0] for c in cases]), np.array([c[1] for c in cases]))
    assert np.array_equal(out["u"][0], [0.1, -0.2, 0.3, -0.4])
    assert np.array_equal(out["u"][1], [1.0, -1.0, 0.3, 0.3])  # delta_col NaN: 0.3 held
    assert np.array_equal(out["u"][2], [1.0, -1.0, 1.0, -1.0])  # cyclic infinite: held at the clamp
    assert out["run_cmd"].tolist() == [True, True, False, False]
    assert out["armed"].tolist() == [True, True, False, False]
    assert out["run"].tolist() == [True, True, False, False]
    assert out["nonfinite"].tolist() == [0, 1, 2, 1] and out["clamped"].tolist() == [0, 2, 0, 0]


def test_stale_answers_are_older_frames_within_a_second():
    from heli_sitl.sim.lockstep import is_stale

    pending, period = 40_000_000, 4000
    assert is_stale(pending - period, pending, period) and is_stale(pending - 1_000_000, pending, period)
    assert not is_stale(pending - 1_004_000, pending, period)  # older than a second: an answer
    assert not is_stale(pending, pending, period) and not is_stale(0, pending, period)
    assert not is_stale(pending - 3, pending, period)  # not a frame's time
    assert not is_stale(pending + period, pending, period)
    assert not is_stale(-(2**62), pending, period)  # beyond 2^63 as unsigned


def test_compiled_gps_message_is_pymavlinks_of_the_report():
    """messages.hil_gps_frame equals pymavlink's HIL_GPS of the report's fields (1e-7 deg, mm, cm,
    cm/s, course in cdeg or 65535 when slow, accuracies 65535 without a fix), clamped into range."""
    from _mavlink_ref import link, ref_pack

    from heli_sitl.sim import messages

    def i(v, lo, hi):
        return 0 if not math.isfinite(v) else (lo if v < lo else (hi if v > hi else round(v)))

    ref = link(1, 51)
    buf = np.zeros(128, dtype=np.uint8)
    rng = np.random.default_rng(32)
    for k in range(1000):
        fix = bool(k % 5)
        lat, lon = float(rng.uniform(-90, 90)), float(rng.uniform(-180, 180))
        alt, eph, epv = float(rng.normal() * 10.0 ** rng.integers(0, 8)), float(rng.uniform(0, 900)), 3.5
        vn, ve, vd = (float(v) for v in rng.normal(size=3) * 10.0 ** rng.integers(-2, 3))
        if k % 13 == 0:
            ve = -0.0 if k % 2 else 0.0
        t, sats = int(rng.integers(0, 1 << 62)), int(rng.integers(0, 30))
        n = messages.hil_gps_frame(buf, 0, t, fix, lat, lon, alt, eph, epv, vn, ve, vd, sats, ref.seq, 1, 51)
        gs = math.hypot(vn, ve)
        cog = i(math.degrees(math.atan2(ve, vn)) % 360.0 * 100.0, 0, 35999) if gs > 0.5 else 65535
        msg = ref.hil_gps_encode(
            t, 3 if fix else 1, i(lat * 1e7, -(2**31), 2**31 - 1), i(lon * 1e7, -(2**31), 2**31 - 1),
            i(alt * 1000.0, -(2**31), 2**31 - 1), i(eph * 100.0, 0, 65535) if fix else 65535,
            i(epv * 100.0, 0, 65535) if fix else 65535, i(gs * 100.0, 0, 65534), i(vn * 100.0, -32768, 32767),
            i(ve * 100.0, -32768, 32767), i(vd * 100.0, -32768, 32767), cog, sats, 0, 0,
        )  # fmt: skip
        assert buf[:n].tobytes() == ref_pack(ref, msg)
