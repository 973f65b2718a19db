"""Proof of the mismatch diagnosis on recordings with concealed effects.

Each recording is a closed-loop flight of the model (LQR on the base model's hover linearization,
multisine excitation on all four inputs, seeded sensor noise and light turbulence) with one effect
switched on at a plausible magnitude; the diagnosis is given the base model. Every recording is
flown and diagnosed once per session.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from heli_sitl import cli
from heli_sitl.diagnose.flight import MANOEUVRES, PLAUSIBLE, FlightPlan, fly
from heli_sitl.diagnose.run import diagnose
from heli_sitl.effects import CATALOG, EffectSet
from heli_sitl.model.params import load_vehicle
from heli_sitl.recording import write_csv

PLAN = MANOEUVRES["light60"]

# effect -> (spec, main parameter, true value); magnitudes a real small helicopter could have
CASES = {
    name: ([{"name": name, **vals}], CATALOG[name].main, vals[CATALOG[name].main])
    for name, vals in PLAUSIBLE.items()
}


@pytest.fixture(scope="session")
def vehicle():
    return load_vehicle()


@pytest.fixture(scope="session")
def diagnosed(vehicle):
    """name -> Diagnosis, flown and diagnosed on first use."""
    cache: dict = {}

    def get(name: str):
        if name not in cache:
            if name == "clean":
                rec = fly(vehicle, EffectSet(), PLAN, seed=11)
            elif name == "mass":
                rec = fly(vehicle.with_values(m=11.0), EffectSet(), PLAN, seed=12)
            elif name == "two":
                spec = CASES["actuator_delay"][0] + CASES["ground_effect"][0]
                rec = fly(vehicle, EffectSet.from_spec(spec), PLAN, seed=13)
            else:
                rec = fly(
                    vehicle, EffectSet.from_spec(CASES[name][0]), PLAN, seed=20 + list(CASES).index(name)
                )
            cache[name] = diagnose(rec, vehicle)
        return cache[name]

    return get


# each case flies and diagnoses its own recording: in a test worker of their own, beside the rest of
# the module (tests/conftest.py)
@pytest.mark.xdist_group("test_diagnose concealed effects")
@pytest.mark.parametrize("name", list(CASES))
def test_concealed_effect_is_named_first_fitted_and_improves(diagnosed, name):
    _spec, main, truth = CASES[name]
    d = diagnosed(name)
    out = d.as_json()
    assert out["verdict"] == "missing physics found"
    # the true effect and nothing else: a second, spurious effect would be invented physics; the
    # fitted model holds it alone (a nuisance fitted with it, such as a mean gust, stays out)
    assert [e["name"] for e in out["effects"]] == [name]
    assert d.final.effects.names == (name,)
    first = out["effects"][0]
    if name == "wind":  # the main quantity is the horizontal wind vector
        est = np.array(
            [first["parameters"].get("wind_n_m_s", 0.0), first["parameters"].get("wind_e_m_s", 0.0)]
        )
        assert np.linalg.norm(est - np.array([2.5, -1.5])) <= 0.25 * math.hypot(2.5, -1.5)
    else:
        assert first["parameters"][main] == pytest.approx(truth, rel=0.25)
        assert first["uncertainty"][main] > 0
    assert first["held_out_improvement"] >= 0.30
    assert out["mismatch"], "the mismatch must be located"


# other magnitudes and manoeuvres than CASES (bench/bench_diagnose_campaign.py measures more): twice
# the sensor bias in the same flight, and twice the delay (80 ms; the faster flight of PLAN loses
# the helicopter with it) in a 120-s slower, lower flight with weaker excitation
SLOW = MANOEUVRES["slow120"]
STRONGER = {
    "sensor_bias": (PLAN, 2.0, 50),
    "actuator_delay": (SLOW, 2.0, 51),
}


@pytest.mark.parametrize("name", list(STRONGER))
def test_twice_the_effect_in_another_flight_is_named_alone_and_fitted(vehicle, name):
    plan, k, seed = STRONGER[name]
    spec, main, truth = CASES[name]
    strong = [{key: (v * k if key != "name" else v) for key, v in spec[0].items()}]
    out = diagnose(fly(vehicle, EffectSet.from_spec(strong), plan, seed=seed), vehicle).as_json()
    assert [e["name"] for e in out["effects"]] == [name]
    first = out["effects"][0]
    assert first["parameters"][main] == pytest.approx(k * truth, rel=0.25)
    assert first["held_out_improvement"] >= 0.30


def test_clean_recording_gives_no_missing_physics(diagnosed):
    out = diagnosed("clean").as_json()
    assert out["verdict"] == "no missing physics found"
    assert out["effects"] == [] and out["mismatch"] == []


def test_wrong_mass_is_a_parameter_not_an_effect(diagnosed):
    out = diagnosed("mass").as_json()
    assert [e["name"] for e in out["effects"]] == ["parameter:m"]
    assert out["effects"][0]["parameters"]["m"] == pytest.approx(11.0, rel=0.05)


def test_two_effects_together_are_both_found(diagnosed):
    out = diagnosed("two").as_json()
    names = [e["name"] for e in out["effects"]]
    assert sorted(names) == ["actuator_delay", "ground_effect"], names  # both, and nothing else
    fit = {e["name"]: e["parameters"] for e in out["effects"]}
    assert fit["actuator_delay"]["delta_lon_s"] == pytest.approx(0.04, rel=0.25)
    assert fit["ground_effect"]["k_ge"] == pytest.approx(1.0, rel=0.25)


def test_json_layout_is_the_documented_one(diagnosed):
    out = diagnosed("actuator_delay").as_json()
    assert list(out) == ["verdict", "mismatch", "effects", "fit", "recorded", "not_judged", "evidence"]
    assert out["evidence"] == {"parameters_out_of_range": [], "replay_worse": []}
    assert out["recorded"]["missing"] == [] and out["not_judged"] == []
    m = out["mismatch"][0]
    assert list(m) == ["axis", "channels", "regime", "windows_s", "band_rad_s"]
    assert list(out["effects"][0]) == ["name", "parameters", "uncertainty", "held_out_improvement"]
    assert set(out["fit"]) == {"before", "after"}
    before, after = out["fit"]["before"]["rms"], out["fit"]["after"]["rms"]
    assert set(before) == set(after) >= {"u", "q"}
    assert after["q"] < 0.5 * before["q"]  # held-out replays follow the recording much better
    json.dumps(out)


@pytest.mark.parametrize("name", ["actuator_delay", "two"])
def test_delay_shows_as_phase_growing_with_frequency(diagnosed, name):
    """The frequency-domain locator measures the delay itself: the phase slope of the recorded
    direct input path against the model's, over the coherent band, in the roll and pitch axes
    (lateral and longitudinal cyclic, both delayed by 40 ms in these recordings)."""
    d = diagnosed(name)
    delays = {a.axis: a.phase_delay_s for a in d.location.axes if a.axis in ("roll", "pitch")}
    assert set(delays) == {"roll", "pitch"}, delays
    for axis, tau in delays.items():
        assert tau is not None and tau == pytest.approx(0.04, rel=0.15), (axis, tau)


def test_no_delay_is_measured_where_there_is_none(diagnosed):
    """Effects that are no delay leave the phase of the direct input path flat."""
    for name in ("flapback", "cg_offset", "inertia_product"):
        for a in diagnosed(name).location.axes:
            assert a.phase_delay_s is None or a.phase_delay_s < 0.015, (name, a.axis, a.phase_delay_s)


def test_cli_report_and_fitted_vehicle(tmp_path, vehicle, capsys):
    rec = fly(vehicle, EffectSet.from_spec(CASES["servo_lag"][0]), PLAN, seed=40)
    path = tmp_path / "flight.csv"
    write_csv(rec, path)
    out_toml = tmp_path / "fitted.toml"
    code = cli.main(
        [
            "diagnose",
            str(path),
            "--json",
            "--quiet",
            "--report",
            str(tmp_path / "rep"),
            "--write-vehicle",
            str(out_toml),
        ]
    )
    assert code == 0
    res = json.loads(capsys.readouterr().out)
    assert res["effects"][0]["name"] == "servo_lag"
    html = (tmp_path / "rep" / "index.html").read_text()
    for img in ("replays.png", "equation_error.png", "frequency.png", "regimes.png"):
        assert img in html and (tmp_path / "rep" / img).stat().st_size > 1000
    fitted = EffectSet.from_vehicle_file(out_toml)
    assert fitted.names[0] == "servo_lag"
    lag = fitted.effects[0].values
    assert lag["tau_lon_s"] == pytest.approx(res["effects"][0]["parameters"]["tau_lon_s"])
    # the fitted model explains the recording: diagnosed against it, nothing is missing any more
    again = diagnose(rec, load_vehicle(out_toml), fitted)
    assert again.as_json()["verdict"] == "no missing physics found"


GOOD_HEADER = "time_s,delta_lat,delta_lon,delta_col,delta_ped,x_n,y_n,z_n,u,v,w,p,q,r,phi,theta,psi,a_s,b_s"


def _rows(n: int, dt: float = 0.01, angle: float = 0.01) -> list[str]:
    return [f"{k * dt:.3f}" + ",0" * 4 + ",0,0,-5" + ",0" * 6 + f",{angle},0,0,0,0" for k in range(n)]


@pytest.mark.parametrize(
    ("lines", "words"),
    [
        ([], "empty"),
        (["time_s,delta_lat,x_n", "0,0,0"], "missing required column"),
        ([GOOD_HEADER, *_rows(3), "0.030,0,0,0,nan" + ",0" * 14], "line 5, column 'delta_ped'"),
        ([GOOD_HEADER, *_rows(5)[::-1]], "time not increasing"),
        ([GOOD_HEADER, *_rows(2000)[:1000], *_rows(2000)[1500:]], "gap"),
        ([GOOD_HEADER, *_rows(300)], "too short"),
        ([GOOD_HEADER, *_rows(2000, angle=20.0)], "degrees"),
    ],
)
def test_bad_recordings_exit_2_with_one_line(tmp_path, capsys, lines, words):
    path = tmp_path / "bad.csv"
    path.write_text("\n".join(lines) + ("\n" if lines else ""), encoding="utf-8")
    assert cli.main(["diagnose", str(path), "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and words in err[0], err


def test_recording_too_short_for_the_windows_is_refused(tmp_path, capsys):
    path = tmp_path / "short.csv"
    path.write_text("\n".join([GOOD_HEADER, *_rows(1101)]) + "\n", encoding="utf-8")  # 11 s of hover
    assert cli.main(["diagnose", str(path), "--quiet"]) == 2
    assert "too short to judge" in capsys.readouterr().err


def test_missing_tlog_is_one_line(tmp_path, capsys):
    assert cli.main(["diagnose", str(tmp_path / "none.tlog"), "--states", "truth", "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "no such file" in err[0]


def test_recording_without_flapping_angles_is_still_diagnosed(vehicle):
    """Telemetry logs carry no TPP angles: they are filtered along the recording instead."""
    spec = CASES["actuator_delay"][0]
    rec = fly(vehicle, EffectSet.from_spec(spec), PLAN, seed=41)
    rec.states[:, 12:14] = np.nan
    out = diagnose(rec, vehicle).as_json()
    assert out["effects"][0]["name"] == "actuator_delay"
    assert out["effects"][0]["parameters"]["delta_lon_s"] == pytest.approx(0.04, rel=0.25)


def test_windows_on_the_ground_or_with_the_rotor_stopped_are_left_out(vehicle):
    from heli_sitl.diagnose.core import prepare

    rec = fly(vehicle, EffectSet(), FlightPlan(duration_s=20.0, turbulence_m_s=0.1), seed=42)
    n = len(rec)
    h_ground = float(np.min(-rec.states[:, 2])) - 0.1
    rec.states[: n // 4, 2] = -h_ground  # the first quarter resting on the skids
    rec.extra["rotor_run"] = np.ones(n)
    rec.extra["rotor_run"][-n // 4 :] = 0.0  # the last quarter with the rotor stopped
    prep = prepare(rec)
    starts = np.array([rec.time[i0] for i0, _ in prep.windows])
    ends = np.array([rec.time[i1 - 1] for _, i1 in prep.windows])
    assert starts.min() >= rec.time[n // 4] - 1.0
    assert ends.max() <= rec.time[-n // 4] + 1.0
    assert len(prep.windows) >= 8
