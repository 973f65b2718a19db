"""A campaign on an existing Dask cluster: a real `dask scheduler` and two `dask worker` processes on
127.0.0.1, the campaign through `--scheduler`, one worker killed (SIGKILL) while it flies a run: the
run is retried on the other worker, its processes die with the killed worker, and the campaign
completes with every run recorded once."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import psutil
from _procs import script
from distributed import Client

from heli_sitl.harness.campaign import spec as S

ROOT = Path(__file__).resolve().parents[1]
SPEC = f"""
name = "sched"
kind = "fly"
missions_dir = "{ROOT / "missions"}"
timeout_s = 400
[axes]
missions = ["takeoff_land"]
seeds = [21, 22, 23, 24]
"""
GUARD = "heli_sitl.harness.campaign.guard"


def _dask() -> str:
    return script("dask")


def _start(args: list[str], log: Path) -> subprocess.Popen:
    return subprocess.Popen(args, stdout=open(log, "w"), stderr=subprocess.STDOUT, start_new_session=True)


def _stop(p: subprocess.Popen) -> None:
    if p.poll() is None:
        os.killpg(p.pid, signal.SIGTERM)
        try:
            p.wait(10)
        except subprocess.TimeoutExpired:
            os.killpg(p.pid, signal.SIGKILL)
            p.wait(10)


def _guards(worker: subprocess.Popen) -> list[psutil.Process]:
    try:
        kids = psutil.Process(worker.pid).children(recursive=True)
    except psutil.NoSuchProcess:
        return []
    out = []
    for k in kids:
        try:
            if GUARD in " ".join(k.cmdline()):
                out.append(k)
        except psutil.NoSuchProcess:
            pass
    return out


def test_campaign_on_a_dask_cluster_survives_a_killed_worker(tmp_path):
    sched_file = tmp_path / "scheduler.json"
    procs: list[subprocess.Popen] = []
    try:
        sched = _start(
            [_dask(), "scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard",
             "--scheduler-file", str(sched_file)],
            tmp_path / "scheduler.log",
        )  # fmt: skip
        procs.append(sched)
        workers = []
        for name in ("a", "b"):
            w = _start(
                [_dask(), "worker", "--scheduler-file", str(sched_file), "--nthreads", "1", "--no-nanny",
                 "--host", "127.0.0.1", "--no-dashboard", "--name", name],
                tmp_path / f"worker-{name}.log",
            )  # fmt: skip
            procs.append(w)
            workers.append(w)
        end = time.monotonic() + 120
        while not sched_file.is_file():
            assert time.monotonic() < end and sched.poll() is None, (tmp_path / "scheduler.log").read_text()
            time.sleep(0.2)
        address = json.loads(sched_file.read_text())["address"]
        assert address.startswith("tcp://127.0.0.1:")
        with Client(address, timeout=30) as client:
            client.wait_for_workers(2, timeout=120)
            names = {v["name"]: k for k, v in client.scheduler_info(n_workers=-1)["workers"].items()}
        assert sorted(names) == ["a", "b"] and all(a.startswith("tcp://127.0.0.1:") for a in names.values())

        spec = tmp_path / "sched.toml"
        spec.write_text(SPEC)
        ids = {r.run_id for r in S.load(spec).runs}
        out = tmp_path / "out"
        cmd = [sys.executable, "-m", "heli_sitl", "campaign", str(spec), "--out", str(out)]
        cmd += ["--scheduler", address]
        campaign = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        procs.append(campaign)
        # the moment one worker flies a run: kill that worker, run and all
        end = time.monotonic() + 600
        victim = guard = None
        while victim is None:
            assert time.monotonic() < end and campaign.poll() is None, campaign.stderr.read()
            for name, w in zip(("a", "b"), workers, strict=True):
                g = _guards(w)
                if g:
                    victim, guard, victim_name = w, g[0], name
                    break
            else:
                time.sleep(0.2)
        killed_run = Path(guard.cwd()).name.split("-")[2]
        doomed = {p.pid: p.create_time() for p in psutil.Process(victim.pid).children(recursive=True)}
        os.kill(victim.pid, signal.SIGKILL)
        victim.wait(10)
        end = time.monotonic() + 20
        while any(psutil.pid_exists(p) and psutil.Process(p).create_time() == t for p, t in doomed.items()):
            assert time.monotonic() < end, "the killed worker's run is still flying"
            time.sleep(0.2)

        stdout, stderr = campaign.communicate(timeout=900)
        assert campaign.returncode in (0, 1), stderr
        assert "Traceback" not in stderr and "4/4 done" in stderr
        rows = [json.loads(line) for line in (out / "results.jsonl").read_text().splitlines()]
        assert sorted(r["run_id"] for r in rows) == sorted(ids)  # every run once
        assert killed_run in ids
        survivor = names["b" if victim_name == "a" else "a"]
        again = next(r for r in rows if r["run_id"] == killed_run)
        # the run the killed worker was flying: retried and flown by the other worker, recorded once
        assert again["worker"] == survivor and again["status"] in ("pass", "fail", "crash"), again
        assert {r["worker"] for r in rows} <= set(names.values())
        assert "4 of 4 runs recorded" in stdout
    finally:
        for p in reversed(procs):
            _stop(p)
