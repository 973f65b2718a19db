"""Model speed: RK4 steps per second, single trajectory and batched, one core and both.

Run: python bench/bench_model.py [--steps N] [--batch B]

Every figure includes the two 10-loop rotor recursions (each RK4 step is four derivatives). The
first call of each kernel loads (or on the very first run compiles) the cached machine code; the
timings below exclude that and report it separately.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import time

import numba
import numpy as np

from heli_sitl.model import state as S
from heli_sitl.model.integrate import WORK_SHAPE, rk4_step_into, simulate, step_batch
from heli_sitl.model.params import load_vehicle
from heli_sitl.model.trim import trim


def best_of(fn, repeats: int = 3) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=200_000)
    ap.add_argument("--batch", type=int, default=4096)
    args = ap.parse_args()

    t0 = time.perf_counter()
    proc = subprocess.run([sys.executable, "-m", "heli_sitl", "trim"], capture_output=True, check=True)
    startup = time.perf_counter() - t0
    del proc

    vehicle = load_vehicle()
    tr = trim(vehicle, u=5.0)
    p, e = vehicle.p, S.ext_neutral()
    x, u = tr.x.copy(), tr.u.copy()
    dt = 0.002
    x_next = np.empty_like(x)
    work = np.empty(WORK_SHAPE)
    out = np.empty(S.N_OUT)
    rk4_step_into(x, u, p, e, dt, x_next, work, out)  # load

    n = args.steps

    def python_loop() -> None:
        xx = x.copy()
        for _ in range(n):
            rk4_step_into(xx, u, p, e, dt, x_next, work, out)
            xx, _x = x_next, xx

    U = np.tile(u, (n, 1))
    simulate(x, U[:10], p, e, dt, 1)

    def compiled_loop() -> None:
        simulate(x, U, p, e, dt, 1)

    B = args.batch
    XB = np.tile(x, (B, 1))
    UB = np.tile(u, (B, 1))
    PB, EB = p[None, :], e[None, :]
    step_batch(XB, UB, PB, EB, dt, 2)
    nsteps = max(1, n // B * 8)

    def batch() -> None:
        step_batch(XB, UB, PB, EB, dt, nsteps)

    r_py = n / best_of(python_loop)
    r_jit = n / best_of(compiled_loop)
    results = {}
    for threads in sorted({1, numba.config.NUMBA_NUM_THREADS}):
        numba.set_num_threads(threads)
        results[threads] = B * nsteps / best_of(batch)
    numba.set_num_threads(numba.config.NUMBA_NUM_THREADS)

    print(f"cores available to numba: {numba.config.NUMBA_NUM_THREADS}")
    print(f"start-up of 'heli-sitl trim' (cached code):   {startup:6.2f} s")
    print(f"one trajectory, RK4 stepped from Python:      {r_py:12,.0f} steps/s")
    print(f"one trajectory, compiled loop (simulate):     {r_jit:12,.0f} steps/s")
    for threads, rate in results.items():
        print(f"batch of {B}, {threads} thread(s):            {rate:12,.0f} trajectory-steps/s")
    if len(results) > 1:
        t1, tn = results[1], results[max(results)]
        print(f"batch scaling {max(results)} threads / 1 thread:      {tn / t1:6.2f}x")
    print(f"real-time factor of one trajectory at 500 Hz (compiled loop): {r_jit / 500:,.0f}x")


if __name__ == "__main__":
    main()
