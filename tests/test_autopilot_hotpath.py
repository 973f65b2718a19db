"""The per-frame shortcuts of the autopilot agree with the plain computations they replace: the fused
control step, the prediction that records its history, the cached parameter values, the flight-log
row, and the GCS poll that only reads when a datagram waits."""

from __future__ import annotations

import math
import socket
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).parent))
from _flight_harness import controller, hold_at

from autopilot import control as C
from autopilot import estimator as E
from autopilot.flightlog import COLUMNS, INDEX, FlightLog, read_log
from autopilot.params import TABLE, ParamError, ParamTable
from heli_sitl.model.frames import euler_to_quat, quat_to_euler

# the estimator's noise vector (Estimator.noise): IMU white noise and bias walks, the GPS wander's
# sigma (horizontal, vertical) and tau, the barometer drift's sigma and tau
NOISE = np.array([0.01, 0.35, 5e-5, 3e-4, 0.5, 0.8, 300.0, 0.4, 200.0])


def _state(rng: np.random.Generator) -> np.ndarray:
    """A nominal estimator state: attitude within 20 degrees of level, any heading, some speed."""
    x = np.zeros(E.N_X)
    phi, theta = rng.uniform(-0.35, 0.35, 2)
    psi = rng.uniform(-math.pi, math.pi)
    x[E.Q0 : E.Q0 + 4] = euler_to_quat(phi, theta, psi)
    x[E.V0 : E.V0 + 3] = rng.uniform(-6.0, 6.0, 3)
    x[E.P0 : E.P0 + 3] = rng.uniform(-50.0, 50.0, 3)
    x[E.BG0 : E.BG0 + 3] = rng.normal(0.0, 0.01, 3)
    x[E.BA0 : E.BA0 + 3] = rng.normal(0.0, 0.05, 3)
    return x


def test_step_from_state_is_the_step_on_the_filled_estimate(helion):
    """Two controllers over 200 steps of random states: one fed the estimate vector filled by hand
    (Euler angles from heli_sitl's quat_to_euler), the other ``step_from_state``; same inputs,
    integrators and diagnostics, the rotor-run channel set."""
    rng = np.random.default_rng(7)
    a, b = controller(helion), controller(helion)
    for ctl in (a, b):
        hold_at(pn=3.0, pe=-2.0, pd=-12.0, psi=0.4)(0.0, ctl.sp)
    controls = np.full(5, np.nan)
    for _ in range(200):
        x = _state(rng)
        gyro = rng.normal(0.0, 0.3, 3)
        e = a.est
        e[0:3] = x[E.P0 : E.P0 + 3]
        e[3:6] = x[E.V0 : E.V0 + 3]
        e[6:9] = quat_to_euler(x[E.Q0 : E.Q0 + 4])
        e[9:12] = gyro - x[E.BG0 : E.BG0 + 3]
        ua = a.step(0.004).copy()
        ub = b.step_from_state(x, gyro, 0.004, controls)
        np.testing.assert_allclose(ub, ua, rtol=0, atol=1e-12)
        np.testing.assert_allclose(b.est, a.est, rtol=0, atol=1e-12)
        np.testing.assert_allclose(b.I, a.I, rtol=0, atol=1e-12)
        np.testing.assert_allclose(b.diag, a.diag, rtol=0, atol=1e-12)
        assert np.array_equal(controls[:4], ub) and controls[4] == 1.0
    assert np.any(np.abs(a.I) > 1e-6)  # the integrators did run


def test_step_from_state_follows_a_parameter_change(helion):
    ctl = controller(helion)
    hold_at(pd=-10.0)(0.0, ctl.sp)
    x = _state(np.random.default_rng(3))
    before = ctl.G[C.G_TILT_MAX]
    ctl.params.set("MPC_TILTMAX_AIR", 12.0)
    ctl.step_from_state(x, np.zeros(3), 0.004, np.zeros(5))
    assert ctl.G[C.G_TILT_MAX] == pytest.approx(math.radians(12.0)) != before


def test_predict_and_record_is_predict_then_the_history_slot():
    rng = np.random.default_rng(11)
    x0 = _state(rng)
    P0 = np.diag(rng.uniform(0.01, 1.0, E.N_E))
    noise = NOISE
    gyro, accel = rng.normal(0.0, 0.2, 3), np.array([0.3, -0.2, -9.7])
    scratch = [np.zeros((3, 3)), np.zeros((E.N_E, E.N_E)), np.zeros((E.N_E, E.N_E))]
    xa, Pa = x0.copy(), P0.copy()
    E.predict(xa, Pa, gyro, accel, 0.004, 9.781, noise, *scratch)
    xb, Pb = x0.copy(), P0.copy()
    ht, hp, hv = np.full(E.HIST, -1.0), np.zeros((E.HIST, 3)), np.zeros((E.HIST, 3))
    E.predict_and_record(xb, Pb, gyro, accel, 0.004, 9.781, noise, *scratch, 2.5, ht, hp, hv, 5)
    assert np.array_equal(xb, xa) and np.array_equal(Pb, Pa)
    assert ht[5] == 2.5 and np.all(np.delete(ht, 5) == -1.0)
    assert np.array_equal(hp[5], xa[E.P0 : E.P0 + 3]) and np.array_equal(hv[5], xa[E.V0 : E.V0 + 3])
    assert not np.any(np.delete(hp, 5, axis=0)) and not np.any(np.delete(hv, 5, axis=0))


def test_parameter_reads_follow_the_array_and_every_set():
    derived = {p.name: 0.25 for p in TABLE if p.default is None}
    t = ParamTable(derived)
    for i, p in enumerate(TABLE):
        assert t[p.name] == float(t.values[i])
        assert type(t[p.name]) is float
    t.set("MPC_XY_CRUISE", 7.5)
    assert t["MPC_XY_CRUISE"] == 7.5 == t.values[[p.name for p in TABLE].index("MPC_XY_CRUISE")]
    with pytest.raises(ParamError):
        t.set("MPC_XY_CRUISE", 1e9)
    assert t["MPC_XY_CRUISE"] == 7.5
    with pytest.raises(KeyError):
        t["NO_SUCH_PARAM"]


@pytest.fixture(scope="module")
def flying():
    """An autopilot on a mission leg, stepped by still sensor frames with seeded noise."""
    from autopilot import mission as M
    from autopilot.core import Autopilot
    from autopilot.modes import Phase

    ap = Autopilot()
    rng = np.random.default_rng(5)
    t_us = 0

    def frames(n: int) -> None:
        nonlocal t_us
        for _ in range(n):
            t_us += 4000
            k = t_us // 4000
            w = rng.standard_normal(9)
            if k % 50 == 0:
                ap.gps(t_us - 100000, 1.3, 103.7, 10.0 + 0.1 * w[1], 0.05 * w[3:6], 3)
            mag = np.array([0.4, 0.0, -0.1]) + 0.001 * w[6:9] if k % 2 == 0 else None
            baro = 10.0 + 0.1 * w[2] if k % 5 == 0 else None
            ap.sensor_frame(t_us, np.array([0.0, 0.0, -9.781]) + 0.05 * w[:3], 0.01 * w[3:6], mag, baro)

    frames(1500)
    loiter = M.Item(1, M.NAV_LOITER_TIME, params=(100.0, 0.0, 0.0, 0.0), alt=2.0)
    ap.set_mission([M.Item(0, M.NAV_TAKEOFF, alt=2.0), loiter])
    assert ap.mission_start(0)[0] == 0
    ap._set_phase(Phase.FLYING)
    frames(50)
    return ap, frames


def test_flight_log_rows_hold_the_autopilot_state(flying, tmp_path):
    """Each row, read back with read_log, equals the state at that frame to 7 significant digits."""
    ap, frames = flying
    log = FlightLog(tmp_path, every=1)
    log.truth[:] = np.arange(9) * 1.5 - 3.0
    want = []
    for _ in range(20):
        frames(1)
        log.row(ap)
        leg = ap.mission.leg
        phi, theta, psi = quat_to_euler(ap.est.q)
        want.append(
            [
                *(ap.t, int(ap.mode), 1, int(ap.phase), ap.mission.current, ap.stage_code()),
                *(*ap.est.pos, *ap.est.vel, phi, theta, psi, *ap.ref_pos, *ap.ref_vel, ap.ctl.sp[C.SP_PSI]),
                *(*ap.controls, leg.seq, *leg.track.a, *leg.track.b, leg.track.speed, *log.truth),
            ]
        )
    log.close()
    rows, _ = read_log(tmp_path)
    assert rows.shape == (20, len(COLUMNS))
    np.testing.assert_allclose(rows, np.array(want), rtol=1e-6, atol=1e-9)
    assert np.all(rows[:, INDEX["leg"]] == 0)
    text = (tmp_path / "flight.csv").read_bytes().decode().split("\r\n")
    assert text[0] == ",".join(COLUMNS) and text[-1] == "" and len(text) == 22
    assert text[1].split(",")[1] == str(int(ap.mode))  # integers as integers


def test_flight_log_leg_columns_are_empty_outside_a_mission(flying, tmp_path):
    from autopilot.modes import Mode

    ap, _ = flying
    log = FlightLog(tmp_path, every=2)
    mode = ap.mode
    ap.mode = Mode.HOLD
    try:
        for _ in range(4):
            log.row(ap)
    finally:
        ap.mode = mode
    log.close()
    rows, _ = read_log(tmp_path)
    assert rows.shape[0] == 2
    assert np.all(rows[:, INDEX["leg"]] == -1)
    assert np.all(np.isnan(rows[:, INDEX["leg_an"] : INDEX["leg_speed"] + 1]))
    assert np.all(np.isnan(rows[:, INDEX["tru_n"] :]))


def test_gcs_poll_reads_only_what_waits(flying):
    """Frames with nothing on the socket read nothing; a datagram is handled on the next poll."""
    from pymavlink.dialects.v20 import common as mavlink

    from autopilot.gcs import GcsLink

    ap, _ = flying
    station = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    station.bind(("127.0.0.1", 0))
    station.settimeout(2.0)
    gcs = GcsLink(ap, bind=("127.0.0.1", 0), targets=(), sync=False)
    try:
        for _ in range(5):
            gcs.poll()
        assert gcs.datagrams == 0
        mav = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
        req = mav.command_long_encode(1, 1, mavlink.MAV_CMD_REQUEST_MESSAGE, 0, 148, 0, 0, 0, 0, 0, 0)
        station.sendto(req.pack(mav), ("127.0.0.1", gcs.port))
        for _ in range(200):
            gcs.poll()
            if gcs.datagrams:
                break
        assert gcs.datagrams == 1 and gcs.received == 1
        parser = mavlink.MAVLink(None)
        got = []
        while len(got) < 2:
            data = station.recv(65536)
            got += [m.get_type() for m in parser.parse_buffer(data) or []]
        assert got[:2] == ["COMMAND_ACK", "AUTOPILOT_VERSION"]
    finally:
        gcs.sock.close()
        station.close()


def _random_fields(rng: np.random.Generator, cls, zero: bool) -> list:
    """Field values for ``cls`` in encode order, in range for each wire type (all zero if ``zero``)."""
    import struct

    fmt = cls.unpacker.format[1:]
    codes = [c for c in fmt if c.isalpha()]  # one type code per field, arrays as one
    by_name = dict(zip(cls.ordered_fieldnames, codes, strict=True))
    lengths = dict(zip(cls.ordered_fieldnames, cls.array_lengths, strict=True))
    out = []
    for name in cls.fieldnames:
        code = by_name[name]
        if code in "fd":
            draw = lambda: 0.0 if zero else float(rng.normal(0.0, 100.0))  # noqa: E731
        else:
            bits = 8 * struct.calcsize(code)
            lo, hi = (-(1 << (bits - 1)), (1 << (bits - 1)) - 1) if code.islower() else (0, (1 << bits) - 1)
            draw = lambda lo=lo, hi=hi: 0 if zero else lo + int(rng.random() * (hi - lo + 1)) % (hi - lo + 1)  # noqa: E731
        out.append([draw() for _ in range(lengths[name])] if lengths[name] else draw())
    return out


@pytest.mark.parametrize(
    "name",
    [
        "attitude",
        "attitude_quaternion",
        "local_position_ned",
        "global_position_int",
        "gps_raw_int",
        "vfr_hud",
    ],
)
def test_framer_is_byte_identical_to_pymavlink(name):
    """Random field values (zeros too: trailing bytes stripped), the extension fields given or left to
    their defaults, several sequence numbers and ids: the same bytes as pymavlink's encode and pack, and
    pymavlink parses them back to the fields."""
    from pymavlink.dialects.v20 import common as mavlink

    from heli_sitl.mavlink.framing import Framer

    cls = getattr(mavlink, f"MAVLink_{name}_message")
    framer = Framer(cls)
    encode = getattr(mavlink.MAVLink, f"{name}_encode")
    rng = np.random.default_rng(len(name))
    import inspect

    params = list(inspect.signature(cls.__init__).parameters.values())[1:]
    n_required = sum(p.default is inspect.Parameter.empty for p in params)
    for k in range(300):
        mav = mavlink.MAVLink(
            None, srcSystem=int(rng.integers(1, 256)), srcComponent=int(rng.integers(0, 256))
        )
        mav.seq = seq = int(rng.integers(0, 256))
        fields = _random_fields(rng, cls, zero=k % 50 == 0)
        if k % 3 == 0:
            fields = fields[: max(n_required, 1)]  # the extensions left to their defaults
        want = encode(mav, *fields).pack(mav)
        got = framer.pack(mav, *fields)
        assert got == want, (name, fields)
        assert mav.seq == seq  # read, not advanced, as pymavlink's pack
        parsed = mavlink.MAVLink(None).parse_char(got)
        assert parsed is not None and parsed.get_msgId() == cls.id


def test_framer_refuses_too_few_fields():
    from pymavlink.dialects.v20 import common as mavlink

    from heli_sitl.mavlink.framing import Framer

    with pytest.raises(TypeError):
        Framer(mavlink.MAVLink_attitude_message).pack(mavlink.MAVLink(None), 1, 0.0)


def test_covariance_prediction_is_the_full_product_over_the_transition_pattern():
    """After one prediction from a random dense covariance: the transition F is zero outside F_NZ,
    and P equals F P F^T + Q summed term by term in full (every one of the N_E terms, in order), the
    measurement errors' Gauss-Markov transition a = exp(-dt / tau) and driving noise sigma^2 (1 - a^2)
    included."""
    rng = np.random.default_rng(21)
    A = rng.normal(0.0, 0.3, (E.N_E, E.N_E))
    P0 = A @ A.T + 0.01 * np.eye(E.N_E)
    x = _state(rng)
    noise = NOISE
    gyro, accel, dt = rng.normal(0.0, 0.5, 3), np.array([0.8, -0.4, -9.6]), 0.004
    R, F, T = np.zeros((3, 3)), np.zeros((E.N_E, E.N_E)), np.zeros((E.N_E, E.N_E))
    P = P0.copy()
    E.predict(x, P, gyro, accel, dt, 9.781, noise, R, F, T)
    mask = np.zeros((E.N_E, E.N_E), dtype=bool)
    for i in range(E.N_E):
        mask[i, E.F_NZ[i, : E.F_NZ_COUNT[i]]] = True
    assert not np.any(F[~mask])
    assert np.count_nonzero(F) > 40  # the pattern is filled: rotation, specific force, biases, dt
    a_p, a_b = np.exp(-dt / 300.0), np.exp(-dt / 200.0)
    assert np.allclose(np.diag(F)[E.E_BP : E.E_BP + 3], a_p) and F[E.E_BB, E.E_BB] == pytest.approx(a_b)
    n = E.N_E
    FP = [[sum((F[i, k] * P0[k, j] for k in range(n)), 0.0) for j in range(n)] for i in range(n)]
    want = np.array([[sum((FP[i][k] * F[j, k] for k in range(n)), 0.0) for j in range(n)] for i in range(n)])
    q = [noise[0] ** 2 * dt * dt, noise[1] ** 2 * dt * dt, noise[2] ** 2 * dt, noise[3] ** 2 * dt]
    for i in range(3):
        want[E.E_TH + i, E.E_TH + i] += q[0]
        want[E.E_V + i, E.E_V + i] += q[1]
        want[E.E_P + i, E.E_P + i] += 0.25 * q[1] * dt * dt
        want[E.E_BG + i, E.E_BG + i] += q[2]
        want[E.E_BA + i, E.E_BA + i] += q[3]
        want[E.E_BP + i, E.E_BP + i] += (0.5 if i < 2 else 0.8) ** 2 * (1.0 - a_p**2)
    want[E.E_BB, E.E_BB] += 0.4**2 * (1.0 - a_b**2)
    np.testing.assert_allclose(P, want, rtol=1e-13, atol=1e-16)
    assert np.array_equal(P, P.T)
