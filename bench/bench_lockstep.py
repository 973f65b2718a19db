"""Lockstep speed of ``heli-sitl sim``: steps per second at 250 Hz over loopback TCP, two processes.

A minimal client (pymavlink, common dialect) answers each HIL_SENSOR at once with a
HIL_ACTUATOR_CONTROLS. Measured with both processes on one core, on separate cores and unpinned,
reported as steps/s and real-time factor (250 steps per simulated second). Then the server's own
per-step costs, measured in-process, say where the time goes.

    python bench/bench_lockstep.py [--steps 20000] [--repeat 3]
"""

from __future__ import annotations

import argparse
import os
import socket
import statistics
import sys
import time

os.environ["MAVLINK20"] = "1"
os.environ["MAVLINK_DIALECT"] = "common"

from heli_sitl.harness.launch import start_sitl
from heli_sitl.mavlink.codecs import pack_hil_actuator_controls, pack_hil_sensor
from heli_sitl.mavlink.dialect import MSG_HIL_SENSOR, link

RATE = 250.0


def client_run(port: int, steps: int) -> float:
    """Answer ``steps`` frames as fast as possible; returns the steps per second."""
    sock = socket.create_connection(("127.0.0.1", port), timeout=30)
    sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
    mav = link(255, 1)
    controls = [0.0, 0.0, 0.45, 0.0, 0.0] + [0.0] * 11
    recv, send, parse = sock.recv, sock.sendall, mav.parse_buffer
    n = -200  # warm-up frames
    t0 = 0.0
    while n < steps:
        msgs = parse(recv(65536))
        if not msgs:
            continue
        for m in msgs:
            if m.get_msgId() == MSG_HIL_SENSOR:
                send(pack_hil_actuator_controls(mav, m.time_usec, controls, 128))
                n += 1
                if n == 0:
                    t0 = time.perf_counter()
    dt = time.perf_counter() - t0
    sock.close()
    return steps / dt


def run(steps: int, server_cpu: int | None, client_cpu: int | None) -> tuple[float, float]:
    """(client-measured steps/s, server-reported real-time factor)."""
    p = start_sitl("--speed", "max", "--no-zenoh", cpu=server_cpu)
    old = os.sched_getaffinity(0)
    try:
        if client_cpu is not None:
            os.sched_setaffinity(0, {client_cpu})
        rate = client_run(p.port, steps)
        s = p.stop()
    finally:
        os.sched_setaffinity(0, old)
        p.kill()
    return rate, float(s["rtf"])


def profile(n: int = 5000) -> dict[str, float]:
    """Per-step costs inside the server [us], measured in-process."""
    import numpy as np

    from heli_sitl.mavlink import codecs
    from heli_sitl.model.params import load_vehicle
    from heli_sitl.sim import actuators
    from heli_sitl.sim.scenario import load_scenario
    from heli_sitl.sim.server import ServerOptions, SitlServer

    srv = SitlServer(load_vehicle(), load_scenario(None), 1, ServerOptions(port=0, zenoh=False))
    out: dict[str, float] = {}

    def timeit(name: str, f, reps: int = n) -> None:
        f()
        best = float("inf")
        for _ in range(5):  # best of five batches: the machine may be shared
            t = time.perf_counter()
            for _ in range(reps // 5):
                f()
            best = min(best, (time.perf_counter() - t) / (reps // 5))
        out[name] = best * 1e6

    sim = srv.sim
    timeit("physics: VehicleSim.advance (2 RK4 substeps, ground)", sim.advance)
    timeit("frame build: sensors + encoding of what is due", srv._frame_now)
    timeit("whole step: advance + frame build (no I/O)", srv._advance)
    mav = srv.mav
    buf = mav.hil_actuator_controls_encode(0, [0.0] * 16, 128, 0).pack(mav)
    parser = link(255, 1)
    u, f32 = np.zeros(4), np.zeros(1, dtype=np.float32)
    c, cmd, arr = np.zeros(16), np.zeros(1, dtype=actuators.ACTUATOR_STATE), np.frombuffer(buf, np.uint8)
    timeit(
        "decode and apply HIL_ACTUATOR_CONTROLS, server (compiled)",
        lambda: (codecs.hil_actuator_controls_unpack(arr, 0, c, f32), actuators.apply_controls(c, 0, u, cmd)),
    )
    timeit("  the same with pymavlink parse_buffer", lambda: parser.parse_buffer(buf))
    vals = (0.1, 0.2, -9.8, 0.01, 0.02, 0.03, 0.3, 0.1, -0.2, 1013.0, 0.0, 10.0, 25.0)
    frame_buf, v = np.zeros(128, dtype=np.uint8), np.array(vals)
    timeit(
        "encode HIL_SENSOR, server (compiled, into a buffer)",
        lambda: codecs.hil_sensor_pack(frame_buf, 0, 1, v, 7, 0, mav.seq, 1, 51, f32),
    )
    timeit("  the same from Python (codecs.pack_hil_sensor)", lambda: pack_hil_sensor(mav, 1, vals, 7))
    timeit("  the same with pymavlink", lambda: mav.hil_sensor_encode(1, *vals, 7, 0).pack(mav))
    a, b = socket.socketpair()
    timeit("send 93 B + recv over a socket pair (same process)", lambda: (a.sendall(buf), b.recv(65536)))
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
    configs = [("same core (both on CPU 0)", 0, 0), ("unpinned", None, None)]
    if ncpu > 1:
        configs.insert(1, ("separate cores (server 0, client 1)", 0, 1))
    for name, sc, cc in configs:
        rates, rtfs = [], []
        for _ in range(args.repeat):
            r, rtf = run(args.steps, sc, cc)
            rates.append(r)
            rtfs.append(rtf)
        best = max(rates)
        print(
            f"  {name:38s} {best:8.0f} steps/s = {best / RATE:5.1f}x real time "
            f"(median {statistics.median(rates) / RATE:5.1f}x; server-reported {max(rtfs):5.1f}x)"
        )
    print("server per-step costs, in-process:")
    for k, v in profile().items():
        print(f"  {k:58s} {v:6.2f} us")


if __name__ == "__main__":
    sys.exit(main())
