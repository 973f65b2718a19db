"""The log readers: real files no one here wrote, and flights written in PX4's and ArduPilot's formats.

- Every file of ``shared/realformat/`` (beside the repository) is read without a traceback and gets
  its one-line answer: what it is and why it cannot be diagnosed.
- A model flight (250 Hz truth, its IMU) written as a PX4 ULog and as ArduPilot DataFlash (binary and
  text) by the writers in tests/_logwriters.py, with estimator-like attitude and velocity: read back
  onto the 100 Hz grid, the states lie on the truth within the estimator's error, the inputs are the
  commands averaged over each row period (computed here by brute force), through the setpoint map and
  through the swashplate servos alike; a reversed servo in the map is named; a gap splits the flight
  into segments; other vehicles, missing topics and logs without a flight get their one line.
"""

from __future__ import annotations

import re
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).parent))
from _flightlogs import BOOT_S, flight_from_recording, write_ardupilot_log, write_px4_ulog

from heli_sitl import cli, logs
from heli_sitl import inputmap as im
from heli_sitl.diagnose.flight import FlightPlan, fly
from heli_sitl.effects import EffectSet
from heli_sitl.logs import grid
from heli_sitl.recording import RecordingError


def realformat_dir() -> Path:
    """``shared/realformat`` beside the repository: the first ancestor of this file that holds it."""
    for parent in Path(__file__).resolve().parents:
        cand = parent / "shared" / "realformat"
        if cand.is_dir():
            return cand
    raise AssertionError(
        "shared/realformat/ not found beside the repository (the real-format logs the readers' tests need)"
    )


REAL = {
    "px4_vtol_sample_log_small.ulg": [
        r"the log is of a VTOL",
        r"vehicle_status\.is_vtol",
        r"MAV_TYPE 22 = MAV_TYPE_VTOL_FIXEDROTOR",
        r"SYS_AUTOSTART 13014",
        r"not a helicopter",
    ],
    "trex550_pixhawk_bench_2016-07-14.px4log": [
        r"fixed-wing aircraft",
        r"MAV_TYPE 1 = MAV_TYPE_FIXED_WING",
        r"SYS_AUTOSTART 1000",
        r"no flight \(landed throughout\)",
    ],
    "pixhawk_bench_reference_log001.bin": [
        r"missing in the log: velocity \(no LPOS records\)",
        r"inputs setpoint\.roll, setpoint\.pitch",
        r"does not say what the vehicle is",
    ],
}


@pytest.fixture(scope="module", autouse=True)
def _diagnosis_built():
    """The diagnose command's kernels built before (nothing on a warm cache): on a cold one its
    first run says so on standard error, which is not the one-line answer these tests read."""
    from heli_sitl import warmup

    warmup.ensure(cli.COMPILES["diagnose"], "tests")


def _one_line(capsys, *argv: str) -> str:
    """Run the command in-process: exit status 2, one line on standard error, no traceback."""
    code = cli.main(list(argv))
    err = capsys.readouterr().err
    assert code == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err, err
    return lines[0]


@pytest.mark.parametrize("name", sorted(REAL))
def test_every_real_format_file_gets_its_one_line_answer(name, capsys):
    d = realformat_dir()
    assert sorted(p.name for p in d.iterdir() if p.suffix in (".ulg", ".bin", ".px4log", ".log")) == sorted(
        REAL
    )
    line = _one_line(capsys, "diagnose", str(d / name))
    for pat in REAL[name]:
        assert re.search(pat, line), (pat, line)
    _one_line(capsys, "diagnose", str(d / name), "--inputs", "px4-helicopter-servos")
    assert _one_line(capsys, "identify", "--sweep", str(d / name)) == line


# --- a model flight in PX4's and ArduPilot's formats -----------------------------------------------


@pytest.fixture(scope="module")
def flight(helion):
    rec = fly(
        helion, EffectSet(), FlightPlan(duration_s=24.0, dt=0.004, substeps=1, turbulence_m_s=0.1), seed=4
    )
    return flight_from_recording(rec)


def _airborne(fl):
    return np.zeros(len(fl.t), dtype=bool)


def _held_truth(fl, t, h):
    """The commands in force, averaged over [t, t + h), by dense sampling (1 us)."""
    out = np.empty((len(t), 4))
    for k, tk in enumerate(t):
        s = tk + np.arange(0, h, 1e-6)
        j = np.searchsorted(fl.t, s, side="right") - 1
        out[k] = fl.U[j].mean(axis=0)
    return out


@pytest.fixture(scope="module")
def ulog(flight, tmp_path_factory):
    p = tmp_path_factory.mktemp("ulog") / "flight.ulg"
    write_px4_ulog(flight, p, seed=1, landed=_airborne(flight))
    return p


def _truth_on(fl, rec, name):
    """The truth at the recording's rows (the logs' stamps are since the controller's boot)."""
    return np.interp(rec.time - BOOT_S, fl.t, fl.col(name))


def test_ulog_read_onto_the_grid(flight, ulog):
    rec = logs.read(ulog)
    assert rec.meta["format"] == "ulog" and rec.meta["vehicle"] == "helicopter"
    assert rec.meta["firmware"].startswith("PX4 v1.14.3") and rec.meta["rates"] == "sensor_combined"
    assert rec.sample_period == pytest.approx(0.01) and rec.segments == [(0, len(rec))]
    assert len(rec) > 2300 and np.allclose(np.diff(rec.time), 0.01)
    assert not rec.recorded("a_s") and rec.accel is not None
    # states on the truth within the estimator's error (its drift and filter), rates within the IMU's
    for name, tol in (
        ("phi", 0.006),
        ("theta", 0.006),
        ("psi", 0.006),
        ("u", 0.06),
        ("w", 0.06),
        ("z_n", 0.1),
    ):
        err = rec.column(name) - _truth_on(flight, rec, name)
        assert np.sqrt(np.mean(err**2)) < tol, (name, np.sqrt(np.mean(err**2)))
    for name in ("p", "q", "r"):  # the IMU's own samples: only the box average of the grid
        err = rec.column(name) - _truth_on(flight, rec, name)
        assert np.sqrt(np.mean(err**2)) < 0.02, name
    # inputs: the commands held by the controller, averaged over each row period
    k = np.arange(0, len(rec), 97)
    np.testing.assert_allclose(rec.inputs[k], _held_truth(flight, rec.time[k] - BOOT_S, 0.01), atol=2e-5)


def test_the_servo_path_gives_the_setpoints_inputs_and_a_reversed_servo_is_named(flight, ulog, tmp_path):
    a = logs.read(ulog)
    b = logs.read(ulog, inputs="px4-helicopter-servos")
    assert b.meta["input_map"] == "px4-helicopter-servos"
    np.testing.assert_allclose(b.inputs, a.inputs, atol=1e-6)
    # the map says servo 3 (actuator_servos.control[3], at 220 deg) is reversed: it is not
    table = {
        "swashplate": {
            "servos": [
                {"source": "actuator_servos.control[1]", "angle_deg": 0.0, "trim": 0.02},
                {"source": "actuator_servos.control[2]", "angle_deg": 140.0, "trim": -0.03},
                {"source": "actuator_servos.control[3]", "angle_deg": 220.0, "trim": 0.01, "reversed": True},
            ]
        },
        "delta_lat": "swashplate.roll",
        "delta_lon": "swashplate.pitch",
        "delta_col": {"source": "swashplate.collective", "sign": -1},
        "delta_ped": {"source": "setpoint.yaw", "sign": -1},
    }
    with pytest.raises(
        RecordingError, match=r"servo 3 \(actuator_servos\.control\[3\], at 220 deg\) reversed"
    ):
        logs.read(ulog, inputs=im.from_dict(table))
    # a log whose servo really is reversed, read with the true geometry: named the same way
    p = tmp_path / "rev.ulg"
    write_px4_ulog(flight, p, seed=1, landed=_airborne(flight), reversed_servo=1)
    with pytest.raises(
        RecordingError, match=r"servo 2 \(actuator_servos\.control\[2\], at 140 deg\) reversed"
    ):
        logs.read(p, inputs="px4-helicopter-servos")


def test_a_silent_topic_splits_the_flight_and_is_not_interpolated(flight, tmp_path):
    p = tmp_path / "gap.ulg"
    t_mid = float(flight.t[0] + 10.0)
    write_px4_ulog(flight, p, seed=1, landed=_airborne(flight), gap=("vehicle_attitude", t_mid, t_mid + 1.0))
    rec = logs.read(p)
    assert len(rec.segments) == 2
    (_, a1), (b0, _) = rec.segments
    assert rec.time[b0] - rec.time[a1 - 1] > 1.0
    assert rec.time[a1 - 1] - BOOT_S < t_mid and rec.time[b0] - BOOT_S > t_mid + 1.0
    assert np.all(np.isfinite(rec.column("phi")))


def test_other_vehicles_missing_topics_and_no_flight_are_one_line(flight, tmp_path, capsys):
    cases = [
        (
            {"params": {"MAV_TYPE": 2, "SYS_AUTOSTART": 4001, "CA_AIRFRAME": 0}},
            r"multicopter \(quadrotor\).*MAV_TYPE 2",
        ),
        ({"params": {"MAV_TYPE": 1, "SYS_AUTOSTART": 2100, "CA_AIRFRAME": 1}}, r"fixed-wing aircraft"),
        ({"drop": ("vehicle_local_position",)}, r"missing in the log: vehicle_local_position \(velocity\)"),
        ({"drop": ("vehicle_torque_setpoint", "vehicle_thrust_setpoint")}, r"input source setpoint\.roll"),
        (
            {"landed": np.ones(len(flight.t), dtype=bool)},
            r"no flight segment in the log \(landed throughout\)",
        ),
    ]
    for k, (kw, pat) in enumerate(cases):
        p = tmp_path / f"case{k}.ulg"
        write_px4_ulog(flight, p, seed=1, **({"landed": _airborne(flight)} | kw))
        line = _one_line(capsys, "diagnose", str(p))
        assert re.search(pat, line), (pat, line)


@pytest.mark.parametrize("text", [False, True], ids=["bin", "text-log"])
def test_ardupilot_dataflash_read_onto_the_grid(flight, tmp_path, text):
    p = tmp_path / ("flight.log" if text else "flight.bin")
    write_ardupilot_log(flight, p, seed=2, text=text, landed=_airborne(flight))
    rec = logs.read(p)
    assert rec.meta["format"] == "dataflash" and rec.meta["vehicle"] == "helicopter"
    assert rec.meta["firmware"].startswith("ArduCopter V4.5.7")
    for name, tol in (
        ("phi", 0.006),
        ("theta", 0.006),
        ("psi", 0.006),
        ("u", 0.08),
        ("v", 0.08),
        ("w", 0.08),
    ):
        err = rec.column(name) - _truth_on(flight, rec, name)
        assert np.sqrt(np.mean(err**2)) < tol, (name, np.sqrt(np.mean(err**2)))
    k = np.arange(0, len(rec), 97)
    np.testing.assert_allclose(rec.inputs[k], _held_truth(flight, rec.time[k] - BOOT_S, 0.01), atol=2e-5)
    if not text:  # the servos' PWM (1 us resolution) through the log's H3-120 geometry
        b = logs.read(p, inputs="ardupilot-tradheli-servos")
        np.testing.assert_allclose(b.inputs[:, :3], rec.inputs[:, :3], atol=4e-3)


def test_ardupilot_other_vehicles_are_refused_with_what_they_are(flight, tmp_path):
    cases = [
        (
            {"params": {"FRAME_CLASS": 1}, "frame": "Frame: QUAD/X"},
            r"multicopter \(quad\).*FRAME_CLASS 1 = quad",
        ),
        (
            {"firmware": "ArduPlane V4.5.7 (2a3dc4b7)", "frame": "", "params": {"Q_ENABLE": 1}},
            r"QuadPlane VTOL",
        ),
        ({"firmware": "ArduPlane V4.5.7 (2a3dc4b7)", "frame": ""}, r"fixed-wing aircraft \(ArduPlane\)"),
        ({"firmware": "ArduRover V4.5.7 (2a3dc4b7)", "frame": ""}, r"of a rover"),
    ]
    for k, (kw, pat) in enumerate(cases):
        p = tmp_path / f"ap{k}.bin"
        write_ardupilot_log(flight, p, seed=2, landed=_airborne(flight), **kw)
        with pytest.raises(RecordingError, match=pat):
            logs.read(p)


def test_the_grid_averages_over_the_output_period_rather_than_picking_samples():
    """A 100 Hz tone sampled at 1 kHz, onto a 100 Hz grid: a nearest-sample decimation aliases it to
    a constant of the tone's amplitude; averaging over the output period removes it (a zero of the
    moving average), and passes a 1 Hz signal with its box-average gain."""
    t = np.arange(0, 5, 0.001) + 0.0003
    tone = np.sin(2 * np.pi * 100 * t + 0.7)
    slow = np.sin(2 * np.pi * 1.0 * t)
    g = grid.uniform_grid(0.1, 4.9, 0.01)
    picked = np.interp(g, t, tone)
    assert np.std(picked) < 0.05 and abs(np.mean(picked)) > 0.6  # the alias: a constant
    m = grid.bin_mean(t, np.column_stack([tone, slow]), g, 0.01)
    assert np.max(np.abs(m[:, 0])) < 0.01
    gain = np.sinc(1.0 * 0.01)  # the moving average's gain at 1 Hz
    np.testing.assert_allclose(m[:, 1], gain * np.sin(2 * np.pi * g), atol=2e-5)
