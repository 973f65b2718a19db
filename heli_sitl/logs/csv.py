"""The documented recording CSV (see :mod:`heli_sitl.recording` for the format) and input tables."""

from __future__ import annotations

import csv
import io
import itertools
import math
from pathlib import Path

import numpy as np

from heli_sitl.recording import (
    ACCEL_COLUMNS,
    COLUMNS,
    INPUT_COLUMNS,
    REQUIRED,
    STATE_COLUMNS,
    TIME,
    Recording,
    RecordingError,
)

SEGMENT_GAP_FACTOR = 3.0  # a time step longer than this many sample periods starts a new segment


def _read_table(path: str | Path, required: tuple[str, ...]) -> dict[str, np.ndarray]:
    """Columns of a numeric CSV with a header. A required column's cells must be finite numbers
    (the first bad one is named by line and column); a NaN or empty cell elsewhere is NaN."""
    where = str(path)
    try:
        text = Path(path).read_text(encoding="utf-8")
    except FileNotFoundError:
        raise RecordingError(f"{where}: no such file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise RecordingError(f"{where}: cannot read ({exc})") from None
    rows = [r for r in csv.reader(io.StringIO(text)) if any(c.strip() for c in r)]
    if not rows:
        raise RecordingError(f"{where}: the file is empty")
    header = [h.strip() for h in rows[0]]
    missing = [c for c in required if c not in header]
    if missing:
        raise RecordingError(f"{where}: missing required column(s): {', '.join(missing)}")
    dup = sorted({h for h in header if header.count(h) > 1})
    if dup:
        raise RecordingError(f"{where}: column(s) named twice: {', '.join(dup)}")
    if len(rows) < 2:
        raise RecordingError(f"{where}: the file has a header but no data rows")
    need = [h in required for h in header]
    data = np.empty((len(rows) - 1, len(header)))
    for i, row in enumerate(rows[1:], start=2):
        if len(row) != len(header):
            raise RecordingError(
                f"{where}: line {i} has {len(row)} fields, the header has {len(header)} (truncated?)"
            )
        for j, cell in enumerate(row):
            c = cell.strip()
            if not c and not need[j]:
                data[i - 2, j] = math.nan
                continue
            try:
                v = float(c)
            except ValueError:
                raise RecordingError(
                    f"{where}: line {i}, column '{header[j]}': not a number ({c!r})"
                ) from None
            if not math.isfinite(v) and (need[j] or math.isinf(v)):
                raise RecordingError(f"{where}: line {i}, column '{header[j]}': {c or 'empty'} value")
            data[i - 2, j] = v
    return {h: data[:, j] for j, h in enumerate(header)}


def _check_time(t: np.ndarray, where: str) -> None:
    dt = np.diff(t)
    if np.any(dt <= 0):
        k = int(np.argmax(dt <= 0))
        raise RecordingError(f"{where}: time not increasing at line {k + 3} ({t[k + 1]} s after {t[k]} s)")


def read_inputs_csv(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """An input table (time_s, delta_lat, delta_lon, delta_col, delta_ped): (time (n,), U (n, 4))."""
    col = _read_table(path, (TIME, *INPUT_COLUMNS))
    t = col[TIME]
    _check_time(t, str(path))
    U = np.column_stack([col[c] for c in INPUT_COLUMNS])
    return t, U


def split_at_gaps(t: np.ndarray, factor: float = SEGMENT_GAP_FACTOR) -> list[tuple[int, int]]:
    """Segments of rows between time steps longer than ``factor`` median steps."""
    if len(t) < 3:
        return [(0, len(t))]
    dt = np.diff(t)
    cut = np.flatnonzero(dt > factor * float(np.median(dt))) + 1
    edges = [0, *cut.tolist(), len(t)]
    return list(itertools.pairwise(edges))


# the ratio of the angles' rate of change to what the body rates give by the Euler kinematics is
# 180/pi = 57.3 when the angles are in degrees and the rates in rad/s (as ArduPilot logs them), its
# inverse the other way round; it is refused between these bounds when the kinematics explain the
# angles' motion (the correlation); 1 is the format's
DEGREE_RATIO = (20.0, 150.0)
KINEMATIC_CORRELATION_MIN = 0.7


def _check_rate_units(t: np.ndarray, col: dict, segments: list, where: str) -> None:
    """Refuse angles and body rates in different units: the angles' rates measured within segments
    against phi_dot = p, theta_dot = q (the body 3-2-1 Euler kinematics at small angles, which needs
    no trigonometry of angles whose unit is in doubt)."""
    meas, pred = [], []
    for a, b in segments:
        if b - a < 5:
            continue
        tt = t[a:b]
        meas += [np.gradient(col["phi"][a:b], tt), np.gradient(col["theta"][a:b], tt)]
        pred += [col["p"][a:b], col["q"][a:b]]
    if not meas:
        return
    m, k = np.concatenate(meas), np.concatenate(pred)
    ok = np.isfinite(m) & np.isfinite(k)
    m, k = m[ok], k[ok]
    if len(m) < 10 or float(np.dot(k, k)) == 0.0 or float(np.dot(m, m)) == 0.0:
        return
    ratio = float(np.dot(k, m) / np.dot(k, k))
    corr = float(np.dot(k, m) / math.sqrt(float(np.dot(k, k)) * float(np.dot(m, m))))
    low, high = DEGREE_RATIO
    if corr < KINEMATIC_CORRELATION_MIN:
        return
    if low <= ratio <= high:
        raise RecordingError(
            f"{where}: the angles phi, theta change {ratio:.1f} times faster than the body rates p, q"
            " give: the angles look like degrees (the format is in radians)"
        )
    if 1 / high <= ratio <= 1 / low:
        raise RecordingError(
            f"{where}: the angles phi, theta change {1 / ratio:.1f} times slower than the body rates p, q"
            " give: the rates look like degrees per second (the format is in rad/s)"
        )


def read_csv(path: str | Path, min_duration_s: float = 0.0) -> Recording:
    """Read and check a recording CSV; raises :class:`RecordingError` with one clear message.

    Checks: file readable and not empty, required columns present (all missing ones named), every
    required value a finite number (first bad cell named), time strictly increasing, angles in
    radians. Optional columns that are missing are NaN (not recorded); the accelerometer is None
    when none of its columns is there. Time gaps split the rows into segments. ``min_duration_s``
    rejects a recording whose longest segment is too short to judge.
    """
    where = str(path)
    col = _read_table(path, REQUIRED)
    t = col[TIME]
    _check_time(t, where)
    segments = split_at_gaps(t)
    longest = max(t[b - 1] - t[a] for a, b in segments)
    if min_duration_s > 0 and (len(t) < 2 or longest < min_duration_s):
        gaps = len(segments) - 1
        stretch = (
            f"its longest stretch between {gaps} time gap{'s' if gaps > 1 else ''} is {longest:.2f} s"
            if gaps
            else f"{longest:.2f} s of data"
        )
        need = f"at least {min_duration_s:.1f} s needed"
        raise RecordingError(f"{where}: too short to judge ({stretch}, {need})")
    for name in ("phi", "theta"):
        worst = float(np.max(np.abs(col[name])))
        if worst > math.pi:
            raise RecordingError(
                f"{where}: column '{name}' reaches {worst:.1f}, beyond pi: angles look like degrees "
                "(the format is in radians)"
            )
    _check_rate_units(t, col, segments, where)
    n = len(t)
    nan = np.full(n, math.nan)
    psi = col.get("psi", nan)
    if np.any(np.isfinite(psi)):
        step = np.diff(psi)
        if (
            float(np.nanmax(np.abs(psi))) > 2 * math.pi + 1e-6
            and np.any(np.isfinite(step))
            and float(np.nanmax(np.abs(step))) > 1.0
        ):
            raise RecordingError(f"{where}: column 'psi' looks like degrees (the format is in radians)")
    accel = None
    if any(c in col for c in ACCEL_COLUMNS):
        accel = np.column_stack([col.get(c, nan) for c in ACCEL_COLUMNS])
        if not np.any(np.isfinite(accel)):
            accel = None
    known = set(COLUMNS)
    return Recording(
        time=t,
        inputs=np.column_stack([col[c] for c in INPUT_COLUMNS]),
        states=np.column_stack([col.get(c, nan) for c in STATE_COLUMNS]),
        accel=accel,
        extra={h: v for h, v in col.items() if h not in known},
        source=where,
        segments=segments,
        meta={"format": "csv"},
    )
