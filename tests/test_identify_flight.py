"""Step 4: frequency-domain identification of Eqs 51-52 from closed-loop hover sweeps on HeLion.

The sweeps are flown on the nonlinear model with a stabilizing pilot loop, gyro noise and light
turbulence, written in the recording format and read back. Oracles: Table 5 and the eigenvalues the
paper reports; the coupling terms the vehicle file implies through Eqs 40-44 (hover_model.from_vehicle).
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from heli_sitl.identify import flight, sweeps
from heli_sitl.logs.csv import read_csv
from heli_sitl.model import hover_model as hm
from heli_sitl.recording import Recording, write_csv

CLI = [sys.executable, "-c", "import sys; from heli_sitl.cli import main; sys.exit(main())"]

TABLE5 = {"L_bs": 583.50, "M_as": 265.30, "tau_e": 0.299}
PAPER_EIG = (complex(-1.64, 23.89), complex(-1.70, 16.34))


@pytest.fixture(scope="session")
def helion_sweeps(helion, tmp_path_factory):
    d = tmp_path_factory.mktemp("helion_sweeps")
    paths = []
    for ch, seed in (("delta_lat", 11), ("delta_lon", 12)):
        rec = sweeps.fly(helion, sweeps.sweep_plan(ch, seed=seed))
        p = d / f"{ch}.csv"
        write_csv(rec, p)
        paths.append(p)
    return paths


@pytest.fixture(scope="session")
def helion_fit(helion, helion_sweeps):
    recs = [read_csv(p) for p in helion_sweeps]
    link = flight.Linkage(helion["A_lon"], helion["B_lat"], helion["C_lon"], helion["D_lat"], helion["K_sb"])
    return flight.identify_hover(recs, link)


def test_sweep_flight_is_closed_loop_noisy_and_turbulent(helion, helion_sweeps):
    rec = read_csv(helion_sweeps[0])
    assert rec.sample_period == pytest.approx(0.01)
    assert rec.time[-1] >= 90.0
    # the pilot works the other axis too, and the attitude stays near hover
    assert np.std(rec.column("delta_lon")) > 1e-4
    assert np.max(np.abs(rec.column("phi"))) < 0.5
    # same seed, same flight; another seed, another flight
    a = sweeps.fly(helion, sweeps.sweep_plan("delta_lat", duration_s=10.0, seed=3))
    b = sweeps.fly(helion, sweeps.sweep_plan("delta_lat", duration_s=10.0, seed=3))
    c = sweeps.fly(helion, sweeps.sweep_plan("delta_lat", duration_s=10.0, seed=4))
    assert np.array_equal(a.states, b.states)
    assert not np.array_equal(a.states, c.states)


def test_identified_parameters_match_table5(helion_fit):
    f = helion_fit
    for k, v in TABLE5.items():
        assert f.values[k] == pytest.approx(v, rel=0.05), k
    assert f.J_ave < 100.0
    for k in flight.PARAM_NAMES:
        assert f.cr_percent[k] < 20.0, k
        assert f.insensitivity_percent[k] < 10.0, k


def test_coupling_terms_match_the_vehicle_file(helion, helion_fit):
    pred = hm.from_vehicle(helion)  # Eqs 40-44 with the vehicle's A_bs, B_as: 1.85 and 2.04
    assert helion_fit.values["A_bs_c"] == pytest.approx(pred.A_bs_c, rel=0.10)
    assert helion_fit.values["B_as_c"] == pytest.approx(pred.B_as_c, rel=0.10)


def test_eigenvalues_near_the_paper(helion_fit):
    ev = [complex(m["re"], m["im"]) for m in helion_fit.modes if m["im"] > 0]
    assert len(ev) == 2
    for want in PAPER_EIG:
        got = min(ev, key=lambda z: abs(z - want))
        assert abs(got.imag - want.imag) < 0.03 * want.imag
        assert abs(got.real - want.real) < 0.3
    zetas = sorted(m["zeta"] for m in helion_fit.modes)
    assert zetas[0] == pytest.approx(0.07, abs=0.015)  # roll mode
    assert zetas[-1] == pytest.approx(0.10, abs=0.02)  # pitch mode


def test_eq56_and_k_beta(helion, helion_fit):
    c = flight.inertia_check(helion_fit, helion["J_xx"], helion["J_yy"])
    assert abs(c["difference_percent"]) < 3.0  # the paper finds 0.6 %
    kb = flight.spring_constant(
        helion_fit, helion["m"], helion["g"], helion["H_mr"], helion["J_xx"], helion["J_yy"]
    )
    assert kb["K_beta"] == pytest.approx(114.05, rel=0.05)


def test_cost_is_the_paper_expression(helion, helion_fit):
    # with 20 points the 20/n_omega factor is 1: J = sum W_gamma [dmag^2 + 0.01745 dphase^2]
    d = helion_fit.responses[0]
    theta = np.array([helion_fit.values[k] for k in flight.PARAM_NAMES])
    Hc = hm.frequency_response(helion_fit.hover, d.fit.omega)[:, 0, 0]
    dmag = 20 * np.log10(np.abs(Hc)) - 20 * np.log10(np.abs(d.fit.H))
    dph = np.degrees(np.angle(Hc / d.fit.H))
    W = 2.4964 * (1 - np.exp(-d.fit.coherence)) ** 2
    J = float(np.sum(W * (dmag**2 + 0.01745 * dph**2))) * 20 / d.fit.omega.size
    assert flight.cost(
        theta,
        helion_fit.responses,
        flight.Linkage(helion["A_lon"], helion["B_lat"], helion["C_lon"], helion["D_lat"]),
    )[d.name] == pytest.approx(J, rel=1e-9)
    assert all(0.6 <= g for r in helion_fit.responses for g in r.fit.coherence)


def test_sweep_without_coherence_is_a_clear_error(helion, helion_sweeps):
    # the sweep's inputs with the rates of another flight (logs paired wrongly): no relation at all
    other = sweeps.fly(helion, sweeps.FlightPlan(duration_s=95.0, conditions=sweeps.Conditions(seed=9)))
    recs = []
    for p in helion_sweeps:
        rec = read_csv(p)
        n = min(len(rec), len(other))
        states = rec.states[:n].copy()
        for name in ("p", "q"):
            states[:, _col(name)] = other.column(name)[:n]
        recs.append(Recording(rec.time[:n], rec.inputs[:n], states))
    link = flight.Linkage(helion["A_lon"], helion["B_lat"], helion["C_lon"], helion["D_lat"])
    with pytest.raises(flight.IdentificationError, match=r"p/delta_lat: coherence below 0.6"):
        flight.identify_hover(recs, link)


def _col(name: str) -> int:
    from heli_sitl.recording import STATE_COLUMNS

    return STATE_COLUMNS.index(name)


def test_low_coherence_band_is_named_with_its_reason(helion):
    # sweeps that stop at 6 rad/s leave the rotor-fuselage modes without excitation
    recs = [
        sweeps.fly(helion, sweeps.sweep_plan(ch, duration_s=60.0, omega_max=6.0, seed=s))
        for ch, s in (("delta_lat", 1), ("delta_lon", 2))
    ]
    miso = flight.hover_responses(recs)
    bands = flight.low_coherence_bands("p/delta_lat", miso.pair(0, 0))
    assert bands, "expected a low-coherence band above the sweep"
    top = bands[-1]
    assert top.omega_lo > 6.0
    assert top.omega_hi > 50.0
    msg = top.message(0.6)
    assert f"from {top.omega_lo:.3g} to {top.omega_hi:.3g} rad/s" in msg
    assert "the sweep does not cover this band" in msg


def test_pirouette_gives_k_a(helion):
    rec = sweeps.fly(helion, sweeps.pirouette_plan(value=0.2, duration_s=15.0, seed=2))
    fit = flight.pirouette_gain(rec)
    assert fit.value == pytest.approx(-3.85, rel=0.01)
    hover = sweeps.fly(helion, sweeps.FlightPlan(duration_s=5.0))
    with pytest.raises(flight.IdentificationError, match="no pirouette"):
        flight.pirouette_gain(hover)


def test_cli_sweep_json(helion_sweeps):
    cmd = [*CLI, "identify", "--sweep", *map(str, helion_sweeps), "--json"]
    out = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    data = json.loads(out.stdout)
    for k, v in TABLE5.items():
        p = data["parameters"][k]
        assert p["value"] == pytest.approx(v, rel=0.05)
        assert p["cr_bound_percent"] < 20 and p["insensitivity_percent"] < 10
    assert set(data["parameters"]) == set(flight.PARAM_NAMES)
    assert data["J_ave"] < 100
    assert len(data["eigenvalues"]) == 4


def _identify_json(capsys, paths) -> dict:
    from heli_sitl import cli

    assert cli.main(["identify", "--sweep", *map(str, paths), "--json"]) == 0
    return json.loads(capsys.readouterr().out)


def test_step4_on_the_sweeps_as_px4_ulogs_and_as_the_documented_20_columns(helion_sweeps, tmp_path, capsys):
    """The same sweeps written as PX4 ULogs (topics at their own stamps, estimator-like attitude,
    the setpoints PX4 logs) and as the documented 20-column CSV (no a_s, b_s): step 4 gives the
    CSV's L_bs, M_as and tau_e within 2 %."""
    sys.path.insert(0, str(Path(__file__).parent))
    from _flightlogs import flight_from_recording, write_px4_ulog

    csv = _identify_json(capsys, helion_sweeps)["parameters"]
    ulogs, doc20 = [], []
    for p in helion_sweeps:
        rec = read_csv(p)
        fl = flight_from_recording(rec)
        u = tmp_path / f"{p.stem}.ulg"
        write_px4_ulog(fl, u, seed=5, landed=np.zeros(len(rec), dtype=bool))
        ulogs.append(u)
        lines = p.read_text().splitlines()
        keep = [i for i, h in enumerate(lines[0].split(",")) if h not in ("a_s", "b_s")]
        c = tmp_path / f"{p.stem}_20.csv"
        c.write_text("\n".join(",".join(ln.split(",")[i] for i in keep) for ln in lines) + "\n")
        doc20.append(c)
    for paths in (ulogs, doc20):
        got = _identify_json(capsys, paths)["parameters"]
        for k in ("L_bs", "M_as", "tau_e"):
            assert got[k]["value"] == pytest.approx(csv[k]["value"], rel=0.02), (paths[0].suffix, k)


def test_cli_errors_are_one_line(tmp_path):
    bad = tmp_path / "bad.csv"
    bad.write_text("time_s,delta_lat\n0,0\n")
    for args in (
        ["identify"],
        ["identify", "--sweep", str(bad)],
        ["identify", "--sweep", str(tmp_path / "no.csv")],
    ):
        out = subprocess.run([*CLI, *args], capture_output=True, text=True, timeout=60)
        assert out.returncode == 2
        assert "Traceback" not in out.stderr
        assert len(out.stderr.strip().splitlines()) == 1


def test_both_sweeps_in_one_recording(helion, helion_sweeps):
    a, b = (read_csv(p) for p in helion_sweeps)
    t = np.concatenate([a.time, b.time + a.time[-1] + a.sample_period])
    one = Recording(t, np.vstack([a.inputs, b.inputs]), np.vstack([a.states, b.states]))
    link = flight.Linkage(helion["A_lon"], helion["B_lat"], helion["C_lon"], helion["D_lat"], helion["K_sb"])
    f = flight.identify_hover([one], link)
    for k, v in TABLE5.items():
        assert f.values[k] == pytest.approx(v, rel=0.05), k
    assert f.J_ave < 100
