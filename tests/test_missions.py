"""Every mission in missions/ flown through the two real processes (heli-sitl sim, heli-autopilot) at
--speed max by ``heli-sitl fly``, scored from the SITL's truth and the ground station's telemetry:
expectations (bands, events, limits) and the committed baseline."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from _lockstep import stale_answers_explained

ROOT = Path(__file__).resolve().parent.parent
MISSIONS = sorted((ROOT / "missions").glob("*.plan"))
TAKEOFF_LAND = ROOT / "missions" / "takeoff_land.plan"
_FLOWN: dict[str, dict] = {}  # the first flight of each mission, shared by the tests that use it


def _fly(plan: Path, *extra: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "heli_sitl", "fly", str(plan), "--json", *extra],
        capture_output=True, text=True, timeout=600, cwd=ROOT,
    )  # fmt: skip


def test_every_mission_has_scenario_expectations_and_baseline():
    assert len(MISSIONS) >= 7
    for plan in MISSIONS:
        stem = plan.name.removesuffix(".plan")
        assert (plan.parent / f"{stem}.scenario.toml").is_file(), stem
        assert (plan.parent / f"{stem}.expect.toml").is_file(), stem
        assert (plan.parent / "baselines" / f"{stem}.json").is_file(), stem


@pytest.mark.parametrize("plan", MISSIONS, ids=lambda p: p.name.removesuffix(".plan"))
def test_mission_meets_expectations_and_baseline(plan):
    r = _fly(plan)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-2000:]
    m = _FLOWN[plan.name] = json.loads(r.stdout)
    assert m["failures"] == []
    names = [e["name"] for e in m["events"]]
    # the PX4 sequence, as the ground station and the truth see it: arm, lift-off, touchdown, disarm
    for a, b in (("armed", "takeoff"), ("takeoff", "touchdown")):
        assert names.index(a) < names.index(b)
    assert names[-1] == "disarmed"
    assert m["liftoff_delay_s"] >= 8.0  # the skids leave the ground only after the 8 s rotor run-up
    # lockstep: every sensor frame answered and time advanced once per answer
    s = m["sitl"]
    assert stale_answers_explained(s)
    assert s["frames_sent"] - s["lockstep_steps"] - s["freewheel_steps"] - s["resends"] <= 2
    assert s["lockstep_steps"] + s["freewheel_steps"] == round(s["sim_time_s"] / 0.004)


def test_same_seed_same_flight():
    """Simulated time only, commands at fixed simulated times, and the SITL waits for the bundled
    autopilot's first answer (no free-wheeled frame, however busy the machine): two flights of one
    seed are the same flight."""
    a = _FLOWN.get(TAKEOFF_LAND.name)  # the flight of the mission's own test, when it ran
    if a is None:
        a = json.loads(_fly(TAKEOFF_LAND, "--no-baseline").stdout)
    b = json.loads(_fly(TAKEOFF_LAND, "--no-baseline").stdout)
    assert a["sitl"]["freewheel_steps"] == b["sitl"]["freewheel_steps"] == 0
    for k in ("flight_time_s", "touchdown_speed_ms", "est_attitude_rms_deg", "est_position_rms_m"):
        assert a[k] == b[k], k
    assert a["events"] == b["events"]


def test_bad_plan_is_refused_with_one_line(tmp_path):
    plan = tmp_path / "bad.plan"
    item = {"type": "SimpleItem", "command": 31000, "frame": 3, "params": [0, 0, 0, 0, 1.3, 103.7, 5]}
    plan.write_text(json.dumps({"fileType": "Plan", "mission": {"items": [item]}}))
    r = _fly(plan)
    assert r.returncode == 2
    assert r.stderr.count("\n") == 1 and "command 31000 not supported" in r.stderr
    assert "Traceback" not in r.stderr


def test_timeout_fails_saying_why():
    r = _fly(ROOT / "missions" / "takeoff_land.plan", "--max-time", "5")
    assert r.returncode == 2
    assert "flight failed: timeout" in r.stderr and "Traceback" not in r.stderr


def test_mission_ending_in_the_air_is_landed_by_fly_and_a_worse_flight_fails(tmp_path):
    """No landing item: the mission ends in Hold, and fly lands it (NAV_LAND) as a GCS operator would.
    Its baseline is better than the autopilot can fly (ten touchdowns at 0.01 m/s at most): the
    regression gate makes ``fly`` exit 1 and names the metric."""
    sys.path.insert(0, str(ROOT / "missions"))
    import generate

    from autopilot import mission as M

    M.write_plan(
        tmp_path / "up.plan", generate.items([generate.takeoff(3.0), generate.wp(5, 0, 3)]), generate.HOME
    )
    from heli_sitl.harness.baselines import Baseline, Distribution

    (tmp_path / "baselines").mkdir()
    samples = np.linspace(0.005, 0.01, 10)  # ten flights touching down at 5-10 mm/s
    gate = Distribution("touchdown_speed_ms", samples, 0.01)
    Baseline("up", {"touchdown_speed_ms": gate}, list(range(1, 11))).save(tmp_path / "baselines" / "up.json")
    r = _fly(tmp_path / "up.plan")
    assert r.returncode == 1, r.stderr
    m = json.loads(r.stdout)
    names = [e["name"] for e in m["events"]]
    assert names.index("mission_done") < names.index("touchdown") < names.index("disarmed")
    assert "AUTO.LAND" in [e["detail"] for e in m["events"] if e["name"] == "mode"]
    fails = [f for f in m["failures"] if "touchdown_speed_ms" in f and "above the baseline's band" in f]
    assert fails, m["failures"]
