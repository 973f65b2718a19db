"""Hover trim and fine-tuning against the paper's printed results (section 'Fine-tuning')."""

from __future__ import annotations

import numpy as np
import pytest

from heli_sitl.model import dynamics
from heli_sitl.model import state as S
from heli_sitl.model.trim import TrimError, fine_tune, trim

# the paper's hover trim: phi, theta, a_s, b_s [rad]; T_mr, T_tr [N]; v_i_mr, v_i_tr [m/s]
PAPER_ANGLES = {"phi": 0.039, "theta": 0.001, "a_s": -0.001, "b_s": 0.005}
PAPER_ROTOR = {"T_mr": 96.766, "T_tr": 4.188, "v_i_mr": 4.90, "v_i_tr": 5.62}


def test_hover_trim_reproduces_paper(hover_trim):
    d = hover_trim.as_dict()
    for name, value in PAPER_ANGLES.items():
        assert d[name] == pytest.approx(value, abs=0.003), name
    for name, value in PAPER_ROTOR.items():
        assert d[name] == pytest.approx(value, rel=0.015), name
    assert d["delta_col"] == pytest.approx(-0.1746, abs=0.002)
    assert d["delta_ped"] == 0.0


def test_hover_thrust_from_force_balance(hover_trim, helion):
    # independent derivation: T cos(a_s) cos(b_s) = m g cos(phi) cos(theta) + downloads of the
    # fuselage (Eq 32) and the stalled horizontal stabilizer (Eq 37), with v_i = sqrt(T / 2 rho A)
    rho, m, g = helion["rho"], helion["m"], helion["g"]
    A = np.pi * helion["R_mr"] ** 2
    T = m * g
    for _ in range(50):
        v_i = np.sqrt(T / (2 * rho * A))
        download = rho / 2 * (helion["S_fz"] + helion["S_hf"]) * v_i**2
        T = (m * g * np.cos(0.039) + download) / np.cos(0.005)
    assert hover_trim.outputs["T_mr"] == pytest.approx(T, rel=1e-3)


def test_fine_tune_recovers_lift_slopes(helion):
    # start the solve far from the answer: the paper's wind-tunnel values 5.73 and 2.08
    start = helion.with_values(C_la_mr=5.73, C_la_tr=2.08)
    ft = fine_tune(start, delta_col=-0.1746, delta_ped=0.0)
    assert ft.values["C_la_mr"] == pytest.approx(5.52, abs=0.02)
    assert ft.values["C_la_tr"] == pytest.approx(2.82, abs=0.02)
    assert ft.values["T_mr"] == pytest.approx(96.766, rel=0.015)
    assert ft.values["v_i_tr"] == pytest.approx(5.62, rel=0.015)


@pytest.mark.parametrize(
    "cond",
    [dict(u=0.0), dict(u=6.0), dict(u=12.0), dict(u=14.0), dict(v=7.0), dict(v=-5.0),
     dict(climb=2.0), dict(climb=-1.0), dict(u=5.0, v=2.0, climb=1.0)],
)  # fmt: skip
def test_derivative_is_zero_at_every_trim(helion, cond):
    t = trim(helion, **cond)
    x_dot = dynamics.f(t.x, t.u, helion.p)
    balanced = [S.U, S.V, S.W, S.P, S.Q, S.R, S.PHI, S.THETA, S.PSI, S.A_S, S.B_S, S.DELTA_PED_INT]
    assert np.max(np.abs(x_dot[balanced])) < 1e-9
    assert -x_dot[S.Z_N] == pytest.approx(cond.get("climb", 0.0), abs=1e-9)


def test_forward_trim_tilts_nose_down_and_lowers_power(helion):
    # momentum theory: forward speed reduces induced velocity; the disk tilts forward
    hover, fwd = trim(helion), trim(helion, u=8.0)
    assert fwd.x[S.THETA] < hover.x[S.THETA] - 0.01
    assert fwd.outputs["v_i_mr"] < hover.outputs["v_i_mr"]
    assert fwd.outputs["P_mr"] < hover.outputs["P_mr"]


def test_impossible_trim_is_reported(helion):
    with pytest.raises(TrimError, match="no trim"):
        trim(helion, u=80.0)
