"""Flight benchmarks of the bundled autopilot on the SITL (run by hand: python bench/bench_flight.py).

1. Loop speed: the hover mission through the two real processes at --speed max: real-time factor
   (simulated / wall seconds, with the SITL's own lockstep figure) and the CPU time each process
   spent per frame (each reports its own at exit), on one CPU and unpinned, over a Unix-domain
   socket and over TCP loopback; 60 s on the ground the same ways; then the per-frame cost of the
   pieces of the autopilot's loop.
2. Velocity step 0 -> 5 m/s in offboard mode on the SITL (default sensor noise): the autopilot's own
   code driven in this process against the real ``heli-sitl sim`` process, scored on ground truth.
3. The missions: hover in turbulence, the three paper flights (dash 14 m/s, sideslip 7 m/s, climb
   2 m/s), with their flight-quality and estimator metrics.

Every figure is printed from one run; nothing here is asserted.
"""

from __future__ import annotations

import os

os.environ["MAVLINK20"] = "1"
os.environ.setdefault("MAVLINK_DIALECT", "common")

import argparse
import json
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

ROOT = Path(__file__).resolve().parent.parent
MISSIONS = ROOT / "missions"


def loop_speed() -> None:
    from autopilot.mission import read_plan
    from heli_sitl.harness.fly import fly

    print("1. loop speed (hover mission in turbulence, --speed max, GCS link and truth recording on)")
    items, _ = read_plan(MISSIONS / "hover.plan")
    for pin, tcp in ((False, False), (True, False), (False, True), (True, True)):
        with tempfile.TemporaryDirectory() as tmp:
            t0 = time.perf_counter()
            scenario = MISSIONS / "hover.scenario.toml"
            res = fly(items, scenario, None, "max", Path(tmp), 200.0, pin=pin, tcp=tcp)
            wall = time.perf_counter() - t0
            summary = res.sitl
            cpu_s, cpu_a = summary.get("cpu_us_per_step"), summary.get("autopilot_cpu_us_per_frame")
        sim = summary.get("sim_time_s", res.sim_s)
        where = ("one CPU shared" if pin else "unpinned") + (", TCP loopback" if tcp else ", Unix socket")
        print(f"   {where}: flight ok: {res.ok} {res.reason}")
        print(
            f"     simulated {sim:.1f} s in {wall:.1f} s wall, start-up included: {sim / wall:.1f}x real time"
        )
        print(f"     in lockstep (the SITL's figure, start-up excluded): {summary.get('rtf')}x real time")
        print(f"     CPU per 4 ms frame: SITL {cpu_s} us, autopilot {cpu_a} us")
    steady_state()
    frame_costs()


# the SITL as the benchmarks start it (heli_sitl.harness.launch): any free port, as fast as it goes
SITL_ARGS = ("--speed", "max", "--no-zenoh")


def _pair(duration: float, pin: bool, tcp: bool = False) -> tuple[float, dict, float | None]:
    """SITL (--duration) and autopilot (no GCS), the vehicle idle on the ground: (rtf, summary, AP us);
    linked over TCP loopback with ``tcp``, else over a Unix-domain socket."""
    from heli_sitl.harness.fly import shared_cpu
    from heli_sitl.harness.launch import start_pair

    cpu = shared_cpu() if pin else None
    with tempfile.TemporaryDirectory() as tmp:
        unix = None if tcp else Path(tmp) / "sitl.sock"
        pair = start_pair(
            [*SITL_ARGS, "--duration", str(duration)], ["--no-gcs", "--connect-timeout", "5"],
            unix_path=unix, cpu=cpu,
        )  # fmt: skip
        pair.sitl.proc.wait()
        summary = pair.stop()
    return summary.get("rtf", 0.0), summary, summary.get("autopilot_cpu_us_per_frame")


def steady_state() -> None:
    """60 s on the ground in lockstep: one CPU shared (as ``heli-sitl fly`` runs) and two CPUs."""
    for pin, tcp in ((True, False), (False, False), (True, True), (False, True)):
        label = ("one CPU shared" if pin else "two CPUs") + (", TCP loopback" if tcp else ", Unix socket")
        rtf, s, cpu_a = _pair(60.0, pin, tcp)
        print(f"   steady state on the ground, {label}: {rtf:.1f}x real time in lockstep; CPU per frame:")
        print(f"     SITL {s.get('cpu_us_per_step')} us, autopilot {cpu_a} us (no GCS link, no log)")


def frame_costs() -> None:
    from autopilot.core import Autopilot
    from autopilot.modes import Mode, Phase
    from autopilot.sim_link import FAST_IDS
    from heli_sitl.mavlink.codecs import pack_hil_actuator_controls
    from heli_sitl.mavlink.stream import StreamDecoder

    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=51)
    msg = mav.hil_sensor_encode(
        123456, 0.1, 0.2, -9.8, 0.01, 0.02, 0.03, 0.4, 0.0, -0.1, 1010.0, 0.0, 25.0, 30.0, 0x1FFF, 0
    )
    buf = msg.pack(mav)
    rx = mavlink.MAVLink(None)
    n = 20000
    t0 = time.perf_counter()
    for _ in range(n):
        rx.parse_buffer(buf)
    parse_pymavlink = (time.perf_counter() - t0) / n * 1e6
    dec = StreamDecoder(mavlink.MAVLink(None), FAST_IDS)
    t0 = time.perf_counter()
    for _ in range(n):
        dec.feed(buf)
    parse = (time.perf_counter() - t0) / n * 1e6
    tx = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    c = [0.0] * 16
    t0 = time.perf_counter()
    for _ in range(n):
        pack_hil_actuator_controls(tx, 123456, c, 129, 1)
    encode = (time.perf_counter() - t0) / n * 1e6
    ap = Autopilot()
    acc, gyr, mag = np.array([0.0, 0.0, -9.781]), np.zeros(3), np.array([0.4, 0.0, -0.11])
    t = 0
    for k in range(250 * 6):
        t += 4000
        if k % 50 == 0:
            ap.gps(t - 150000, 1.2966, 103.7764, 25.0, np.zeros(3), 3)
        ap.sensor_frame(t, acc, gyr, mag if k % 2 == 0 else None, 25.0 if k % 5 == 0 else None)
    ap.arm()
    ap.phase = Phase.FLYING  # time the flying path: estimator, mode logic, cascade
    ap.mode = Mode.HOLD
    t0 = time.perf_counter()
    for k in range(n):
        t += 4000
        ap.sensor_frame(t, acc, gyr, mag if k % 2 == 0 else None, 25.0 if k % 5 == 0 else None)
    frame = (time.perf_counter() - t0) / n * 1e6
    print("   autopilot per 4 ms frame (this machine, now):")
    print(f"     HIL_SENSOR decode {parse:.1f} us (pymavlink's parser: {parse_pymavlink:.1f} us),")
    print(f"     HIL_ACTUATOR_CONTROLS encode {encode:.1f} us, estimator + modes + cascade {frame:.1f} us;")
    print("     budget of both processes at 30x real time: 133 us")


def velocity_step(seed: int = 3) -> None:
    """Offboard 0 -> 5 m/s north at 5 m height, truth from HIL_STATE_QUATERNION."""
    from autopilot.core import Autopilot
    from autopilot.modes import Mode
    from autopilot.sim_link import SimLink
    from heli_sitl.harness.launch import start_sitl

    sitl = start_sitl(*SITL_ARGS, "--seed", str(seed))
    port = sitl.port
    try:
        ap = Autopilot()
        link = SimLink(port=port)
        self0 = resource.getrusage(resource.RUSAGE_SELF)
        wall0 = time.perf_counter()
        link.set_message_interval(mavlink.MAVLINK_MSG_ID_HIL_STATE_QUATERNION, 4000)
        rows, last, truth_v, t_step = [], -1, None, None
        while True:
            for m in link.receive():
                mid = m.get_msgId()
                if mid == mavlink.MAVLINK_MSG_ID_HIL_STATE_QUATERNION:
                    truth_v = (m.vx * 0.01, m.vy * 0.01, m.vz * 0.01)
                elif mid == mavlink.MAVLINK_MSG_ID_HIL_GPS:
                    v = np.array([m.vn, m.ve, m.vd]) * 0.01
                    ap.gps(m.time_usec, m.lat * 1e-7, m.lon * 1e-7, m.alt * 1e-3, v, m.fix_type)
                elif mid == mavlink.MAVLINK_MSG_ID_HIL_SENSOR and m.time_usec != last:
                    last = m.time_usec
                    upd = m.fields_updated
                    mag = np.array([m.xmag, m.ymag, m.zmag]) if upd & 0x1C0 else None
                    baro = m.pressure_alt if upd & 0x800 else None
                    acc = np.array([m.xacc, m.yacc, m.zacc])
                    gyr = np.array([m.xgyro, m.ygyro, m.zgyro])
                    c = ap.sensor_frame(m.time_usec, acc, gyr, mag, baro)
                    link.send_actuators(m.time_usec, c, ap.armed, int(ap.mode))
                    if not ap.armed and ap.prearm() == "":
                        ap.takeoff(5.0)
                    if ap.mode == Mode.HOLD and ap.armed and t_step is None and ap.t > 30.0:
                        ap.offboard_setpoint(None, np.zeros(3), None)
                        ap.set_mode(Mode.OFFBOARD)
                        t_step = ap.t + 2.0
                    if t_step is not None:
                        v = 5.0 if ap.t >= t_step else 0.0
                        ap.offboard_setpoint(None, np.array([v, 0.0, 0.0]), 0.0)
                        if truth_v is not None:
                            rows.append((ap.t - t_step, *truth_v))
                        if ap.t > t_step + 12.0:
                            raise StopIteration
    except StopIteration:
        pass
    finally:
        wall = time.perf_counter() - wall0
        self1 = resource.getrusage(resource.RUSAGE_SELF)
        ch0 = resource.getrusage(resource.RUSAGE_CHILDREN)
        sitl.terminate()
        ch1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    frames = ap.frames
    cpu_ap = (self1.ru_utime - self0.ru_utime) + (self1.ru_stime - self0.ru_stime)
    cpu_sitl = (ch1.ru_utime - ch0.ru_utime) + (ch1.ru_stime - ch0.ru_stime)
    rtf = ap.t / wall
    print(f"   where the time goes ({frames} frames, {ap.t:.1f} s simulated, {wall:.1f} s wall: {rtf:.1f}x):")
    print(
        f"     autopilot loop {cpu_ap / frames * 1e6:.0f} us CPU per frame (TCP, MAVLink, estimator, control)"
    )
    print(f"     SITL {cpu_sitl / frames * 1e6:.0f} us CPU per frame (physics, sensors, MAVLink, start-up)")
    d = np.array(rows)
    after = d[d[:, 0] >= 0]
    frac = after[:, 1] / 5.0
    t10 = after[np.argmax(frac >= 0.1), 0]
    t90 = after[np.argmax(frac >= 0.9), 0]
    print("2. velocity step 0 -> 5 m/s (offboard, SITL with default sensor noise, truth)")
    print(f"   10-90 % rise {t90 - t10:.2f} s, overshoot {max(0.0, frac.max() - 1.0) * 100:.1f} %, "
          f"speed 8-12 s after the step {after[after[:, 0] > 8, 1].mean():.2f} m/s")  # fmt: skip


def missions() -> None:
    print("3. missions (heli-sitl fly --json)")
    for name in ("hover", "dash", "sideslip", "climb"):
        cmd = [
            sys.executable,
            "-m",
            "heli_sitl",
            "fly",
            str(MISSIONS / f"{name}.plan"),
            "--json",
            "--no-baseline",
        ]
        r = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT)
        try:
            m = json.loads(r.stdout)
        except json.JSONDecodeError:
            print(f"   {name}: failed: {r.stderr.strip()}")
            continue
        keys = (
            "hold_horizontal_rms_m", "hold_vertical_rms_m", "hold_heading_rms_deg", "speed_err_rms_max_ms",
            "cross_track_max_m", "touchdown_speed_ms", "est_roll_pitch_rms_deg", "est_heading_rms_deg",
            "est_velocity_rms_ms", "est_position_rms_m", "est_position_rel_rms_m",
        )  # fmt: skip
        parts = [f"{k}={m[k]:.3f}" for k in keys if k in m]
        bands = " ".join(f"band[{k}]={v:.1f}s" for k, v in m.get("bands", {}).items())
        print(f"   {name}: {' '.join(parts)} {bands}")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--only", choices=("speed", "step", "missions"))
    a = p.parse_args()
    if a.only in (None, "speed"):
        loop_speed()
    if a.only in (None, "step"):
        velocity_step()
    if a.only in (None, "missions"):
        missions()


if __name__ == "__main__":
    main()
