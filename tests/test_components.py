"""Each physical component against hand derivations of its equation."""

from __future__ import annotations

import math

import numpy as np
import pytest

from heli_sitl.model import fins, flapping, fuselage, main_rotor, rigid_body, tail_rotor, yaw_gyro


def test_main_rotor_hover_is_momentum_theory(helion):
    v = helion
    theta = main_rotor.theta_col(-0.1746, v["K_col"], v["theta_col_0"])
    assert theta == pytest.approx(-0.165 * -0.1746 + 0.075)
    T, v_i = main_rotor.thrust_inflow(
        0.0, 0.0, 0.0, 0.0, 0.0, theta, v["Omega_mr"], v["R_mr"], v["C_la_mr"], v["b_mr"],
        v["c_mr"], v["rho"], v["v_i_mr_0"], 1.0,
    )  # fmt: skip
    # hover momentum theory: T = 2 rho A v_i^2; blade element: T = k (2/3 Omega R theta - v_i)
    A = math.pi * v["R_mr"] ** 2
    k = v["rho"] * v["Omega_mr"] * v["R_mr"] ** 2 * v["C_la_mr"] * v["b_mr"] * v["c_mr"] / 4
    w_bl = 2 / 3 * v["Omega_mr"] * v["R_mr"] * theta
    # closed form of the two equations: 2 rho A v^2 + k v - k w_bl = 0
    a = 2 * v["rho"] * A
    v_exact = (-k + math.sqrt(k * k + 4 * a * k * w_bl)) / (2 * a)
    assert v_i == pytest.approx(v_exact, rel=1e-3)
    assert T == pytest.approx(k * (w_bl - v_i), rel=1e-12)


def test_stopped_rotor_gives_nothing(helion):
    v = helion
    T, v_i = main_rotor.thrust_inflow(
        1.0, 0.0, 2.0, 0.0, 0.0, 0.1, 0.0, v["R_mr"], v["C_la_mr"], v["b_mr"], v["c_mr"], v["rho"],
        4.9, 1.0,
    )  # fmt: skip
    assert (T, v_i) == (0.0, 0.0)
    assert main_rotor.yaw_moment(500.0, 0.0) == 0.0


def test_main_rotor_forces_and_moments():
    X, Y, Z = main_rotor.forces(100.0, 0.1, -0.05)
    assert (X, Y, Z) == pytest.approx(
        (-100 * math.sin(0.1), 100 * math.sin(-0.05), -100 * math.cos(0.1) * math.cos(-0.05))
    )
    L, M = main_rotor.flapping_moments(100.0, 0.1, -0.05, 114.05, 0.337)
    assert L == pytest.approx((114.05 + 33.7) * math.sin(-0.05))
    assert M == pytest.approx((114.05 + 33.7) * math.sin(0.1))


def test_power_terms(helion):
    v = helion
    # climbing at 2 m/s (w_a = -2): climb power m g 2; profile power of Eq 18
    P = main_rotor.power(
        100.0, 5.0, 3.0, 0.0, -2.0, -1.0, 0.0, 2.0, v["Omega_mr"], v["R_mr"], v["C_D0"],
        v["b_mr"], v["c_mr"], v["rho"], v["m"], v["g"],
    )  # fmt: skip
    tip = v["Omega_mr"] * v["R_mr"]
    P_pr = v["rho"] * v["Omega_mr"] * v["R_mr"] ** 2 * v["C_D0"] * 2 * v["c_mr"] / 8 * (tip**2 + 4.6 * 9)
    expected = P_pr + 100 * 5 + abs(-1.0 * 3.0) + abs(2.0 * (-2.0 - 5.0)) + v["m"] * v["g"] * 2
    assert P == pytest.approx(expected)
    assert main_rotor.yaw_moment(P, v["Omega_mr"]) == pytest.approx(-P / v["Omega_mr"])


def test_tail_rotor_hover_and_yaw_damping(helion):
    v = helion
    th = tail_rotor.theta_ped(0.0, v["K_ped"], v["theta_ped_0"])
    args = (
        th,
        v["Omega_tr"],
        v["R_tr"],
        v["C_la_tr"],
        v["b_tr"],
        v["c_tr"],
        v["rho"],
        v["D_tr"],
        v["H_tr"],
        5.62,
        1.0,
    )
    T0, v_i0 = tail_rotor.thrust_inflow(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, *args)
    assert T0 == pytest.approx(4.188, rel=0.015)
    assert v_i0 == pytest.approx(math.sqrt(T0 / (2 * v["rho"] * math.pi * v["R_tr"] ** 2)), rel=1e-3)
    # nose-right yaw rate: the tail moves left, into its own thrust direction: less thrust
    T_r, _ = tail_rotor.thrust_inflow(0.0, 0.0, 0.0, 0.0, 0.0, 1.0, *args)
    assert T_r < T0
    Y, L, N = tail_rotor.force_moments(4.0, v["D_tr"], v["H_tr"])
    assert (Y, L, N) == pytest.approx((-4.0, -4.0 * v["H_tr"], 4.0 * v["D_tr"]))


def test_fuselage_drag_branches():
    rho, S = 1.29, (0.103, 0.9, 0.084)
    X, Y, Z = fuselage.drag(2.0, -1.0, 0.0, 4.9, *S, rho)
    assert X == pytest.approx(-rho / 2 * 0.103 * 2.0 * 4.9)  # |u_a| <= v_i
    assert Y == pytest.approx(-rho / 2 * 0.9 * -1.0 * 4.9)
    assert Z == pytest.approx(rho / 2 * 0.084 * 4.9**2)  # download
    X, _, _ = fuselage.drag(10.0, 0.0, 0.0, 2.0, *S, rho)
    assert X == pytest.approx(-rho / 2 * 0.103 * 100.0)  # |u_a| > v_i


def test_fin_stall_branches(helion):
    v = helion
    t = math.tan(v["alpha_st"])
    fin_args = (v["D_vf"], v["H_vf"], v["S_vf"], v["C_la_vf"], 0.0, t, v["rho"])
    # attached: small sideslip at speed
    Y, L, N = fins.vertical_fin(10.0, 1.0, 0.0, 5.0, *fin_args)
    assert Y == pytest.approx(-v["rho"] / 2 * v["C_la_vf"] * v["S_vf"] * 1.0 * 10.0)
    assert (L, N) == pytest.approx((Y * v["H_vf"], -Y * v["D_vf"]))
    # stalled: hover (u_a = 0 counts as stalled)
    Y, _, _ = fins.vertical_fin(0.0, 1.0, 0.0, 5.0, *fin_args)
    assert Y == pytest.approx(-v["rho"] / 2 * v["S_vf"] * 1.0 * 1.0)
    Z, M = fins.horizontal_stabilizer(0.0, 0.0, 0.0, 4.9, v["D_hf"], v["S_hf"], v["C_la_hf"], t, v["rho"])
    assert Z == pytest.approx(v["rho"] / 2 * v["S_hf"] * 4.9**2)
    assert M == pytest.approx(Z * v["D_hf"])
    # attached just inside tan(alpha_st) |u_a|
    w = 0.99 * t * 10.0 + 4.9
    Z, _ = fins.horizontal_stabilizer(10.0, w, 0.0, 4.9, v["D_hf"], v["S_hf"], v["C_la_hf"], t, v["rho"])
    assert Z == pytest.approx(-v["rho"] / 2 * v["C_la_hf"] * v["S_hf"] * (w - 4.9) * 10.0)


def test_flapping_steady_state_and_rate_coupling(helion):
    v = helion
    args = (v["tau_mr"], v["tau_sb"], 0.0, 0.0, v["K_sb"], v["A_lon"], v["B_lat"], v["C_lon"], v["D_lat"])
    # with no coupling, the steady a_s per delta_lon is A_lon + K_sb C_lon (Eq 47)
    a_dot, b_dot = flapping.tpp_rates(0.77, 0.0, 0.0, 0.0, 0.0, 1.0, *args)
    assert a_dot == pytest.approx(0.0, abs=1e-12)
    # a pitch rate drives the disk back at rate (tau_mr + K_sb tau_sb)/(tau_mr + tau_sb) = 1 for K_sb = 1
    a_dot, b_dot = flapping.tpp_rates(0.0, 0.0, 0.0, 1.0, 0.0, 0.0, *args)
    assert a_dot == pytest.approx(-1.0)
    assert b_dot == pytest.approx(0.0)


def test_time_constants(helion):
    v = helion
    gamma = v["rho"] * v["c_mr"] * v["C_la_mr"] * v["R_mr"] ** 4 / v["I_beta_mr"]
    assert v["gamma_mr"] == pytest.approx(gamma)
    assert v["tau_mr"] == pytest.approx(16 / (gamma * v["Omega_mr"]) / (1 - 8 * v["e_mr"] / (3 * v["R_mr"])))
    g_sb = v["rho"] * v["c_sb"] * v["C_la_sb"] * (v["R_sb_out"] ** 4 - v["R_sb_in"] ** 4) / v["I_beta_sb"]
    assert v["tau_sb"] == pytest.approx(16 / (g_sb * v["Omega_mr"]))
    assert v["Omega_tr"] == pytest.approx(900.85, abs=0.02)


def test_yaw_gyro_signs(helion):
    v = helion
    # positive pedal commands a negative (nose-left) yaw rate: at r = K_a delta_ped the error vanishes
    err, bar = yaw_gyro.gyro(0.5, v["K_a"] * 0.5, 0.0, v["K_a"], v["K_P"], v["K_I"])
    assert err == pytest.approx(0.0) and bar == pytest.approx(0.0)
    # a nose-right rate lowers the servo deflection (less tail thrust: less nose-right moment)
    _, bar = yaw_gyro.gyro(0.0, 1.0, 0.0, v["K_a"], v["K_P"], v["K_I"])
    assert bar == pytest.approx(-v["K_P"])
    assert v["K_P"] * -v["K_a"] == pytest.approx(1.608, abs=0.001)
    assert v["K_I"] * -v["K_a"] == pytest.approx(8.499, abs=0.001)


def test_rigid_body_gyroscopic_and_gravity():
    u_dot, v_dot, w_dot = rigid_body.translational(
        5.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 10.0, 9.8, 0.0, 0.0
    )
    assert (u_dot, v_dot, w_dot) == pytest.approx((0.0, -5.0, 9.8))
    p_dot, q_dot, r_dot = rigid_body.rotational(1.0, 0.0, 2.0, 0.0, 0.0, 0.0, 0.25, 0.55, 0.79)
    assert q_dot == pytest.approx(-(2.0 * 1.0 * 0.25 - 1.0 * 2.0 * 0.79) / 0.55)
    assert np.isfinite(p_dot) and np.isfinite(r_dot)
