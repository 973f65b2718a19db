"""The compiled kernels' first run: built before a command needs them, announced, interruptible.

numba compiles each kernel (:mod:`heli_sitl.compiled`) on its first call and keeps the machine
code in its cache (beside the sources, or in ``NUMBA_CACHE_DIR``); a later start loads it in about
a second. On a cold cache a command first builds the parts it needs (:data:`PARTS`), each in a
worker process (as many at a time as there are CPUs), and says so at once::

    heli-sitl run: compiling the flight model, first run only: about 72 s
    heli-sitl run:   the SITL (vehicle, effects, sensors, MAVLink frames) ...
    heli-sitl run:   the autopilot (estimator, control) ...
    heli-sitl run:   [1/2] the autopilot: compiled in 21.6 s
    heli-sitl run:   [2/2] the SITL: compiled in 70.3 s
    heli-sitl run: compiled in 70.4 s, kept for later runs

Ctrl-C (or SIGTERM) ends the workers at once; the cache keeps every kernel already finished. A
stamp beside the cache (the kernel sources' sizes and times, numba's and Python's versions: what
numba's own cache is keyed on) tells a warm cache without importing anything heavy, so a warm
start prints nothing. A compile no part covered (a kernel called with new argument types, a
command without a part) is announced by :func:`heli_sitl.compiled.announce` where it happens.

``python -m heli_sitl.warmup PART`` is the worker: it runs the part's kernels as the commands do
and reports each compile on stdout.
"""

from __future__ import annotations

import hashlib
import importlib.util
import json
import os
import re
import selectors
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

HEADER = "compiling the flight model, first run only"
PROG = "heli-sitl"  # who speaks in the progress lines (the command sets it: "heli-sitl run")


def _model() -> None:
    import numpy as np

    from heli_sitl.model import state as S
    from heli_sitl.model.integrate import simulate
    from heli_sitl.model.linearize import linearize
    from heli_sitl.model.params import load_vehicle
    from heli_sitl.model.trim import trim

    vehicle = load_vehicle()
    tr = trim(vehicle)  # trim, linearize, hover-model
    linearize(tr, vehicle.p)
    U = np.zeros((1, S.N_INPUTS))
    simulate(tr.x.copy(), U, vehicle.p, S.ext_neutral(), 1e-3, 1)  # simulate


def _sitl() -> None:
    import io

    from heli_sitl.effects import EffectSet
    from heli_sitl.model.params import load_vehicle
    from heli_sitl.sim.scenario import load_scenario
    from heli_sitl.sim.server import ServerOptions, SitlServer

    # built as `heli-sitl sim` builds it (its constructor runs every per-frame kernel), no socket; with
    # a telemetry log (its writes from Python: the recorder's other specialization)
    with tempfile.TemporaryDirectory() as tmp:
        options = ServerOptions(port=0, zenoh=False, report_s=0.0, tlog=Path(tmp) / "warm.tlog")
        srv = SitlServer(
            load_vehicle(), load_scenario(None), 1, options, log=io.StringIO(), effect_set=EffectSet()
        )
        if srv.tlog is not None:
            srv.tlog.close()


def _autopilot() -> None:
    from autopilot.core import Autopilot
    from heli_sitl.model.params import load_vehicle

    ap = Autopilot(load_vehicle())  # its constructor runs the estimator's and the controller's kernels
    ap.est.std()  # the health checks' (arming, failsafes)
    ap.est.horizontal_std()


def _diagnosis() -> None:
    import numpy as np

    from heli_sitl.diagnose.flight import FlightPlan, fly
    from heli_sitl.diagnose.run import diagnose
    from heli_sitl.effects import EffectSet
    from heli_sitl.model.params import load_vehicle

    vehicle = load_vehicle()  # the shortest flight it accepts, located and replayed (no fits: same kernels)
    diagnose(fly(vehicle, EffectSet(), FlightPlan(duration_s=14.0), seed=1), vehicle, candidates=[])
    from heli_sitl import inputmap as im

    direct = im.load("heli-sitl-direct")  # a log's inputs through its input map (the log readers)
    direct.apply(np.zeros((2, 4)))
    direct.apply_frame([0.0] * 4)


@dataclass(frozen=True)
class Part:
    """A group of kernels built together by one worker."""

    label: str  # what the progress lines call it
    warm: Callable[[], None]  # runs the kernels as the commands run them
    cpu_s: float  # its compile's CPU seconds on a cold cache (the announced estimate)


# the CPU seconds as measured on the two-CPU machine while it was busy (load 13 to 15), one part
# after the other in this order; a quiet machine is faster
PARTS: dict[str, Part] = {
    "sitl": Part("the SITL (vehicle, effects, sensors, MAVLink frames)", _sitl, 72.0),
    "autopilot": Part("the autopilot (estimator, control)", _autopilot, 21.0),
    "model": Part("the model commands (trim, linearize, simulate)", _model, 12.0),
    "diagnosis": Part("the diagnosis (replays along a recording)", _diagnosis, 29.0),
}


# --- the stamp: is the cache warm? -------------------------------------------------------------------
KERNEL_MODULE = re.compile(r"^from heli_sitl\.compiled import ", re.MULTILINE)


def _kernel_sources() -> list[Path]:
    """The modules that define compiled kernels (numba keys each kernel's cache on its own file)."""
    roots = [Path(__file__).resolve().parent]
    spec = importlib.util.find_spec("autopilot")
    if spec is not None and spec.submodule_search_locations:
        roots += [Path(p) for p in spec.submodule_search_locations]
    out = []
    for root in roots:
        for path in sorted(root.rglob("*.py")):
            try:
                if KERNEL_MODULE.search(path.read_text(encoding="utf-8")):
                    out.append(path)
            except OSError:
                continue
    return out


def fingerprint() -> str:
    """What a valid cache depends on: the kernel sources' sizes and times, numba, Python, the cache."""
    h = hashlib.sha256()
    h.update(sys.version.encode())
    numba = importlib.util.find_spec("numba")
    if numba is not None and numba.origin:  # its version file: a new numba invalidates its cache
        st = (Path(numba.origin).parent / "_version.py").stat()
        h.update(f"numba:{st.st_size}:{st.st_mtime_ns}\n".encode())
    h.update(os.environ.get("NUMBA_CACHE_DIR", "").encode())
    for path in _kernel_sources():
        st = path.stat()
        h.update(f"{path}:{st.st_size}:{st.st_mtime_ns}\n".encode())
    return h.hexdigest()


def _stamp_path() -> Path:
    cache = os.environ.get("NUMBA_CACHE_DIR")
    where = Path(cache) if cache else Path(__file__).resolve().parent / "__pycache__"
    return where / "heli_sitl-warm.json"


def built_parts(fp: str | None = None) -> set[str]:
    """The parts the stamp says are built for fingerprint ``fp`` (default: the sources' now)."""
    fp = fingerprint() if fp is None else fp
    try:
        d = json.loads(_stamp_path().read_text())
    except (OSError, ValueError):
        return set()
    return set(d.get("parts", ())) if d.get("fingerprint") == fp else set()


def _write_stamp(fp: str, parts: set[str]) -> None:
    path = _stamp_path()
    tmp = path.with_name(f"{path.name}.{os.getpid()}")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        parts = parts | built_parts(fp)  # another process may have built others meanwhile
        tmp.write_text(json.dumps({"fingerprint": fp, "parts": sorted(parts)}))
        os.replace(tmp, path)
    except OSError:  # a read-only install: numba caches elsewhere; we just check again next time
        pass


# --- building ---------------------------------------------------------------------------------------
def estimate_s(names: Sequence[str], jobs: int) -> float:
    """Wall seconds to build ``names`` on ``jobs`` workers (longest first, each on the freest)."""
    load = [0.0] * max(1, jobs)
    for cpu in sorted((PARTS[n].cpu_s for n in names), reverse=True):
        load[load.index(min(load))] += cpu
    return max(load)


def _jobs(n: int) -> int:
    try:
        cpus = len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        cpus = os.cpu_count() or 1
    return max(1, min(n, cpus))


class _Worker:
    """One part built in a child process; its report lines read as they come."""

    def __init__(self, name: str) -> None:
        self.name = name
        self.t0 = time.perf_counter()
        self.compiled = False
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "heli_sitl.warmup", name],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, stdin=subprocess.DEVNULL,
            start_new_session=True,  # Ctrl-C reaches us alone, and we end the workers
        )  # fmt: skip
        assert self.proc.stdout is not None
        self.fd = self.proc.stdout.fileno()
        self._buf = b""

    def read(self) -> list[str] | None:
        """The complete lines that arrived; None at the end of the output."""
        data = os.read(self.fd, 65536)
        if not data:
            return None
        self._buf += data
        *lines, self._buf = self._buf.split(b"\n")
        return [line.decode(errors="replace") for line in lines]

    def finish(self) -> tuple[int, str]:
        """Exit status and the last line of stderr."""
        err = self.proc.stderr.read().decode(errors="replace").strip() if self.proc.stderr else ""
        status = self.proc.wait()
        return status, err.splitlines()[-1] if err else f"exit status {status}"


def build(
    names: Sequence[str],
    prog: str,
    out: IO[str] | None = None,
    jobs: int | None = None,
    cold: bool | None = None,
) -> dict[str, Any]:
    """Build the parts ``names``, saying so on ``out`` (stderr).

    ``cold``: the cache is known to lack them (the stamp says so), so the first line is printed at
    once; otherwise (None: ask the stamp) it comes with the first compile a worker reports. Returns
    ``{"compiled": bool, "wall_s": float, "parts": {name: wall seconds}}``. A worker's failure is
    reported in one line and skipped (the command then compiles what it needs itself). Ctrl-C
    (KeyboardInterrupt) or SIGTERM ends the workers at once and is raised again.
    """
    out = sys.stderr if out is None else out
    names = list(dict.fromkeys(names))
    jobs = _jobs(len(names)) if jobs is None else jobs
    fp = fingerprint()
    if cold is None:
        cold = not set(names) <= built_parts(fp)
    result: dict[str, Any] = {"compiled": False, "wall_s": 0.0, "parts": {}}
    t0 = time.perf_counter()
    announced = False

    def say(text: str) -> None:
        print(f"{prog}: {text}", file=out, flush=True)

    def announce() -> None:
        nonlocal announced
        if not announced:
            announced = True
            say(f"{HEADER}: about {estimate_s(names, jobs):.0f} s")

    if cold:
        announce()
    pending, running = list(names), []
    sel = selectors.DefaultSelector()
    finished = 0
    old_term = _raise_on_sigterm()
    try:
        while pending or running:
            while pending and len(running) < jobs:
                w = _Worker(pending.pop(0))
                running.append(w)
                sel.register(w.fd, selectors.EVENT_READ, w)
            for key, _ in sel.select(timeout=1.0):
                w = key.data
                lines = w.read()
                if lines is not None:
                    if not w.compiled and any(line.startswith("compile ") for line in lines):
                        w.compiled = result["compiled"] = True
                        announce()
                        say(f"  {PARTS[w.name].label} ...")
                    continue
                sel.unregister(w.fd)
                running.remove(w)
                status, last = w.finish()
                finished += 1
                wall = time.perf_counter() - w.t0
                label = PARTS[w.name].label
                if status != 0:
                    say(f"compiling {label} failed ({last}); it compiles on first use instead")
                    continue
                result["parts"][w.name] = wall
                _write_stamp(fp, {w.name})
                if announced:
                    what = "compiled" if w.compiled else "loaded, nothing to compile"
                    say(f"  [{finished}/{len(names)}] {label.split(' (')[0]}: {what} in {wall:.1f} s")
    except BaseException:
        for w in running:
            w.proc.kill()
        for w in running:
            w.proc.wait()
        raise
    finally:
        sel.close()
        if old_term is not None:
            signal.signal(signal.SIGTERM, old_term)
    result["wall_s"] = time.perf_counter() - t0
    if result["compiled"]:
        say(f"compiled in {result['wall_s']:.1f} s, kept for later runs")
    elif announced:
        say(f"the cache was complete: nothing compiled ({result['wall_s']:.1f} s)")
    return result


def _raise_on_sigterm() -> Any:
    """SIGTERM raises SystemExit(143) while the workers run (so they are ended too); the old handler.
    None off the main thread, where signals cannot be handled."""

    def _term(signum: int, frame: Any) -> None:
        raise SystemExit(128 + signum)

    try:
        return signal.signal(signal.SIGTERM, _term)
    except ValueError:
        return None


def ensure(names: Sequence[str], prog: str, out: IO[str] | None = None) -> None:
    """Build the parts ``names`` unless the stamp says the cache holds them (then: nothing at all)."""
    if not names:
        return
    todo = [n for n in names if n not in built_parts(fingerprint())]
    if todo:
        build(todo, prog, out, cold=True)


def _worker(name: str) -> int:
    """Run part ``name``'s kernels, reporting each compile on stdout as ``compile MODULE``."""
    from heli_sitl import compiled

    compiled.on_compile = lambda module: print(f"compile {module}", flush=True)
    PARTS[name].warm()
    return 0


if __name__ == "__main__":
    if len(sys.argv) != 2 or sys.argv[1] not in PARTS:
        sys.exit(f"usage: python -m heli_sitl.warmup {{{','.join(PARTS)}}}")
    sys.exit(_worker(sys.argv[1]))
