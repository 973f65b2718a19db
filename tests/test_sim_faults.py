"""Sensor faults of the SITL: the scenario's ``[[fault]]`` schedule and MAV_CMD_INJECT_FAILURE, over TCP."""

from __future__ import annotations

import math

import pytest

from heli_sitl.harness.client import SimClient
from heli_sitl.harness.launch import start_sitl
from heli_sitl.mavlink.dialect import BARO_BITS, GYRO_BITS, MSG_HIL_GPS, mavlink
from heli_sitl.model.frames import geodetic_to_ned
from heli_sitl.sim.environment import isa, isa_altitude
from heli_sitl.sim.faults import Fault, FaultSet, apply_offset
from heli_sitl.sim.scenario import ScenarioError, scenario_from_dict

HOME = (1.2966, 103.7764, 25.0)
FLAT = 0.075 / 0.165  # delta_col of zero collective pitch


def test_baro_offset_keeps_pressure_and_altitude_consistent():
    """A 'wrong' baro shifts the pressure altitude by the offset and the pressure to the ISA value there."""
    _, p_pa, _ = isa(25.0, 0.0)
    p, alt, temp = apply_offset("baro", (p_pa / 100.0, isa_altitude(p_pa), 20.0), (30.0,))
    assert alt == pytest.approx(isa_altitude(p_pa) + 30.0)
    assert isa_altitude(p * 100.0) == pytest.approx(alt, abs=0.05)
    assert temp == 20.0


def test_fault_kinds_off_stuck_wrong_and_the_span():
    fs = FaultSet((Fault("gyro", "stuck", 1.0, 2.0), Fault("accel", "wrong", 0.5, 1.0, (0.0, 0.0, 2.0))))
    assert fs.apply("gyro", 0.9, (0.1, 0.2, 0.3)) == (0.1, 0.2, 0.3)
    assert fs.apply("gyro", 1.5, (9.0, 9.0, 9.0)) == (0.1, 0.2, 0.3)  # the last good reading
    assert fs.apply("gyro", 3.0, (4.0, 5.0, 6.0)) == (4.0, 5.0, 6.0)  # the span is over
    assert fs.apply("accel", 1.0, (1.0, 2.0, -9.8)) == pytest.approx((1.0, 2.0, -7.8))
    assert fs.apply("accel", 1.5, (1.0, 2.0, -9.8)) == (1.0, 2.0, -9.8)
    fs.command("mag", "off", 2.0)
    assert fs.apply("mag", 2.5, (0.4, 0.0, -0.1)) is None
    fs.command("mag", None, 3.0)
    assert fs.apply("mag", 3.5, (0.4, 0.0, -0.1)) == (0.4, 0.0, -0.1)
    # GPS: the offset moves the position, not the velocity
    assert apply_offset("gps", (1.0, 2.0, 3.0, 0.5, 0.0, 0.0), (60.0, 0.0, 0.0)) == (
        61.0,
        2.0,
        3.0,
        0.5,
        0.0,
        0.0,
    )


@pytest.mark.parametrize(
    "fault, message",
    [
        ({"unit": "lidar", "type": "off", "start_s": 1.0}, "unit 'lidar' unknown"),
        ({"unit": "gps", "type": "garbage", "start_s": 1.0}, "type 'garbage' unknown"),
        ({"unit": "gps", "type": "off"}, "needs start_s"),
        ({"unit": "gps", "type": "wrong", "start_s": 1.0, "value": [1.0]}, "a list of 3 number"),
        ({"unit": "baro", "type": "off", "start_s": 1.0, "value": [1.0]}, "applies to type 'wrong' only"),
        ({"unit": "gps", "type": "off", "start_s": 1.0, "duration_s": 0.0}, "must be positive"),
        ({"unit": "gps", "type": "off", "start_s": 1.0, "when": 2}, "unknown key"),
    ],
)
def test_bad_fault_tables_are_named(fault, message):
    with pytest.raises(ScenarioError, match=message):
        scenario_from_dict({"fault": [fault]})


def _answer(c: SimClient, n: int) -> list:
    """Answer n frames at rest; the (others, HIL_SENSOR) of each."""
    out = []
    hs = c.last_sensor or c.frame()[1]
    for _ in range(n):
        c.send_controls(hs.time_usec, (0.0, 0.0, FLAT, 0.0), False, True)
        others, hs = c.frame(hs.time_usec)
        out.append((others, hs))
    return out


def test_scheduled_gps_jump_and_baro_loss_over_the_link(tmp_path):
    """A 60 m GPS jump north from 1 s to 2 s, the barometer silent from 1.5 s: as the messages show."""
    sc = tmp_path / "faults.toml"
    sc.write_text(
        '[[fault]]\nunit = "gps"\ntype = "wrong"\nstart_s = 1.0\nduration_s = 1.0\nvalue = [60.0, 0.0, 0.0]\n'
        '[[fault]]\nunit = "baro"\ntype = "off"\nstart_s = 1.5\n'
    )
    sim = start_sitl("--speed", "max", "--no-zenoh", "--scenario", str(sc))
    try:
        c = SimClient(port=sim.port)
        frames = _answer(c, 800)  # 3.2 s
        gps = [m for o, _ in frames for m in o if m.get_msgId() == MSG_HIL_GPS]
        north = [
            (g.time_usec * 1e-6, geodetic_to_ned(g.lat * 1e-7, g.lon * 1e-7, g.alt * 1e-3, *HOME)[0])
            for g in gps
        ]
        sent_at = [hs.time_usec * 1e-6 for o, hs in frames for m in o if m.get_msgId() == MSG_HIL_GPS]
        during = [n for (_, n), t in zip(north, sent_at, strict=True) if 1.05 < t < 1.95]
        outside = [n for (_, n), t in zip(north, sent_at, strict=True) if t < 0.95 or t > 2.05]
        assert during and outside
        assert all(55.0 < n < 65.0 for n in during)  # GPS noise and wander are metres, not tens
        assert all(abs(n) < 10.0 for n in outside)
        baro = [bool(hs.fields_updated & BARO_BITS) for _, hs in frames]
        t = [hs.time_usec * 1e-6 for _, hs in frames]
        assert any(b for b, ti in zip(baro, t, strict=True) if ti < 1.5)
        assert not any(b for b, ti in zip(baro, t, strict=True) if ti > 1.55)
        assert all(hs.fields_updated & GYRO_BITS for _, hs in frames)
        c.close()
    finally:
        sim.kill()


def test_injected_gyro_stuck_and_cleared_on_command():
    sim = start_sitl("--speed", "max", "--no-zenoh")
    try:
        c = SimClient(port=sim.port)
        _answer(c, 20)
        c.command_long(
            mavlink.MAV_CMD_INJECT_FAILURE, mavlink.FAILURE_UNIT_SENSOR_GYRO, mavlink.FAILURE_TYPE_STUCK
        )
        frames = _answer(c, 100)
        acks = [m for o, _ in frames for m in o if m.get_type() == "COMMAND_ACK"]
        assert acks and acks[0].result == mavlink.MAV_RESULT_ACCEPTED
        texts = [m.text for o, _ in frames for m in o if m.get_type() == "STATUSTEXT"]
        assert any("fault injected: gyro stuck" in s for s in texts)
        stuck = {(hs.xgyro, hs.ygyro, hs.zgyro) for _, hs in frames[5:]}
        assert len(stuck) == 1  # the gyro noise is gone: one reading repeated
        c.command_long(
            mavlink.MAV_CMD_INJECT_FAILURE, mavlink.FAILURE_UNIT_SENSOR_GYRO, mavlink.FAILURE_TYPE_OK
        )
        frames = _answer(c, 100)
        live = {(hs.xgyro, hs.ygyro, hs.zgyro) for _, hs in frames[5:]}
        assert len(live) > 90
        # an unsupported unit or type is refused, the run goes on
        c.command_long(
            mavlink.MAV_CMD_INJECT_FAILURE, mavlink.FAILURE_UNIT_SYSTEM_MOTOR, mavlink.FAILURE_TYPE_OFF
        )
        c.command_long(mavlink.MAV_CMD_INJECT_FAILURE, mavlink.FAILURE_UNIT_SENSOR_GPS, math.nan)
        frames = _answer(c, 20)
        acks = [m.result for o, _ in frames for m in o if m.get_type() == "COMMAND_ACK"]
        assert acks == [mavlink.MAV_RESULT_UNSUPPORTED, mavlink.MAV_RESULT_UNSUPPORTED]
        c.close()
    finally:
        sim.kill()
