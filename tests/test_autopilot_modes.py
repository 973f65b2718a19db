"""PX4 mode encoding, the arming checks, the mission items and plan files, straight-line tracks."""

from __future__ import annotations

import math

import numpy as np
import pytest

from autopilot import mission as M
from autopilot.core import ACCEPTED, DENIED, Autopilot
from autopilot.modes import Mode, decode, mode_from
from autopilot.params import ParamError


def test_custom_mode_words_are_px4s():
    """px4_custom_mode.h: custom_mode = main << 16 | sub << 24 (AUTO = 4; LOITER 3, MISSION 4, RTL 5,
    LAND 6, TAKEOFF 2; OFFBOARD = 6), the words MAVSDK and MAVProxy decode."""
    assert int(Mode.HOLD) == 50593792  # 0x03040000, MAVProxy "LOITER"
    assert int(Mode.MISSION) == 67371008  # 0x04040000, "AUTO"/"MISSION"
    assert int(Mode.RTL) == 84148224
    assert int(Mode.LAND) == 100925440
    assert int(Mode.TAKEOFF) == 33816576
    assert int(Mode.OFFBOARD) == 393216
    assert decode(int(Mode.RTL)) == (4, 5)
    assert mode_from(4, 4) is Mode.MISSION and mode_from(6, 0) is Mode.OFFBOARD
    assert mode_from(1, 0) is None  # MANUAL (stick to swashplate): not flown
    # the stick modes, orbit and follow target: POSCTL 3, ALTCTL 2, POSCTL.ORBIT 3.1, AUTO.FOLLOW_TARGET 4.8
    assert int(Mode.POSCTL) == 3 << 16 and int(Mode.ALTCTL) == 2 << 16
    assert int(Mode.ORBIT) == (3 << 16) | (1 << 24) and int(Mode.FOLLOW) == (4 << 16) | (8 << 24)
    assert mode_from(3, 0) is Mode.POSCTL and mode_from(3, 1) is Mode.ORBIT and mode_from(4, 8) is Mode.FOLLOW
    assert mode_from(4, 1) is Mode.HOLD  # AUTO.READY is held


def test_every_mode_is_registered_once_with_the_protocol():
    """Each registered mode class answers the protocol, and Mode holds exactly the registered words."""
    from autopilot.modes import REGISTRY, FlightMode

    ap = Autopilot()
    assert {int(m) for m in Mode} == set(REGISTRY)
    for word, cls in REGISTRY.items():
        assert issubclass(cls, FlightMode) and cls.word() == word
        m = ap.modes[Mode(word)]
        assert isinstance(m.allowed(), str)
        assert isinstance(m.wants_flight(), bool) and isinstance(m.landing(), bool)
    assert ap.set_mode(Mode.MISSION) == (DENIED, "no mission")
    assert ap.set_mode(Mode.OFFBOARD) == (DENIED, "no offboard setpoint")


def test_arming_refused_with_a_reason_until_the_estimator_converges():
    ap = Autopilot()
    acc, gyr, mag = np.array([0.0, 0.0, -9.781]), np.zeros(3), np.array([0.4, 0.0, -0.11])
    assert ap.arm() == (DENIED, "estimator initialising")
    assert ap.status[-1][1].startswith("Arming denied: estimator initialising")
    t = 0
    for k in range(250 * 6):
        t += 4000
        if k % 50 == 0:
            ap.gps(t - 150000, 1.2966, 103.7764, 25.0, np.zeros(3), 3)
        ap.sensor_frame(t, acc, gyr, mag if k % 2 == 0 else None, 25.0 if k % 5 == 0 else None)
    assert ap.arm() == (ACCEPTED, "")
    assert ap.armed and ap.phase.name == "SPOOLUP"
    # armed on the ground the rotor runs, the collective sits at zero thrust; no lift-off yet
    c = ap.sensor_frame(t + 4000, acc, gyr, None, None)
    assert c[4] == 1.0 and c[2] == pytest.approx(ap.ctl.col0)


def test_parameters_are_range_checked():
    ap = Autopilot()
    with pytest.raises(ParamError, match="MPC_TILTMAX_AIR"):
        ap.params.set("MPC_TILTMAX_AIR", 80.0)
    with pytest.raises(ParamError, match="unknown"):
        ap.params.set("NO_SUCH_PARAM", 1.0)
    assert ap.params.set("MPC_XY_CRUISE", 7.0) == 7.0


def test_plan_round_trip(tmp_path):
    items = [
        M.Item(0, M.NAV_TAKEOFF, M.FRAME_GLOBAL_REL, (0.0, 0.0, 0.0, math.nan), 1.3, 103.7, 5.0),
        M.Item(1, M.DO_CHANGE_SPEED, M.FRAME_MISSION, (1.0, 8.0, -1.0, 0.0)),
        M.Item(2, M.NAV_WAYPOINT, M.FRAME_GLOBAL_REL, (2.0, 1.5, 0.0, 90.0), 1.3001, 103.7002, 6.0),
        M.Item(3, M.NAV_LAND, M.FRAME_GLOBAL_REL, (0.0, 0.0, 0.0, math.nan), 1.3001, 103.7002, 0.0),
    ]
    p = tmp_path / "m.plan"
    M.write_plan(p, items, (1.3, 103.7, 25.0))
    back, home = M.read_plan(p)
    assert home == (1.3, 103.7, 25.0)
    assert [(i.command, i.frame, i.lat, i.lon, i.alt) for i in back] == [
        (i.command, i.frame, i.lat, i.lon, i.alt) for i in items
    ]
    assert math.isnan(back[0].params[3]) and back[2].params == (2.0, 1.5, 0.0, 90.0)


@pytest.mark.parametrize(
    ("item", "result"),
    [
        (M.Item(0, 31000), 3),  # MAV_MISSION_UNSUPPORTED
        (M.Item(0, M.NAV_WAYPOINT, frame=1, lat=1.0, lon=1.0), 2),  # MAV_MISSION_UNSUPPORTED_FRAME
        (M.Item(0, M.NAV_WAYPOINT, lat=95.0, lon=1.0), 10),  # MAV_MISSION_INVALID_PARAM5_X
        (M.Item(0, M.NAV_WAYPOINT, params=(-1.0, 0.0, 0.0, 0.0), lat=1.0, lon=1.0), 6),  # _PARAM1
    ],
)
def test_bad_items_are_refused_with_the_mavlink_result(item, result):
    with pytest.raises(M.MissionError) as exc:
        M.check_item(item)
    assert exc.value.result == result


def test_track_kinematics():
    """A 100 m line at 10 m/s, accelerating and braking at 2 m/s^2: 5 s to speed (25 m), 5 s of
    cruise (50 m), 5 s of braking (25 m): 15 s in all, ending at rest at the far point."""
    tr = M.Track(np.zeros(3), np.array([100.0, 0.0, 0.0]), speed=10.0, accel=2.0, v_up=3.0, v_dn=1.5)
    t, dt, vmax = 0.0, 0.004, 0.0
    while not tr.done and t < 30:
        pos, vel = tr.step(dt)
        vmax = max(vmax, float(np.linalg.norm(vel)))
        t += dt
    assert t == pytest.approx(15.0, abs=0.2)  # the discrete braking arrives a few steps early
    assert vmax == pytest.approx(10.0)
    np.testing.assert_allclose(pos, [100.0, 0.0, 0.0])
    # a climbing line is limited by the climb rate: 30 m up at MPC_Z_VEL_MAX_UP 3 m/s
    up = M.Track(np.zeros(3), np.array([0.0, 0.0, -30.0]), speed=10.0, accel=2.0, v_up=3.0, v_dn=1.5)
    assert up.speed == pytest.approx(3.0)
    cross, along = tr.errors(np.array([50.0, 2.0, 0.0]))
    assert cross == pytest.approx(2.0) and along == pytest.approx(50.0 - tr.s)


def test_autopilot_process_reports_bad_input_in_one_line():
    import socket
    import subprocess
    import sys

    with socket.socket() as s:  # a port nobody listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    for args, text in (
        (["--port", str(port), "--no-gcs", "--connect-timeout", "0.2"], "cannot connect to the SITL"),
        (["--gcs-target", "nonsense"], "--gcs-target 'nonsense' is not HOST:PORT"),
    ):
        cmd = [sys.executable, "-m", "autopilot", *args]
        r = subprocess.run(cmd, capture_output=True, text=True, timeout=60)
        assert r.returncode == 2
        assert text in r.stderr and r.stderr.count("\n") == 1 and "Traceback" not in r.stderr
