"""The diagnosis of real telemetry logs: the SITL and the autopilot fly, the logs are diagnosed.

The SITL flies a vehicle file whose servos lag the commands by 40 ms (``[[effects]]
actuator_delay``); the autopilot, which does not know it, holds the helicopter through a seeded
sequence of offboard velocity steps from a ground station. The SITL writes its link's log
(``--tlog``: actuator commands, ground truth, sensors) and the ground station writes what it
receives (the estimator's ATTITUDE and LOCAL_POSITION_NED at 50 Hz), stamped on arrival as
ground stations do. The diagnosis is given the base model and both logs.
"""

from __future__ import annotations

import json
import struct
import sys
import time
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).parent))
from _gcs_client import Vehicle, mavlink
from test_gcs_failsafes import Station

from heli_sitl import cli
from heli_sitl.diagnose.run import diagnose
from heli_sitl.model.params import DEFAULT_VEHICLE, load_vehicle
from heli_sitl.recording import read_tlog

DELAY_S = 0.04
OFFBOARD_S = 35.0  # simulated seconds of velocity steps after the takeoff
VEL_ONLY = 0b0000_1101_1100_0111  # velocity setpoint; heading held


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


@pytest.fixture(scope="module")
def logs(tmp_path_factory) -> tuple[Path, Path]:
    d = tmp_path_factory.mktemp("tlog_flight")
    veh = d / "delayed.toml"
    delays = "".join(f"delta_{c}_s = {DELAY_S}\n" for c in ("lat", "lon", "col", "ped"))
    veh.write_text(DEFAULT_VEHICLE.read_text() + '\n[[effects]]\nname = "actuator_delay"\n' + delays)
    sitl_log, gcs_log = d / "sitl.tlog", d / "gcs.tlog"
    c = LoggingStation(gcs_log)
    sim_args = ("--no-zenoh", "--seed", "9", "--tlog", str(sitl_log), "--vehicle", str(veh))
    v = Vehicle(d / "ap.out", [c.port], *sim_args)
    try:
        c.pump(lambda m: m.get_type() == "HEARTBEAT")
        for msg_id in (mavlink.MAVLINK_MSG_ID_ATTITUDE, mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED):
            r = c.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, 20000)
            assert r == mavlink.MAV_RESULT_ACCEPTED
        c.take_off()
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
        t_next = t0
        while c.sim_s() - t0 < OFFBOARD_S:
            if c.sim_s() >= t_next:  # a new velocity step every 1-2.5 s
                vel = [float(x) for x in rng.uniform([-1.5, -1.5, -0.4], [1.5, 1.5, 0.4])]
                t_next += float(rng.uniform(1.0, 2.5))
            c.pump(lambda m: (send(), m.get_type() == "ATTITUDE")[1], 10.0)
    finally:
        summary = v.stop()
        c.log.close()
    assert summary["hard_landings"] == 0 and summary["lockstep_steps"] > 0
    return sitl_log, gcs_log


def test_ground_truth_log_names_the_delay_the_sitl_flew(logs, capsys):
    sitl_log, _ = logs
    code = cli.main(["diagnose", str(sitl_log), "--states", "truth", "--json", "--quiet"])
    assert code == 0
    out = json.loads(capsys.readouterr().out)
    assert out["verdict"] == "missing physics found"
    assert [e["name"] for e in out["effects"]] == ["actuator_delay"]
    fit = out["effects"][0]["parameters"]
    for channel in ("delta_lat_s", "delta_lon_s"):
        assert fit[channel] == pytest.approx(DELAY_S, rel=0.25), fit
    assert out["effects"][0]["held_out_improvement"] >= 0.30


def test_estimator_log_is_aligned_with_the_truth_and_invents_nothing(logs):
    """The ground station's log (arrival stamps) and the SITL's merge by the messages' own times:
    the estimator's recording lies on the truth's. Its states are less precise (gyro noise, the
    filter's velocity), so the 40 ms delay need not pass the identifiability test on this short
    flight, but no other physics may be named."""
    sitl_log, _ = logs
    est = read_tlog(list(logs), states="estimate", average_inputs=True)
    tru = read_tlog(sitl_log, states="truth", average_inputs=True)
    assert np.all(np.isnan(est.column("a_s"))) and est.accel is not None
    assert np.allclose(np.diff(est.time), 0.02)
    _, ie, it = np.intersect1d(np.round(est.time, 3), np.round(tru.time, 3), return_indices=True)
    flying = (tru.extra["armed"][it] > 0) & (tru.column("z_n")[it] < -1.0)
    assert flying.sum() > 1000  # 20 s of the flight in the air, on common times
    ie, it = ie[flying], it[flying]
    for name, tol in (("phi", 0.01), ("theta", 0.01), ("u", 0.1), ("v", 0.1), ("w", 0.1), ("p", 0.02)):
        rms = float(np.sqrt(np.mean((est.column(name)[ie] - tru.column(name)[it]) ** 2)))
        assert rms < tol, (name, rms)
    # the same commands averaged over the same row periods (to rounding: a row period at the end of
    # one log is extrapolated from the row before it)
    np.testing.assert_allclose(est.inputs[ie], tru.inputs[it], rtol=0, atol=1e-9)
    names = [e["name"] for e in diagnose(est, load_vehicle()).as_json()["effects"]]
    assert set(names) <= {"actuator_delay"}, names
