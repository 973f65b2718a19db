"""The effects catalog: neutral values leave the paper's model unchanged, each component follows its
stated equation (checked against independent computations), specs and vehicle files validate."""

from __future__ import annotations

import math
import tomllib

import numpy as np
import pytest

from heli_sitl.effects import CATALOG, EffectError, EffectSet
from heli_sitl.effects import layout as Lq
from heli_sitl.effects.augmented import WORK_LEN, aug_derivatives, initial_effect_states
from heli_sitl.model import dynamics
from heli_sitl.model import state as S
from heli_sitl.model.params import load_vehicle

NAMES = (
    "actuator_delay",
    "servo_lag",
    "ground_effect",
    "rotor_speed_droop",
    "flapback",
    "wind",
    "dynamic_inflow",
    "fuselage_moment",
    "inertia_product",
    "cg_offset",
    "sensor_bias",
)


def _rates(x, u, vehicle, effects: EffectSet, xa=None):
    vec = effects.vectors(vehicle)
    e = S.ext_neutral()
    if xa is None:
        xa = initial_effect_states(x, u, vehicle.p, e, vec.q)
    xd, ad, out = np.empty(S.N_STATES), np.empty(Lq.N_XA), np.empty(S.N_OUT)
    aug_derivatives(x, xa, u, vehicle.p, e, vec.q, xd, ad, out, np.empty(WORK_LEN))
    return xd, ad, out


def _flight_state(hover_trim, **changes):
    x = hover_trim.x.copy()
    for k, v in changes.items():
        x[S.STATE_NAMES.index(k)] = v
    return x


def test_catalog_has_every_effect_of_the_issue():
    assert tuple(CATALOG) == NAMES
    for d in CATALOG.values():
        assert d.main in d.names
        assert all(p.unit for p in d.params)


def test_neutral_augmented_model_is_the_paper_model(helion, hover_trim):
    rng = np.random.default_rng(4)
    for _ in range(20):
        x = hover_trim.x + rng.normal(0, 0.2, S.N_STATES)
        u = rng.uniform(-0.5, 0.5, 4)
        xd, ad, out = _rates(x, u, helion, EffectSet())
        ref, ref_out = dynamics.evaluate(x, u, helion.p)
        np.testing.assert_array_equal(xd, ref)
        np.testing.assert_array_equal(out, ref_out)
        assert np.all(ad == 0.0)


def test_ground_effect_is_cheeseman_bennett(helion, hover_trim):
    R, H = helion["R_mr"], helion["H_mr"]
    x = _flight_state(hover_trim, z_n=-(R - H))  # hub one radius above the ground
    _, _, out1 = _rates(
        x, hover_trim.u, helion, EffectSet.from_spec([{"name": "ground_effect", "k_ge": 1.0}])
    )
    # the same thrust factor given directly to the paper's model: 1 / (1 - (1/4)^2) = 16/15
    e = S.ext_neutral()
    e[S.K_T_MR] = 16.0 / 15.0
    _, ref = dynamics.evaluate(x, hover_trim.u, helion.p, e)
    assert out1[S.O_T_MR] == pytest.approx(ref[S.O_T_MR], rel=1e-12)
    _, base = dynamics.evaluate(x, hover_trim.u, helion.p)
    assert out1[S.O_T_MR] > base[S.O_T_MR]


def test_wind_equals_the_exogenous_wind(helion, hover_trim):
    x = _flight_state(hover_trim, u=2.0, psi=0.7)
    xd, _, _ = _rates(
        x,
        hover_trim.u,
        helion,
        EffectSet.from_spec([{"name": "wind", "wind_n_m_s": 3.0, "wind_e_m_s": -1.0}]),
    )
    e = S.ext_neutral()
    e[S.WIND_N], e[S.WIND_E] = 3.0, -1.0
    np.testing.assert_allclose(xd, dynamics.f(x, hover_trim.u, helion.p, e), rtol=1e-12, atol=1e-12)


def test_inertia_product_solves_euler_equations_with_full_tensor(helion, hover_trim):
    J_xz = 0.05
    x = _flight_state(hover_trim, p=0.4, q=-0.3, r=0.8, b_s=0.02)
    u = hover_trim.u
    xd, _, _out = _rates(x, u, helion, EffectSet.from_spec([{"name": "inertia_product", "J_xz_kgm2": J_xz}]))
    _, base_out = dynamics.evaluate(x, u, helion.p)
    J = np.array([[helion["J_xx"], 0, -J_xz], [0, helion["J_yy"], 0], [-J_xz, 0, helion["J_zz"]]])
    w = x[S.P : S.R + 1]
    M = base_out[S.O_L : S.O_N + 1]  # aerodynamic moments (unchanged by the inertia)
    w_dot = np.linalg.solve(J, M - np.cross(w, J @ w))
    np.testing.assert_allclose(xd[S.P : S.R + 1], w_dot, rtol=1e-10, atol=1e-10)


def test_cg_offset_moment_is_r_cross_f(helion, hover_trim):
    r = np.array([0.02, -0.01, 0.03])
    x = hover_trim.x
    spec = [{"name": "cg_offset", "dx_m": r[0], "dy_m": r[1], "dz_m": r[2]}]
    xd, _, _ = _rates(x, hover_trim.u, helion, EffectSet.from_spec(spec))
    x0, out0 = dynamics.evaluate(x, hover_trim.u, helion.p)
    F = out0[S.O_X : S.O_Z + 1]
    dM = np.cross(-r, F)  # forces act at the reference point, the body turns about the CG
    J = np.array([helion["J_xx"], helion["J_yy"], helion["J_zz"]])
    np.testing.assert_allclose(xd[S.P : S.R + 1] - x0[S.P : S.R + 1], dM / J, rtol=1e-10, atol=1e-12)
    assert dM[1] < 0  # CG ahead of the hub pitches the nose down in hover


def test_flapback_rate_is_k_mu_over_tau_e(helion, hover_trim):
    k = 0.2
    x = _flight_state(hover_trim, u=5.0, v=-2.0)
    xd, _, _ = _rates(x, hover_trim.u, helion, EffectSet.from_spec([{"name": "flapback", "k_mu_rad": k}]))
    x0 = dynamics.f(x, hover_trim.u, helion.p)
    tip = helion["Omega_mr"] * helion["R_mr"]
    tau_e = helion["tau_mr"] + helion["tau_sb"]
    assert xd[S.A_S] - x0[S.A_S] == pytest.approx(k * 5.0 / tip / tau_e, rel=1e-12)
    assert xd[S.B_S] - x0[S.B_S] == pytest.approx(-k * -2.0 / tip / tau_e, rel=1e-12)


def test_fuselage_moment_from_free_stream_drag(helion, hover_trim):
    x_cp, z_cp = -0.15, 0.05
    x = _flight_state(hover_trim, u=4.0, v=3.0)
    spec = [{"name": "fuselage_moment", "x_cp_m": x_cp, "z_cp_m": z_cp}]
    xd, _, _ = _rates(x, hover_trim.u, helion, EffectSet.from_spec(spec))
    x0 = dynamics.f(x, hover_trim.u, helion.p)
    rho = helion["rho"]
    Xf = -0.5 * rho * helion["S_fx"] * 16.0
    Yf = -0.5 * rho * helion["S_fy"] * 9.0
    Zf = 0.0
    dN = x_cp * Yf
    assert (xd[S.R] - x0[S.R]) * helion["J_zz"] == pytest.approx(dN, rel=1e-9)
    assert (xd[S.Q] - x0[S.Q]) * helion["J_yy"] == pytest.approx(z_cp * Xf - x_cp * Zf, rel=1e-9)
    assert dN > 0  # side drag behind the CG turns the nose into the relative wind


def test_servo_lag_and_delay_step_responses(helion, hover_trim):
    dt = 0.001
    tau, delay = 0.05, 0.02
    effects = EffectSet.from_spec(
        [{"name": "servo_lag", "tau_col_s": tau}, {"name": "actuator_delay", "delta_col_s": delay}]
    )
    rt = effects.runtime(helion, dt)
    x = hover_trim.x.copy()
    u = hover_trim.u.copy()
    rt.reset(x, u)
    step = u.copy()
    step[S.DELTA_COL] += 0.1
    seen = []
    for _ in range(round((delay + tau) / dt)):
        rt.step(x, step)
        seen.append(rt.xa[Lq.XA_COL])
    # after the delay the servo follows 1 - exp(-t / tau): at t = delay + tau it is at 1 - 1/e
    frac = (seen[-1] - u[S.DELTA_COL]) / 0.1
    assert frac == pytest.approx(1.0 - math.exp(-1.0), abs=0.02)
    before = (seen[int(delay / dt) - 2] - u[S.DELTA_COL]) / 0.1
    assert abs(before) < 1e-9  # nothing moves during the delay


def test_rotor_speed_droop_steady_state(helion, hover_trim):
    K, P0 = 5000.0, 700.0
    effects = EffectSet.from_spec(
        [{"name": "rotor_speed_droop", "K_gov_W": K, "J_rot_kgm2": 0.3, "P_0_W": P0}]
    )
    vec = effects.vectors(helion)
    xa = initial_effect_states(hover_trim.x, hover_trim.u, helion.p, S.ext_neutral(), vec.q)
    _, _ad, out = _rates(hover_trim.x, hover_trim.u, helion, effects, xa)
    # in equilibrium P_e = P_0 + K (1 - omega) equals the rotor power at that speed
    omega = xa[Lq.XA_OMEGA]
    assert omega < 1.0
    assert P0 + K * (1.0 - omega) == pytest.approx(out[S.O_P_MR], rel=2e-3)


def test_dynamic_inflow_in_equilibrium_changes_nothing_and_lags_a_step(helion, hover_trim):
    effects = EffectSet.from_spec([{"name": "dynamic_inflow", "tau_lambda_s": 0.08}])
    xd, _ad, _out = _rates(hover_trim.x, hover_trim.u, helion, effects)
    np.testing.assert_allclose(xd, dynamics.f(hover_trim.x, hover_trim.u, helion.p), atol=1e-9)
    u = hover_trim.u.copy()
    u[S.DELTA_COL] -= 0.1  # more collective pitch (K_col < 0)
    vec = effects.vectors(helion)
    xa = initial_effect_states(hover_trim.x, hover_trim.u, helion.p, S.ext_neutral(), vec.q)
    _, _, lagged = _rates(hover_trim.x, u, helion, effects, xa)
    _, quasi = dynamics.evaluate(hover_trim.x, u, helion.p)
    assert lagged[S.O_T_MR] > quasi[S.O_T_MR]  # the inflow has not built up yet: more thrust at first


def test_sensor_bias_acts_on_outputs_only(helion, hover_trim):
    effects = EffectSet.from_spec([{"name": "sensor_bias", "gyro_q_rad_s": 0.01, "accel_z_m_s2": 0.2}])
    xd, _, out = _rates(hover_trim.x, hover_trim.u, helion, effects)
    np.testing.assert_array_equal(xd, dynamics.f(hover_trim.x, hover_trim.u, helion.p))
    rt = effects.runtime(helion, 0.01)
    rates, acc = rt.measure(hover_trim.x, out)
    assert rates[1] == pytest.approx(hover_trim.x[S.Q] + 0.01)
    assert acc[2] == pytest.approx(out[S.O_A_Z] + 0.2)


@pytest.mark.parametrize(
    ("spec", "words"),
    [
        ([{"name": "magic"}], "unknown effect 'magic'"),
        ([{"name": "servo_lag", "tau_x_s": 0.1}], "no parameter 'tau_x_s'"),
        ([{"name": "servo_lag", "tau_lon_s": -1.0}], "outside"),
        ([{"name": "wind", "wind_n_m_s": "3"}], "must be a finite number"),
        ([{"name": "wind"}, {"name": "wind"}], "given twice"),
        ({"name": "wind"}, "array of tables"),
        ([3], "must be a table"),
    ],
)
def test_bad_specs_are_named(spec, words):
    with pytest.raises(EffectError, match=words):
        EffectSet.from_spec(spec)


def test_vehicle_toml_round_trip(tmp_path, helion):
    effects = EffectSet.from_spec(
        [{"name": "actuator_delay", "delta_lon_s": 0.05}, {"name": "ground_effect", "k_ge": 0.8}]
    )
    base = (load_vehicle().path).read_text(encoding="utf-8")
    path = tmp_path / "v.toml"
    path.write_text(base + "\n" + effects.to_toml(), encoding="utf-8")
    assert load_vehicle(path).p.tolist() == helion.p.tolist()
    back = EffectSet.from_vehicle_file(path)
    assert back.to_spec() == effects.to_spec()
    assert tomllib.loads(path.read_text())["effects"][0]["name"] == "actuator_delay"
    bad = tmp_path / "bad.toml"
    bad.write_text(base + '\n[[effects]]\nname = "ground_effect"\nk_ge = 99.0\n', encoding="utf-8")
    with pytest.raises(EffectError, match=r"effects\[0\]: 'ground_effect.k_ge' = 99.0"):
        EffectSet.from_vehicle_file(bad)
