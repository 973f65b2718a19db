"""Offboard setpoints in the local and the body frames, by type_mask, over the real processes."""

from __future__ import annotations

import math
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
from _gcs_client import mavlink
from test_gcs_failsafes import _start

OFFBOARD = 6 << 16
POS_YAW = 0b0000_1001_1111_1000  # position and yaw; velocity, acceleration, yaw rate ignored
VEL = 0b0000_1101_1100_0111  # velocity only; yaw and yaw rate ignored (heading held)


def test_body_frame_velocity_follows_the_heading(tmp_path):
    c, v = _start(tmp_path)
    try:
        c.take_off()
        p = c.pump(lambda m: m.get_type() == "LOCAL_POSITION_NED", 5.0)
        here = (p.x, p.y, p.z)

        def send(frame, mask, pos=(0.0, 0.0, 0.0), vel=(0.0, 0.0, 0.0), yaw=0.0):
            c.send(
                c.mav.set_position_target_local_ned_encode(0, 1, 1, frame, mask, *pos, *vel, 0, 0, 0, yaw, 0)
            )

        # hold here facing east (local frame, position and yaw), then enter offboard
        turn = lambda: send(mavlink.MAV_FRAME_LOCAL_NED, POS_YAW, pos=here, yaw=math.pi / 2)  # noqa: E731
        turn()
        assert c.command(mavlink.MAV_CMD_DO_SET_MODE, 1.0, 6.0, 0.0) == mavlink.MAV_RESULT_ACCEPTED
        c.pump(lambda m: (turn(), m.get_type() == "ATTITUDE" and abs(m.yaw - math.pi / 2) < 0.05)[1], 60.0)
        # 2 m/s forward in the body frame: east
        fwd = lambda: send(mavlink.MAV_FRAME_BODY_NED, VEL, vel=(2.0, 0.0, 0.0))  # noqa: E731
        ms = [c.pump(lambda m: (fwd(), m.get_type() == "LOCAL_POSITION_NED")[1], 10.0) for _ in range(60)]
        late = ms[-20:]  # the last 2 s of 6 s (10 Hz telemetry, each message answered by a setpoint: > 2 Hz)
        assert abs(sum(m.vy for m in late) / 20 - 2.0) < 0.2 and max(abs(m.vx) for m in late) < 0.4
        assert c.last["HEARTBEAT"].custom_mode == OFFBOARD
        # the same setpoint in the local frame: north
        north = lambda: send(mavlink.MAV_FRAME_LOCAL_NED, VEL, vel=(2.0, 0.0, 0.0))  # noqa: E731
        ms = [c.pump(lambda m: (north(), m.get_type() == "LOCAL_POSITION_NED")[1], 10.0) for _ in range(60)]
        late = ms[-20:]
        assert abs(sum(m.vx for m in late) / 20 - 2.0) < 0.2 and max(abs(m.vy) for m in late) < 0.4
    finally:
        summary = v.stop()
    assert summary["hard_landings"] == 0
