"""The flight recording: the one data type every reader returns and every method reads.

A recording is a uniform grid of rows (time [s] from the log's own stamps), with per row the four
inputs ``delta_lat, delta_lon, delta_col, delta_ped`` (the commands in force over the row period,
normalised as in Table 3), the 14 states ``x_n y_n z_n u v w p q r phi theta psi a_s b_s`` and the
accelerometer ``a_x a_y a_z``. SI units and radians; NED position with z_n = 0 at ground level
(height above ground is -z_n); u v w the body-axis velocity relative to the ground (the paper's
V_b); a_x a_y a_z the accelerometer's specific force in body axes.

Contract (the readers in :mod:`heli_sitl.logs` and the methods share it):

- **Required**: time, the four inputs, ``u v w p q r phi theta``. Readers refuse a recording
  without them, and refuse bad values (a NaN in a required column of a CSV is one error naming
  its line and column).
- **Optional**: ``x_n y_n`` (no equation needs them), ``z_n`` (ground effect and contact only),
  ``psi`` (the wind's direction only), ``a_s b_s`` (no flight controller logs the flapping), the
  accelerometer. NaN means "not recorded": over the whole log (a column that is absent) or over a
  span (a topic that fell silent). ``accel`` is None when the accelerometer is not recorded at all.
- **Segments**: ``segments`` are the half-open row ranges ``(i0, i1)`` of contiguous data. A gap
  in a log (or between two flights of one log) splits it into segments; nothing is interpolated
  across one, and nothing that differentiates or filters along time may reach across a segment's
  end.
- **meta**: what the source says of itself (``format``, ``vehicle``, ``firmware``, ``hardware``,
  ``input_map``, ``warnings``, ...). ``extra`` holds further per-row channels (``armed``,
  ``rotor_run``, ``rotor_rpm``, a CSV's extra columns).

The documented CSV (:func:`write_csv`; read by :func:`heli_sitl.logs.read`) has a header line, then
one row per sample::

    time_s,delta_lat,delta_lon,delta_col,delta_ped,x_n,y_n,z_n,u,v,w,p,q,r,phi,theta,psi,a_x,a_y,a_z

with ``a_s,b_s`` allowed after ``psi``; optional columns may be missing, or hold ``nan`` or empty
cells where not recorded; other columns are kept in ``extra``; the rows of one segment are evenly
spaced, and a time gap of more than three sample periods starts a new segment.
"""

from __future__ import annotations

import io
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from heli_sitl.model import state as S

TIME = "time_s"
INPUT_COLUMNS = S.INPUT_NAMES
STATE_COLUMNS = tuple(n for n in S.STATE_NAMES if n != "delta_ped_int")
ACCEL_COLUMNS = ("a_x", "a_y", "a_z")
COLUMNS = (TIME, *INPUT_COLUMNS, *STATE_COLUMNS, *ACCEL_COLUMNS)
FLAPPING_COLUMNS = ("a_s", "b_s")
DOCUMENTED_COLUMNS = tuple(c for c in COLUMNS if c not in FLAPPING_COLUMNS)  # the documented 20
REQUIRED_STATES = ("u", "v", "w", "p", "q", "r", "phi", "theta")
OPTIONAL_STATES = tuple(c for c in STATE_COLUMNS if c not in REQUIRED_STATES)
REQUIRED = (TIME, *INPUT_COLUMNS, *REQUIRED_STATES)
ANGLE_COLUMNS = ("phi", "theta", "psi")


class RecordingError(ValueError):
    """A recording that cannot be used; the message says where and why."""


@dataclass
class Recording:
    """A flight recording: time (n,), inputs (n, 4), states (n, 14), accelerometer (n, 3) or None.

    NaN means "not recorded" (a required channel is never NaN); ``segments`` the half-open row
    ranges of contiguous data; ``meta`` what the source says of itself (see the module docstring).
    """

    time: np.ndarray
    inputs: np.ndarray
    states: np.ndarray
    accel: np.ndarray | None = None
    extra: dict[str, np.ndarray] = field(default_factory=dict)
    source: str = ""
    segments: list[tuple[int, int]] = field(default_factory=list)
    meta: dict[str, object] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if not self.segments:
            self.segments = [(0, int(self.time.shape[0]))]

    def __len__(self) -> int:
        return int(self.time.shape[0])

    def column(self, name: str) -> np.ndarray:
        """One column by its header name."""
        if name == TIME:
            return self.time
        if name in INPUT_COLUMNS:
            return self.inputs[:, INPUT_COLUMNS.index(name)]
        if name in STATE_COLUMNS:
            return self.states[:, STATE_COLUMNS.index(name)]
        if name in ACCEL_COLUMNS and self.accel is not None:
            return self.accel[:, ACCEL_COLUMNS.index(name)]
        if name in self.extra:
            return self.extra[name]
        raise KeyError(name)

    def model_states(self, delta_ped_int: np.ndarray | float = 0.0) -> np.ndarray:
        """The rows as 15-element model states (the gyro integrator is not recorded)."""
        X = np.zeros((len(self), S.N_STATES))
        for j, name in enumerate(STATE_COLUMNS):
            X[:, S.STATE_NAMES.index(name)] = self.states[:, j]
        X[:, S.DELTA_PED_INT] = delta_ped_int
        return X

    @property
    def sample_period(self) -> float:
        """The grid's period [s] (the median step within segments)."""
        steps = [np.diff(self.time[a:b]) for a, b in self.segments if b - a > 1]
        if not steps:
            return math.nan
        return float(np.median(np.concatenate(steps)))

    def recorded(self, name: str) -> bool:
        """Is the channel recorded anywhere (not all NaN)?"""
        try:
            return bool(np.any(np.isfinite(self.column(name))))
        except KeyError:
            return False

    def thinned(self, k: int) -> Recording:
        """Every ``k``-th row of each segment: the states, accelerometer and extras as sampled at
        those rows, the commands averaged over the ``k`` rows each new row stands for (the command
        held over its period, as the log readers put commands on a grid)."""
        if k <= 1:
            return self
        rows, spans, segs = [], [], []
        for a, b in self.segments:
            r = np.arange(a, b, k)
            segs.append((sum(x.size for x in rows), sum(x.size for x in rows) + r.size))
            rows.append(r)
            spans.append(np.minimum(r + k, b))
        idx, end = np.concatenate(rows), np.concatenate(spans)
        c = np.vstack([np.zeros((1, self.inputs.shape[1])), np.cumsum(self.inputs, axis=0)])
        inputs = (c[end] - c[idx]) / (end - idx)[:, None]
        return Recording(
            time=self.time[idx],
            inputs=inputs,
            states=self.states[idx],
            accel=None if self.accel is None else self.accel[idx],
            extra={name: v[idx] for name, v in self.extra.items()},
            source=self.source,
            segments=segs,
            meta=dict(self.meta),
        )

    def segment(self, k: int) -> Recording:
        """Segment ``k`` alone, as a recording of one segment."""
        a, b = self.segments[k]
        return Recording(
            time=self.time[a:b],
            inputs=self.inputs[a:b],
            states=self.states[a:b],
            accel=None if self.accel is None else self.accel[a:b],
            extra={k2: v[a:b] for k2, v in self.extra.items()},
            source=self.source,
            segments=[(0, b - a)],
            meta=dict(self.meta),
        )


def from_model(time: np.ndarray, U: np.ndarray, X: np.ndarray, accel: np.ndarray | None) -> Recording:
    """A recording from model arrays: inputs (n, 4), 15-element states (n, 15), accel (n, 3)."""
    cols = [S.STATE_NAMES.index(n) for n in STATE_COLUMNS]
    return Recording(
        time=np.asarray(time, dtype=float),
        inputs=np.asarray(U, dtype=float),
        states=np.asarray(X, dtype=float)[:, cols],
        accel=None if accel is None else np.asarray(accel, dtype=float),
    )


def write_csv(rec: Recording, path: str | Path | io.TextIOBase) -> None:
    """Write a recording in the documented CSV format (full precision; ``nan`` where a channel is
    not recorded over a span, optional columns not recorded at all left out; segments as the time
    gaps between them)."""
    states = [c for c in STATE_COLUMNS if c in REQUIRED_STATES or rec.recorded(c)]
    header = [TIME, *INPUT_COLUMNS, *states] + (list(ACCEL_COLUMNS) if rec.accel is not None else [])
    blocks = [rec.time[:, None], rec.inputs, rec.states[:, [STATE_COLUMNS.index(c) for c in states]]]
    if rec.accel is not None:
        blocks.append(rec.accel)
    data = np.hstack(blocks)
    own = not isinstance(path, io.TextIOBase)
    fh = open(path, "w", newline="", encoding="utf-8") if own else path
    try:
        fh.write(",".join(header) + "\n")
        for row in data:
            fh.write(",".join(repr(float(v)) for v in row) + "\n")
    finally:
        if own:
            fh.close()
