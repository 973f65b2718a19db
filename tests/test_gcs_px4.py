"""PX4's behaviours and services over the real processes (heli-sitl sim, heli-autopilot) and a pymavlink
ground station: health before readiness, commands given during the rotor run-up flown once the rotor
is at speed, parameter types, geofence and rally points, orbit, offboard yaw rate and attitude, sticks,
follow target, HIGHRES_IMU, failure injection, log download and the data-link heartbeat rule."""

from __future__ import annotations

import itertools
import math
import struct
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))
from _gcs_client import mavlink
from test_gcs_failsafes import ARMED, HOLD, Station, _start

from heli_sitl.model.frames import ned_to_geodetic

HOME = (1.2966, 103.7764, 25.0)  # the SITL's default home (docs/sim.md)
NAN = math.nan
GPS_BIT, PREARM_BIT = mavlink.MAV_SYS_STATUS_SENSOR_GPS, mavlink.MAV_SYS_STATUS_PREARM_CHECK
POSCTL, ORBIT, FOLLOW = 3 << 16, (3 << 16) | (1 << 24), (4 << 16) | (8 << 24)


def _int_bytes(v: int) -> float:
    """An INT32 as its bytes in PARAM_SET's float field (bytewise, as MAVSDK sends it to PX4)."""
    return struct.unpack("<f", struct.pack("<i", v))[0]


def _as_int(v: float) -> int:
    return struct.unpack("<i", struct.pack("<f", v))[0]


def _param(c: Station, name: str, value: float, kind: int):
    c.send(c.mav.param_set_encode(1, 1, name.encode(), value, kind))
    return c.pump(lambda m: m.get_type() == "PARAM_VALUE" and m.param_id == name, 5.0)


ORIGIN = list(HOME)  # the vehicle's local NED origin (its first GPS fix), from HOME_POSITION


def _origin(c: Station) -> None:
    """The geodetic origin of LOCAL_POSITION_NED: HOME_POSITION's position less its local x, y, z."""
    h = c.pump(lambda m: m.get_type() == "HOME_POSITION", 10.0)
    ORIGIN[:] = ned_to_geodetic(-h.x, -h.y, -h.z, h.latitude * 1e-7, h.longitude * 1e-7, h.altitude * 1e-3)


def _geo(n: float, e: float) -> tuple[int, int]:
    """degE7 of a point of the vehicle's local frame."""
    lat, lon, _ = ned_to_geodetic(n, e, 0.0, *ORIGIN)
    return round(lat * 1e7), round(lon * 1e7)


def _pos(c: Station):
    return c.pump(lambda m: m.get_type() == "LOCAL_POSITION_NED", 5.0)


def _wait_at(c: Station, n: float, e: float, d: float, tol: float, timeout: float = 120.0):
    def near(m) -> bool:
        return m.get_type() == "LOCAL_POSITION_NED" and math.dist((m.x, m.y, m.z), (n, e, d)) < tol

    return c.pump(near, timeout)


@pytest.fixture(scope="module")
def px4(tmp_path_factory):
    c, v = _start(tmp_path_factory.mktemp("px4"))
    yield c
    v.stop()


def test_health_gps_bit_home_and_arming_tell_one_story(px4):
    """No HOME_POSITION and no healthy GPS bit before the global position is valid; the first
    SYS_STATUS that says GPS healthy and ready to arm is followed by an accepted arm command."""
    c = px4
    homes = 0

    def ready(m) -> bool:
        nonlocal homes
        if m.get_type() == "HOME_POSITION":
            homes += 1
        if m.get_type() != "SYS_STATUS":
            return False
        h = m.onboard_control_sensors_health
        assert bool(h & GPS_BIT) == bool(h & PREARM_BIT), "GPS health and pre-arm disagree"
        assert h & GPS_BIT or homes == 0, "home set before the global position was valid"
        return bool(h & GPS_BIT)

    c.pump(ready, 120.0)
    _origin(c)
    assert c.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1.0) == mavlink.MAV_RESULT_ACCEPTED
    assert c.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0.0) == mavlink.MAV_RESULT_ACCEPTED


def test_parameters_typed_as_px4_and_both_encodings_accepted(px4):
    c = px4
    c.send(c.mav.param_request_read_encode(1, 1, b"COM_DL_LOSS_T", -1))
    m = c.pump(lambda m: m.get_type() == "PARAM_VALUE" and m.param_id == "COM_DL_LOSS_T", 5.0)
    assert m.param_type == mavlink.MAV_PARAM_TYPE_INT32 and _as_int(m.param_value) == 10
    got = _param(c, "COM_DL_LOSS_T", _int_bytes(12), mavlink.MAV_PARAM_TYPE_INT32)  # MAVSDK's encoding
    assert _as_int(got.param_value) == 12
    got = _param(c, "COM_DL_LOSS_T", 10.0, mavlink.MAV_PARAM_TYPE_REAL32)  # MAVProxy's
    assert _as_int(got.param_value) == 10
    got = _param(c, "COM_DL_LOSS_T", 10.5, mavlink.MAV_PARAM_TYPE_REAL32)  # not an integer: refused
    assert _as_int(got.param_value) == 10
    got = _param(c, "MIS_TAKEOFF_ALT", 6.0, mavlink.MAV_PARAM_TYPE_REAL32)
    assert got.param_type == mavlink.MAV_PARAM_TYPE_REAL32 and got.param_value == 6.0
    _param(c, "MIS_TAKEOFF_ALT", 5.0, mavlink.MAV_PARAM_TYPE_REAL32)


def _upload(c: Station, items: list, kind: int) -> int:
    c.send(c.mav.mission_count_encode(1, 1, len(items), kind))
    while True:
        m = c.pump(lambda m: m.get_type() in ("MISSION_REQUEST_INT", "MISSION_ACK"), 5.0)
        if m.get_type() == "MISSION_ACK":
            return m.type
        c.send(items[m.seq])


def _download(c: Station, kind: int) -> list:
    c.send(c.mav.mission_request_list_encode(1, 1, kind))
    n = c.pump(lambda m: m.get_type() == "MISSION_COUNT" and m.mission_type == kind, 5.0).count
    out = []
    for seq in range(n):
        c.send(c.mav.mission_request_int_encode(1, 1, seq, kind))
        out.append(c.pump(lambda m, s=seq: m.get_type() == "MISSION_ITEM_INT" and m.seq == s, 5.0))
    return out


def _fence_item(seq: int, cmd: int, n: float, e: float, p1: float) -> object:
    lat, lon = _geo(n, e)
    return mavlink.MAVLink_mission_item_int_message(1, 1, seq, 5, cmd, 0, 1, p1, 0, 0, 0, lat, lon, 0, 1)


def test_geofence_and_rally_upload_download_and_enforced(px4):
    """A 60 m square inclusion fence and a rally point go up (types 1, 2) and come back; a reposition
    outside is denied; flying out of it by offboard velocity triggers GF_ACTION Hold."""
    c = px4
    corners = [(-30, -30), (30, -30), (30, 30), (-30, 30)]
    fence = [_fence_item(i, 5001, n, e, 4) for i, (n, e) in enumerate(corners)]
    assert _upload(c, fence, 1) == mavlink.MAV_MISSION_ACCEPTED
    lat, lon = _geo(20.0, 0.0)
    rally = [mavlink.MAVLink_mission_item_int_message(1, 1, 0, 6, 5100, 0, 1, 0, 0, 0, 0, lat, lon, 10, 2)]
    assert _upload(c, rally, 2) == mavlink.MAV_MISSION_ACCEPTED
    back = _download(c, 1)
    assert [(m.command, m.x, m.y) for m in back] == [(m.command, m.x, m.y) for m in fence]
    assert [(m.command, m.x, m.y) for m in _download(c, 2)] == [(5100, lat, lon)]
    bad = [_fence_item(0, 5001, 0, 0, 2), _fence_item(1, 5001, 1, 1, 2)]  # two vertices: no polygon
    assert _upload(c, bad, 1) != mavlink.MAV_MISSION_ACCEPTED
    assert len(_download(c, 1)) == 4  # the good fence stays
    c.take_off()
    far = _geo(80.0, 0.0)
    r = c.command(mavlink.MAV_CMD_DO_REPOSITION, -1, 1, 0, NAN, far[0], far[1], 35.0, is_int=True)
    assert r == mavlink.MAV_RESULT_DENIED
    # out of the fence at 4 m/s north by offboard velocity: Hold at the breach
    vel = lambda: c.mav.set_position_target_local_ned_encode(  # noqa: E731
        0, 1, 1, mavlink.MAV_FRAME_LOCAL_NED, 0b110111000111, 0, 0, 0, 4.0, 0, 0, 0, 0, 0, 0, 0
    )
    for _ in range(5):
        c.send(vel())
    assert c.command(mavlink.MAV_CMD_DO_SET_MODE, 1, 6, 0) == mavlink.MAV_RESULT_ACCEPTED

    def streaming(m) -> bool:
        if m.get_type() == "ATTITUDE":
            c.send(vel())
        return m.get_type() == "STATUSTEXT" and "Geofence exceeded: Hold" in m.text

    c.pump(streaming, 60.0)
    c.pump(lambda m: m.get_type() == "HEARTBEAT" and m.custom_mode == HOLD, 5.0)
    n_breach = _pos(c).x
    assert 28.0 < n_breach < 45.0
    # RTL goes to the rally point (20 m north), closer than home
    assert c.command(mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH) == mavlink.MAV_RESULT_ACCEPTED
    c.pump(lambda m: m.get_type() == "STATUSTEXT" and "Landing detected" in m.text, 180.0)
    p = _pos(c)
    assert math.hypot(p.x - 20.0, p.y) < 2.0
    c.pump(lambda m: m.get_type() == "HEARTBEAT" and not m.base_mode & ARMED, 30.0)
    for kind in (1, 2):  # cleared for the tests after this one
        c.send(c.mav.mission_clear_all_encode(1, 1, kind))
        c.pump(lambda m, k=kind: m.get_type() == "MISSION_ACK" and m.mission_type == k, 5.0)


def test_reposition_and_orbit_during_run_up_flown_at_speed(px4):
    """A DO_REPOSITION right after arming is accepted (as in PX4) and flown from the top of the takeoff:
    ON_GROUND during the run-up, then TAKEOFF, then the target; then DO_ORBIT circles a centre."""
    c = px4
    assert c.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1.0) == mavlink.MAV_RESULT_ACCEPTED
    lat, lon = _geo(15.0, 10.0)
    r = c.command(mavlink.MAV_CMD_DO_REPOSITION, -1, 1, 0, NAN, lat, lon, ORIGIN[2] + 8.0, is_int=True)
    assert r == mavlink.MAV_RESULT_ACCEPTED
    states = []

    def track(m) -> bool:
        if m.get_type() == "EXTENDED_SYS_STATE":
            states.append(m.landed_state)
        return m.get_type() == "LOCAL_POSITION_NED" and math.dist((m.x, m.y, m.z), (15.0, 10.0, -8.0)) < 1.5

    c.pump(track, 120.0)
    seq = [s for i, s in enumerate(states) if i == 0 or s != states[i - 1]]
    assert seq[:3] == [mavlink.MAV_LANDED_STATE_ON_GROUND, mavlink.MAV_LANDED_STATE_TAKEOFF,
                       mavlink.MAV_LANDED_STATE_IN_AIR]  # fmt: skip
    lat, lon = _geo(15.0, 25.0)
    r = c.command(mavlink.MAV_CMD_DO_ORBIT, 8.0, 3.0, 0, 0, lat, lon, ORIGIN[2] + 8.0, is_int=True)
    assert r == mavlink.MAV_RESULT_ACCEPTED
    c.pump(lambda m: m.get_type() == "HEARTBEAT" and m.custom_mode == ORBIT, 5.0)
    swept, last = 0.0, None

    def circling(m) -> bool:
        nonlocal swept, last
        if m.get_type() != "LOCAL_POSITION_NED":
            return False
        dn, de = m.x - 15.0, m.y - 25.0
        if abs(math.hypot(dn, de) - 8.0) > 1.5:
            last = None
            return False
        a = math.atan2(de, dn)
        if last is not None:
            swept += (a - last + math.pi) % (2 * math.pi) - math.pi
        last = a
        return abs(swept) > 2 * math.pi

    c.pump(circling, 120.0)
    assert swept > 0  # radius > 0: clockwise seen from above (north to east)
    assert c.command(mavlink.MAV_CMD_DO_SET_MODE, 1, 4, 3) == mavlink.MAV_RESULT_ACCEPTED


def test_offboard_yaw_rate_and_attitude(px4):
    """SET_POSITION_TARGET_LOCAL_NED with yaw ignored and a yaw rate turns the heading at that rate;
    SET_ATTITUDE_TARGET rolls the vehicle to the commanded roll."""
    c = px4
    rate = math.radians(30.0)
    sp = lambda: c.mav.set_position_target_local_ned_encode(  # noqa: E731
        0, 1, 1, mavlink.MAV_FRAME_BODY_NED, 0b010111000111, 0, 0, 0, 0.0, 0, 0, 0, 0, 0, 0, rate
    )
    for _ in range(5):
        c.send(sp())
    assert c.command(mavlink.MAV_CMD_DO_SET_MODE, 1, 6, 0) == mavlink.MAV_RESULT_ACCEPTED
    yaws = []

    def turning(m) -> bool:
        if m.get_type() == "ATTITUDE":
            c.send(sp())
            yaws.append((m.time_boot_ms * 1e-3, m.yaw))
        return len(yaws) > 80

    c.pump(turning, 60.0)
    t0, t1 = yaws[40][0], yaws[-1][0]
    turned = sum((b[1] - a[1] + math.pi) % (2 * math.pi) - math.pi for a, b in itertools.pairwise(yaws[40:]))
    assert turned / (t1 - t0) == pytest.approx(rate, rel=0.1)
    q = [math.cos(math.radians(7.5)), math.sin(math.radians(7.5)), 0.0, 0.0]  # roll 15 deg
    att = lambda: c.mav.set_attitude_target_encode(0, 1, 1, 0b111, q, 0, 0, 0, 0.5)  # noqa: E731
    rolls = []

    def rolling(m) -> bool:
        if m.get_type() == "ATTITUDE":
            c.send(att())
            rolls.append(m.roll)
        return len(rolls) > 30

    c.pump(rolling, 60.0)
    assert math.degrees(max(rolls[-10:])) == pytest.approx(15.0, abs=3.0)
    assert c.command(mavlink.MAV_CMD_DO_SET_MODE, 1, 4, 3) == mavlink.MAV_RESULT_ACCEPTED


def test_sticks_in_position_mode(px4):
    """MANUAL_CONTROL in Position mode: half forward stick moves the vehicle at half MPC_VEL_MANUAL
    along its heading; centred sticks stop and hold."""
    c = px4
    stick = [0]
    send = lambda: c.send(c.mav.manual_control_encode(1, stick[0], 0, 500, 0, 0))  # noqa: E731
    send()
    assert c.command(mavlink.MAV_CMD_DO_SET_MODE, 1, 3, 0) == mavlink.MAV_RESULT_ACCEPTED
    c.pump(lambda m: m.get_type() == "HEARTBEAT" and m.custom_mode == POSCTL, 5.0)
    stick[0] = 500
    speeds = []

    def moving(m) -> bool:
        if m.get_type() == "ATTITUDE":
            send()
        if m.get_type() == "LOCAL_POSITION_NED":
            speeds.append(math.hypot(m.vx, m.vy))
        return len(speeds) > 150

    c.pump(moving, 60.0)
    v_max = 5.0  # MPC_VEL_MANUAL; the stick beyond the 0.1 dead zone: (0.5 - 0.1) / 0.9
    assert sum(speeds[-30:]) / 30 == pytest.approx(v_max * 0.4 / 0.9, rel=0.15)
    stick[0] = 0
    speeds.clear()
    c.pump(moving, 60.0)
    assert max(speeds[-30:]) < 0.3


def test_follow_target(px4):
    """FOLLOW_TARGET of a target moving east at 2 m/s: the vehicle follows FLW_TGT_DST behind it at
    FLW_TGT_HT above home."""
    c = px4
    assert c.command(mavlink.MAV_CMD_DO_SET_MODE, 1, 4, 8) == mavlink.MAV_RESULT_ACCEPTED
    c.pump(lambda m: m.get_type() == "HEARTBEAT" and m.custom_mode == FOLLOW, 5.0)
    p0 = _pos(c)
    t0 = None
    last = None

    def following(m) -> bool:
        nonlocal t0, last
        if m.get_type() != "ATTITUDE":
            if m.get_type() == "LOCAL_POSITION_NED":
                last = m
            return False
        t = m.time_boot_ms * 1e-3
        t0 = t if t0 is None else t0
        e = p0.y + 2.0 * (t - t0)
        lat, lon = _geo(p0.x, e)
        c.send(c.mav.follow_target_encode(int(t * 1e3), 3, lat, lon, HOME[2], [0.0, 2.0, 0.0], [0.0] * 3,
                                          [1.0, 0, 0, 0], [0.0] * 3, [0.0] * 3, 0))  # fmt: skip
        return t - t0 > 40.0 and last is not None

    c.pump(following, 120.0)
    target_e = p0.y + 2.0 * 40.0
    assert last.y == pytest.approx(target_e - 8.0, abs=2.5)  # 8 m behind (FLW_TGT_DST), east-bound
    assert -last.z == pytest.approx(8.0, abs=1.0)  # FLW_TGT_HT
    assert c.command(mavlink.MAV_CMD_DO_SET_MODE, 1, 4, 3) == mavlink.MAV_RESULT_ACCEPTED


def test_highres_imu_on_request_and_failure_injection(px4):
    """HIGHRES_IMU at 200 Hz after SET_MESSAGE_INTERVAL; GPS failure injection denied until
    SYS_FAILURE_EN is 1, then the GPS-loss failsafe, and back."""
    c = px4
    assert c.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 105, 5000) == mavlink.MAV_RESULT_ACCEPTED
    imu = []
    c.pump(lambda m: m.get_type() == "HIGHRES_IMU" and imu.append(m) is None and len(imu) > 400, 30.0)
    span = (imu[-1].time_usec - imu[0].time_usec) * 1e-6
    assert (len(imu) - 1) / span == pytest.approx(200.0, rel=0.05)
    assert sum(m.zacc for m in imu) / len(imu) == pytest.approx(-9.8, abs=0.3)  # hovering: the thrust
    assert c.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 105, -1) == mavlink.MAV_RESULT_ACCEPTED
    gps = mavlink.FAILURE_UNIT_SENSOR_GPS
    assert c.command(mavlink.MAV_CMD_INJECT_FAILURE, gps, 1, 0) == mavlink.MAV_RESULT_DENIED
    _param(c, "SYS_FAILURE_EN", _int_bytes(1), mavlink.MAV_PARAM_TYPE_INT32)
    assert c.command(mavlink.MAV_CMD_INJECT_FAILURE, gps, 1, 0) == mavlink.MAV_RESULT_ACCEPTED
    c.text("Failsafe: GPS lost", 30.0)
    assert c.command(mavlink.MAV_CMD_INJECT_FAILURE, gps, 0, 0) == mavlink.MAV_RESULT_ACCEPTED
    c.text("GPS regained", 30.0)


def test_log_download_is_a_ulog_of_the_session(px4):
    """LOG_REQUEST_LIST lists one log; its LOG_DATA, joined, is a ULog (magic, version, messages with
    3-byte headers) whose vehicle_state rows have rising timestamps and include the flight's height."""
    c = px4
    c.send(c.mav.log_request_list_encode(1, 1, 0, 0xFFFF))
    entry = c.pump(lambda m: m.get_type() == "LOG_ENTRY", 5.0)
    assert entry.num_logs == 1 and entry.size > 1000
    c.send(c.mav.log_request_data_encode(1, 1, entry.id, 0, entry.size))
    chunks = {}

    def collect(m) -> bool:
        if m.get_type() == "LOG_DATA":
            chunks[m.ofs] = bytes(m.data[: m.count])
        return sum(len(b) for b in chunks.values()) >= entry.size

    c.pump(collect, 60.0)
    data = b"".join(chunks[k] for k in sorted(chunks))[: entry.size]
    assert data[:7] == b"ULog\x01\x12\x35" and data[7] == 1
    i, formats, rows = 16, {}, []
    while i + 3 <= len(data):
        size, kind = struct.unpack_from("<HB", data, i)
        body = data[i + 3 : i + 3 + size]
        if kind == ord("F"):
            name, fields = body.decode().split(":", 1)
            formats[name] = [f.split(" ") for f in fields.strip(";").split(";")]
        elif kind == ord("D"):
            rows.append(body)
        i += 3 + size
    assert i == len(data)
    names = [n for _, n in formats["vehicle_state"]]
    assert names[0] == "timestamp" and "height" in names
    k = names.index("height")
    ts = [struct.unpack_from("<Q", r, 2)[0] for r in rows]
    heights = [struct.unpack_from("<f", r, 2 + 8 + 4 * (k - 1))[0] for r in rows]
    assert len(rows) > 50 and all(b > a for a, b in itertools.pairwise(ts))
    assert max(heights) > 7.0  # the flights above


def test_only_gcs_type_heartbeats_keep_the_data_link(tmp_path):
    """As PX4 counts them: a companion computer's heartbeats (MAV_TYPE_ONBOARD_CONTROLLER) do not keep
    the GCS link; a GCS-type heartbeat from another system id does."""
    c, v = _start(tmp_path)
    try:
        c.pump(lambda m: m.get_type() == "ATTITUDE")
        _param(c, "COM_DL_LOSS_T", _int_bytes(2), mavlink.MAV_PARAM_TYPE_INT32)
        c.take_off()
        c.beating = False
        companion = c.mav.heartbeat_encode(mavlink.MAV_TYPE_ONBOARD_CONTROLLER, 8, 0, 0, 0)

        def beat_as(msg):
            def step(m) -> bool:
                if m.get_type() == "HEARTBEAT":
                    c.send(msg)
                return m.get_type() == "STATUSTEXT" and "GCS link" in m.text

            return step

        assert "lost" in c.pump(beat_as(companion), 60.0).text
        other = mavlink.MAVLink(None, srcSystem=245, srcComponent=190)
        gcs = other.heartbeat_encode(mavlink.MAV_TYPE_GCS, 8, 0, 0, 0)
        c.sock.sendto(gcs.pack(other), c.peer)
        assert "regained" in c.pump(beat_as(companion), 10.0).text
    finally:
        v.stop()
