"""Failsafes over the real processes: GCS link loss (Hold, then RTL), GPS loss (level, descend,
land) and a diverged estimate after a GPS jump (land without position control); each announced in
STATUSTEXT. (Offboard setpoint loss -> Hold: tests/test_autopilot_gcs.py.)"""

from __future__ import annotations

import math
import struct
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
import numpy as np
import pytest
from _gcs_client import Client, Vehicle, mavlink

from heli_sitl.logs.csv import read_csv

HOLD, RTL, LAND = (4 << 16) | (3 << 24), (4 << 16) | (5 << 24), (4 << 16) | (6 << 24)
ARMED = mavlink.MAV_MODE_FLAG_SAFETY_ARMED
NAN = math.nan


class Station(Client):
    """A ground station that answers every autopilot heartbeat with its own while ``beating``."""

    beating = True

    def pump(self, until, timeout: float = 60.0):
        def step(m):
            if m.get_type() == "HEARTBEAT" and self.beating and self.peer is not None:
                self.send(
                    self.mav.heartbeat_encode(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
                )
            return until(m)

        return super().pump(step, timeout)

    def sim_s(self) -> float:
        return self.last["ATTITUDE"].time_boot_ms * 1e-3

    def text(self, part: str, timeout: float = 60.0):
        return self.pump(lambda m: m.get_type() == "STATUSTEXT" and part in m.text, timeout)

    def set_param(self, name: str, value: float) -> None:
        """PARAM_SET as REAL32 (as MAVProxy sends it); the echo read by its type (INT32 bytewise)."""
        self.send(self.mav.param_set_encode(1, 1, name.encode(), value, mavlink.MAV_PARAM_TYPE_REAL32))
        got = self.pump(lambda m: m.get_type() == "PARAM_VALUE" and m.param_id == name, 5.0)
        echo = got.param_value
        if got.param_type == mavlink.MAV_PARAM_TYPE_INT32:
            echo = struct.unpack("<i", struct.pack("<f", echo))[0]
        assert echo == value

    def take_off(self) -> None:
        """NAV_TAKEOFF (arms once the pre-arm checks pass), then wait for Hold at the takeoff height."""
        for _ in range(600):
            r = self.command(mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, NAN, NAN, NAN, NAN)
            if r == mavlink.MAV_RESULT_ACCEPTED:
                break
            self.pump(lambda m: m.get_type() == "HEARTBEAT", 10.0)
        self.text("Mode TAKEOFF", 10.0)
        self.text("Mode HOLD", 90.0)


def _start(tmp_path, *sim_args):
    c = Station()
    v = Vehicle(tmp_path / "ap.out", [c.port], "--no-zenoh", "--seed", "9", *sim_args)
    c.pump(lambda m: m.get_type() == "HEARTBEAT")
    return c, v


def test_gcs_link_loss_holds_then_returns_and_lands(tmp_path):
    c, v = _start(tmp_path)
    try:
        c.pump(lambda m: m.get_type() == "ATTITUDE")
        c.set_param("COM_DL_LOSS_T", 2.0)
        c.set_param("HELI_DLL_RTL_T", 3.0)
        c.take_off()
        c.beating = False  # the ground station goes silent
        c.text("Failsafe: GCS link lost, Hold", 60.0)
        t_hold = c.sim_s()
        c.pump(lambda m: m.get_type() == "HEARTBEAT" and m.custom_mode == HOLD, 5.0)
        c.text("Failsafe: GCS link still lost, RTL", 30.0)
        assert c.sim_s() - t_hold >= 3.0 - 0.2  # Held for HELI_DLL_RTL_T first
        c.pump(lambda m: m.get_type() == "HEARTBEAT" and m.custom_mode == RTL, 5.0)
        c.beating = True
        c.text("GCS link regained", 10.0)
        c.pump(lambda m: m.get_type() == "HEARTBEAT" and not m.base_mode & ARMED, 120.0)
        pos = c.last["LOCAL_POSITION_NED"]
        home = c.last["HOME_POSITION"]
        assert math.hypot(pos.x - home.x, pos.y - home.y) < 1.5  # landed back over home (estimate)
    finally:
        summary = v.stop()
    assert summary["touchdowns"] >= 1 and summary["hard_landings"] == 0  # the SITL's ground truth


def test_gps_loss_levels_and_descends_to_a_soft_landing(tmp_path):
    scenario = tmp_path / "gps_loss.toml"
    scenario.write_text("[[gps_outage]]\nstart_s = 35.0\nduration_s = 120.0\n")
    c, v = _start(tmp_path, "--scenario", str(scenario))
    try:
        c.take_off()
        c.text("Failsafe: GPS lost, level and descend", 60.0)
        assert c.sim_s() >= 35.0
        c.seen.clear()
        c.text("Landing detected", 60.0)
        att = c.of("ATTITUDE")
        assert max(max(abs(a.roll), abs(a.pitch)) for a in att) < math.radians(10)  # level
        vz = [m.vz for m in c.of("LOCAL_POSITION_NED")]
        assert max(vz) < 0.35 + 0.25  # slowly: MPC_LAND_SPEED
        assert c.sim_s() < 35.0 + 120.0  # down before the fix came back
        c.text("Disarmed (landed)", 10.0)
    finally:
        summary = v.stop()
    assert summary["gps_fix_losses"] >= 1
    assert summary["touchdowns"] >= 1 and summary["hard_landings"] == 0  # the SITL's ground truth


def test_a_second_sitl_client_is_refused_and_the_autopilot_keeps_flying(tmp_path):
    """A second local client of the SITL while the autopilot flies is refused at once: it gets no
    frame, so it cannot answer in the autopilot's place; the autopilot keeps its link and the hover."""
    import socket

    c, v = _start(tmp_path)
    try:
        c.take_off()
        before = c.pump(lambda m: m.get_type() == "LOCAL_POSITION_NED", 5.0)
        c.seen.clear()
        intruder = socket.create_connection(("127.0.0.1", v.sitl.port), timeout=5.0)
        v.sitl.wait_event("refused", 30.0)
        intruder.settimeout(5.0)
        assert intruder.recv(65536) == b""  # closed at once, never sent a frame
        intruder.close()
        for _ in range(30):  # 3 s of simulated time after it: still holding where it was
            after = c.pump(lambda m: m.get_type() == "LOCAL_POSITION_NED", 10.0)
        assert math.dist((after.x, after.y, after.z), (before.x, before.y, before.z)) < 1.0
        assert c.pump(lambda m: m.get_type() == "HEARTBEAT", 5.0).base_mode & ARMED
        assert not any("SITL link" in m.text for m in c.of("STATUSTEXT"))
    finally:
        summary = v.stop()
    assert summary["refused_clients"] == 1 and summary["connections"] == 1
    assert summary["hard_landings"] == 0


@pytest.mark.parametrize("jump", [(60.0, 0.0, 0.0), (0.0, -25.0, 3.0)], ids=["60m_north", "25m_west_3m_down"])
def test_gps_jump_the_estimate_diverges_and_it_lands_where_it_was(tmp_path, jump):
    """A GPS jump of tens of metres while holding 5 m up: the estimator's gate rejects every fix,
    the autopilot declares the estimate diverged and lands without position control, near the point
    where the jump happened (ground truth), not over where the false fixes put it."""
    t_jump = 35.0
    scenario = tmp_path / "gps_jump.toml"
    scenario.write_text(
        f'[[fault]]\nunit = "gps"\ntype = "wrong"\nstart_s = {t_jump}\nvalue = {list(jump)}\n'
    )
    truth_csv = tmp_path / "truth.csv"
    c, v = _start(tmp_path, "--scenario", str(scenario), "--csv", str(truth_csv))
    try:
        c.take_off()
        assert c.sim_s() < t_jump  # holding before the jump
        c.text("Failsafe: EKF diverged, land (GPS rejected", 60.0)
        t_fs = c.sim_s()
        assert t_jump + 2.0 <= t_fs + 0.2 and t_fs < t_jump + 2.0 + 1.0  # HELI_EKF_REJ_T (2 s) of rejections
        c.pump(lambda m: m.get_type() == "HEARTBEAT" and m.custom_mode == LAND, 5.0)
        # nothing that needs a position flies now: Hold and RTL are refused
        assert c.command(mavlink.MAV_CMD_DO_SET_MODE, 1.0, 4.0, 3.0) == mavlink.MAV_RESULT_DENIED
        assert c.command(mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH) == mavlink.MAV_RESULT_DENIED
        c.seen.clear()
        c.text("Landing detected", 60.0)
        att = c.of("ATTITUDE")
        assert max(max(abs(a.roll), abs(a.pitch)) for a in att) < math.radians(10)  # level
        c.text("Disarmed (landed)", 10.0)
    finally:
        summary = v.stop()
    assert summary["touchdowns"] >= 1 and summary["hard_landings"] == 0
    rec = read_csv(truth_csv)
    t, n, e = rec.column("time_s"), rec.column("x_n"), rec.column("y_n")
    k0 = int(np.searchsorted(t, t_jump))
    drift = np.hypot(n[k0:] - n[k0], e[k0:] - e[k0])
    assert drift.max() < 3.0, drift.max()  # truth: it stayed over the point of the jump


def test_divergence_is_read_from_the_estimators_gate():
    """In-process, a vehicle standing still with seeded GPS noise: a minute of consistent fixes never
    reads as divergence; a 60 m jump does once every fix has failed the gate for HELI_EKF_REJ_T, and
    arming is refused meanwhile; consistent fixes again end it; without fixes the covariance does."""
    from autopilot.core import Autopilot

    ap = Autopilot()
    rng = np.random.default_rng(5)
    acc, gyr, mag = np.array([0.0, 0.0, -9.781]), np.zeros(3), np.array([0.4, 0.0, -0.11])
    lat0, lon0 = 1.2966, 103.7764
    deg_per_m = 1.0 / 111_320.0
    seen: list[tuple[float, str]] = []

    def fly(t_end_s: float, north_m: float = 0.0) -> None:
        while ap.t < t_end_s:
            t = ap.t_us + 4000
            if ap.frames % 50 == 0:
                n, e = rng.normal(0.0, 0.3, 2)
                lat, lon = lat0 + (n + north_m) * deg_per_m, lon0 + e * deg_per_m
                ap.gps(t - 150000, lat, lon, 25.0 + rng.normal(0, 0.5), rng.normal(0, 0.05, 3), 3)
            ap.sensor_frame(t, acc + rng.normal(0, 0.05, 3), gyr, mag, 25.0 + rng.normal(0, 0.2))
            seen.append((ap.t, ap.divergence()))

    fly(60.0)
    assert ap.est.converged()[0] and not any(why for _, why in seen)
    assert ap.prearm() == ""
    seen.clear()
    fly(66.0, north_m=60.0)
    first = next(t for t, why in seen if why)
    assert 60.0 + 2.0 <= first <= 60.0 + 2.0 + 0.5
    assert seen[-1][1].startswith("GPS rejected")
    assert ap.prearm().startswith("estimate diverged")
    fly(70.0)
    assert ap.divergence() == ""
    # no fixes at all: the position covariance grows until it passes COM_POS_FS_EPH
    ap.params.set("COM_POS_FS_EPH", 0.5)
    t_last_fix = ap.t
    while not ap.divergence() and ap.t < t_last_fix + 120.0:
        t = ap.t_us + 4000
        ap.sensor_frame(t, acc + rng.normal(0, 0.05, 3), gyr, mag, 25.0 + rng.normal(0, 0.2))
    sd = ap.est.std()
    assert ap.divergence() == f"eph {math.hypot(sd[6], sd[7]):.1f} m"
    assert math.hypot(sd[6], sd[7]) > 0.5
