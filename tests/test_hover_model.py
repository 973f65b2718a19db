"""The reduced hover model of Eq 51 against Table 5 and the paper's eigenvalues (Eqs 51-56)."""

from __future__ import annotations

import pytest

from heli_sitl.model import hover_model as hm


def test_table5_eigenvalues(helion):
    modes = hm.modes(hm.from_table5(helion))
    upper = sorted((m for m in modes if m["im"] > 0), key=lambda m: -m["im"])
    assert upper[0]["re"] == pytest.approx(-1.64, abs=0.01)
    assert upper[0]["im"] == pytest.approx(23.89, abs=0.01)
    assert upper[1]["re"] == pytest.approx(-1.70, abs=0.01)
    assert upper[1]["im"] == pytest.approx(16.34, abs=0.01)
    # damping ratios and natural frequencies printed in the paper
    assert upper[0]["zeta"] == pytest.approx(0.07, abs=0.005)
    assert upper[0]["wn"] == pytest.approx(23.94, abs=0.01)
    assert upper[1]["zeta"] == pytest.approx(0.10, abs=0.005)
    assert upper[1]["wn"] == pytest.approx(16.43, abs=0.01)


def test_eq56_ratio(helion):
    t5 = hm.from_table5(helion)
    assert t5.L_bs / t5.M_as == pytest.approx(2.199, abs=0.001)
    assert helion["J_yy"] / helion["J_xx"] == pytest.approx(2.185, abs=0.003)


def test_eq53_spring_derivatives_and_k_beta(helion):
    L_bs, M_as = hm.spring_derivatives(helion)
    assert L_bs == pytest.approx(583.50, rel=0.01)
    assert M_as == pytest.approx(265.30, rel=0.01)
    # K_beta solved from Eq 53 with Table 5, roll and pitch: the paper prints 114.76 and 113.33
    # (its inputs are rounded in print; 0.5 % covers that)
    mgh = helion["m"] * helion["g"] * helion["H_mr"]
    assert 583.50 * helion["J_xx"] - mgh == pytest.approx(114.76, rel=0.005)
    assert 265.30 * helion["J_yy"] - mgh == pytest.approx(113.33, rel=0.005)


def test_time_constants_from_eqs_40_to_44(helion):
    # fine-tuned C_la_mr and C_la_sb give tau_mr + tau_sb near Table 5's 0.299 s
    assert helion["tau_mr"] + helion["tau_sb"] == pytest.approx(0.299, rel=0.01)
    predicted = hm.modes(hm.from_vehicle(helion))
    assert max(m["im"] for m in predicted) == pytest.approx(23.89, rel=0.01)
