"""Failsafes over the real processes: GCS link loss (Hold, then RTL) and GPS loss (level, descend, land);
each announced in STATUSTEXT. (Offboard setpoint loss -> Hold: tests/test_autopilot_gcs.py.)"""

from __future__ import annotations

import math
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
from _gcs_client import Client, Vehicle, mavlink

HOLD, RTL = (4 << 16) | (3 << 24), (4 << 16) | (5 << 24)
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
        self.send(self.mav.param_set_encode(1, 1, name.encode(), value, mavlink.MAV_PARAM_TYPE_REAL32))
        got = self.pump(lambda m: m.get_type() == "PARAM_VALUE" and m.param_id == name, 5.0)
        assert got.param_value == value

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


def test_sitl_link_loss_the_autopilot_waits_and_resumes(tmp_path):
    import socket

    c, v = _start(tmp_path)
    try:
        c.take_off()
        before = c.pump(lambda m: m.get_type() == "LOCAL_POSITION_NED", 5.0)
        # another client connects to the SITL: it replaces the autopilot's connection (docs/sim.md)
        intruder = socket.create_connection(("127.0.0.1", v.sitl.port), timeout=5.0)
        v.sitl.wait_for(r"client connected", 30.0, count=2)
        intruder.close()
        c.text("SITL link lost: waiting", 30.0)
        c.text("SITL link back: resuming", 30.0)
        for _ in range(30):  # 3 s of simulated time after the gap: still holding where it was
            after = c.pump(lambda m: m.get_type() == "LOCAL_POSITION_NED", 10.0)
        assert math.dist((after.x, after.y, after.z), (before.x, before.y, before.z)) < 1.0
        assert c.pump(lambda m: m.get_type() == "HEARTBEAT", 5.0).base_mode & ARMED
    finally:
        summary = v.stop()
    assert summary["connections"] >= 3 and summary["hard_landings"] == 0
