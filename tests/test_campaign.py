"""Campaigns on a real engine: a 12-flight campaign on a 2-worker Dask LocalCluster on loopback,
interrupted as a terminal's Ctrl-C does and resumed; the table, the report and a run's replay; runs
killed at their time limit with their whole process group; the table's journal and CSV form.

Flights are `heli-sitl fly missions/takeoff_land.plan` (about 30 s of simulated time, a few seconds
each at --speed max), the shortest mission that takes off and lands.
"""

from __future__ import annotations

import html.parser
import json
import os
import re
import shlex
import signal
import subprocess
import sys
import threading
import time
import tomllib
from pathlib import Path

import psutil
import pytest

from heli_sitl.harness.campaign import runner
from heli_sitl.harness.campaign import spec as S
from heli_sitl.harness.campaign.table import ResultTable, make_row, read_table

ROOT = Path(__file__).resolve().parents[1]
MISSIONS = ROOT / "missions"
LIMITS = tomllib.loads((MISSIONS / "takeoff_land.expect.toml").read_text())
SPEC12 = f"""
name = "t12"
kind = "fly"
missions_dir = "{MISSIONS}"
timeout_s = 400
[axes]
missions = ["takeoff_land"]
seeds = {{ count = 6, start = 1 }}
turbulence_sigma_m_s = [0.0, 0.25]
"""
LOOPBACK = {"127.0.0.1", "::1"}
PROGRESS = re.compile(r"^campaign t12: (\d+)/12 done, (\d+) failed, (\d+) running, .* ETA ")


def _cmdline(p: psutil.Process) -> list[str]:
    try:
        return p.cmdline()
    except (psutil.NoSuchProcess, psutil.ZombieProcess, psutil.AccessDenied):
        return []


def _tree(pid: int) -> list[psutil.Process]:
    try:
        root = psutil.Process(pid)
        return [root, *root.children(recursive=True)]
    except psutil.NoSuchProcess:
        return []


def _listening(procs: list[psutil.Process]) -> list[tuple[str, str]]:
    """(process name, local address) of every listening TCP and bound UDP socket of ``procs``."""
    out = []
    for p in procs:
        try:
            conns = p.net_connections(kind="inet")
        except (psutil.NoSuchProcess, psutil.AccessDenied):
            continue
        for c in conns:
            if c.status == psutil.CONN_LISTEN or (c.type == 2 and not c.raddr):  # 2: SOCK_DGRAM
                out.append((" ".join(_cmdline(p)[1:4]), c.laddr.ip))
    return out


def _alive(seen: dict[int, float]) -> list[int]:
    left = []
    for pid, created in seen.items():
        try:
            if psutil.Process(pid).create_time() == created:
                left.append(pid)
        except psutil.NoSuchProcess:
            pass
    return left


def _wait_gone(seen: dict[int, float], timeout: float = 30.0) -> list[int]:
    end = time.monotonic() + timeout
    while (left := _alive(seen)) and time.monotonic() < end:
        time.sleep(0.2)
    return left


def _journal(out: Path) -> list[dict]:
    p = out / "results.jsonl"
    return [json.loads(line) for line in p.read_text().splitlines()] if p.is_file() else []


class _Html(html.parser.HTMLParser):
    def __init__(self) -> None:
        super().__init__()
        self.tables = 0
        self.imgs: list[str] = []
        self.codes: list[str] = []
        self._code = False

    def handle_starttag(self, tag, attrs):
        self.tables += tag == "table"
        if tag == "img":
            self.imgs.append(dict(attrs)["src"])
        self._code = tag == "code"

    def handle_data(self, data):
        if self._code:
            self.codes.append(data)

    def handle_endtag(self, tag):
        self._code = False


def test_local_campaign_interrupted_resumed_table_report_replay(tmp_path):
    spec = tmp_path / "t12.toml"
    spec.write_text(SPEC12)
    campaign = S.load(spec)
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "heli_sitl", "campaign", str(spec), "--out", str(out), "--workers", "2"]
    err = open(tmp_path / "stderr1", "w+")
    # its own process group, as a terminal gives a command, with Ctrl-C's default disposition (a shell
    # that starts pytest in the background ignores SIGINT, and children inherit that)
    proc = subprocess.Popen(
        cmd, stdout=subprocess.DEVNULL, stderr=err, text=True, start_new_session=True,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )  # fmt: skip
    seen: dict[int, float] = {}
    sockets: list[tuple[str, str]] = []
    try:
        deadline = time.monotonic() + 600
        while len(_journal(out)) < 4:
            assert proc.poll() is None, (tmp_path / "stderr1").read_text()
            assert time.monotonic() < deadline, "no 4 runs within 600 s"
            procs = _tree(proc.pid)
            for p in procs:
                try:
                    seen.setdefault(p.pid, p.create_time())
                except psutil.NoSuchProcess:
                    pass
            if any("heli_sitl" in " ".join(c) and "sim" in c for c in map(_cmdline, procs)):
                sockets += _listening(procs)
            time.sleep(0.3)
        # what a terminal's Ctrl-C does: SIGINT to the foreground process group
        os.killpg(proc.pid, signal.SIGINT)
        rc = proc.wait(timeout=120)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    err.seek(0)
    lines = err.read().splitlines()
    assert rc == 130, lines
    assert "Traceback" not in "\n".join(lines)
    other = [ln for ln in lines if not PROGRESS.match(ln) and not ln.startswith("  ")]
    assert len(other) == 1 and other[0].startswith("heli-sitl: interrupted: ") and "--resume" in other[0], (
        lines
    )
    # every socket of the scheduler, the workers and the flights listens on loopback
    assert sockets and {ip for _, ip in sockets} <= LOOPBACK, sockets
    assert any(
        "distributed" in name or "multiprocessing" in name or "heli_sitl" in name for name, _ in sockets
    )
    # the runs' processes (guards, fly, SITL, autopilot) and the workers are gone with the campaign
    assert not _wait_gone(seen), [_cmdline(psutil.Process(p)) for p in _alive(seen)]

    first = _journal(out)
    ids = {r.run_id for r in campaign.runs}
    assert (
        len(first) >= 4
        and len({r["run_id"] for r in first}) == len(first)
        and {r["run_id"] for r in first} <= ids
    )
    assert len(read_table(out / "results.parquet")) == len(first)

    # --resume runs only what is missing; the rows already there stay as they were
    res = subprocess.run([*cmd, "--resume"], capture_output=True, text=True, timeout=900)
    assert res.returncode in (0, 1), res.stderr
    assert "12/12 done" in res.stderr and "Traceback" not in res.stderr
    rows = _journal(out)
    assert len(rows) == 12 and {r["run_id"] for r in rows} == ids
    assert rows[: len(first)] == first
    table = read_table(out / "results.parquet")
    assert sorted(r["run_id"] for r in table) == sorted(ids)
    assert {(r["seed"], r["turbulence_sigma_m_s"]) for r in table} == {
        (s, t) for s in range(1, 7) for t in (0.0, 0.25)
    }
    by_worker: dict[str, set[str]] = {}
    for r in rows:
        by_worker.setdefault(r["worker"], set()).add(r["cpus"])
        assert r["status"] in ("pass", "fail", "crash"), r
        assert isinstance(r["seed"], int) and isinstance(r["passed"], bool)
        assert r["worker"].startswith("tcp://127.0.0.1:")
        # pass/fail against the mission's own expectations (takeoff_land.expect.toml)
        over = r.get("m_touchdown_speed_ms", 0.0) > LIMITS["limits"]["touchdown_speed_ms"]
        late = r.get("m_flight_time_s", 0.0) > LIMITS["max_time_s"]
        if r["status"] == "pass":
            assert not over and not late and json.loads(r["failures"]) == []
        if over:
            assert not r["passed"] and "touchdown_speed_ms" in r["failures"]
        if r["status"] in ("pass", "fail"):
            ratio = r["m_touchdown_speed_ms"] / LIMITS["limits"]["touchdown_speed_ms"]
            assert r["m_limit_ratio_max"] == pytest.approx(ratio)
    # one worker per core: each worker's runs kept to their own CPU, the two workers on two CPUs
    if len(os.sched_getaffinity(0)) >= 2:
        assert all(len(c) == 1 for c in by_worker.values()), by_worker
        resumed = {r["worker"]: r["cpus"] for r in rows[len(first) :]}
        assert len(set(resumed.values())) == len(resumed), resumed

    # the report: tables, every image loads, the worst runs with their replay commands
    page = out / "report" / "index.html"
    doc = _Html()
    doc.feed(page.read_text())
    assert doc.tables >= 4 and doc.imgs
    for src in doc.imgs:
        assert (page.parent / src).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", src
    assert "pass_rate.png" in doc.imgs and "metrics_turbulence_sigma_m_s.png" in doc.imgs
    text = page.read_text()
    assert (
        "turbulence_sigma_m_s=0.25</td><td>6</td>" in text and "turbulence_sigma_m_s=0</td><td>6</td>" in text
    )
    replays = [c for c in doc.codes if c.startswith("heli-sitl fly ")]
    alone = [c for c in doc.codes if c.startswith("heli-sitl campaign ") and " --run " in c]
    assert len(replays) == len(alone) == 10

    # the first worst run replayed alone with its own command: the same flight
    argv = shlex.split(replays[0])
    run_id = alone[0].rsplit(" ", 1)[1]
    row = next(r for r in rows if r["run_id"] == run_id)
    rep = subprocess.run([sys.executable, "-m", "heli_sitl", *argv[1:]], capture_output=True, text=True,
                         timeout=600, cwd=os.getcwd())  # fmt: skip
    report = json.loads(rep.stdout[rep.stdout.index("{") :])
    assert report["mission"] == "takeoff_land.plan"
    metrics, _ = runner.fly_metrics(report, LIMITS["limits"])
    # heli-sitl fly's guarantee (docs/harness.md): same seed, lockstep from frame 0, same flight. The
    # link's counts are not the flight: the frames answered until the harness stopped the SITL after
    # the disarm (in wall time), and the re-sends and stale answers a busy machine causes
    counts = ("lockstep_steps", "resends", "stale_answers")
    assert metrics["freewheel_steps"] == row["m_freewheel_steps"] == 0
    assert {k: v for k, v in metrics.items() if k not in counts} == {
        k.removeprefix("m_"): v for k, v in row.items() if k.startswith("m_") and k[2:] not in counts
    }


def _identify_payload(tmp_path: Path, timeout_s: float) -> dict:
    text = f"""kind = "identify"
timeout_s = {timeout_s}
[missions.sweeps20]
duration_s = 20.0
[axes]
missions = ["sweeps20"]
seeds = [3]
"""
    (tmp_path / "i.toml").write_text(text)
    return S.load(tmp_path / "i.toml").runs[0].payload


def test_identify_run_is_deterministic(tmp_path):
    payload = _identify_payload(tmp_path, 300)
    a, b = runner.execute(payload), runner.execute(payload)
    assert a["status"] == b["status"] and a["metrics"] == b["metrics"]
    assert {"L_bs", "M_as", "tau_e", "J_ave", "L_bs_error_pct"} <= set(a["metrics"])


def test_time_limit_kills_the_whole_flight(tmp_path):
    """A flight past the run's time limit: recorded as a timeout, its SITL and autopilot gone."""
    spec = tmp_path / "t.toml"
    spec.write_text(SPEC12.replace("timeout_s = 400", "timeout_s = 4"))
    payload = S.load(spec).runs[0].payload
    seen: dict[int, float] = {}
    names: set[str] = set()
    box: dict = {}
    t = threading.Thread(target=lambda: box.update(runner.execute(payload)))
    t.start()
    me = psutil.Process()
    while t.is_alive():
        for p in me.children(recursive=True):
            try:
                seen.setdefault(p.pid, p.create_time())
                names.add(" ".join(_cmdline(p)[1:5]))
            except psutil.NoSuchProcess:
                pass
        time.sleep(0.1)
    t.join()
    assert box["status"] == "timeout" and "time limit of 4 s" in box["reason"]
    assert 3.5 < box["wall_s"] < 20.0
    assert any("heli_sitl sim" in n for n in names) or any("heli_sitl fly" in n for n in names), names
    assert not _wait_gone(seen, 10.0)


def test_journal_records_each_run_once_and_csv_without_pyarrow(tmp_path):
    labels = {"mission": "m", "seed": 1}
    rows = [
        make_row("fly", labels, {"run_id": "a1", "status": "pass", "metrics": {"x_m": 1.5}, "wall_s": 2.0}),
        make_row("fly", {**labels, "seed": 2}, {"run_id": "b2", "status": "crash", "reason": "crash: tilt"}),
    ]
    t = ResultTable(tmp_path, parquet=False)
    assert t.add(rows[0]) and t.add(rows[1]) and not t.add(rows[0])
    t.close()
    with open(tmp_path / "results.jsonl", "a") as fh:  # a write cut short by a kill
        fh.write('{"run_id": "c3", "sta')
    again = ResultTable(tmp_path, parquet=False)
    assert list(again.rows) == ["a1", "b2"] and again.torn == 1 and "a1" in again
    again.close()
    csv_rows = read_table(tmp_path / "results.csv")
    assert [r["run_id"] for r in csv_rows] == ["a1", "b2"]
    assert csv_rows[0]["m_x_m"] == "1.5" and csv_rows[1]["m_x_m"] == "" and csv_rows[1]["status"] == "crash"
    assert csv_rows[1]["passed"] == "False" and csv_rows[0]["passed"] == "True"


def test_diagnose_scoring():
    delay = {"name": "actuator_delay", "delta_lon_s": 0.04, "delta_lat_s": 0.04}

    def answer(*effects):
        return {"effects": [{"name": n, "parameters": p, "held_out_improvement": 0.5} for n, p in effects]}

    s = runner.diagnose_score([delay], {}, answer(("actuator_delay", {"delta_lon_s": 0.05})))
    assert s["correct"] and s["metrics"]["main_error_pct"] == pytest.approx(25.0)
    s = runner.diagnose_score(
        [delay], {}, answer(("servo_lag", {}), ("actuator_delay", {"delta_lon_s": 0.04}))
    )
    assert not s["correct"] and "main_error_pct" not in s["metrics"] and s["metrics"]["named_count"] == 2
    assert runner.diagnose_score([], {}, answer())["correct"]
    assert not runner.diagnose_score([], {}, answer(("wind", {})))["correct"]
    s = runner.diagnose_score([], {"m": 11.0}, answer(("parameter:m", {"m": 10.45})))
    assert s["correct"] and s["metrics"]["main_error_pct"] == pytest.approx(-5.0)
    wind = {"name": "wind", "wind_n_m_s": 3.0, "wind_e_m_s": 4.0}
    s = runner.diagnose_score([wind], {}, answer(("wind", {"wind_n_m_s": 3.0, "wind_e_m_s": 3.0})))
    assert s["metrics"]["main_error_pct"] == pytest.approx(20.0)  # |(0, -1)| / |(3, 4)|


def test_diagnose_run_flies_a_concealed_effect_and_scores_the_diagnosis(tmp_path):
    (tmp_path / "d.toml").write_text(
        'kind = "diagnose"\n[missions.short]\nduration_s = 16.0\nturbulence_m_s = 0.1\n'
        "[effects.delay]\nactuator_delay = { delta_lat_s = 0.06, delta_lon_s = 0.06 }\n"
        '[axes]\nmissions = ["short"]\nseeds = [7]\neffects = ["delay"]\n'
    )
    (run,) = S.load(tmp_path / "d.toml").runs
    r = runner.execute(run.payload)
    named = r["facts"]["named"].split(",") if r["facts"]["named"] else []
    # pass exactly when the diagnosis named the concealed effect first
    assert r["status"] == ("pass" if named[:1] == ["actuator_delay"] else "fail"), r
    assert r["facts"]["expected"] == "actuator_delay" and r["metrics"]["named_count"] == len(named)
    if r["status"] == "pass":
        assert abs(r["metrics"]["main_error_pct"]) < 100.0
