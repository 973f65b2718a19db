"""Identification speed: step 4 from two 90-s hover sweep recordings at 100 Hz, and all five steps.

Run: python bench/bench_identify.py [--repeats N]

The sweeps are flown once on the nonlinear model (closed loop, gyro noise, light turbulence) and
written as recording CSVs; the timed part is what ``heli-sitl identify --sweep`` does: read the two
CSVs, composite MISO frequency responses, the Eq 55 fit from several starts, CR bounds and
insensitivities. The budget of the issue is 20 s.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from heli_sitl.identify import flight, pipeline, sweeps, synthetic
from heli_sitl.logs.csv import read_csv
from heli_sitl.model.params import load_vehicle
from heli_sitl.recording import write_csv

BUDGET_S = 20.0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    v = load_vehicle()
    link = flight.Linkage(v["A_lon"], v["B_lat"], v["C_lon"], v["D_lat"], v["K_sb"])
    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp)
        t0 = time.perf_counter()
        paths = []
        for ch, seed in (("delta_lat", 1), ("delta_lon", 2)):
            rec = sweeps.fly(v, sweeps.sweep_plan(ch, duration_s=90.0, seed=seed))
            paths.append(d / f"{ch}.csv")
            write_csv(rec, paths[-1])
        t_fly = time.perf_counter() - t0
        n_rows = sum(len(read_csv(p)) for p in paths)
        times_read, times_fit = [], []
        for _ in range(args.repeats):
            t0 = time.perf_counter()
            recs = [read_csv(p) for p in paths]
            t1 = time.perf_counter()
            fit = flight.identify_hover(recs, link, tau_e0=v["tau_mr"] + v["tau_sb"])
            t2 = time.perf_counter()
            times_read.append(t1 - t0)
            times_fit.append(t2 - t1)
        steps = synthetic.write_measurements(v, d / "steps", seed=1)
        t0 = time.perf_counter()
        pipeline.run(steps)
        t_all = time.perf_counter() - t0
    best = min(r + f for r, f in zip(times_read, times_fit, strict=True))
    print(f"sweep flights (2 x 90 s at 100 Hz, {n_rows} rows, not timed): {t_fly:.2f} s")
    print(
        f"read two CSVs: {min(times_read):.2f} s; "
        f"frequency responses + fit + statistics: {min(times_fit):.2f} s"
    )
    print(
        f"step 4 identification from two 90-s sweeps: {best:.2f} s (budget {BUDGET_S:.0f} s, "
        f"{BUDGET_S / best:.0f}x margin)"
    )
    print(f"all five steps (measurements TOML, pirouette, sweeps, fine-tuning): {t_all:.2f} s")
    print(
        f"result: L_bs {fit.values['L_bs']:.1f}, M_as {fit.values['M_as']:.1f}, "
        f"tau_e {fit.values['tau_e']:.4f}, "
        f"J_ave {fit.J_ave:.1f}"
    )


if __name__ == "__main__":
    main()
