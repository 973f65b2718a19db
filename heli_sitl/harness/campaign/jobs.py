"""The flights of the diagnose and identify runs, as commands (a run's first subprocess).

    python -m heli_sitl.harness.campaign.jobs diagnose-flight job.json    # -> flight.csv
    python -m heli_sitl.harness.campaign.jobs identify-flights job.json   # -> sweep_lat.csv, sweep_lon.csv

``job.json`` is the run's payload (``spec``): the manoeuvre, the seed and the flown vehicle
(``vehicle.toml`` beside it, with its concealed effects; the bundled vehicle when absent). The
flights are the library's own: :func:`heli_sitl.diagnose.flight.fly` (closed loop, concealed
effects, sensor noise, turbulence) and :func:`heli_sitl.identify.sweeps.fly` (the stabilizing pilot
and the two frequency sweeps of step 4). Prints one JSON line: the recordings written, or ``lost``
when the closed loop lost the helicopter (a result of the run, not an error). Errors: one line on
stderr, exit status 2.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path


def diagnose_flight(job: dict, here: Path) -> dict:
    from heli_sitl.diagnose.flight import FlightPlan, fly
    from heli_sitl.effects import EffectSet
    from heli_sitl.model.params import load_vehicle
    from heli_sitl.recording import write_csv

    vpath = here / "vehicle.toml" if job.get("vehicle_toml") else None
    vehicle = load_vehicle(vpath)
    effects = EffectSet.from_vehicle_file(vpath)
    fields = {k: tuple(v) if isinstance(v, list) else v for k, v in job["plan"].items()}
    plan = FlightPlan(**fields)
    try:
        rec = fly(vehicle, effects, plan, seed=int(job["seed"]))
    except RuntimeError as exc:
        return {"lost": str(exc)}
    write_csv(rec, here / "flight.csv")
    return {"recordings": ["flight.csv"], "rows": len(rec)}


def identify_flights(job: dict, here: Path) -> dict:
    from heli_sitl.identify import sweeps
    from heli_sitl.model.params import load_vehicle
    from heli_sitl.recording import write_csv

    vehicle = load_vehicle(here / "vehicle.toml" if job.get("vehicle_toml") else None)
    plan = job["plan"]
    seed = int(job["seed"])
    out = []
    for i, ch in enumerate(("delta_lat", "delta_lon")):
        fp = sweeps.sweep_plan(
            ch,
            duration_s=plan["duration_s"],
            amplitude=plan["amplitude"],
            seed=2 * seed + i,
            omega_min=plan["omega_min"],
            omega_max=plan["omega_max"],
            turbulence=plan["turbulence"],
        )
        try:
            rec = sweeps.fly(vehicle, fp)
        except RuntimeError as exc:
            return {"lost": f"{ch} sweep: {exc}"}
        name = f"sweep_{ch.removeprefix('delta_')}.csv"
        write_csv(rec, here / name)
        out.append(name)
    return {"recordings": out}


JOBS = {"diagnose-flight": diagnose_flight, "identify-flights": identify_flights}


def main(argv: list[str]) -> int:
    if len(argv) != 2 or argv[0] not in JOBS:
        print(f"usage: jobs {{{','.join(JOBS)}}} JOB.json", file=sys.stderr)
        return 2
    path = Path(argv[1])
    try:
        job = json.loads(path.read_text(encoding="utf-8"))
        answer = JOBS[argv[0]](job, path.resolve().parent)
    except (OSError, ValueError, KeyError, TypeError) as exc:
        print(f"jobs: error: {exc}", file=sys.stderr)
        return 2
    print(json.dumps(answer))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
