"""The launcher (heli_sitl.harness.launch) on the real processes: handles and ports from the SITL's
own announcements, and children tied to their parent."""

from __future__ import annotations

import os
import signal
import time

import pytest
from _procs import alive, children

from heli_sitl.harness.launch import start_announcing, start_pair

# `heli-sitl run`'s well-known ports (4560, 18570, 14550, 14540 for instance 0, and instance 9's):
# these modules run one after another in one test worker (tests/conftest.py)
pytestmark = pytest.mark.xdist_group("well-known ports")


def test_a_pair_reports_its_address_events_and_both_cpu_figures(tmp_path):
    pair = start_pair(
        ["--speed", "max", "--no-zenoh", "--duration", "4"], ["--no-gcs"], unix_path=tmp_path / "sitl.sock",
        sitl_console=tmp_path / "sitl.out", autopilot_console=tmp_path / "ap.out",
    )  # fmt: skip
    try:
        assert pair.sitl.address == f"unix:{tmp_path / 'sitl.sock'}" and pair.sitl.port == 0
        assert pair.sitl.vehicle_id == "helion"
        pair.sitl.proc.wait(120)  # the SITL ends after 4 s of simulated time
        summary = pair.stop()
    finally:
        pair.kill()
    assert summary["sim_time_s"] == 4.0 and summary["lockstep_steps"] + summary["freewheel_steps"] == 1000
    kinds = [e["event"] for e in pair.sitl.events]
    assert kinds[:3] == ["listening", "client", "lockstep"] and kinds[-1] == "summary"
    assert summary["cpu_us_per_step"] > 0 and summary["autopilot_cpu_us_per_frame"] > 0
    assert "listening on unix:" in (tmp_path / "sitl.out").read_text()  # the console is for people


def test_killing_run_with_sigkill_takes_both_children_with_it():
    """``kill -9`` of ``heli-sitl run`` gives its children no chance to be told: they go with it."""
    run = start_announcing("heli-sitl run", ["heli_sitl", "run", "--speed", "max", "--no-zenoh",
                                             "--instance", "7"], "ready", timeout=120.0)  # fmt: skip
    try:
        assert run.ready["sitl"] == "127.0.0.1:4567" and run.ready["gcs_port"] == 14557
        kids = children(run.pid)
        assert len(kids) == 2 and all(alive(k) for k in kids)
        os.kill(run.pid, signal.SIGKILL)
        run.proc.wait(10)
        deadline = time.monotonic() + 20.0
        while any(alive(k) for k in kids) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert not any(alive(k) for k in kids), "a child outlived its killed parent"
    finally:
        run.kill()
