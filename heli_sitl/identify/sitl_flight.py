"""Flight tests for identification flown in the SITL (``heli-sitl sim``) over its MAVLink link.

The same pilot and excitations as :mod:`heli_sitl.identify.sweeps`, but the helicopter is the SITL's:
the client connects to the lockstep server, asks for ``HIL_STATE_QUATERNION`` every frame (the pilot
sees the helicopter: attitude, position, velocity), reads the rates from the simulated gyro of
``HIL_SENSOR`` (with its noise) and answers every frame with ``HIL_ACTUATOR_CONTROLS``. It runs the
rotor up on the ground, climbs to a hover height, then flies the sweeps one after the other and
returns one recording per sweep (hover before and after included).

Recorded: time, the commands sent, NED position and body velocity and Euler angles from the state
message, p q r and the specific force from the sensors. The flapping angles are not measurable and are
written as 0.
"""

from __future__ import annotations

import dataclasses
import math
import socket
import time
from dataclasses import dataclass

import numpy as np

from heli_sitl.identify import sweeps
from heli_sitl.mavlink import dialect as mio
from heli_sitl.mavlink.dialect import mavlink
from heli_sitl.model import state as S
from heli_sitl.model.frames import geodetic_to_ned, ned_to_body, quat_to_euler
from heli_sitl.model.params import Vehicle
from heli_sitl.model.trim import trim
from heli_sitl.recording import Recording, from_model


@dataclass(frozen=True)
class SitlPlan:
    """Timeline of a SITL identification flight [s of simulated time]."""

    run_up_s: float = 4.0  # rotor run-up on the ground (at least the scenario's run_up_s)
    climb_s: float = 8.0
    height: float = 10.0  # hover height above the start [m]
    settle_s: float = 4.0  # hover before each sweep and after the last
    record_margin_s: float = 2.0  # hover recorded before and after each sweep


def _state_vector(
    st: object, gyro: tuple[float, float, float], home: tuple[float, float, float]
) -> np.ndarray:
    """The 15-element model state as the pilot sees it (flapping and gyro integrator unknown: 0)."""
    q = np.array(st.attitude_quaternion, dtype=float)  # type: ignore[attr-defined]
    phi, theta, psi = quat_to_euler(q)
    x_n, y_n, z_n = geodetic_to_ned(st.lat * 1e-7, st.lon * 1e-7, st.alt * 1e-3, *home)  # type: ignore[attr-defined]
    v_n, v_e, v_d = st.vx * 0.01, st.vy * 0.01, st.vz * 0.01  # type: ignore[attr-defined]
    u, v, w = ned_to_body(v_n, v_e, v_d, phi, theta, psi)
    x = np.zeros(S.N_STATES)
    x[S.X_N], x[S.Y_N], x[S.Z_N] = x_n, y_n, z_n
    x[S.U], x[S.V], x[S.W] = u, v, w
    x[S.P], x[S.Q], x[S.R] = gyro
    x[S.PHI], x[S.THETA], x[S.PSI] = phi, theta, psi
    return x


def _connect(host: str, port: int, timeout_s: float) -> socket.socket:
    deadline = time.monotonic() + timeout_s
    while True:
        try:
            return socket.create_connection((host, port), timeout=2.0)
        except OSError:
            if time.monotonic() > deadline:
                raise RuntimeError(f"no SITL at {host}:{port} within {timeout_s:.0f} s") from None
            time.sleep(0.1)


def fly_sitl(
    vehicle: Vehicle,
    excitations: list[sweeps.Sweep],
    port: int,
    host: str = "127.0.0.1",
    plan: SitlPlan | None = None,
    pilot: sweeps.Pilot | None = None,
    home: tuple[float, float, float] = (1.2966, 103.7764, 25.0),
    connect_timeout_s: float = 20.0,
    frame_timeout_s: float = 10.0,
) -> list[Recording]:
    """Fly the sweeps (their ``start_s`` is ignored: they follow one another) in a running SITL.

    ``vehicle`` is the pilot's idea of the helicopter (hover trim, linkage signs); ``home`` the
    scenario's home (the SITL default unless the scenario moves it).
    """
    plan = plan or SitlPlan()
    pilot = pilot or sweeps.Pilot()
    tr = trim(vehicle)
    v = vehicle
    # schedule: sweep i starts after take-off, settle and the sweeps before it
    t0 = plan.run_up_s + plan.climb_s + plan.settle_s
    sched = []
    for sw in excitations:
        sched.append(dataclasses.replace(sw, start_s=t0))
        t0 += sw.duration_s + plan.settle_s
    t_end = t0
    mav = mio.link(255, 190)
    sock = _connect(host, port, connect_timeout_s)
    sock.settimeout(frame_timeout_s)
    rows: list[tuple[float, np.ndarray, np.ndarray, np.ndarray]] = []
    ref = None
    corr = np.zeros(S.N_INPUTS)
    t_prev = 0
    last_state = None
    t_first = None
    try:
        cmd = mav.command_long_encode(1, 0, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
                                      mio.MSG_HIL_STATE_QUATERNION, 1, 0, 0, 0, 0, 0)  # fmt: skip
        sock.sendall(cmd.pack(mav))
        synced = False
        last_answered = -1
        while True:
            batch = _receive(sock, frame_timeout_s)
            frame = None
            for msg in mav.parse_buffer(batch) or []:
                mid = msg.get_msgId()
                if mid == mio.MSG_HIL_STATE_QUATERNION:
                    last_state = msg
                elif mid == mio.MSG_HIL_SENSOR and msg.time_usec > last_answered:
                    frame = msg  # only the newest frame is answered (an answer advances the physics)
            if frame is None:
                continue
            t_us = frame.time_usec
            if not synced:
                # the server freewheels until the first answer; frames it sent meanwhile are stale:
                # answer one, let the backlog arrive, and from then on answer only the newest frame
                _send_controls(sock, mav, t_us, _idle(v))
                last_answered = t_us
                time.sleep(0.05)
                synced = True
                continue
            if last_state is None:  # no state message yet: hold idle on the ground
                _send_controls(sock, mav, t_us, _idle(v))
                last_answered = t_us
                continue
            if t_first is None:
                t_first = t_us
            t = (t_us - t_first) * 1e-6
            y = _state_vector(last_state, (frame.xgyro, frame.ygyro, frame.zgyro), home)
            if ref is None:  # the start pose on the ground
                x0 = tr.x.copy()
                x0[S.X_N], x0[S.Y_N], x0[S.Z_N], x0[S.PSI] = y[S.X_N], y[S.Y_N], y[S.Z_N], y[S.PSI]
                ref = sweeps._Loop(
                    u0=tr.u.copy(), x0=x0, lat_gain=v["B_lat"] + v["K_sb"] * v["D_lat"],
                    lon_gain=v["A_lon"] + v["K_sb"] * v["C_lon"], K_col=v["K_col"], K_a=v["K_a"],
                )  # fmt: skip
                z_ground = y[S.Z_N]
            target, ex = _command(t, y, ref, z_ground, plan, pilot, sched, v)
            corr = sweeps.pilot_lag(corr, target, (t_us - t_prev) * 1e-6 if t_prev else 0.0, pilot.lag_s)
            t_prev = t_us
            u = np.clip(ref.u0 + corr + ex, -1.0, 1.0) if t >= plan.run_up_s else target + ref.u0
            _send_controls(sock, mav, t_us, u)
            last_answered = t_us
            rows.append((t, u, y, np.array([frame.xacc, frame.yacc, frame.zacc])))
            if t >= t_end:
                break
    finally:
        sock.close()
    time_ = np.array([r[0] for r in rows])
    U = np.array([r[1] for r in rows])
    X = np.array([r[2] for r in rows])
    A = np.array([r[3] for r in rows])
    out = []
    for sw in sched:
        keep = (time_ >= sw.start_s - plan.record_margin_s) & (
            time_ <= sw.start_s + sw.duration_s + plan.record_margin_s
        )
        rec = from_model(time_[keep], U[keep], X[keep], A[keep])
        rec.source = f"SITL flight ({sw.channel} sweep)"
        out.append(rec)
    return out


def _idle(v: Vehicle) -> np.ndarray:
    """Centred cyclic, zero blade pitch: the inputs on the ground while the rotor runs up."""
    u = np.zeros(S.N_INPUTS)
    u[S.DELTA_COL] = -v["theta_col_0"] / v["K_col"]
    return np.clip(u, -1.0, 1.0)


def _send_controls(sock: socket.socket, mav: object, t_us: int, u: np.ndarray) -> None:
    """Answer the frame ``t_us``: servo inputs, rotor run command on, armed."""
    msg = mav.hil_actuator_controls_encode(t_us, [*map(float, u), 1.0] + [0.0] * 11, mio.ARMED, 0)  # type: ignore[attr-defined]
    sock.sendall(msg.pack(mav))


def _receive(sock: socket.socket, timeout_s: float) -> bytes:
    """Everything the SITL has sent: one blocking read, then whatever else is already there."""
    try:
        data = sock.recv(65536)
    except TimeoutError:
        raise RuntimeError(f"the SITL sent no frame for {timeout_s:.0f} s") from None
    if not data:
        raise RuntimeError("the SITL closed the connection")
    sock.setblocking(False)
    try:
        while True:
            more = sock.recv(65536)
            if not more:
                break
            data += more
    except BlockingIOError:
        pass
    finally:
        sock.settimeout(timeout_s)
    return data


def _command(
    t: float,
    y: np.ndarray,
    ref: sweeps._Loop,
    z_ground: float,
    plan: SitlPlan,
    pilot: sweeps.Pilot,
    sched: list[sweeps.Sweep],
    v: Vehicle,
) -> tuple[np.ndarray, np.ndarray]:
    """(pilot's corrections about the trim inputs, excitation) at time ``t``: zero blade pitch on the
    ground while the rotor runs up, then climb, hover and sweeps."""
    if t < plan.run_up_s:
        return _idle(v) - ref.u0, np.zeros(S.N_INPUTS)
    frac = min(1.0, (t - plan.run_up_s) / plan.climb_s)
    x0 = ref.x0.copy()
    x0[S.Z_N] = z_ground - plan.height * (0.5 - 0.5 * math.cos(math.pi * frac))
    r = dataclasses.replace(ref, x0=x0)
    u = sweeps.pilot_command(y, r, pilot, True)
    ex, _ = sweeps.excitation_table(np.array([t]), sched)
    return u - ref.u0, ex[0]
