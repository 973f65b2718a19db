"""The SITL and the autopilot fly one flight with a concealed 40 ms servo delay; its logs.

The SITL flies a vehicle file whose servos lag the commands by 40 ms (``[[effects]]
actuator_delay``); the autopilot, which does not know it, holds the helicopter through a seeded
sequence of offboard velocity steps from a ground station. The SITL writes its link's log
(``--tlog``: actuator commands, ground truth, sensors) and its ground truth at every frame
(``--csv``); the ground station writes what it receives (the estimator's ATTITUDE and
LOCAL_POSITION_NED at 50 Hz), stamped on arrival as ground stations do. Flown once per test
session (the ``delay_flight`` fixture) for the tlog, CSV, ULog and DataFlash readers' proofs.
"""

from __future__ import annotations

import struct
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from _gcs_client import Vehicle, mavlink
from test_gcs_failsafes import Station

from heli_sitl.model.params import DEFAULT_VEHICLE

DELAY_S = 0.04
OFFBOARD_S = 35.0  # simulated seconds of velocity steps after the takeoff
VEL_ONLY = 0b0000_1101_1100_0111  # velocity setpoint; heading held
OFFBOARD = 6 << 16  # PX4's custom mode (main mode 6)
# the script answers each ATTITUDE with a setpoint; at --speed max on a busy machine its setpoints can
# come more than PX4's default 1 s of simulated time apart, and the vehicle would fall back to Hold
OFFBOARD_LOSS_S = 10.0


@dataclass(frozen=True)
class DelayFlight:
    sitl_tlog: Path
    gcs_tlog: Path
    truth_csv: Path


class LoggingStation(Station):
    """A ground station that writes every message it receives to a .tlog (arrival time stamps)."""

    def __init__(self, path: Path) -> None:
        super().__init__()
        self.log = open(path, "wb")

    def pump(self, until, timeout: float = 60.0):
        def step(m):
            self.log.write(struct.pack(">Q", int(time.time() * 1e6)) + bytes(m.get_msgbuf()))
            return until(m)

        return super().pump(step, timeout)


def fly(d: Path) -> DelayFlight:
    veh = d / "delayed.toml"
    delays = "".join(f"delta_{c}_s = {DELAY_S}\n" for c in ("lat", "lon", "col", "ped"))
    veh.write_text(DEFAULT_VEHICLE.read_text() + '\n[[effects]]\nname = "actuator_delay"\n' + delays)
    sitl_log, gcs_log, truth = d / "sitl.tlog", d / "gcs.tlog", d / "truth.csv"
    c = LoggingStation(gcs_log)
    sim_args = (
        "--no-zenoh",
        "--seed",
        "9",
        "--tlog",
        str(sitl_log),
        "--csv",
        str(truth),
        "--vehicle",
        str(veh),
    )
    v = Vehicle(d / "ap.out", [c.port], *sim_args)
    try:
        c.pump(lambda m: m.get_type() == "HEARTBEAT")
        for msg_id in (mavlink.MAVLINK_MSG_ID_ATTITUDE, mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED):
            r = c.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, 20000)
            assert r == mavlink.MAV_RESULT_ACCEPTED
        c.take_off()
        c.set_param("COM_OF_LOSS_T", OFFBOARD_LOSS_S)
        rng = np.random.default_rng(5)
        vel = [0.0, 0.0, 0.0]

        def send() -> None:
            c.send(
                c.mav.set_position_target_local_ned_encode(
                    0, 1, 1, mavlink.MAV_FRAME_LOCAL_NED, VEL_ONLY, 0, 0, 0, *vel, 0, 0, 0, 0, 0
                )
            )

        send()
        assert c.command(mavlink.MAV_CMD_DO_SET_MODE, 1.0, 6.0, 0.0) == mavlink.MAV_RESULT_ACCEPTED
        t0 = c.sim_s()
        n_seen = len(c.seen)
        t_next = t0
        while c.sim_s() - t0 < OFFBOARD_S:
            if c.sim_s() >= t_next:  # a new velocity step every 1-2.5 s
                vel = [float(x) for x in rng.uniform([-1.5, -1.5, -0.4], [1.5, 1.5, 0.4])]
                t_next += float(rng.uniform(1.0, 2.5))
            c.pump(lambda m: (send(), m.get_type() == "ATTITUDE")[1], 10.0)
        modes = {m.custom_mode for m in c.seen[n_seen:] if m.get_type() == "HEARTBEAT"}
        assert modes == {OFFBOARD}, f"the velocity steps were not all flown in Offboard: {modes}"
    finally:
        summary = v.stop()
        c.log.close()
    assert summary["hard_landings"] == 0 and summary["lockstep_steps"] > 0
    return DelayFlight(sitl_log, gcs_log, truth)
