"""Robustness campaign of the diagnosis on recordings it was not tuned on, from two generators.

Generators: ``flight`` (the project's synthetic closed-loop flights, ``heli_sitl.diagnose.flight``,
with its first-order gusts) and ``paper`` (``tests/_diagnose_paper.py``: the paper's equations
written again, Dryden turbulence, another controller, sweeps, 3211s and doublets, its own noise and
sample rates, real-log columns: no flapping angles). Cases, each on new seeds:

- ``effect``: every catalog effect at the magnitudes of ``diagnose.flight.PLAUSIBLE``, in manoeuvres
  that exercise it, turbulence 0-0.6 m/s rms;
- ``pair``: two effects together, across and within axes (the pairs the issue names and more);
- ``drift``: one refittable parameter off by 5-25 %;
- ``clean``: nothing concealed, turbulence 0-0.6 m/s;
- ``vehicle``: another helicopter or a gross mismatch (mass, inertia, rotor, a flybarless unit);
- ``outside``: physics no catalog effect describes (sensor lag and misalignment, vibration, a cyclic
  dead band, a tail-rotor thrust loss, a nonlinear linkage).

Three steps, so that two versions of the diagnosis judge the very same recordings:

    nice -n 10 python3 bench/bench_diagnose_campaign.py build DIR [--quick]
    nice -n 10 python3 bench/bench_diagnose_campaign.py run DIR OUT.jsonl [--jobs 2] [--only KIND,...]
    python3 bench/bench_diagnose_campaign.py table OUT.jsonl [OUT2.jsonl ...]

``build`` flies every recording into DIR (``NNNN.npz`` and ``manifest.jsonl``: the truth);
``run`` diagnoses them with the diagnosis on the import path and writes one JSON line per
recording; ``table`` prints the rates with 95 % Wilson intervals (and per case kind, effect and
generator). Nothing is asserted.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

MANOEUVRES_OF = {  # the paper generator's manoeuvres that exercise each effect
    "actuator_delay": ("mixed", "hover_sweeps", "forward", "sideslip"),
    "servo_lag": ("mixed", "hover_sweeps", "sideslip"),
    "ground_effect": ("low_hover",),
    "rotor_speed_droop": ("mixed", "low_hover", "hover_sweeps"),
    "flapback": ("forward", "sideslip", "mixed"),
    "wind": ("forward", "mixed", "hover_sweeps"),
    "dynamic_inflow": ("low_hover", "hover_sweeps", "mixed"),
    "fuselage_moment": ("forward", "sideslip", "mixed"),
    "inertia_product": ("hover_sweeps", "pirouette", "sideslip", "mixed"),
    "cg_offset": ("mixed", "hover_sweeps", "forward"),
    "sensor_bias": ("mixed", "hover_sweeps", "forward"),
}
PAIRS = (  # (effects, paper manoeuvre): the five and two within one axis
    (("dynamic_inflow", "ground_effect"), "low_hover"),
    (("rotor_speed_droop", "wind"), "forward"),
    (("fuselage_moment", "flapback"), "forward"),
    (("inertia_product", "actuator_delay"), "sideslip"),
    (("actuator_delay", "ground_effect"), "low_hover"),
    (("ground_effect", "rotor_speed_droop"), "low_hover"),
    (("cg_offset", "flapback"), "forward"),
)
DRIFT = (
    "m",
    "J_xx",
    "J_yy",
    "J_zz",
    "K_beta",
    "C_la_mr",
    "C_la_tr",
    "A_bs",
    "B_as",
    "H_mr",
    "S_fz",
    "I_beta_mr",
)
VEHICLES = (  # gross mismatches: the flown helicopter against the bundled HeLion model
    {"vehicle_file": "tests/data/trainer600.toml"},
    {"vehicle_file": "tests/data/trainer600.toml", "fbl_rate_gain": 0.15},
    {"params": {"m": 3.25, "J_xx": 0.08, "J_yy": 0.18, "J_zz": 0.26}},
    {"params": {"J_xx": 0.5, "J_yy": 1.1, "J_zz": 1.6}},
    {"params": {"R_mr": 0.6, "c_mr": 0.05, "Omega_mr": 170.0}},
    {"fbl_rate_gain": 0.12},
)
OUTSIDE = (  # physics outside the catalog: (what, where it should be found)
    ({"gyro_lag_s": 0.03}, "rate gyro lag"),
    ({"imu_roll_rad": 0.05}, "IMU misaligned in roll"),
    ({"vibration_m_s2": 1.5}, "structural vibration in the accelerometer"),
    ({"cyc_dead": 0.015}, "dead band of the cyclic linkage"),
    ({"tr_loss": 0.03}, "tail-rotor thrust loss with sideslip"),
    ({"lat_gain_nl": 3.0}, "nonlinear lateral linkage gain"),
)
TURB = (0.0, 0.15, 0.3, 0.45, 0.6)


def _paper_plan(rng: np.random.Generator, kind: str, turb: float) -> dict:
    low = kind == "low_hover"
    return {
        "kind": kind,
        "duration_s": float(rng.choice([60.0, 90.0])),
        "rate_hz": float(rng.choice([100.0, 50.0], p=[0.7, 0.3])),
        "control_hz": 100.0,
        "turbulence_m_s": turb,
        "amplitude": float(rng.uniform(0.8, 1.4)),
        "speed_m_s": float(rng.uniform(3.0, 6.0)),
        "height_m": float(rng.uniform(0.7, 1.0)) if low else float(rng.uniform(2.5, 4.0)),
        "noise": float(rng.uniform(0.5, 1.5)),
        "flapping": False,
    }


def _flight_plan(rng: np.random.Generator, turb: float, low: bool = False) -> dict:
    return {
        "duration_s": float(rng.choice([60.0, 90.0])),
        "turbulence_m_s": turb,
        "excitation": tuple(float(x) for x in np.array([0.04, 0.04, 0.04, 0.06]) * rng.uniform(0.8, 1.3)),
        "speed_m_s": float(rng.uniform(2.0, 4.5)),
        "low_height_m": float(rng.uniform(0.5, 0.8)) if low else float(rng.uniform(0.7, 1.2)),
        "high_height_m": float(rng.uniform(2.5, 3.5)),
        "gust_time_s": float(rng.uniform(0.5, 2.0)),
    }


CAMPAIGN_SEED = 20240614


def campaign(quick: bool = False, seed: int = CAMPAIGN_SEED) -> list[dict]:
    """Every recording of the campaign: generator, truth and plan (deterministic for a seed; the
    recordings' own seeds follow from it)."""
    from heli_sitl.diagnose.flight import PLAUSIBLE

    rng = np.random.default_rng(seed)
    cases: list[dict] = []
    n_eff = 2 if quick else 10  # recordings per effect: 40 % from the project's generator
    for name, mans in MANOEUVRES_OF.items():
        for i in range(n_eff):
            turb = float(rng.choice(TURB))
            truth = {name: dict(PLAUSIBLE[name])}
            if i % 5 in (1, 3):
                low = name in ("ground_effect", "dynamic_inflow", "rotor_speed_droop")
                cases.append(
                    {
                        "kind": "effect",
                        "gen": "flight",
                        "effects": truth,
                        "plan": _flight_plan(rng, turb, low),
                    }
                )
            else:
                plan = _paper_plan(rng, str(mans[i % len(mans)]), turb)
                cases.append({"kind": "effect", "gen": "paper", "effects": truth, "plan": plan})
    for names, man in PAIRS[: 3 if quick else None]:
        for i in range(1 if quick else 5):
            turb = float(rng.choice(TURB[:4]))
            truth = {n: dict(PLAUSIBLE[n]) for n in names}
            if i == 2:
                low = "ground_effect" in names
                cases.append(
                    {"kind": "pair", "gen": "flight", "effects": truth, "plan": _flight_plan(rng, turb, low)}
                )
            else:
                cases.append(
                    {"kind": "pair", "gen": "paper", "effects": truth, "plan": _paper_plan(rng, man, turb)}
                )
    for i in range(4 if quick else 24):
        name = DRIFT[i % len(DRIFT)]
        mag = float(rng.uniform(0.05, 0.25)) * float(rng.choice([-1.0, 1.0]))
        turb = float(rng.choice(TURB))
        case = {"kind": "drift", "drift": {"name": name, "factor": 1.0 + mag}}
        if i % 2:
            case.update(gen="flight", plan=_flight_plan(rng, turb))
        else:
            case.update(
                gen="paper",
                plan=_paper_plan(rng, str(rng.choice(["mixed", "hover_sweeps", "forward"])), turb),
            )
        cases.append(case)
    for i in range(6 if quick else 40):
        turb = TURB[i % len(TURB)]
        if i % 5 == 2:
            cases.append({"kind": "clean", "gen": "flight", "plan": _flight_plan(rng, turb, i % 2 == 0)})
        else:
            kinds = ("mixed", "hover_sweeps", "forward", "sideslip", "low_hover", "pirouette")
            cases.append(
                {"kind": "clean", "gen": "paper", "plan": _paper_plan(rng, kinds[i % len(kinds)], turb)}
            )
    for i, veh in enumerate(VEHICLES[: 2 if quick else None]):
        plan = _paper_plan(rng, ("mixed", "hover_sweeps")[i % 2], 0.15)
        cases.append({"kind": "vehicle", "gen": "paper", "vehicle": veh, "plan": plan})
    for i, (what, label) in enumerate(OUTSIDE[: 2 if quick else None] * (1 if quick else 2)):
        man = "sideslip" if "tr_loss" in what else ("hover_sweeps", "mixed")[i % 2]
        plan = _paper_plan(rng, man, float(rng.choice(TURB[:3])))
        cases.append({"kind": "outside", "gen": "paper", "outside": what, "label": label, "plan": plan})
    base = 5000 if seed == CAMPAIGN_SEED else 100000 + 1000 * (seed % 1000)
    for k, c in enumerate(cases):
        c["id"] = k
        c["seed"] = base + k
    return cases


def _drift_value(vehicle, drift: dict) -> float:
    return float(vehicle.entries[drift["name"]].value * drift["factor"])


def fly_case(case: dict):
    """The recording of one campaign case (raises RuntimeError when the flight is lost)."""
    from heli_sitl.diagnose.flight import FlightPlan
    from heli_sitl.diagnose.flight import fly as fly_flight
    from heli_sitl.effects import EffectSet
    from heli_sitl.model.params import load_vehicle

    vehicle = load_vehicle()
    effects = case.get("effects", {})
    if case["gen"] == "flight":
        plan = FlightPlan(**case["plan"])
        flown = vehicle
        if case["kind"] == "drift":
            flown = vehicle.with_values(**{case["drift"]["name"]: _drift_value(vehicle, case["drift"])})
        spec = [{"name": n, **v} for n, v in effects.items()]
        return fly_flight(flown, EffectSet.from_spec(spec), plan, seed=case["seed"])
    import _diagnose_paper as G

    flight = G.Flight(effects=effects)
    if case["kind"] == "drift":
        flight.params = {case["drift"]["name"]: _drift_value(vehicle, case["drift"])}
    if case["kind"] == "vehicle":
        veh = case["vehicle"]
        if "vehicle_file" in veh:
            flight.vehicle_file = ROOT / veh["vehicle_file"]
        flight.params = dict(veh.get("params", {}))
        flight.fbl_rate_gain = float(veh.get("fbl_rate_gain", 0.0))
    if case["kind"] == "outside":
        flight.outside = dict(case["outside"])
    return G.fly(flight, G.Plan(**case["plan"]), seed=case["seed"])


def _build_one(args: tuple[dict, str]) -> dict:
    case, directory = args
    t0 = time.process_time()
    try:
        rec = fly_case(case)
    except RuntimeError as exc:
        return {**case, "lost": str(exc)}
    np.savez_compressed(
        Path(directory) / f"{case['id']:04d}.npz",
        time=rec.time,
        inputs=rec.inputs,
        states=rec.states,
        accel=rec.accel if rec.accel is not None else np.zeros((0, 3)),
    )
    return {**case, "lost": "", "fly_cpu_s": round(time.process_time() - t0, 1), "n": len(rec)}


def build(directory: Path, quick: bool, jobs: int, seed: int = CAMPAIGN_SEED, gen: str | None = None) -> None:
    """Fly the campaign into ``directory``; with ``gen`` only that generator's recordings (the
    others' kept from an earlier build)."""
    directory.mkdir(parents=True, exist_ok=True)
    cases = campaign(quick, seed)
    kept: dict[int, str] = {}
    manifest = directory / "manifest.jsonl"
    if gen is not None and manifest.exists():
        for line in manifest.read_text().splitlines():
            row = json.loads(line)
            if row["gen"] != gen:
                kept[row["id"]] = line
    todo = [c for c in cases if c["id"] not in kept]
    rows: dict[int, str] = dict(kept)
    with ProcessPoolExecutor(jobs) as ex:
        for row in ex.map(_build_one, [(c, str(directory)) for c in todo]):
            rows[row["id"]] = json.dumps(row)
            manifest.write_text("".join(rows[k] + "\n" for k in sorted(rows)), encoding="utf-8")
            print(
                f"{row['id']:4d} {row['kind']:8s} {row['gen']:6s} "
                f"{'LOST ' + row['lost'] if row['lost'] else 'ok'}",
                flush=True,
            )


def load(directory: Path, case: dict):
    from heli_sitl.recording import Recording

    d = np.load(Path(directory) / f"{case['id']:04d}.npz")
    acc = d["accel"] if d["accel"].size else None
    return Recording(d["time"], d["inputs"], d["states"], acc, source=f"campaign {case['id']}")


def _run_one(args: tuple[dict, str]) -> dict:
    case, directory = args
    from heli_sitl.diagnose.run import diagnose
    from heli_sitl.model.params import load_vehicle

    rec = load(Path(directory), case)
    t0 = time.process_time()
    w0 = time.perf_counter()
    try:
        out = diagnose(rec, load_vehicle()).as_json()
    except Exception as exc:  # a crash is a result too
        return {"id": case["id"], "error": f"{type(exc).__name__}: {exc}"}
    return {
        "id": case["id"],
        "cpu_s": round(time.process_time() - t0, 1),
        "wall_s": round(time.perf_counter() - w0, 1),
        "verdict": out["verdict"],
        "effects": out["effects"],
        "rivals": out.get("rivals", []),
        "mismatch": out.get("mismatch", []),
        "fit": out.get("fit", {}),
        "evidence": out.get("evidence", {}),
    }


def run(
    directory: Path, out_path: Path, jobs: int, only: set[str] | None, ids: set[int] | None = None
) -> None:
    cases = [json.loads(x) for x in (directory / "manifest.jsonl").read_text().splitlines()]
    cases = [c for c in cases if not c["lost"] and (only is None or c["kind"] in only)]
    cases = [c for c in cases if ids is None or c["id"] in ids]
    os.environ.setdefault("NUMBA_NUM_THREADS", "1")
    with open(out_path, "w", encoding="utf-8") as out, ProcessPoolExecutor(jobs) as ex:
        for row in ex.map(_run_one, [(c, str(directory)) for c in cases]):
            out.write(json.dumps(row) + "\n")
            out.flush()
            names = [e["name"] for e in row.get("effects", [])]
            print(f"{row['id']:4d} {row.get('verdict', row.get('error'))} {names}", flush=True)


# --- scoring --------------------------------------------------------------------------------------


def wilson(k: int, n: int, z: float = 1.96) -> tuple[float, float]:
    """95 % Wilson score interval of a rate k / n."""
    if n == 0:
        return (math.nan, math.nan)
    p = k / n
    den = 1 + z * z / n
    c = (p + z * z / (2 * n)) / den
    h = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / den
    return (max(0.0, c - h), min(1.0, c + h))


def _main_error(name: str, truth: dict, found: dict) -> float:
    from heli_sitl.effects import CATALOG

    if name == "wind":
        t = np.array([truth.get("wind_n_m_s", 0.0), truth.get("wind_e_m_s", 0.0)])
        e = np.array([found.get("wind_n_m_s", 0.0), found.get("wind_e_m_s", 0.0)])
        return float(np.linalg.norm(e - t) / np.linalg.norm(t))
    key = CATALOG[name].main
    if key not in found:
        return math.nan
    return float((found[key] - truth[key]) / truth[key])


def score(case: dict, res: dict, vehicle) -> dict:
    """What a recording's answer is worth against its truth."""
    names = [e["name"] for e in res.get("effects", [])]
    verdict = res.get("verdict", "error")
    row = {"id": case["id"], "kind": case["kind"], "gen": case["gen"], "verdict": verdict, "named": names}
    gains = [e.get("held_out_improvement") for e in res.get("effects", [])]
    row["min_gain"] = min((g for g in gains if g is not None), default=math.nan)
    if case["kind"] == "effect":
        (name,) = case["effects"]
        row["label"] = name
        row["ok"] = bool(names) and names[0] == name
        row["alone"] = names == [name]
        if row["ok"]:
            e = res["effects"][0]
            row["err"] = _main_error(name, case["effects"][name], e["parameters"])
            row["gain"] = e.get("held_out_improvement", math.nan)
    elif case["kind"] == "pair":
        want = set(case["effects"])
        row["label"] = "+".join(case["effects"])
        row["ok"] = want <= set(names)
        row["alone"] = set(names) == want
        if row["ok"]:
            errs = [
                _main_error(e["name"], case["effects"][e["name"]], e["parameters"])
                for e in res["effects"]
                if e["name"] in want
            ]
            row["err"] = max(abs(x) for x in errs)
            row["gain"] = min(
                e.get("held_out_improvement", math.nan) for e in res["effects"] if e["name"] in want
            )
    elif case["kind"] == "drift":
        name = case["drift"]["name"]
        row["label"] = f"parameter:{name}"
        row["ok"] = bool(names) and names[0] == f"parameter:{name}"
        row["alone"] = names == [f"parameter:{name}"]
        if row["ok"]:
            truth = _drift_value(vehicle, case["drift"])
            nominal = vehicle.entries[name].value
            row["err"] = (res["effects"][0]["parameters"][name] - truth) / (truth - nominal)
            row["gain"] = res["effects"][0].get("held_out_improvement", math.nan)
    elif case["kind"] == "clean":
        row["label"] = "clean"
        row["ok"] = verdict == "no missing physics found"
        row["alone"] = row["ok"]
    elif case["kind"] == "vehicle":
        row["label"] = "vehicle"
        row["ok"] = verdict.startswith("the model does not describe")
        row["alone"] = row["ok"]
    else:
        row["label"] = case["label"]
        row["ok"] = verdict.endswith("not in the catalog") or bool(
            res.get("evidence", {}).get("not_in_catalog")
        )
        row["alone"] = verdict.endswith("not in the catalog") and not names
    row["turbulence"] = case["plan"]["turbulence_m_s"]
    row["cpu_s"] = res.get("cpu_s", math.nan)
    return row


def table(paths: list[Path], directory: Path | None) -> None:
    from heli_sitl.model.params import load_vehicle

    vehicle = load_vehicle()
    for path in paths:
        rows_in = [json.loads(x) for x in path.read_text().splitlines() if x.strip()]
        manifest = directory or path.parent
        cases = {
            c["id"]: c
            for c in (json.loads(x) for x in (manifest / "manifest.jsonl").read_text().splitlines())
        }
        rows = [score(cases[r["id"]], r, vehicle) for r in rows_in]
        lost = sum(1 for c in cases.values() if c["lost"])
        print(f"== {path} ({len(rows)} recordings diagnosed, {lost} flights lost by the closed loop)")
        print(
            f"{'case':<36} {'n':>4} {'ok':>4} {'rate':>6} {'95% CI':>13} {'alone':>6} "
            f"{'|err|<=25%':>10} {'gain>=0.3':>9}"
        )

        def line(label: str, sel: list[dict]) -> None:
            if not sel:
                return
            k = sum(r["ok"] for r in sel)
            lo, hi = wilson(k, len(sel))
            alone = sum(r["alone"] for r in sel)
            errs = [r for r in sel if r["ok"] and "err" in r]
            within = sum(abs(r["err"]) <= 0.25 for r in errs if not math.isnan(r["err"]))
            gain = sum(r.get("gain", 0) is not None and r.get("gain", 0) >= 0.30 for r in errs)
            e_s = f"{within}/{len(errs)}" if errs else "-"
            g_s = f"{gain}/{len(errs)}" if errs else "-"
            print(
                f"{label:<36} {len(sel):>4} {k:>4} {k / len(sel):6.1%} [{lo:5.1%},{hi:5.1%}] {alone:>6} "
                f"{e_s:>10} {g_s:>9}"
            )

        for kind in ("effect", "pair", "drift", "clean", "vehicle", "outside"):
            sel = [r for r in rows if r["kind"] == kind]
            line(f"{kind} (all)", sel)
            for gen in ("flight", "paper"):
                line(f"  {kind} / {gen}", [r for r in sel if r["gen"] == gen])
            if kind in ("effect", "pair", "outside", "drift"):
                for label in sorted({r["label"] for r in sel}):
                    line(f"    {label}", [r for r in sel if r["label"] == label])
            if kind == "clean":
                for tb in TURB:
                    line(f"    turbulence {tb:.2f} m/s", [r for r in sel if abs(r["turbulence"] - tb) < 1e-9])
        bad_gain = [r for r in rows if not math.isnan(r["min_gain"]) and r["min_gain"] < 0.0]
        print(f"answers with a reported effect of held-out gain below 0: {len(bad_gain)}")
        cpu = [r["cpu_s"] for r in rows if not math.isnan(r["cpu_s"])]
        if cpu:
            print(f"diagnosis CPU per recording: median {np.median(cpu):.1f} s, max {max(cpu):.1f} s")
        errors = [r for r in rows_in if "error" in r]
        for r in errors:
            print(f"  recording {r['id']}: {r['error']}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    b = sub.add_parser("build", help="fly the campaign's recordings into DIR")
    b.add_argument("dir", type=Path)
    b.add_argument("--quick", action="store_true")
    b.add_argument("--jobs", type=int, default=1)
    b.add_argument("--seed", type=int, default=CAMPAIGN_SEED, help="another campaign (a development set)")
    b.add_argument("--gen", choices=("flight", "paper"), help="rebuild only this generator's recordings")
    r = sub.add_parser("run", help="diagnose DIR's recordings into OUT.jsonl")
    r.add_argument("dir", type=Path)
    r.add_argument("out", type=Path)
    r.add_argument("--jobs", type=int, default=1)
    r.add_argument("--only", help="comma-separated case kinds")
    r.add_argument("--ids", help="comma-separated recording numbers (a subset of the kinds chosen)")
    t = sub.add_parser("table", help="rates of one or more result files")
    t.add_argument("results", type=Path, nargs="+")
    t.add_argument("--dir", type=Path, help="the recordings' directory (default: beside the results)")
    args = ap.parse_args()
    if args.cmd == "build":
        build(args.dir, args.quick, args.jobs, args.seed, args.gen)
    elif args.cmd == "run":
        only = set(args.only.split(",")) if args.only else None
        ids = {int(x) for x in args.ids.split(",")} if args.ids else None
        run(args.dir, args.out, args.jobs, only, ids)
    else:
        table(args.results, args.dir)


if __name__ == "__main__":
    main()
