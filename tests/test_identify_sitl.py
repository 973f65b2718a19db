"""Step 4 on sweeps flown in the SITL: ``heli-sitl sim`` in lockstep over MAVLink, a pilot client.

The SITL runs as its own process (the real server, TCP, MAVLink 2); the client is the stabilizing
pilot of heli_sitl.identify.sweeps, reading the simulated gyro and answering every frame. Scenario:
MIL-F-8785C light turbulence (W20 = 15 kt), the SITL's sensor noise. Oracles: Table 5 and the
eigenvalues the paper reports.
"""

from __future__ import annotations

import json
import re
import subprocess
import sys

import pytest
from _lockstep import stale_answers_explained

from heli_sitl.identify import flight, sitl_flight, sweeps
from heli_sitl.logs.csv import read_csv
from heli_sitl.recording import write_csv

CLI = [sys.executable, "-c", "import sys; from heli_sitl.cli import main; sys.exit(main())"]
TABLE5 = {"L_bs": 583.50, "M_as": 265.30, "tau_e": 0.299}
PAPER_EIG = (complex(-1.64, 23.89), complex(-1.70, 16.34))


@pytest.fixture(scope="module")
def sitl_sweeps(helion, tmp_path_factory):
    d = tmp_path_factory.mktemp("sitl")
    scen = d / "scenario.toml"
    scen.write_text('format = 1\nseed = 8\n[turbulence]\nintensity = "light"\n[rotor]\nrun_up_s = 3.0\n')
    args = ["sim", "--port", "0", "--speed", "max", "--no-zenoh", "--scenario", str(scen)]
    srv = subprocess.Popen([*CLI, *args], stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        port = None
        for _ in range(50):  # the server announces its port first
            line = srv.stdout.readline()
            m = re.search(r"listening on [\d.]+:(\d+)", line)
            if m:
                port = int(m.group(1))
                break
            if not line:
                break
        assert port is not None, "the SITL did not start"
        recs = sitl_flight.fly_sitl(
            helion,
            [sweeps.Sweep("delta_lat", duration_s=90.0), sweeps.Sweep("delta_lon", duration_s=90.0)],
            port,
        )
    finally:
        srv.terminate()
        log = srv.communicate(timeout=30)[0]
    paths = []
    for rec, name in zip(recs, ("lat", "lon"), strict=True):
        paths.append(d / f"sitl_{name}.csv")
        write_csv(rec, paths[-1])
    m = re.search(r"summary (\{.*\})", log)
    return paths, json.loads(m.group(1)) if m else {}


def test_sitl_flight_is_in_lockstep(sitl_sweeps):
    paths, summary = sitl_sweeps
    assert summary["lockstep_steps"] > 40000
    assert stale_answers_explained(summary)
    assert summary["diverged"] == 0 and summary["hard_landings"] == 0
    rec = read_csv(paths[0])
    assert rec.sample_period == pytest.approx(0.004)
    assert rec.time[-1] - rec.time[0] >= 90.0
    # it flew: hovering about 10 m above the ground
    assert -rec.column("z_n").max() > 5.0


def test_sitl_sweeps_identify_table5(helion, sitl_sweeps):
    recs = [read_csv(p) for p in sitl_sweeps[0]]
    link = flight.Linkage(helion["A_lon"], helion["B_lat"], helion["C_lon"], helion["D_lat"], helion["K_sb"])
    f = flight.identify_hover(recs, link)
    for k, v in TABLE5.items():
        assert f.values[k] == pytest.approx(v, rel=0.05), k
    assert f.J_ave < 100.0
    for k in flight.PARAM_NAMES:
        assert f.cr_percent[k] < 20.0, k
        assert f.insensitivity_percent[k] < 10.0, k
    ev = [complex(m["re"], m["im"]) for m in f.modes if m["im"] > 0]
    for want in PAPER_EIG:
        got = min(ev, key=lambda z: abs(z - want))
        assert abs(got.imag - want.imag) < 0.03 * want.imag
        assert abs(got.real - want.real) < 0.3
