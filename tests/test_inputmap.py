"""The input map: swashplate inversion against independently written forward mixings, the channels'
sign, gain, offset and curve, the [inputs] table's validation, and the shipped maps' signs against
the model's own response.

Oracles: PX4's mixing as ActuatorEffectivenessHelicopter::updateSetpoint writes it
(servo_i = collective + pitch cos(a_i) L_i - roll sin(a_i) L_i + trim_i) and ArduPilot's
AP_MotorsHeli_Swash (roll factor 0.45 scale cos(a + 90 - phase), pitch factor 0.45 scale
cos(a - phase), output 2 (...) - 1, PWM 1500 + 500 x about the trim), both written out here;
the signs of the linearized HeLion model's input derivatives.
"""

from __future__ import annotations

import math
import time

import numpy as np
import pytest

from heli_sitl import inputmap as im
from heli_sitl.model import state as S
from heli_sitl.model.linearize import linearize
from heli_sitl.model.params import VehicleError, vehicle_from_dict

RNG = np.random.default_rng(7)
N = 400
COL, PITCH, ROLL, YAW = (RNG.uniform(-0.6, 0.6, N) for _ in range(4))


def px4_forward(angles_deg, arms, trims, col, pitch, roll):
    """PX4's helicopter mixing, one column per servo."""
    return np.column_stack(
        [
            col + pitch * math.cos(math.radians(a)) * L - roll * math.sin(math.radians(a)) * L + tr
            for a, L, tr in zip(angles_deg, arms, trims, strict=True)
        ]
    )


# ArduPilot's tables (AP_MotorsHeli_Swash::calculate_roll_pitch_collective_factors): (angle, scale, col)
AP_TABLES = {
    "H3-120": [(-60, 1.0, 1.0), (60, 1.0, 1.0), (180, 1.0, 1.0)],
    "H3-140": [(-45, math.sqrt(2), 1.0), (45, math.sqrt(2), 1.0), (180, 1.0, 1.0)],
    "H4-90": [(-90, 1.0, 1.0), (90, 1.0, 1.0), (180, 1.0, 1.0), (0, 1.0, 1.0)],
    "H4-45": [(-45, 1.0, 1.0), (45, 1.0, 1.0), (-135, 1.0, 1.0), (135, 1.0, 1.0)],
}


def ardupilot_pwm(kind, roll, pitch, col01, phase=0.0, trims=None, reversed_=None):
    """ArduPilot's swashplate servo PWM for roll, pitch in [-1, 1] and collective in [0, 1]."""
    if kind == "H1":  # raw: servo 1 roll, servo 2 pitch (each + 0.5), servo 3 collective
        rows = [
            (
                0.45 * math.cos(math.radians(-90 + 90 - phase)),
                0.45 * math.cos(math.radians(-90 - phase)),
                0.0,
                0.5,
            ),
            (
                0.45 * math.cos(math.radians(0 + 90 - phase)),
                0.45 * math.cos(math.radians(0 - phase)),
                0.0,
                0.5,
            ),
            (0.0, 0.0, 1.0, 0.0),
        ]
    else:
        rows = [
            (
                0.45 * s * math.cos(math.radians(a + 90 - phase)),
                0.45 * s * math.cos(math.radians(a - phase)),
                c,
                0.0,
            )
            for a, s, c in AP_TABLES[kind]
        ]
    out = []
    for i, (rf, pf, cf, add) in enumerate(rows):
        x = 2.0 * (rf * roll + pf * pitch + cf * col01 + add) - 1.0
        pwm = 1500 + 500 * x
        trim = trims[i] if trims else 1500
        rev = reversed_[i] if reversed_ else False
        out.append(1500 - pwm + trim if rev else pwm - 1500 + trim)  # SRV_Channel::set_output_pwm_trimmed
    return np.column_stack(out)


def _swash_map(sp: im.Swashplate) -> im.InputMap:
    return im.InputMap(
        (
            im.Channel("swashplate.roll"),
            im.Channel("swashplate.pitch"),
            im.Channel("swashplate.collective"),
            im.Channel("yaw"),
        ),
        sp,
    )


def _apply(m: im.InputMap, servos: np.ndarray, names: list[str]) -> np.ndarray:
    src = {n: servos[:, i] for i, n in enumerate(names)}
    src["yaw"] = YAW
    return m.apply_sources(src)


@pytest.mark.parametrize(
    "angles,arms,trims",
    [
        ((0.0, 140.0, 220.0), (1.0, 1.0, 1.0), (0.0, 0.0, 0.0)),  # PX4's default H3-140
        ((-60.0, 60.0, 180.0), (1.0, 1.0, 1.0), (0.03, -0.02, 0.01)),  # H3-120 with trims
        ((-90.0, 90.0, 180.0, 0.0), (0.8, 0.8, 1.1, 1.1), (0.0, 0.01, 0.0, -0.02)),  # four servos
        ((-45.0, 45.0, -135.0, 135.0), (1.0, 1.0, 1.0, 1.0), (0.0, 0.0, 0.0, 0.0)),
    ],
)
def test_px4_swashplate_inverse_recovers_collective_pitch_roll(angles, arms, trims):
    params = {"CA_SP0_COUNT": len(angles), "CA_AIRFRAME": 10}
    for i, (a, L, t) in enumerate(zip(angles, arms, trims, strict=True)):
        params |= {f"CA_SP0_ANG{i}": a, f"CA_SP0_ARM_L{i}": L, f"CA_SV_CS{i}_TRIM": t}
    sp = im.swashplate_px4(params)
    assert [s.source for s in sp.servos] == [f"actuator_servos.control[{i}]" for i in range(len(angles))]
    servos = px4_forward(angles, arms, trims, COL, PITCH, ROLL)
    D = _apply(_swash_map(sp), servos, [s.source for s in sp.servos])
    np.testing.assert_allclose(D, np.column_stack([ROLL, PITCH, COL, YAW]), atol=1e-12)
    # the tail servo first (CA_AIRFRAME 11): the plate's servos are 1..n
    assert im.swashplate_px4({**params, "CA_AIRFRAME": 11}).servos[0].source == "actuator_servos.control[1]"


def test_four_servo_least_squares_averages_noise_and_its_residual_finds_a_reversed_servo():
    angles, arms, trims = (-90.0, 90.0, 180.0, 0.0), (1.0,) * 4, (0.0,) * 4
    servos = px4_forward(angles, arms, trims, COL, PITCH, ROLL)
    noisy = servos + RNG.normal(0, 0.01, servos.shape)
    sp = im.Swashplate(tuple(im.Servo(f"s{i}", a) for i, a in enumerate(angles)))
    m = _swash_map(sp)
    D = _apply(m, noisy, [f"s{i}" for i in range(4)])
    # collective from four servos: noise / 2; roll and pitch from two: noise / sqrt(2)
    assert np.std(D[:, 2] - COL) == pytest.approx(0.005, rel=0.15)
    assert np.std(D[:, 0] - ROLL) == pytest.approx(0.01 / math.sqrt(2), rel=0.15)
    src = {f"s{i}": servos[:, i] for i in range(4)}
    assert np.max(np.abs(m.servo_residual(src))) < 1e-12
    src["s2"] = -servos[:, 2]  # one servo reversed: the geometry no longer explains the servos
    assert np.sqrt(np.mean(m.servo_residual(src) ** 2)) > 0.1


@pytest.mark.parametrize("kind", ["H3-120", "H3-140", "H1", "H4-90", "H4-45"])
@pytest.mark.parametrize("phase", [0.0, 12.0])
def test_ardupilot_swashplate_types_inverted_from_pwm(kind, phase):
    n = 4 if kind.startswith("H4") else 3
    trims = [1500 + 10 * i for i in range(n)]
    rev = [i == 1 for i in range(n)]
    roll, pitch, col01 = ROLL / 0.6, PITCH / 0.6 * 0.9, 0.5 + COL / 1.3
    pwm = ardupilot_pwm(kind, roll, pitch, col01, phase, trims, rev)
    names = [f"RCOU.C{i + 1}" for i in range(n)]
    sp = im.swashplate_of_type(kind, names, phase, reversed=rev, pwm_center=trims)
    D = _apply(_swash_map(sp), pwm, names)
    # the plate's collective in -1..1 is 2 x - 1 of ArduPilot's 0..1 collective
    np.testing.assert_allclose(D, np.column_stack([roll, pitch, 2 * col01 - 1, YAW]), atol=1e-9)
    # from the log's parameters, the same
    params = {
        "H_SW_TYPE": {"H1": 1, "H3-140": 2, "H3-120": 3, "H4-90": 4, "H4-45": 5}[kind],
        "H_SW_PHANG": phase,
    }
    for i in range(n):
        params |= {
            f"SERVO{i + 5}_FUNCTION": 33 + i,
            f"SERVO{i + 5}_TRIM": trims[i],
            f"SERVO{i + 5}_REVERSED": int(rev[i]),
        }
    sp2 = im.swashplate_ardupilot(params)
    assert [s.source for s in sp2.servos] == [f"RCOU.C{i + 5}" for i in range(n)]
    D2 = _apply(_swash_map(sp2), pwm, [f"RCOU.C{i + 5}" for i in range(n)])
    np.testing.assert_allclose(D2, D, atol=1e-9)


def test_ardupilot_reversed_collective_direction():
    roll, pitch, col01 = ROLL, PITCH, 0.5 + COL / 2
    pwm = ardupilot_pwm("H3-120", roll, pitch, 1.0 - col01)  # H_SW_COL_DIR 1: collective = 1 - collective
    sp = im.swashplate_ardupilot({"H_SW_TYPE": 3, "H_SW_COL_DIR": 1})
    D = _apply(_swash_map(sp), pwm, ["RCOU.C1", "RCOU.C2", "RCOU.C3"])
    np.testing.assert_allclose(D[:, 2], 2 * col01 - 1, atol=1e-9)


def test_channels_sign_gain_offset_curve_and_the_frame_path_agree_with_the_vectorised_one():
    curve = (-0.5, -0.2, 0.05, 0.35, 0.8)
    m = im.from_dict(
        {
            "delta_lat": {"source": "a", "gain": 0.5},
            "delta_lon": {"source": "b", "sign": -1, "offset": 0.1},
            "delta_col": {"source": "thrust", "sign": -1, "curve": list(curve)},
            "delta_ped": "c",
        }
    )
    a, b, c, thrust = (
        RNG.uniform(-1, 1, N),
        RNG.uniform(-1, 1, N),
        RNG.uniform(-1, 1, N),
        RNG.uniform(0, 1, N),
    )
    D = m.apply_sources({"a": a, "b": b, "c": c, "thrust": thrust})
    # PX4's interpolateN: equally spaced points over [0, 1]
    seg = np.minimum((thrust * 4).astype(int), 3)
    frac = thrust * 4 - seg
    coll = np.array(curve)[seg] * (1 - frac) + np.array(curve)[seg + 1] * frac
    np.testing.assert_allclose(D, np.column_stack([0.5 * a, -(b - 0.1), -coll, c]), atol=1e-12)
    vals = {"a": a, "b": b, "c": c, "thrust": thrust}
    for k in (0, 17, 399):
        frame = m.apply_frame([float(vals[s][k]) for s in m.sources])
        np.testing.assert_allclose(frame, D[k], atol=1e-12)


def test_one_frame_is_cheap():
    """A SITL frame through a swashplate map: a few microseconds in plain Python (measured here
    only to keep it from becoming a numpy call per frame; figures belong in bench/)."""
    sp = im.swashplate_px4({"CA_SP0_COUNT": 3, "CA_SP0_ANG0": 0, "CA_SP0_ANG1": 140, "CA_SP0_ANG2": 220,
                            "CA_SP0_ARM_L0": 1, "CA_SP0_ARM_L1": 1, "CA_SP0_ARM_L2": 1})  # fmt: skip
    m = _swash_map(sp)
    vals = [0.1, 0.2, -0.1, 0.05][: len(m.sources)]
    m.apply_frame(vals)
    t0 = time.process_time()
    for _ in range(2000):
        m.apply_frame(vals)
    per_frame = (time.process_time() - t0) / 2000
    assert per_frame < 200e-6  # far below a 4 ms frame even on a loaded machine


def _table(**changes):
    base = {"delta_lat": "a", "delta_lon": "b", "delta_col": "c", "delta_ped": "d"}
    return {k: v for k, v in {**base, **changes}.items() if v is not None}


H3 = {"type": "H3-120", "sources": ["x", "y", "z"]}
SAME_ANGLE = [{"source": n, "angle_deg": 0} for n in "xyz"]


@pytest.mark.parametrize(
    "table,message",
    [
        (_table(delta_ped=None), r"missing channel\(s\) delta_ped"),
        (_table(delta_lat={"source": "a", "sign": 2}), "'sign' must be 1 or -1"),
        (_table(delta_lat={"source": "a", "gain": -1}), "'gain' must be positive"),
        (_table(delta_lat={"source": "a", "scale": 1}), r"unknown key\(s\) \['scale'\]"),
        (_table(delta_lat="swashplate.roll"), "needs a \\[swashplate\\] table"),
        (_table(delta_lat="swashplate.yaw", swashplate=H3), "the swashplate's axes are"),
        (_table(swashplate={**H3, "type": "H3-90"}), "'type' must be one of"),
        (_table(swashplate={**H3, "sources": ["x", "y"]}), "must list the 3 servos"),
        (_table(swashplate={"servos": SAME_ANGLE}), "do not determine collective, pitch and roll"),
        (_table(swashplate={**H3, "pwm": [2000, 1000]}), "must be increasing"),
    ],
)
def test_bad_tables_are_one_clear_error(table, message):
    with pytest.raises(im.InputMapError, match=message):
        im.from_dict(table)


def test_the_vehicle_file_inputs_table_is_validated_with_the_vehicle(helion):
    import tomllib

    from heli_sitl.model.params import DEFAULT_VEHICLE

    doc = tomllib.loads(DEFAULT_VEHICLE.read_text())
    doc["inputs"] = {
        "delta_lat": "RATE.ROut",
        "delta_lon": "RATE.POut",
        "delta_col": "CTUN.ThO",
        "delta_ped": "RATE.YOut",
    }
    v = vehicle_from_dict(doc, "v.toml")
    assert v.inputs.channels[0].source == "RATE.ROut"
    assert v.with_values(m=9.0).inputs is v.inputs
    doc["inputs"]["delta_ped"] = {"source": "RATE.YOut", "sign": 0}
    with pytest.raises(VehicleError, match=r"v.toml: \[inputs\].delta_ped: 'sign' must be 1 or -1"):
        vehicle_from_dict(doc, "v.toml")
    assert load_vehicle_default_has_no_inputs(helion)


def load_vehicle_default_has_no_inputs(helion) -> bool:
    return helion.inputs is None


def test_shipped_maps_load_and_their_signs_follow_the_model(helion, hover_trim):
    """PX4 and ArduPilot: positive roll, pitch, yaw and thrust command right roll, nose up, nose right
    and more lift. The shipped maps must turn each into the delta that does the same in HeLion."""
    maps = im.shipped()
    assert {
        "px4-helicopter",
        "px4-helicopter-servos",
        "ardupilot-tradheli",
        "ardupilot-tradheli-servos",
    } <= set(maps)
    for name in maps:
        assert im.load(name).name == name
    lin = linearize(hover_trim, helion.p)
    AB = lin.A @ lin.B  # the rates' first response to each input (the cyclic acts through the flapping)
    p, q, r, w = (S.STATE_NAMES.index(n) for n in ("p", "q", "r", "w"))
    px4 = im.load("px4-helicopter").with_curves((-1.0, 1.0))

    def step(m, names, ups, mids):
        a = m.apply_sources({n: np.array([u]) for n, u in zip(names, ups, strict=True)})[0]
        return a - m.apply_sources({n: np.array([u]) for n, u in zip(names, mids, strict=True)})[0]

    names = ("setpoint.roll", "setpoint.pitch", "setpoint.yaw", "setpoint.thrust")
    d = step(px4, names, (0.1, 0.1, 0.1, 0.6), (0.0, 0.0, 0.0, 0.5))
    assert AB[p, 0] * d[0] > 0  # roll right
    assert AB[q, 1] * d[1] > 0  # nose up
    assert lin.B[w, 2] * d[2] < 0  # more lift: w (down) decreases
    assert lin.B[r, 3] * d[3] > 0  # nose right
    ap = im.load("ardupilot-tradheli")
    d2 = step(
        ap, ("RATE.ROut", "RATE.POut", "RATE.YOut", "CTUN.ThO"), (0.1, 0.1, 0.1, 0.6), (0.0, 0.0, 0.0, 0.5)
    )
    assert np.all(np.sign(d2) == np.sign(d))
