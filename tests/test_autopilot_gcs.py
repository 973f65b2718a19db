"""The GCS link of the autopilot process, spoken to over real UDP by a pymavlink client, with the real
SITL process behind it: heartbeat, commands and their acks, mission upload, telemetry, a flight."""

from __future__ import annotations

import os

os.environ["MAVLINK20"] = "1"
os.environ.setdefault("MAVLINK_DIALECT", "common")

import itertools
import math
import re
import subprocess
import sys
import time

import pytest
from _gcs_client import Client, mavlink

from heli_sitl.model.frames import ned_to_geodetic

HOME = (1.2966, 103.7764, 25.0)


@pytest.fixture
def link(tmp_path):
    out = tmp_path / "sitl.out"
    sitl = subprocess.Popen(
        [sys.executable, "-m", "heli_sitl", "sim", "--port", "0", "--speed", "max", "--no-zenoh", "--quiet",
         "--seed", "21"],
        stdout=open(out, "w"), stderr=subprocess.STDOUT,
    )  # fmt: skip
    end = time.monotonic() + 60
    port = None
    while port is None and time.monotonic() < end:
        m = re.search(r"listening on [\d.]+:(\d+)", out.read_text())
        port = int(m.group(1)) if m else None
        time.sleep(0.02)
    client = Client()
    ap = subprocess.Popen(
        [sys.executable, "-m", "autopilot", "--port", str(port), "--gcs-bind", "0",
         "--gcs-target", f"127.0.0.1:{client.sock.getsockname()[1]}"],
        stdout=open(tmp_path / "ap.out", "w"), stderr=subprocess.STDOUT,
    )  # fmt: skip
    yield client
    for p in (ap, sitl):
        p.terminate()
        p.wait(timeout=10)


def _item(seq, cmd, n=0.0, e=0.0, alt=0.0, params=(0.0, 0.0, 0.0, math.nan), frame=6):
    lat, lon, _ = ned_to_geodetic(n, e, 0.0, *HOME)
    return mavlink.MAVLink_mission_item_int_message(
        1, 1, seq, frame, cmd, 0, 1, *params, round(lat * 1e7), round(lon * 1e7), alt, 0
    )


def _upload(c: Client, items) -> int:
    """The mission upload protocol; a lost message restarts the upload, as ground stations do."""
    for _ in range(5):
        c.send(c.mav.mission_count_encode(1, 1, len(items), 0))
        try:
            while True:
                m = c.pump(lambda m: m.get_type() in ("MISSION_REQUEST_INT", "MISSION_ACK"), 2.0)
                if m.get_type() == "MISSION_ACK":
                    return m.type
                c.send(items[m.seq])
        except AssertionError:
            continue
    raise AssertionError("mission upload failed")


def test_gcs_link_commands_mission_and_a_flight(link):
    c = link
    hb = c.pump(lambda m: m.get_type() == "HEARTBEAT")
    assert hb.type == mavlink.MAV_TYPE_HELICOPTER and hb.autopilot == mavlink.MAV_AUTOPILOT_PX4
    assert hb.get_srcSystem() == 1 and hb.get_srcComponent() == 1
    assert hb.custom_mode == (4 << 16) | (3 << 24)  # AUTO.LOITER (Hold)
    assert not hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED
    # arming before the estimator has converged: refused, and the reason is said
    assert c.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1.0) == mavlink.MAV_RESULT_DENIED
    txt = c.pump(lambda m: m.get_type() == "STATUSTEXT" and "Arming denied" in m.text, 10.0)
    assert "estimator" in txt.text
    # unknown command and unknown mode: unsupported, never silence
    assert c.command(mavlink.MAV_CMD_DO_SET_ROI_LOCATION, 1.0) == mavlink.MAV_RESULT_UNSUPPORTED
    assert c.command(mavlink.MAV_CMD_DO_SET_MODE, 1.0, 1.0, 0.0) == mavlink.MAV_RESULT_UNSUPPORTED
    # mission mode without a mission: denied
    assert c.command(mavlink.MAV_CMD_DO_SET_MODE, 1.0, 4.0, 4.0) == mavlink.MAV_RESULT_DENIED
    # a mission with an item it cannot fly is refused with the right result
    bad = [_item(0, 22, alt=3.0), _item(1, 31000, 5.0, 0.0, 3.0)]
    assert _upload(c, bad) == mavlink.MAV_MISSION_UNSUPPORTED
    good = [
        _item(0, 22, alt=3.0),
        _item(1, 16, 6.0, 0.0, 3.0, params=(1.0, 1.0, 0.0, math.nan)),
        _item(2, 21, 6.0, 0.0, 0.0),
    ]
    assert _upload(c, good) == mavlink.MAV_MISSION_ACCEPTED
    # arm once the pre-arm checks pass
    end = time.monotonic() + 60
    while c.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1.0) != mavlink.MAV_RESULT_ACCEPTED:
        assert time.monotonic() < end
        time.sleep(0.1)
    c.pump(lambda m: m.get_type() == "HEARTBEAT" and m.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
    assert c.command(mavlink.MAV_CMD_MISSION_START, 0.0, 2.0) == mavlink.MAV_RESULT_ACCEPTED
    c.pump(lambda m: m.get_type() == "HEARTBEAT" and m.custom_mode == (4 << 16) | (4 << 24))
    c.pump(
        lambda m: m.get_type() == "EXTENDED_SYS_STATE" and m.landed_state == mavlink.MAV_LANDED_STATE_IN_AIR
    )
    c.pump(lambda m: m.get_type() == "MISSION_ITEM_REACHED" and m.seq == 1, 90.0)
    pos = c.last["GLOBAL_POSITION_INT"]
    assert pos.relative_alt == pytest.approx(3000, abs=700)  # mm above home
    lpos = c.last["LOCAL_POSITION_NED"]
    assert lpos.z < -2.0
    att = c.last["ATTITUDE"]
    assert abs(att.roll) < 0.3 and abs(att.pitch) < 0.3
    cur = [m for m in c.seen if m.get_type() == "MISSION_CURRENT"]
    assert cur and max(m.seq for m in cur) >= 1 and cur[-1].total == 3
    # the landing item: touchdown detected, then disarmed, on the ground
    c.pump(
        lambda m: m.get_type() == "HEARTBEAT" and not m.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED, 90.0
    )
    c.pump(
        lambda m: (
            m.get_type() == "EXTENDED_SYS_STATE" and m.landed_state == mavlink.MAV_LANDED_STATE_ON_GROUND
        )
    )
    texts = [m.text for m in c.seen if m.get_type() == "STATUSTEXT"]
    assert "Landing detected" in texts and any(t.startswith("Disarmed") for t in texts)


def test_the_sequence_number_counts_every_message(link):
    # MAVLink's per-link sequence number: one more for each message sent, so that a ground station
    # counts no packet as lost on a lossless link (loopback UDP with a large buffer)
    link.pump(lambda m: len(link.seen) >= 600, timeout=60)
    ours = [m for m in link.seen if m.get_srcSystem() == 1 and m.get_srcComponent() == 1]
    assert len(ours) >= 600
    steps = {(b.get_seq() - a.get_seq()) % 256 for a, b in itertools.pairwise(ours)}
    assert steps == {1}, steps


def test_takeoff_offboard_setpoint_loss_and_rtl_commands(link):
    c = link
    c.pump(lambda m: m.get_type() == "HEARTBEAT")
    end = time.monotonic() + 60
    # NAV_TAKEOFF arms (after the pre-arm checks pass) and climbs; altitude NaN: MIS_TAKEOFF_ALT (5 m)
    nan = math.nan
    while c.command(mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, nan, nan, nan, nan) != mavlink.MAV_RESULT_ACCEPTED:
        assert time.monotonic() < end
        time.sleep(0.1)
    c.pump(lambda m: m.get_type() == "HEARTBEAT" and m.custom_mode == (4 << 16) | (2 << 24))
    # after the climb: Hold at the takeoff height
    c.pump(lambda m: m.get_type() == "HEARTBEAT" and m.custom_mode == (4 << 16) | (3 << 24), 90.0)
    for _ in range(30):  # 3 s of Hold: at the takeoff altitude
        c.pump(lambda m: m.get_type() == "GLOBAL_POSITION_INT")
    assert c.last["GLOBAL_POSITION_INT"].relative_alt == pytest.approx(5000, abs=300)
    # offboard needs a setpoint first
    assert c.command(mavlink.MAV_CMD_DO_SET_MODE, 1.0, 6.0, 0.0) == mavlink.MAV_RESULT_DENIED
    mask = 0b0000_1111_1100_0111  # velocity only (position, acceleration, yaw rate ignored)

    frame = mavlink.MAV_FRAME_LOCAL_NED

    def setpoint():
        msg = c.mav.set_position_target_local_ned_encode(
            0, 1, 1, frame, mask, 0, 0, 0, 2.0, 0, 0, 0, 0, 0, 0, 0
        )
        c.send(msg)

    setpoint()
    assert c.command(mavlink.MAV_CMD_DO_SET_MODE, 1.0, 6.0, 0.0) == mavlink.MAV_RESULT_ACCEPTED

    def flying_north(m):
        setpoint()  # streamed: one setpoint for every telemetry message
        return m.get_type() == "LOCAL_POSITION_NED" and abs(m.vx - 2.0) < 0.2 and abs(m.vy) < 0.3

    for _ in range(20):  # 2 s of telemetry at 10 Hz held within 0.2 m/s of 2 m/s north
        c.pump(flying_north, 60.0)
    # the stream stops: Hold, announced
    c.pump(lambda m: m.get_type() == "STATUSTEXT" and "Offboard setpoint lost" in m.text, 60.0)
    c.pump(lambda m: m.get_type() == "HEARTBEAT" and m.custom_mode == (4 << 16) | (3 << 24))
    # return to launch: RTL mode, back over the take-off point, landed and disarmed
    assert c.command(mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH) == mavlink.MAV_RESULT_ACCEPTED
    c.pump(lambda m: m.get_type() == "HEARTBEAT" and m.custom_mode == (4 << 16) | (5 << 24))
    armed = mavlink.MAV_MODE_FLAG_SAFETY_ARMED
    c.pump(lambda m: m.get_type() == "HEARTBEAT" and not m.base_mode & armed, 120.0)
    home = c.last["LOCAL_POSITION_NED"]
    assert math.hypot(home.x, home.y) < 5.0  # within the GPS-origin offset of where it took off
