"""The recording CSV: round trip and one clear error per kind of bad file."""

from __future__ import annotations

import numpy as np
import pytest

from heli_sitl import recording
from heli_sitl.recording import COLUMNS, RecordingError, read_csv, write_csv


def _rec(n=50, dt=0.01):
    rng = np.random.default_rng(3)
    t = np.arange(n) * dt
    U = rng.uniform(-0.2, 0.2, (n, 4))
    X = rng.normal(0, 0.1, (n, 15))
    A = rng.normal(0, 1, (n, 3))
    return recording.from_model(t, U, X, A), X


def test_round_trip_is_exact(tmp_path):
    rec, X = _rec()
    path = tmp_path / "r.csv"
    write_csv(rec, path)
    assert path.read_text().splitlines()[0] == ",".join(COLUMNS)
    back = read_csv(path)
    assert np.array_equal(back.time, rec.time)
    assert np.array_equal(back.inputs, rec.inputs)
    assert np.array_equal(back.states, rec.states)
    assert np.array_equal(back.accel, rec.accel)
    assert np.array_equal(back.model_states()[:, :14], X[:, :14])


def _write_lines(tmp_path, lines):
    path = tmp_path / "bad.csv"
    path.write_text("\n".join(lines) + "\n")
    return path


def _good_lines(tmp_path):
    rec, _ = _rec(n=20)
    path = tmp_path / "good.csv"
    write_csv(rec, path)
    return path.read_text().splitlines()


def test_missing_columns_are_all_named(tmp_path):
    lines = _good_lines(tmp_path)
    header = lines[0].split(",")
    keep = [i for i, h in enumerate(header) if h not in ("q", "psi")]
    cut = [",".join(line.split(",")[i] for i in keep) for line in lines]
    with pytest.raises(RecordingError, match=r"missing required column.*q, psi"):
        read_csv(_write_lines(tmp_path, cut))


def test_nan_is_located(tmp_path):
    lines = _good_lines(tmp_path)
    cells = lines[5].split(",")
    cells[COLUMNS.index("w")] = "nan"
    lines[5] = ",".join(cells)
    with pytest.raises(RecordingError, match="line 6, column 'w': nan"):
        read_csv(_write_lines(tmp_path, lines))


def test_time_not_increasing(tmp_path):
    lines = _good_lines(tmp_path)
    lines[4], lines[5] = lines[5], lines[4]
    with pytest.raises(RecordingError, match="time not increasing at line 6"):
        read_csv(_write_lines(tmp_path, lines))


def test_degrees_gap_short_empty_truncated(tmp_path):
    lines = _good_lines(tmp_path)
    deg = list(lines)
    cells = deg[3].split(",")
    cells[COLUMNS.index("phi")] = "35.0"
    deg[3] = ",".join(cells)
    with pytest.raises(RecordingError, match="look like degrees"):
        read_csv(_write_lines(tmp_path, deg))
    gap = [lines[0], *lines[1:10], *lines[15:]]
    with pytest.raises(RecordingError, match=r"gap of 0\.060 s"):
        read_csv(_write_lines(tmp_path, gap), max_gap_factor=3.0)
    with pytest.raises(RecordingError, match="too short to judge"):
        read_csv(_write_lines(tmp_path, lines), min_duration_s=5.0)
    with pytest.raises(RecordingError, match="empty"):
        read_csv(_write_lines(tmp_path, []))
    with pytest.raises(RecordingError, match="truncated"):
        read_csv(_write_lines(tmp_path, [*lines[:-1], lines[-1][:30]]))
    with pytest.raises(RecordingError, match="no such file"):
        read_csv(tmp_path / "nope.csv")


def test_extra_columns_ignored_and_accel_optional(tmp_path):
    lines = _good_lines(tmp_path)
    header = lines[0].split(",")
    n_acc = 3
    body = [",".join(line.split(",")[: len(header) - n_acc]) + ",1.5" for line in lines[1:]]
    path = _write_lines(tmp_path, [",".join(header[: len(header) - n_acc]) + ",battery_v", *body])
    rec = read_csv(path)
    assert rec.accel is None
    assert np.all(rec.extra["battery_v"] == 1.5)


def test_averaged_commands_are_the_mean_over_each_row_period_the_last_row_too():
    # 250 Hz commands, 50 Hz rows aligned with them: a row's mean is that of its five commands,
    # whether or not a later row was recorded (a log that ends earlier gives its last row the same)
    rng = np.random.default_rng(3)
    t_cmd = np.arange(250) * 0.004
    u_cmd = rng.normal(0.0, 0.1, (250, 4))
    want = u_cmd.reshape(50, 5, 4).mean(axis=1)
    rows = np.arange(45) * 0.02
    for n in (45, 30, 2):
        got = recording._held_mean(t_cmd, u_cmd, rows[:n])
        np.testing.assert_allclose(got, want[:n], rtol=0, atol=1e-12)
    # before the first command the held signal is zero; a single row holds the command in force
    np.testing.assert_allclose(recording._held_mean(t_cmd + 0.1, u_cmd, rows[:3]), 0.0)
    np.testing.assert_allclose(recording._held_mean(t_cmd, u_cmd, rows[7:8]), u_cmd[35:36])
