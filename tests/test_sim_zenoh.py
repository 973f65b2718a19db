"""zenoh state of the real SITL process: matches the MAVLink ground truth; the monitor shows it."""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
import threading
import time

import numpy as np
import pytest
import zenoh

from heli_sitl.harness.client import SimClient
from heli_sitl.harness.launch import start_sitl
from heli_sitl.mavlink.dialect import MSG_HIL_STATE_QUATERNION, mavlink
from heli_sitl.sim.zenoh_pub import zenoh_config

FLAT = 0.075 / 0.165


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def router():
    """A zenoh peer listening on a loopback TCP endpoint (the SITL connects to it)."""
    zenoh.init_log_from_env_or("error")
    endpoint = f"tcp/127.0.0.1:{_free_port()}"
    session = zenoh.open(zenoh_config("peer", listen=[endpoint]))
    yield session, endpoint
    session.close()


class _Collector:
    def __init__(self, session, key: str) -> None:
        self.cond = threading.Condition()
        self.samples: list[dict] = []
        self.sub = session.declare_subscriber(key, self._on)

    def _on(self, sample) -> None:
        d = json.loads(sample.payload.to_bytes())
        with self.cond:
            self.samples.append(d)
            self.cond.notify_all()

    def wait(self, pred, timeout: float) -> bool:
        deadline = time.monotonic() + timeout
        with self.cond:
            while not pred(self.samples):
                left = deadline - time.monotonic()
                if left <= 0:
                    return False
                self.cond.wait(left)
            return True


def test_zenoh_state_matches_hil_state_quaternion(router):
    session, endpoint = router
    vid = f"zt{os.getpid()}"
    states = _Collector(session, f"heli_sitl/{vid}/state")
    sims = _Collector(session, f"heli_sitl/{vid}/sim")
    p = start_sitl("--speed", "max", "--zenoh-connect", endpoint, "--vehicle-id", vid)
    try:
        c = SimClient(port=p.port)
        c.command_long(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, MSG_HIL_STATE_QUATERNION, 20000)
        truth = {}
        _, hs = c.frame()
        for k in range(1500):  # 6 s, with a rotor run and a push of cyclic to move things
            c.send_controls(hs.time_usec, (0.3 * np.sin(k / 50), 0.0, FLAT, 0.1), run=True)
            others, hs = c.frame(hs.time_usec)
            for m in others:
                if m.get_msgId() == MSG_HIL_STATE_QUATERNION:
                    truth[m.time_usec] = m
        last = max(truth)
        assert states.wait(lambda s: any(d["time_usec"] >= last for d in s), 20.0)
        assert sims.wait(lambda s: len(s) >= 3, 20.0)
        c.close()
    finally:
        p.kill()
    matched = 0
    for d in states.samples:
        m = truth.get(d["time_usec"])
        if m is None:
            continue
        matched += 1
        assert d["lat"] * 1e7 == pytest.approx(m.lat, abs=1) and d["lon"] * 1e7 == pytest.approx(m.lon, abs=1)
        assert d["alt"] * 1e3 == pytest.approx(m.alt, abs=1)
        assert np.allclose(d["quat"], m.attitude_quaternion, atol=1e-6)
        assert np.allclose(d["rates"], [m.rollspeed, m.pitchspeed, m.yawspeed], atol=1e-6)
        assert np.allclose(np.array(d["vel_ned"]) * 100, [m.vx, m.vy, m.vz], atol=1)
        assert d["on_ground"] is True and 0.0 <= d["omega_ratio"] <= 1.0
    assert matched >= 250  # 50 Hz state, 50 Hz truth over 6 s
    assert max(d["omega_ratio"] for d in states.samples) == pytest.approx(6.0 / 8.0, abs=0.01)
    s = sims.samples[-1]
    assert s["lockstep"] is True and s["sensors"]["gps_fix"] is True and "resends" in s


def test_monitor_shows_the_live_state(router):
    _, endpoint = router
    vid = f"zm{os.getpid()}"
    p = start_sitl("--speed", "1", "--zenoh-connect", endpoint, "--vehicle-id", vid)
    try:
        c = SimClient(port=p.port)  # freewheeling at real time: state flows at 50 Hz
        cmd = [sys.executable, "-m", "heli_sitl", "monitor", "--zenoh-connect", endpoint, "--vehicle-id", vid]
        r = subprocess.run(
            [*cmd, "--count", "5", "--json", "--timeout", "20"], capture_output=True, text=True, timeout=60
        )
        assert r.returncode == 0, r.stderr
        rows = [json.loads(line) for line in r.stdout.splitlines()]
        states = [d for d in rows if d["key"].endswith("/state")]
        assert len(states) >= 5 and all(d["key"] == f"heli_sitl/{vid}/state" for d in states)
        r = subprocess.run(
            [*cmd, "--count", "3", "--timeout", "20"], capture_output=True, text=True, timeout=60
        )
        assert r.returncode == 0 and f"{vid}: t " in r.stdout and "GROUND" in r.stdout
        c.close()
    finally:
        p.kill()
    r = subprocess.run(
        [*cmd, "--timeout", "0.5"], capture_output=True, text=True, timeout=60
    )  # nothing flying any more
    assert r.returncode == 2 and r.stderr.strip().startswith("heli-sitl: error: no state")


def test_zenoh_failure_is_reported_once_and_the_sim_keeps_flying(tmp_path):
    p = start_sitl("--speed", "max", "--zenoh-connect", "nonsense-endpoint", console=tmp_path / "sitl.out")
    try:
        c = SimClient(port=p.port)
        _, hs = c.frame()
        for _ in range(500):
            c.send_controls(hs.time_usec, (0, 0, FLAT, 0), False)
            _, hs = c.frame(hs.time_usec)
        c.close()
        s = p.stop()
    finally:
        p.kill()
    assert s["lockstep_steps"] == 500
    assert p.console_text().count("zenoh unavailable") == 1
