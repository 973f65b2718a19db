"""Lockstep speed of ``heli-sitl sim``: steps per second at 250 Hz over loopback TCP, two processes.

A minimal client answers each HIL_SENSOR at once with a HIL_ACTUATOR_CONTROLS: it finds the checked
frames of what it received with the MAVLink layer's stream decoder (``mavlink.stream.scan``), reads
the HIL_SENSOR's ``time_usec`` and packs its answer with the layer's codec. Two message sets:

- ``bare``: ``--no-zenoh``, no recorder, no truth (HIL_SENSOR, HIL_GPS, RAW_RPM, HEARTBEAT);
- ``mission``: every message of a mission flight on: HIL_GPS, HIL_STATE_QUATERNION at 50 Hz (asked
  for as the autopilot asks for its truth), zenoh publishing (the default), the CSV recording.

Each set runs unpinned and with both processes on one core. Reported per run: the steps per second
the client measured, the real-time factor (250 steps per simulated second), and the CPU time per
frame of the SITL (its own summary, ``cpu_us_per_step``: process CPU over its lockstep steps) and of
the client (``os.times`` over its steps). The machine may be shared: CPU time per frame and ratios
between the sets (measured in the same run) are the figures to compare, not the wall rates alone.
Then the server's own per-frame costs, measured in-process (no socket).

    nice -n 10 python bench/bench_lockstep.py [--steps 20000] [--repeat 3]
"""

from __future__ import annotations

import argparse
import io
import os
import socket
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from heli_sitl.harness.launch import start_sitl
from heli_sitl.mavlink import dialect as D
from heli_sitl.mavlink.codecs import pack_hil_actuator_controls
from heli_sitl.mavlink.framing import pack
from heli_sitl.mavlink.stream import scan

RATE = 250.0
WARM_UP = 200  # frames answered before the clock starts


def client_run(port: int, steps: int, truth: bool) -> tuple[float, float]:
    """Answer ``steps`` frames as fast as possible; returns (steps per second, client CPU [us] per
    step)."""
    sock = socket.create_connection(("127.0.0.1", port), timeout=30)
    sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
    mav = D.link(255, 1)
    if truth:  # the autopilot's truth: HIL_STATE_QUATERNION at 50 Hz
        ask = mav.command_long_encode(
            1, 0, D.mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0, D.MSG_HIL_STATE_QUATERNION, 20000, 0, 0, 0, 0, 0
        )
        sock.sendall(pack(mav, ask))
    controls = [0.0, 0.0, 0.45, 0.0, 0.0] + [0.0] * 11
    buf = np.zeros(1 << 17, dtype=np.uint8)
    view = memoryview(buf)
    found = np.zeros((64, 2), dtype=np.int64)
    extras, sensor = D.CRC_EXTRAS, D.MSG_HIL_SENSOR
    recv_into, send = sock.recv_into, sock.sendall
    end = 0
    n = -WARM_UP
    t0 = c0 = 0.0
    while n < steps:
        got = recv_into(view[end:])
        if got <= 0:
            raise ConnectionError("the SITL closed the connection")
        end += got
        count, nxt, _ = scan(buf, 0, end, extras, found)
        for k in range(count):
            s = int(found[k, 0])
            if buf[s] == 0xFD and int(buf[s + 7]) | int(buf[s + 8]) << 8 | int(buf[s + 9]) << 16 == sensor:
                t_us = int.from_bytes(buf[s + 10 : s + 18].tobytes(), "little")
                send(pack_hil_actuator_controls(mav, t_us, controls, D.ARMED))
                n += 1
                if n == 0:
                    t0, c0 = time.perf_counter(), _cpu()
        rest = end - nxt
        if rest:
            buf[:rest] = buf[nxt:end]
        end = rest
    dt = time.perf_counter() - t0
    cpu = _cpu() - c0
    sock.close()
    return steps / dt, cpu / steps * 1e6


def _cpu() -> float:
    t = os.times()
    return t.user + t.system


def run(steps: int, mission: bool, cpu: int | None) -> dict[str, float]:
    """One run: the client's steps/s and CPU per step, the SITL's real-time factor and CPU per step."""
    args = ["--speed", "max"]
    tmp = None
    if mission:
        tmp = tempfile.TemporaryDirectory()
        args += ["--csv", str(Path(tmp.name) / "truth.csv")]
    else:
        args.append("--no-zenoh")
    p = start_sitl(*args, cpu=cpu)
    old = os.sched_getaffinity(0)
    try:
        if cpu is not None:
            os.sched_setaffinity(0, {cpu})
        rate, client_cpu = client_run(p.port, steps, truth=mission)
        s = p.stop()
    finally:
        os.sched_setaffinity(0, old)
        p.kill()
        if tmp is not None:
            tmp.cleanup()
    return {
        "rate": rate,
        "rtf": float(s["rtf"]),
        "sitl_cpu_us": float(s.get("cpu_us_per_step", float("nan"))),
        "client_cpu_us": client_cpu,
    }


def profile(n: int = 5000) -> dict[str, float]:
    """Per-frame CPU costs inside the server [us], measured in-process (best of five batches)."""
    from heli_sitl.mavlink import codecs
    from heli_sitl.model.params import load_vehicle
    from heli_sitl.sim import actuators
    from heli_sitl.sim.scenario import load_scenario
    from heli_sitl.sim.server import ServerOptions, SitlServer
    from heli_sitl.sim.transport import MemoryLink

    out: dict[str, float] = {}

    def timeit(name: str, f, reps: int = n) -> None:
        f()
        best = float("inf")
        for _ in range(5):  # process CPU time: what the machine's other work does not add
            t = time.process_time()
            for _ in range(reps // 5):
                f()
            best = min(best, (time.process_time() - t) / (reps // 5))
        out[name] = best * 1e6

    opts = ServerOptions(port=0, zenoh=False, report_s=0.0)
    srv = SitlServer(load_vehicle(), load_scenario(None), 1, opts, log=io.StringIO())
    link = MemoryLink()
    srv.attach(link)
    tx = D.link(255, 1)
    controls = [0.0, 0.0, 0.45, 0.0, 0.0] + [0.0] * 11

    def step() -> None:
        link.put(pack_hil_actuator_controls(tx, srv.sim.t_us, controls, D.ARMED))
        srv.feed()
        link.sent.clear()

    timeit("physics: VehicleSim.advance (2 RK4 substeps, ground)", srv.sim.advance)
    timeit("whole frame: answer in -> actuators, physics, sensors, messages out", step)
    answer = pack_hil_actuator_controls(tx, 0, controls, D.ARMED)
    timeit(
        "  of which: packing the answer (client side, Python)",
        lambda: pack_hil_actuator_controls(tx, 0, controls, D.ARMED),
    )
    arr = np.frombuffer(answer, np.uint8)
    c, f32, u = np.zeros(16), np.zeros(1, dtype=np.float32), np.zeros(4)
    cmd = np.zeros(1, dtype=actuators.ACTUATOR_STATE)
    timeit(
        "decode and apply HIL_ACTUATOR_CONTROLS (compiled, from Python)",
        lambda: (
            codecs.hil_actuator_controls_unpack(arr, 0, c, f32),
            actuators.apply_controls(c, 0, actuators.DIRECT, u, cmd),
        ),
    )
    parser = D.link(255, 1)
    timeit("  the same decode with pymavlink parse_buffer", lambda: parser.parse_buffer(answer))
    a, b = socket.socketpair()
    timeit("send 93 B + recv over a socket pair (same process)", lambda: (a.sendall(answer), b.recv(65536)))
    a.close()
    b.close()
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=20000)
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    ncpu = len(os.sched_getaffinity(0))
    print(
        f"lockstep at {RATE:.0f} Hz, {args.steps} steps a run, best and median of {args.repeat}; {ncpu} CPUs"
    )
    configs = [("bare, unpinned", False, None), ("mission, unpinned", True, None)]
    configs += [("bare, one core", False, 0), ("mission, one core", True, 0)]
    for name, mission, cpu in configs:
        runs = [run(args.steps, mission, cpu) for _ in range(args.repeat)]
        rates = [r["rate"] for r in runs]
        best = max(rates)
        sitl = statistics.median(r["sitl_cpu_us"] for r in runs)
        client = statistics.median(r["client_cpu_us"] for r in runs)
        print(
            f"  {name:20s} {best:7.0f} steps/s = {best / RATE:6.1f}x real time (median "
            f"{statistics.median(rates) / RATE:6.1f}x); CPU per frame (median): SITL {sitl:5.1f} us, "
            f"client {client:5.1f} us"
        )
    print("server per-frame CPU costs, in-process:")
    for k, v in profile().items():
        print(f"  {k:70s} {v:6.2f} us")


if __name__ == "__main__":
    sys.exit(main())
