"""SITL sub-commands: ``sim`` (the lockstep MAVLink server) and ``monitor`` (a zenoh state view)."""

from __future__ import annotations

import argparse
import json
import math
import re
import signal
import sys
import threading
import time
from pathlib import Path
from typing import Any


def add_parser(sub: Any, name: str) -> None:
    if name == "sim":
        p = sub.add_parser("sim", help="run the lockstep MAVLink SITL server (the autopilot connects)")
        p.add_argument("--port", type=int, default=4560, help="TCP port (default 4560; 0: any free port)")
        p.add_argument("--instance", type=int, default=0, help="adds N to the port (several vehicles)")
        p.add_argument("--host", default="127.0.0.1", help="address to listen on (default 127.0.0.1)")
        p.add_argument(
            "--unix", metavar="PATH",
            help="listen on a Unix-domain socket at PATH instead of TCP (an autopilot on this machine)",
        )  # fmt: skip
        p.add_argument("--sysid", type=int, default=1, help="MAVLink system id of the SITL (default 1)")
        p.add_argument("--compid", type=int, default=51, help="MAVLink component id of the SITL (default 51)")
        p.add_argument("--vehicle", metavar="FILE", help="vehicle TOML (default: bundled HeLion)")
        p.add_argument("--scenario", metavar="FILE", help="scenario TOML (start pose, wind, sensors, ...)")
        p.add_argument("--seed", type=int, help="random seed (default: the scenario's, else 1)")
        p.add_argument(
            "--speed", default="1", help="1: real time, K: K times real time, max: as fast as possible"
        )
        p.add_argument("--duration", type=float, metavar="S", help="stop after S seconds of simulated time")
        p.add_argument("--tlog", metavar="FILE", help="write a MAVLink telemetry log of the sim link")
        p.add_argument("--csv", metavar="FILE", help="write the ground truth as a recording CSV")
        p.add_argument(
            "--csv-rate", type=float, metavar="HZ", help="CSV rows per second (default: every frame)"
        )
        p.add_argument("--vehicle-id", help="zenoh key segment: heli_sitl/<ID>/state (default helion[-N])")
        p.add_argument("--state-rate", type=float, default=50.0, help="zenoh state rate, simulated Hz")
        p.add_argument(
            "--zenoh-connect", action="append", metavar="ENDPOINT", help="zenoh endpoint to connect to"
        )
        p.add_argument(
            "--zenoh-listen", action="append", metavar="ENDPOINT",
            help="zenoh endpoint to listen on (default tcp/127.0.0.1:7447 + instance: loopback only)",
        )  # fmt: skip
        p.add_argument(
            "--zenoh-scout", action="store_true",
            help="let zenoh find peers by multicast scouting (off by default: only the endpoints given)",
        )  # fmt: skip
        p.add_argument("--no-zenoh", action="store_true", help="do not publish on zenoh")
        p.add_argument("--resend", type=float, default=0.2, metavar="S", help="re-send wait, wall seconds")
        p.add_argument(
            "--no-freewheel", action="store_true",
            help="simulated time waits for the client's first answer too (default: frames flow until it)",
        )  # fmt: skip
        p.add_argument(
            "--inputs", metavar="MAP",
            help="how HIL_ACTUATOR_CONTROLS is read: a shipped input map (heli-sitl-direct, the default; "
            "px4-helicopter-servos for PX4) or an input map TOML file",
        )  # fmt: skip
        p.add_argument(
            "--px4-params", metavar="FILE",
            help="PX4 parameters the input map takes its outputs and swashplate from: an airframe script "
            "or a QGroundControl .params file (default: the shipped HeLion airframe)",
        )  # fmt: skip
        p.add_argument("--cpu", type=int, metavar="N", help="pin the process to CPU N")
        p.add_argument("--quiet", action="store_true", help="no periodic progress lines")
        p.add_argument(
            "--ready-fd", type=int, metavar="FD",
            help="write one JSON line per event (listening, client, lockstep, summary) to descriptor FD",
        )  # fmt: skip
        p.set_defaults(func=cmd_sim)
    elif name == "monitor":
        p = sub.add_parser("monitor", help="show the live state of simulated vehicles (zenoh)")
        p.add_argument("--vehicle-id", default="*", help="vehicle to show (default: all)")
        p.add_argument(
            "--zenoh-connect", action="append", metavar="ENDPOINT",
            help="zenoh endpoint to connect to (default tcp/127.0.0.1:7447, the SITL of instance 0)",
        )  # fmt: skip
        p.add_argument(
            "--zenoh-listen", action="append", metavar="ENDPOINT", help="zenoh endpoint to listen on"
        )
        p.add_argument("--zenoh-scout", action="store_true", help="find peers by multicast scouting")
        p.add_argument("--count", type=int, metavar="N", help="exit after N state samples")
        p.add_argument("--timeout", type=float, metavar="S", help="fail if nothing arrives within S seconds")
        p.add_argument("--json", action="store_true", help="print the raw JSON samples, one a line")
        p.add_argument("--rate", type=float, default=10.0, help="screen refreshes per second (default 10)")
        p.set_defaults(func=cmd_monitor)
    else:  # pragma: no cover - COMMANDS and this module are edited together
        raise KeyError(name)


def _speed(text: str) -> float | None:
    from heli_sitl.cli import CliError

    if text == "max":
        return None
    try:
        v = float(text)
    except ValueError:
        raise CliError(f"--speed must be 1, a factor K or 'max', got {text!r}") from None
    if not (math.isfinite(v) and v > 0):
        raise CliError(f"--speed must be positive, got {text!r}")
    return v


def _inputs(name: str | None, px4_params: str | None) -> tuple[Any, str]:
    """The compiled input program of ``--inputs`` (None: the direct map) and the map's name."""
    from heli_sitl import inputmap as im
    from heli_sitl import px4
    from heli_sitl.cli import CliError

    if name is None:
        if px4_params is not None:
            raise CliError("--px4-params needs --inputs (a PX4 map, e.g. px4-helicopter-servos)")
        return None, "heli-sitl-direct"
    try:
        imap, channel_of = px4.live_map(name, px4_params)
        program = imap.program(channel_of)
    except (im.InputMapError, px4.Px4ParamsError) as exc:
        raise CliError(f"--inputs {name}: {exc}") from None
    return program, imap.name or str(name)


def cmd_sim(args: argparse.Namespace) -> int:
    from heli_sitl.cli import CliError
    from heli_sitl.effects import EffectSet
    from heli_sitl.model.params import load_vehicle
    from heli_sitl.sim.scenario import load_scenario
    from heli_sitl.sim.server import ServerOptions, SitlServer, run_server

    speed = _speed(args.speed)
    if args.instance < 0:
        raise CliError("--instance must be >= 0")
    port = args.port + args.instance if args.port else 0
    if not 0 <= port <= 65535:
        raise CliError(f"port {port} is out of range")
    if args.seed is not None and args.seed < 0:
        raise CliError("--seed must be >= 0")
    if args.duration is not None and not (math.isfinite(args.duration) and args.duration > 0):
        raise CliError("--duration must be positive")
    if not (1 <= args.sysid <= 255 and 0 <= args.compid <= 255):
        raise CliError("--sysid must be 1..255 and --compid 0..255")
    if args.cpu is not None:
        import os

        try:
            os.sched_setaffinity(0, {args.cpu})
        except (OSError, ValueError) as exc:
            raise CliError(f"--cpu {args.cpu}: {exc}") from None
    vehicle = load_vehicle(args.vehicle)
    scenario = load_scenario(args.scenario)
    effect_set = EffectSet.from_vehicle_file(args.vehicle)
    if effect_set.effects:
        print(f"heli-sitl sim: flying with effects: {', '.join(effect_set.names)}", file=sys.stderr)
    seed = args.seed if args.seed is not None else (scenario.seed if scenario.seed is not None else 1)
    vid = args.vehicle_id or re.sub(r"[^a-z0-9_-]", "_", str(vehicle.name).lower()) or "helion"
    if args.vehicle_id is None and args.instance:
        vid = f"{vid}-{args.instance}"
    if not re.fullmatch(r"[A-Za-z0-9_.-]+", vid):
        raise CliError(f"--vehicle-id {vid!r}: use letters, digits, '_', '-' and '.' only")
    csv_every = 1
    period = scenario.physics.period_us * 1e-6
    if args.csv_rate is not None:
        if not (math.isfinite(args.csv_rate) and args.csv_rate > 0):
            raise CliError("--csv-rate must be positive")
        csv_every = max(1, round(1.0 / (args.csv_rate * period)))
    announce = None
    if args.ready_fd is not None:
        from heli_sitl.harness.launch import announcer

        try:
            announce = announcer(args.ready_fd)
        except OSError as exc:
            raise CliError(f"--ready-fd {args.ready_fd}: {exc.strerror or exc}") from None

    unix = Path(args.unix) if args.unix else None
    if unix is not None and not unix.resolve().parent.is_dir():
        raise CliError(f"--unix {unix}: the directory does not exist")
    for option, path in (("--tlog", args.tlog), ("--csv", args.csv)):
        if path is not None and not Path(path).resolve().parent.is_dir():
            raise CliError(f"{option} {path}: the directory does not exist")
        if path is not None and Path(path).is_dir():
            raise CliError(f"{option} {path}: is a directory, not a file")
    program, inputs_name = _inputs(args.inputs, args.px4_params)
    opts = ServerOptions(
        host=args.host,
        port=port,
        unix_path=unix,
        sysid=args.sysid,
        compid=args.compid,
        speed=speed,
        resend_s=args.resend,
        inputs=program,
        inputs_name=inputs_name,
        duration_s=args.duration,
        wait_first_answer=args.no_freewheel,
        tlog=Path(args.tlog) if args.tlog else None,
        csv=Path(args.csv) if args.csv else None,
        csv_every=csv_every,
        vehicle_id=vid,
        zenoh=not args.no_zenoh,
        zenoh_connect=args.zenoh_connect or [],
        zenoh_listen=args.zenoh_listen or [],
        zenoh_instance=args.instance,
        zenoh_scout=args.zenoh_scout,
        state_rate_hz=args.state_rate,
        report_s=0.0 if args.quiet else 10.0,
        announce=announce,
    )
    server = SitlServer(vehicle, scenario, seed, opts, effect_set=effect_set)
    try:
        server.bind()
    except OSError as exc:
        where = f"unix:{unix}" if unix is not None else f"{args.host}:{port}"
        raise CliError(f"cannot listen on {where} ({exc.strerror or exc})") from None
    summary = run_server(server)
    if server.stopped_by == signal.SIGINT:
        return 130  # Ctrl-C: one line, the server's "simulated ... s" (no summary)
    print("heli-sitl sim: summary " + json.dumps(summary), file=sys.stderr, flush=True)
    if announce is not None:
        announce({"event": "summary", **summary})
    return 0


def _fmt_state(d: dict[str, Any]) -> str:
    deg = 180.0 / math.pi
    n, e, dn = d["ned"]
    vn, ve, vd = d["vel_ned"]
    phi, th, psi = (v * deg for v in d["euler"])
    inp = d["inputs"]
    return (
        f"t {d['t']:9.3f} s | NED {n:8.2f} {e:8.2f} {dn:7.2f} m | h {d['height']:6.2f} m | "
        f"V {vn:6.2f} {ve:6.2f} {vd:6.2f} m/s | att {phi:6.1f} {th:6.1f} {psi:6.1f} deg | "
        f"rotor {100 * d['omega_ratio']:5.1f}% | in {inp['delta_lat']:+.2f} {inp['delta_lon']:+.2f} "
        f"{inp['delta_col']:+.2f} {inp['delta_ped']:+.2f} | {'GROUND' if d['on_ground'] else 'air   '}"
    )


def _fmt_sim(d: dict[str, Any]) -> str:
    s = d.get("sensors", {})
    return (
        f"  sim: {'lockstep' if d.get('lockstep') else 'freewheel'} "
        f"{'connected' if d.get('connected') else 'NO CLIENT'} | RTF {d.get('rtf', 0):.1f}x | "
        f"steps {d.get('lockstep_steps', 0)} resends {d.get('resends', 0)} clamped {d.get('clamped', 0)} "
        f"nonfinite {d.get('nonfinite', 0)} bad {d.get('bad_data', 0)} | "
        f"GPS {'fix' if s.get('gps_fix') else 'NO FIX'} "
        f"| touchdowns {d.get('touchdowns', 0)} hard {d.get('hard_landings', 0)}"
    )


def cmd_monitor(args: argparse.Namespace) -> int:
    from heli_sitl.cli import CliError

    if not re.fullmatch(r"[A-Za-z0-9_.*-]+", args.vehicle_id):
        raise CliError(f"--vehicle-id {args.vehicle_id!r}: use letters, digits, '_', '-', '.' or '*'")
    import zenoh

    from heli_sitl.sim.zenoh_pub import default_endpoint, zenoh_config

    zenoh.init_log_from_env_or("error")
    lock = threading.Condition()
    latest: dict[str, dict[str, Any]] = {}
    sims: dict[str, dict[str, Any]] = {}
    raw: list[str] = []
    count = [0]

    def on_sample(sample: Any) -> None:
        key = str(sample.key_expr)
        parts = key.split("/")
        try:
            d = json.loads(sample.payload.to_bytes())
        except (ValueError, UnicodeDecodeError):
            return
        with lock:
            if parts[-1] == "state":
                latest[parts[1]] = d
                count[0] += 1
            else:
                sims[parts[1]] = d
            if args.json:
                raw.append(json.dumps({"key": key, **d}))
            lock.notify_all()

    try:
        connect = args.zenoh_connect or (
            [] if args.zenoh_listen or args.zenoh_scout else [default_endpoint(0)]
        )
        session = zenoh.open(zenoh_config("peer", connect, args.zenoh_listen, args.zenoh_scout))
    except Exception as exc:
        raise CliError(f"cannot open a zenoh session ({exc})") from None
    subs = [
        session.declare_subscriber(f"heli_sitl/{args.vehicle_id}/{k}", on_sample) for k in ("state", "sim")
    ]
    start = time.monotonic()
    shown_lines = 0
    tty = sys.stdout.isatty() and not args.json
    try:
        while True:
            with lock:
                lock.wait(1.0 / max(args.rate, 0.1))
                n = count[0]
                lines = list(raw)
                raw.clear()
                view = [(vid, latest[vid], sims.get(vid)) for vid in sorted(latest)]
            if args.json:
                for line in lines:
                    print(line, flush=True)
            elif view:
                out = []
                for vid, st, sm in view:
                    out.append(f"{vid}: {_fmt_state(st)}")
                    if sm is not None:
                        out.append(_fmt_sim(sm))
                if tty and shown_lines:
                    sys.stdout.write(f"\x1b[{shown_lines}F\x1b[J")
                print("\n".join(out), flush=True)
                shown_lines = len(out)
            if args.count is not None and n >= args.count:
                return 0
            if args.timeout is not None and n == 0 and time.monotonic() - start > args.timeout:
                raise CliError(f"no state from heli_sitl/{args.vehicle_id}/state within {args.timeout:g} s")
    finally:
        for s in subs:
            s.undeclare()
        session.close()
