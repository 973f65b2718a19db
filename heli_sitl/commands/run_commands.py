"""``heli-sitl run``: the SITL and the autopilot together, ready for a ground station.

Starts ``heli-sitl sim`` (real time by default) and ``heli-autopilot`` as two child processes, prints
how to connect a GCS (UDP 14550) and an API client such as MAVSDK (UDP 14540) and where the zenoh
ground truth is published, forwards both consoles, and stops both cleanly on Ctrl-C (SIGINT) or
SIGTERM. Exit status 0 after a clean stop on SIGTERM, 130 on Ctrl-C (one line: the children's
stop reports are not forwarded then), 2 when a child fails to start or dies.
"""

from __future__ import annotations

import re
import signal
import socket
import subprocess
import sys
import threading
import time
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
    p.set_defaults(func=run)


class _StoppedError(Exception):
    """Ctrl-C while the children were starting."""


class _Child:
    """A child process whose console is forwarded line by line to ours (stderr)."""

    def __init__(self, name: str, cmd: list[str]) -> None:
        self.name = name
        self.proc = subprocess.Popen(
            cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, start_new_session=True
        )
        self.lines: list[str] = []
        self.forward = True  # print the child's lines on our stderr
        self._cond = threading.Condition()
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            if self.forward:
                print(line.rstrip("\n"), file=sys.stderr, flush=True)
            with self._cond:
                self.lines.append(line)
                self._cond.notify_all()
        with self._cond:
            self._cond.notify_all()

    def wait_for(self, pattern: str, timeout: float, stop: threading.Event) -> re.Match[str]:
        rx = re.compile(pattern)
        end = time.monotonic() + timeout
        seen = 0
        with self._cond:
            while True:
                for line in self.lines[seen:]:
                    m = rx.search(line)
                    if m:
                        return m
                seen = len(self.lines)
                if self.proc.poll() is not None and not self._reader.is_alive():
                    last = self.lines[-1].strip() if self.lines else "no output"
                    raise CliError(f"{self.name} exited at start: {last}")
                if stop.is_set():
                    raise _StoppedError
                left = end - time.monotonic()
                if left <= 0:
                    raise CliError(f"{self.name} did not start within {timeout:.0f} s")
                self._cond.wait(min(left, 0.5))

    def stop(self, sig: int = signal.SIGTERM, timeout: float = 10.0) -> int:
        """End the child (``sig``, then SIGKILL after ``timeout``); returns its exit status."""
        if self.proc.poll() is None:
            self.proc.send_signal(sig)
            try:
                self.proc.wait(timeout)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        self._reader.join(2.0)
        return self.proc.returncode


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
    sitl_cmd = [sys.executable, "-m", "heli_sitl", "sim", "--port", str(SITL_PORT), "--instance", str(n)]
    sitl_cmd += ["--speed", args.speed, "--quiet"]
    for opt in ("scenario", "seed", "vehicle"):
        if getattr(args, opt) is not None:
            sitl_cmd += [f"--{opt}", str(getattr(args, opt))]
    if args.no_zenoh:
        sitl_cmd.append("--no-zenoh")
    if args.vehicle_id:
        sitl_cmd += ["--vehicle-id", args.vehicle_id]
    for endpoint in args.zenoh_connect or []:
        sitl_cmd += ["--zenoh-connect", endpoint]
    ap_cmd = [sys.executable, "-m", "autopilot", "--port", str(SITL_PORT), "--instance", str(n)]
    targets = [f"127.0.0.1:{GCS_PORT + n}", f"127.0.0.1:{API_PORT + n}", *(args.gcs_target or [])]
    for t in targets:
        ap_cmd += ["--gcs-target", t]
    if args.vehicle:
        ap_cmd += ["--vehicle", args.vehicle]
    if args.signing_key:
        ap_cmd += ["--signing-key", args.signing_key]

    stopping = threading.Event()
    received: list[int] = []

    def _stop(signum, frame):  # Ctrl-C or SIGTERM: a clean stop of both children
        received.append(signum)
        stopping.set()

    old = {s: signal.signal(s, _stop) for s in (signal.SIGINT, signal.SIGTERM)}
    sitl = ap = None
    try:
        sitl = _Child("the SITL", sitl_cmd)
        listening = r"listening on [\d.]+:(\d+) \(vehicle id ([A-Za-z0-9_.-]+)"
        m = sitl.wait_for(listening, START_TIMEOUT_S, stopping)
        port, vid = int(m.group(1)), m.group(2)
        ap = _Child("the autopilot", ap_cmd)
        ap.wait_for(r"connected to the SITL", START_TIMEOUT_S, stopping)
        print(banner(port, None if args.no_zenoh else vid, n, args.speed, args.gcs_target or []), flush=True)
        while not stopping.wait(0.2):
            for child in (sitl, ap):
                if child.proc.poll() is not None:
                    raise CliError(f"{child.name} exited (status {child.proc.returncode})")
    except _StoppedError:
        pass
    finally:
        # the autopilot first (it is the SITL's client), then the SITL (it prints its summary)
        children = [c for c in (ap, sitl) if c is not None]
        for child in children:
            child.forward = not received
        for child in children:
            child.stop()
        for s, h in old.items():
            signal.signal(s, h)
    if signal.SIGINT in received:
        raise KeyboardInterrupt  # heli-sitl: interrupted (status 130)
    print("heli-sitl run: stopped", flush=True)
    return 0
