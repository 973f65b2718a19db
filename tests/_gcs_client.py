"""A plain pymavlink ground station on a UDP socket, and the two real processes behind it."""

from __future__ import annotations

import os

os.environ["MAVLINK20"] = "1"
os.environ.setdefault("MAVLINK_DIALECT", "common")

import socket
import subprocess
import sys
import time
from pathlib import Path

from pymavlink.dialects.v20 import common as mavlink

from heli_sitl.sim.launch import SimProcess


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
        self.sitl = SimProcess("--speed", "max", *sim_args)
        cmd = [sys.executable, "-m", "autopilot", "--port", str(self.sitl.port), "--gcs-bind", "0"]
        for port in targets:
            cmd += ["--gcs-target", f"127.0.0.1:{port}"]
        self.ap = subprocess.Popen([*cmd, *ap_args], stdout=open(log, "w"), stderr=subprocess.STDOUT)

    def stop(self) -> dict:
        self.ap.terminate()
        self.ap.wait(timeout=10)
        return self.sitl.stop()
