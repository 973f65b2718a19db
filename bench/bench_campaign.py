"""Campaign engine: the overhead per run, and the throughput of 2 workers against 1.

    nice -n 10 python bench/bench_campaign.py [--runs 8] [--mission takeoff_land] [--skip-throughput]

Overhead (does not need a quiet machine): what the engine adds to each run besides the run's own
commands, in three parts, each measured here:

- scheduling and recording: a campaign of ``--noop-runs`` runs whose work is nothing, through the
  engine's own loop (Dask LocalCluster, 2 workers, the submit/wait loop, the journal with its fsync,
  the Parquet table's rewrites, the progress line); the overhead of a run is the campaign's wall time
  times the workers over the runs (an upper bound: the workers are idle only while the engine works);
- the guard: the time one command takes under the guard minus the same command without it;
- the table at 5000 rows: one row added (journal and fsync), one rewrite of the Parquet table.

Their sum is compared with 5 % of a 20 s mission's wall time (1 s), as CPU time (what the engine
takes from the runs' CPUs, whatever else the machine is doing) and as wall time (which on a busy
machine mostly measures the wait for a CPU).

Throughput (wants a quiet machine: ``uptime`` load below 0.5): the same campaign of ``--runs`` real
flights (``heli-sitl fly`` of the mission, other seeds each) on 1 worker and on 2, runs per minute of
wall time, the ratio of the two; the load average before and after each is printed, and the
campaign's own CPU time (os.times of its children) per run.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
import types
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
MISSION_S = 20.0
BUDGET = 0.05


def _noop_execute(payload: dict) -> dict:
    """A run that does nothing: what the engine costs around it (pickled by value to the workers)."""
    return {
        "run_id": payload["run_id"], "status": "pass", "reason": "", "failures": [],
        "metrics": {f"x{i}_m": float(i) for i in range(25)}, "facts": {}, "wall_s": 0.0,
        "started_unix_s": time.time(), "worker": "w", "cpus": "",
    }  # fmt: skip


def overhead_engine(n: int, tmp: Path) -> tuple[float, float]:
    """(wall s per run per worker slot, CPU s per run) of the engine, from a campaign of ``n`` no-op
    runs on 2 workers (the CPU: the command with its in-process scheduler, and the workers)."""
    from heli_sitl.harness.campaign import engine, runner
    from heli_sitl.harness.campaign import spec as S

    spec = tmp / "noop.toml"
    spec.write_text(
        f'name = "noop"\nkind = "fly"\nmissions_dir = "{ROOT / "missions"}"\n'
        f'[axes]\nmissions = ["hover"]\nseeds = {{ count = {n}, start = 1 }}\n'
    )
    campaign = S.load(spec)
    table = engine.prepare_dir(campaign, tmp / "noop", resume=False)
    real = engine.runner
    engine.runner = types.SimpleNamespace(execute=_noop_execute, WORKERS_ENV=runner.WORKERS_ENV)
    try:
        with open(os.devnull, "w") as quiet:
            c0 = os.times()
            t0 = time.perf_counter()
            out = engine.run_campaign(campaign, table, workers=2, stream=quiet)
            wall = time.perf_counter() - t0
            c1 = os.times()
        # the cluster's start and stop are once per campaign, not per run: timed apart
        t0 = time.perf_counter()
        engine._Cluster(2, None).close()  # the cluster's start and stop alone
        fixed = time.perf_counter() - t0
    finally:
        engine.runner = real
        table.close()
    assert out.recorded == n, out
    per_run = (wall - fixed) * 2 / n
    cpu = sum(getattr(c1, k) - getattr(c0, k) for k in ("user", "system", "children_user", "children_system"))
    print(
        f"engine: {n} no-op runs on 2 workers in {wall:.2f} s, of which cluster start/stop {fixed:.2f} s: "
        f"{1000 * per_run:.1f} ms per run per worker slot (scheduling, journal, table, progress); "
        f"CPU of the command, scheduler and workers {1000 * cpu / n:.1f} ms per run (start/stop included)"
    )
    return per_run, cpu / n


def overhead_guard(repeats: int = 20) -> tuple[float, float]:
    """(wall s, CPU s) the guard adds to one command."""
    cmd = [sys.executable, "-c", "pass"]
    guard = [sys.executable, "-m", "heli_sitl.harness.campaign.guard", "60", str(os.getpid()), "-", "--"]

    def best(c: list[str]) -> float:
        ts = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            subprocess.run(c, check=True)
            ts.append(time.perf_counter() - t0)
        return sorted(ts)[len(ts) // 2]

    bare, guarded = best(cmd), best([*guard, *cmd])

    def cpu_of(c: list[str]) -> float:
        c0 = os.times()
        for _ in range(repeats):
            subprocess.run(c, check=True)
        c1 = os.times()
        return ((c1.children_user - c0.children_user) + (c1.children_system - c0.children_system)) / repeats

    cpu_bare, cpu_guarded = cpu_of(cmd), cpu_of([*guard, *cmd])
    print(
        f"guard: a command {1000 * bare:.1f} ms bare, {1000 * guarded:.1f} ms under the guard (median wall); "
        f"CPU {1000 * cpu_bare:.1f} ms bare, {1000 * cpu_guarded:.1f} ms under the guard"
    )
    return max(guarded - bare, 0.0), max(cpu_guarded - cpu_bare, 0.0)


def overhead_table(tmp: Path, n: int = 5000) -> tuple[float, float]:
    from heli_sitl.harness.campaign.table import FLUSH_INTERVAL_S, FLUSH_SHARE, ResultTable, make_row

    t = ResultTable(tmp / "table", parquet=True)
    labels = {"mission": "hover", "seed": 1, "turbulence_sigma_m_s": 0.25, "sensors": "default"}
    for i in range(n):
        res = {"run_id": f"r{i:06d}", "status": "pass", "metrics": {f"x{j}_m": j * 0.1 for j in range(30)}}
        t._keep(make_row("fly", {**labels, "seed": i}, res))  # as loaded from a journal
    t0 = time.perf_counter()
    k = 200
    for i in range(k):
        res = {"run_id": f"s{i:06d}", "status": "pass", "metrics": {f"x{j}_m": j * 0.1 for j in range(30)}}
        t.add(make_row("fly", labels, res))  # journal + fsync; the table's rewrite is debounced
    add = (time.perf_counter() - t0) / k
    t0 = time.perf_counter()
    t._dirty = True
    t.flush()
    rewrite = time.perf_counter() - t0
    t.close()
    rewrite_share = rewrite / max(FLUSH_INTERVAL_S, FLUSH_SHARE * rewrite)
    print(
        f"table of {n + k} rows: {1000 * add:.2f} ms per row added, {1000 * rewrite:.0f} ms per Parquet "
        f"rewrite, at most {100 * rewrite_share:.1f} % of the command's time (one per "
        f"max({FLUSH_INTERVAL_S:g} s, {FLUSH_SHARE:g} x its cost))"
    )
    return add, rewrite_share


def throughput(runs: int, mission: str, workers: int, tmp: Path) -> tuple[float, float, tuple, tuple]:
    """(runs per minute, child CPU s per run, load before, load after) of a campaign of real flights."""
    spec = tmp / f"tp{workers}.toml"
    spec.write_text(
        f'name = "tp{workers}"\nkind = "fly"\nmissions_dir = "{ROOT / "missions"}"\n'
        f'[axes]\nmissions = ["{mission}"]\nseeds = {{ count = {runs}, start = 101 }}\n'
    )
    load0 = os.getloadavg()
    c0 = os.times()
    t0 = time.perf_counter()
    p = subprocess.run(
        [sys.executable, "-m", "heli_sitl", "campaign", str(spec), "--out", str(tmp / f"tp{workers}"),
         "--workers", str(workers)],
        capture_output=True, text=True, check=False,
    )  # fmt: skip
    wall = time.perf_counter() - t0
    c1 = os.times()
    if p.returncode not in (0, 1):
        raise SystemExit(f"campaign failed: {p.stderr}")
    from heli_sitl.harness.campaign.table import read_table

    rows = read_table(tmp / f"tp{workers}" / "results.parquet")
    busy = sum(r["wall_s"] for r in rows)
    cpu = (c1.children_user - c0.children_user) + (c1.children_system - c0.children_system)
    rate = 60.0 * runs / wall
    print(
        f"{workers} worker(s): {runs} flights in {wall:.1f} s ({rate:.2f} per minute; runs' own wall "
        f"{busy / runs:.1f} s each), CPU {cpu / runs:.1f} s per run; load {load0[0]:.2f} -> "
        f"{os.getloadavg()[0]:.2f}"
    )
    return rate, cpu / runs, load0, os.getloadavg()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=8, help="flights per throughput campaign (default 8)")
    ap.add_argument("--mission", default="takeoff_land", help="mission of the throughput flights")
    ap.add_argument("--noop-runs", type=int, default=300, help="no-op runs of the overhead campaign")
    ap.add_argument("--skip-throughput", action="store_true", help="measure the overhead only")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory(prefix="bench-campaign-") as d:
        tmp = Path(d)
        engine, engine_cpu = overhead_engine(args.noop_runs, tmp)
        guard, guard_cpu = overhead_guard()
        add, rewrite_share = overhead_table(tmp)
        # per run: the engine's share, the guard once per command (a flight is one), the row added, and
        # the table's rewrites: a bounded share of the command's time, i.e. of each run's wall time
        load = os.getloadavg()[0]
        for what, total in (
            ("CPU", engine_cpu + guard_cpu + add + rewrite_share * MISSION_S),
            (f"wall at load {load:.1f}", engine + guard + add + rewrite_share * MISSION_S),
        ):
            verdict = "met" if total <= BUDGET * MISSION_S else "NOT met"
            print(
                f"overhead per run ({what}): {1000 * total:.0f} ms = {100 * total / MISSION_S:.2f} % of a "
                f"{MISSION_S:g} s mission's wall time (target <= {100 * BUDGET:g} %: {verdict})"
            )
        if args.skip_throughput:
            return
        print(f"load average before the throughput runs: {os.getloadavg()}")
        r1, *_ = throughput(args.runs, args.mission, 1, tmp)
        r2, *_ = throughput(args.runs, args.mission, 2, tmp)
        quiet = (
            "quiet" if max(os.getloadavg()) < 0.5 else "NOT quiet (load >= 0.5: other work shares the CPUs)"
        )
        print(f"throughput 2 workers / 1 worker: {r2 / r1:.2f}x (target >= 1.7x); machine {quiet}")


if __name__ == "__main__":
    main()
