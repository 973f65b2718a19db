"""A hostile station on loopback against a signed GCS link, on one vehicle (SITL and autopilot as
processes): captured signed frames replayed from another UDP port and from the same one, a stream
opened with a timestamp older than the signing window, a forged frame with a far-future timestamp,
unsigned senders asking for telemetry, 1,100 senders from as many ports, and mission items and
repositions that would fly the vehicle into the ground or away. Each is refused; the signed station
is still obeyed after all of it.
"""

from __future__ import annotations

import math
import socket
import sys
import time
from pathlib import Path
from types import SimpleNamespace

import pytest

sys.path.insert(0, str(Path(__file__).parent))
from _gcs_client import Client, Vehicle, mavlink
from test_gcs_failsafes import ARMED, Station

from autopilot.gcs.link import PEERS_MAX

KEY = bytes(range(7, 39))
EPOCH_2015 = 1420070400
NAN = math.nan
REL = mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
AMSL = mavlink.MAV_FRAME_GLOBAL_INT
WAYPOINT = mavlink.MAV_CMD_NAV_WAYPOINT
FLOOD_PORTS = 1100


def _sign(c: Client, key: bytes = KEY, age_s: float = 0.0) -> None:
    c.mav.signing.secret_key = key
    c.mav.signing.sign_outgoing = True
    c.mav.signing.timestamp = int((time.time() - EPOCH_2015 - age_s) * 1e5)


def _silent(sock: socket.socket, seconds: float) -> int:
    """Datagrams ``sock`` receives within ``seconds`` wall seconds."""
    sock.settimeout(0.05)
    n, end = 0, time.monotonic() + seconds
    while time.monotonic() < end:
        try:
            sock.recvfrom(65536)
            n += 1
        except TimeoutError:
            pass
    return n


def _armed(c: Station, beats: int = 3) -> bool:
    """Whether any of the next ``beats`` heartbeats says armed."""
    return any(
        bool(c.pump(lambda m: m.get_type() == "HEARTBEAT", 10.0).base_mode & ARMED) for _ in range(beats)
    )


def _ack(c: Client, cmd: int, timeout: float = 1.0) -> int | None:
    try:
        return c.pump(lambda m: m.get_type() == "COMMAND_ACK" and m.command == cmd, timeout).result
    except AssertionError:
        return None


def _upload(c: Client, items: list) -> int:
    """The mission upload protocol; returns the MISSION_ACK's result."""
    c.send(c.mav.mission_count_encode(1, 1, len(items), 0))
    while True:
        m = c.pump(lambda m: m.get_type() in ("MISSION_REQUEST_INT", "MISSION_ACK"), 5.0)
        if m.get_type() == "MISSION_ACK":
            return m.type
        c.send(items[m.seq])


def _waypoint(c: Client, seq: int, lat: float, lon: float, alt: float, frame: int = REL):
    return c.mav.mission_item_int_encode(
        1, 1, seq, frame, WAYPOINT, 0, 1, 0.0, 0.0, 0.0, NAN, round(lat * 1e7), round(lon * 1e7), alt, 0
    )


@pytest.fixture(scope="module")
def vehicle(tmp_path_factory):
    """The signed station (a configured target), the vehicle, its console log; home known."""
    log = tmp_path_factory.mktemp("hostile") / "ap.out"
    good = Station(sysid=255)
    _sign(good)
    v = Vehicle(log, [good.port], "--no-zenoh", "--seed", "5", ap_args=("--signing-key", KEY.hex()))
    try:
        home = good.pump(lambda m: m.get_type() == "HOME_POSITION", 120.0)
        yield SimpleNamespace(good=good, v=v, log=log, home=home)
    finally:
        v.stop()


def test_replayed_signed_frames_are_refused_from_any_port(vehicle):
    good, home = vehicle.good, vehicle.home
    arm = mavlink.MAV_CMD_COMPONENT_ARM_DISARM
    captured = None
    for _ in range(300):  # arm once the pre-arm checks pass; every signed frame sent is captured
        buf = good.mav.command_long_encode(1, 1, arm, 0, 1.0, 0, 0, 0, 0, 0, 0).pack(good.mav)
        good.send_bytes(buf)
        if _ack(good, arm, 2.0) == mavlink.MAV_RESULT_ACCEPTED:
            captured = buf
            break
    assert captured is not None, "the vehicle never armed"
    # a DO_REPOSITION a million metres up is refused (the height limit above home), and 1,000 km away
    lat, lon = home.latitude * 1e-7, home.longitude * 1e-7
    repo = mavlink.MAV_CMD_DO_REPOSITION
    # (the reason read from the STATUSTEXT sent before the ack: not "not armed")
    assert good.command(repo, -1, 0, 0, NAN, lat, lon, 1e6) == mavlink.MAV_RESULT_DENIED
    assert "position out of range" in good.last["STATUSTEXT"].text
    assert (
        good.command(repo, -1, 0, 0, NAN, lat + 9.0, lon, home.altitude * 1e-3 + 10.0)
        == mavlink.MAV_RESULT_DENIED
    )
    assert "position too far" in good.last["STATUSTEXT"].text
    assert good.command(arm, 0.0) == mavlink.MAV_RESULT_ACCEPTED  # disarmed again
    assert not _armed(good)

    thief = Station(sysid=255)  # a new UDP port, no key: it replays what it captured
    thief.peer = good.peer
    for _ in range(3):
        thief.send_bytes(captured)
        good.send_bytes(captured)  # and from the signed station's own port
        assert _ack(thief, arm) is None
    assert not _armed(good, beats=5)

    # the window: a stream (a new system id) whose first timestamp is two minutes behind the clock
    stale = Station(sysid=77)
    _sign(stale, age_s=120.0)
    stale.peer = good.peer
    stale.send(stale.mav.command_long_encode(1, 1, arm, 0, 1.0, 0, 0, 0, 0, 0, 0))
    assert _ack(stale, arm) is None
    assert not _armed(good)

    # a forged frame (wrong key) carrying the signed station's ids and a far-future timestamp does
    # not move its stream on: the station's next frame is still obeyed
    forger = Station(sysid=255)
    _sign(forger, key=bytes(32), age_s=-1e6)
    forger.peer = good.peer
    forger.send(
        forger.mav.command_long_encode(1, 1, mavlink.MAV_CMD_REQUEST_MESSAGE, 0, 148.0, 0, 0, 0, 0, 0, 0)
    )
    assert good.command(mavlink.MAV_CMD_REQUEST_MESSAGE, 148.0) == mavlink.MAV_RESULT_ACCEPTED


def test_unsigned_senders_get_no_telemetry_and_signed_ones_do(vehicle):
    good = vehicle.good
    beat = mavlink.MAVLink(None, srcSystem=200, srcComponent=190)
    unsigned = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    unsigned.bind(("127.0.0.1", 0))
    hb = beat.heartbeat_encode(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
    unsigned.sendto(hb.pack(beat), good.peer)
    assert _silent(unsigned, 1.5) == 0
    signed = Client(sysid=201)  # not a configured target: served because its frames are signed
    _sign(signed)
    signed.peer = good.peer
    signed.send(signed.mav.heartbeat_encode(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0))
    signed.pump(lambda m: m.get_type() == "ATTITUDE", 5.0)


def test_a_flood_of_senders_is_bounded(vehicle):
    """1,100 signed senders, each from its own port: at most PEERS_MAX are served beside the
    targets, the signed target keeps its telemetry and its commands."""
    good = vehicle.good
    sender = Client(sysid=202)
    _sign(sender)
    for k in range(FLOOD_PORTS):
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.bind(("127.0.0.1", 0))
        hb = sender.mav.heartbeat_encode(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        s.sendto(hb.pack(sender.mav), good.peer)
        s.close()  # (its port gets nothing back: the autopilot's sends to it fail or vanish)
        if k % 25 == 24:  # paced by the telemetry (16 datagrams are read a frame): none overflow
            good.pump(lambda m: m.get_type() == "ATTITUDE", 10.0)
            good.pump(lambda m: m.get_type() == "ATTITUDE", 10.0)
    good.pump(lambda m: m.get_type() == "ATTITUDE", 5.0)
    assert good.command(mavlink.MAV_CMD_REQUEST_MESSAGE, 148.0) == mavlink.MAV_RESULT_ACCEPTED


@pytest.mark.parametrize(
    "what, lat_off, alt, frame, expected",
    [
        ("10 m below home", 0.0, -10.0, REL, mavlink.MAV_MISSION_INVALID_PARAM7),
        ("at home's height", 0.0, 0.0, REL, mavlink.MAV_MISSION_INVALID_PARAM7),
        ("1000 m below sea level", 0.0, -1000.0, AMSL, mavlink.MAV_MISSION_INVALID_PARAM7),
        ("1e30 m up", 0.0, 1e30, REL, mavlink.MAV_MISSION_INVALID_PARAM7),
        ("1000 km away", 9.0, 10.0, REL, mavlink.MAV_MISSION_INVALID_PARAM5_X),
        ("the antipode", None, 10.0, REL, mavlink.MAV_MISSION_INVALID_PARAM5_X),
        ("a reachable waypoint", 0.0001, 10.0, REL, mavlink.MAV_MISSION_ACCEPTED),
    ],
)
def test_mission_items_that_cannot_be_flown_are_refused(vehicle, what, lat_off, alt, frame, expected):
    good, home = vehicle.good, vehicle.home
    lat, lon = home.latitude * 1e-7, home.longitude * 1e-7
    if lat_off is None:
        lat, lon = -lat, lon + 180.0 if lon <= 0 else lon - 180.0
    else:
        lat += lat_off
    items = [_waypoint(good, 0, lat, lon, alt, frame)]
    assert _upload(good, items) == expected, what


def test_gains_that_destabilise_the_attitude_loop_are_refused(vehicle):
    """The two in-range sets that gave a sustained 25 deg oscillation are refused (the echo keeps the
    value in force, a STATUSTEXT says why); a stable change of the same gain is taken."""
    good = vehicle.good

    def param_set(name: str, value: float) -> float:
        good.send(good.mav.param_set_encode(1, 1, name.encode(), value, mavlink.MAV_PARAM_TYPE_REAL32))
        return good.pump(lambda m: m.get_type() == "PARAM_VALUE" and m.param_id == name, 5.0).param_value

    for name in ("HELI_FLAP_LAT_B", "HELI_FLAP_LON_A"):
        good.send(good.mav.param_request_read_encode(1, 1, name.encode(), -1))
        before = good.pump(
            lambda m, n=name: m.get_type() == "PARAM_VALUE" and m.param_id == n, 5.0
        ).param_value
        assert before > 1.0
        good.seen.clear()
        assert param_set(name, 0.0) == before
        assert any(f"{name}=0 unstable" in m.text for m in good.of("STATUSTEXT"))
        assert param_set(name, round(before * 1.2, 3)) == pytest.approx(round(before * 1.2, 3))
        assert param_set(name, before) == before


def test_the_attacks_were_counted(vehicle):
    good, v, log = vehicle.good, vehicle.v, vehicle.log
    good.send(good.mav.heartbeat_encode(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0))
    v.ap.terminate()
    line = [x for x in log.read_text().splitlines() if "rejected" in x][-1]
    n = {name: int(line.split(f" {name}")[0].rsplit(" ", 1)[1]) for name in COUNTS}
    assert n["rejected"] >= 6 + 1 + 1 + 1  # the replays, the stale stream, the forgery, the unsigned
    # most of the flood reached the autopilot (the kernel may drop datagrams from a full socket buffer
    # under load), and of the stations admitted no more than PEERS_MAX are still served
    assert n["stations admitted"] >= FLOOD_PORTS // 2
    assert 0 <= n["stations admitted"] - n["evicted"] - n["expired"] <= PEERS_MAX


COUNTS = ("rejected", "stations admitted", "evicted", "expired")


def test_every_packed_field_is_held_to_its_wire_range():
    """A runaway estimate cannot stop the link: integer fields saturate at their C type's ends
    (int16 vx: 32767), a NaN where an integer goes refuses the message (FieldError), never struct.error."""
    from heli_sitl.mavlink.framing import FieldError, Framer

    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    gpi = Framer(mavlink.MAVLink_global_position_int_message)
    frame = gpi.pack(mav, 1000, 47.4e7, 8.5e7, 4e12, -1.494e6, 1e5, -1e5, 0.4, 36000.0)
    m = mavlink.MAVLink(None).parse_buffer(frame)[0]
    assert (m.alt, m.relative_alt) == (2**31 - 1, -1494000)
    assert (m.vx, m.vy, m.vz, m.hdg) == (32767, -32768, 0, 36000)
    with pytest.raises(FieldError, match="vx"):
        gpi.pack(mav, 1000, 0, 0, 0, 0, NAN, 0, 0, 0)
    att = Framer(mavlink.MAVLink_attitude_message)  # float fields: beyond float32 saturate, NaN travels
    m = mavlink.MAVLink(None).parse_buffer(att.pack(mav, 0, 1e300, NAN, 0.0, 0.0, 0.0, 0.0))[0]
    assert m.roll == pytest.approx(3.4028234663852886e38) and math.isnan(m.pitch)


def test_signing_agrees_with_pymavlink_and_refuses_replays():
    """heli_sitl.mavlink.signing against pymavlink's independent implementation: frames it signs
    pass pymavlink's check, pymavlink's pass its own; a frame accepted once is refused again."""
    from heli_sitl.mavlink.signing import Signing

    ours = Signing(KEY)
    theirs = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
    _sign(theirs_client := Client(sysid=255))
    theirs_client.sock.close()
    reader = mavlink.MAVLink(None)
    reader.signing.secret_key = KEY
    reader.signing.allow_unsigned_callback = lambda mav, msg_id: False
    frame = ours.sign(theirs.heartbeat_encode(6, 8, 0, 0, 0).pack(theirs))
    got = reader.parse_buffer(frame)
    assert got and got[0].get_type() == "HEARTBEAT" and got[0].get_signed()
    signed = theirs_client.mav.heartbeat_encode(6, 8, 0, 0, 0).pack(theirs_client.mav)
    assert ours.check(signed) == ""
    assert ours.check(signed).startswith("replayed")
    assert ours.check(signed[:-1] + bytes([signed[-1] ^ 1])) == "bad signature"


def _plan(items, **mission) -> dict:
    return {"fileType": "Plan", "version": 1, "mission": {"version": 2, "items": items, **mission}}


_ITEM = {"type": "SimpleItem", "command": 16, "frame": 3, "params": [0, 0, 0, None, 1.2966, 103.7764, 5]}
MALFORMED_PLANS = [
    (_plan(["north"]), "item 0: not an object"),
    (_plan([{**_ITEM, "params": 5}]), "item 0: 'params' must be a list of 7 numbers"),
    (_plan([{k: v for k, v in _ITEM.items() if k != "command"}]), "item 0: no 'command'"),
    (_plan([_ITEM, {**_ITEM, "params": [0, 0, 0, None, "north", 103.7, 5]}]), "item 1: params[4] is 'north'"),
    (_plan([{**_ITEM, "command": "16"}]), "item 0: command is '16', not an integer"),
    (_plan([_ITEM], plannedHomePosition="here"), "plannedHomePosition must be"),
    (_plan({"a": 1}), "mission 'items' must be a list"),
    ({"fileType": "Plan", "mission": []}, "not a QGroundControl plan"),
]


@pytest.mark.parametrize("plan, message", MALFORMED_PLANS, ids=[m for _, m in MALFORMED_PLANS])
def test_malformed_plans_are_refused_naming_file_item_and_field(tmp_path, plan, message):
    import json

    from autopilot.mission import MissionError, read_plan

    path = tmp_path / "bad.plan"
    path.write_text(json.dumps(plan))
    with pytest.raises(MissionError) as err:
        read_plan(path)
    assert str(err.value).startswith(str(path)) and message in str(err.value)


def test_fly_refuses_a_malformed_plan_with_one_line(tmp_path):
    import json
    import subprocess

    path = tmp_path / "bad.plan"
    path.write_text(json.dumps(MALFORMED_PLANS[3][0]))
    proc = subprocess.run(
        [sys.executable, "-m", "heli_sitl", "fly", str(path), "--log", str(tmp_path / "logs")],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert proc.returncode == 2, proc.stderr
    assert "item 1: params[4] is 'north', not a number" in proc.stderr and "Traceback" not in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1


def test_autopilot_refuses_bad_options_in_one_line(tmp_path):
    """A GCS port beyond 65535 and a vehicle that cannot hover (80 kg on the HeLion's rotor): one
    line naming the problem, exit status 2, no traceback."""
    import re
    import subprocess

    helion = Path(__file__).resolve().parents[1] / "heli_sitl" / "vehicles" / "helion.toml"
    heavy = tmp_path / "heavy.toml"
    mass = r"^m = \{ value = [0-9.]+(.*)limits = \[5.0, 15.0\]"
    text, n = re.subn(mass, r"m = { value = 80.0\1limits = [5.0, 150.0]", helion.read_text(), flags=re.M)
    assert n == 1
    heavy.write_text(text)
    for args, message in (
        (["--gcs-bind", "99999"], "--gcs-bind 99999 + --instance 0 is not a port"),
        (["--vehicle", str(heavy), "--no-gcs"], "the vehicle has no hover trim"),
    ):
        cmd = [sys.executable, "-m", "autopilot", *args, "--port", "1", "--connect-timeout", "0.2"]
        r = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
        assert r.returncode == 2 and message in r.stderr, r.stderr
        assert "Traceback" not in r.stderr and r.stderr.count("\n") == 1
