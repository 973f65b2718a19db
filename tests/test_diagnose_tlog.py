"""The diagnosis of real telemetry logs: the SITL and the autopilot fly, the logs are diagnosed.

The SITL flies a vehicle file whose servos lag the commands by 40 ms (``[[effects]]
actuator_delay``); the autopilot, which does not know it, holds the helicopter through a seeded
sequence of offboard velocity steps from a ground station. The SITL writes its link's log
(``--tlog``: actuator commands, ground truth, sensors) and the ground station writes what it
receives (the estimator's ATTITUDE and LOCAL_POSITION_NED at 50 Hz), stamped on arrival as
ground stations do (tests/_delay_flight.py, flown once per session). The diagnosis is given the
base model and both logs.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).parent))
from _delay_flight import DELAY_S

from heli_sitl import cli
from heli_sitl.diagnose.run import diagnose
from heli_sitl.logs.tlog import read_tlog
from heli_sitl.model.params import load_vehicle


@pytest.fixture(scope="module")
def logs(delay_flight) -> tuple[Path, Path]:
    return delay_flight.sitl_tlog, delay_flight.gcs_tlog


def test_ground_truth_log_names_the_delay_the_sitl_flew(logs, capsys):
    sitl_log, _ = logs
    code = cli.main(["diagnose", str(sitl_log), "--states", "truth", "--json", "--quiet"])
    assert code == 0
    out = json.loads(capsys.readouterr().out)
    assert out["verdict"] == "missing physics found"
    assert [e["name"] for e in out["effects"]] == ["actuator_delay"]
    fit = out["effects"][0]["parameters"]
    for channel in ("delta_lat_s", "delta_lon_s"):
        assert fit[channel] == pytest.approx(DELAY_S, rel=0.25), fit
    assert out["effects"][0]["held_out_improvement"] >= 0.30


def test_estimator_log_is_aligned_with_the_truth_and_invents_nothing(logs):
    """The ground station's log (arrival stamps) and the SITL's merge by the messages' own times:
    the estimator's recording lies on the truth's. Its states are less precise (gyro noise, the
    filter's velocity), so the 40 ms delay need not pass the identifiability test on this short
    flight, but no other physics may be named."""
    sitl_log, _ = logs
    est = read_tlog(list(logs), states="estimate", average_inputs=True)
    tru = read_tlog(sitl_log, states="truth", average_inputs=True)
    assert np.all(np.isnan(est.column("a_s"))) and est.accel is not None
    assert np.allclose(np.diff(est.time), 0.02)
    _, ie, it = np.intersect1d(np.round(est.time, 3), np.round(tru.time, 3), return_indices=True)
    flying = (tru.extra["armed"][it] > 0) & (tru.column("z_n")[it] < -1.0)
    assert flying.sum() > 1000  # 20 s of the flight in the air, on common times
    ie, it = ie[flying], it[flying]
    for name, tol in (("phi", 0.01), ("theta", 0.01), ("u", 0.1), ("v", 0.1), ("w", 0.1), ("p", 0.02)):
        rms = float(np.sqrt(np.mean((est.column(name)[ie] - tru.column(name)[it]) ** 2)))
        assert rms < tol, (name, rms)
    # the same commands averaged over the same row periods (to rounding: a row period at the end of
    # one log is extrapolated from the row before it)
    np.testing.assert_allclose(est.inputs[ie], tru.inputs[it], rtol=0, atol=1e-9)
    names = [e["name"] for e in diagnose(est, load_vehicle()).as_json()["effects"]]
    assert set(names) <= {"actuator_delay"}, names
