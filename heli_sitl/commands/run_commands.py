"""``heli-sitl run``: the SITL and the autopilot together, ready for a ground station.

Starts ``heli-sitl sim`` (real time by default) and ``heli-autopilot`` as two child processes
(``heli_sitl.harness.launch``: tied to this process, so a killed ``run`` leaves neither behind),
prints how to connect a GCS (UDP 14550) and an API client such as MAVSDK (UDP 14540) and where the
zenoh ground truth is published, forwards both consoles, and stops both cleanly on Ctrl-C (SIGINT)
or SIGTERM. Exit status 0 after a clean stop on SIGTERM, 130 on Ctrl-C (one line: the children's
stop reports are not forwarded then), 2 when a child fails to start or dies. With ``--ready-fd FD``
it also writes one JSON line to FD once both run (the ports and the zenoh key).
"""

from __future__ import annotations

import signal
import socket
import sys
import threading
from typing import Any

from heli_sitl.cli import CliError

START_TIMEOUT_S = 60.0
GCS_PORT, API_PORT, SITL_PORT, AP_BIND = 14550, 14540, 4560, 18570


def add_parser(sub: Any, name: str) -> None:
    p = sub.add_parser(name, help="run the SITL and the autopilot for a ground station (Ctrl-C stops)")
    p.add_argument("--speed", default="1", help="1: real time (default), K: K times real time, max")
    p.add_argument("--scenario", metavar="FILE", help="scenario TOML (start pose, wind, sensors, ...)")
    p.add_argument("--seed", type=int, help="random seed (default: the scenario's, else 1)")
    p.add_argument("--vehicle", metavar="FILE", help="vehicle TOML (default: bundled HeLion)")
    p.add_argument("--instance", type=int, default=0, help="vehicle instance N: every port + N")
    p.add_argument(
        "--gcs-target", action="append", metavar="HOST:PORT",
        help="one more ground-station endpoint to send telemetry to (repeatable)",
    )  # fmt: skip
    p.add_argument("--signing-key", metavar="HEX", help="MAVLink 2 signing key of the GCS link (64 hex)")
    p.add_argument("--vehicle-id", help="zenoh key segment: heli_sitl/<ID>/state (default helion[-N])")
    p.add_argument(
        "--zenoh-connect", action="append", metavar="ENDPOINT", help="zenoh endpoint to connect to"
    )
    p.add_argument("--no-zenoh", action="store_true", help="do not publish the state on zenoh")
    p.add_argument("--ready-fd", type=int, metavar="FD", help="write one JSON line to FD once both run")
    p.set_defaults(func=run)


def banner(sitl_port: int, vehicle_id: str | None, instance: int, speed: str, extra: list[str]) -> str:
    """What a newcomer needs to connect: the GCS and API ports and the zenoh key."""
    gcs, api = GCS_PORT + instance, API_PORT + instance
    lines = [
        f"heli-sitl run: the helicopter is up (SITL 127.0.0.1:{sitl_port}, speed {speed}).",
        f"  ground station (QGroundControl, MAVProxy): UDP {gcs}, "
        f"e.g. mavproxy.py --master=udpin:127.0.0.1:{gcs}",
        f"  APIs (MAVSDK): UDP {api}, e.g. System().connect('udpin://0.0.0.0:{api}')",
    ]  # fmt: skip
    lines += [f"  also sending to {t}" for t in extra]
    if vehicle_id is None:
        lines.append("  zenoh: off")
    else:
        lines.append(f"  ground truth on zenoh: key heli_sitl/{vehicle_id}/state (watch: heli-sitl monitor)")
    lines.append("  Ctrl-C stops both.")
    return "\n".join(lines)


def taken_port(instance: int) -> str:
    """The first port of ``instance`` that another process holds, as a phrase; "" when all are free.

    The SITL's TCP port (4560 + N) and the autopilot's own UDP port (18570 + N): the ports a second
    copy cannot share. (14550 + N and 14540 + N are where ground stations listen: ours to send to.)
    """
    for kind, port, what in (
        (socket.SOCK_STREAM, SITL_PORT + instance, "the SITL's TCP port"),
        (socket.SOCK_DGRAM, AP_BIND + instance, "the autopilot's GCS-link UDP port"),
    ):
        with socket.socket(socket.AF_INET, kind) as s:
            if kind == socket.SOCK_STREAM:  # as the SITL binds: a closed earlier run's port is free
                s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            try:
                s.bind(("127.0.0.1", port))
            except OSError:
                return f"{what} 127.0.0.1:{port}"
    return ""


def run(args: Any) -> int:
    from heli_sitl.commands.sim_commands import _speed

    _speed(args.speed)  # one clear error before anything starts
    if args.instance < 0:
        raise CliError("--instance must be >= 0")
    for t in args.gcs_target or []:
        host, _, port = t.rpartition(":")
        if not host or not port.isdigit() or not 0 < int(port) < 65536:
            raise CliError(f"--gcs-target {t!r} is not HOST:PORT")
    n = args.instance
    if n > 1000:
        raise CliError("--instance must be <= 1000")
    taken = taken_port(n)
    if taken:
        raise CliError(
            f"{taken} is already in use (another heli-sitl run or a PX4 SITL?): stop it or use "
            f"--instance {n + 1}"
        )
    from heli_sitl.harness.launch import (
        Forward,
        LaunchError,
        StoppedError,
        announcer,
        start_autopilot,
        start_sitl,
        wait_connected,
    )

    sitl_args = ["--instance", str(n), "--speed", args.speed]
    for opt in ("scenario", "seed", "vehicle"):
        if getattr(args, opt) is not None:
            sitl_args += [f"--{opt}", str(getattr(args, opt))]
    if args.no_zenoh:
        sitl_args.append("--no-zenoh")
    if args.vehicle_id:
        sitl_args += ["--vehicle-id", args.vehicle_id]
    for endpoint in args.zenoh_connect or []:
        sitl_args += ["--zenoh-connect", endpoint]
    ap_args = ["--instance", str(n)]
    targets = [f"127.0.0.1:{GCS_PORT + n}", f"127.0.0.1:{API_PORT + n}", *(args.gcs_target or [])]
    for t in targets:
        ap_args += ["--gcs-target", t]
    if args.vehicle:
        ap_args += ["--vehicle", args.vehicle]
    if args.signing_key:
        ap_args += ["--signing-key", args.signing_key]
    ready = None
    if args.ready_fd is not None:
        try:
            ready = announcer(args.ready_fd)
        except OSError as exc:
            raise CliError(f"--ready-fd {args.ready_fd}: {exc.strerror or exc}") from None

    stopping = threading.Event()
    received: list[int] = []

    def _stop(signum, frame):  # Ctrl-C or SIGTERM: a clean stop of both children
        received.append(signum)
        stopping.set()

    old = {s: signal.signal(s, _stop) for s in (signal.SIGINT, signal.SIGTERM)}
    console = Forward(sys.stderr)  # both consoles on ours, muted once Ctrl-C asked for one line
    sitl = ap = None
    try:
        try:
            # each child in its own session: Ctrl-C reaches this process only, which stops both in order
            sitl = start_sitl(
                *sitl_args, port=SITL_PORT, console=console, timeout=START_TIMEOUT_S, new_session=True
            )
            # the instance offset is the autopilot's: it is given the base port and the instance
            ap = start_autopilot(f"127.0.0.1:{SITL_PORT}", *ap_args, console=console, new_session=True)
            wait_connected(sitl, ap, START_TIMEOUT_S, stop=stopping)
        except StoppedError:
            pass
        except LaunchError as exc:
            raise CliError(str(exc)) from None
        else:
            zenoh_key = None if args.no_zenoh else sitl.vehicle_id
            print(banner(sitl.port, zenoh_key, n, args.speed, args.gcs_target or []), flush=True)
            if ready is not None:
                key = f"heli_sitl/{zenoh_key}/state" if zenoh_key else None
                ready({"event": "ready", "sitl": sitl.address, "gcs_port": GCS_PORT + n,
                       "api_port": API_PORT + n, "zenoh_key": key})  # fmt: skip
            while not stopping.wait(0.2):
                for child in (sitl, ap):
                    if not child.alive():
                        raise CliError(f"{child.name} exited (status {child.proc.returncode})")
    finally:
        # the autopilot first (it is the SITL's client), then the SITL (it prints its summary)
        console.on = not received
        for child in (ap, sitl):
            if child is not None:
                child.terminate()
        for s, h in old.items():
            signal.signal(s, h)
    if signal.SIGINT in received:
        raise KeyboardInterrupt  # heli-sitl: interrupted (status 130)
    print("heli-sitl run: stopped", flush=True)
    return 0
