"""The cascade controller: gains from the linear model, each loop's step response on the nonlinear model
(fed the true state), limits and anti-windup."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).parent))
from _flight_harness import closed_loop, controller, hold_at

from autopilot import control as C
from heli_sitl.model import state as S
from heli_sitl.model.linearize import linearize
from heli_sitl.model.trim import trim


def _x0(vehicle, alt=10.0):
    x = trim(vehicle).x.copy()
    x[S.Z_N] = -alt
    return x


def test_attitude_lqr_with_flapping_feedback_damps_the_rotor_modes(helion):
    """Closed loop of the full 15-state hover linearization with the derived roll/pitch gains, the
    flapping states taken as known: every oscillatory mode damped (zeta > 0.2). Without the
    controller the rotor-fuselage modes have zeta < 0.11."""
    tr = trim(helion)
    lin = linearize(tr, helion.p)
    K = C.attitude_lqr(lin.A, lin.B)
    cols = [S.PHI, S.THETA, S.P, S.Q, S.A_S, S.B_S]
    Kf = np.zeros((4, S.N_STATES))
    Kf[:2, cols] = -K
    ev_open = np.linalg.eigvals(lin.A)
    ev = np.linalg.eigvals(lin.A + lin.B @ Kf)
    osc = ev[np.abs(ev.imag) > 1.0]
    assert np.all(ev.real[np.abs(ev) > 1e-6] < 1e-6)
    assert (-osc.real / np.abs(osc)).min() > 0.2
    osc_open = ev_open[np.abs(ev_open.imag) > 10.0]
    assert (-osc_open.real / np.abs(osc_open)).max() < 0.11


def test_observer_coefficients_are_the_linear_flapping_rows(helion):
    c, trim_cyc = C.observer_coefficients(helion)
    tr = trim(helion)
    lin = linearize(tr, helion.p)
    assert c[1] == pytest.approx(lin.A[S.A_S, S.Q])  # -1: the gyroscopic flapping of Eq 28
    assert c[6] == pytest.approx(lin.A[S.B_S, S.P])
    assert c[5] == pytest.approx(lin.B[S.A_S, S.DELTA_LON])
    np.testing.assert_allclose(trim_cyc, tr.u[:2])


def _rise_overshoot(t, y, y0, y1):
    frac = (y - y0) / (y1 - y0)
    t10 = t[np.argmax(frac >= 0.1)]
    t90 = t[np.argmax(frac >= 0.9)]
    return t90 - t10, max(0.0, frac.max() - 1.0)


def test_velocity_step_0_to_5_rises_in_2_5_s_with_under_10_percent_overshoot(helion):
    def sp(t, s):
        hold_at()(t, s)
        s[C.SP_POS_XY] = 0.0
        s[C.SP_VN] = 5.0 if t >= 2.0 else 0.0

    f = closed_loop(helion, 14.0, sp, x0=_x0(helion))
    m = f.t >= 2.0
    rise, over = _rise_overshoot(f.t[m], f.v_ned[m, 0], 0.0, 5.0)
    assert rise <= 2.5
    assert over <= 0.10
    assert abs(f.v_ned[-1, 0] - 5.0) < 0.1
    # the height is held meanwhile
    assert np.abs(f.x[m, S.Z_N] + 10.0).max() < 0.5


def test_position_step_settles_without_large_overshoot(helion):
    f = closed_loop(helion, 20.0, lambda t, s: hold_at(10.0 if t > 1 else 0.0)(t, s), x0=_x0(helion))
    assert abs(f.x[-1, S.X_N] - 10.0) < 0.15
    assert f.x[:, S.X_N].max() < 10.0 + 1.0
    # tilt stays within MPC_TILTMAX_AIR (30 deg)
    tilt = np.hypot(f.x[:, S.PHI], f.x[:, S.THETA])
    assert tilt.max() < np.radians(31)


def test_climb_rate_step_and_limit(helion):
    def sp(t, s):
        hold_at()(t, s)
        s[C.SP_POS_Z] = 0.0
        s[C.SP_VD] = -2.0 if t >= 1.0 else 0.0

    f = closed_loop(helion, 6.0, sp, x0=_x0(helion))
    m = f.t >= 1.0
    rise, over = _rise_overshoot(f.t[m], -f.v_ned[m, 2], 0.0, 2.0)
    assert rise < 1.5  # heave loop placed at 3 rad/s: 10-90 % in 0.73 s for a first-order loop
    assert over < 0.2

    # a 6 m/s demand is clipped to MPC_Z_VEL_MAX_UP = 3 m/s
    def sp2(t, s):
        hold_at()(t, s)
        s[C.SP_POS_Z] = 0.0
        s[C.SP_VD] = -6.0

    f2 = closed_loop(helion, 5.0, sp2, x0=_x0(helion))
    assert -f2.v_ned[-1, 2] == pytest.approx(3.0, abs=0.15)


def test_heading_step_uses_the_yaw_gyro_and_respects_the_rate_limit(helion):
    """Heading -> yaw rate -> pedal: the helicopter's gyro (Eq 50, K_a < 0) makes r = K_a delta_ped."""
    f = closed_loop(helion, 8.0, lambda t, s: hold_at(psi=1.5 if t > 1 else 0.0)(t, s), x0=_x0(helion))
    assert abs(f.x[-1, S.PSI] - 1.5) < np.radians(2)
    r = f.x[:, S.R]
    assert f.diag[:, 5].max() <= np.radians(60) + 1e-9  # the yaw-rate setpoint respects MC_YAWRATE_MAX
    assert r.max() < np.radians(60) * 1.25  # the gyro's own PI response overshoots it a little
    # a nose-right turn needs a negative pedal (K_a = -3.85 rad/s)
    turning = (f.t > 1.5) & (f.t < 2.0)
    assert np.all(f.u[turning, 3] < 0)


def test_attitude_step_response(helion):
    """Roll loop alone (velocity gains zeroed, the tilt set by an acceleration feed-forward of 3 m/s^2,
    a 15-degree roll step): 90 % within 0.5 s, overshoot under 25 %, no steady error."""
    ctl = controller(helion)
    ctl.params.set("MPC_XY_VEL_P_ACC", 0.0)
    ctl.params.set("MPC_XY_VEL_I_ACC", 0.0)

    def sp(t, s):
        hold_at()(t, s)
        s[C.SP_POS_XY] = 0.0
        s[C.SP_AE] = 3.0 if t >= 1.0 else 0.0

    f = closed_loop(helion, 2.0, sp, x0=_x0(helion), ctl=ctl)
    m = f.t >= 1.0
    phi0 = f.x[240, S.PHI]
    target = f.diag[m, 3]  # the roll setpoint (it drifts slowly with the trim at the side speed)
    assert target[0] - phi0 == pytest.approx(3.0 / helion["g"], rel=0.02)
    frac = (f.x[m, S.PHI] - phi0) / (target - phi0)
    t = f.t[m] - 1.0
    assert t[np.argmax(frac >= 0.9)] < 0.5
    assert frac.max() < 1.25
    assert np.abs(frac[t > 0.8] - 1.0).max() < 0.05


def test_integrators_are_clamped_under_saturation(helion):
    """A speed demand the tilt limit cannot meet: the velocity integrator does not wind up."""
    ctl = controller(helion)
    ctl.params.set("MPC_TILTMAX_AIR", 10.0)

    def sp(t, s):
        hold_at()(t, s)
        s[C.SP_POS_XY] = 0.0
        s[C.SP_VN] = 15.0

    f = closed_loop(helion, 10.0, sp, x0=_x0(helion), ctl=ctl)
    tilt = np.hypot(f.x[:, S.PHI], f.x[:, S.THETA])
    assert tilt[f.t > 2].max() < np.radians(12)
    lim = ctl.params["MPC_XY_VEL_I_MAX"]
    assert np.abs(f.integ[:, C.I_VN]).max() <= lim
    # while saturated the integrator is frozen: it stays where it was when saturation began
    assert np.abs(f.integ[-1, C.I_VN]) < 0.5 * lim


def test_trim_feedforward_at_speed_is_the_trim(helion):
    ctl = controller(helion)
    t = ctl.trim
    ff = np.zeros(C.TRIM_COLS)
    C.trim_feedforward(14.0, 0.0, 0.0, t.grid_u, t.tab_u, t.grid_v, t.tab_v, t.grid_c, t.tab_c, ff)
    tr = trim(helion, u=14.0)
    assert ff[1] == pytest.approx(tr.x[S.THETA], abs=1e-9)
    assert ff[4] == pytest.approx(tr.u[S.DELTA_COL], abs=1e-9)
