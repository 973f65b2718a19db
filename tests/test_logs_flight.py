"""One SITL flight, logged as PX4 and ArduPilot would have logged it, diagnosed like its CSV.

The SITL and the bundled autopilot fly with a concealed 40 ms servo delay (tests/_delay_flight.py,
flown once per session). Its ground truth at every frame is the CSV; the same flight is written as
a PX4 1.14 helicopter's ULog (topics at PX4's rates and stamps, the IMU the SITL sent, attitude and
velocity through an estimator-like filter with latency and drift, the commands as PX4's torque and
thrust setpoints and swashplate servos) and as an ArduCopter TradHeli DataFlash log
(tests/_flightlogs.py). The diagnosis of each must name the CSV's effect first, with the main
parameter within 10 % of the CSV's; an input map whose gain is 20 % off is named as that gain.
What some flights add after the delay (a refit of K_beta by 0.5 % on the noise-free CSV, a gyro
bias of 3e-5 rad/s on a filtered log's residual) is a known weakness of the selection, not
asserted here either way.
"""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))
from _flightlogs import flight_from_sitl, write_ardupilot_log, write_px4_ulog

from heli_sitl import logs
from heli_sitl.diagnose.run import diagnose
from heli_sitl.effects import CATALOG
from heli_sitl.model.params import load_vehicle

MAIN = CATALOG["actuator_delay"].main


@pytest.fixture(scope="module")
def written(delay_flight, tmp_path_factory):
    d = tmp_path_factory.mktemp("logs_flight")
    fl = flight_from_sitl(delay_flight.truth_csv, delay_flight.sitl_tlog)
    paths = {"ulog": d / "flight.ulg", "dataflash": d / "flight.bin"}
    write_px4_ulog(fl, paths["ulog"], seed=3)
    write_ardupilot_log(fl, paths["dataflash"], seed=4)
    return paths


@pytest.fixture(scope="module")
def csv_result(delay_flight):
    rec = logs.read(delay_flight.truth_csv)
    return diagnose(rec, load_vehicle()).as_json()


def _effects(out: dict) -> dict[str, dict]:
    return {e["name"]: e for e in out["effects"]}


def test_the_csv_names_the_delay(csv_result):
    assert csv_result["verdict"] == "missing physics found"
    assert csv_result["effects"][0]["name"] == "actuator_delay"
    assert _effects(csv_result)["actuator_delay"]["parameters"][MAIN] == pytest.approx(0.04, rel=0.25)


@pytest.mark.parametrize("kind", ["ulog", "dataflash"])
def test_the_logs_name_the_csvs_effect_within_ten_percent(kind, written, csv_result):
    rec = logs.read(written[kind], min_duration_s=10.0)
    out = diagnose(rec, load_vehicle()).as_json()
    assert out["verdict"] == "missing physics found"
    assert out["effects"][0]["name"] == csv_result["effects"][0]["name"] == "actuator_delay", out["effects"]
    got = _effects(out)["actuator_delay"]["parameters"][MAIN]
    want = _effects(csv_result)["actuator_delay"]["parameters"][MAIN]
    assert got == pytest.approx(want, rel=0.10), (got, want)


def test_a_map_gain_twenty_percent_off_is_named_as_that_gain(written):
    from heli_sitl import inputmap as im

    wrong = im.load("px4-helicopter").with_channel("delta_lon", gain=1.2)
    rec = logs.read(written["ulog"], inputs=wrong)
    out = diagnose(rec, load_vehicle()).as_json()
    eff = _effects(out)
    assert "parameter:input_gain_lon" in eff, out["effects"]
    assert eff["parameter:input_gain_lon"]["parameters"]["input_gain_lon"] == pytest.approx(1 / 1.2, rel=0.05)


def test_eight_states_at_50_hz_get_what_can_be_judged_and_the_list_of_what_cannot(
    delay_flight, tmp_path, capsys
):
    """The flight in the air as a CSV of only u v w p q r phi theta and the four inputs at 50 Hz
    (every fifth SITL frame, the commands averaged over the row's five frames): the delay is still
    named through the command; what needs the height, the heading or the accelerometer is listed."""
    import json

    import numpy as np

    from heli_sitl import cli
    from heli_sitl.commands.diagnose_commands import answer_text
    from heli_sitl.recording import INPUT_COLUMNS, REQUIRED_STATES

    rec = logs.read(delay_flight.truth_csv)
    air = np.flatnonzero(-(rec.column("z_n") - rec.column("z_n")[0]) > 0.3)
    rows = np.arange(air[0], air[-1] - 5, 5)
    U = np.stack([rec.inputs[rows + k] for k in range(5)]).mean(axis=0)
    cols = [rec.time[rows], *U.T, *(rec.column(c)[rows] for c in REQUIRED_STATES)]
    path = tmp_path / "minimal.csv"
    lines = [",".join(["time_s", *INPUT_COLUMNS, *REQUIRED_STATES])]
    lines += [",".join(repr(float(v)) for v in row) for row in zip(*cols, strict=True)]
    path.write_text("\n".join(lines) + "\n")
    assert cli.main(["diagnose", str(path), "--json", "--quiet"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert [e["name"] for e in out["effects"]] == ["actuator_delay"], out["effects"]
    assert out["effects"][0]["parameters"][MAIN] == pytest.approx(0.04, rel=0.25)
    assert out["recorded"]["missing"] == ["x_n", "y_n", "z_n", "psi", "a_s", "b_s", "a_x", "a_y", "a_z"]
    nj = {e["candidate"]: e for e in out["not_judged"]}
    assert nj["ground_effect"]["missing"] == ["z_n"]
    assert {"psi", "a_x", "a_y", "a_z"} <= set(nj["sensor_bias"]["missing"])
    assert nj["wind"]["missing"] == ["psi"]
    # and the plain answer (the command's text form of the same result) says it in words
    text = answer_text(out)
    assert "not recorded: x_n, y_n, z_n, psi, a_s, b_s, a_x, a_y, a_z" in text
    assert "cannot judge ground_effect" in text
