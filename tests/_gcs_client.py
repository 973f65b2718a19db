"""A plain pymavlink ground station on a UDP socket, the two real processes behind it, ``heli-sitl run``
as a process, and the ground truth it publishes on zenoh."""

from __future__ import annotations

import json
import socket
import threading
import time
from pathlib import Path

import zenoh

from heli_sitl.harness.launch import start_announcing, start_autopilot, start_sitl
from heli_sitl.mavlink import mavlink
from heli_sitl.sim.zenoh_pub import zenoh_config


class Client:
    """Receives everything the autopilot sends; ``pump`` waits for a message matching a condition."""

    def __init__(self, sysid: int = 255) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 8 << 20)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.05)
        self.mav = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=190)
        self.mav.robust_parsing = True
        self.peer: tuple[str, int] | None = None
        self.last: dict[str, object] = {}
        self.seen: list = []

    @property
    def port(self) -> int:
        return self.sock.getsockname()[1]

    def pump(self, until, timeout: float = 60.0):
        """Read messages until ``until(msg)`` is true for one (returned), or fail after ``timeout``."""
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            try:
                data, self.peer = self.sock.recvfrom(65536)
            except TimeoutError:
                continue
            for m in self.mav.parse_buffer(data) or []:
                self.last[m.get_type()] = m
                self.seen.append(m)
                if until(m):
                    return m
        raise AssertionError("timed out waiting for a message")

    def of(self, kind: str) -> list:
        return [m for m in self.seen if m.get_type() == kind]

    def send(self, msg) -> None:
        assert self.peer is not None, "nothing received yet"
        self.sock.sendto(msg.pack(self.mav), self.peer)

    def send_bytes(self, data: bytes) -> None:
        self.sock.sendto(data, self.peer)

    def command(self, cmd: int, *p: float, is_int: bool = False) -> int:
        """COMMAND_LONG (or COMMAND_INT) with the protocol's retries until its ack; returns the result."""
        p = [*p, *([0.0] * (7 - len(p)))]
        for confirmation in range(10):
            if is_int:
                msg = self.mav.command_int_encode(1, 1, 0, cmd, 0, 0, *p[:4], int(p[4]), int(p[5]), p[6])
            else:
                msg = self.mav.command_long_encode(1, 1, cmd, confirmation, *p)
            self.send(msg)
            try:
                return self.pump(lambda m: m.get_type() == "COMMAND_ACK" and m.command == cmd, 1.0).result
            except AssertionError:
                continue
        raise AssertionError(f"no COMMAND_ACK for {cmd}")


class Vehicle:
    """``heli-sitl sim`` and ``heli-autopilot`` as two processes; the autopilot sends to ``targets``."""

    def __init__(self, log: Path, targets: list[int], *sim_args: str, ap_args: tuple[str, ...] = ()) -> None:
        self.sitl = start_sitl("--speed", "max", *sim_args)
        args = ["--gcs-bind", "0"]
        for port in targets:
            args += ["--gcs-target", f"127.0.0.1:{port}"]
        self.ap = start_autopilot(self.sitl, *args, *ap_args, console=log)

    def stop(self) -> dict:
        self.ap.terminate()
        return self.sitl.stop()


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Truth:
    """The SITL's ground-truth state samples, received over a real zenoh session."""

    def __init__(self, vehicle_id: str) -> None:
        zenoh.init_log_from_env_or("error")
        self.endpoint = f"tcp/127.0.0.1:{_free_port()}"
        self.session = zenoh.open(zenoh_config("peer", listen=[self.endpoint]))
        self.lock = threading.Lock()
        self.samples: list[dict] = []
        self.sub = self.session.declare_subscriber(f"heli_sitl/{vehicle_id}/state", self._on)

    def _on(self, sample) -> None:
        d = json.loads(sample.payload.to_bytes())
        with self.lock:
            self.samples.append(d)

    def since(self, t: float) -> list[dict]:
        with self.lock:
            return [d for d in self.samples if d["t"] >= t]

    def last(self) -> dict:
        with self.lock:
            assert self.samples, "no ground truth received"
            return self.samples[-1]

    def disarmed(self) -> dict | None:
        """The last sample when it says disarmed, else None."""
        d = self.last()
        return None if d["armed"] else d

    def close(self) -> None:
        self.sub.undeclare()
        self.session.close()


class Run:
    """``heli-sitl run`` as a real process, started once it announced both children running."""

    def __init__(self, vehicle_id: str, endpoint: str, speed: str, *extra: str) -> None:
        args = ["heli_sitl", "run", "--speed", speed, "--vehicle-id", vehicle_id,
                "--zenoh-connect", endpoint, "--seed", "3", *extra]  # fmt: skip
        self.handle = start_announcing("heli-sitl run", args, "ready", timeout=90.0)
        self.proc = self.handle.proc

    def stop(self) -> int:
        return self.handle.terminate(30.0)  # as a script stops it (SIGTERM): status 0 (Ctrl-C gives 130)


def wait(cond, timeout: float, what: str):
    """Poll ``cond`` until it returns something true (returned) or fail after ``timeout`` wall seconds."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        v = cond()
        if v:
            return v
        time.sleep(0.02)
    raise AssertionError(f"timed out waiting for {what}")
