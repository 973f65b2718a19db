"""The ``heli-sitl sim`` process over real TCP: lockstep, message set, rates, commands, recordings."""

from __future__ import annotations

import math
import subprocess
import sys
import time

import numpy as np
import pytest

from heli_sitl.harness.client import SimClient
from heli_sitl.harness.launch import start_sitl
from heli_sitl.logs.csv import read_csv
from heli_sitl.logs.tlog import read_tlog
from heli_sitl.mavlink.dialect import (
    ACCEL_BITS,
    BARO_BITS,
    GYRO_BITS,
    MAG_BITS,
    MSG_HIL_GPS,
    MSG_HIL_STATE_QUATERNION,
    mavlink,
)

PERIOD = 4000
FLAT = 0.075 / 0.165  # delta_col of zero collective pitch (theta_col_0 / -K_col, Table 3)
HOME = (1.2966, 103.7764, 25.0)
RUNUP_1S = "[rotor]\nrun_up_s = 1.0\n"


@pytest.fixture
def sim(request):
    args = getattr(request, "param", ())
    p = start_sitl("--speed", "max", "--no-zenoh", *args)
    yield p
    p.kill()


def _answer(client: SimClient, n: int, u=(0.0, 0.0, FLAT, 0.0), run=False, armed=True, echo=True):
    """Answer n frames; returns the list of (other messages, HIL_SENSOR) of each new frame.

    ``echo``: answer with the frame's time (frames still in flight from the freewheel phase are
    then stale answers), else with 0 (each answer advances).
    """
    frames = []
    hs = client.last_sensor or client.frame()[1]
    for _ in range(n):
        client.send_controls(hs.time_usec if echo else 0, u, run, armed)
        others, hs = client.frame(hs.time_usec if echo else -1)
        frames.append((others, hs))
    return frames


def test_time_advances_one_period_per_answer_and_never_without(sim):
    c = SimClient(port=sim.port)
    # freewheel before the first answer: frames flow, time advances by whole periods
    _, a = c.frame()
    _, b = c.frame()
    assert b.time_usec - a.time_usec == PERIOD
    # lockstep: each answer advances exactly one period
    frames = _answer(c, 300)
    t = [hs.time_usec for _, hs in frames]
    assert np.all(np.diff(t) == PERIOD)
    # no answer: the pending frame is re-sent (same time, same content), time does not advance
    last = frames[-1][1]
    c.sock.settimeout(0.3)
    resent = []
    t_end = time.monotonic() + 0.9
    while time.monotonic() < t_end:
        try:
            _, hs = c.frame()
        except TimeoutError:
            continue
        resent.append(hs)
    assert len(resent) >= 2
    assert all(
        hs.time_usec == last.time_usec and hs.get_msgbuf()[10:] == last.get_msgbuf()[10:] for hs in resent
    )
    # a dropped reply did not deadlock: answering the re-sent frame moves on by one period
    c.sock.settimeout(10)
    c.send_controls(last.time_usec, (0, 0, FLAT, 0), False)
    _, hs = c.frame()
    assert hs.time_usec == last.time_usec + PERIOD
    # a second answer to an already answered frame is stale: no advance
    c.send_controls(last.time_usec, (0, 0, FLAT, 0), False)
    c.send_controls(hs.time_usec, (0, 0, FLAT, 0), False)
    _, hs2 = c.frame()
    assert hs2.time_usec == hs.time_usec + PERIOD
    c.close()
    s = sim.stop()
    # the answers to frames sent while freewheeling are stale too; every answer is one or the other
    assert s["stale_answers"] >= 1 and s["resends"] >= 2
    assert s["lockstep_steps"] + s["stale_answers"] == 300 + 3


def test_message_set_rates_and_fields_updated(sim):
    c = SimClient(port=sim.port)
    frames = _answer(c, 1000)  # 4 s
    others = [m for o, _ in frames for m in o]
    kinds = {}
    for m in others:
        kinds.setdefault(m.get_type(), []).append(m)
    assert "HIL_STATE_QUATERNION" not in kinds  # off until asked for
    assert len(kinds["HEARTBEAT"]) == 4
    assert kinds["HEARTBEAT"][0].type == mavlink.MAV_TYPE_HELICOPTER
    assert len(kinds["HIL_GPS"]) == 20  # 5 Hz
    assert len(kinds["RAW_RPM"]) == 40  # 10 Hz
    flags = np.array([hs.fields_updated for _, hs in frames])
    assert np.all(flags & (ACCEL_BITS | GYRO_BITS) == ACCEL_BITS | GYRO_BITS)
    assert np.sum(flags & MAG_BITS == MAG_BITS) == 400  # 100 Hz
    assert np.sum(flags & BARO_BITS == BARO_BITS) == 200  # 50 Hz
    assert np.all((flags & MAG_BITS == 0) | (flags & MAG_BITS == MAG_BITS))
    assert all(hs.id == 0 for _, hs in frames)
    gps = kinds["HIL_GPS"][-1]
    assert gps.fix_type == 3 and gps.satellites_visible == 12
    assert abs(gps.lat * 1e-7 - HOME[0]) < 1e-4 and abs(gps.lon * 1e-7 - HOME[1]) < 1e-4
    assert abs(gps.alt * 1e-3 - HOME[2]) < 15.0
    hs = frames[-1][1]
    assert abs(hs.zacc + 9.781) < 0.5 and abs(hs.abs_pressure - 1010.2) < 1.5  # ISA at 25 m: 1010.2 hPa

    # ground truth at the interval asked for, acknowledged
    c.command_long(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, MSG_HIL_STATE_QUATERNION, 20000)
    c.command_long(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, MSG_HIL_GPS, 100000)
    c.command_long(mavlink.MAV_CMD_DO_SET_MODE, 1)
    frames = _answer(c, 250)
    others = [m for o, _ in frames for m in o]
    acks = [m for m in others if m.get_type() == "COMMAND_ACK"]
    assert [(a.command, a.result) for a in acks] == [
        (mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink.MAV_RESULT_ACCEPTED),
        (mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink.MAV_RESULT_ACCEPTED),
        (mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_RESULT_UNSUPPORTED),
    ]
    states = [m for m in others if m.get_msgId() == MSG_HIL_STATE_QUATERNION]
    assert 49 <= len(states) <= 51
    assert np.all(np.diff([s.time_usec for s in states]) == 20000)
    assert 9 <= sum(m.get_msgId() == MSG_HIL_GPS for m in others) <= 11
    st = states[-1]
    assert st.attitude_quaternion[0] == pytest.approx(1.0, abs=1e-6)
    assert abs(st.zacc + 9.781 / 9.80665 * 1000) <= 1  # mG, the truth at rest
    c.close()


def test_gps_fix_loss_on_command(sim):
    c = SimClient(port=sim.port)
    _answer(c, 10)
    c.command_long(mavlink.MAV_CMD_INJECT_FAILURE, mavlink.FAILURE_UNIT_SENSOR_GPS, mavlink.FAILURE_TYPE_OFF)
    frames = _answer(c, 150)
    gps = [m for o, _ in frames for m in o if m.get_msgId() == MSG_HIL_GPS]
    assert gps and all(g.fix_type < 3 for g in gps[1:])
    texts = [m.text for o, _ in frames for m in o if m.get_type() == "STATUSTEXT"]
    assert any("GPS fix lost" in t for t in texts)
    c.command_long(mavlink.MAV_CMD_INJECT_FAILURE, mavlink.FAILURE_UNIT_SENSOR_GPS, mavlink.FAILURE_TYPE_OK)
    frames = _answer(c, 150)
    gps = [m for o, _ in frames for m in o if m.get_msgId() == MSG_HIL_GPS]
    assert gps[-1].fix_type == 3
    c.close()


def test_disconnect_freezes_and_a_new_connection_resumes(sim):
    c = SimClient(port=sim.port)
    frames = _answer(c, 50)
    pending = frames[-1][1].time_usec
    c.close()
    sim.wait_event("disconnect", 10)
    time.sleep(0.3)  # wall time passes while disconnected; simulated time must not
    c2 = SimClient(port=sim.port)
    _, hs = c2.frame()
    assert hs.time_usec == pending
    c2.send_controls(hs.time_usec, (0, 0, FLAT, 0), False)
    _, hs = c2.frame()
    assert hs.time_usec == pending + PERIOD
    c2.close()
    sim.wait_event("disconnect", 10, count=2)
    s = sim.stop()
    assert s["connections"] == 2 and s["disconnects"] == 2


def _rpm_and_height(frames):
    rpm = [(hs.time_usec, m.frequency) for o, hs in frames for m in o if m.get_type() == "RAW_RPM"]
    alt = [m.alt for o, _ in frames for m in o if m.get_msgId() == MSG_HIL_STATE_QUATERNION]
    return rpm, alt


def test_rotor_spools_only_when_commanded_and_armed(tmp_path):
    scen = tmp_path / "runup.toml"
    scen.write_text("[rotor]\nrun_up_s = 2.0\n")
    p = start_sitl("--speed", "max", "--no-zenoh", "--scenario", str(scen))
    try:
        c = SimClient(port=p.port)
        c.command_long(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, MSG_HIL_STATE_QUATERNION, 4000)
        hover_col = -0.17
        # run commanded but disarmed, then armed with the run command off: the rotor stays stopped
        rpm, alt = _rpm_and_height(_answer(c, 500, u=(0, 0, hover_col, 0), run=True, armed=False))
        rpm2, alt2 = _rpm_and_height(_answer(c, 500, u=(0, 0, hover_col, 0), run=False, armed=True))
        assert max(r for _, r in rpm + rpm2) == 0.0
        ground = alt[-1]
        assert max(abs(a - ground) for a in alt + alt2) <= 1  # mm
        # armed and running at flat pitch: a 2 s run-up to 193.73 rad/s (1850 rpm), still on the ground
        t0 = c.last_sensor.time_usec
        frames = _answer(c, 750, u=(0, 0, FLAT, 0), run=True, armed=True)
        rpm, alt = _rpm_and_height(frames)
        nominal = 193.73 * 30 / math.pi
        for t, r in rpm:
            assert r == pytest.approx(nominal * min(1.0, (t - t0) * 1e-6 / 2.0), rel=1e-5, abs=1e-3)
        assert rpm[-1][1] == pytest.approx(nominal, rel=1e-6)
        assert max(abs(a - ground) for a in alt) <= 30  # mm: no lift-off at zero pitch
        c.close()
    finally:
        p.kill()


def test_bad_controls_are_clamped_and_counted(tmp_path):
    tlog, csv = tmp_path / "run.tlog", tmp_path / "truth.csv"
    p = start_sitl("--speed", "max", "--no-zenoh", "--tlog", str(tlog), "--csv", str(csv))
    try:
        c = SimClient(port=p.port)
        _, hs = c.frame()
        bad = [(5.0, 0, FLAT, 0), (float("nan"), 0, FLAT, 0), (0, float("inf"), -3.0, 0), (0.2, 0, FLAT, 0)]
        for u in bad * 25:
            c.send_controls(hs.time_usec, u, False)
            _, hs = c.frame(hs.time_usec)
        c.close()
        s = p.stop()
    finally:
        p.kill()
    assert s["clamped"] == 50 and s["nonfinite"] == 50 and s["lockstep_steps"] == 100
    rec = read_csv(csv)
    assert np.all(np.abs(rec.inputs) <= 1.0)
    assert rec.inputs[-1, 0] == pytest.approx(0.2) and rec.inputs[-2, 1] == 0.0  # inf rejected: held
    assert np.all(np.diff(rec.time) == pytest.approx(0.004))
    truth = read_tlog(tlog, "truth")
    assert truth.states.shape[1] == 14 and len(truth) >= 5
    # the tlog's truth and the CSV agree at the same times (to the resolution of the messages)
    i = np.searchsorted(rec.time, truth.time - 1e-7)
    ok = i < len(rec)
    assert np.allclose(truth.states[ok][:, 2], rec.states[i[ok], 2], atol=2e-3)
    assert np.allclose(truth.accel[ok], rec.accel[i[ok]], atol=0.05)
    assert np.allclose(truth.inputs[ok][1:], rec.inputs[i[ok]][1:], atol=1e-6)
    # readable by pymavlink's own log reader
    from pymavlink import mavutil

    log = mavutil.mavlink_connection(str(tlog), dialect="common")
    n = 0
    while log.recv_match(type="HIL_SENSOR") is not None:
        n += 1
    assert n >= 100


def test_same_seed_same_flight_other_seed_other_noise(tmp_path):
    scen = tmp_path / "gusty.toml"
    scen.write_text('[wind]\nspeed = 3.0\nfrom_deg = 45.0\n[turbulence]\nintensity = "moderate"\n' + RUNUP_1S)

    def fly(seed: int) -> list[tuple]:
        # no freewheeling start and no re-sends: the frames are a function of the seed and the
        # answers alone, however long the client (on a busy machine) takes to answer
        p = start_sitl(
            "--speed", "max", "--no-zenoh", "--no-freewheel", "--resend", "30", "--scenario", str(scen),
            "--seed", str(seed),
        )  # fmt: skip
        try:
            c = SimClient(port=p.port)
            c.command_long(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, MSG_HIL_STATE_QUATERNION, 4000)
            frames = _answer(c, 400, u=(0.02, -0.01, FLAT, 0.0), run=True)
            frames += _answer(c, 200, u=(0.02, -0.01, -0.35, 0.05), run=True)  # lifts off
            c.close()
            summary = p.stop()
        finally:
            p.kill()
        assert summary["freewheel_steps"] == 0 and summary["lockstep_steps"] == 600, summary
        out = []
        for o, hs in frames:
            out.append((hs.time_usec, hs.xacc, hs.ygyro, hs.abs_pressure, hs.xmag))
            for m in o:
                if m.get_msgId() == MSG_HIL_STATE_QUATERNION:
                    out.append((m.time_usec, m.alt, m.lat, m.vx, m.rollspeed))
                elif m.get_msgId() == MSG_HIL_GPS:
                    out.append((m.time_usec, m.alt, m.lat, m.vn))
        return out

    a, b, c = fly(7), fly(7), fly(8)
    assert a == b
    assert a != c


def test_speed_factor_paces_simulated_time():
    p = start_sitl("--speed", "20", "--no-zenoh")
    try:
        c = SimClient(port=p.port)
        _answer(c, 5)
        t0 = time.perf_counter()
        frames = _answer(c, 1000)  # 4 s of simulated time at 20x: 0.2 s of wall time
        wall = time.perf_counter() - t0
        c.close()
        s = p.stop()
    finally:
        p.kill()
    assert frames[-1][1].time_usec - frames[0][1].time_usec == 999 * PERIOD
    assert wall >= 4.0 / 20 - 0.02, wall  # the pacing may catch up at most 20 ms it fell behind
    # the same allowance bounds the factor the SITL measured over its lockstep steps (the first of
    # them paced before its lockstep clock starts: one period less)
    t_lock = s["lockstep_steps"] * PERIOD * 1e-6
    assert 0 < s["rtf"] <= t_lock / ((t_lock - PERIOD * 1e-6) / 20 - 0.02), (s, wall)


def test_cli_errors_are_one_line(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[sensors.imu]\nrate_hz = -5\n")
    for args in (["--scenario", str(bad)], ["--speed", "fast"], ["--scenario", str(tmp_path / "none.toml")]):
        r = subprocess.run(
            [sys.executable, "-m", "heli_sitl", "sim", *args], capture_output=True, text=True, timeout=60
        )
        assert r.returncode == 2
        lines = r.stderr.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("heli-sitl: error:"), r.stderr


def test_the_first_frames_load_no_compiled_code(tmp_path):
    """Every compiled kernel of the frame path is loaded when the server is built: answering the
    first frames (actuator input, physics in turbulence, sensors, truth at 50 Hz, GPS, the CSV and
    tlog recorders) adds no specialization, so the first lockstep frames are not held up (which
    would let a freewheeling server run ahead of its client)."""
    from heli_sitl.effects import EffectSet
    from heli_sitl.mavlink import codecs, framing
    from heli_sitl.mavlink import dialect as D
    from heli_sitl.model.params import load_vehicle
    from heli_sitl.sim import (
        actuators,
        environment,
        frame,
        lockstep,
        messages,
        recorders,
        schedule,
        sensors,
        vehicle_sim,
    )
    from heli_sitl.sim.scenario import scenario_from_dict
    from heli_sitl.sim.server import ServerOptions, SitlServer
    from heli_sitl.sim.transport import MemoryLink

    modules = (codecs, framing, actuators, lockstep, messages, sensors, environment, vehicle_sim, frame)
    modules += (recorders, schedule)
    kernels = [
        getattr(m, n)
        for m in modules
        for n in dir(m)
        if hasattr(getattr(m, n), "signatures") and getattr(getattr(m, n), "__module__", "") == m.__name__
    ]
    assert actuators.apply_controls in kernels and frame.run_frame in kernels
    opts = ServerOptions(port=0, zenoh=False, csv=tmp_path / "t.csv", tlog=tmp_path / "t.tlog")
    srv = SitlServer(
        load_vehicle(), scenario_from_dict({"turbulence": {"W20": 5.0}}, "t.toml"), 3, opts,
        effect_set=EffectSet(),
    )  # fmt: skip
    link = MemoryLink()
    srv.attach(link)
    loaded = {k: list(k.signatures) for k in kernels}
    tx = D.link(255, 1)
    link.put(
        framing.pack(tx, tx.command_long_encode(1, 0, 511, 0, D.MSG_HIL_STATE_QUATERNION, 0, 0, 0, 0, 0, 0))
    )
    for _ in range(300):
        link.put(
            codecs.pack_hil_actuator_controls(tx, srv.sim.t_us, [0.0, 0.0, FLAT, 0.0, 1.0] + [0.0] * 11, 128)
        )
        srv.feed()
    assert srv.stat("lockstep_steps") == 300 and srv.stat("commands") == 1
    assert {k: list(k.signatures) for k in kernels} == loaded
