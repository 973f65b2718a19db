"""``heli-sitl fly --autopilot CMD``: the harness flies and scores any autopilot that speaks the PX4
simulator protocol and MAVLink to ground stations, and reports one that does not start, connect,
beat or live; ``--vehicle FILE`` flies another vehicle. Real processes over real sockets."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PLAN = ROOT / "missions" / "takeoff_land.plan"
# the bundled autopilot as a foreign one: its own command line, TCP to the SITL's port, its
# ground-station link to the harness's port, no heartbeat synchronisation (the harness's commands
# land whenever they arrive, as with any autopilot that does not wait for its ground station)
BUNDLED = (
    "{python} -m autopilot --host {sim_host} --port {sim_port} --gcs-bind 0 "
    "--gcs-target {gcs_host}:{gcs_port} --log {log_dir}/own-log"
)


def _fly(*args: str, timeout: float = 600) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "heli_sitl", "fly", *args],
        capture_output=True, text=True, timeout=timeout, cwd=ROOT,
    )  # fmt: skip


def _foreign(cmd: str, *args: str) -> subprocess.CompletedProcess:
    """``fly`` of the takeoff_land mission with ``--autopilot cmd`` on free ports."""
    return _fly(str(PLAN), "--autopilot", cmd, "--sim-port", "0", "--gcs-port", "0", *args)


def _one_line_error(r: subprocess.CompletedProcess, *words: str) -> None:
    assert r.returncode == 2, r.stdout[-2000:] + r.stderr[-2000:]
    assert r.stderr.count("\n") == 1, r.stderr
    assert "Traceback" not in r.stderr
    for w in words:
        assert w in r.stderr, r.stderr


def test_another_autopilot_command_flies_and_is_scored_from_truth(tmp_path):
    """The mission, its scenario, expectations and baseline, flown by an autopilot the harness only
    knows by its command line; the scoring comes from the SITL's truth and the ground station."""
    log = tmp_path / "log"
    r = _foreign(BUNDLED, "--json", "--log", str(log))
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-2000:]
    m = json.loads(r.stdout)
    assert m["failures"] == [] and m["autopilot"] == BUNDLED
    names = [e["name"] for e in m["events"]]
    for a, b in (("armed", "takeoff"), ("takeoff", "touchdown"), ("touchdown", "disarmed")):
        assert names.index(a) < names.index(b), names
    assert "AUTO.MISSION" in [e["detail"] for e in m["events"] if e["name"] == "mode"]
    assert m["liftoff_delay_s"] >= 8.0  # the rotor's 8 s run-up before the skids leave the ground
    for k in ("est_attitude_rms_deg", "est_position_rms_m", "touchdown_speed_ms", "land_error_m"):
        assert 0.0 <= m[k] < 1.0, k
    assert m["sitl"]["lockstep_steps"] > 5000 and m["sitl"]["autopilot_cpu_us_per_frame"] > 0
    # the autopilot got its ports and directory from the placeholders: it logged where it was told
    assert (log / "own-log" / "flight.csv").is_file()
    # the two records are the whole score: read back from the files, they give the same metrics
    from autopilot.mission import read_plan
    from heli_sitl.harness import record
    from heli_sitl.harness.metrics import flight_metrics

    again = flight_metrics(
        record.load(log, record.scenario_home(PLAN.with_suffix(".scenario.toml"))), read_plan(PLAN)[0]
    )
    for k in (
        "flight_time_s",
        "touchdown_speed_ms",
        "land_error_m",
        "est_position_rms_m",
        "est_attitude_rms_deg",
    ):
        assert again[k] == m[k], k
    assert again["events"] == m["events"]


def test_an_autopilot_that_exits_at_start_is_reported_in_one_line():
    cmd = "{python} -c \"import sys; print('no vehicle configured'); sys.exit(3)\""
    r = _foreign(cmd)
    _one_line_error(r, "flight failed: the autopilot exited at start: no vehicle configured")


def test_an_autopilot_that_never_connects_is_reported_at_the_timeout():
    r = _foreign("sleep 60", "--connect-timeout", "3")
    _one_line_error(r, "flight failed: the autopilot did not connect within 3 s")


def test_an_autopilot_that_dies_after_connecting_is_reported():
    """It connects to the SITL's port, takes one sensor frame and exits with status 5."""
    cmd = (
        "{python} -c \"import socket, sys; s = socket.create_connection(('{sim_host}', {sim_port})); "
        's.recv(100); sys.exit(5)"'
    )
    r = _foreign(cmd, "--connect-timeout", "20")
    _one_line_error(r, "flight failed: the autopilot exited (status 5)")


def test_an_autopilot_that_never_talks_to_the_ground_station_is_reported():
    code = "import socket, time; socket.create_connection(('{sim_host}', {sim_port})); time.sleep(60)"
    cmd = f'{{python}} -c "{code}"'
    r = _foreign(cmd, "--connect-timeout", "4")
    _one_line_error(r, "flight failed: no heartbeat from the autopilot within 4 s")


def test_a_bad_autopilot_command_is_refused_before_anything_starts():
    r = _fly(str(PLAN), "--autopilot", "px4 -i {instance} --sim {simport}")
    _one_line_error(r, "unknown placeholder {simport}", "{sim_port}")
    r = _fly(str(PLAN), "--autopilot", "px4 'unclosed")
    _one_line_error(r, "--autopilot")
    r = _fly(str(PLAN), "--sim-port", "4561")
    _one_line_error(r, "--sim-port applies to --autopilot")


def test_fly_flies_the_vehicle_file_it_is_given(tmp_path):
    """--vehicle goes to the SITL: it flies the file's effects (and says so); the autopilot keeps
    its own tuning. A bad vehicle file is one line before anything starts."""
    from heli_sitl.model.params import DEFAULT_VEHICLE

    v = tmp_path / "delayed.toml"
    v.write_text(DEFAULT_VEHICLE.read_text() + '\n[[effects]]\nname = "actuator_delay"\ndelta_lon_s = 0.04\n')
    log = tmp_path / "log"
    r = _fly(str(PLAN), "--json", "--vehicle", str(v), "--log", str(log), "--no-baseline")
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-2000:]
    assert "flying with effects: actuator_delay" in (log / "sitl.out").read_text()
    assert json.loads(r.stdout)["failures"] == []
    bad = tmp_path / "bad.toml"
    bad.write_text(DEFAULT_VEHICLE.read_text() + '\n[[effects]]\nname = "warp_drive"\n')
    _one_line_error(_fly(str(PLAN), "--vehicle", str(bad)), "warp_drive")
    _one_line_error(_fly(str(PLAN), "--vehicle", str(tmp_path / "none.toml")), "no such vehicle file")
