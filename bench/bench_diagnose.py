"""Benchmark: diagnose a 3-minute, 100 Hz recording (catalog and report included).

Target: at most 60 s on a 2-core machine. The recording is a synthetic closed-loop flight with a
concealed actuator delay and ground effect; the time of each stage is printed, measured in one run
(numba compilation is done first and reported separately).

    python3 bench/bench_diagnose.py [--duration 180] [--out DIR]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from heli_sitl.diagnose.flight import FlightPlan, fly
from heli_sitl.diagnose.report import write_report
from heli_sitl.diagnose.run import diagnose
from heli_sitl.effects import EffectSet
from heli_sitl.logs.csv import read_csv
from heli_sitl.model.params import load_vehicle
from heli_sitl.recording import write_csv


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=180.0, help="recording length [s]")
    ap.add_argument("--turbulence", type=float, default=0.3, help="rms gust per axis [m/s]")
    ap.add_argument("--out", help="directory for the recording and the report (default: temporary)")
    args = ap.parse_args()
    vehicle = load_vehicle()
    out = Path(args.out or tempfile.mkdtemp(prefix="bench_diagnose_"))
    out.mkdir(parents=True, exist_ok=True)
    effects = EffectSet.from_spec(
        [
            {"name": "actuator_delay", "delta_lon_s": 0.04, "delta_lat_s": 0.04},
            {"name": "ground_effect", "k_ge": 1.0},
        ]
    )
    t0 = time.perf_counter()
    warm = fly(vehicle, effects, FlightPlan(duration_s=20.0), seed=1)
    diagnose(warm, vehicle)
    t_warm = time.perf_counter() - t0
    rec = fly(vehicle, effects, FlightPlan(duration_s=args.duration, turbulence_m_s=args.turbulence), seed=2)
    path = out / "flight.csv"
    write_csv(rec, path)
    t1 = time.perf_counter()
    rec = read_csv(path, min_duration_s=10.0)
    t2 = time.perf_counter()
    diag = diagnose(rec, vehicle)
    t3 = time.perf_counter()
    write_report(diag, out / "report", path.name)
    t4 = time.perf_counter()
    n = len(rec)
    print(f"recording: {n} samples ({rec.time[-1] - rec.time[0]:.0f} s at {1 / rec.sample_period:.0f} Hz)")
    print(f"warm-up (compilation and a 20 s diagnosis): {t_warm:.1f} s")
    print(f"read CSV:  {t2 - t1:6.1f} s")
    print(
        f"diagnose:  {t3 - t2:6.1f} s  ({len(diag.rounds)} rounds, {sum(len(r) for r in diag.rounds)} fits)"
    )
    print(f"report:    {t4 - t3:6.1f} s")
    total = t4 - t1
    print(f"total:     {total:6.1f} s  (target 60 s: {'met' if total <= 60 else 'NOT met'})")
    print(f"found: {[e['name'] for e in diag.as_json()['effects']]}; report in {out / 'report'}")


if __name__ == "__main__":
    main()
