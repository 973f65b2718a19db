"""The campaign engine: a Dask cluster runs the runs, the table records them, the terminal follows.

By default a ``distributed.LocalCluster`` on this machine: one worker process per CPU (one thread
each; worker i of N gives its runs CPUs i, i + N, ...), every address on 127.0.0.1, no dashboard,
started and stopped here. With ``scheduler`` the runs go to an existing cluster (``dask scheduler``
and ``dask worker`` processes whose environment has this package installed).

Every run is one task (:func:`runner.execute`). Dask retries a task whose worker died on another
worker; the table records each run id once. A run's own failures (crash, time limit, bad output) are
rows; a run lost with its workers more often than Dask allows is not recorded (``--resume`` retries
it). Ctrl-C (or SIGTERM) cancels what is left, stops the cluster and the runs' processes, keeps the
table, and returns :data:`INTERRUPTED`.
"""

from __future__ import annotations

import json
import logging
import math
import os
import signal
import sys
import time
import uuid
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TextIO

from heli_sitl.harness.campaign import runner
from heli_sitl.harness.campaign.spec import Campaign, Run
from heli_sitl.harness.campaign.table import JOURNAL, ResultTable, make_row

INTERRUPTED = 130
PIPE_INTERVAL_S = 30.0
TTY_INTERVAL_S = 0.5
POLL_S = 0.05  # how often the loop looks for finished runs when none is ready
MANIFEST = "campaign.json"


class EngineError(RuntimeError):
    """The campaign could not run (no scheduler, no workers, a worker without the package)."""


def _fmt_s(s: float) -> str:
    if not math.isfinite(s):
        return "-"
    s = round(s)
    if s < 60:
        return f"{s}s"
    if s < 3600:
        return f"{s // 60}m{s % 60:02d}s"
    return f"{s // 3600}h{s % 3600 // 60:02d}m"


@dataclass
class Progress:
    """The progress line: refreshed in place on a terminal, a line every ``interval`` s on a pipe."""

    name: str
    total: int
    stream: TextIO = field(default_factory=lambda: sys.stderr)
    interval: float | None = None
    done: int = 0
    failed: int = 0
    skipped: int = 0
    running: int = 0
    t0: float = field(default_factory=time.monotonic)
    _last: float = 0.0
    _shown: bool = False

    def __post_init__(self) -> None:
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        if self.interval is None:
            self.interval = TTY_INTERVAL_S if self.tty else PIPE_INTERVAL_S

    def line(self) -> str:
        elapsed = time.monotonic() - self.t0
        new = self.done - self.skipped
        left = self.total - self.done
        eta = elapsed / new * left if new > 0 else math.inf
        return (
            f"campaign {self.name}: {self.done}/{self.total} done, {self.failed} failed, "
            f"{self.running} running, {_fmt_s(elapsed)} elapsed, ETA {_fmt_s(eta) if left else '0s'}"
        )

    def show(self, force: bool = False) -> None:
        now = time.monotonic()
        if not force and now - self._last < (self.interval or 0.0):
            return
        self._last = now
        if self.tty:
            self.stream.write("\r\x1b[K" + self.line())
            self._shown = True
        else:
            self.stream.write(self.line() + "\n")
        self.stream.flush()

    def say(self, text: str) -> None:
        """A line above the progress line."""
        if self.tty and self._shown:
            self.stream.write("\r\x1b[K")
        self.stream.write(text + "\n")
        if self.tty and self._shown:
            self.stream.write(self.line())
        self.stream.flush()

    def end(self) -> None:
        if self.tty:
            self.stream.write("\r\x1b[K" + self.line() + "\n")
        else:
            self.stream.write(self.line() + "\n")
        self.stream.flush()


def _executing(dask_scheduler=None) -> int:  # runs on the scheduler
    return sum(len(ws.executing) for ws in dask_scheduler.workers.values())


@dataclass
class Outcome:
    """What a campaign invocation did."""

    recorded: int = 0  # rows added now
    skipped: int = 0  # already in the table (--resume)
    lost: int = 0  # runs Dask gave up on (their workers kept dying): not recorded
    interrupted: bool = False
    table: ResultTable | None = None


def prepare_dir(campaign: Campaign, out: Path, resume: bool) -> ResultTable:
    """The campaign directory: a fresh one, or (``resume``) one this campaign file's runs are in."""
    if (out / JOURNAL).is_file() and not resume:
        n = sum(1 for _ in open(out / JOURNAL, encoding="utf-8"))
        raise EngineError(
            f"{out} already holds the results of {n} runs: --resume continues them, or choose another --out"
        )
    if resume and (out / MANIFEST).is_file():
        try:
            old = json.loads((out / MANIFEST).read_text(encoding="utf-8"))
        except (OSError, ValueError):
            old = {}
        if old.get("kind") not in (None, campaign.kind):
            raise EngineError(f"{out} holds a {old.get('kind')} campaign, not a {campaign.kind} one")
    out.mkdir(parents=True, exist_ok=True)
    (out / "spec.toml").write_text(campaign.text, encoding="utf-8")
    manifest = {
        "name": campaign.name,
        "kind": campaign.kind,
        "spec": str(campaign.path),
        "spec_digest": campaign.spec_digest,
        "runs": len(campaign.runs),
        "run_ids": [r.run_id for r in campaign.runs],
    }
    tmp = out / (MANIFEST + ".tmp")
    tmp.write_text(json.dumps(manifest, indent=1), encoding="utf-8")
    os.replace(tmp, out / MANIFEST)
    return ResultTable(out)


class _Cluster:
    """A Dask client on a local cluster (started here) or an existing scheduler."""

    def __init__(self, workers: int | None, scheduler: str | None) -> None:
        import dask
        from distributed import Client, LocalCluster

        for name in ("distributed", "tornado"):
            logging.getLogger(name).setLevel(logging.CRITICAL)
        self.cluster = None
        self.local = scheduler is None
        dask.config.set({"distributed.scheduler.allowed-failures": 3})
        if scheduler is None:
            n = workers or len(os.sched_getaffinity(0))
            old = signal.signal(signal.SIGINT, signal.SIG_IGN)  # the workers ignore the terminal's Ctrl-C
            try:
                self.cluster = LocalCluster(
                    n_workers=n,
                    threads_per_worker=1,
                    processes=True,
                    host="127.0.0.1",
                    scheduler_port=0,
                    dashboard_address=None,  # no dashboard; the HTTP servers (health, metrics) on any
                    # loopback port, not 8787, which another cluster may hold
                    scheduler_kwargs={"dashboard_address": "127.0.0.1:0"},
                    worker_dashboard_address="127.0.0.1:0",
                    silence_logs=logging.CRITICAL,
                    env={runner.WORKERS_ENV: str(n)},
                )
                self.client = Client(self.cluster)
            finally:
                signal.signal(signal.SIGINT, old)
        else:
            try:
                self.client = Client(scheduler, timeout=20)
            except (OSError, TimeoutError) as exc:
                raise EngineError(f"cannot reach the Dask scheduler at {scheduler}: {exc}") from None
            try:
                self.client.wait_for_workers(1, timeout=60)
            except TimeoutError:
                self.client.close()
                raise EngineError(f"the Dask scheduler at {scheduler} has no worker (waited 60 s)") from None

    def executing(self) -> int | None:
        try:
            return int(self.client.run_on_scheduler(_executing))
        except Exception:  # an old or restricted scheduler: no count
            return None

    def close(self) -> None:
        try:
            self.client.close(timeout=10)
        finally:
            if self.cluster is not None:
                self.cluster.close(timeout=20)


def run_campaign(
    campaign: Campaign,
    table: ResultTable,
    workers: int | None = None,
    scheduler: str | None = None,
    stream: TextIO | None = None,
    on_row: Callable[[dict[str, Any]], None] | None = None,
    progress_interval: float | None = None,
) -> Outcome:
    """Run every run of ``campaign`` not yet in ``table``; rows are recorded as runs finish."""
    from distributed import as_completed
    from distributed.client import FutureCancelledError

    stream = stream or sys.stderr
    out = Outcome(table=table)
    todo: list[Run] = [r for r in campaign.runs if r.run_id not in table]
    out.skipped = len(campaign.runs) - len(todo)
    prog = Progress(campaign.name, len(campaign.runs), stream, progress_interval)
    prog.done = prog.skipped = out.skipped
    prog.failed = sum(
        1 for r in campaign.runs if r.run_id in table and not table.rows[r.run_id].get("passed")
    )
    if not todo:
        prog.end()
        return out
    previous = signal.signal(signal.SIGTERM, _raise_interrupt)
    previous_int = signal.getsignal(signal.SIGINT)
    cluster = None
    futures: dict[Any, Run] = {}
    try:
        cluster = _Cluster(workers, scheduler)
        token = uuid.uuid4().hex[:8]
        for r in todo:
            f = cluster.client.submit(
                runner.execute, r.payload, key=f"heli-run-{r.run_id}-{token}", pure=False
            )
            futures[f] = r
        ready = as_completed(list(futures), with_results=False)
        prog.running = 0
        prog.show(force=True)
        last_count = 0.0
        while futures:
            done = ready.next_batch(block=False)
            if not done:
                time.sleep(POLL_S)
            for f in done:
                r = futures.pop(f)
                try:
                    result = f.result()
                except (FutureCancelledError, Exception) as exc:
                    if type(exc).__name__ == "KilledWorker":
                        out.lost += 1
                        prog.say(
                            f"  lost {r.run_id}: its workers died while running it (--resume retries it)"
                        )
                        continue
                    raise EngineError(
                        f"run {r.run_id} could not be executed on the cluster: {exc!r}"
                    ) from None
                row = make_row(campaign.kind, r.labels, result)
                if table.add(row):
                    out.recorded += 1
                    prog.done += 1
                    if not row["passed"]:
                        prog.failed += 1
                        prog.say(_describe(row))
                    if on_row is not None:
                        on_row(row)
            now = time.monotonic()
            if now - last_count >= (prog.interval or 1.0) or not futures:
                n = cluster.executing()
                left = len(futures)
                prog.running = min(left, n) if n is not None else min(left, _threads(cluster))
                last_count = now
            prog.show()
    except KeyboardInterrupt:
        out.interrupted = True
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        if cluster is not None:
            try:
                cluster.client.cancel(list(futures), force=True)
                if not cluster.local:  # the local workers stop with their cluster; remote ones do not
                    cluster.client.run(runner.stop_runs, [r.run_id for r in futures.values()])
            except Exception:
                pass
    finally:
        signal.signal(signal.SIGTERM, previous)
        if cluster is not None:
            try:
                cluster.close()
            except Exception:
                pass
        table.flush()
        if out.interrupted:
            signal.signal(signal.SIGINT, previous_int)
    prog.running = 0
    if not out.interrupted:
        prog.end()
    elif prog.tty:
        stream.write("\r\x1b[K")
        stream.flush()
    return out


def _threads(cluster: _Cluster) -> int:
    try:
        return sum(cluster.client.nthreads().values())
    except Exception:
        return 0


def _raise_interrupt(_signum: int, _frame: object) -> None:
    raise KeyboardInterrupt


def describe_labels(row: dict[str, Any]) -> str:
    """The run's parameters in a few words."""
    parts = [str(row.get("mission"))]
    for k, short in (("seed", "seed"), ("turbulence_sigma_m_s", "sigma"), ("wind_speed_m_s", "wind")):
        v = row.get(k)
        if v is not None and not (isinstance(v, float) and math.isnan(v)):
            parts.append(f"{short} {v:g}" if isinstance(v, float) else f"{short} {v}")
    for k in ("sensors", "vehicle", "effects"):
        v = row.get(k)
        if v not in (None, "", "default", "nominal", "none"):
            parts.append(str(v))
    return " ".join(parts)


def _describe(row: dict[str, Any]) -> str:
    reason = row.get("reason") or ""
    if len(reason) > 160:
        reason = reason[:157] + "..."
    return f"  {row['status']:<7} {describe_labels(row)} ({row['run_id']}): {reason}"
