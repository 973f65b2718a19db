"""One run, on a worker: the project's own commands as subprocesses, under the run's time limit.

:func:`execute` takes a run's payload (``spec.Run.payload``: plain data, the mission files' text
included, so a worker needs the package and nothing else), writes its inputs into a temporary
directory and runs the commands a user would run, each under :mod:`guard`:

- ``fly``: ``heli-sitl fly NAME.plan --json --seed N --scenario scenario.toml --no-baseline``
  (the plan with its expectations beside it, as in missions/);
- ``diagnose``: ``python -m heli_sitl.harness.campaign.jobs diagnose-flight`` (the concealed effects
  flown, the recording written), then ``heli-sitl diagnose flight.csv --json``;
- ``identify``: ``python -m heli_sitl.harness.campaign.jobs identify-flights`` (the sweeps flown),
  ``heli-sitl identify --sweep lat.csv lon.csv --json`` and ``heli-sitl hover-model --json`` (the
  Eq 51 model of the flown vehicle, the truth the identification is judged against).

It returns the result: ``status`` (pass, fail, crash, timeout, error), ``reason``, ``failures``,
``metrics`` (numbers, the deterministic outcome of the run) and facts about the execution (wall time,
worker, CPU costs). A crash of the vehicle is a result; so is a run killed at its time limit.
"""

from __future__ import annotations

import json
import math
import os
import shutil
import subprocess
import sys
import tempfile
import time
import tomllib
from pathlib import Path
from typing import Any

from heli_sitl.harness.campaign.guard import TIMEOUT_EXIT, TIMEOUT_LINE

STATUSES = ("pass", "fail", "crash", "timeout", "error")
GUARD_MODULE = "heli_sitl.harness.campaign.guard"
WORKERS_ENV = "HELI_SITL_CAMPAIGN_WORKERS"  # set on a local cluster's workers: how many share the CPUs
# one thread per run: the parallelism is the workers'
THREAD_ENV = {
    "OMP_NUM_THREADS": "1",
    "OPENBLAS_NUM_THREADS": "1",
    "MKL_NUM_THREADS": "1",
    "NUMBA_NUM_THREADS": "1",
}


class _TimeLimitError(Exception):
    pass


class _Steps:
    """The run's commands, each under the guard, sharing the run's time budget."""

    def __init__(self, workdir: Path, limit_s: float, cpus: set[int] | None) -> None:
        self.workdir = workdir
        self.deadline = time.monotonic() + limit_s
        self.cpus = cpus
        self.env = {**os.environ, **THREAD_ENV, "PYTHONUNBUFFERED": "1"}

    def run(self, args: list[str]) -> subprocess.CompletedProcess:
        left = self.deadline - time.monotonic()
        if left <= 0:
            raise _TimeLimitError
        cpus = ",".join(str(c) for c in sorted(self.cpus)) if self.cpus else "-"
        guard = [
            sys.executable,
            "-m",
            "heli_sitl.harness.campaign.guard",
            f"{left:.3f}",
            str(os.getpid()),
            cpus,
        ]
        cp = subprocess.run(
            [*guard, "--", sys.executable, *args],
            cwd=self.workdir,
            env=self.env,
            capture_output=True,
            text=True,
            check=False,
        )
        if cp.returncode == TIMEOUT_EXIT and TIMEOUT_LINE in cp.stderr:
            raise _TimeLimitError
        return cp


def worker_cpus() -> set[int] | None:
    """The CPUs of this worker's runs on a local cluster: worker i of N takes CPUs i, i + N, ...
    (one worker per core: each run keeps its core). None elsewhere (the worker's own affinity)."""
    n = os.environ.get(WORKERS_ENV)
    if not n:
        return None
    try:
        from distributed import get_worker

        index = int(get_worker().name)
    except (ImportError, ValueError, TypeError):
        return None
    cpus = sorted(os.sched_getaffinity(0))
    n_workers = int(n)
    if n_workers > len(cpus) or n_workers <= 0:
        return None
    return set(cpus[index % n_workers :: n_workers])


def stop_runs(run_ids: list[str]) -> int:
    """Stop the runs of ``run_ids`` this worker process is executing (SIGTERM to their guards, which
    take their process groups with them); how many. Dask cannot stop a running task: an interrupted
    campaign on an existing cluster calls this on every worker (``Client.run``)."""
    import psutil

    prefixes = tuple(f"heli-campaign-{r}-" for r in run_ids)
    n = 0
    for child in psutil.Process().children():
        try:
            if GUARD_MODULE in " ".join(child.cmdline()) and Path(child.cwd()).name.startswith(prefixes):
                child.terminate()
                n += 1
        except (psutil.NoSuchProcess, psutil.AccessDenied):
            pass
    return n


def _worker_name() -> str:
    try:
        from distributed import get_worker

        return str(get_worker().address)
    except (ImportError, ValueError):
        return f"local:{os.getpid()}"


def execute(payload: dict[str, Any], keep: str | None = None) -> dict[str, Any]:
    """Execute one run; its result (never raises for what the run itself does).

    ``keep``: a directory to leave the run's files in (the replay of one run), else a temporary one.
    """
    t0 = time.monotonic()
    started = time.time()
    workdir = Path(keep) if keep else Path(tempfile.mkdtemp(prefix=f"heli-campaign-{payload['run_id']}-"))
    workdir.mkdir(parents=True, exist_ok=True)
    cpus = worker_cpus()
    steps = _Steps(workdir, float(payload["timeout_s"]), cpus)
    result: dict[str, Any] = {"status": "error", "reason": "", "failures": [], "metrics": {}, "facts": {}}
    try:
        kind = payload["kind"]
        result.update({"fly": _fly, "diagnose": _diagnose, "identify": _identify}[kind](payload, steps))
    except _TimeLimitError:
        result.update(status="timeout", reason=f"killed at the time limit of {payload['timeout_s']:g} s")
    except Exception as exc:  # the run's own inputs or outputs: recorded, the campaign goes on
        result.update(status="error", reason=f"{type(exc).__name__}: {exc}")
    finally:
        if not keep:
            shutil.rmtree(workdir, ignore_errors=True)
    result["run_id"] = payload["run_id"]
    result["wall_s"] = time.monotonic() - t0
    result["started_unix_s"] = started
    result["worker"] = _worker_name()
    result["cpus"] = ",".join(str(c) for c in sorted(cpus)) if cpus else ""
    return result


def _last_error(stderr: str) -> str:
    lines = [ln for ln in stderr.strip().splitlines() if ln.strip()]
    for ln in reversed(lines):
        if "error:" in ln:
            return ln.split("error:", 1)[1].strip()
    return lines[-1].strip() if lines else ""


def _json_out(stdout: str) -> dict[str, Any] | None:
    start = stdout.find("{")
    if start < 0:
        return None
    try:
        return json.loads(stdout[start:])
    except json.JSONDecodeError:
        return None


def _finite(x: Any) -> bool:
    return isinstance(x, int | float) and not isinstance(x, bool) and math.isfinite(x)


# --- fly ------------------------------------------------------------------------------------------

# the fly report's numbers that describe the execution, not the flight (they differ run to run)
FLY_FACTS = ("wall_s", "realtime_factor")
SITL_FACTS = ("rtf", "cpu_us_per_step", "autopilot_cpu_us_per_frame", "pinned_cpu")
SITL_METRICS = (
    "freewheel_steps",
    "lockstep_steps",
    "resends",
    "stale_answers",
    "touchdowns",
    "hard_landings",
)


def fly_command(mission: str, seed: int, scenario: str, vehicle: str | None, baseline: bool) -> list[str]:
    """The arguments of ``heli-sitl fly`` for one run (after ``heli-sitl``)."""
    args = ["fly", f"{mission}.plan", "--json", "--seed", str(seed), "--scenario", scenario]
    if vehicle:
        args += ["--vehicle", vehicle]
    if not baseline:
        args.append("--no-baseline")
    return args


def fly_metrics(report: dict[str, Any], limits: dict[str, float]) -> tuple[dict[str, float], dict[str, Any]]:
    """(metrics, facts) of ``heli-sitl fly --json``: every top-level number and band duration, the
    lockstep counts, and ``limit_ratio_max`` (the largest metric / limit of the expectations)."""
    metrics: dict[str, float] = {}
    facts: dict[str, Any] = {}
    for k, v in report.items():
        if k in FLY_FACTS:
            facts[k] = v
        elif _finite(v):
            metrics[k] = float(v)
    for k, v in report.get("bands", {}).items():
        if _finite(v):
            metrics[f"band_{k}_s"] = float(v)
    sitl = report.get("sitl", {})
    for k in SITL_METRICS:
        if _finite(sitl.get(k)):
            metrics[k] = float(sitl[k])
    for k in SITL_FACTS:
        if k in sitl:
            facts[f"sitl_{k}" if not k.startswith("autopilot") else k] = sitl[k]
    ratios = [metrics[k] / lim for k, lim in limits.items() if k in metrics and _finite(lim) and lim > 0]
    if ratios:
        metrics["limit_ratio_max"] = max(ratios)
    return metrics, facts


def _fly(p: dict[str, Any], steps: _Steps) -> dict[str, Any]:
    name = p["mission"]
    files = p["files"]
    (steps.workdir / f"{name}.plan").write_text(files["plan"], encoding="utf-8")
    limits: dict[str, float] = {}
    if "expect" in files:
        (steps.workdir / f"{name}.expect.toml").write_text(files["expect"], encoding="utf-8")
        limits = tomllib.loads(files["expect"]).get("limits", {})
    if "baseline" in files:
        (steps.workdir / "baselines").mkdir(exist_ok=True)
        (steps.workdir / "baselines" / f"{name}.json").write_text(files["baseline"], encoding="utf-8")
    (steps.workdir / "scenario.toml").write_text(p["scenario_toml"], encoding="utf-8")
    vehicle = None
    if p.get("vehicle_toml"):
        vehicle = "vehicle.toml"
        (steps.workdir / vehicle).write_text(p["vehicle_toml"], encoding="utf-8")
    cp = steps.run(
        ["-m", "heli_sitl", *fly_command(name, p["seed"], "scenario.toml", vehicle, p["baseline"])]
    )
    report = _json_out(cp.stdout)
    out: dict[str, Any] = {"failures": []}
    if report is not None:
        out["metrics"], out["facts"] = fly_metrics(report, limits)
        out["failures"] = [str(f) for f in report.get("failures", [])]
    why = _last_error(cp.stderr)
    if cp.returncode == 0 and report is not None:
        out.update(status="pass", reason="")
    elif cp.returncode == 1 and report is not None:
        out.update(status="fail", reason="; ".join(out["failures"]))
    elif cp.returncode == 2 and why.startswith("flight failed:"):
        why = why.removeprefix("flight failed:").strip()
        out.update(status="crash" if why.startswith("crash") else "fail", reason=why)
        out["failures"] = [why]
    else:
        out.update(status="error", reason=why or f"heli-sitl fly exited with status {cp.returncode}")
    return out


# --- diagnose -------------------------------------------------------------------------------------


def _write_job(steps: _Steps, p: dict[str, Any]) -> None:
    (steps.workdir / "job.json").write_text(json.dumps(p), encoding="utf-8")
    if p.get("model_toml"):
        (steps.workdir / "model.toml").write_text(p["model_toml"], encoding="utf-8")
    if p.get("vehicle_toml"):
        (steps.workdir / "vehicle.toml").write_text(p["vehicle_toml"], encoding="utf-8")


def _flight(steps: _Steps, p: dict[str, Any], what: str) -> tuple[dict[str, Any], dict[str, Any] | None]:
    """Fly a run's recordings (a :mod:`jobs` command): (the job's answer, None), or (what it
    flew, the run's result when the flight ended it: an error, or a crash of the helicopter)."""
    _write_job(steps, p)
    cp = steps.run(["-m", "heli_sitl.harness.campaign.jobs", what, "job.json"])
    ans = _json_out(cp.stdout)
    if cp.returncode != 0 or ans is None:
        return {}, {
            "status": "error",
            "reason": _last_error(cp.stderr) or f"{what} exited with status {cp.returncode}",
        }
    if ans.get("lost"):
        return ans, {"status": "crash", "reason": ans["lost"], "failures": [ans["lost"]]}
    return ans, None


def diagnose_score(
    truth: list[dict[str, Any]], drift: dict[str, float], answer: dict[str, Any]
) -> dict[str, Any]:
    """Whether the diagnosis named what was concealed, and how well it fitted it.

    Concealed: one effect (``truth``), a parameter drift (``drift``: the flown vehicle's changed
    values; the diagnosis should name ``parameter:NAME``), or nothing (it should name nothing).
    Metrics: ``named_count``, ``correct`` (1/0), ``main_error_pct`` (the main parameter's error; for
    the wind effect the horizontal wind vector's), ``held_out_improvement``.
    """
    from heli_sitl.effects import CATALOG

    names = [e["name"] for e in answer.get("effects", [])]
    first = names[0] if names else ""
    metrics: dict[str, float] = {"named_count": float(len(names))}
    if truth:
        expected = truth[0]["name"]
    elif drift:
        expected = f"parameter:{next(iter(sorted(drift)))}"
    else:
        expected = ""
    correct = first == expected
    metrics["correct"] = float(correct)
    if correct and expected:
        fit = answer["effects"][0]
        found = fit["parameters"]
        if truth:
            t = truth[0]
            if expected == "wind":
                dn = found.get("wind_n_m_s", 0.0) - t.get("wind_n_m_s", 0.0)
                de = found.get("wind_e_m_s", 0.0) - t.get("wind_e_m_s", 0.0)
                err = (
                    100.0
                    * math.hypot(dn, de)
                    / math.hypot(t.get("wind_n_m_s", 0.0), t.get("wind_e_m_s", 0.0))
                )
            else:
                key = CATALOG[expected].main
                err = 100.0 * (found[key] - t[key]) / t[key] if t.get(key) else math.nan
        else:
            key = expected.split(":", 1)[1]
            err = 100.0 * (found[key] - drift[key]) / drift[key]
        metrics["main_error_pct"] = err
        if _finite(fit.get("held_out_improvement")):
            metrics["held_out_improvement"] = float(fit["held_out_improvement"])
    return {
        "metrics": metrics,
        "expected": expected or "(nothing)",
        "named": ",".join(names),
        "correct": correct,
    }


def _diagnose(p: dict[str, Any], steps: _Steps) -> dict[str, Any]:
    _flown, ended = _flight(steps, p, "diagnose-flight")
    if ended:
        return ended
    args = ["-m", "heli_sitl", "diagnose", "flight.csv", "--json", "--quiet"]
    if p.get("model_toml"):
        args += ["--vehicle", "model.toml"]
    cp = steps.run(args)
    ans = _json_out(cp.stdout)
    if cp.returncode != 0 or ans is None:
        return {
            "status": "error",
            "reason": _last_error(cp.stderr) or f"diagnose exited with {cp.returncode}",
        }
    score = diagnose_score(p["truth"]["effects"], p["truth"]["values"], ans)
    ok = score["correct"]
    reason = "" if ok else f"named {score['named'] or 'nothing'}, concealed {score['expected']}"
    return {
        "status": "pass" if ok else "fail",
        "reason": reason,
        "failures": [] if ok else [reason],
        "metrics": score["metrics"],
        "facts": {"named": score["named"], "expected": score["expected"], "verdict": ans.get("verdict", "")},
    }


# --- identify -------------------------------------------------------------------------------------

IDENTIFIED = ("L_bs", "M_as", "tau_e")
CR_MAX_PCT = 20.0  # docs/identify.md: the guidelines CR < 20 %, J_ave < 100
J_AVE_MAX = 100.0


def identify_score(ident: dict[str, Any], truth: dict[str, Any], tolerance_pct: float) -> dict[str, Any]:
    """Metrics and failures of a step-4 identification against the flown vehicle's Eq 51 model."""
    metrics: dict[str, float] = {}
    fails: list[str] = []
    params = ident.get("parameters", {})
    for k, d in params.items():
        if _finite(d.get("value")):
            metrics[k] = float(d["value"])
        if _finite(d.get("cr_bound_percent")):
            metrics[f"{k}_cr_pct"] = float(d["cr_bound_percent"])
    for k in IDENTIFIED:
        if k not in metrics:
            fails.append(f"{k}: not identified")
            continue
        if _finite(truth.get(k)) and truth[k]:
            err = 100.0 * (metrics[k] - truth[k]) / truth[k]
            metrics[f"{k}_error_pct"] = err
            if abs(err) > tolerance_pct:
                fails.append(f"{k} = {metrics[k]:.4g}, {err:+.1f} % from the model's {truth[k]:.4g}")
        cr = metrics.get(f"{k}_cr_pct", math.nan)
        if not cr <= CR_MAX_PCT:
            fails.append(f"{k}: Cramer-Rao bound {cr:.1f} % > {CR_MAX_PCT:g} %")
    j = ident.get("J_ave")
    if _finite(j):
        metrics["J_ave"] = float(j)
        if j > J_AVE_MAX:
            fails.append(f"J_ave = {j:.1f} > {J_AVE_MAX:g}")
    else:
        fails.append("J_ave: not computed")
    return {"metrics": metrics, "failures": fails}


def _identify(p: dict[str, Any], steps: _Steps) -> dict[str, Any]:
    flown, ended = _flight(steps, p, "identify-flights")
    if ended:
        return ended
    veh = ["--vehicle", "vehicle.toml"] if p.get("vehicle_toml") else []
    cp = steps.run(["-m", "heli_sitl", "identify", "--sweep", *flown["recordings"], *veh, "--json"])
    ident = _json_out(cp.stdout)
    if cp.returncode != 0 or ident is None:
        return {"status": "fail", "reason": _last_error(cp.stderr) or f"identify exited with {cp.returncode}"}
    cp = steps.run(["-m", "heli_sitl", "hover-model", *veh, "--json"])
    model = _json_out(cp.stdout)
    if cp.returncode != 0 or model is None:
        return {"status": "error", "reason": _last_error(cp.stderr) or "hover-model failed"}
    score = identify_score(ident, model.get("from_vehicle", {}), float(p["tolerance_pct"]))
    fails = score["failures"]
    return {
        "status": "fail" if fails else "pass",
        "reason": "; ".join(fails),
        "failures": fails,
        "metrics": score["metrics"],
    }
