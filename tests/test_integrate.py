"""RK4 integration: convergence order, batch against single, determinism, wind through Eq 5."""

from __future__ import annotations

import numpy as np
import pytest

from heli_sitl.model import state as S
from heli_sitl.model.integrate import rk4_step, simulate, simulate_batch, step_batch
from heli_sitl.model.params import INDEX
from heli_sitl.model.trim import trim


def _inputs(t0, n, dt):
    t = t0 + np.arange(n) * dt
    U = np.tile(t0 * 0 + np.array([0.0, 0.0, 0.0, 0.0]), (n, 1))
    U[:, 0] = 0.02 * np.sin(3 * t)
    U[:, 1] = 0.02 * np.cos(2 * t)
    U[:, 3] = 0.05 * np.sin(t)
    return U


def test_rk4_is_fourth_order(helion, hover_trim):
    x0 = hover_trim.x.copy()
    x0[S.P] = 0.3
    x0[S.U] = 2.0
    e = S.ext_neutral()
    u = hover_trim.u
    T = 0.2

    def run(h):
        x = x0.copy()
        for _ in range(round(T / h)):
            x = rk4_step(x, u, helion.p, e, h)
        return x

    ref = run(0.0005)
    err1 = np.linalg.norm(run(0.004) - ref)
    err2 = np.linalg.norm(run(0.002) - ref)
    assert err1 / err2 == pytest.approx(16.0, rel=0.25)


def test_trim_stays_put(helion):
    t = trim(helion, u=6.0)
    U = np.tile(t.u, (250, 1))
    X, OUT = simulate(t.x, U, helion.p, S.ext_neutral(), 0.004, 2)
    drift = X[-1] - X[0]
    drift[[S.X_N, S.Y_N, S.Z_N]] = 0.0
    assert np.max(np.abs(drift)) < 1e-6
    assert OUT[0, S.O_T_MR] == pytest.approx(t.outputs["T_mr"])


def test_batch_equals_single(helion, hover_trim):
    B, n, dt = 6, 200, 0.01
    rng = np.random.default_rng(1)
    X0 = np.tile(hover_trim.x, (B, 1))
    X0[:, S.U] += rng.normal(0, 1, B)
    X0[:, S.P] += rng.normal(0, 0.1, B)
    U = np.stack([np.tile(hover_trim.u, (n, 1)) + _inputs(0.0, n, dt) * (b + 1) / B for b in range(B)])
    P = np.tile(helion.p, (B, 1))
    P[:, INDEX["m"]] *= np.linspace(0.9, 1.1, B)
    E = np.tile(S.ext_neutral(), (B, 1))
    E[:, S.WIND_N] = np.linspace(-2, 2, B)
    Xb = simulate_batch(X0, U, P, E, dt, 3)
    for b in range(B):
        Xs, _ = simulate(X0[b], U[b], P[b], E[b], dt, 3)
        assert np.array_equal(Xb[b], Xs)
    # step_batch with constant inputs agrees with simulate too
    Xn = step_batch(X0, U[:, 0, :], helion.p[None, :], E, dt / 3, 3 * 10)
    for b in range(B):
        Xs, _ = simulate(X0[b], np.tile(U[b, 0], (10, 1)), helion.p, E[b], dt, 3)
        assert np.allclose(Xn[b], Xs[-1], rtol=0, atol=1e-12)


def test_same_inputs_same_trajectory(helion, hover_trim):
    U = np.tile(hover_trim.u, (300, 1)) + _inputs(0.0, 300, 0.004)
    X1, _ = simulate(hover_trim.x, U, helion.p, S.ext_neutral(), 0.004, 2)
    X2, _ = simulate(hover_trim.x, U, helion.p, S.ext_neutral(), 0.004, 2)
    assert np.array_equal(X1, X2)


def test_steady_wind_equals_moving_through_still_air(helion):
    # Eq 5: only V_a enters the aerodynamics, so hovering in a 5 m/s head wind is the 5 m/s trim
    t = trim(helion, u=5.0)
    x = t.x.copy()
    e = S.ext_neutral()
    vn, ve, vd = (float(c) for c in np.array([x[S.U], x[S.V], x[S.W]]))
    from heli_sitl.model.frames import body_to_ned

    wn, we, wd = body_to_ned(vn, ve, vd, x[S.PHI], x[S.THETA], x[S.PSI])
    e[S.WIND_N], e[S.WIND_E], e[S.WIND_D] = -wn, -we, -wd
    x_still = x.copy()
    x_still[[S.U, S.V, S.W]] = 0.0
    from heli_sitl.model import dynamics

    d_wind = dynamics.f(x_still, t.u, helion.p, e)
    assert np.max(np.abs(d_wind[[S.U, S.V, S.W, S.P, S.Q, S.R, S.A_S, S.B_S]])) < 1e-9


def test_clipped_inputs(helion, hover_trim):
    from heli_sitl.model import dynamics

    u_big = hover_trim.u.copy()
    u_big[0] = 7.0
    u_one = hover_trim.u.copy()
    u_one[0] = 1.0
    f_big = dynamics.f(hover_trim.x, u_big, helion.p)
    assert np.array_equal(f_big, dynamics.f(hover_trim.x, u_one, helion.p))
