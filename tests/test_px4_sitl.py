"""PX4 flying the SITL: its helicopter outputs read back as the model's four inputs, its throttle as
the rotor governor's setpoint, its simulator module not fed re-sent frames, and the shipped airframe.

Oracles: PX4's own rules, written out here from its sources (not from heli_sitl.inputmap):
``ActuatorEffectivenessHelicopter::updateSetpoint`` (servo_i = collective + pitch cos(a_i) L_i -
roll sin(a_i) L_i + trim_i, then ``getLinearServoOutput`` = asin(sin(theta_max) s) / theta_max when
``CA_MAX_SVO_THROW`` > 0; tail = yaw + |collective - CA_HELI_YAW_CP_O| CA_HELI_YAW_CP_S + throttle
CA_HELI_YAW_TH_S; actuator order main motor, tail, plate servos), the output functions
(``PWM_MAIN_FUNCn``: Motor m is 100 + m, Servo s is 200 + s; ``PWM_MAIN_REV`` negates a servo) and
``PWMSim::updateOutputs`` (motors sent in [0, 1], servos in [-1, 1]). The deltas a PX4 command
must give follow the shipped map's stated signs (delta_lat = roll, delta_lon = pitch, delta_col =
-collective, delta_ped = -tail). The airframe's collective curve is checked with the model's own
10-loop thrust recursion, and its GPS delay with the SITL's sensor configuration.
"""

from __future__ import annotations

import math
import re

import numpy as np
import pytest

from heli_sitl.harness.client import SimClient
from heli_sitl.harness.launch import start_sitl
from heli_sitl.logs.csv import read_csv
from heli_sitl.mavlink.codecs import pack_hil_actuator_controls
from heli_sitl.mavlink.dialect import ARMED, mavlink
from heli_sitl.mavlink.framing import pack

ROLL, PITCH, COL, YAW = 0, 1, 2, 3
PWM_MIN, PWM_MAX = 1000.0, 2000.0


# --- PX4's side, written from its sources -----------------------------------------------------------
def px4_controls(par: dict, col: float, pitch: float, roll: float, yaw: float, thr: float) -> np.ndarray:
    """HIL_ACTUATOR_CONTROLS.controls as PX4's SITL would send them for these commands."""
    sign = -1.0 if par.get("CA_HELI_YAW_CCW", 0) == 1 else 1.0
    tail = (
        yaw * sign
        + abs(col - par.get("CA_HELI_YAW_CP_O", 0.0)) * par.get("CA_HELI_YAW_CP_S", 0.0)
        + thr * par.get("CA_HELI_YAW_TH_S", 0.0)
    )
    theta = math.radians(par.get("CA_MAX_SVO_THROW", 0.0))
    swash = []
    for i in range(int(par.get("CA_SP0_COUNT", 3))):
        a = math.radians(par.get(f"CA_SP0_ANG{i}", (0.0, 140.0, 220.0, 0.0)[i]))
        arm = par.get(f"CA_SP0_ARM_L{i}", 1.0)
        s = col + pitch * math.cos(a) * arm - roll * math.sin(a) * arm + par.get(f"CA_SV_CS{i}_TRIM", 0.0)
        if theta > 0.0:
            s = math.asin(math.sin(theta) * min(1.0, max(-1.0, s))) / theta
        swash.append(s)
    if int(par["CA_AIRFRAME"]) == 11:  # tail servo
        motors, servos = [thr], [tail, *swash]
    else:  # tail ESC
        motors, servos = [thr, tail], swash
    out = np.zeros(16)
    for i in range(16):
        f = int(par.get(f"PWM_MAIN_FUNC{i + 1}", 0))
        rev = (int(par.get("PWM_MAIN_REV", 0)) >> i) & 1
        if 101 <= f < 101 + len(motors):
            v = min(1.0, max(0.0, motors[f - 101]))
            pwm = PWM_MIN + v * (PWM_MAX - PWM_MIN)
            out[i] = (pwm - PWM_MIN) / (PWM_MAX - PWM_MIN)
        elif 201 <= f < 201 + len(servos):
            v = min(1.0, max(-1.0, servos[f - 201]))
            v = -v if rev else v
            pwm = (PWM_MAX + PWM_MIN) / 2 + v * (PWM_MAX - PWM_MIN) / 2
            out[i] = (pwm - (PWM_MAX + PWM_MIN) / 2) / ((PWM_MAX - PWM_MIN) / 2)
    return out


def _script(par: dict) -> str:
    return "#!/bin/sh\n. ${R}etc/init.d/rc.heli_defaults\n" + "".join(
        f"param set-default {k} {v}\n" for k, v in par.items()
    )


def _qgc(par: dict) -> str:
    head = "# Onboard parameters for Vehicle 1\n#\n# Vehicle-Id Component-Id Name Value Type\n"
    return head + "".join(f"1\t1\t{k}\t{v}\t9\n" for k, v in par.items())


# H3-140 on PX4's default angles (0, 140, 220 deg: left unset), a tail ESC with collective
# feed-forward, read through a map of the user's: the tail motor's 0..1 centred on 0.5
H3_140 = {
    "CA_AIRFRAME": 10, "PWM_MAIN_FUNC1": 101, "PWM_MAIN_FUNC2": 102, "PWM_MAIN_FUNC3": 201,
    "PWM_MAIN_FUNC4": 202, "PWM_MAIN_FUNC5": 203, "CA_HELI_YAW_CP_S": 0.3, "CA_HELI_YAW_CP_O": -0.2,
}  # fmt: skip
TAIL_ESC_MAP = """[inputs]
name = "px4-tail-esc"
swashplate = { geometry = "log" }
delta_lat = { source = "swashplate.roll" }
delta_lon = { source = "swashplate.pitch" }
delta_col = { source = "swashplate.collective", sign = -1 }
delta_ped = { source = "tail", sign = -1, gain = 2.0, offset = 0.5 }
rotor = { source = "actuator_motors.control[0]", mode = "governor" }
"""
# four servos, unequal arms, trims, linearised servos, outputs in another order, one reversed
H4 = {
    "CA_AIRFRAME": 11, "CA_SP0_COUNT": 4, "CA_SP0_ANG0": 45, "CA_SP0_ANG1": 135, "CA_SP0_ANG2": 225,
    "CA_SP0_ANG3": 315, "CA_SP0_ARM_L0": 1.0, "CA_SP0_ARM_L1": 0.9, "CA_SP0_ARM_L2": 1.1,
    "CA_SP0_ARM_L3": 1.0, "CA_SV_CS0_TRIM": 0.05, "CA_SV_CS1_TRIM": -0.03, "CA_SV_CS2_TRIM": 0.02,
    "CA_SV_CS3_TRIM": 0.0, "CA_MAX_SVO_THROW": 25.0, "PWM_MAIN_FUNC1": 203, "PWM_MAIN_FUNC2": 101,
    "PWM_MAIN_FUNC3": 201, "PWM_MAIN_FUNC4": 202, "PWM_MAIN_FUNC5": 205, "PWM_MAIN_FUNC6": 204,
    "PWM_MAIN_REV": 8,
}  # fmt: skip

RNG = np.random.default_rng(18)
COMMANDS = np.column_stack(
    [
        RNG.uniform(-0.3, 0.4, 8),
        RNG.uniform(-0.3, 0.3, 8),
        RNG.uniform(-0.3, 0.3, 8),
        RNG.uniform(-0.5, 0.5, 8),
    ]
)  # collective, pitch, roll, yaw


def _shipped_params() -> dict:
    from heli_sitl.px4 import AIRFRAME

    out = {}
    for line in AIRFRAME.read_text().splitlines():
        w = line.split()
        if len(w) >= 4 and w[0] == "param" and w[1] in ("set", "set-default"):
            out[w[2]] = float(w[3])
    return out


def _expected_tail(par: dict, tail: float) -> float:
    return -2.0 * (tail - 0.5) if int(par["CA_AIRFRAME"]) == 10 else -tail


def _px4_heartbeat(c: SimClient) -> bytes:
    """The HEARTBEAT PX4's simulator module sends when it starts (``SimulatorMavlink::send_heartbeat``:
    type 0, autopilot 12 = MAV_AUTOPILOT_PX4)."""
    return pack(c.mav, c.mav.heartbeat_encode(0, mavlink.MAV_AUTOPILOT_PX4, 0, 0, 0))


CASES = ["H3-120 (shipped airframe)", "H3-140 tail ESC (script)", "H4 (QGC .params)"]


@pytest.mark.parametrize("case", CASES)
def test_px4_mixed_outputs_reach_the_model_as_the_commanded_deltas(tmp_path, case):
    csv = tmp_path / "truth.csv"
    args = ["--speed", "max", "--no-zenoh", "--no-freewheel", "--csv", str(csv)]
    if case.startswith("H3-120"):
        par = _shipped_params()
        args += ["--inputs", "px4-helicopter-servos"]  # the airframe by default
    elif case.startswith("H3-140"):
        par = H3_140
        (tmp_path / "airframe").write_text(_script(par))
        (tmp_path / "map.toml").write_text(TAIL_ESC_MAP)
        args += ["--inputs", str(tmp_path / "map.toml"), "--px4-params", str(tmp_path / "airframe")]
    else:
        par = H4
        (tmp_path / "vehicle.params").write_text(_qgc(par))
        args += ["--inputs", "px4-helicopter-servos", "--px4-params", str(tmp_path / "vehicle.params")]
    p = start_sitl(*args)
    try:
        c = SimClient(port=p.port)
        c.sock.sendall(_px4_heartbeat(c))  # as PX4's simulator module starts: no frame re-sent to it
        _, hs = c.frame()
        expected = []
        for col, pitch, roll, yaw in COMMANDS:
            if int(par["CA_AIRFRAME"]) == 10:
                yaw = 0.35 + 0.5 * yaw  # a tail motor runs in 0..1
            ctl = px4_controls(par, col, pitch, roll, yaw, 0.0)
            tail = yaw + abs(col - par.get("CA_HELI_YAW_CP_O", 0.0)) * par.get("CA_HELI_YAW_CP_S", 0.0)
            expected.append((roll, pitch, -col, _expected_tail(par, tail)))
            for _ in range(2):
                c.sock.sendall(pack_hil_actuator_controls(c.mav, hs.time_usec, ctl, ARMED | 1, 1))
                _, hs = c.frame()
        c.close()
        s = p.stop()
    finally:
        p.kill()
    assert s["clamped"] == 0 and s["nonfinite"] == 0
    # the inputs the model held, frame by frame: each command's deltas in turn (each held for two
    # frames, so count changes, not rows)
    u = read_csv(csv).inputs
    held = u[np.r_[True, np.any(np.diff(u, axis=0) != 0.0, axis=1)]]
    got = held[1:] if not held[0].any() else held  # centred before the first answer
    assert np.allclose(got, np.array(expected), atol=2e-5), np.abs(got - np.array(expected)).max()


def test_throttle_spool_up_is_the_rotor_run_up_and_px4_gets_no_resent_frames():
    par = _shipped_params()
    nominal_rpm = 193.73 * 30 / math.pi
    spool = par["COM_SPOOLUP_TIME"]
    p = start_sitl("--speed", "max", "--no-zenoh", "--no-freewheel", "--inputs", "px4-helicopter-servos")
    try:
        c = SimClient(port=p.port)
        c.sock.sendall(_px4_heartbeat(c))
        _, hs = c.frame()
        # PX4's ThrottleSpoolupProgress: throttle = curve (1) x time since arming / COM_SPOOLUP_TIME,
        # collective at the curve's zero-thrust point: the helicopter stays on the ground
        col0 = par["CA_HELI_PITCH_C0"]
        t_arm = hs.time_usec
        rpm = []
        for _ in range(round((spool + 1.0) / 0.004)):
            thr = min(1.0, (hs.time_usec - t_arm) * 1e-6 / spool)
            ctl = px4_controls(par, col0, 0.0, 0.0, 0.0, thr)
            c.sock.sendall(pack_hil_actuator_controls(c.mav, hs.time_usec, ctl, ARMED | 1, 1))
            others, hs = c.frame()
            rpm += [(hs.time_usec, m.frequency) for m in others if m.get_type() == "RAW_RPM"]
        # the rotor follows the ramp (slower than its own 8 s run-up) one frame behind
        for t, r in rpm:
            want = nominal_rpm * min(1.0, max(0.0, (t - t_arm - 4000) * 1e-6 / spool))
            assert r == pytest.approx(want, abs=0.001 * nominal_rpm)
        # spooled up when PX4 says so (its throttle at 1 after COM_SPOOLUP_TIME), not seconds later
        at_spool = [r for t, r in rpm if (t - t_arm) * 1e-6 >= spool + 0.01]
        assert at_spool and min(at_spool) == pytest.approx(nominal_rpm, rel=1e-6)
        # PX4 silent for 0.7 s: the pending frame is not sent again (it would be a zero-dt IMU sample)
        c.sock.settimeout(0.7)
        with pytest.raises(TimeoutError):
            c.frame()
        c.sock.settimeout(10)
        c.sock.sendall(pack_hil_actuator_controls(c.mav, hs.time_usec, ctl, ARMED | 1, 1))
        _, hs2 = c.frame()
        assert hs2.time_usec == hs.time_usec + 4000
        # disarmed (PX4 zeroes its outputs): the rotor spools down at its own rate (12 s to stop)
        t_disarm = hs2.time_usec
        for _ in range(250):
            c.sock.sendall(pack_hil_actuator_controls(c.mav, hs2.time_usec, np.zeros(16), 1, 1))
            others, hs2 = c.frame()
            rpm += [(hs2.time_usec, m.frequency) for m in others if m.get_type() == "RAW_RPM"]
        down = [(t, r) for t, r in rpm if t > t_disarm]
        assert len(down) >= 9
        for t, r in down:
            assert r == pytest.approx(
                nominal_rpm * (1 - (t - t_disarm) * 1e-6 / 12.0), abs=0.001 * nominal_rpm
            )
        c.close()
        s = p.stop()
    finally:
        p.kill()
    assert s["resends"] == 0 and s["resends_withheld"] >= 3


def test_the_shipped_airframe_sets_what_the_input_map_assumes():
    from heli_sitl import inputmap as im
    from heli_sitl.model import main_rotor
    from heli_sitl.model.params import load_vehicle
    from heli_sitl.px4 import airframe
    from heli_sitl.sim.rotor import RotorConfig
    from heli_sitl.sim.sensors import GpsConfig

    par = _shipped_params()
    v = load_vehicle()
    # the file is what the generator writes for the bundled vehicle (not stale)
    from heli_sitl.px4 import AIRFRAME

    assert AIRFRAME.read_text() == airframe.render(airframe.derive(v))
    # helicopter with a tail servo; outputs: main motor, tail servo, three plate servos
    assert par["CA_AIRFRAME"] == 11 and par["CA_SP0_COUNT"] == 3
    assert [par[f"PWM_MAIN_FUNC{i}"] for i in range(1, 6)] == [101, 201, 202, 203, 204]
    chans = im.px4_output_channels(par)
    assert chans == {
        "actuator_motors.control[0]": 0, "actuator_servos.control[0]": 1, "actuator_servos.control[1]": 2,
        "actuator_servos.control[2]": 3, "actuator_servos.control[3]": 4,
    }  # fmt: skip
    # H3-120: servos 120 deg apart, unit arms, no trims, no linearisation
    angles = sorted(par[f"CA_SP0_ANG{i}"] for i in range(3))
    assert np.allclose(np.diff(angles), 120.0)
    assert all(par[f"CA_SP0_ARM_L{i}"] == 1.0 and par[f"CA_SV_CS{i}_TRIM"] == 0.0 for i in range(3))
    assert par["CA_MAX_SVO_THROW"] == 0.0
    # the collective curve: thrust setpoint x proportional to the rotor's thrust at standstill, the
    # hover trim's thrust at MPC_THR_HOVER; checked with the model's inflow recursion (Eqs 9-13)
    # iterated to its fixed point. Zero thrust (x = 0) is zero blade pitch (Eqs 9, 13, 14)
    T_hover = airframe.hover_thrust(v)
    assert T_hover == pytest.approx(v["m"] * v["g"], rel=0.03)
    assert main_rotor.theta_col(-par["CA_HELI_PITCH_C0"], v["K_col"], v["theta_col_0"]) == pytest.approx(
        0, abs=1e-4
    )
    for i in range(1, 5):
        theta = main_rotor.theta_col(-par[f"CA_HELI_PITCH_C{i}"], v["K_col"], v["theta_col_0"])
        pre = main_rotor.inflow_setup(
            0.0, 0.0, 0.0, 0.0, 0.0, theta, v["Omega_mr"], v["R_mr"], v["C_la_mr"], v["b_mr"], v["c_mr"],
            v["rho"], 1.0,
        )  # fmt: skip
        v_i = v["v_i_mr_0"]
        for _ in range(200):
            v_i = main_rotor.inflow_step(v_i, *pre)
        T = pre[0] * (pre[1] - v_i)  # Eq 9
        assert T == pytest.approx(T_hover * (i / 4) / par["MPC_THR_HOVER"], rel=0.002)
    assert -par["CA_HELI_PITCH_C2"] == pytest.approx(-0.1747, abs=5e-4)  # hover delta_col (trim)
    # the throttle curve holds the governor at nominal; PX4's ramp is slower than the rotor's run-up
    assert all(par[f"CA_HELI_THR_C{i}"] == 1.0 for i in range(5))
    assert par["COM_SPOOLUP_TIME"] >= RotorConfig().run_up_s
    # EKF2's GPS delay is the SITL's GPS latency
    assert par["EKF2_GPS_DELAY"] == pytest.approx(GpsConfig().latency_s * 1000.0)
    assert "param set EKF2_GPS_DELAY" in AIRFRAME.read_text()  # set: px4-rc.simulator's default follows


def test_bad_px4_parameters_are_one_clear_error(tmp_path):
    import subprocess
    import sys

    from heli_sitl.cli import CliError
    from heli_sitl.commands.sim_commands import _inputs

    missing = ["--inputs", "px4-helicopter-servos", "--px4-params", str(tmp_path / "none")]
    r = subprocess.run(
        [sys.executable, "-m", "heli_sitl", "sim", "--no-zenoh", *missing],
        capture_output=True,
        text=True,
        timeout=60,
    )
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 2 and len(lines) == 1 and "no such PX4 parameter file" in lines[0], r.stderr
    # the same reading in process: an output the map needs that no PWM_MAIN_FUNCn places, a file
    # with no parameters, parameters without a PX4 map
    no_tail = tmp_path / "no_tail"
    no_tail.write_text(_script({k: v for k, v in _shipped_params().items() if k != "PWM_MAIN_FUNC2"}))
    empty = tmp_path / "empty.params"
    empty.write_text("# nothing\n")
    cases = [
        ("px4-helicopter-servos", no_tail, "'tail' (actuator_servos.control[0]): no PWM_MAIN_FUNCn output"),
        ("px4-helicopter-servos", empty, "no PX4 parameters"),
        (None, no_tail, "--px4-params needs --inputs"),
    ]
    for name, params, message in cases:
        with pytest.raises(CliError, match=re.escape(message)):
            _inputs(name, str(params))
    # the bundled autopilot's --mixer reads the same map and parameters, with the same errors
    from autopilot.__main__ import _mixer, parse_args

    for argv, message in (
        (["--mixer", "px4-helicopter-servos", "--px4-params", str(no_tail)], "no PWM_MAIN_FUNCn output"),
        (["--mixer", "no-such-map"], "--mixer no-such-map: "),
        (["--px4-params", str(no_tail)], "--px4-params needs --mixer"),
    ):
        with pytest.raises(ValueError, match=re.escape(message)):
            _mixer(parse_args(argv))


@pytest.mark.parametrize("case", CASES)
def test_the_map_mixed_forward_is_px4s_mixing(tmp_path, case):
    """The map's forward direction (what the bundled autopilot's --mixer sends) is PX4's own mixing
    for the same commands, and the SITL's reading of it gives the commands back."""
    from heli_sitl import inputmap as im
    from heli_sitl import px4

    if case.startswith("H3-120"):
        par, name, path = _shipped_params(), "px4-helicopter-servos", None
    elif case.startswith("H3-140"):
        par, name, path = H3_140, str(tmp_path / "map.toml"), tmp_path / "airframe"
        (tmp_path / "map.toml").write_text(TAIL_ESC_MAP)
        path.write_text(_script(par))
    else:
        par, name, path = H4, "px4-helicopter-servos", tmp_path / "vehicle.params"
        path.write_text(_qgc(par))
    imap, channel_of = px4.live_map(name, path)
    prog = imap.program(channel_of)
    for col, pitch, roll, yaw in COMMANDS:
        if int(par["CA_AIRFRAME"]) == 10:
            yaw = 0.35 + 0.5 * yaw
        ctl = px4_controls(par, col, pitch, roll, yaw, 0.8)
        tail = yaw + abs(col - par.get("CA_HELI_YAW_CP_O", 0.0)) * par.get("CA_HELI_YAW_CP_S", 0.0)
        deltas = (roll, pitch, -col, _expected_tail(par, tail))
        assert np.allclose(imap.outputs(deltas, 0.8, channel_of), ctl, atol=1e-12)
        back = np.zeros(4)
        im.program_deltas(ctl, prog, back)
        assert np.allclose(back, deltas, atol=1e-12) and im.program_rotor(ctl, prog) == pytest.approx(0.8)


def test_the_bundled_autopilot_flies_the_same_mission_through_px4s_outputs():
    """``fly --inputs px4-helicopter-servos``: the autopilot mixes its outputs as PX4 would for the
    shipped airframe (--mixer), the SITL inverts them; takeoff_land (rotor run-up, lift-off, climb,
    landing) meets its expectations and baseline and flies as with the direct outputs. The outputs
    cross the link as float32 servo values, so the two flights agree closely, not to the bit."""
    import json
    import subprocess
    import sys
    from pathlib import Path

    root = Path(__file__).resolve().parent.parent
    plan = root / "missions" / "takeoff_land.plan"

    def fly(*extra: str) -> dict:
        r = subprocess.run(
            [sys.executable, "-m", "heli_sitl", "fly", str(plan), "--json", *extra],
            capture_output=True, text=True, timeout=600, cwd=root,
        )  # fmt: skip
        assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
        return json.loads(r.stdout)

    mixed = fly("--inputs", "px4-helicopter-servos")
    direct = fly("--no-baseline")
    assert mixed["failures"] == []  # the mission's expectations and its committed baseline
    assert mixed["sitl"]["clamped"] == 0 and mixed["sitl"]["nonfinite"] == 0
    assert mixed["sitl"]["lockstep_steps"] == pytest.approx(direct["sitl"]["lockstep_steps"], abs=5)
    events = [(e["name"], e["t"]) for e in mixed["events"]]
    assert [n for n, _ in events] == [e["name"] for e in direct["events"]]
    assert [t for _, t in events] == pytest.approx([e["t"] for e in direct["events"]], abs=0.02)
    assert mixed["touchdown_speed_ms"] == pytest.approx(direct["touchdown_speed_ms"], abs=0.005)
    assert mixed["land_error_m"] == pytest.approx(direct["land_error_m"], abs=0.005)
    for k in ("est_attitude_rms_deg", "est_position_rms_m"):
        assert mixed[k] == pytest.approx(direct[k], rel=0.01), k
