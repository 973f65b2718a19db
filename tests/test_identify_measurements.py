"""Steps 1-3 of the parameter determination: measurements, ground-test fits, Table 4."""

from __future__ import annotations

import math

import numpy as np
import pytest

from heli_sitl.identify import airfoils
from heli_sitl.identify import measurements as ms
from heli_sitl.model import yaw_gyro


def test_rod_inertia_matches_numerical_integration():
    m, r_in, r_out = 0.3, 0.08, 0.705
    x = np.linspace(r_in, r_out, 200001)
    numeric = np.trapezoid(m / (r_out - r_in) * x**2, x)
    assert ms.rod_inertia(m, r_in, r_out) == pytest.approx(numeric, rel=1e-9)
    assert ms.rod_inertia(3.0, 0.0, 2.0) == pytest.approx(4.0)  # m L^2 / 3


def test_paddle_with_rod_adds_both_parts():
    assert ms.paddle_inertia(0.05, 0.2, 0.3, rod_mass=0.03) == pytest.approx(
        0.05 * (0.09 + 0.06 + 0.04) / 3 + 0.03 * 0.04 / 3
    )


def test_trifilar_formula_by_hand():
    # J = m g r^2 T^2 / (4 pi^2 L): 9.75 * 9.781 * 0.3^2 * 1.0^2 / (4 pi^2 * 2.0) = 0.1087028
    assert ms.trifilar_inertia(9.75, 9.781, 0.3, 2.0, 1.0) == pytest.approx(0.1087028, rel=1e-6)
    fit = ms.trifilar_fit(9.75, 9.781, 0.3, 2.0, [1.0, 1.01, 0.99])
    assert fit.value == pytest.approx(0.1087028, rel=1e-3)
    assert 0 < fit.residual < 0.003 and fit.n == 3


def test_trifilar_tare_subtracts_the_rig():
    J_rig = ms.trifilar_inertia(1.0, 9.81, 0.3, 2.0, 1.5)
    T_total = 2 * math.pi * math.sqrt((J_rig + 0.5) * 2.0 / (6.0 * 9.81 * 0.09))
    fit = ms.trifilar_fit(5.0, 9.81, 0.3, 2.0, [T_total], rig_mass=1.0, rig_period=1.5)
    assert fit.value == pytest.approx(0.5, rel=1e-9)


def test_negative_period_is_a_clear_error():
    with pytest.raises(ms.MeasurementError, match="period must be positive"):
        ms.trifilar_fit(9.75, 9.781, 0.3, 2.0, [1.2, -1.2])


def test_pitch_curve_least_squares_and_its_residual():
    rng = np.random.default_rng(3)
    d = np.linspace(-0.6, 0.6, 7)
    noise = 0.002 * rng.standard_normal(7)
    slope, offset = ms.line_fit("pitch", d, -0.165 * d + 0.075 + noise)
    assert slope.value == pytest.approx(-0.165, abs=0.01)
    assert offset.value == pytest.approx(0.075, abs=0.003)
    assert 0.0005 < slope.residual < 0.004


def test_pitch_curve_with_two_points_is_refused():
    with pytest.raises(ms.MeasurementError, match="at least 3"):
        ms.line_fit("ground.collective_pitch", [0.0, 0.5], [0.075, -0.0075])


def test_cg_from_three_suspension_lines():
    cg = np.array([-0.55, 0.01, -0.18])
    pts = np.array([[-0.55, 0.0, -0.6], [0.0, 0.0, -0.1], [-0.5, -0.25, -0.3]])
    dirs = cg - pts
    res = ms.cg_from_suspension(pts, dirs)
    assert np.allclose(res.position, cg, atol=1e-12)
    assert res.residual < 1e-12
    loc = ms.locations(
        res.position,
        {
            "main_rotor_hub": cg + np.array([0, 0, -0.337]),
            "tail_rotor_hub": cg + np.array([-1.035, 0, -0.172]),
            "horizontal_stabilizer": cg + np.array([-0.751, 0, 0.0]),
            "vertical_stabilizer": cg + np.array([-0.984, 0, -0.184]),
        },
    )
    assert loc == pytest.approx(
        {"H_mr": 0.337, "D_tr": 1.035, "H_tr": 0.172, "D_hf": 0.751, "D_vf": 0.984, "H_vf": 0.184}
    )


def test_parallel_suspension_lines_are_refused():
    with pytest.raises(ms.MeasurementError, match="parallel"):
        ms.cg_from_suspension([[0, 0, 0], [0.1, 0, 0]], [[0, 0, 1], [0, 0, 1]])


def test_yaw_gyro_step_fit_recovers_the_lumped_gains_of_eq_49():
    # the model's own Eqs 49-50 (r = 0 on the ground), integrated here as the test rig
    K_a, K_P, K_I = -3.85, 0.4177, 2.2076
    dt, step, t0 = 0.001, 0.2, 0.5
    t = np.arange(0.0, 2.0, dt)
    integ, y = 0.0, np.empty_like(t)
    for k, tk in enumerate(t):
        d = step if tk >= t0 else 0.0
        int_dot, y[k] = yaw_gyro.gyro(d, 0.0, integ, K_a, K_P, K_I)
        integ += dt * int_dot
    kp, ki = ms.gyro_step_fit(t[::20], y[::20], step, t0)
    # Table 3 prints the magnitudes 1.608 and 8.499
    assert kp.value == pytest.approx(-1.608, abs=0.002)
    assert ki.value == pytest.approx(-8.499, rel=0.01)


def test_linkage_ratio_through_the_origin():
    f = ms.ratio_fit("A_lon", [-0.5, -0.25, 0.25, 0.5], [-0.105, -0.0525, 0.0525, 0.105])
    assert f.value == pytest.approx(0.21)
    assert f.residual == pytest.approx(0.0, abs=1e-12)
    with pytest.raises(ms.MeasurementError, match="at least 2"):
        ms.ratio_fit("A_lon", [0.5], [0.105])


def _helion_table4(helion):
    keys = ("rho", "Omega_mr", "n_tr", "R_mr", "c_mr", "R_tr", "c_tr", "R_sb_in", "R_sb_out", "c_sb")
    v = {k: helion[k] for k in keys}
    # fin triangles with the paper's areas (Table 2) and aspect ratios (Table 4)
    fins = {}
    for fin, S, ar in (("horizontal_stabilizer", 0.011, 3.11), ("vertical_stabilizer", 0.007, 2.52)):
        b = math.sqrt(ar * S)
        fins[fin] = {"base": b, "height": 2 * S / b}
    shapes = {
        "main_rotor_blade": "NACA 0012",
        "tail_rotor_blade": "NACA 0012",
        "stabilizer_bar": "NACA 0012",
        "horizontal_stabilizer": "flat plate",
        "vertical_stabilizer": "flat plate",
    }
    return airfoils.table4(v, fins, 24.0, shapes)


def test_table4_reynolds_numbers_and_aspect_ratios(helion):
    t4 = _helion_table4(helion)
    assert t4["main_rotor_blade"].reynolds == pytest.approx(3.07e5, rel=0.01)
    assert t4["stabilizer_bar"].reynolds == pytest.approx(2.25e5, rel=0.01)
    # the paper prints 1.21e6 for the tail rotor blade; rho Omega_tr r c / mu gives 1.21e5
    assert t4["tail_rotor_blade"].reynolds == pytest.approx(1.21e5, rel=0.01)
    assert t4["horizontal_stabilizer"].reynolds == pytest.approx(1.02e5, rel=0.02)
    assert t4["vertical_stabilizer"].reynolds == pytest.approx(0.92e5, rel=0.02)
    for name, ar in (
        ("main_rotor_blade", 11.37),
        ("tail_rotor_blade", 4.41),
        ("stabilizer_bar", 1.37),
        ("horizontal_stabilizer", 3.11),
        ("vertical_stabilizer", 2.52),
    ):
        assert t4[name].aspect_ratio == pytest.approx(ar, abs=0.006)


def test_lift_slopes_from_the_published_table(helion):
    t4 = _helion_table4(helion)
    # the paper's selections: C_la_mr0 5.73, C_la_sb0 2.08, C_la_hf = C_la_vf = 2.85, C_D0 0.01
    assert t4["main_rotor_blade"].C_la == pytest.approx(5.73)
    assert t4["main_rotor_blade"].C_D0 == pytest.approx(0.01)
    assert t4["stabilizer_bar"].C_la == pytest.approx(2.08)
    assert t4["horizontal_stabilizer"].C_la == pytest.approx(2.85)
    assert t4["vertical_stabilizer"].C_la == pytest.approx(2.85)
    assert all(a.source for a in t4.values())


def test_finite_aspect_ratio_correction():
    a0 = 2 * math.pi
    assert airfoils.finite_wing_slope(a0, math.inf) == a0
    # elliptic wing, AR = 2 / e = 1 ... a = 2 pi / (1 + 2 / (pi * 1 * AR)) at AR 2: pi
    assert airfoils.finite_wing_slope(a0, 2.0, e=1.0) == pytest.approx(math.pi)
    assert airfoils.section_slope(math.pi, 2.0, e=1.0) == pytest.approx(a0)
    with pytest.raises(ValueError, match="no published data"):
        airfoils.choose("Clark Y", 5.0, airfoils.load_datasets())
