"""Closed loop over the real link: spool up on the ground, take off, hover with trim feed-forward.

The test client is a minimal stabilizing loop (attitude, rate, height and position feedback from
HIL_STATE_QUATERNION) around the model's hover trim; the SITL process is the real ``heli-sitl sim``.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from heli_sitl.harness.client import SimClient
from heli_sitl.harness.launch import start_sitl
from heli_sitl.mavlink.dialect import MSG_HIL_STATE_QUATERNION, mavlink
from heli_sitl.model.frames import geodetic_to_ned, quat_to_euler
from heli_sitl.model.trim import trim

HOME = (1.2966, 103.7764, 25.0)
FLAT = 0.075 / 0.165  # zero collective pitch (Table 3: theta_col_0 / -K_col)
K_A = -3.85  # yaw gyro gain (flight test): delta_ped commands a yaw rate K_a delta_ped


def _control(st, tr, h_ref: float, z_rest: float) -> list[float]:
    """Trim feed-forward plus attitude/rate, height and position feedback (heading 0)."""
    n, e, d = geodetic_to_ned(st.lat * 1e-7, st.lon * 1e-7, st.alt * 1e-3, *HOME)
    vn, ve, vd = st.vx / 100.0, st.vy / 100.0, st.vz / 100.0
    phi, theta, psi = quat_to_euler(np.array(st.attitude_quaternion))
    p, q = st.rollspeed, st.pitchspeed
    th_ref = tr.x[10] + float(np.clip(0.15 * n + 0.25 * vn, -0.2, 0.2))
    ph_ref = tr.x[9] + float(np.clip(-0.15 * e - 0.25 * ve, -0.2, 0.2))
    h = z_rest - d
    u = [
        tr.u[0] + 0.8 * (ph_ref - phi) - 0.15 * p,
        tr.u[1] + 0.8 * (th_ref - theta) - 0.15 * q,
        tr.u[2] - (0.15 * (h_ref - h) + 0.2 * vd),
        2.0 * (0.0 - psi) / K_A,
    ]
    return [float(np.clip(v, -1, 1)) for v in u]


def test_spool_up_take_off_and_hover(helion, tmp_path):
    tr = trim(helion)
    scen = tmp_path / "quick.toml"
    scen.write_text("[rotor]\nrun_up_s = 3.0\n")
    p = start_sitl("--speed", "max", "--no-zenoh", "--scenario", str(scen))
    log = []
    try:
        c = SimClient(port=p.port)
        c.command_long(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, MSG_HIL_STATE_QUATERNION, 4000)
        _, hs = c.frame()
        st = None
        z_rest = None
        while hs.time_usec < 18_000_000:
            t = hs.time_usec * 1e-6
            if st is None or t < 3.5:
                u = [0.0, 0.0, FLAT, 0.0]
            else:
                u = _control(st, tr, min(1.5, t - 3.5), z_rest)
            c.send_controls(hs.time_usec, u, run=True)
            others, hs = c.frame(hs.time_usec)
            for m in others:
                if m.get_msgId() == MSG_HIL_STATE_QUATERNION:
                    st = m
                    d = HOME[2] - m.alt * 1e-3
                    z_rest = d if z_rest is None else z_rest
                    phi, theta, _ = quat_to_euler(np.array(m.attitude_quaternion))
                    log.append((m.time_usec * 1e-6, z_rest - d, phi, theta, m.lat, m.lon, *u))
        c.close()
    finally:
        p.kill()
    L = np.array(log)
    t, h = L[:, 0], L[:, 1]
    # on the skids while the rotor runs up at zero pitch
    assert np.all(np.abs(h[t < 3.4]) < 0.01)
    hold = t > 13.0
    assert np.all(np.abs(h[hold] - 1.5) < 0.1)
    assert np.all(np.abs(L[hold, 2]) < 0.1) and np.all(np.abs(L[hold, 3]) < 0.1)
    north = np.radians((L[hold, 4] - L[0, 4]) * 1e-7) * 6.3e6
    east = np.radians((L[hold, 5] - L[0, 5]) * 1e-7) * 6.3e6 * math.cos(math.radians(HOME[0]))
    assert np.max(np.hypot(north, east)) < 0.5
    # hovering on (close to) the trim inputs
    assert np.mean(L[hold, 8]) == pytest.approx(tr.u[2], abs=0.01)
