"""``heli-sitl fly MISSION``: fly a QGroundControl plan through the SITL and an autopilot, score it.

The harness (:mod:`heli_sitl.harness.fly`) starts ``heli-sitl sim`` and the autopilot (the bundled
``heli-autopilot``, or ``--autopilot "CMD ..."``: any autopilot that speaks the PX4 simulator
protocol and MAVLink to ground stations), acts as the ground station, stops both, and scores the
flight from the SITL's truth and the ground station's telemetry (docs/harness.md). The scenario
and expectations beside the plan (``NAME.scenario.toml``, ``NAME.expect.toml``) and its baseline
(``baselines/NAME.json``: the mission's metrics over many seeds, :mod:`heli_sitl.harness.baselines`)
are used when present. Exit status: 0 flown and expectations met, 1
expectations or baseline not met, 2 the flight failed (the autopilot did not start, connect or
answer, a refused mission or arming, a timeout, a crash) or bad input.
"""

from __future__ import annotations

import json
import math
import tempfile
from pathlib import Path

from heli_sitl.cli import CliError
from heli_sitl.harness.fly import PLACEHOLDERS


def add_parser(sub, name: str) -> None:
    p = sub.add_parser(name, help="fly a mission through the SITL and an autopilot; print its metrics")
    p.add_argument("mission", metavar="MISSION", help="QGroundControl .plan file")
    p.add_argument("--speed", default="max", help="simulation speed: 1, K or max (default max)")
    p.add_argument(
        "--scenario", metavar="FILE", help="scenario TOML (default: NAME.scenario.toml beside the plan)"
    )
    p.add_argument("--vehicle", metavar="FILE", help="vehicle TOML the SITL flies, with its [[effects]]")
    p.add_argument("--seed", type=int, help="random seed (default: the scenario's)")
    p.add_argument("--json", action="store_true", help="print the metrics as JSON")
    p.add_argument("--log", metavar="DIR", help="keep the flight's records in DIR (default: a temporary one)")
    p.add_argument(
        "--max-time", type=float, metavar="S", help="simulated-time limit (default: expectations x1.5)"
    )
    p.add_argument(
        "--no-baseline", action="store_true",
        help="do not judge the flight against the mission's baseline (baselines/NAME.json beside the plan)",
    )  # fmt: skip
    p.add_argument(
        "--inputs", metavar="MAP",
        help="the SITL reads the actuator outputs through this input map (e.g. px4-helicopter-servos, "
        "PX4's helicopter outputs) and the bundled autopilot mixes its outputs for it (default: the "
        "direct deltas)",
    )  # fmt: skip
    a = p.add_argument_group("autopilot")
    a.add_argument(
        "--autopilot", metavar="CMD",
        help="the autopilot's command line (default: the bundled heli-autopilot); placeholders "
        + ", ".join("{" + k + "}" for k in PLACEHOLDERS),
    )  # fmt: skip
    a.add_argument("--instance", type=int, default=0, help="with --autopilot: its instance (default 0)")
    a.add_argument(
        "--sim-port", type=int, metavar="PORT",
        help="with --autopilot: the SITL's TCP port (default 4560 + instance, PX4's; 0: a free port)",
    )  # fmt: skip
    a.add_argument(
        "--gcs-port", type=int, metavar="PORT",
        help="with --autopilot: the ground station's UDP port (default 14550, PX4's; 0: a free port)",
    )  # fmt: skip
    a.add_argument(
        "--connect-timeout", type=float, default=60.0, metavar="S",
        help="wall seconds the autopilot has to connect to the SITL and then to beat (default 60)",
    )  # fmt: skip
    pin = a.add_mutually_exclusive_group()
    pin.add_argument(
        "--pin", dest="pin", action="store_const", const=True,
        help="the SITL and the autopilot share one CPU (default: when the machine is busy)",
    )  # fmt: skip
    pin.add_argument(
        "--no-pin", dest="pin", action="store_const", const=False,
        help="let the SITL and the autopilot run on any CPU (default: when the machine is quiet)",
    )  # fmt: skip
    a.add_argument(
        "--tcp",
        action="store_true",
        help="link the SITL and the bundled autopilot over TCP loopback (default: a Unix-domain socket)",
    )
    p.set_defaults(func=run)


def beside(plan: Path, suffix: str) -> Path:
    return plan.with_name(plan.name.removesuffix(".plan") + suffix)


def _autopilot(args):
    from heli_sitl.harness.fly import AutopilotCommand, FlightError

    if args.autopilot is None:
        for opt, v in (("--sim-port", args.sim_port), ("--gcs-port", args.gcs_port)):
            if v is not None:
                raise CliError(f"{opt} applies to --autopilot")
        return None
    if args.tcp:
        raise CliError("--tcp applies to the bundled autopilot (an --autopilot command connects over TCP)")
    for opt, v in (("--sim-port", args.sim_port), ("--gcs-port", args.gcs_port)):
        if v is not None and not 0 <= v <= 65535:
            raise CliError(f"{opt} {v} is out of range")
    if args.instance < 0 or (args.sim_port is None and 4560 + args.instance > 65535):
        raise CliError(f"--instance {args.instance} is out of range")
    try:
        return AutopilotCommand(args.autopilot, args.instance, args.sim_port, args.gcs_port)
    except FlightError as exc:
        raise CliError(str(exc)) from None


def _check_vehicle(path: Path) -> None:
    from heli_sitl.effects import EffectError, EffectSet
    from heli_sitl.model.params import VehicleError, load_vehicle

    if not path.is_file():
        raise CliError(f"{path}: no such vehicle file")
    try:
        load_vehicle(path)
        EffectSet.from_vehicle_file(path)
    except (VehicleError, EffectError) as exc:
        raise CliError(str(exc)) from None


def run(args) -> int:
    from autopilot.mission import MissionError, read_plan
    from heli_sitl.harness import expectations as X
    from heli_sitl.harness.baselines import Baseline, BaselineError
    from heli_sitl.harness.fly import FlightError, fly
    from heli_sitl.harness.launch import LaunchError

    plan = Path(args.mission)
    if not plan.is_file():
        raise CliError(f"{plan}: no such mission file")
    scenario = Path(args.scenario) if args.scenario else beside(plan, ".scenario.toml")
    if not scenario.is_file():
        if args.scenario:
            raise CliError(f"{scenario}: no such scenario file")
        scenario = None
    vehicle = Path(args.vehicle) if args.vehicle else None
    if vehicle is not None:
        _check_vehicle(vehicle)
    if args.seed is not None and args.seed < 0:
        raise CliError("--seed must be >= 0")
    if not (math.isfinite(args.connect_timeout) and args.connect_timeout > 0):
        raise CliError("--connect-timeout must be positive")
    autopilot = _autopilot(args)
    if args.inputs is not None:
        from heli_sitl.commands.sim_commands import _inputs

        _inputs(args.inputs, None)  # a map the SITL can read, or one clear error before any flight
    try:
        items, _home = read_plan(plan)
    except MissionError as exc:
        raise CliError(str(exc)) from exc
    exp_path = beside(plan, ".expect.toml")
    base_path = plan.parent / "baselines" / (plan.name.removesuffix(".plan") + ".json")
    try:
        expect = X.load(exp_path) if exp_path.is_file() else {}
        baseline = Baseline.load(base_path) if base_path.is_file() and not args.no_baseline else None
    except (X.ExpectationError, BaselineError) as exc:
        raise CliError(str(exc)) from None
    max_sim = args.max_time or expect.get("max_time_s", 400.0) * 1.5
    tmp = None
    if args.log:
        log_dir = Path(args.log)
    else:
        tmp = tempfile.TemporaryDirectory(prefix="heli-fly-")
        log_dir = Path(tmp.name)
    try:
        try:
            res = fly(
                items, scenario, args.seed, args.speed, log_dir, max_sim, pin=args.pin, tcp=args.tcp,
                vehicle=vehicle, autopilot=autopilot, connect_timeout=args.connect_timeout,
                autopilot_log=bool(args.log), inputs=args.inputs,
            )  # fmt: skip
        except (LaunchError, FlightError) as exc:
            raise CliError(f"flight failed: {exc}") from None
        metrics, flight = _score(plan, items, scenario, res)
        if not res.ok:
            _report(metrics, args.json, [])
            raise CliError(f"flight failed: {res.reason}")
        fails = X.check(expect, metrics, flight) if expect else []
        if baseline is not None:
            fails += baseline.check_flight(metrics)
        metrics["failures"] = fails
        _report(metrics, args.json, fails)
        return 1 if fails else 0
    finally:
        if tmp is not None:
            tmp.cleanup()


def _score(plan: Path, items: list, scenario: Path | None, res):
    """(metrics, flight record) of a flown mission; the record is None when there is none to score."""
    from heli_sitl.harness import record
    from heli_sitl.harness.metrics import crash_reason, flight_metrics

    metrics: dict = {"mission": plan.name, "autopilot": res.autopilot}
    metrics.update(wall_s=res.wall_s, sim_s=res.sim_s)
    flight = None
    if res.truth_path.is_file():
        try:
            flight = record.load(res.log_dir, record.scenario_home(scenario), res.messages)
        except record.RecordError:
            flight = None
    if flight is not None and len(flight.t) > 10:
        metrics.update(flight_metrics(flight, items))
        crash = crash_reason(flight)
        if crash:
            res.ok, res.reason = False, f"crash: {crash}" + (f"; {res.reason}" if res.reason else "")
    metrics["realtime_factor"] = res.sim_s / res.wall_s if res.wall_s > 0 else math.nan
    metrics["sitl"] = dict(res.sitl)
    metrics["sitl"]["pinned_cpu"] = res.cpu
    metrics["statustext"] = list(res.statustext)
    return metrics, flight


def _report(metrics: dict, as_json: bool, fails: list[str]) -> None:
    if as_json:
        print(json.dumps(metrics, indent=2, default=float))
        return
    sim_s, wall_s = metrics.get("sim_s", 0.0), metrics.get("wall_s", 0.0)
    rtf = metrics.get("realtime_factor", 0.0)
    name = metrics.get("mission")
    print(f"mission {name}: {sim_s:.1f} s simulated in {wall_s:.1f} s ({rtf:.1f}x real time)")
    if metrics.get("autopilot", "bundled") != "bundled":
        print(f"  autopilot: {metrics['autopilot']}")
    for k, v in metrics.items():
        if isinstance(v, float) and k not in ("sim_s", "wall_s", "realtime_factor"):
            print(f"  {k:32s} {v:10.3f}")
    for leg in metrics.get("legs", []):
        keys = ("length_m", "cross_track_max_m", "overshoot_m", "speed_err_rms_ms", "duration_s")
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
