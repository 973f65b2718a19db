"""The lockstep link over a Unix-domain socket (``heli-sitl sim --unix``, ``heli-autopilot --unix``).

The same byte stream as TCP: the same seed and the same answers give the same frames on either
transport; the socket file is replaced when stale and removed at a clean stop.
"""

from __future__ import annotations

import socket
import subprocess
import sys

from autopilot.sim_link import SimLink
from heli_sitl.sim.launch import SimProcess
from heli_sitl.sim.mavlink_io import MSG_HIL_SENSOR

FLAT = 0.075 / 0.165  # delta_col of zero collective pitch (theta_col_0 / -K_col, Table 3)
ARGS = ("--speed", "max", "--no-zenoh", "--seed", "7")


def _lockstep_frames(link: SimLink, n: int) -> list[bytes]:
    """Answer ``n`` HIL_SENSOR frames with fixed controls (rotor running); every frame's bytes."""
    frames: list[bytes] = []
    answered = 0
    while answered < n:
        for m in link.receive(timeout=10.0):
            frames.append(m.get_msgbuf())
            if m.get_msgId() == MSG_HIL_SENSOR:
                link.send_actuators(m.time_usec, (0.02, -0.01, FLAT, 0.05, 1.0), True, 0)
                answered += 1
    return frames


def _sensor_frames(frames: list[bytes]) -> list[bytes]:
    """The HIL_SENSOR frames after the first answer, without the sequence byte (MAVLink 2 header)."""
    hs = [f for f in frames if f[7] | f[8] << 8 | f[9] << 16 == MSG_HIL_SENSOR]
    return [f[:4] + f[5:] for f in hs[1:]]


def test_unix_socket_carries_the_same_lockstep_as_tcp(tmp_path):
    path = tmp_path / "sitl.sock"
    unix = SimProcess(*ARGS, "--unix", str(path))
    try:
        assert unix.port == 0 and path.is_socket()
        link = SimLink(unix_path=str(path), connect_timeout=10.0)
        assert link.sock.family == socket.AF_UNIX
        over_unix = _lockstep_frames(link, 600)
        link.close()
        s_unix = unix.stop()
    finally:
        unix.kill()
    assert not path.exists()  # removed at the clean stop
    tcp = SimProcess(*ARGS)
    try:
        link = SimLink(port=tcp.port, connect_timeout=10.0)
        over_tcp = _lockstep_frames(link, 600)
        link.close()
        s_tcp = tcp.stop()
    finally:
        tcp.kill()
    a, b = _sensor_frames(over_unix), _sensor_frames(over_tcp)
    # the frames in flight when lockstep began differ with the wall clock: compare from the
    # frame both runs answered first in lockstep
    t_a = [int.from_bytes(f[9:17], "little") for f in a]
    t_b = [int.from_bytes(f[9:17], "little") for f in b]
    start = max(t_a[0], t_b[0])
    a, b = a[t_a.index(start) :], b[t_b.index(start) :]
    assert len(a) >= 500 and len(b) >= 500
    n = min(len(a), len(b))
    assert a[:n] == b[:n]
    # the rotor ran and the readings moved: the comparison is of live frames, not frozen ones
    assert len(set(a[:n])) == n
    assert s_unix["lockstep_steps"] >= 599 and s_tcp["lockstep_steps"] >= 599


def test_a_stale_socket_file_is_replaced(tmp_path):
    path = tmp_path / "sitl.sock"
    stale = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    stale.bind(str(path))  # a socket file nobody listens on (a run that was killed)
    stale.close()
    p = SimProcess(*ARGS, "--unix", str(path))
    try:
        link = SimLink(unix_path=str(path), connect_timeout=10.0)
        assert len(_lockstep_frames(link, 20)) >= 20
        link.close()
        assert p.stop()["lockstep_steps"] >= 19
    finally:
        p.kill()


def test_unix_socket_errors_are_one_line(tmp_path):
    missing = tmp_path / "no" / "such" / "dir" / "sitl.sock"
    r = subprocess.run(
        [sys.executable, "-m", "heli_sitl", "sim", "--unix", str(missing)],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "--unix" in lines[0] and "does not exist" in lines[0], r.stderr
    r = subprocess.run(
        [sys.executable, "-m", "autopilot", "--unix", str(missing), "--connect-timeout", "0.2", "--no-gcs"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert r.returncode != 0
    assert "cannot connect to the SITL at unix:" in r.stderr + r.stdout
    assert "Traceback" not in r.stderr
