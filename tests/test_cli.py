"""The heli-sitl command line, run as a user runs it (a real process)."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from heli_sitl import recording  # noqa: F401
from heli_sitl.logs.csv import read_csv


def run(*args: str, check: bool = True) -> subprocess.CompletedProcess:
    proc = subprocess.run(
        [sys.executable, "-m", "heli_sitl", *args], capture_output=True, text=True, timeout=120
    )
    if check:
        assert proc.returncode == 0, proc.stderr
    return proc


def test_trim_json_hover():
    d = json.loads(run("trim", "--json").stdout)
    for key in ("phi", "theta", "a_s", "b_s", "T_mr", "T_tr", "v_i_mr", "v_i_tr",
                "delta_lat", "delta_lon", "delta_col", "delta_ped"):  # fmt: skip
        assert isinstance(d[key], float)
    assert d["T_mr"] == pytest.approx(96.766, rel=0.015)
    assert d["delta_col"] == pytest.approx(-0.1746, abs=0.002)


def test_trim_forward_and_climb():
    d = json.loads(run("trim", "--u", "10", "--climb", "1", "--json").stdout)
    assert d["u"] == 10.0 and d["climb_rate"] == pytest.approx(1.0)


def test_fine_tune_json():
    d = json.loads(run("trim", "--fine-tune", "--json").stdout)
    assert d["C_la_mr"] == pytest.approx(5.52, abs=0.02)
    assert d["C_la_tr"] == pytest.approx(2.82, abs=0.02)


def test_linearize_json_shape():
    d = json.loads(run("linearize", "--u", "12", "--json").stdout)
    assert len(d["states"]) == 15 and len(d["inputs"]) == 4
    assert np.array(d["A"]).shape == (15, 15) and np.array(d["B"]).shape == (15, 4)
    assert len(d["eigenvalues"]) == 15 and all(len(z) == 2 for z in d["eigenvalues"])
    assert d["derivatives"]["X_u"] == pytest.approx(-0.1620, rel=0.02)
    assert d["derivatives"]["Z_w"] == pytest.approx(-1.5439, rel=0.02)


def test_hover_model_json():
    d = json.loads(run("hover-model", "--json").stdout)
    ims = sorted(m["im"] for m in d["table5"]["modes"] if m["im"] > 0)
    assert ims == pytest.approx([16.34, 23.89], abs=0.01)


def test_simulate_writes_recording(tmp_path):
    n, dt = 201, 0.01
    t = np.arange(n) * dt
    inputs = tmp_path / "in.csv"
    rows = ["time_s,delta_lat,delta_lon,delta_col,delta_ped"]
    rows += [f"{ti},0.00707,-0.00465,{-0.1747 + (0.02 if ti >= 1.0 else 0.0)},0.0" for ti in t]
    inputs.write_text("\n".join(rows) + "\n")
    out = tmp_path / "out.csv"
    run("simulate", str(inputs), "--out", str(out))
    rec = read_csv(out)
    assert len(rec) == n
    w = rec.column("w")
    # hover holds for the first second, then less collective (K_col < 0: delta_col up = pitch down)
    assert np.max(np.abs(w[:100])) < 1e-3
    assert w[-1] > 0.05  # descending
    assert rec.column("a_z")[0] == pytest.approx(-9.78, abs=0.05)


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (("trim", "--u", "nan"), "--u must be a finite number"),
        (("trim", "--u", "90"), "no trim at u=90.0"),
        (("trim", "--vehicle", "absent.toml"), "absent.toml: no such vehicle file"),
        (("simulate", "absent.csv"), "absent.csv: no such file"),
        (("linearize", "--u", "fast"), "invalid float value"),
        (("fly-to-the-moon",), "invalid choice"),
    ],
)
def test_errors_are_one_line_without_traceback(args, message):
    proc = run(*args, check=False)
    assert proc.returncode == 2
    assert message in proc.stderr
    assert "Traceback" not in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1


def test_bad_files_are_refused_at_the_start_in_one_line(tmp_path):
    """An unknown [[effects]] entry is refused by the model commands as by ``sim``; an input table
    spanning 1e9 s is refused before 5e11 integration steps; ``--csv``/``--tlog`` naming a directory
    are refused before the flight, not after it."""
    from heli_sitl.model.params import DEFAULT_VEHICLE

    bad = tmp_path / "bad.toml"
    bad.write_text(DEFAULT_VEHICLE.read_text() + '\n[[effects]]\nname = "warp_drive"\n')
    absurd = tmp_path / "absurd.csv"
    absurd.write_text("time_s,delta_lat,delta_lon,delta_col,delta_ped\n0,0,0,0,0\n1e9,0,0,0,0\n")
    cases = [
        (("trim", "--vehicle", str(bad)), "unknown effect 'warp_drive'"),
        (("linearize", "--u", "5", "--vehicle", str(bad)), "unknown effect 'warp_drive'"),
        (("simulate", str(absurd)), "5e+11 integration steps"),
        (("sim", "--no-zenoh", "--port", "0", "--csv", str(tmp_path)), "--csv"),
        (("sim", "--no-zenoh", "--port", "0", "--tlog", str(tmp_path)), "is a directory"),
    ]
    for args, message in cases:
        proc = run(*args, check=False)
        assert proc.returncode == 2 and message in proc.stderr, (args, proc.stderr)
        assert len(proc.stderr.strip().splitlines()) == 1 and "Traceback" not in proc.stderr


def test_readme_commands_are_what_ci_runs():
    from pathlib import Path

    root = Path(__file__).resolve().parent.parent
    readme = (root / "README.md").read_text()
    ci = (root / ".ci" / "run").read_text()
    blocks = [b.split("```", 1)[0].strip() for b in readme.split("```sh")[1:]]
    setup = blocks[0]
    assert "pip install" in setup
    assert blocks[1] == "heli-sitl run"  # the first command, after the set-up
    test = next(b for b in blocks if "pytest" in b)
    for cmd in (setup, test):
        assert cmd in ci
