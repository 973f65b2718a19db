"""The autopilot's flight log: a CSV of estimate, reference, inputs and (for scoring only) ground truth.

One row every ``every`` sensor frames (default 5: 50 Hz at 250 Hz sensors), plus an events CSV. The
truth columns come from HIL_STATE_QUATERNION when the autopilot was asked to log them; the estimator
never sees them. ``heli-sitl fly`` computes its metrics from these files.
"""

from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np

from autopilot import control as C
from autopilot.estimator import P0, V0
from autopilot.modes import Mode

COLUMNS = (
    "t", "mode", "armed", "phase", "seq", "stage",
    "est_n", "est_e", "est_d", "est_vn", "est_ve", "est_vd", "est_phi", "est_theta", "est_psi",
    "ref_n", "ref_e", "ref_d", "ref_vn", "ref_ve", "ref_vd", "ref_psi",
    "u_lat", "u_lon", "u_col", "u_ped", "rotor",
    "leg", "leg_an", "leg_ae", "leg_ad", "leg_bn", "leg_be", "leg_bd", "leg_speed",
    "tru_n", "tru_e", "tru_d", "tru_vn", "tru_ve", "tru_vd", "tru_phi", "tru_theta", "tru_psi",
)  # fmt: skip
INDEX = {c: i for i, c in enumerate(COLUMNS)}
_INTEGER = {"mode", "armed", "phase", "seq", "stage", "leg"}
# one row, the integer columns as integers and every other value to 7 significant digits
ROW_FORMAT = ",".join("%d" if c in _INTEGER else "%.7g" for c in COLUMNS) + "\r\n"
_NO_LEG = (-1,) + (math.nan,) * 7  # the leg columns outside a mission


class FlightLog:
    """Writer of ``flight.csv`` and ``events.csv`` in a directory."""

    def __init__(self, directory: str | Path, every: int = 5) -> None:
        self.dir = Path(directory)
        self.dir.mkdir(parents=True, exist_ok=True)
        self._fh = open(self.dir / "flight.csv", "w", newline="")
        self._ev = open(self.dir / "events.csv", "w", newline="")
        self._w = csv.writer(self._fh)
        self._we = csv.writer(self._ev)
        self._w.writerow(COLUMNS)
        self._we.writerow(("t", "name", "detail"))
        self.every = every
        self._n = 0
        self.truth = np.full(9, math.nan)

    def events(self, ap) -> None:
        """Write the autopilot's queued events."""
        while ap.events:
            e = ap.events.popleft()
            self._we.writerow((f"{e.t:.3f}", e.name, e.detail))

    def row(self, ap) -> None:
        """Write a row from the autopilot's state every ``every`` calls; events every call."""
        if ap.events:
            self.events(ap)
        self._n += 1
        if self._n % self.every:
            return
        # Python floats from each array at once: formatting numpy scalars one by one costs more
        est = ap.est
        x = est.x.tolist()
        phi, theta, psi = est.euler()
        ms = ap.mission
        leg = ms.leg if ap.mode == Mode.MISSION else None
        if leg is not None:
            tr = leg.track
            lg = (leg.seq, *tr.a.tolist(), *tr.b.tolist(), tr.speed)
        else:
            lg = _NO_LEG
        self._fh.write(
            ROW_FORMAT
            % (
                ap.t, int(ap.mode), int(ap.armed), int(ap.phase), ms.current, ap.stage_code(),
                *x[P0 : P0 + 3], *x[V0 : V0 + 3], phi, theta, psi,
                *ap.ref_pos.tolist(), *ap.ref_vel.tolist(), float(ap.ctl.sp[C.SP_PSI]),
                *ap.controls.tolist(),
                *lg,
                *self.truth.tolist(),
            )
        )  # fmt: skip

    def close(self) -> None:
        self._fh.close()
        self._ev.close()


def read_log(directory: str | Path) -> tuple[np.ndarray, list[tuple[float, str, str]]]:
    """(rows as a float array with :data:`COLUMNS`, events) of a flight log directory."""
    d = Path(directory)
    data = np.loadtxt(d / "flight.csv", delimiter=",", skiprows=1, ndmin=2)
    events = []
    with open(d / "events.csv") as fh:
        rd = csv.reader(fh)
        next(rd)
        for t, name, detail in rd:
            events.append((float(t), name, detail))
    return data, events
