"""The lockstep link over a Unix-domain socket (``heli-sitl sim --unix``, ``heli-autopilot --unix``).

The same byte stream as TCP: the same seed and the same answers give the same frames on either
transport; the socket file is replaced when stale and removed at a clean stop.
"""

from __future__ import annotations

import socket
import subprocess
import sys

from autopilot.sim_link import SimLink
from heli_sitl.harness.launch import start_sitl
from heli_sitl.mavlink.dialect import MSG_HIL_SENSOR

FLAT = 0.075 / 0.165  # delta_col of zero collective pitch (theta_col_0 / -K_col, Table 3)
ARGS = ("--speed", "max", "--no-zenoh", "--seed", "7")


def _lockstep_frames(link: SimLink, n: int) -> list[bytes]:
    """Answer HIL_SENSOR frames with fixed controls (rotor running) until ``n`` frames of distinct
    times were answered and the frame after them came (so the SITL applied the n answers; a copy it
    re-sent while this client was descheduled is answered but not counted); every frame's bytes."""
    frames: list[bytes] = []
    times: set[int] = set()
    while len(times) <= n:
        for m in link.receive(timeout=10.0):
            frames.append(m.get_msgbuf())
            if m.get_msgId() == MSG_HIL_SENSOR:
                times.add(m.time_usec)
                if len(times) <= n:
                    link.send_actuators(m.time_usec, (0.02, -0.01, FLAT, 0.05, 1.0), True, 0)
    return frames


def _sensor_frames(frames: list[bytes]) -> list[bytes]:
    """The HIL_SENSOR frames after the first answer, each time once, without the sequence byte."""
    hs = [f for f in frames if f[7] | f[8] << 8 | f[9] << 16 == MSG_HIL_SENSOR]
    out, seen = [], set()
    for f in hs[1:]:
        if f[10:18] not in seen:  # a frame re-sent after 0.2 s without an answer (a busy machine): once
            seen.add(f[10:18])
            out.append(f[:4] + f[5:])
    return out


def _flight(tmp_path, unix: bool) -> tuple[list[bytes], dict]:
    """600 answered frames on one transport, from a start without freewheeling (a busy machine can
    delay the first answer past a frame; such a start is flown again, up to eight times)."""
    for _ in range(8):
        path = tmp_path / "sitl.sock"
        p = start_sitl(*ARGS, unix_path=path) if unix else start_sitl(*ARGS)
        try:
            if unix:
                assert p.port == 0 and path.is_socket()
                link = SimLink(unix_path=str(path), connect_timeout=10.0)
                assert link.sock.family == socket.AF_UNIX
            else:
                link = SimLink(port=p.port, connect_timeout=10.0)
            frames = _lockstep_frames(link, 600)
            link.close()
            summary = p.stop()
        finally:
            p.kill()
        if unix:
            assert not path.exists()  # removed at the clean stop
        if summary["freewheel_steps"] == 0:
            return frames, summary
    raise AssertionError(f"every start freewheeled: {summary}")


def test_unix_socket_carries_the_same_lockstep_as_tcp(tmp_path):
    over_unix, s_unix = _flight(tmp_path, unix=True)
    over_tcp, s_tcp = _flight(tmp_path, unix=False)
    a, b = _sensor_frames(over_unix), _sensor_frames(over_tcp)
    assert len(a) == len(b) >= 590
    assert a == b
    # the rotor ran and the readings moved: the comparison is of live frames, not frozen ones
    assert len(set(a)) == len(a)
    assert s_unix["lockstep_steps"] >= 599 and s_tcp["lockstep_steps"] >= 599


def test_a_stale_socket_file_is_replaced(tmp_path):
    path = tmp_path / "sitl.sock"
    stale = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    stale.bind(str(path))  # a socket file nobody listens on (a run that was killed)
    stale.close()
    p = start_sitl(*ARGS, unix_path=path)
    try:
        link = SimLink(unix_path=str(path), connect_timeout=10.0)
        assert len(_lockstep_frames(link, 20)) >= 20
        link.close()
        s = p.stop()
        assert s["lockstep_steps"] + s["freewheel_steps"] >= 20 and s["lockstep_steps"] >= 10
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
