"""Where the two lockstep processes run: one CPU shared or any CPU, chosen by load; BLAS without
worker threads in both (their spinning would hold the CPU the other process needs)."""

from __future__ import annotations

import os
import socket
import subprocess
import sys

import pytest

from heli_sitl.harness.fly import pin_by_load
from heli_sitl.harness.launch import start_sitl


@pytest.mark.parametrize(
    ("n_cpu", "load", "pin"),
    [(1, 0.0, True), (2, 0.2, False), (2, 0.99, False), (2, 1.5, True), (8, 5.0, False), (8, 7.5, True)],
)
def test_pinned_when_the_machine_is_busy(n_cpu, load, pin):
    assert pin_by_load(n_cpu, load) is pin


def _threads(pid: int) -> int:
    return len(os.listdir(f"/proc/{pid}/task"))


def test_the_sitl_starts_no_blas_workers_unless_asked(monkeypatch):
    monkeypatch.delenv("OMP_NUM_THREADS", raising=False)
    counts = {}
    for setting in (None, "2"):
        if setting is None:
            monkeypatch.delenv("OPENBLAS_NUM_THREADS", raising=False)
        else:
            monkeypatch.setenv("OPENBLAS_NUM_THREADS", setting)  # the user's value wins
        p = start_sitl("--speed", "max", "--no-zenoh")  # returns once it listens: numpy loaded
        try:
            counts[setting] = _threads(p.proc.pid)
        finally:
            p.kill()
    assert counts[None] == 1  # the main thread alone
    assert counts["2"] > counts[None]


def test_the_autopilot_starts_no_blas_workers(tmp_path, monkeypatch):
    monkeypatch.delenv("OPENBLAS_NUM_THREADS", raising=False)
    monkeypatch.delenv("OMP_NUM_THREADS", raising=False)
    path = tmp_path / "sitl.sock"
    listener = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    listener.bind(str(path))
    listener.listen(1)
    listener.settimeout(60.0)
    p = subprocess.Popen(
        [sys.executable, "-m", "autopilot", "--no-gcs", "--unix", str(path)],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
    )  # fmt: skip
    try:
        conn, _ = listener.accept()  # it connects once its controller is derived: numpy loaded
        assert _threads(p.pid) == 1
        conn.close()
    finally:
        listener.close()
        p.kill()
        p.wait(10)
