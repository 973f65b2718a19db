"""Campaign files: validation (one clear error, exit 2), expansion into runs, stable ids, the shipped specs.

No flight here: the files are read and expanded as `heli-sitl campaign SPEC --list` does.
"""

from __future__ import annotations

import math
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

from heli_sitl.effects import CATALOG
from heli_sitl.harness.campaign import spec as S
from heli_sitl.sim.environment import dryden_scales

ROOT = Path(__file__).resolve().parents[1]
MISSIONS = ROOT / "missions"


def write(tmp_path: Path, text: str, name: str = "c.toml") -> Path:
    p = tmp_path / name
    p.write_text(text, encoding="utf-8")
    return p


FLY = f"""
kind = "fly"
missions_dir = "{MISSIONS}"
[axes]
missions = ["hover", "box"]
seeds = [1, 2, 3]
turbulence_sigma_m_s = [0.0, 0.5]
"""


def test_product_of_the_axes_with_stable_distinct_ids(tmp_path):
    c = S.load(write(tmp_path, FLY))
    assert len(c.runs) == 2 * 3 * 2
    ids = [r.run_id for r in c.runs]
    assert len(set(ids)) == len(ids)
    # the same file elsewhere gives the same ids and payloads (nothing machine-specific goes in)
    other = S.load(write(tmp_path, FLY, "d.toml"))
    assert [r.run_id for r in other.runs] == ids
    assert [r.payload for r in other.runs] == [r.payload for r in c.runs]
    labels = {(r.labels["mission"], r.labels["seed"], r.labels["turbulence_sigma_m_s"]) for r in c.runs}
    assert labels == {(m, s, t) for m in ("hover", "box") for s in (1, 2, 3) for t in (0.0, 0.5)}
    # the columns whose values differ between runs (the missions' own winds differ too)
    assert c.axes_varied == ["mission", "seed", "wind_speed_m_s", "wind_from_deg", "turbulence_sigma_m_s"]


def test_fly_run_scenario_is_the_missions_with_the_axes_replaced(tmp_path):
    c = S.load(write(tmp_path, FLY + "wind_speed_m_s = [3.0]\n"))
    box = next(r for r in c.runs if r.labels["mission"] == "box" and r.labels["turbulence_sigma_m_s"] == 0.5)
    scen = tomllib.loads(box.payload["scenario_toml"])
    # the wind speed replaced, its direction kept: box.scenario.toml blows 2 m/s towards east (from 270)
    assert scen["wind"] == {"speed": 3.0, "from_deg": pytest.approx(270.0)}
    # sigma_u at 5 m = 0.5 m/s: W20 by MIL-F-8785C's low-altitude form, computed here independently
    h_ft = 5.0 / 0.3048
    w20 = 0.5 * (0.177 + 0.000823 * h_ft) ** 0.4 / 0.1
    assert scen["turbulence"]["W20"] == pytest.approx(w20, rel=1e-5)
    assert dryden_scales(5.0, scen["turbulence"]["W20"])[1][0] == pytest.approx(0.5, rel=1e-5)
    assert "seed" not in scen and box.payload["seed"] == box.labels["seed"]
    assert box.payload["files"]["plan"] == (MISSIONS / "box.plan").read_text()
    assert box.payload["files"]["expect"] == (MISSIONS / "box.expect.toml").read_text()
    # an axis left out keeps the mission's own value, and the table says what it was
    c2 = S.load(
        write(
            tmp_path, f'kind = "fly"\nmissions_dir = "{MISSIONS}"\n[axes]\nmissions = ["hover"]\n', "h.toml"
        )
    )
    (r,) = c2.runs
    assert r.labels["seed"] == 11 and r.labels["turbulence_sigma_m_s"] == pytest.approx(0.505, abs=0.002)


def test_changed_mission_file_changes_the_ids(tmp_path):
    d = tmp_path / "m"
    d.mkdir()
    for suffix in (".plan", ".expect.toml", ".scenario.toml"):
        (d / f"hover{suffix}").write_text((MISSIONS / f"hover{suffix}").read_text())
    text = f'kind = "fly"\nmissions_dir = "{d}"\n[axes]\nmissions = ["hover"]\nseeds = [1]\n'
    before = S.load(write(tmp_path, text)).runs[0].run_id
    (d / "hover.expect.toml").write_text((MISSIONS / "hover.expect.toml").read_text() + "\n# edited\n")
    assert S.load(write(tmp_path, text)).runs[0].run_id != before


def test_draws_are_seeded_and_in_range(tmp_path):
    text = f"""
kind = "fly"
missions_dir = "{MISSIONS}"
[axes]
missions = ["hover"]
seeds = {{ count = 5, draw_seed = 3 }}
wind_speed_m_s = {{ count = 4, uniform = [1.0, 6.0], draw_seed = 9 }}
"""
    a, b = S.load(write(tmp_path, text)), S.load(write(tmp_path, text, "b.toml"))
    assert [r.run_id for r in a.runs] == [r.run_id for r in b.runs] and len(a.runs) == 20
    speeds = sorted({r.labels["wind_speed_m_s"] for r in a.runs})
    seeds = {r.labels["seed"] for r in a.runs}
    assert len(speeds) == 4 and all(1.0 <= s <= 6.0 for s in speeds) and len(seeds) == 5
    c = S.load(write(tmp_path, text.replace("draw_seed = 9", "draw_seed = 10"), "c.toml"))
    assert sorted({r.labels["wind_speed_m_s"] for r in c.runs}) != speeds


def test_sample_and_groups(tmp_path):
    text = FLY + "\n[sample]\ncount = 5\nseed = 2\n"
    c = S.load(write(tmp_path, text))
    full = S.load(write(tmp_path, FLY, "full.toml"))
    assert len(c.runs) == 5 and {r.run_id for r in c.runs} <= {r.run_id for r in full.runs}
    assert [r.run_id for r in S.load(write(tmp_path, text, "again.toml")).runs] == [r.run_id for r in c.runs]
    groups = f"""
kind = "fly"
missions_dir = "{MISSIONS}"
[axes]
missions = ["hover"]
[[group]]
name = "calm"
seeds = [1, 2]
turbulence_sigma_m_s = [0.0]
[[group]]
name = "gusty"
seeds = [1]
turbulence_sigma_m_s = [0.5, 0.0]
"""
    g = S.load(write(tmp_path, groups, "g.toml"))
    # (seed 1, calm) is in both groups: one run, in the first group
    assert [(r.labels["group"], r.labels["seed"], r.labels["turbulence_sigma_m_s"]) for r in g.runs] == [
        ("calm", 1, 0.0), ("calm", 2, 0.0), ("gusty", 1, 0.5),
    ]  # fmt: skip


def test_diagnose_effect_magnitudes_and_drift(tmp_path):
    text = """
kind = "diagnose"
[axes]
missions = ["light60"]
seeds = [5]
effects = ["droop", "none"]
vehicles = ["nominal", "heavy", "spread"]
[effects.droop]
rotor_speed_droop = { K_gov_W = 4000.0, J_rot_kgm2 = 0.3 }
magnitudes = [0.5, 2.0]
exponents = { rotor_speed_droop = { K_gov_W = -1, J_rot_kgm2 = 0 } }
[vehicles.heavy]
parameters = { m = 11.0 }
[vehicles.spread]
count = 3
draw_seed = 1
parameters = { J_xx = { normal_rel = 0.1 } }
"""
    c = S.load(write(tmp_path, text))
    assert len(c.runs) == 3 * (1 + 1 + 3)
    half = next(r for r in c.runs if r.labels["effects"] == "droop@0.5x" and r.labels["vehicle"] == "nominal")
    (eff,) = half.payload["truth"]["effects"]
    assert eff == {"name": "rotor_speed_droop", "K_gov_W": 8000.0, "J_rot_kgm2": 0.3}
    heavy = tomllib.loads(next(r for r in c.runs if r.labels["vehicle"] == "heavy").payload["vehicle_toml"])
    assert heavy["parameters"]["m"]["value"] == 11.0
    spread = [
        r for r in c.runs if r.labels["vehicle"].startswith("spread#") and r.labels["effects"] == "none"
    ]
    jxx = [r.payload["truth"]["values"]["J_xx"] for r in spread]
    assert len(set(jxx)) == 3 and all(abs(j / 0.251 - 1) < 0.5 for j in jxx)
    assert math.isnan(next(r for r in c.runs if r.labels["effects"] == "none").labels["magnitude"])


DIAG = 'kind = "diagnose"\n[axes]\nmissions = ["light60"]\n'
BAD = [
    ('kind = "fly"\nbogus = 1\n', "unknown key 'bogus'"),
    ('kind = "walk"\n', "'kind' must be one of fly, diagnose, identify"),
    ('kind = "fly"\ntimeout_s = "long"\n[axes]\nmissions = ["hover"]\n', "'timeout_s' must be a number"),
    ('kind = "fly"\n[axes]\nmissions = ["hover"]\nseeds = [1, -2]\n', "'axes.seeds.[1]' = -2 is outside"),
    ('kind = "fly"\n[axes]\nmissions = ["hover"]\nwind_speed_m_s = [40.0]\n',
     "'axes.wind_speed_m_s.[0]' = 40 is above 30"),
    ('kind = "fly"\n[axes]\nmissions = ["nowhere"]\n', "'axes.missions.[0]' names no mission"),
    ('kind = "fly"\n[axes]\nmissions = ["hover"]\nsensors = ["harsh"]\n', "names no sensor profile 'harsh'"),
    ('kind = "fly"\n[axes]\nmissions = ["hover"]\nsensors = ["h"]\n[sensors.h]\ngps = { wander_h = -1.0 }\n',
     "'wander_h' = -1.0 is below 0.0"),
    ('kind = "fly"\n[axes]\nmissions = ["hover"]\nspeed = [1]\n', "unknown key 'speed'"),
    (DIAG + 'wind_speed_m_s = [1.0]\n', "is not an axis of the diagnose kind"),
    (DIAG + 'effects = ["x"]\n[effects.x]\nground_effect = { k_ge = 9.0 }\n',
     "'ground_effect.k_ge' = 9.0"),
    (DIAG + 'effects = ["x"]\n[effects.x]\nwarp = { k = 1.0 }\n',
     "'effects.x.warp' is not a catalog effect"),
    (DIAG + 'vehicles = ["v"]\n[vehicles.v]\nparameters = { m = -1.0 }\n',
     "parameter 'm'"),
    ('kind = "diagnose"\n[axes]\nmissions = ["m"]\n[missions.m]\nduration_s = 5.0\n', "at least 14 s"),
    ('kind = "identify"\n[axes]\nmissions = ["sweeps90"]\nseeds = { count = 3 }\n', "needs 'start'"),
    ("kind = 'fly'\n[axes\n", "not valid TOML"),
]  # fmt: skip


@pytest.mark.parametrize(("text", "message"), BAD)
def test_bad_campaign_file_is_one_clear_error(tmp_path, text, message):
    path = write(tmp_path, f'missions_dir = "{MISSIONS}"\n' + text if 'kind = "fly"' in text else text)
    with pytest.raises(S.SpecError) as exc:
        S.load(path)
    assert str(path) in str(exc.value)
    assert message in str(exc.value), str(exc.value)


def test_fly_vehicle_variants_give_fly_a_vehicle_file(tmp_path):
    text = FLY + 'vehicles = ["v"]\n[vehicles.v]\nparameters = { m = 10.5 }\n'
    run = S.load(write(tmp_path, text)).runs[0]  # fly flies the variant's file (heli-sitl fly --vehicle)
    assert tomllib.loads(run.payload["vehicle_toml"])["parameters"]["m"]["value"] == 10.5


def test_command_reports_a_bad_file_in_one_line_exit_2(tmp_path):
    path = write(
        tmp_path, f'kind = "fly"\nmissions_dir = "{MISSIONS}"\n[axes]\nmissions = ["hover"]\nseeds = [1.5]\n'
    )
    p = subprocess.run(
        [sys.executable, "-m", "heli_sitl", "campaign", str(path)], capture_output=True, text=True
    )
    assert p.returncode == 2
    assert p.stderr.strip().count("\n") == 0 and "'axes.seeds.[0]' must be an integer" in p.stderr
    assert "Traceback" not in p.stderr and not (tmp_path / "c.campaign").exists()


def test_shipped_campaigns():
    reg = S.load(MISSIONS / "campaigns" / "regression.toml")
    plans = sorted(p.stem for p in MISSIONS.glob("*.plan"))
    assert len(reg.runs) == len(plans) * 20 * 3
    assert {r.labels["mission"] for r in reg.runs} == set(plans)
    assert {r.labels["turbulence_sigma_m_s"] for r in reg.runs} == {0.0, 0.25, 0.5}
    diag = S.load(MISSIONS / "campaigns" / "diagnosis.toml")
    cases = {r.labels["effects"] for r in diag.runs}
    for name in CATALOG:  # every catalog effect at 0.5x, 1x and 2x
        assert {f"{name}@0.5x", f"{name}@1x", f"{name}@2x"} <= cases, name
    assert any(r.labels["effects"] == "none" and r.labels["vehicle"] == "nominal" for r in diag.runs)
    drift = [r for r in diag.runs if r.labels["vehicle"] != "nominal"]
    assert drift and all(set(r.payload["truth"]["values"]) == {"m"} for r in drift)
