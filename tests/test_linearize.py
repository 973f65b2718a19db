"""Linearization: the paper's X_u and Z_w, and the nonlinear response against the linear one."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.linalg import expm

from heli_sitl.model import state as S
from heli_sitl.model.integrate import simulate
from heli_sitl.model.linearize import linearize
from heli_sitl.model.trim import trim

# section 'Fine-tuning', last paragraph: body-frame u = 0, 6, 12 m/s
PAPER_X_U = {0.0: -0.0335, 6.0: -0.0812, 12.0: -0.1620}
PAPER_Z_W = {0.0: -0.7374, 6.0: -1.1174, 12.0: -1.5439}


@pytest.mark.parametrize("u", [0.0, 6.0, 12.0])
def test_speed_damping_derivatives_match_paper(helion, u):
    d = linearize(trim(helion, u=u), helion.p).derivatives()
    assert d["X_u"] == pytest.approx(PAPER_X_U[u], rel=0.02)
    # Z_w at 6 m/s is within 3.2 %: the recursion started from hover inflow (see docs/model.md)
    assert d["Z_w"] == pytest.approx(PAPER_Z_W[u], rel=0.035)


def test_z_w_with_recursion_from_own_trim(helion):
    t = trim(helion, u=6.0)
    v2 = helion.with_values(v_i_mr_0=t.outputs["v_i_mr"], v_i_tr_0=t.outputs["v_i_tr"])
    d = linearize(trim(v2, u=6.0), v2.p).derivatives()
    assert d["Z_w"] == pytest.approx(PAPER_Z_W[6.0], rel=0.005)


def test_hover_x_u_is_fuselage_drag(helion, hover_trim):
    # Eq 30 below |u_a| = v_i: X_u = -(rho/2) S_fx v_i / m
    v_i = hover_trim.outputs["v_i_mr"]
    expected = -helion["rho"] / 2 * helion["S_fx"] * v_i / helion["m"]
    d = linearize(hover_trim, helion.p).derivatives()
    assert d["X_u"] == pytest.approx(expected, rel=0.01)


def test_full_model_hover_modes_near_paper(helion, hover_trim):
    ev = linearize(hover_trim, helion.p).eigenvalues
    osc = sorted((z for z in ev if z.imag > 1.0), key=lambda z: -z.imag)
    assert len(osc) == 2
    for z, (re, im) in zip(osc, [(-1.64, 23.89), (-1.70, 16.34)], strict=True):
        assert z.real == pytest.approx(re, abs=0.15)
        assert z.imag == pytest.approx(im, rel=0.02)


@pytest.mark.parametrize("u", [0.0, 8.0])
def test_nonlinear_small_input_response_matches_linear(helion, u):
    t = trim(helion, u=u)
    lin = linearize(t, helion.p)
    du = np.array([0.004, -0.003, 0.004, 0.002])
    dt, n = 0.01, 30  # 0.3 s: shorter than the unstable modes' growth
    X, _ = simulate(t.x, np.tile(t.u + du, (n, 1)), helion.p, S.ext_neutral(), dt, 5)
    # linear: dx(t) = int_0^t expm(A s) ds B du, by the augmented-matrix exponential
    M = np.zeros((S.N_STATES + 1, S.N_STATES + 1))
    M[: S.N_STATES, : S.N_STATES] = lin.A
    M[: S.N_STATES, S.N_STATES] = lin.B @ du
    dx_lin = expm(M * dt * n)[: S.N_STATES, S.N_STATES]
    dx_nl = X[-1] - t.x
    for name in ("u", "v", "w", "p", "q", "r", "phi", "theta", "a_s", "b_s"):
        i = S.STATE_NAMES.index(name)
        scale = max(np.max(np.abs(X[:, i] - t.x[i])), 1e-6)
        assert abs(dx_nl[i] - dx_lin[i]) < 0.05 * scale + 1e-6, name
