"""One mission flown through the SITL and an autopilot, the harness acting as the ground station.

The SITL (``heli-sitl sim``) records the flight's ground truth (its CSV recorder, 50 rows a
simulated second); the ground station (:class:`heli_sitl.harness.gcs.GroundStation`) uploads the
mission, arms, starts it, lands the vehicle when the mission ends in the air, waits for the disarm,
and keeps every message it received in a telemetry log. Those two files are all the scoring reads
(:mod:`heli_sitl.harness.record`, :mod:`heli_sitl.harness.metrics`), so any autopilot that speaks
the PX4 simulator protocol to the SITL and MAVLink to ground stations is flown and scored the same
way (docs/harness.md).

The autopilot is the bundled one (``heli-autopilot --gcs-sync``, over a Unix-domain socket by
default) or a command given by the user (:class:`AutopilotCommand`), which connects to the SITL's
TCP port as a client, as PX4 connects to 4560 + instance.
"""

from __future__ import annotations

import os
import shlex
import shutil
import sys
import tempfile
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from heli_sitl.harness.gcs import GroundStation
from heli_sitl.mavlink import mavlink

WALL_TIMEOUT_S = 600.0
# wall seconds the SITL (and the bundled autopilot) have to start, and to stop: a cold Python start
# that loads the compiled kernels takes a few seconds on a quiet machine and can pass a minute on a
# busy one, as can writing the truth recording at the end; a process that exits is reported at once
START_TIMEOUT_S = 180.0
# wall seconds between two heartbeats (1 Hz of simulated time) before the autopilot counts as hung: a
# busy machine can slow a flight below a tenth of real time for a while
BEAT_TIMEOUT_S = 60.0
TRUTH_RATE_HZ = 50.0  # rows a simulated second of the SITL's ground-truth recording
TRUTH_FILE = "truth.csv"
GCS_FILE = "gcs.tlog"
PX4_SIM_PORT = 4560  # PX4's simulator port (TCP, + instance); PX4 connects to it as a client
PX4_GCS_PORT = 14550  # where PX4 sends its ground-station link (UDP)
# the placeholders an autopilot command may hold, with what they become
PLACEHOLDERS = {
    "sim_host": "the SITL's address (127.0.0.1)",
    "sim_port": "the SITL's TCP port",
    "gcs_host": "the ground station's address (127.0.0.1)",
    "gcs_port": "the ground station's UDP port (send telemetry there)",
    "instance": "the instance number",
    "log_dir": "the flight's log directory",
    "python": "the Python interpreter running heli-sitl",
}


class FlightError(Exception):
    """A flight that cannot start: a bad autopilot command, a port in use (one line, exit 2)."""


@dataclass
class AutopilotCommand:
    """A user's autopilot: a command line with placeholders (:data:`PLACEHOLDERS`), ``{name}``."""

    text: str
    instance: int = 0
    sim_port: int | None = None  # None: PX4_SIM_PORT + instance; 0: a free port
    gcs_port: int | None = None  # None: PX4_GCS_PORT; 0: a free port

    def __post_init__(self) -> None:
        try:
            words = shlex.split(self.text)
        except ValueError as exc:
            raise FlightError(f"--autopilot: {exc}") from None
        if not words:
            raise FlightError("--autopilot: the command is empty")
        for w in words:
            try:
                w.format_map(dict.fromkeys(PLACEHOLDERS, ""))
            except KeyError as exc:
                known = ", ".join("{" + k + "}" for k in PLACEHOLDERS)
                msg = f"--autopilot: unknown placeholder {{{exc.args[0]}}} (known: {known})"
                raise FlightError(msg) from None
            except (ValueError, IndexError) as exc:
                raise FlightError(f"--autopilot: {exc} in {w!r} (write {{{{ and }}}} for braces)") from None
        self.words = words

    def argv(self, values: dict[str, Any]) -> list[str]:
        return [w.format_map(values) for w in self.words]


@dataclass
class FlightResult:
    ok: bool
    reason: str = ""
    log_dir: Path | None = None
    statustext: list[str] = field(default_factory=list)
    wall_s: float = 0.0
    sim_s: float = 0.0
    cpu: int | None = None  # the CPU both processes were pinned to (None: any)
    sitl: dict = field(default_factory=dict)  # the SITL's summary, with the autopilot's CPU per frame
    streams: dict[int, int | None] = field(default_factory=dict)  # SET_MESSAGE_INTERVAL results
    autopilot: str = "bundled"  # "bundled" or the command line run
    messages: list = field(default_factory=list)  # the ground station's, timed (GroundStation.messages)

    @property
    def truth_path(self) -> Path:
        assert self.log_dir is not None
        return self.log_dir / TRUTH_FILE

    @property
    def gcs_path(self) -> Path:
        assert self.log_dir is not None
        return self.log_dir / GCS_FILE


def shared_cpu() -> int | None:
    """The CPU both lockstep processes share: the last one this process may run on.

    Each lockstep frame crosses between the two processes twice; on one core that hand-off costs a
    few microseconds, across cores it wakes an idle core each way (see docs/sim.md, bench_lockstep).
    """
    try:
        return max(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        return None


def pin_by_load(n_cpu: int, load: float) -> bool:
    """Whether both lockstep processes should share one CPU, given the CPUs they may use and the
    one-minute load average: yes on one CPU, or when fewer than one CPU is left idle."""
    return n_cpu < 2 or load > n_cpu - 1.0


def lockstep_cpu(pin: bool | None) -> int | None:
    """The CPU to pin both lockstep processes to, or None to let them run on any.

    ``pin`` None chooses by the machine's load (:func:`pin_by_load`): on a quiet machine with two
    CPUs or more each process runs on its own CPU and the autopilot's work after its answer (flight
    log, ground stations) overlaps the SITL's step; on a busy one the hand-off between two CPUs waits
    for CPUs that other work holds, and one shared CPU is faster (docs/autopilot.md, "Loop speed").
    """
    if pin is None:
        try:
            pin = pin_by_load(len(os.sched_getaffinity(0)), os.getloadavg()[0])
        except (AttributeError, OSError):
            return None
    return shared_cpu() if pin else None


@contextmanager
def _environment(values: dict[str, str]) -> Iterator[None]:
    """``os.environ`` with ``values`` added while a child is started (the child inherits them)."""
    old = {k: os.environ.get(k) for k in values}
    os.environ.update(values)
    try:
        yield
    finally:
        for k, v in old.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def _start(
    sitl_args: list[str],
    autopilot: AutopilotCommand | None,
    gcs: GroundStation,
    log_dir: Path,
    sock_dir: Path | None,
    cpu: int | None,
    connect_timeout: float,
    autopilot_log: bool,
    inputs: str | None = None,
):
    """The SITL and the autopilot, started and connected (``heli_sitl.harness.launch``); with
    ``inputs`` the bundled autopilot mixes its outputs for that input map (``--mixer``)."""
    from heli_sitl.harness import launch

    if autopilot is None:
        # the SITL waits for the bundled autopilot's first answer: no frame is free-wheeled before
        # it, so a flight starts from frame 0 however busy the machine and one seed is one flight
        sitl_args = [*sitl_args, "--no-freewheel"]
        ap_args = ["--gcs-bind", "0", "--gcs-target", f"127.0.0.1:{gcs.port}", "--gcs-sync"]
        if autopilot_log:
            ap_args += ["--log", str(log_dir / "autopilot")]
        if inputs is not None:
            ap_args += ["--mixer", inputs]
        return launch.start_pair(
            sitl_args, ap_args, unix_path=sock_dir / "sitl.sock" if sock_dir is not None else None,
            sitl_console=log_dir / "sitl.out", autopilot_console=log_dir / "autopilot.out", cpu=cpu,
            timeout=max(connect_timeout, START_TIMEOUT_S),
        )  # fmt: skip
    port = autopilot.sim_port if autopilot.sim_port is not None else PX4_SIM_PORT + autopilot.instance
    holder: list[launch.Pair] = []

    def on_event(ev: dict[str, Any]) -> None:  # the autopilot's CPU time when lockstep begins
        if ev.get("event") == "lockstep" and holder and holder[0].ap_cpu_at_lockstep is None:
            holder[0].ap_cpu_at_lockstep = holder[0].autopilot.cpu_s()

    sitl = launch.start_sitl(
        *sitl_args, port=port, console=log_dir / "sitl.out", cpu=cpu, on_event=on_event,
        timeout=START_TIMEOUT_S,
    )  # fmt: skip
    values = {
        "sim_host": "127.0.0.1", "sim_port": sitl.port, "gcs_host": "127.0.0.1", "gcs_port": gcs.port,
        "instance": autopilot.instance, "log_dir": str(log_dir), "python": sys.executable,
    }  # fmt: skip
    env = {f"HELI_SITL_{k.upper()}": str(v) for k, v in values.items() if k != "python"}
    env["PX4_SIM_HOST_ADDR"] = "127.0.0.1"
    try:
        with _environment(env):
            child = launch._spawn("the autopilot", autopilot.argv(values), log_dir / "autopilot.out", cpu)
    except OSError as exc:
        sitl.kill()
        raise launch.LaunchError(f"the autopilot command cannot start: {exc.strerror or exc}") from None
    pair = launch.Pair(sitl, child)
    holder.append(pair)
    if sitl.count("lockstep"):
        pair.ap_cpu_at_lockstep = child.cpu_s()
    try:
        launch.wait_connected(sitl, child, connect_timeout)
    except BaseException:
        pair.kill()
        raise
    return pair


def fly(
    items: list,
    scenario: Path | None,
    seed: int | None,
    speed: str,
    log_dir: Path,
    max_sim_s: float,
    pin: bool | None = None,
    tcp: bool = False,
    vehicle: Path | None = None,
    autopilot: AutopilotCommand | None = None,
    connect_timeout: float = 60.0,
    autopilot_log: bool = False,
    inputs: str | None = None,
) -> FlightResult:
    """Fly the mission ``items``: both processes started and stopped here, the records in ``log_dir``.

    With ``pin`` the SITL and the autopilot share one CPU, without it they run on any; None chooses
    by the machine's load (:func:`lockstep_cpu`). The bundled autopilot talks to the SITL over a
    Unix-domain socket in a private temporary directory, or with ``tcp`` over TCP loopback as an
    external autopilot does (docs/sim.md, "Transport"); ``autopilot_log`` keeps its own flight log.
    ``connect_timeout``: wall seconds the autopilot has to connect to the SITL, and then to send its
    first heartbeat. ``inputs``: the SITL reads the actuator outputs through this input map (its
    ``--inputs``), and the bundled autopilot mixes its outputs for it. Raises
    :class:`heli_sitl.harness.launch.LaunchError` when a process does not start or the autopilot does
    not connect, :class:`FlightError` when the ground station's port is taken.
    """
    log_dir.mkdir(parents=True, exist_ok=True)
    t0 = time.monotonic()
    csv_rate = f"{TRUTH_RATE_HZ:g}"
    sitl_args = ["--speed", speed, "--no-zenoh", "--csv", str(log_dir / TRUTH_FILE), "--csv-rate", csv_rate]
    if scenario is not None:
        sitl_args += ["--scenario", str(scenario)]
    if seed is not None:
        sitl_args += ["--seed", str(seed)]
    if vehicle is not None:
        sitl_args += ["--vehicle", str(vehicle)]
    if inputs is not None:
        sitl_args += ["--inputs", inputs]
    gcs_port = 0
    if autopilot is not None:
        gcs_port = autopilot.gcs_port if autopilot.gcs_port is not None else PX4_GCS_PORT
    try:
        gcs = GroundStation(gcs_port, tlog=log_dir / GCS_FILE)
    except OSError as exc:
        raise FlightError(f"ground station port {gcs_port}: {exc.strerror or exc}") from None
    sock_dir = None if (tcp or autopilot is not None) else Path(tempfile.mkdtemp(prefix="heli-sitl-"))
    pair = None
    res = FlightResult(ok=False, log_dir=log_dir)
    res.autopilot = "bundled" if autopilot is None else autopilot.text
    try:
        cpu = res.cpu = lockstep_cpu(pin)
        pair = _start(
            sitl_args, autopilot, gcs, log_dir, sock_dir, cpu, connect_timeout, autopilot_log, inputs
        )
        _session(gcs, pair, items, max_sim_s, t0, res, connect_timeout)
        return res
    finally:
        res.sim_s = gcs.sim_ms / 1000.0
        res.wall_s = time.monotonic() - t0
        res.statustext = list(gcs.status)
        res.messages = gcs.messages
        if pair is not None:
            try:
                res.sitl = pair.stop(START_TIMEOUT_S)  # the SITL writes its recordings as it stops
            except Exception:  # a SITL that died gives no summary: the flight's result says why
                pair.kill()
        gcs.close()
        if sock_dir is not None:
            shutil.rmtree(sock_dir, ignore_errors=True)


def _session(
    gcs: GroundStation, pair, items: list, max_sim_s: float, t0: float, res: FlightResult, first_beat_s: float
) -> None:
    """The ground station's part: streams, upload, arm, start, land at the end, wait for the disarm.

    Every step happens between an autopilot heartbeat and our answering heartbeat: an autopilot that
    waits for ours (the bundled one's --gcs-sync) then takes each command at the same simulated time
    on every run, so the same seed flies the same flight; one that does not wait gets them when
    they arrive. Answering every heartbeat also keeps the ground-station link alive in simulated
    time at any simulation speed.
    """
    sitl, ap = pair.sitl, pair.autopilot

    def dead() -> str:
        if not ap.alive():
            return f"the autopilot exited (status {ap.proc.returncode}): {_last_line(ap)}"
        if not sitl.alive():
            return f"the SITL exited (status {sitl.proc.returncode}): {_last_line(sitl)}"
        return ""

    end = time.monotonic() + first_beat_s
    while not gcs.next_beat(min(1.0, first_beat_s)):
        if dead():
            res.reason = dead()
            return
        if time.monotonic() > end:
            res.reason = (
                f"no heartbeat from the autopilot within {first_beat_s:g} s of connecting to the SITL "
                f"(does it send its ground-station link to 127.0.0.1:{gcs.port}?)"
            )
            return
    res.streams = gcs.request_streams()
    ok, why = gcs.upload(items)
    if not ok:
        res.reason = why
        return
    gcs.heartbeat()
    # arm when the pre-arm checks pass (the estimator converges in the first seconds)
    while True:
        if not gcs.next_beat(BEAT_TIMEOUT_S):
            res.reason = dead() or "the autopilot stopped sending heartbeats"
            return
        r = gcs.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1.0)
        if r == mavlink.MAV_RESULT_ACCEPTED:
            break
        if gcs.sim_ms > 60000 or time.monotonic() - t0 > WALL_TIMEOUT_S:
            res.reason = f"arming refused: {gcs.status[-1] if gcs.status else 'no answer'}"
            return
        gcs.heartbeat()
    r = gcs.command(mavlink.MAV_CMD_MISSION_START, 0.0, float(len(items) - 1))
    gcs.heartbeat()
    if r != mavlink.MAV_RESULT_ACCEPTED:
        res.reason = f"mission start refused ({r})"
        return
    t_start = gcs.sim_ms
    land_sent = False
    flown = False
    while True:
        if not gcs.next_beat(BEAT_TIMEOUT_S):
            res.reason = dead() or "the autopilot stopped sending heartbeats"
            return
        flown = flown or gcs.airborne
        if flown and not gcs.armed:
            gcs.heartbeat()
            break
        in_air = gcs.landed == mavlink.MAV_LANDED_STATE_IN_AIR
        if gcs.mission_complete and gcs.armed and not land_sent and in_air:
            land_sent = gcs.command(mavlink.MAV_CMD_NAV_LAND) == mavlink.MAV_RESULT_ACCEPTED
        gcs.heartbeat()
        if (gcs.sim_ms - t_start) / 1000.0 > max_sim_s:
            res.reason = f"timeout: not landed and disarmed after {max_sim_s:.0f} s of simulated time"
            return
        if time.monotonic() - t0 > WALL_TIMEOUT_S:
            res.reason = "timeout: wall-clock limit"
            return
        if dead():
            res.reason = "during the flight " + dead()
            return
    res.ok = True


def _last_line(child) -> str:
    lines = child.console_text().strip().splitlines()
    return lines[-1] if lines else "no output"
