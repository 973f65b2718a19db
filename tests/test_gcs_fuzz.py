"""Bad input on the GCS port while the helicopter hovers: 100,000+ malformed, mutated and absurd
MAVLink frames from two ground stations at once. Every absurd command is refused with its result
code, the vehicle keeps holding its position, and the SITL's lockstep holds (no stale answers)."""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
from _gcs_client import Client, mavlink
from _lockstep import stale_answers_explained
from test_gcs_failsafes import ARMED, HOLD, Station, _start

NAN, INF = math.nan, math.inf
FRAMES_PER_DATAGRAM = 10
DATAGRAMS = 10_500  # x 10 frames: more than 100,000 frames

# commands with NaN or absurd parameters, and the result each must get
ABSURD = [
    ((mavlink.MAV_CMD_COMPONENT_ARM_DISARM, NAN), mavlink.MAV_RESULT_DENIED),
    ((mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 5.0), mavlink.MAV_RESULT_DENIED),
    ((mavlink.MAV_CMD_DO_SET_MODE, 1.0, 99.0, 0.0), mavlink.MAV_RESULT_UNSUPPORTED),
    ((mavlink.MAV_CMD_DO_CHANGE_SPEED, 1.0, 1e9), mavlink.MAV_RESULT_DENIED),
    ((mavlink.MAV_CMD_DO_REPOSITION, -1, 0, 0, NAN, 1e9, 1e9, 30.0), mavlink.MAV_RESULT_DENIED),
    ((mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, NAN, NAN, NAN, 1e12), mavlink.MAV_RESULT_DENIED),
    ((mavlink.MAV_CMD_MISSION_START, INF), mavlink.MAV_RESULT_DENIED),
    ((mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 1e12, 1.0), mavlink.MAV_RESULT_DENIED),
    ((mavlink.MAV_CMD_REQUEST_MESSAGE, -INF), mavlink.MAV_RESULT_DENIED),
    ((31999, 1.0, 2.0), mavlink.MAV_RESULT_UNSUPPORTED),
]


def _pool(c: Client, rng: np.random.Generator) -> list[bytes]:
    """Valid frames of many kinds, with random (often absurd) contents that must not change the flight."""
    mav = c.mav
    f = lambda: float(rng.choice([NAN, INF, -INF, 1e30, -1.0, 0.0, rng.normal() * 1e3]))  # noqa: E731
    out = []
    for _ in range(400):
        k = int(rng.integers(8))
        if k == 0:
            msg = mav.command_long_encode(1, 1, int(rng.integers(30000, 31000)), 0, *(f() for _ in range(7)))
        elif k == 1:
            msg = mav.param_request_read_encode(1, 1, bytes(rng.integers(32, 127, 16, dtype=np.uint8)), -1)
        elif k == 2:
            msg = mav.param_request_read_encode(1, 1, b"", int(rng.integers(-5, 32767)))
        elif k == 3:
            msg = mav.mission_request_int_encode(1, 1, int(rng.integers(0, 65535)), int(rng.integers(0, 3)))
        elif k == 4:
            msg = mav.mission_item_int_encode(
                1, 1, int(rng.integers(0, 5)), int(rng.integers(0, 20)), int(rng.integers(0, 65535)), 0, 1,
                f(), f(), f(), f(), int(rng.integers(-(2**31), 2**31)), int(rng.integers(-(2**31), 2**31)),
                f(), 0,
            )  # fmt: skip
        elif k == 5:
            msg = mav.command_long_encode(
                1, 1, mavlink.MAV_CMD_REQUEST_MESSAGE, 0, f(), *(f() for _ in range(6))
            )
        elif k == 6:
            msg = mav.timesync_encode(0, int(rng.integers(0, 2**62)))
        else:  # offboard setpoints are ignored outside offboard mode
            msg = mav.set_position_target_local_ned_encode(
                0, 1, 1, int(rng.integers(0, 30)), int(rng.integers(0, 65535)), *(f() for _ in range(11))
            )
        out.append(msg.pack(mav))
    return out


def _mutate(frame: bytes, rng: np.random.Generator) -> bytes:
    b = bytearray(frame)
    kind = int(rng.integers(5))
    if kind == 0:  # bit flips
        for i in rng.integers(0, len(b), int(rng.integers(1, 4))):
            b[i] ^= 1 << int(rng.integers(8))
    elif kind == 1:  # truncated
        b = b[: int(rng.integers(1, len(b)))]
    elif kind == 2:  # garbage
        b = bytearray(rng.integers(0, 256, int(rng.integers(1, 60)), dtype=np.uint8).tobytes())
    elif kind == 3:  # a garbage frame behind a real start marker and a lying length
        b = bytearray([0xFD, int(rng.integers(256))]) + rng.integers(0, 256, 40, dtype=np.uint8).tobytes()
    return bytes(b)  # kind 4: the valid frame itself


def test_fuzzed_gcs_input_is_refused_and_the_vehicle_keeps_flying(tmp_path):
    rng = np.random.default_rng(20261212)
    c, v = _start(tmp_path)
    other = Station(sysid=250)
    other.peer = c.peer
    try:
        c.take_off()
        for (cmd, *p), expected in ABSURD:
            assert c.command(cmd, *p) == expected, cmd
        before = c.pump(lambda m: m.get_type() == "LOCAL_POSITION_NED", 5.0)
        t_before = c.sim_s()
        pool = _pool(c, rng)
        sent = 0
        for d in range(DATAGRAMS):
            frames = [_mutate(pool[int(i)], rng) for i in rng.integers(0, len(pool), FRAMES_PER_DATAGRAM)]
            (c if d % 2 else other).send_bytes(b"".join(frames))
            sent += FRAMES_PER_DATAGRAM
            if d % 50 == 49:  # paced by the autopilot's own heartbeats: the socket never overflows
                c.pump(lambda m: m.get_type() == "HEARTBEAT", 10.0)
        assert sent >= 100_000
        after = c.pump(lambda m: m.get_type() == "LOCAL_POSITION_NED", 10.0)
        hb = c.pump(lambda m: m.get_type() == "HEARTBEAT", 10.0)
        assert hb.base_mode & ARMED and hb.custom_mode == HOLD
        assert c.sim_s() - t_before > 10.0  # it flew on through it
        assert math.dist((after.x, after.y, after.z), (before.x, before.y, before.z)) < 1.0
        assert abs(c.last["ATTITUDE"].roll) < 0.1 and abs(c.last["ATTITUDE"].pitch) < 0.1
    finally:
        summary = v.stop()
    assert stale_answers_explained(summary) and summary["nonfinite"] == 0 and summary["hard_landings"] == 0
    line = [x for x in (tmp_path / "ap.out").read_text().splitlines() if "datagrams" in x][-1]
    datagrams = int(line.split(" datagrams")[0].rsplit(" ", 1)[1])
    assert datagrams >= DATAGRAMS  # every datagram reached the autopilot and was read
