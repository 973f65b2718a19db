"""One flight written as a flight controller would have logged it: PX4 ULog and ArduPilot DataFlash.

The flight is the SITL's ground truth (its ``--csv`` at every frame: commands, states, specific
force) and its link log (``--tlog``: the IMU messages the SITL sent, with their noise). The logs
carry what an estimator would give, not the truth: attitude, velocity and position through a
first-order filter, with a transport latency between the sample stamp and the publication stamp,
noise and a slow drift (seeded); rates and specific force from the simulated IMU.

The commands go into each firmware's own terms through independently written forward rules (not
the package's input map): PX4's torque and thrust setpoints (the thrust through the collective
curve ``CA_HELI_PITCH_C*`` inverted), its swashplate servos by PX4's mixing
``s_i = collective + pitch L_i cos(a_i) - roll L_i sin(a_i) + trim_i``
(ActuatorEffectivenessHelicopter::updateSetpoint); ArduPilot's rate-controller outputs, collective
and the H3-120 servos' PWM by AP_MotorsHeli_Swash's mixing.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from _logwriters import DataFlashWriter, ULogWriter

from heli_sitl.logs.csv import read_csv

# PX4 parameters of the logged helicopter (CA_AIRFRAME 11: the tail is servo 0, the swashplate servos 1..3)
PX4_SWASH = {"ang": (0.0, 140.0, 220.0), "arm": (1.0, 1.0, 1.0), "trim": (0.02, -0.03, 0.01)}
PX4_PITCH_CURVE = (-0.5, -0.2, 0.05, 0.35, 0.8)  # collective over thrust 0, 0.25, ..., 1
AP_SERVO_TRIM = (1510.0, 1490.0, 1505.0)
AP_H3_120 = ((-60.0, 1.0), (60.0, 1.0), (180.0, 1.0))  # azimuth, scale (AP_MotorsHeli_Swash)
BOOT_S = 12.5  # the flight controller had been up this long when the flight's first sample came


@dataclass
class Flight:
    """A flight on its own stamps: truth (time, commands, 14 states, specific force) at every SITL
    frame, and the IMU the SITL sent (time, gyro, accelerometer)."""

    t: np.ndarray
    U: np.ndarray
    X: np.ndarray
    A: np.ndarray
    imu_t: np.ndarray
    gyro: np.ndarray
    acc: np.ndarray

    def col(self, name: str) -> np.ndarray:
        from heli_sitl.recording import STATE_COLUMNS

        return self.X[:, STATE_COLUMNS.index(name)]


def flight_from_sitl(truth_csv: Path, tlog: Path) -> Flight:
    rec = read_csv(truth_csv)
    from pymavlink import mavutil

    from heli_sitl.mavlink import dialect  # noqa: F401  (MAVLink 2, the common dialect)

    log = mavutil.mavlink_connection(str(tlog), dialect="common")
    ts, gy, ac = [], [], []
    while True:
        m = log.recv_match(type="HIL_SENSOR")
        if m is None:
            break
        ts.append(m.time_usec * 1e-6)
        gy.append((m.xgyro, m.ygyro, m.zgyro))
        ac.append((m.xacc, m.yacc, m.zacc))
    imu_t = np.array(ts)
    # the CSV's time starts at its first frame; the IMU's at the SITL's clock: the same clock
    return Flight(rec.time, rec.inputs, rec.states, rec.accel, imu_t, np.array(gy), np.array(ac))


def _lowpass(t: np.ndarray, x: np.ndarray, tau: float) -> np.ndarray:
    """First-order filter of time constant ``tau`` along irregular time stamps."""
    y = np.empty_like(x)
    y[0] = x[0]
    a = np.exp(-np.diff(t) / tau)
    for k in range(1, len(t)):
        y[k] = a[k - 1] * y[k - 1] + (1 - a[k - 1]) * x[k]
    return y


def _drift(rng: np.random.Generator, t: np.ndarray, sd: float, tau: float, n: int) -> np.ndarray:
    """A slow, stationary error of rms ``sd`` and correlation time ``tau`` (n columns)."""
    w = rng.standard_normal((len(t), n)) * sd * np.sqrt(2 * np.mean(np.diff(t)) / tau)
    return _lowpass(t, w, tau) * np.sqrt(tau / (2 * np.mean(np.diff(t)))) if tau > 0 else w


def estimate(
    rng: np.random.Generator,
    t: np.ndarray,
    x: np.ndarray,
    t_out: np.ndarray,
    tau: float,
    noise: float,
    drift: float,
    drift_tau: float = 2.0,
) -> np.ndarray:
    """An estimator's output at ``t_out``: the truth filtered (first order, ``tau``), with white
    noise and a slow drift."""
    f = _lowpass(t, x, tau)
    y = np.column_stack([np.interp(t_out, t, c) for c in f.T])
    y += noise * rng.standard_normal(y.shape)
    if drift > 0:
        y += _drift(rng, t_out, drift, drift_tau, y.shape[1])
    return y


def _times(t0: float, t1: float, hz: float, rng: np.random.Generator, jitter: float = 0.1) -> np.ndarray:
    """Publication times at ``hz`` with a jitter of ``jitter`` of the period (a real scheduler)."""
    n = math.floor((t1 - t0) * hz)
    base = t0 + np.arange(n) / hz
    return np.sort(base + rng.uniform(-jitter, jitter, n) / hz)


def quat_from_euler(phi: np.ndarray, theta: np.ndarray, psi: np.ndarray) -> np.ndarray:
    """(n, 4) w x y z, body to NED, 3-2-1 (written out here, independent of the package)."""
    cr, sr = np.cos(phi / 2), np.sin(phi / 2)
    cp, sp = np.cos(theta / 2), np.sin(theta / 2)
    cy, sy = np.cos(psi / 2), np.sin(psi / 2)
    return np.column_stack(
        [
            cr * cp * cy + sr * sp * sy,
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy,
        ]
    )


def ned_velocity(fl: Flight) -> np.ndarray:
    """NED velocity from the truth's body velocity and attitude (R_n_b written out here)."""
    phi, th, psi = fl.col("phi"), fl.col("theta"), fl.col("psi")
    u, v, w = fl.col("u"), fl.col("v"), fl.col("w")
    cf, sf, ct, st, cp, sp = np.cos(phi), np.sin(phi), np.cos(th), np.sin(th), np.cos(psi), np.sin(psi)
    vn = ct * cp * u + (sf * st * cp - cf * sp) * v + (cf * st * cp + sf * sp) * w
    ve = ct * sp * u + (sf * st * sp + cf * cp) * v + (cf * st * sp - sf * cp) * w
    vd = -st * u + sf * ct * v + cf * ct * w
    return np.column_stack([vn, ve, vd])


def landed_mask(fl: Flight) -> np.ndarray:
    """On the ground: within 0.15 m of the start height (what a land detector would say)."""
    h = -(fl.col("z_n") - fl.col("z_n")[0])
    return h < 0.15


@dataclass(frozen=True)
class Rates:
    """Publication rates [Hz]."""

    imu: float = 250.0
    attitude: float = 200.0
    position: float = 50.0
    setpoint: float = 250.0
    estimator: str = "EKF"


def px4_commands(U: np.ndarray) -> dict[str, np.ndarray]:
    """PX4's roll, pitch, yaw torque setpoints, thrust and collective for the deltas (the inverse
    of the shipped px4-helicopter map's rules, written here)."""
    collective = -U[:, 2]
    thrust = np.interp(collective, PX4_PITCH_CURVE, np.linspace(0.0, 1.0, len(PX4_PITCH_CURVE)))
    return {"roll": U[:, 0], "pitch": U[:, 1], "yaw": -U[:, 3], "thrust": thrust, "collective": collective}


def px4_servos(
    collective: np.ndarray, pitch: np.ndarray, roll: np.ndarray, reversed_servo: int | None = None
) -> np.ndarray:
    """PX4's swashplate mixing (ActuatorEffectivenessHelicopter::updateSetpoint)."""
    out = []
    for i, (a, L, trim) in enumerate(zip(PX4_SWASH["ang"], PX4_SWASH["arm"], PX4_SWASH["trim"], strict=True)):
        s = collective + pitch * math.cos(math.radians(a)) * L - roll * math.sin(math.radians(a)) * L + trim
        out.append(-s if i == reversed_servo else s)
    return np.column_stack(out)


def flight_from_recording(rec) -> Flight:
    """A model flight (a Recording) as a Flight: its p q r and specific force as the IMU."""
    return Flight(rec.time, rec.inputs, rec.states, rec.accel, rec.time, rec.states[:, 6:9], rec.accel)


def write_px4_ulog(
    fl: Flight,
    path: Path,
    seed: int = 0,
    rates: Rates = Rates(),
    t_start: float | None = None,
    landed: np.ndarray | None = None,
    params: dict | None = None,
    drop: tuple[str, ...] = (),
    gap: tuple[str, float, float] | None = None,
    reversed_servo: int | None = None,
    extra_topics: dict[str, float] | None = None,
) -> None:
    """The flight as a PX4 1.14 helicopter's ULog (topics, rates and parameters as PX4 logs them).

    ``landed`` (per truth sample) the land detector's view (default: near the start height);
    ``params`` replace or add parameters; ``drop`` leaves topics out; ``gap`` = (topic, t0, t1)
    leaves a topic silent over [t0, t1); ``reversed_servo`` logs that swashplate servo reversed;
    ``extra_topics`` (name: rate) adds topics the readers do not need (a real log's others)."""
    rng = np.random.default_rng(seed)
    w = ULogWriter(start_us=round(BOOT_S * 1e6) - 500_000)
    f3, b = [("float[3]", "xyz")], [("uint64_t", "timestamp_sample")]
    w.format(
        "vehicle_attitude",
        [*b, ("float[4]", "q"), ("float[4]", "delta_q_reset"), ("uint8_t", "quat_reset_counter")],
    )
    w.format("vehicle_angular_velocity", [*b, *f3])
    w.format("vehicle_acceleration", [*b, *f3])
    w.format(
        "sensor_combined",
        [
            ("float[3]", "gyro_rad"),
            ("uint32_t", "gyro_integral_dt"),
            ("int32_t", "accelerometer_timestamp_relative"),
            ("float[3]", "accelerometer_m_s2"),
            ("uint32_t", "accelerometer_integral_dt"),
            ("uint8_t", "accelerometer_clipping"),
        ],
    )
    w.format(
        "vehicle_local_position",
        [
            *b,
            *(("bool", n) for n in ("xy_valid", "z_valid", "v_xy_valid", "v_z_valid")),
            *(("float", n) for n in ("x", "y", "z", "vx", "vy", "vz", "ax", "ay", "az", "heading")),
            ("double", "ref_lat"),
            ("double", "ref_lon"),
            ("float", "ref_alt"),
        ],
    )
    w.format("vehicle_torque_setpoint", [*b, *f3])
    w.format("vehicle_thrust_setpoint", [*b, *f3])
    w.format("actuator_servos", [*b, ("float[8]", "control")])
    w.format("actuator_motors", [*b, ("uint16_t", "reversible_flags"), ("float[12]", "control")])
    w.format(
        "actuator_armed",
        [("bool", "armed"), ("bool", "prearmed"), ("bool", "ready_to_arm"), ("bool", "lockdown")],
    )
    w.format(
        "vehicle_land_detected",
        [("bool", "freefall"), ("bool", "ground_contact"), ("bool", "maybe_landed"), ("bool", "landed")],
    )
    w.format(
        "vehicle_status", [("uint8_t", "arming_state"), ("uint8_t", "vehicle_type"), ("bool", "is_vtol")]
    )
    w.add_info("sys_name", "PX4")
    w.add_info("ver_hw", "PX4_SITL")
    w.add_info("ver_sw", "b0b2e44a8d7f2f0b6f8de1b7c0c5a71e8d3b2f11")
    w.add_info("ver_sw_branch", "v1.14.3")
    base = {"SYS_AUTOSTART": 16001, "MAV_TYPE": 4, "CA_AIRFRAME": 11, "CA_SP0_COUNT": 3}
    for k, v in {**base, **(params or {})}.items():
        w.add_param(k, v)
    for i in range(3):
        w.add_param(f"CA_SP0_ANG{i}", PX4_SWASH["ang"][i])
        w.add_param(f"CA_SP0_ARM_L{i}", PX4_SWASH["arm"][i])
        w.add_param(f"CA_SV_CS{i}_TRIM", PX4_SWASH["trim"][i])
    for i, c in enumerate(PX4_PITCH_CURVE):
        w.add_param(f"CA_HELI_PITCH_C{i}", c)
    w.add_param("IMU_GYRO_CUTOFF", 40.0)
    t0 = fl.t[0] if t_start is None else t_start
    t1 = fl.t[-1]
    us = lambda x: np.round((x + BOOT_S) * 1e6).astype(np.int64)  # noqa: E731  (stamps since boot)
    # IMU: the SITL's own samples (its gyro and accelerometer, their noise), as sensor_combined
    sel = (fl.imu_t >= t0) & (fl.imu_t <= t1)
    ti = fl.imu_t[sel]
    # sensor_combined: each sample the mean over gyro_integral_dt before its stamp: stamped 2 ms late
    w.data("sensor_combined", us(ti + 0.002), {
        "gyro_rad": fl.gyro[sel], "gyro_integral_dt": np.full(len(ti), 4000),
        "accelerometer_m_s2": fl.acc[sel], "accelerometer_integral_dt": np.full(len(ti), 4000),
    })  # fmt: skip
    # the filtered rates and acceleration (a 2nd-order low-pass at 40 Hz is ~6 ms of delay: PX4's)
    gyro_f = _lowpass(ti, _lowpass(ti, fl.gyro[sel], 1 / (2 * np.pi * 80)), 1 / (2 * np.pi * 80))
    w.data("vehicle_angular_velocity", us(ti + 0.001), {"timestamp_sample": us(ti), "xyz": gyro_f})
    acc_f = _lowpass(ti, fl.acc[sel], 1 / (2 * np.pi * 30))
    w.data("vehicle_acceleration", us(ti + 0.001), {"timestamp_sample": us(ti), "xyz": acc_f})
    # attitude: filtered (tau 5 ms), 2 ms latency, noise, a slow drift of 0.003 rad
    ta = _times(t0, t1, rates.attitude, rng)
    eul = np.column_stack([fl.col("phi"), fl.col("theta"), np.unwrap(fl.col("psi"))])
    e = estimate(rng, fl.t, eul, ta, 0.005, 0.001, 0.002)
    w.data("vehicle_attitude", us(ta + 0.002), {"timestamp_sample": us(ta), "q": quat_from_euler(*e.T)})
    # position and velocity: filtered (tau 20 ms), 5 ms latency, noise, drift
    tp = _times(t0, t1, rates.position, rng)
    vel = estimate(rng, fl.t, ned_velocity(fl), tp, 0.02, 0.01, 0.02)
    pos = estimate(rng, fl.t, fl.X[:, 0:3], tp, 0.02, 0.01, 0.05)
    ones = np.ones(len(tp), dtype=np.uint8)
    w.data("vehicle_local_position", us(tp + 0.005), {
        "timestamp_sample": us(tp), "xy_valid": ones, "z_valid": ones, "v_xy_valid": ones, "v_z_valid": ones,
        "x": pos[:, 0], "y": pos[:, 1], "z": pos[:, 2], "vx": vel[:, 0], "vy": vel[:, 1], "vz": vel[:, 2],
        "heading": e[np.searchsorted(ta, tp).clip(0, len(ta) - 1), 2],
    })  # fmt: skip
    # commands: the SITL's frames are the controller's cycles
    selc = (fl.t >= t0) & (fl.t <= t1)
    tc = fl.t[selc]
    cmd = px4_commands(fl.U[selc])
    w.data(
        "vehicle_torque_setpoint",
        us(tc),
        {"timestamp_sample": us(tc), "xyz": np.column_stack([cmd["roll"], cmd["pitch"], cmd["yaw"]])},
    )
    w.data(
        "vehicle_thrust_setpoint",
        us(tc),
        {"timestamp_sample": us(tc), "xyz": np.column_stack([0 * tc, 0 * tc, -cmd["thrust"]])},
    )
    servos = np.zeros((len(tc), 8))
    servos[:, 0] = cmd["yaw"]  # the tail servo (CA_AIRFRAME 11)
    servos[:, 1:4] = px4_servos(cmd["collective"], cmd["pitch"], cmd["roll"], reversed_servo)
    w.data("actuator_servos", us(tc), {"timestamp_sample": us(tc), "control": servos})
    motors = np.zeros((len(tc), 12))
    motors[:, 0] = 1.0
    w.data("actuator_motors", us(tc), {"timestamp_sample": us(tc), "control": motors})
    # armed throughout the log, the land detector's view at 1 Hz and on every change
    landed = (landed_mask(fl) if landed is None else np.asarray(landed, dtype=bool))[selc]
    change = np.flatnonzero(np.diff(landed.astype(int))) + 1
    tl = np.unique(np.concatenate([tc[::250], tc[change]]))
    w.data(
        "vehicle_land_detected",
        us(tl),
        {"landed": landed[np.searchsorted(tc, tl)], "maybe_landed": landed[np.searchsorted(tc, tl)]},
    )
    w.data("actuator_armed", us(np.array([t0])), {"armed": np.array([1])})
    w.data(
        "vehicle_status", us(np.array([t0])), {"arming_state": np.array([2]), "vehicle_type": np.array([1])}
    )
    for name, hz in (extra_topics or {}).items():
        fields = [("uint64_t", "timestamp_sample"), ("uint32_t", "device_id")]
        fields += [("float", n) for n in ("x", "y", "z", "temperature")] + [("uint32_t", "error_count")]
        w.format(name, fields)
        tx = _times(t0, t1, hz, rng)
        xyz = rng.standard_normal((len(tx), 3))
        w.data(name, us(tx), {"timestamp_sample": us(tx), "x": xyz[:, 0], "y": xyz[:, 1], "z": xyz[:, 2]})
    w.topics = [(n, m, r) for n, m, r in w.topics if n not in drop]
    if gap is not None:
        name, g0, g1 = gap
        w.topics = [
            (n, m, r[~((r["timestamp"] >= us(g0)) & (r["timestamp"] < us(g1)))] if n == name else r)
            for n, m, r in w.topics
        ]
    w.write(path)


def ardupilot_commands(U: np.ndarray) -> dict[str, np.ndarray]:
    """ArduPilot's rate-controller outputs and collective (0..1) for the deltas (the inverse of
    the shipped ardupilot-tradheli map's rules, written here)."""
    return {"ROut": U[:, 0], "POut": U[:, 1], "YOut": -U[:, 3], "ThO": 0.5 - 0.5 * U[:, 2]}


def ardupilot_servo_pwm(roll: np.ndarray, pitch: np.ndarray, col01: np.ndarray) -> np.ndarray:
    """H3-120 servo PWM by AP_MotorsHeli_Swash: factors 0.45 cos(a + 90), 0.45 cos(a), output
    2 x - 1, 1500 + 500 x, then trimmed (SERVOn_TRIM)."""
    out = []
    for (a, scale), trim in zip(AP_H3_120, AP_SERVO_TRIM, strict=True):
        rf = 0.45 * scale * math.cos(math.radians(a + 90.0))
        pf = 0.45 * scale * math.cos(math.radians(a))
        x = 2.0 * (rf * roll + pf * pitch + col01) - 1.0
        out.append(1500.0 + 500.0 * x - 1500.0 + trim)
    return np.column_stack(out)


def write_ardupilot_log(
    fl: Flight,
    path: Path,
    seed: int = 0,
    rates: Rates = Rates(attitude=250.0, position=25.0),
    text: bool = False,
    landed: np.ndarray | None = None,
    params: dict | None = None,
    firmware: str = "ArduCopter V4.5.7 (2a3dc4b7)",
    frame: str = "Frame: HELI/HELI",
) -> None:
    """The flight as an ArduCopter TradHeli DataFlash log (``.bin``, or the text ``.log`` form);
    ``landed`` per truth sample (default: near the start height), ``params`` added or replaced."""
    rng = np.random.default_rng(seed)
    w = DataFlashWriter()
    w.define("PARM", "QNf", "TimeUS,Name,Value")
    w.define("MSG", "QZ", "TimeUS,Message")
    w.define("ATT", "QffffffB", "TimeUS,DesRoll,Roll,DesPitch,Pitch,DesYaw,Yaw,AEKF")
    w.define("IMU", "QBffffffIIfBBHH", "TimeUS,I,GyrX,GyrY,GyrZ,AccX,AccY,AccZ,EG,EA,T,GH,AH,GHz,AHz")
    w.define("XKF1", "QBccCfffffffccce", "TimeUS,C,Roll,Pitch,Yaw,VN,VE,VD,dPD,PN,PE,PD,GX,GY,GZ,OH")
    w.define("RATE", "Qfffffffffffff", "TimeUS,RDes,R,ROut,PDes,P,POut,YDes,Y,YOut,ADes,A,AOut,AOutSlew")
    w.define("CTUN", "Qfffffffffff", "TimeUS,ThI,ABst,ThO,ThH,DAlt,Alt,BAlt,DSAlt,SAlt,TAlt,CRt")
    w.define("RCOU", "QHHHHHHHH", "TimeUS,C1,C2,C3,C4,C5,C6,C7,C8")
    w.define("EV", "QB", "TimeUS,Id")
    t0, t1 = fl.t[0], fl.t[-1]
    us = lambda x: np.round((x + BOOT_S) * 1e6).astype(np.int64)  # noqa: E731  (stamps since boot)
    w.add("MSG", 1000, 1000, firmware)
    if frame:
        w.add("MSG", 1100, 1100, frame)
    extra = params or {}
    params = {
        "FRAME_CLASS": 6,
        "H_SW_TYPE": 3,
        "H_SW_COL_DIR": 0,
        "H_SW_PHANG": 0,
        "H_COL_MIN": 1250,
        "H_COL_MAX": 1750,
    }
    for i in range(4):
        params[f"SERVO{i + 1}_FUNCTION"] = 33 + i
        params[f"SERVO{i + 1}_TRIM"] = AP_SERVO_TRIM[i] if i < 3 else 1500
        params[f"SERVO{i + 1}_REVERSED"] = 0
    for k, v in {**params, **extra}.items():
        w.add("PARM", 2000, 2000, k, float(v))
    sel = (fl.imu_t >= t0) & (fl.imu_t <= t1)
    ti = fl.imu_t[sel]
    z = np.zeros(len(ti))
    w.add_many(
        "IMU", [us(ti), z, *fl.gyro[sel].T, *fl.acc[sel].T, z, z, z + 25.0, z + 1, z + 1, z + 1000, z + 1000]
    )
    ta = _times(t0, t1, rates.attitude, rng)
    eul = np.column_stack([fl.col("phi"), fl.col("theta"), np.unwrap(fl.col("psi"))])
    e = estimate(rng, fl.t, eul, ta, 0.005, 0.001, 0.002)
    deg = np.degrees(e)
    za = np.zeros(len(ta))
    w.add_many(
        "ATT",
        [
            us(ta + 0.002),
            deg[:, 0],
            deg[:, 0],
            deg[:, 1],
            deg[:, 1],
            deg[:, 2] % 360,
            deg[:, 2] % 360,
            za + 3,
        ],
    )
    tp = _times(t0, t1, rates.position, rng)
    vel = estimate(rng, fl.t, ned_velocity(fl), tp, 0.02, 0.01, 0.02)
    pos = estimate(rng, fl.t, fl.X[:, 0:3], tp, 0.02, 0.01, 0.05)
    ep = np.degrees(estimate(rng, fl.t, eul, tp, 0.005, 0.001, 0.0))
    zp = np.zeros(len(tp))
    w.add_many(
        "XKF1", [us(tp + 0.005), zp, ep[:, 0], ep[:, 1], ep[:, 2] % 360, *vel.T, zp, *pos.T, zp, zp, zp, zp]
    )
    selc = (fl.t >= t0) & (fl.t <= t1)
    tc = fl.t[selc]
    cmd = ardupilot_commands(fl.U[selc])
    zc = np.zeros(len(tc))
    w.add_many(
        "RATE", [us(tc), zc, zc, cmd["ROut"], zc, zc, cmd["POut"], zc, zc, cmd["YOut"], zc, zc, zc, zc]
    )
    w.add_many("CTUN", [us(tc), zc, zc, cmd["ThO"], zc + 0.5, zc, zc, zc, zc, zc, zc, zc])
    pwm = ardupilot_servo_pwm(cmd["ROut"], cmd["POut"], cmd["ThO"])
    tail = 1500 + 500 * cmd["YOut"]
    w.add_many("RCOU", [us(tc), *pwm.T, tail, zc + 1900, zc, zc, zc])
    landed = (landed_mask(fl) if landed is None else np.asarray(landed, dtype=bool))[selc]
    w.add("EV", us(np.array([t0]))[0], us(np.array([t0]))[0], 10)
    for k in np.flatnonzero(np.diff(landed.astype(int))) + 1:
        w.add("EV", us(tc[k : k + 1])[0], us(tc[k : k + 1])[0], 18 if landed[k] else 28)
    if text:
        w.write_text(path)
    else:
        w.write(path)
