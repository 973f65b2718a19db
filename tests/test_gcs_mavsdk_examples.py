"""MAVSDK's own examples, unchanged, against ``heli-sitl run`` with PX4's default home.

``tests/data/mavsdk_examples`` holds MAVSDK's examples for its v4 synchronous API (the ``mavsdk``
package), copied as MAVSDK ships them (BSD 3-Clause, the licence beside them); each runs as its own
process, as a user would run it, and what the vehicle did is read from the ground truth the SITL
publishes on zenoh. As with a PX4 SITL, an example starts once the vehicle is ready to arm (its
SYS_STATUS pre-arm bit, on one more telemetry endpoint): the takeoff example arms at once.
"""

from __future__ import annotations

import math
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))
from _gcs_client import Run, Truth, mavlink, wait

from heli_sitl.model.frames import geodetic_to_ned

# `heli-sitl run`'s well-known ports (4560, 18570, 14550, 14540 for instance 0, and instance 9's):
# these modules run one after another in one test worker (tests/conftest.py)
pytestmark = pytest.mark.xdist_group("well-known ports")


DATA = Path(__file__).parent / "data"
EXAMPLES = DATA / "mavsdk_examples"
PX4_HOME = DATA / "px4_home.scenario.toml"
HOME = (47.397742, 8.545594, 488.0)  # PX4's default SITL home, as the scenario sets it
PREARM = mavlink.MAV_SYS_STATUS_PREARM_CHECK
SPOOLUP_S = 1.5  # COM_SPOOLUP_TIME for the scenario's 1 s governor run-up
# the waypoints of MAVSDK's mission example (its make_mission_item calls), 10 m above home
MISSION_WPS = (
    (47.398170327054473, 8.5456490218639658), (47.398241338125118, 8.5455360114574432),
    (47.398139363821485, 8.5453846156597137), (47.398058617228855, 8.5454618036746979),
    (47.398100366082858, 8.5456969141960144), (47.398001890458097, 8.5455576181411743),
)  # fmt: skip


@pytest.fixture
def truth(request):
    t = Truth(request.node.name.replace("_", "-")[:40])
    yield t
    t.close()


def _start(truth: Truth) -> Run:
    """``heli-sitl run --speed max`` at PX4's home; returns once the vehicle would arm.

    The scenario's helicopter has an electric governor's quick soft start (its ``[rotor]
    run_up_s``), and the ground station sets the autopilot's rotor run-up wait (PX4's
    ``COM_SPOOLUP_TIME``) to match, as a user configures an airframe before flying: the takeoff
    example lands 2 s of wall time after its takeoff, which a fuel helicopter's 8 s run-up never
    leaves the ground in."""
    gcs = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    gcs.bind(("127.0.0.1", 0))  # one more telemetry endpoint, beside 14550 and 14540
    gcs.settimeout(0.5)
    vid = str(truth.sub.key_expr).split("/")[1]
    target = f"127.0.0.1:{gcs.getsockname()[1]}"
    run = Run(vid, truth.endpoint, "max", "--scenario", str(PX4_HOME), "--gcs-target", target)
    try:
        mav = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
        end = time.monotonic() + 60
        while time.monotonic() < end:
            try:
                data, peer = gcs.recvfrom(65536)
            except TimeoutError:
                continue
            for m in mav.parse_buffer(data) or []:
                if m.get_type() == "SYS_STATUS" and m.onboard_control_sensors_health & PREARM:
                    _set_param(gcs, mav, peer, b"COM_SPOOLUP_TIME", SPOOLUP_S)
                    return run
        raise AssertionError("the vehicle never became ready to arm")
    except BaseException:
        run.stop()
        raise
    finally:
        gcs.close()


def _set_param(sock: socket.socket, mav, peer, name: bytes, value: float) -> None:
    """PARAM_SET with the protocol's retries until the vehicle's PARAM_VALUE echoes the value."""
    end = time.monotonic() + 20
    while time.monotonic() < end:
        sock.sendto(mav.param_set_encode(1, 1, name, value, mavlink.MAV_PARAM_TYPE_REAL32).pack(mav), peer)
        reply = time.monotonic() + 1.0
        while time.monotonic() < reply:
            try:
                data, _ = sock.recvfrom(65536)
            except TimeoutError:
                continue
            for m in mav.parse_buffer(data) or []:
                if m.get_type() == "PARAM_VALUE" and m.param_id == name.decode():
                    assert m.param_value == pytest.approx(value), m
                    return
    raise AssertionError(f"no PARAM_VALUE for {name.decode()}")


def _example(name: str, *args: str, timeout: float) -> str:
    r = subprocess.run(
        [sys.executable, str(EXAMPLES / name), *args], capture_output=True, text=True, timeout=timeout
    )
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    return r.stdout


def _landed_after(truth: Truth, t0: float, timeout: float) -> dict:
    """The first ground-truth sample disarmed on the ground after an armed flight since ``t0``."""

    def done():
        flight = truth.since(t0)
        armed = [k for k, d in enumerate(flight) if d["armed"]]
        if not armed:
            return None
        after = [d for d in flight[armed[-1] + 1 :] if not d["armed"]]
        return after[0] if after else None

    return wait(done, timeout, "armed, flown, landed and disarmed")


def test_mavsdk_takeoff_and_land_example_unchanged(truth):
    run = _start(truth)
    try:
        t0 = truth.last()["t"]
        start = truth.last()
        assert start["lat"] == pytest.approx(HOME[0], abs=1e-6)  # standing at PX4's home
        assert start["lon"] == pytest.approx(HOME[1], abs=1e-6)
        out = _example("takeoff_and_land.py", timeout=60)
        assert "Takeoff altitude: 5.0" in out and "RTL altitude: 10.0" in out  # MIS_TAKEOFF_ALT, RTL_...
        assert out.index("Arming...") < out.index("Taking off...") < out.index("Landing...")
        assert "Mission complete!" in out
        end = _landed_after(truth, t0, 90)
        flight = truth.since(t0)
        top = max(d["height"] for d in flight)
        assert top > 1.5, top  # truth: it flew (the land came 2 s of wall time after the takeoff)
        assert end["on_ground"]
        drift = math.dist(end["ned"][:2], start["ned"][:2])
        assert drift < 2.0, drift  # truth: down where it took off
    finally:
        assert run.stop() == 0


def test_mavsdk_mission_example_unchanged(truth):
    run = _start(truth)
    try:
        t0 = truth.last()["t"]
        out = _example("mission.py", "udpin://0.0.0.0:14540", timeout=90)
        for line in ("System ready", "Armed.", "Mission paused.", "Continuing mission...", "Commanded RTL."):
            assert line in out, out
        assert "Mission status update: 2 / 6" in out
        end = _landed_after(truth, t0, 90)
        flight = truth.since(t0)
        # truth: no takeoff item, so a vertical climb first (PX4's mission takeoff) to the first
        # waypoint's 10 m, then the waypoints
        up = next(d for d in flight if d["height"] > 9.0)
        assert math.hypot(*up["ned"][:2]) < 2.0
        # truth: each waypoint flown past, in the planned order, 10 m above home (acceptance radius 1 m
        # plus the drift of the GPS the vehicle navigates by)
        when = []
        for lat, lon in MISSION_WPS:
            wp = geodetic_to_ned(lat, lon, HOME[2] + 10.0, *HOME)
            miss, k = min((math.dist(d["ned"], wp), k) for k, d in enumerate(flight))
            assert miss < 3.0, (lat, lon, miss)
            when.append(k)
        assert when == sorted(when)
        assert end["on_ground"] and math.hypot(*end["ned"][:2]) < 5.0  # truth: RTL brought it home
    finally:
        assert run.stop() == 0
