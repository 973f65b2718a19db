"""The one launcher: start a SITL, an autopilot, or the pair, and get handles and ports back.

A started ``heli-sitl sim`` announces itself on a channel of its own (``--ready-fd``, an inherited
pipe): one JSON line per event, ``listening`` (address, port, vehicle id), ``client`` (a client
connected), ``lockstep`` (the first answer), ``disconnect``, and ``summary`` (the closing counters)
as it ends. Nothing here reads a console: the consoles go to a file (or are forwarded) for people.

Children are tied to their parent: each is started with ``PR_SET_PDEATHSIG`` (SIGTERM when the
process that started it dies, even by ``kill -9``), so a killed ``heli-sitl run`` or test runner
leaves no SITL or autopilot behind holding the ports.
"""

from __future__ import annotations

import ctypes
import json
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TextIO

PR_SET_PDEATHSIG = 1
START_TIMEOUT_S = 60.0


class LaunchError(RuntimeError):
    """A child that did not start (it exited, or said nothing in time); the message says which."""


def _tie_to_parent(parent: int, cpu: int | None) -> Callable[[], None]:
    """The child's first act (before exec): die with the parent; pin to ``cpu`` when given."""

    def preexec() -> None:
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(PR_SET_PDEATHSIG, signal.SIGTERM, 0, 0, 0)
        if os.getppid() != parent:  # the parent died before the line above
            os._exit(1)
        if cpu is not None:
            os.sched_setaffinity(0, {cpu})

    return preexec


def announcer(fd: int) -> Callable[[dict[str, Any]], None]:
    """The child's side of the channel: a function writing each event as one JSON line to ``fd``
    (OSError when ``fd`` is no open descriptor). A reader that went away loses the events only."""
    channel = os.fdopen(fd, "w", buffering=1)

    def announce(event: dict[str, Any]) -> None:
        try:
            channel.write(json.dumps(event) + "\n")
        except (OSError, ValueError):  # the reader is gone: the console still says it all
            pass

    return announce


def _process_cpu_s(pid: int) -> float | None:
    """User plus system CPU time of a running process [s] (Linux /proc), None when unknown."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
    except (OSError, ValueError, IndexError):
        return None


@dataclass
class Child:
    """A started process: its handle, and where its console goes."""

    name: str
    proc: subprocess.Popen
    console: Path | None = None

    @property
    def pid(self) -> int:
        return self.proc.pid

    def alive(self) -> bool:
        return self.proc.poll() is None

    def cpu_s(self) -> float | None:
        """The process's CPU time so far [s] (None once it has ended)."""
        return _process_cpu_s(self.proc.pid) if self.alive() else None

    def console_text(self) -> str:
        """What the process printed (when its console went to a file)."""
        try:
            return self.console.read_text() if self.console is not None else ""
        except OSError:
            return ""

    def terminate(self, timeout: float = 10.0, sig: int = signal.SIGTERM) -> int:
        """End the process (``sig``, then SIGKILL after ``timeout``); returns its exit status."""
        if self.proc.poll() is None:
            self.proc.send_signal(sig)
            try:
                self.proc.wait(timeout)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        return self.proc.returncode

    def kill(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait(10)


class Forward:
    """A console copied line by line to ``target`` (a reader thread) while ``on`` is true: a parent
    that shares its terminal with its children, and can mute them (e.g. their stop reports)."""

    def __init__(self, target: TextIO) -> None:
        self.target = target
        self.on = True

    def copy(self, stream: TextIO) -> None:
        for line in stream:
            if self.on:
                print(line.rstrip("\n"), file=self.target, flush=True)


def _spawn(
    name: str,
    cmd: list[str],
    console: Path | TextIO | Forward | None,
    cpu: int | None,
    pass_fds: Sequence[int] = (),
    new_session: bool = False,
) -> Child:
    path: Path | None = None
    if isinstance(console, Forward):
        proc = subprocess.Popen(
            cmd, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
            pass_fds=tuple(pass_fds), preexec_fn=_tie_to_parent(os.getpid(), cpu),
            start_new_session=new_session,
        )  # fmt: skip
        threading.Thread(
            target=console.copy, args=(proc.stdout,), daemon=True, name=f"{name} console"
        ).start()
        return Child(name, proc, None)
    if isinstance(console, str | Path):
        path = Path(console)
        out: Any = open(path, "w")
    elif console is None:
        out = subprocess.DEVNULL
    else:
        out = console
    try:
        proc = subprocess.Popen(
            cmd, stdin=subprocess.DEVNULL, stdout=out, stderr=subprocess.STDOUT, pass_fds=tuple(pass_fds),
            preexec_fn=_tie_to_parent(os.getpid(), cpu), start_new_session=new_session,
        )  # fmt: skip
    finally:
        if path is not None:
            out.close()
    return Child(name, proc, path)


@dataclass
class SitlHandle(Child):
    """A running ``heli-sitl sim`` (or another announcing command): where it listens, and the events
    it announced."""

    address: str = ""
    port: int = 0
    unix_path: Path | None = None
    vehicle_id: str = ""
    ready: dict[str, Any] = field(default_factory=dict)  # the event the start waited for
    events: list[dict[str, Any]] = field(default_factory=list)
    _cond: threading.Condition = field(default_factory=threading.Condition)
    _reader: threading.Thread | None = None
    on_event: Callable[[dict[str, Any]], None] | None = None

    def _read(self, fd: int) -> None:
        with os.fdopen(fd, "r") as channel:
            for line in channel:
                try:
                    ev = json.loads(line)
                except ValueError:
                    continue
                if self.on_event is not None:
                    self.on_event(ev)
                with self._cond:
                    self.events.append(ev)
                    self._cond.notify_all()
        with self._cond:
            self._cond.notify_all()

    def wait_event(self, kind: str, timeout: float, count: int = 1) -> dict[str, Any]:
        """The ``count``-th event ``kind`` (waits up to ``timeout`` seconds)."""
        deadline = time.monotonic() + timeout
        with self._cond:
            while True:
                seen = [e for e in self.events if e.get("event") == kind]
                if len(seen) >= count:
                    return seen[count - 1]
                left = deadline - time.monotonic()
                reader_done = self._reader is not None and not self._reader.is_alive()
                if left <= 0 or reader_done:
                    last = self.console_text().strip().splitlines()[-1:] or ["no output"]
                    state = "exited" if reader_done else f"said no {kind!r} within {timeout:.0f} s"
                    raise LaunchError(f"{self.name} {state}: {last[0]}")
                self._cond.wait(min(left, 0.5))

    def count(self, kind: str) -> int:
        with self._cond:
            return sum(1 for e in self.events if e.get("event") == kind)

    def summary(self, timeout: float = 60.0) -> dict[str, Any]:
        """Wait for the process to end; its closing summary (the counters of docs/sim.md)."""
        self.proc.wait(timeout)
        if self._reader is not None:
            self._reader.join(timeout)
        for e in reversed(self.events):
            if e.get("event") == "summary":
                return {k: v for k, v in e.items() if k != "event"}
        raise LaunchError(f"{self.name} ended without a summary: {self.console_text()[-500:]}")

    def stop(self, timeout: float = 60.0) -> dict[str, Any]:
        """End the run (SIGTERM: recordings are written) and return its summary."""
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
        return self.summary(timeout)


def start_announcing(
    name: str,
    module_args: Sequence[str],
    ready: str,
    console: Path | TextIO | Forward | None = None,
    cpu: int | None = None,
    timeout: float = START_TIMEOUT_S,
    new_session: bool = False,
    on_event: Callable[[dict[str, Any]], None] | None = None,
) -> SitlHandle:
    """``python -m MODULE_ARGS --ready-fd FD``: a command that announces its events on FD
    (``heli-sitl sim``, ``heli-sitl run``); returns once it announced ``ready``."""
    r, w = os.pipe()
    cmd = [sys.executable, "-m", *module_args, "--ready-fd", str(w)]
    try:
        child = _spawn(name, cmd, console, cpu, (w,), new_session)
    except BaseException:
        os.close(r)
        raise
    finally:
        os.close(w)
    h = SitlHandle(child.name, child.proc, child.console, on_event=on_event)
    h._reader = threading.Thread(target=h._read, args=(r,), daemon=True, name=f"{name} events")
    h._reader.start()
    try:
        h.ready = h.wait_event(ready, timeout)
    except BaseException:
        h.kill()
        raise
    return h


def start_sitl(
    *args: str,
    port: int = 0,
    unix_path: str | Path | None = None,
    console: Path | TextIO | Forward | None = None,
    cpu: int | None = None,
    timeout: float = START_TIMEOUT_S,
    quiet: bool = True,
    new_session: bool = False,
    on_event: Callable[[dict[str, Any]], None] | None = None,
) -> SitlHandle:
    """``heli-sitl sim ARGS`` on ``port`` (0: any free one) or the Unix-domain socket ``unix_path``;
    returns once it listens (its address and port known). ``console``: a file for its console
    (default: discarded), or a stream to share. ``cpu``: pin it. ``on_event`` is called (in a
    reader thread) with each event as it arrives."""
    cmd = ["heli_sitl", "sim"]
    cmd += ["--unix", str(unix_path)] if unix_path is not None else ["--port", str(port)]
    if quiet:
        cmd.append("--quiet")
    cmd += list(args)
    h = start_announcing("the SITL", cmd, "listening", console, cpu, timeout, new_session, on_event)
    ev = h.ready
    h.address, h.port, h.vehicle_id = ev["address"], int(ev["port"]), ev["vehicle_id"]
    h.unix_path = Path(ev["unix_path"]) if ev.get("unix_path") else None
    return h


def autopilot_command(sitl: SitlHandle | str, *args: str) -> list[str]:
    """The ``heli-autopilot`` command line that connects to ``sitl`` (a handle or an address)."""
    address = sitl.address if isinstance(sitl, SitlHandle) else sitl
    cmd = [sys.executable, "-m", "autopilot"]
    if address.startswith("unix:"):
        cmd += ["--unix", address[len("unix:") :]]
    else:
        host, _, port = address.rpartition(":")
        cmd += ["--host", host, "--port", port]
    return cmd + list(args)


def start_autopilot(
    sitl: SitlHandle | str,
    *args: str,
    console: Path | TextIO | Forward | None = None,
    cpu: int | None = None,
    new_session: bool = False,
) -> Child:
    """``heli-autopilot ARGS`` connected to ``sitl``. With a handle, :func:`wait_connected` tells
    when the SITL has its connection."""
    return _spawn("the autopilot", autopilot_command(sitl, *args), console, cpu, (), new_session)


class StoppedError(Exception):
    """The ``stop`` event was set while waiting (Ctrl-C during a start)."""


def wait_connected(
    sitl: SitlHandle,
    autopilot: Child,
    timeout: float = START_TIMEOUT_S,
    count: int = 1,
    stop: threading.Event | None = None,
) -> None:
    """Until ``sitl`` announced its ``count``-th client; a clear error if the autopilot exits first,
    :class:`StoppedError` if ``stop`` is set meanwhile."""
    deadline = time.monotonic() + timeout
    while True:
        if stop is not None and stop.is_set():
            raise StoppedError
        try:
            sitl.wait_event("client", min(0.5, max(0.0, deadline - time.monotonic())), count)
            return
        except LaunchError:
            if not autopilot.alive():
                last = autopilot.console_text().strip().splitlines()[-1:] or ["no output"]
                raise LaunchError(f"the autopilot exited at start: {last[0]}") from None
            if not sitl.alive():
                raise
            if time.monotonic() > deadline:
                raise LaunchError(f"the autopilot did not connect within {timeout:.0f} s") from None


@dataclass
class Pair:
    """A SITL and the autopilot connected to it."""

    sitl: SitlHandle
    autopilot: Child
    ap_cpu_at_lockstep: float | None = None

    def stop(self, timeout: float = 20.0) -> dict[str, Any]:
        """The autopilot first (it is the SITL's client), then the SITL; the SITL's summary, with
        ``autopilot_cpu_us_per_frame`` measured from outside over the lockstep frames."""
        ap_cpu = self.autopilot.cpu_s()
        self.autopilot.terminate(timeout)
        summary = self.sitl.stop(timeout)
        steps = summary.get("lockstep_steps", 0)
        if ap_cpu is not None and self.ap_cpu_at_lockstep is not None and steps:
            summary["autopilot_cpu_us_per_frame"] = round((ap_cpu - self.ap_cpu_at_lockstep) / steps * 1e6, 1)
        return summary

    def kill(self) -> None:
        self.autopilot.kill()
        self.sitl.kill()


def start_pair(
    sitl_args: Sequence[str] = (),
    autopilot_args: Sequence[str] = (),
    unix_path: str | Path | None = None,
    sitl_console: Path | TextIO | Forward | None = None,
    autopilot_console: Path | TextIO | Forward | None = None,
    cpu: int | None = None,
    timeout: float = START_TIMEOUT_S,
) -> Pair:
    """A SITL (on a free TCP port, or ``unix_path``) and the autopilot connected to it; returns once
    the SITL has the connection. The autopilot's CPU time is sampled when lockstep begins, so that
    :meth:`Pair.stop` can give its CPU per frame."""
    pair: list[Pair] = []

    def on_event(ev: dict[str, Any]) -> None:
        if ev.get("event") == "lockstep" and pair and pair[0].ap_cpu_at_lockstep is None:
            pair[0].ap_cpu_at_lockstep = pair[0].autopilot.cpu_s()

    sitl = start_sitl(
        *sitl_args, unix_path=unix_path, console=sitl_console, cpu=cpu, timeout=timeout, on_event=on_event
    )
    try:
        ap = start_autopilot(sitl, *autopilot_args, console=autopilot_console, cpu=cpu)
        pair.append(Pair(sitl, ap))
        if sitl.count("lockstep"):
            pair[0].ap_cpu_at_lockstep = ap.cpu_s()
        wait_connected(sitl, ap, timeout)
    except BaseException:
        if pair:
            pair[0].kill()
        sitl.kill()
        raise
    return pair[0]
