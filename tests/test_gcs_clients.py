"""Real ground-station clients against ``heli-sitl run``: MAVSDK (its synchronous API, on 14540) and
MAVProxy (on 14550). Each flight is checked from the client's telemetry and from the ground truth the
SITL publishes on zenoh (``heli_sitl/<vehicle-id>/state``)."""

from __future__ import annotations

import math
import sys
import time
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))
from _gcs_client import Run, Truth, wait
from _procs import script

from heli_sitl.model.frames import ned_to_geodetic

# `heli-sitl run`'s well-known ports (4560, 18570, 14550, 14540 for instance 0, and instance 9's):
# these modules run one after another in one test worker (tests/conftest.py)
pytestmark = pytest.mark.xdist_group("well-known ports")


HOME = (1.2966, 103.7764, 25.0)  # the SITL's default home (docs/sim.md)
SPEED = "8"  # MAVSDK streams offboard setpoints at 20 Hz of wall time: 2.5 Hz of simulated time at 8x


@pytest.fixture
def truth(request):
    t = Truth(request.node.name.replace("_", "-")[:40])
    yield t
    t.close()


def test_mavsdk_takeoff_offboard_mission_rtl_land(truth):
    from mavsdk import ComponentType, Configuration, Mavsdk
    from mavsdk.plugins.action import Action
    from mavsdk.plugins.mission import Mission, MissionItem, MissionPlan
    from mavsdk.plugins.offboard import Offboard, VelocityNedYaw
    from mavsdk.plugins.telemetry import FlightMode, Telemetry

    vid = truth.sub.key_expr.__str__().split("/")[1]
    run = Run(vid, truth.endpoint, SPEED)
    sdk = None
    try:
        sdk = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
        sdk.add_any_connection("udpin://0.0.0.0:14540")
        drone = wait(
            lambda: next((s for s in sdk.get_systems() if s.has_autopilot() and s.is_connected()), None),
            30.0, "the autopilot",
        )  # fmt: skip
        action, telemetry = Action(drone), Telemetry(drone)
        mission, offboard = Mission(drone), Offboard(drone)

        def healthy():
            h = telemetry.health()
            return (h.is_gyrometer_calibration_ok and h.is_accelerometer_calibration_ok
                    and h.is_magnetometer_calibration_ok and h.is_local_position_ok
                    and h.is_global_position_ok and h.is_home_position_ok)  # fmt: skip

        wait(healthy, 60.0, "health (global position, home)")
        wait(lambda: telemetry.health().is_armable, 60.0, "armable")
        home = telemetry.home()
        assert home.latitude_deg == pytest.approx(HOME[0], abs=5e-5)  # within the GPS noise (5 m)
        assert action.get_takeoff_altitude() == pytest.approx(5.0)
        action.set_takeoff_altitude(6.0)
        assert action.get_takeoff_altitude() == pytest.approx(6.0)
        action.arm()
        wait(telemetry.armed, 10.0, "armed")
        action.takeoff()
        wait(lambda: telemetry.flight_mode() == FlightMode.TAKEOFF, 10.0, "takeoff mode")
        wait(lambda: telemetry.flight_mode() == FlightMode.HOLD and telemetry.in_air(), 60.0, "takeoff done")
        rel = wait(lambda: telemetry.position().relative_altitude_m, 5.0, "altitude")
        assert rel == pytest.approx(6.0, abs=0.6)  # MIS_TAKEOFF_ALT as set over MAVLink
        assert -truth.last()["ned"][2] == pytest.approx(6.0 + 0.3, abs=0.8)  # truth: CG height

        # offboard: setpoints first, then the mode; 2 m/s north for 4 s of simulated time
        offboard.set_velocity_ned(VelocityNedYaw(0.0, 0.0, 0.0, 0.0))
        offboard.start()
        wait(lambda: telemetry.flight_mode() == FlightMode.OFFBOARD, 10.0, "offboard mode")
        offboard.set_velocity_ned(VelocityNedYaw(2.0, 0.0, 0.0, 0.0))
        t0 = truth.last()["t"]
        wait(lambda: truth.last()["t"] > t0 + 8.0, 30.0, "8 s of offboard flight")
        flown = [d for d in truth.since(t0 + 4.0)]
        vn = [d["vel_ned"][0] for d in flown]
        assert sum(vn) / len(vn) == pytest.approx(2.0, abs=0.2)
        assert max(abs(d["vel_ned"][1]) for d in flown) < 0.5
        assert telemetry.velocity_ned().north_m_s == pytest.approx(2.0, abs=0.3)
        offboard.set_velocity_ned(VelocityNedYaw(0.0, 0.0, 0.0, 0.0))
        offboard.stop()
        wait(lambda: telemetry.flight_mode() == FlightMode.HOLD, 10.0, "hold after offboard")

        # a mission: two waypoints 6 m above home, then back
        def item(n: float, e: float) -> MissionItem:
            lat, lon, _ = ned_to_geodetic(n, e, 0.0, *HOME)
            it = MissionItem()
            it.latitude_deg, it.longitude_deg, it.relative_altitude_m = lat, lon, 6.0
            it.speed_m_s, it.is_fly_through, it.acceptance_radius_m = 3.0, False, 1.0
            it.gimbal_pitch_deg = it.gimbal_yaw_deg = float("nan")
            it.camera_action = MissionItem.CameraAction.NONE
            it.vehicle_action = MissionItem.VehicleAction.NONE
            it.loiter_time_s, it.camera_photo_interval_s, it.camera_photo_distance_m = 0.0, 1.0, 0.0
            it.yaw_deg = float("nan")
            return it

        wps = [(20.0, 10.0), (20.0, -5.0)]
        mission.upload_mission(MissionPlan([item(*w) for w in wps]))
        t_mission = truth.last()["t"]
        mission.start_mission()
        wait(lambda: telemetry.flight_mode() == FlightMode.MISSION, 10.0, "mission mode")
        wait(mission.is_mission_finished, 120.0, "the mission to finish")
        track = truth.since(t_mission)
        # truth: the vehicle went within 3 m of each waypoint: its acceptance radius (1 m) plus the
        # error of the GPS it navigates by (the SITL's GPS has metre-level noise and drift)
        for n, e in wps:
            miss = min(math.hypot(d["ned"][0] - n, d["ned"][1] - e) for d in track)
            assert miss < 3.0, (n, e, miss)

        # return to launch: lands and disarms
        action.return_to_launch()
        wait(lambda: telemetry.flight_mode() == FlightMode.RETURN_TO_LAUNCH, 10.0, "RTL mode")
        wait(lambda: not telemetry.armed(), 180.0, "landed and disarmed")
        end = wait(truth.disarmed, 10.0, "truth: disarmed")
        assert end["on_ground"]
        assert math.hypot(end["ned"][0], end["ned"][1]) < 5.0  # truth: home, within the GPS drift
        assert not telemetry.in_air()
    finally:
        if sdk is not None:
            sdk.destroy()
        assert run.stop() == 0


def test_mavproxy_lists_and_sets_a_parameter_arms_takes_off_and_changes_mode(truth, tmp_path):
    import pexpect

    from autopilot.params import TABLE

    vid = truth.sub.key_expr.__str__().split("/")[1]
    run = Run(vid, truth.endpoint, SPEED)
    mp = None
    try:
        mp = pexpect.spawn(
            script("mavproxy.py"), ["--master=udpin:127.0.0.1:14550", f"--state-basedir={tmp_path}",
                            "--default-modules=param,mode,arm,cmdlong"],
            cwd=str(tmp_path), encoding="utf-8", timeout=60,
        )  # fmt: skip
        mp.expect("Detected vehicle 1:1")
        mp.sendline("param fetch")
        mp.expect(r"Received (\d+) parameters")
        assert int(mp.match.group(1)) == len(TABLE)
        mp.sendline("param set MIS_TAKEOFF_ALT 7")
        for _ in range(30):  # shown from MAVProxy's cache: 7.0 once the vehicle's echo has come back
            mp.sendline("param show MIS_TAKEOFF_ALT")
            if mp.expect([r"MIS_TAKEOFF_ALT\s+7\.0", r"MIS_TAKEOFF_ALT\s+5\.0"], timeout=10) == 0:
                break
            time.sleep(1.0)
        else:
            raise AssertionError("MIS_TAKEOFF_ALT never became 7")
        # arm as soon as the pre-arm checks pass (the estimator converges in the first seconds)
        end = time.monotonic() + 60
        while True:
            mp.sendline("arm throttle")
            if mp.expect(["COMPONENT_ARM_DISARM: ACCEPTED", "COMPONENT_ARM_DISARM: DENIED"]) == 0:
                break
            assert time.monotonic() < end, "arming refused for a minute"
            mp.expect(["AP: ", pexpect.TIMEOUT], timeout=1.0)  # the next status line, the reason
        mp.sendline("takeoff 7")  # MAVProxy's altitude is AMSL for PX4: below home, so MIS_TAKEOFF_ALT
        mp.expect("NAV_TAKEOFF: ACCEPTED")
        mp.expect("AP: Mode TAKEOFF")
        mp.expect("AP: Mode HOLD", timeout=90)  # the climb is over
        mp.sendline("status GLOBAL_POSITION_INT")
        mp.expect(r"relative_alt : (-?\d+)")
        assert int(mp.match.group(1)) == pytest.approx(7000, abs=600)
        assert -truth.last()["ned"][2] == pytest.approx(7.0 + 0.3, abs=0.8)  # truth: the set parameter
        # a mode change: AUTO.RTL (MAVProxy 1.8.75 fails on PX4 mode names, so DO_SET_MODE by number)
        mp.sendline("long DO_SET_MODE 1 4 5")
        mp.expect("DO_SET_MODE: ACCEPTED")
        mp.expect("AP: Mode RTL")
        mp.expect(r"AP: Disarmed \(landed\)", timeout=180)
        end_state = wait(truth.disarmed, 10.0, "truth: disarmed")
        assert end_state["on_ground"]
        assert math.hypot(end_state["ned"][0], end_state["ned"][1]) < 5.0  # home, within the GPS drift
    finally:
        if mp is not None:
            mp.sendline("exit")
            mp.close(force=True)
        assert run.stop() == 0
