"""All five steps: synthetic measurements of a known vehicle in, its vehicle file out (round trips).

Truth: heli_sitl/vehicles/helion.toml (the paper's values) and tests/data/trainer600.toml (a
deliberately different helicopter). The measurements are what the five steps would record on each
(with seeded noise); the sweeps and the pirouette are flown on the nonlinear model.
"""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import pytest

from heli_sitl.identify import pipeline, synthetic
from heli_sitl.identify.measurements import MeasurementError
from heli_sitl.model import hover_model as hm
from heli_sitl.model.params import load_vehicle

TRAINER = Path(__file__).parent / "data" / "trainer600.toml"
CLI = [sys.executable, "-c", "import sys; from heli_sitl.cli import main; sys.exit(main())"]

# relative tolerance per step: measured (1, 2) within the synthetic measurement noise, flight-test
# and fine-tuned values within what sweeps with noise and turbulence allow
TOL = {1: 1e-9, 2: 0.03, 3: 1e-9, 4: 0.04, 5: 0.08, 0: 1e-9}
LOOSE = {"theta_col_0": 0.04, "C_la_mr": 0.05, "v_i_tr_0": 0.01, "v_i_mr_0": 0.01}


@pytest.fixture(scope="session")
def helion_steps(helion, tmp_path_factory):
    return synthetic.write_measurements(helion, tmp_path_factory.mktemp("helion_steps"), seed=1)


@pytest.fixture(scope="session")
def trainer_steps(tmp_path_factory):
    return synthetic.write_measurements(
        load_vehicle(TRAINER), tmp_path_factory.mktemp("trainer_steps"), seed=5
    )


def _check_recovery(result, truth):
    bad = []
    for name, d in result.params.items():
        tol = LOOSE.get(name, TOL[d.step])
        want = truth[name]
        if abs(d.value - want) > tol * max(abs(want), 1e-12) + (1e-12 if want == 0 else 0.0):
            bad.append(f"{name}: {d.value:.5g} vs {want:.5g} (step {d.step})")
    assert not bad, bad


def test_helion_five_steps_recover_the_paper_values(helion, helion_steps):
    res = pipeline.run(helion_steps)
    _check_recovery(res, helion)
    # every model parameter is determined, each with its step
    assert set(res.vehicle.entries) == set(helion.entries)
    assert res.params["K_P"].step == 4 and res.params["C_la_sb"].step == 5
    # the paper's fine-tuned values: C_la_mr 5.52, C_la_tr 2.82
    assert res.params["C_la_mr"].value == pytest.approx(5.52, rel=0.03)
    assert res.params["C_la_tr"].value == pytest.approx(2.82, rel=0.03)
    # each fit reports its residual
    assert res.params["K_col"].stats["residual_rad"] > 0
    assert res.params["J_xx"].stats["residual_kg_m2"] > 0
    assert res.params["H_mr"].stats["residual_m"] > 0


def test_round_trip_of_a_different_helicopter(trainer_steps):
    truth = load_vehicle(TRAINER)
    res = pipeline.run(trainer_steps)
    _check_recovery(res, truth)
    # it really is another helicopter: its hover model differs from HeLion's by far more than the errors
    fit = res.hover_fit.values
    pred = hm.from_vehicle(truth)
    assert fit["tau_e"] == pytest.approx(pred.tau_e, rel=0.05)
    assert abs(fit["tau_e"] - 0.299) > 0.05
    assert fit["L_bs"] == pytest.approx(pred.L_bs, rel=0.05)
    assert res.hover_fit.J_ave < 100


def test_vehicle_file_written_by_the_cli_loads_and_flies(helion, helion_steps, tmp_path):
    out, rep = tmp_path / "id.toml", tmp_path / "report"
    args = ["identify", str(helion_steps), "--json", "--out", str(out), "--report", str(rep)]
    run = subprocess.run([*CLI, *args], capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stderr
    data = json.loads(run.stdout)
    assert data["parameters"]["K_beta"]["step"] == 4
    fd = data["frequency_domain"]
    assert fd["J_ave"] < 100
    assert fd["parameters"]["tau_e"]["value"] == pytest.approx(0.299, rel=0.05)
    v = load_vehicle(out)
    text = out.read_text()
    assert re.search(r'^C_la_mr = \{ value = [0-9.]+, unit = "1/rad", source = "step 5', text, re.M)
    hp = hm.from_vehicle(v)
    assert hp.L_bs == pytest.approx(hm.from_vehicle(helion).L_bs, rel=0.04)
    html = (rep / "index.html").read_text()
    assert "CR bound" in html and "Table 4" in html
    assert (rep / "p_over_delta_lat.png").stat().st_size > 10000
    assert (rep / "q_over_delta_lon.png").stat().st_size > 10000


def _edit(src: Path, dst: Path, old: str, new: str) -> Path:
    text = src.read_text()
    assert old in text
    dst.write_text(text.replace(old, new, 1))
    for f in src.parent.glob("*.csv"):
        (dst.parent / f.name).write_bytes(f.read_bytes())
    return dst


def test_negative_period_is_named(helion_steps, tmp_path):
    text = helion_steps.read_text()
    m = re.search(r"J_yy = \{ periods = \[([0-9.]+)", text)
    bad = _edit(
        helion_steps, tmp_path / "steps.toml", m.group(0), m.group(0).replace(m.group(1), "-" + m.group(1))
    )
    with pytest.raises(MeasurementError, match="period must be positive"):
        pipeline.run(bad)
    run = subprocess.run([*CLI, "identify", str(bad), "--json"], capture_output=True, text=True, timeout=120)
    assert run.returncode == 2 and "period must be positive" in run.stderr
    assert "Traceback" not in run.stderr and len(run.stderr.strip().splitlines()) == 1


def test_two_point_pitch_curve_is_named(helion_steps, tmp_path):
    text = helion_steps.read_text()
    m = re.search(r"\[ground.collective_pitch\]\ndelta_col = \[.*\]\ntheta_col = \[.*\]", text)
    two = "[ground.collective_pitch]\ndelta_col = [0.0, 0.5]\ntheta_col = [0.075, -0.0075]"
    bad = _edit(helion_steps, tmp_path / "steps.toml", m.group(0), two)
    with pytest.raises(
        MeasurementError, match=r"ground.collective_pitch: 2 point\(s\); a pitch curve needs at least 3"
    ):
        pipeline.run(bad)


def test_missing_step_table_is_named(tmp_path):
    p = tmp_path / "steps.toml"
    p.write_text("format = 1\n[direct]\nm = 1.0\n")
    with pytest.raises(MeasurementError, match=r"missing \[ground\]"):
        pipeline.run(p)


def test_unknown_key_is_named(helion_steps, tmp_path):
    bad = _edit(
        helion_steps, tmp_path / "steps.toml", "[fine_tuning]\n", "[fine_tuning]\ndelta_colective = 0.1\n"
    )
    with pytest.raises(MeasurementError, match=r"unknown key 'delta_colective' in \[fine_tuning\]"):
        pipeline.run(bad)
