"""The recording CSV contract: round trip, optional channels masked (NaN) not refused, segments at
time gaps, and one clear error per kind of bad file."""

from __future__ import annotations

import numpy as np
import pytest

from heli_sitl import logs, recording
from heli_sitl.logs import grid
from heli_sitl.logs.csv import read_csv
from heli_sitl.recording import COLUMNS, DOCUMENTED_COLUMNS, RecordingError, write_csv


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
    header = path.read_text().splitlines()[0].split(",")
    assert header == list(COLUMNS)  # the documented 20 with a_s, b_s after psi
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
    keep = [i for i, h in enumerate(header) if h not in ("q", "theta", "psi")]
    cut = [",".join(line.split(",")[i] for i in keep) for line in lines]
    with pytest.raises(RecordingError, match=r"missing required column\(s\): q, theta$"):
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
    with pytest.raises(RecordingError, match="too short to judge"):
        read_csv(_write_lines(tmp_path, lines), min_duration_s=5.0)
    with pytest.raises(RecordingError, match="empty"):
        read_csv(_write_lines(tmp_path, []))
    with pytest.raises(RecordingError, match="truncated"):
        read_csv(_write_lines(tmp_path, [*lines[:-1], lines[-1][:30]]))
    with pytest.raises(RecordingError, match="no such file"):
        read_csv(tmp_path / "nope.csv")


def test_angles_and_rates_in_different_units_are_refused(tmp_path):
    """A gentle hover whose angles stay under 2 deg (so under pi even in degrees): the angles and
    the body rates agree in radians (phi_dot = p, theta_dot = q, the rates derived by hand from the
    sines); angles in degrees, or rates in degrees per second, are named as such."""
    from heli_sitl.model import state as S

    t = np.arange(0.0, 20.0, 0.004)
    X = np.zeros((len(t), S.N_STATES))
    w1, w2 = 2 * np.pi * 0.4, 2 * np.pi * 0.7
    X[:, S.PHI], X[:, S.P] = 0.03 * np.sin(w1 * t), 0.03 * w1 * np.cos(w1 * t)
    X[:, S.THETA], X[:, S.Q] = 0.02 * np.sin(w2 * t), 0.02 * w2 * np.cos(w2 * t)
    U = np.zeros((len(t), 4))
    ok = recording.from_model(t, U, X, np.zeros((len(t), 3)))
    write_csv(ok, tmp_path / "ok.csv")
    assert read_csv(tmp_path / "ok.csv").time.shape == t.shape
    deg = X.copy()
    deg[:, [S.PHI, S.THETA]] = np.degrees(deg[:, [S.PHI, S.THETA]])
    assert np.abs(deg[:, S.PHI]).max() < np.pi
    write_csv(recording.from_model(t, U, deg, np.zeros((len(t), 3))), tmp_path / "deg.csv")
    with pytest.raises(RecordingError, match=r"57\.3 times faster .* angles look like degrees"):
        read_csv(tmp_path / "deg.csv")
    dps = X.copy()
    dps[:, [S.P, S.Q, S.R]] = np.degrees(dps[:, [S.P, S.Q, S.R]])
    write_csv(recording.from_model(t, U, dps, np.zeros((len(t), 3))), tmp_path / "dps.csv")
    with pytest.raises(RecordingError, match="rates look like degrees per second"):
        read_csv(tmp_path / "dps.csv")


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
    from heli_sitl.logs.tlog import _held_mean

    rng = np.random.default_rng(3)
    t_cmd = np.arange(250) * 0.004
    u_cmd = rng.normal(0.0, 0.1, (250, 4))
    want = u_cmd.reshape(50, 5, 4).mean(axis=1)
    rows = np.arange(45) * 0.02
    for n in (45, 30, 2):
        got = _held_mean(t_cmd, u_cmd, rows[:n])
        np.testing.assert_allclose(got, want[:n], rtol=0, atol=1e-12)
    # before the first command the held signal is zero; a single row holds the command in force
    np.testing.assert_allclose(_held_mean(t_cmd + 0.1, u_cmd, rows[:3]), 0.0)
    np.testing.assert_allclose(_held_mean(t_cmd, u_cmd, rows[7:8]), u_cmd[35:36])
    # the grid's held mean (ULog, DataFlash) is the same rule: the five commands of each row period
    np.testing.assert_allclose(grid.held_mean(t_cmd, u_cmd, rows, 0.02), want[:45], rtol=0, atol=1e-12)


def _documented_20(tmp_path, n=1200, dt=0.01):
    """The documented 20-column file (no a_s, b_s), as a user writes it."""
    rec, _ = _rec(n=n, dt=dt)
    path = tmp_path / "doc20.csv"
    write_csv(rec, path)
    lines = path.read_text().splitlines()
    header = lines[0].split(",")
    keep = [i for i, h in enumerate(header) if h not in ("a_s", "b_s")]
    path.write_text("\n".join(",".join(ln.split(",")[i] for i in keep) for ln in lines) + "\n")
    return path, rec


def test_documented_20_columns_read_flapping_not_recorded(tmp_path):
    path, rec = _documented_20(tmp_path)
    back = logs.read(path, min_duration_s=10.0)
    assert np.all(np.isnan(back.column("a_s"))) and np.all(np.isnan(back.column("b_s")))
    assert not back.recorded("a_s") and back.recorded("psi")
    np.testing.assert_array_equal(back.column("u"), rec.column("u"))
    assert back.segments == [(0, len(rec))] and back.meta["format"] == "csv"
    # written back, a recording without flapping gives the documented 20 columns again
    out = tmp_path / "again.csv"
    write_csv(back, out)
    assert out.read_text().splitlines()[0].split(",") == list(DOCUMENTED_COLUMNS)


def test_optional_columns_missing_or_empty_are_nan_required_nan_is_one_error(tmp_path):
    path, _ = _documented_20(tmp_path, n=60)
    lines = path.read_text().splitlines()
    header = lines[0].split(",")
    # x_n, y_n, psi and the accelerometer left out; z_n empty over a span
    drop = {"x_n", "y_n", "psi", "a_x", "a_y", "a_z"}
    keep = [i for i, h in enumerate(header) if h not in drop]
    cut = [",".join(ln.split(",")[i] for i in keep) for ln in lines]
    hz = cut[0].split(",").index("z_n")
    for k in range(10, 20):
        cells = cut[k].split(",")
        cells[hz] = "" if k % 2 else "nan"
        cut[k] = ",".join(cells)
    p2 = _write_lines(tmp_path, cut)
    back = read_csv(p2)
    assert back.accel is None and not back.recorded("psi") and not back.recorded("x_n")
    z = back.column("z_n")
    assert np.all(np.isnan(z[9:19])) and np.all(np.isfinite(z[:9])) and np.all(np.isfinite(z[19:]))
    # a NaN or an empty cell in a required column: one error with line and column
    for bad in ("nan", ""):
        cells = cut[7].split(",")
        cells[cut[0].split(",").index("theta")] = bad
        with pytest.raises(RecordingError, match=r"line 8, column 'theta'"):
            read_csv(_write_lines(tmp_path, [*cut[:7], ",".join(cells), *cut[8:]]))
    # inf is never "not recorded"
    cells = cut[7].split(",")
    cells[hz] = "inf"
    with pytest.raises(RecordingError, match=r"line 8, column 'z_n': inf"):
        read_csv(_write_lines(tmp_path, [*cut[:7], ",".join(cells), *cut[8:]]))


def test_a_time_gap_splits_the_recording_into_segments(tmp_path):
    path, _ = _documented_20(tmp_path, n=300)
    lines = path.read_text().splitlines()
    gapped = [lines[0], *lines[1:101], *lines[151:]]  # 0.5 s missing after row 100
    back = read_csv(_write_lines(tmp_path, gapped))
    assert back.segments == [(0, 100), (100, 250)]
    assert back.sample_period == pytest.approx(0.01)
    seg = back.segment(1)
    assert len(seg) == 150 and seg.time[0] == pytest.approx(1.5)
    # too short to judge: the longest contiguous part counts, not the span with the gap
    with pytest.raises(RecordingError, match="too short to judge"):
        read_csv(_write_lines(tmp_path, gapped), min_duration_s=2.0)


def test_format_is_chosen_by_content_not_by_name(tmp_path):
    path, _ = _documented_20(tmp_path, n=50)
    odd = tmp_path / "flight.dat"
    odd.write_bytes(path.read_bytes())
    assert logs.detect(odd) == "csv"
    ulg_named = tmp_path / "flight.ulg"  # a CSV named .ulg is read as the CSV it is
    ulg_named.write_bytes(path.read_bytes())
    assert logs.detect(ulg_named) == "csv"
    junk = tmp_path / "junk.bin"
    junk.write_bytes(bytes(range(256)) * 4)
    with pytest.raises(RecordingError, match="not a log format this tool reads"):
        logs.read(junk)
