"""``heli-sitl fly MISSION``: fly a QGroundControl plan through the SITL and the autopilot, report metrics.

Starts ``heli-sitl sim`` and ``heli-autopilot`` as two processes (``heli_sitl.harness.launch``),
acts as a ground station over
MAVLink (uploads the mission, arms, starts it, lands it when it ends in the air), stops both, and
prints the metrics of the flight. The scenario and expectations beside the plan
(``NAME.scenario.toml``, ``NAME.expect.toml``) and its baseline (``baselines/NAME.json``) are used
when present. Exit status: 0 flown and expectations met, 1 expectations or baseline not met, 2 the
flight failed (refused mission, arming refused, timeout, crash) or bad input.
"""

from __future__ import annotations

import json
import math
import os
import shutil
import socket
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

from heli_sitl.cli import CliError
from heli_sitl.mavlink import mavlink

WALL_TIMEOUT_S = 600.0


def add_parser(sub, name: str) -> None:
    p = sub.add_parser(name, help="fly a mission through the SITL and the autopilot; print its metrics")
    p.add_argument("mission", metavar="MISSION", help="QGroundControl .plan file")
    p.add_argument("--speed", default="max", help="simulation speed: 1, K or max (default max)")
    p.add_argument(
        "--scenario", metavar="FILE", help="scenario TOML (default: NAME.scenario.toml beside the plan)"
    )
    p.add_argument("--seed", type=int, help="random seed (default: the scenario's)")
    p.add_argument("--json", action="store_true", help="print the metrics as JSON")
    p.add_argument("--log", metavar="DIR", help="keep the flight log in DIR (default: a temporary directory)")
    p.add_argument(
        "--max-time", type=float, metavar="S", help="simulated-time limit (default: expectations x1.5)"
    )
    p.add_argument("--no-baseline", action="store_true", help="do not compare with the committed baseline")
    pin = p.add_mutually_exclusive_group()
    pin.add_argument(
        "--pin", dest="pin", action="store_const", const=True,
        help="the SITL and the autopilot share one CPU (default: when the machine is busy)",
    )  # fmt: skip
    pin.add_argument(
        "--no-pin", dest="pin", action="store_const", const=False,
        help="let the SITL and the autopilot run on any CPU (default: when the machine is quiet)",
    )  # fmt: skip
    p.add_argument(
        "--tcp",
        action="store_true",
        help="link the SITL and the autopilot over TCP loopback (default: a Unix-domain socket)",
    )
    p.add_argument("--write-baseline", metavar="WHY", help="store this flight's metrics as the new baseline")
    p.set_defaults(func=run)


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


def beside(plan: Path, suffix: str) -> Path:
    return plan.with_name(plan.name.removesuffix(".plan") + suffix)


class _Gcs:
    """A minimal ground station on a UDP socket: the fly command's side of the MAVLink link."""

    def __init__(self) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(
            socket.SOL_SOCKET, socket.SO_RCVBUF, 8 << 20
        )  # telemetry comes fast at max speed
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.05)
        self.mav = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
        self.mav.robust_parsing = True
        self.peer: tuple[str, int] | None = None
        self.sim_ms = 0
        self.armed = False
        self.custom_mode = 0
        self.landed = 0
        self.status: list[str] = []
        self.acks: list = []
        self.mission_msgs: list = []
        self.mission_complete = False

    @property
    def port(self) -> int:
        return self.sock.getsockname()[1]

    def send(self, msg) -> None:
        if self.peer is not None:
            self.sock.sendto(msg.pack(self.mav), self.peer)

    def pump(self, wall: float = 0.05, until_beat: bool = False, until=None) -> int:
        """Handle what arrives for up to ``wall`` seconds, or until a heartbeat (``until_beat``) or
        until ``until()`` is true; returns the autopilot heartbeats seen."""
        end = time.monotonic() + wall
        beats = 0
        while True:
            try:
                data, addr = self.sock.recvfrom(65536)
            except TimeoutError:
                return beats
            self.peer = addr
            for m in self.mav.parse_buffer(data) or []:
                k = m.get_type()
                if k == "HEARTBEAT":
                    beats += 1
                    self.armed = bool(m.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
                    self.custom_mode = m.custom_mode
                elif k in ("GLOBAL_POSITION_INT", "ATTITUDE"):
                    self.sim_ms = max(self.sim_ms, m.time_boot_ms)
                elif k == "EXTENDED_SYS_STATE":
                    self.landed = m.landed_state
                elif k == "STATUSTEXT":
                    self.status.append(m.text)
                elif k == "COMMAND_ACK":
                    self.acks.append(m)
                elif k in ("MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK"):
                    self.mission_msgs.append(m)
                elif k == "MISSION_CURRENT" and getattr(m, "mission_state", 0) == 5:
                    self.mission_complete = True
            if time.monotonic() > end or (until_beat and beats) or (until is not None and until()):
                return beats

    def heartbeat(self) -> None:
        self.send(self.mav.heartbeat_encode(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0))

    def next_beat(self, timeout: float = 10.0) -> bool:
        """Wait for the autopilot's next heartbeat (it waits for ours: --gcs-sync)."""
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if self.pump(0.05, until_beat=True):
                return True
        return False

    def command(self, cmd: int, *params: float, retries: int = 5) -> int | None:
        """COMMAND_LONG, re-sent with the confirmation counting up until acknowledged."""
        p = [*params, *([0.0] * (7 - len(params)))]
        for confirmation in range(retries):
            self.acks.clear()
            self.send(self.mav.command_long_encode(1, 1, cmd, confirmation, *p))
            end = time.monotonic() + 1.0
            while time.monotonic() < end:
                self.pump(0.05, until=lambda: bool(self.acks))
                for a in self.acks:
                    if a.command == cmd:
                        return a.result
        return None

    def upload(self, items, timeout: float = 10.0) -> tuple[bool, str]:
        self.mission_msgs.clear()
        self.send(self.mav.mission_count_encode(1, 1, len(items), 0))
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            self.pump(0.05, until=lambda: bool(self.mission_msgs))
            while self.mission_msgs:
                m = self.mission_msgs.pop(0)
                if m.get_type() == "MISSION_ACK":
                    if m.type == mavlink.MAV_MISSION_ACCEPTED:
                        return True, ""
                    name = mavlink.enums["MAV_MISSION_RESULT"][m.type].name
                    return False, f"mission refused: {name} ({'; '.join(self.status[-2:])})"
                it = items[m.seq]
                self.send(
                    self.mav.mission_item_int_encode(
                        1, 1, it.seq, it.frame, it.command, 1 if it.seq == 0 else 0, int(it.autocontinue),
                        *it.params, round(it.lat * 1e7), round(it.lon * 1e7), it.alt, 0,
                    )
                )  # fmt: skip
        return False, "mission upload timed out"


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


def fly(
    plan: Path,
    scenario: Path | None,
    seed: int | None,
    speed: str,
    log_dir: Path,
    max_sim_s: float,
    pin: bool | None = None,
    tcp: bool = False,
) -> FlightResult:
    """Fly ``plan``: both processes started and stopped here; the flight log lands in ``log_dir``.

    With ``pin`` the SITL and the autopilot share one CPU, without it they run on any; None chooses
    by the machine's load (:func:`lockstep_cpu`).
    The two talk over a Unix-domain socket in a private temporary directory, or with ``tcp`` over
    TCP loopback as an external autopilot would (docs/sim.md, "Transport").
    """
    from autopilot.mission import read_plan
    from heli_sitl.harness.launch import LaunchError, start_pair

    items, _home = read_plan(plan)
    log_dir.mkdir(parents=True, exist_ok=True)
    t0 = time.monotonic()
    sitl_args = ["--speed", speed, "--no-zenoh"]
    if scenario is not None:
        sitl_args += ["--scenario", str(scenario)]
    if seed is not None:
        sitl_args += ["--seed", str(seed)]
    sock_dir = None if tcp else Path(tempfile.mkdtemp(prefix="heli-sitl-"))
    gcs = _Gcs()
    pair = None
    res = FlightResult(ok=False, log_dir=log_dir)
    try:
        cpu = res.cpu = lockstep_cpu(pin)
        ap_args = ["--gcs-bind", "0", "--gcs-target", f"127.0.0.1:{gcs.port}", "--log", str(log_dir)]
        ap_args += ["--log-truth", "--gcs-sync"]
        try:
            pair = start_pair(
                sitl_args, ap_args, unix_path=sock_dir / "sitl.sock" if sock_dir is not None else None,
                sitl_console=log_dir / "sitl.out", autopilot_console=log_dir / "autopilot.out", cpu=cpu,
            )  # fmt: skip
        except LaunchError as exc:
            raise CliError(str(exc)) from None
        sitl, ap = pair.sitl, pair.autopilot
        # Every step below happens between an autopilot heartbeat and our answering heartbeat: with
        # --gcs-sync the autopilot waits for our beat, so each command lands at the same simulated
        # time on every run and the same seed flies the same flight.
        end = time.monotonic() + 60.0
        while not gcs.next_beat(1.0):
            if time.monotonic() > end or not ap.alive():
                res.reason = "no heartbeat from the autopilot"
                return res
        ok, why = gcs.upload(items)
        if not ok:
            res.reason = why
            return res
        gcs.heartbeat()
        # arm when the pre-arm checks pass (the estimator converges in the first seconds)
        while True:
            if not gcs.next_beat():
                res.reason = "the autopilot stopped sending heartbeats"
                return res
            r = gcs.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1.0)
            if r == mavlink.MAV_RESULT_ACCEPTED:
                break
            if gcs.sim_ms > 60000 or time.monotonic() - t0 > WALL_TIMEOUT_S:
                res.reason = f"arming refused: {gcs.status[-1] if gcs.status else 'no answer'}"
                return res
            gcs.heartbeat()
        r = gcs.command(mavlink.MAV_CMD_MISSION_START, 0.0, float(len(items) - 1))
        gcs.heartbeat()
        if r != mavlink.MAV_RESULT_ACCEPTED:
            res.reason = f"mission start refused ({r})"
            return res
        t_start = gcs.sim_ms
        land_sent = False
        flown = False
        while True:
            if not gcs.next_beat():
                res.reason = "the autopilot stopped sending heartbeats"
                return res
            flown = flown or gcs.landed in (2, 3, 4)
            if flown and not gcs.armed:
                gcs.heartbeat()
                break
            if gcs.mission_complete and gcs.armed and not land_sent and gcs.landed == 2:
                land_sent = gcs.command(mavlink.MAV_CMD_NAV_LAND) == mavlink.MAV_RESULT_ACCEPTED
            gcs.heartbeat()
            if (gcs.sim_ms - t_start) / 1000.0 > max_sim_s:
                res.reason = f"timeout: not landed and disarmed after {max_sim_s:.0f} s of simulated time"
                return res
            if time.monotonic() - t0 > WALL_TIMEOUT_S:
                res.reason = "timeout: wall-clock limit"
                return res
            if not ap.alive() or not sitl.alive():
                res.reason = "a process exited during the flight"
                return res
        res.ok = True
        return res
    finally:
        res.sim_s = gcs.sim_ms / 1000.0
        res.wall_s = time.monotonic() - t0
        res.statustext = list(gcs.status)
        if pair is not None:
            try:
                res.sitl = pair.stop()
            except Exception:  # a SITL that died gives no summary: the flight's result says why
                pair.kill()
        gcs.sock.close()
        if sock_dir is not None:
            shutil.rmtree(sock_dir, ignore_errors=True)


def run(args) -> int:
    from autopilot import expectations as X
    from autopilot.flightlog import read_log
    from autopilot.metrics import crash_reason, flight_metrics
    from autopilot.mission import MissionError

    plan = Path(args.mission)
    if not plan.is_file():
        raise CliError(f"{plan}: no such mission file")
    scenario = Path(args.scenario) if args.scenario else beside(plan, ".scenario.toml")
    if not scenario.is_file():
        if args.scenario:
            raise CliError(f"{scenario}: no such scenario file")
        scenario = None
    exp_path = beside(plan, ".expect.toml")
    expect = X.load(exp_path) if exp_path.is_file() else {}
    max_sim = args.max_time or expect.get("max_time_s", 400.0) * 1.5
    tmp = None
    if args.log:
        log_dir = Path(args.log)
    else:
        tmp = tempfile.TemporaryDirectory(prefix="heli-fly-")
        log_dir = Path(tmp.name)
    try:
        try:
            res = fly(plan, scenario, args.seed, args.speed, log_dir, max_sim, pin=args.pin, tcp=args.tcp)
        except MissionError as exc:
            raise CliError(str(exc)) from exc
        data = events = None
        if (log_dir / "events.csv").is_file():
            try:
                data, events = read_log(log_dir)
            except (OSError, ValueError, StopIteration):
                data = None
        metrics: dict = {"mission": plan.name, "wall_s": res.wall_s, "sim_s": res.sim_s}
        if data is not None and len(data) > 10:
            metrics.update(flight_metrics(data, events))
            crash = crash_reason(data)
            if crash:
                res.ok, res.reason = False, f"crash: {crash}" + (f"; {res.reason}" if res.reason else "")
        metrics["realtime_factor"] = res.sim_s / res.wall_s if res.wall_s > 0 else math.nan
        metrics["sitl"] = dict(res.sitl)
        metrics["sitl"]["pinned_cpu"] = res.cpu
        if not res.ok:
            _report(metrics, args.json, [])
            raise CliError(f"flight failed: {res.reason}")
        fails = X.check(expect, metrics, data) if expect else []
        base_path = plan.parent / "baselines" / (plan.name.removesuffix(".plan") + ".json")
        if args.write_baseline:
            X.write_baseline(metrics, base_path, args.write_baseline)
        elif base_path.is_file() and not args.no_baseline:
            b = expect.get("baseline", {})
            fails += X.compare_baseline(
                metrics, base_path, b.get("rel", 0.3), b.get("abs", 0.05), b.get("abs_max", 0.5)
            )
        metrics["failures"] = fails
        _report(metrics, args.json, fails)
        return 1 if fails else 0
    finally:
        if tmp is not None:
            tmp.cleanup()


def _report(metrics: dict, as_json: bool, fails: list[str]) -> None:
    if as_json:
        print(json.dumps(metrics, indent=2, default=float))
        return
    sim_s, wall_s = metrics.get("sim_s", 0.0), metrics.get("wall_s", 0.0)
    rtf = metrics.get("realtime_factor", 0.0)
    name = metrics.get("mission")
    print(f"mission {name}: {sim_s:.1f} s simulated in {wall_s:.1f} s ({rtf:.1f}x real time)")
    for k, v in metrics.items():
        if isinstance(v, float) and k not in ("sim_s", "wall_s", "realtime_factor"):
            print(f"  {k:32s} {v:10.3f}")
    for leg in metrics.get("legs", []):
        keys = ("length_m", "cross_track_max_m", "along_track_max_m", "overshoot_m", "speed_err_rms_ms")
        parts = [f"{k}={leg[k]:.2f}" for k in keys if k in leg]
        print(f"  leg {leg['seq']}: " + " ".join(parts))
    for name, dur in metrics.get("bands", {}).items():
        print(f"  band {name!r}: {dur:.2f} s")
    sitl = metrics.get("sitl", {})
    if sitl:
        steps, resends, stale = sitl.get("lockstep_steps"), sitl.get("resends"), sitl.get("stale_answers")
        rtf = sitl.get("rtf")
        print(f"  lockstep: {steps} steps, {resends} re-sends, {stale} stale answers, SITL {rtf}x")
        cpu = sitl.get("pinned_cpu")
        where = f"both on CPU {cpu}" if cpu is not None else "on any CPU"
        print(
            f"  CPU per frame: SITL {sitl.get('cpu_us_per_step')} us, autopilot "
            f"{sitl.get('autopilot_cpu_us_per_frame')} us ({where})"
        )
    for f in fails:
        print(f"  FAIL {f}")
