"""``heli-sitl run`` as a real process: banner, a heartbeat on the GCS port, a clean stop on Ctrl-C."""

from __future__ import annotations

import os

os.environ["MAVLINK20"] = "1"
os.environ.setdefault("MAVLINK_DIALECT", "common")

import signal
import socket
import subprocess
import sys
import time

import pytest
from _procs import alive, children
from pymavlink.dialects.v20 import common as mavlink

# `heli-sitl run`'s well-known ports (4560, 18570, 14550, 14540 for instance 0, and instance 9's):
# these modules run one after another in one test worker (tests/conftest.py)
pytestmark = pytest.mark.xdist_group("well-known ports")


def _banner(proc: subprocess.Popen, timeout: float = 90.0) -> str:
    lines = []
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        line = proc.stdout.readline()
        assert line, "heli-sitl run ended before its banner"
        lines.append(line)
        if "Ctrl-C" in line:
            return "".join(lines)
    raise AssertionError("no banner")


def _heartbeat(sock: socket.socket, timeout: float = 30.0):
    mav = mavlink.MAVLink(None)
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        try:
            data, _ = sock.recvfrom(65536)
        except TimeoutError:
            continue
        for m in mav.parse_buffer(data) or []:
            if m.get_type() == "HEARTBEAT":
                return m
    raise AssertionError("no HEARTBEAT")


def test_run_prints_how_to_connect_serves_the_gcs_port_and_stops_on_ctrl_c():
    gcs = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    gcs.bind(("127.0.0.1", 14550))  # where a ground station listens
    gcs.settimeout(0.5)
    proc = subprocess.Popen(
        [sys.executable, "-m", "heli_sitl", "run", "--speed", "max"],
        stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True,
    )  # fmt: skip
    try:
        text = _banner(proc)
        assert "UDP 14550" in text and "14540" in text
        assert "heli_sitl/helion/state" in text
        kids = children(proc.pid)
        assert len(kids) == 2 and all(alive(k) for k in kids)
        # a HEARTBEAT of the autopilot (helicopter, PX4) arrives on 14550 without asking
        hb = _heartbeat(gcs, 90.0)
        assert hb.type == mavlink.MAV_TYPE_HELICOPTER
        assert hb.autopilot == mavlink.MAV_AUTOPILOT_PX4
        proc.send_signal(signal.SIGINT)
        assert proc.wait(timeout=30) == 130  # Ctrl-C
        assert not any(alive(k) for k in kids), "a child outlived heli-sitl run"
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        gcs.close()


def test_run_refuses_a_bad_speed_with_one_line():
    r = subprocess.run(
        [sys.executable, "-m", "heli_sitl", "run", "--speed", "fast"],
        capture_output=True, text=True, timeout=60,
    )  # fmt: skip
    assert r.returncode == 2
    assert r.stderr.strip().count("\n") == 0 and "--speed" in r.stderr


def test_instance_moves_every_port_and_a_second_copy_is_refused_in_one_line():
    n = 3
    gcs = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    gcs.bind(("127.0.0.1", 14550 + n))
    gcs.settimeout(0.5)
    cmd = [sys.executable, "-m", "heli_sitl", "run", "--speed", "max", "--instance", str(n)]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    try:
        text = _banner(proc)
        assert "SITL 127.0.0.1:4563" in text and "UDP 14553" in text and "UDP 14543" in text
        assert "heli_sitl/helion-3/state" in text
        assert _heartbeat(gcs).type == mavlink.MAV_TYPE_HELICOPTER  # the autopilot sends to 14553
        second = subprocess.run(cmd, capture_output=True, text=True, timeout=60)
        assert second.returncode == 2
        err = second.stderr.strip()
        assert err.count("\n") == 0 and "Traceback" not in err
        assert "127.0.0.1:4563 is already in use" in err and "--instance 4" in err
        assert proc.poll() is None  # the first copy runs on
        _heartbeat(gcs)
        proc.send_signal(signal.SIGINT)
        assert proc.wait(timeout=30) == 130  # Ctrl-C
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        gcs.close()


def test_run_names_a_taken_gcs_link_port_in_one_line():
    holder = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    holder.bind(("127.0.0.1", 18570 + 5))  # e.g. a PX4 SITL instance 5
    try:
        r = subprocess.run(
            [sys.executable, "-m", "heli_sitl", "run", "--instance", "5"],
            capture_output=True, text=True, timeout=60,
        )  # fmt: skip
    finally:
        holder.close()
    assert r.returncode == 2
    err = r.stderr.strip()
    assert err.count("\n") == 0 and "UDP port 127.0.0.1:18575 is already in use" in err
