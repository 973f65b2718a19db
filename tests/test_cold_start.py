"""A first run as a new user meets it: the commands on a cold compiled cache (an empty
NUMBA_CACHE_DIR) say at once that they compile and show it part by part; a warm start says nothing;
Ctrl-C, while compiling or once started, ends every command with one line and exit status 130."""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from heli_sitl import warmup

# `heli-sitl run`'s well-known ports (4560, 18570, 14550, 14540 for instance 0, and instance 9's):
# these modules run one after another in one test worker (tests/conftest.py)
pytestmark = pytest.mark.xdist_group("well-known ports")


HEADER = re.compile(
    r"^(heli-sitl \w+|heli-autopilot): compiling the flight model, first run only: about \d+ s$"
)


@pytest.fixture(autouse=True)
def _ctrl_c_reaches_the_children():
    """A process started with SIGINT ignored (a background job) passes that on: not so here."""
    old = signal.getsignal(signal.SIGINT)
    if old == signal.SIG_IGN:
        signal.signal(signal.SIGINT, signal.default_int_handler)
    yield
    if old == signal.SIG_IGN:
        signal.signal(signal.SIGINT, old)


class Console:
    """A command started as a user would; its stderr lines collected as they come."""

    def __init__(self, cmd: list[str], cache: Path | None = None) -> None:
        env = dict(os.environ)
        if cache is not None:
            env["NUMBA_CACHE_DIR"] = str(cache)
        self.proc = subprocess.Popen(
            cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, stdin=subprocess.DEVNULL, text=True, env=env
        )
        self.err: list[str] = []
        self.out: list[str] = []
        self._cond = threading.Condition()
        self._threads = [
            threading.Thread(target=self._read, args=(self.proc.stderr, self.err), daemon=True),
            threading.Thread(target=self._read, args=(self.proc.stdout, self.out), daemon=True),
        ]
        for t in self._threads:
            t.start()

    def _read(self, stream, lines: list[str]) -> None:
        for line in stream:
            with self._cond:
                lines.append(line.rstrip("\n"))
                self._cond.notify_all()
        with self._cond:
            self._cond.notify_all()

    def wait_for(self, pattern: str, timeout: float = 120.0, stdout: bool = False) -> int:
        """The index of the first line (stderr, or stdout) that matches ``pattern``."""
        rx = re.compile(pattern)
        lines = self.out if stdout else self.err
        end = time.monotonic() + timeout
        with self._cond:
            while True:
                for i, line in enumerate(lines):
                    if rx.search(line):
                        return i
                if self.proc.poll() is not None and not any(t.is_alive() for t in self._threads):
                    raise AssertionError(f"exited ({self.proc.returncode}) without {pattern!r}: {self.err}")
                if time.monotonic() > end:
                    raise AssertionError(f"no {pattern!r} within {timeout} s: {self.err}")
                self._cond.wait(0.2)

    def children(self) -> list[int]:
        out: list[int] = []
        for task in Path(f"/proc/{self.proc.pid}/task").iterdir():
            out += [int(c) for c in (task / "children").read_text().split()]
        return out

    def interrupt(self, timeout: float = 30.0) -> tuple[int, list[str]]:
        """Ctrl-C: the exit status and the stderr lines that came after it."""
        with self._cond:
            before = len(self.err)
        self.proc.send_signal(signal.SIGINT)
        try:
            status = self.proc.wait(timeout)
        finally:
            self.kill()
        for t in self._threads:
            t.join(5.0)
        return status, self.err[before:]

    def finish(self, timeout: float = 600.0) -> int:
        status = self.proc.wait(timeout)
        for t in self._threads:
            t.join(5.0)
        return status

    def kill(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait()


def _gone(pid: int) -> bool:
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except FileNotFoundError:
        return True
    return stat.rsplit(")", 1)[1].split()[0] == "Z"


def test_a_cold_start_says_at_once_what_it_compiles_and_a_warm_start_says_nothing(tmp_path):
    cmd = [sys.executable, "-m", "heli_sitl", "trim", "--json"]
    cold = Console(cmd, tmp_path)
    try:
        assert cold.finish() == 0
    finally:
        cold.kill()
    err = cold.err
    # the first line, before the compiling worker reported anything: said at once
    assert HEADER.match(err[0]) and err[0].startswith("heli-sitl trim: "), err
    assert err[1] == "heli-sitl trim:   the model commands (trim, linearize, simulate) ..."
    assert re.fullmatch(r"heli-sitl trim:   \[1/1\] the model commands: compiled in \d+\.\d s", err[2])
    assert re.fullmatch(r"heli-sitl trim: compiled in \d+\.\d s, kept for later runs", err[3])
    assert len(err) == 4
    first = json.loads("\n".join(cold.out))
    assert abs(first["theta"]) < 0.05 and first["residual"] < 1e-8  # a hover trim, as usual

    warm = Console(cmd, tmp_path)
    try:
        assert warm.finish() == 0
    finally:
        warm.kill()
    assert warm.err == []  # nothing on a warm start
    assert json.loads("\n".join(warm.out)) == first  # the same machine code, the same trim


@pytest.mark.parametrize(
    "cmd",
    [
        [sys.executable, "-m", "heli_sitl", "run", "--no-zenoh", "--instance", "9"],
        [sys.executable, "-m", "autopilot", "--instance", "9"],
    ],
    ids=["heli-sitl run", "heli-autopilot"],
)
def test_ctrl_c_while_compiling_stops_at_once_in_one_line_with_status_130(cmd, tmp_path):
    c = Console(cmd, tmp_path)
    try:
        assert HEADER.match(c.err[c.wait_for("compiling the flight model")])
        c.wait_for(r" \.\.\.$")  # a worker is compiling its part
        workers = c.children()
        assert workers
        status, after = c.interrupt()
    finally:
        c.kill()
    assert status == 130
    assert len(after) == 1 and after[0].endswith(": interrupted"), after
    assert not any("Traceback" in line or "KeyboardInterrupt" in line for line in c.err)
    assert all(_gone(pid) for pid in workers), "a compiling worker outlived Ctrl-C"
    assert not (tmp_path / "heli_sitl-warm.json").exists()  # nothing claims it was built


def test_ctrl_c_once_started_stops_each_server_in_one_line_with_status_130():
    assert set(("sitl", "autopilot")) <= warmup.built_parts()  # warm (conftest)
    sim = Console([sys.executable, "-m", "heli_sitl", "sim", "--port", "0", "--no-zenoh", "--quiet"])
    ap = None
    try:
        port = re.search(r"listening on [\d.]+:(\d+)", sim.err[sim.wait_for("listening on")]).group(1)
        ap = Console([sys.executable, "-m", "autopilot", "--port", port, "--no-gcs"])
        ap.wait_for("connected to the SITL", stdout=True)
        sim.wait_for("lockstep from")
        status, after = ap.interrupt()
        assert status == 130 and after == ["heli-autopilot: interrupted"]
        sim.wait_for("client disconnected")
        status, after = sim.interrupt()
        assert status == 130
        assert len(after) == 1 and re.fullmatch(r"heli-sitl sim: simulated \d+\.\d+ s, .*", after[0]), after
    finally:
        for c in (ap, sim):
            if c is not None:
                c.kill()
    assert not any("Traceback" in line for line in sim.err + ap.err)

    run = Console([sys.executable, "-m", "heli_sitl", "run", "--no-zenoh", "--instance", "9", "--speed", "4"])
    try:
        run.wait_for("Ctrl-C stops both", stdout=True)
        kids = run.children()
        assert len(kids) == 2
        run.wait_for("lockstep from")
        status, after = run.interrupt()
    finally:
        run.kill()
    assert status == 130
    assert after == ["heli-sitl: interrupted"]  # the children's stop reports are not forwarded
    assert all(_gone(pid) for pid in kids)
    assert not any("Traceback" in line for line in run.err)
