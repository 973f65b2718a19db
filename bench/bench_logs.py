"""Benchmark: read a 20-minute PX4 ULog of a helicopter flight onto the 100 Hz grid.

Target: at most 10 s on a 2-core machine. The log is written by tests/_logwriters.py at PX4's
usual rates: sensor_combined, vehicle_angular_velocity, vehicle_acceleration, the torque and
thrust setpoints, actuator_servos and actuator_motors at 250 Hz, vehicle_attitude at 200 Hz,
vehicle_local_position at 100 Hz, and topics a real log holds that the reader does not need
(sensor_gyro and sensor_accel at 400 Hz, estimator_states at 100 Hz, battery_status at 10 Hz):
about 4 million messages. The flight is a 60-s closed-loop model flight at 250 Hz, repeated.
Wall time and CPU time (os.times, this process) of the read are printed, measured in one run.

    python3 bench/bench_logs.py [--minutes 20] [--keep FILE]
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from _flightlogs import Flight, Rates, flight_from_recording, write_px4_ulog

from heli_sitl import logs
from heli_sitl.diagnose.flight import FlightPlan, fly
from heli_sitl.effects import EffectSet
from heli_sitl.model.params import load_vehicle


def long_flight(minutes: float) -> Flight:
    rec = fly(load_vehicle(), EffectSet(), FlightPlan(duration_s=60.0, dt=0.004, substeps=1), seed=8)
    one = flight_from_recording(rec)
    reps = int(np.ceil(minutes))
    span = one.t[-1] - one.t[0] + 0.004
    t = np.concatenate([one.t + k * span for k in range(reps)])
    tile = lambda a: np.concatenate([a] * reps)  # noqa: E731
    return Flight(t, tile(one.U), tile(one.X), tile(one.A), t.copy(), tile(one.gyro), tile(one.acc))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--minutes", type=float, default=20.0)
    ap.add_argument("--keep", help="write the ULog here (default: a temporary file)")
    ap.add_argument("--read", metavar="FILE", help="only read this ULog (written before with --keep)")
    args = ap.parse_args()
    if args.read:
        logs.read(args.read)  # the compiled scan's first call loads its cached machine code
        return _timed(Path(args.read))
    t0 = time.perf_counter()
    fl = long_flight(args.minutes)
    path = Path(args.keep) if args.keep else Path(tempfile.mkdtemp(prefix="bench_logs_")) / "flight.ulg"
    extra = {"sensor_gyro": 400.0, "sensor_accel": 400.0, "estimator_states": 100.0, "battery_status": 10.0}
    rates = Rates(attitude=200.0, position=100.0)
    write_px4_ulog(fl, path, seed=1, rates=rates, landed=np.zeros(len(fl.t), bool), extra_topics=extra)
    t1 = time.perf_counter()
    size = path.stat().st_size
    print(f"wrote {path} ({size / 1e6:.0f} MB, {fl.t[-1] - fl.t[0]:.0f} s of flight) in {t1 - t0:.0f} s")
    _timed(path)
    if not args.keep:
        path.unlink()


def _timed(path: Path) -> None:
    c0, w0 = os.times(), time.perf_counter()
    rec = logs.read(path)
    c1, w1 = os.times(), time.perf_counter()
    cpu = (c1.user - c0.user) + (c1.system - c0.system)
    print(f"read: {w1 - w0:.2f} s wall, {cpu:.2f} s CPU; {len(rec)} rows at {1 / rec.sample_period:.0f} Hz, "
          f"{len(rec.segments)} segment(s)")  # fmt: skip
    print(
        f"target 10 s: {'met' if w1 - w0 <= 10.0 else 'NOT met'} (wall time; the CPU time is what a "
        "machine shared with other work keeps)"
    )


if __name__ == "__main__":
    main()
