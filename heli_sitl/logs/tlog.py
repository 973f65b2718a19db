"""MAVLink telemetry logs (.tlog): the SITL link's and ground stations' logs of one flight."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from heli_sitl.recording import STATE_COLUMNS, Recording, RecordingError

TLOG_TIME_US = ("HIL_ACTUATOR_CONTROLS", "HIL_STATE_QUATERNION", "HIL_SENSOR", "HIGHRES_IMU")
TLOG_TIME_MS = ("ATTITUDE", "LOCAL_POSITION_NED")


def _held_mean(t_cmd: np.ndarray, u_cmd: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Mean over each row period [t_k, t_k+1) of commands held from each time stamp to the next
    (zero before the first); the last row's period is as long as the one before it (a single row
    holds its command), so a row's mean does not depend on whether a later row was recorded."""
    n = len(t)
    U = np.zeros((n, u_cmd.shape[1]))
    if len(t_cmd) == 0 or n == 0:
        return U
    if n == 1:
        j = int(np.searchsorted(t_cmd, t[0], side="right")) - 1
        U[0] = u_cmd[j] if j >= 0 else 0.0
        return U
    te = np.append(t, t[-1] + (t[-1] - t[-2]))
    # integral of the held signal from the first command to each row time
    steps = np.diff(t_cmd)[:, None] * u_cmd[:-1]
    cum = np.vstack([np.zeros((1, u_cmd.shape[1])), np.cumsum(steps, axis=0)])
    j = np.searchsorted(t_cmd, te, side="right") - 1
    before = j < 0
    jj = np.maximum(j, 0)
    integ = cum[jj] + u_cmd[jj] * (te - t_cmd[jj])[:, None]
    integ[before] = 0.0
    dt = np.diff(te)[:, None]
    U[:] = np.diff(integ, axis=0) / np.where(dt > 0, dt, 1.0)
    return U


def _centred_mean(t_s: np.ndarray, v: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Mean of the samples ``v`` (at ``t_s``) within half a row period of each row time ``t``."""
    h = 0.5 * float(np.median(np.diff(t))) if len(t) > 1 else 0.0
    lo = np.searchsorted(t_s, t - h, side="left")
    hi = np.searchsorted(t_s, t + h, side="left")
    cum = np.vstack([np.zeros((1, v.shape[1])), np.cumsum(v, axis=0)])
    cnt = hi - lo
    out = np.full((len(t), v.shape[1]), np.nan)
    ok = cnt > 0
    out[ok] = (cum[hi[ok]] - cum[lo[ok]]) / cnt[ok][:, None]
    return out


def read_tlog(
    path: str | Path | list[str | Path] | tuple[str | Path, ...],
    states: str = "truth",
    home: tuple[float, float, float] | None = None,
    average_inputs: bool = False,
) -> Recording:
    """A recording from MAVLink telemetry logs (pymavlink's .tlog format) of one flight.

    ``path`` is one log or several (e.g. the SITL link's and a ground station's): their messages
    are merged by the messages' own time fields (``time_usec``, ``time_boot_ms``: the simulated
    clock the SITL and the autopilot share), not by the logs' arrival stamps.

    Inputs: ``HIL_ACTUATOR_CONTROLS`` controls[0..3] as the SITL applies them (its actuator rules,
    :func:`heli_sitl.sim.actuators.held_inputs`: clamped, a non-finite channel keeps its last value;
    the rotor runs when commanded and armed), held from each message to the next (zero before the first); the
    row holds the command in force at its time, or with ``average_inputs`` the mean command over its
    sample period (for a diagnosis, when the commands come faster than the states).
    States, one row per state message:

    - ``states="truth"``: ``HIL_STATE_QUATERNION`` (the simulator's ground truth; position
      resolution 1e-7 deg and 1 mm, velocity 1 cm/s, specific force 1 mG), accelerometer from it;
    - ``states="estimate"``: the autopilot's ``ATTITUDE`` rows with the ``LOCAL_POSITION_NED`` of
      the same time (or the latest before), accelerometer from ``HIGHRES_IMU`` or ``HIL_SENSOR``
      when present (averaged within half a row period of the row).

    Rows with irregular time stamps are interpolated onto the uniform grid of their median period
    (its multiples from time zero).

    Time starts at the first message. Geodetic positions become NED about ``home`` (lat, lon
    [deg], alt [m] MSL of the ground), by default the log's ``GPS_GLOBAL_ORIGIN``, else the first
    position. The flapping angles a_s, b_s are not in these messages: their columns are NaN.
    ``extra`` holds ``rotor_run`` (commanded and armed, as the SITL runs it) and ``armed``.
    """
    from heli_sitl.model.frames import euler_to_quat, geodetic_to_ned, quat_to_euler, quat_to_R

    if states not in ("truth", "estimate"):
        raise RecordingError(f"states must be 'truth' or 'estimate', got {states!r}")
    paths = [path] if isinstance(path, str | Path) else list(path)
    where = " + ".join(str(q) for q in paths)
    for q in paths:
        if not Path(q).is_file():
            raise RecordingError(f"{q}: no such file")
    from pymavlink import mavutil

    from heli_sitl.mavlink import dialect  # noqa: F401  (MAVLink 2, the common dialect)
    from heli_sitl.sim.actuators import held_inputs

    types = ["HIL_ACTUATOR_CONTROLS", "GPS_GLOBAL_ORIGIN"]
    types += ["HIL_STATE_QUATERNION"] if states == "truth" else ["ATTITUDE", "LOCAL_POSITION_NED"]
    types += [] if states == "truth" else ["HIGHRES_IMU", "HIL_SENSOR"]
    msgs: list[tuple[float, int, object]] = []  # (message time [s], order, message)
    for q in paths:
        try:
            log = mavutil.mavlink_connection(str(q), dialect="common", robust_parsing=True)
        except Exception as exc:
            raise RecordingError(f"{q}: cannot open as a MAVLink log ({exc})") from None
        while True:
            try:
                m = log.recv_match(type=types)
            except Exception as exc:
                raise RecordingError(f"{q}: unreadable MAVLink log ({exc})") from None
            if m is None:
                break
            kind = m.get_type()
            if kind in TLOG_TIME_US:
                ts = m.time_usec * 1e-6
            elif kind in TLOG_TIME_MS:
                ts = m.time_boot_ms * 1e-3
            else:
                ts = math.nan  # no time of its own (the origin)
            msgs.append((ts, len(msgs), m))
    timed = [x[0] for x in msgs if math.isfinite(x[0])]
    t0 = min(timed) if timed else 0.0
    # in time order; at equal times the position before the attitude that pairs with it
    rank = {"LOCAL_POSITION_NED": 0}
    msgs.sort(key=lambda x: (x[0] if math.isfinite(x[0]) else -math.inf, rank.get(x[2].get_type(), 1), x[1]))
    g0 = 9.80665
    nan = math.nan  # the flapping angles a_s, b_s are not in these messages
    cmd_t: list[float] = []
    cmd_c: list[list[float]] = []
    cmd_mode: list[int] = []
    rows: list[tuple[float, list[float]]] = []
    acc_t: list[float] = []
    acc_v: list[list[float]] = []
    origin = home
    first_geo: tuple[float, float, float] | None = None
    last_pos: list[float] | None = None
    geo: list[tuple[float, float, float, float, list[float], list[float], list[float]]] = []
    for ts, _, m in msgs:
        t = round(ts - t0, 6) if math.isfinite(ts) else 0.0
        kind = m.get_type()
        if kind == "HIL_ACTUATOR_CONTROLS":
            cmd_t.append(t)
            cmd_c.append(list(m.controls))
            cmd_mode.append(int(m.mode))
        elif kind == "GPS_GLOBAL_ORIGIN" and home is None:
            origin = (m.latitude * 1e-7, m.longitude * 1e-7, m.altitude * 1e-3)
        elif kind == "HIL_STATE_QUATERNION":
            lat, lon, alt = m.lat * 1e-7, m.lon * 1e-7, m.alt * 1e-3
            if first_geo is None:
                first_geo = (lat, lon, alt)
            acc = [m.xacc * g0 / 1000.0, m.yacc * g0 / 1000.0, m.zacc * g0 / 1000.0]
            geo.append((t, lat, lon, alt, list(m.attitude_quaternion), [m.vx / 100, m.vy / 100, m.vz / 100],
                        [m.rollspeed, m.pitchspeed, m.yawspeed, *acc]))  # fmt: skip
        elif kind == "LOCAL_POSITION_NED":
            last_pos = [m.x, m.y, m.z, m.vx, m.vy, m.vz]
        elif kind in ("HIGHRES_IMU", "HIL_SENSOR"):
            acc_t.append(t)
            acc_v.append([m.xacc, m.yacc, m.zacc])
        elif kind == "ATTITUDE" and last_pos is not None:
            phi, theta, psi = m.roll, m.pitch, m.yaw
            R = quat_to_R(euler_to_quat(phi, theta, psi))
            vb = R.T @ np.array(last_pos[3:6])
            x = [*last_pos[:3], *vb, m.rollspeed, m.pitchspeed, m.yawspeed, phi, theta, psi, nan, nan]
            rows.append((t, x))
    acc_rows: list[list[float]] = []
    if states == "truth":
        if origin is None and first_geo is not None:
            origin = first_geo
        for t, lat, lon, alt, q, v_ned, rest in geo:
            assert origin is not None
            x_n, y_n, z_n = geodetic_to_ned(lat, lon, alt, *origin)
            phi, theta, psi = quat_to_euler(np.asarray(q))
            vb = quat_to_R(np.asarray(q)).T @ np.array(v_ned)
            rows.append((t, [x_n, y_n, z_n, *vb, *rest[:3], phi, theta, psi, nan, nan]))
            acc_rows.append(rest[3:])
    if not rows:
        want = "HIL_STATE_QUATERNION" if states == "truth" else "ATTITUDE and LOCAL_POSITION_NED"
        raise RecordingError(f"{where}: no {want} messages in the log")
    # one row per time stamp (the last wins), in time order
    by_t = {r[0]: k for k, r in enumerate(rows)}
    keep = [by_t[t] for t in sorted(by_t)]
    time_ = np.array([rows[k][0] for k in keep])
    X = np.array([rows[k][1] for k in keep])
    ip = STATE_COLUMNS.index("psi")
    X[:, ip] = np.unwrap(X[:, ip])
    acc: np.ndarray | None = None
    if acc_rows:
        acc = np.array([acc_rows[k] for k in keep])
    if len(time_) > 2:
        h = float(np.median(np.diff(time_)))
        if h > 0 and np.max(np.abs(np.diff(time_) - h)) > 1e-3 * h:
            # irregular stamps (streams scheduled on the autopilot's frames, in whole ms): the rows
            # are interpolated onto the uniform grid of their median period, on the multiples of it
            # from the log's time zero (so logs of one flight at one rate share their rows' times)
            h = round(h, 6)
            g0 = math.ceil(time_[0] / h - 1e-9) * h
            grid = g0 + h * np.arange(math.floor((time_[-1] - g0) / h + 1e-9) + 1)
            X = np.column_stack([np.interp(grid, time_, c) for c in X.T])
            if acc is not None:
                acc = np.column_stack([np.interp(grid, time_, c) for c in acc.T])
            time_ = np.round(grid, 6)
    if acc is None and acc_t:
        acc = _centred_mean(np.array(acc_t), np.array(acc_v), time_)
        if not np.all(np.isfinite(acc)):
            acc = None  # the accelerometer does not cover every row: rates are differentiated instead
    run = np.zeros(len(time_))
    armed = np.zeros(len(time_))
    tc = np.array(cmd_t)
    # the SITL's actuator rules, applied in time order to the recorded messages
    rules = held_inputs(np.array(cmd_c).reshape(len(cmd_t), -1), np.array(cmd_mode)) if cmd_t else None
    cmd_u = rules["u"] if rules is not None else np.zeros((0, 4))
    U = _held_mean(tc, cmd_u, time_) if average_inputs else np.zeros((len(time_), 4))
    if rules is not None:
        idx = np.searchsorted(tc, time_, side="right") - 1
        ok = idx >= 0
        if not average_inputs:
            U[ok] = cmd_u[idx[ok]]
        run[ok], armed[ok] = rules["run"][idx[ok]], rules["armed"][idx[ok]]
    return Recording(
        time=time_,
        inputs=U,
        states=X,
        accel=acc,
        extra={"rotor_run": run, "armed": armed},
        source=where,
        meta={"format": "tlog", "states": states},
    )
