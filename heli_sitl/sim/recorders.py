"""The SITL's recorders: the ground truth as a CSV recording, the link as a telemetry log, the state
on zenoh.

Each recorder takes what it records from the frame (:mod:`heli_sitl.sim.frame`) as numbers written
into a buffer of its own by a compiled function of the frame's path (no Python, no system call a
frame), and moves them out in batches, off that path: the CSV rows a chunk at a time (the file is
written at the end), the telemetry log's stamped frames to its file when the buffer is half full,
the zenoh snapshots from a ring read by the publisher's thread. A recorder never changes the
vehicle, the sensors or the link: it only reads them.
"""

from __future__ import annotations

import math
import sys
from pathlib import Path
from typing import Any, TextIO

import numpy as np

from heli_sitl.compiled import kernel
from heli_sitl.mavlink.tlog import TlogWriter
from heli_sitl.model import state as S
from heli_sitl.model.frames import euler_to_quat, ned_to_geodetic
from heli_sitl.recording import from_model, write_csv
from heli_sitl.sim.layout import Record

# --- CSV: the ground truth, one row per sensor frame (or every N-th) ---------------------------------
CSV_ROWS = 1024  # rows of a chunk
CSV_COLS = 1 + S.N_INPUTS + S.N_STATES + 3  # time [s], inputs held from it, state at it, specific force
CSV_STATE = Record("CsvState", np.int64, on=1, every=1, n=1)
CV = CSV_STATE.offsets


@kernel
def csv_begin(rows: np.ndarray, st: np.ndarray, frame: int, t_us: int, u: np.ndarray, x: np.ndarray) -> bool:
    """The start of frame ``frame``'s row (its time, the inputs held from it, the state at it), when
    that frame is recorded; returns whether it is (then :func:`csv_end` completes the row)."""
    if not st[CV.on] or frame % st[CV.every] != 0:
        return False
    row = rows[st[CV.n]]
    row[0] = t_us * 1e-6
    for i in range(S.N_INPUTS):
        row[1 + i] = u[i]
    for i in range(S.N_STATES):
        row[1 + S.N_INPUTS + i] = x[i]
    return True


@kernel
def csv_end(rows: np.ndarray, st: np.ndarray, out_start: np.ndarray) -> bool:
    """The row's specific force (the outputs at the start of the period, with its inputs); returns
    whether the chunk is full (then :meth:`CsvRecorder.take_chunk`)."""
    row = rows[st[CV.n]]
    for i in range(3):
        row[1 + S.N_INPUTS + S.N_STATES + i] = out_start[S.O_A_X + i]
    st[CV.n] += 1
    return st[CV.n] == rows.shape[0]


class CsvRecorder:
    """``--csv FILE``: the ground truth in the project's recording format (:mod:`heli_sitl.recording`),
    written when the run ends; the file is created at the start, so that a path that cannot be
    written is refused before the flight rather than after it."""

    def __init__(self, path: Path, every: int, rows: np.ndarray, state: np.ndarray) -> None:
        self.path = path
        self._file = open(path, "w", encoding="utf-8", newline="")  # (closed by close)
        self.rows = rows  # the chunk being filled (CSV_ROWS, CSV_COLS)
        self.st = state  # a CSV_STATE record
        self.st[CV.on], self.st[CV.every], self.st[CV.n] = 1, every, 0
        self._chunks: list[np.ndarray] = []

    def take_chunk(self) -> None:
        """Move the filled rows out of the chunk."""
        n = int(self.st[CV.n])
        if n:
            self._chunks.append(self.rows[:n].copy())
            self.st[CV.n] = 0

    def close(self) -> int:
        """Write the file; returns its rows."""
        self.take_chunk()
        rows = np.concatenate(self._chunks) if self._chunks else np.zeros((0, CSV_COLS))
        n = S.N_INPUTS + 1
        rec = from_model(rows[:, 0], rows[:, 1:n], rows[:, n : n + S.N_STATES], rows[:, n + S.N_STATES :])
        with self._file:
            write_csv(rec, self._file)
        return len(rec)


# --- tlog: every frame sent and received on the link, stamped ----------------------------------------
TLOG_BYTES = 1 << 18  # the buffer of stamped frames; written out when half full
TLOG_STATE = Record("TlogState", np.int64, on=1, base=1, n=1, commit=1)
TV = TLOG_STATE.offsets


@kernel
def frame_length(buf: np.ndarray, off: int) -> int:
    """The length of the MAVLink frame at ``buf[off:]`` (2: signed or not; 1) from its header."""
    if buf[off] == 0xFD:
        return 12 + np.int64(buf[off + 1]) + (13 if buf[off + 2] & 1 else 0)
    return 8 + np.int64(buf[off + 1])


@kernel
def tlog_frames(ring: np.ndarray, st: np.ndarray, data: np.ndarray, start: int, end: int, t_us: int) -> None:
    """Each whole frame of ``data[start:end]`` into the buffer, stamped with ``base + t_us`` (the
    8-byte big-endian time of pymavlink's telemetry logs); nothing when the log is off."""
    if not st[TV.on]:
        return
    stamp = st[TV.base] + t_us
    i = start
    p = st[TV.n]
    while i < end:
        n = frame_length(data, i)
        for k in range(8):
            ring[p + k] = (stamp >> (8 * (7 - k))) & 0xFF
        p += 8
        for k in range(n):
            ring[p + k] = data[i + k]
        p += n
        i += n
    st[TV.n] = p


class TlogRecorder:
    """``--tlog FILE``: every frame sent and received on the link, stamped with the wall-clock start
    of the run plus the simulated time (pymavlink's format, :class:`heli_sitl.mavlink.tlog.TlogWriter`).

    The frames of the lockstep path are stamped into ``ring`` by :func:`tlog_frames`; a frame just
    sent is ``commit``\\ ted when the next frame is built, or taken back (:meth:`rollback`) when its
    send failed. The file is written a buffer at a time.
    """

    def __init__(self, path: Path, base_us: int, ring: np.ndarray, state: np.ndarray) -> None:
        self.writer = TlogWriter(path, base_us)
        self.ring = ring
        self.st = state  # a TLOG_STATE record
        self.st[TV.on], self.st[TV.base], self.st[TV.n], self.st[TV.commit] = 1, base_us, 0, 0

    def write(self, t_us: int, frame: bytes) -> None:
        """One frame (sent or received outside the lockstep path: commands, acknowledgements)."""
        data = np.frombuffer(bytes(frame), dtype=np.uint8)  # read-only, as always (one specialization)
        self.make_room(len(frame) + 8)
        tlog_frames(self.ring, self.st, data, 0, len(data), t_us)
        self.commit()

    def commit(self) -> None:
        self.st[TV.commit] = self.st[TV.n]

    def rollback(self) -> None:
        """Take back what was stamped since the last commit (a send that failed)."""
        self.st[TV.n] = self.st[TV.commit]

    def make_room(self, n: int = TLOG_BYTES // 2) -> None:
        """Write out what is committed if fewer than ``n`` bytes are free after it."""
        if self.st[TV.n] + n > self.ring.shape[0]:
            self.flush()

    def flush(self) -> None:
        """Write the committed frames to the file (what is not committed moves to the front)."""
        c, n = int(self.st[TV.commit]), int(self.st[TV.n])
        if c:
            self.writer.write_raw(self.ring[:c].tobytes())
            self.ring[: n - c] = self.ring[c:n]
            self.st[TV.n], self.st[TV.commit] = n - c, 0

    def close(self) -> None:
        self.commit()
        self.flush()
        self.writer.close()


# --- zenoh: the state, a snapshot at the zenoh rate ---------------------------------------------------
Z_ROWS = 256  # snapshots the ring holds; a full ring drops the next (counted)
# a snapshot: time [us], state, inputs, rotor speed ratio, wind NED, on the ground, specific force,
# NED velocity, rotor run, armed
SNAPSHOT = Record(
    "Snapshot", t_us=1, x=S.N_STATES, u=S.N_INPUTS, omega=1, wind=3, on_ground=1, accel=3, v_ned=3,
    run=1, armed=1,
)  # fmt: skip
ZS = SNAPSHOT.offsets
Z_COLS = SNAPSHOT.size
ZENOH_STATE = Record("ZenohState", np.int64, on=1, head=1, tail=1, dropped=1)
ZV = ZENOH_STATE.offsets


@kernel
def zenoh_snapshot(
    ring: np.ndarray,
    st: np.ndarray,
    t_us: int,
    x: np.ndarray,
    u: np.ndarray,
    omega: float,
    e: np.ndarray,
    on_ground: bool,
    out: np.ndarray,
    v_ned: np.ndarray,
    run: bool,
    armed: bool,
) -> None:
    """A snapshot of the frame into the ring (or, the ring full, counted as dropped)."""
    if st[ZV.head] - st[ZV.tail] >= ring.shape[0]:
        st[ZV.dropped] += 1
        return
    row = ring[st[ZV.head] % ring.shape[0]]
    row[ZS.t_us] = t_us
    for i in range(S.N_STATES):
        row[ZS.x + i] = x[i]
    for i in range(S.N_INPUTS):
        row[ZS.u + i] = u[i]
    row[ZS.omega] = omega
    for i in range(3):
        row[ZS.wind + i] = e[S.WIND_N + i]
        row[ZS.accel + i] = out[S.O_A_X + i]
        row[ZS.v_ned + i] = v_ned[i]
    row[ZS.on_ground] = on_ground
    row[ZS.run] = run
    row[ZS.armed] = armed
    st[ZV.head] += 1


def state_json(row: np.ndarray, home: tuple[float, float, float], omega_nominal: float) -> dict[str, Any]:
    """The JSON of ``heli_sitl/<id>/state`` from a snapshot row (built in the publisher's thread)."""
    r = row.tolist()
    xs = r[ZS.x : ZS.x + S.N_STATES]
    lat, lon, alt = ned_to_geodetic(xs[S.X_N], xs[S.Y_N], xs[S.Z_N], *home)
    q = euler_to_quat(xs[S.PHI], xs[S.THETA], xs[S.PSI]).tolist()
    t_us = int(r[ZS.t_us])
    omega = r[ZS.omega]
    return {
        "time_usec": t_us,
        "t": t_us * 1e-6,
        "ned": xs[S.X_N : S.Z_N + 1],
        "lat": lat,
        "lon": lon,
        "alt": alt,
        "height": -xs[S.Z_N],
        "vel_body": xs[S.U : S.W + 1],
        "vel_ned": r[ZS.v_ned : ZS.v_ned + 3],
        "quat": q,
        "euler": xs[S.PHI : S.PSI + 1],
        "rates": xs[S.P : S.R + 1],
        "flapping": xs[S.A_S : S.B_S + 1],
        "inputs": dict(zip(S.INPUT_NAMES, r[ZS.u : ZS.u + S.N_INPUTS], strict=True)),
        "rotor_run": bool(r[ZS.run]),
        "armed": bool(r[ZS.armed]),
        "omega_ratio": omega,
        "omega_mr": omega * omega_nominal,
        "wind_ned": r[ZS.wind : ZS.wind + 3],
        "accel": r[ZS.accel : ZS.accel + 3],
        "on_ground": bool(r[ZS.on_ground]),
    }


class ZenohRecorder:
    """The zenoh publication (``heli_sitl/<id>/state`` from the snapshot ring, ``heli_sitl/<id>/sim``
    on request) through :class:`heli_sitl.sim.zenoh_pub.ZenohPublisher`, whose thread reads the
    ring: the frame's path only writes a snapshot into it."""

    def __init__(
        self,
        vehicle_id: str,
        home: tuple[float, float, float],
        omega_nominal: float,
        ring: np.ndarray,
        state: np.ndarray,
        connect: list[str],
        listen: list[str],
        instance: int,
        scout: bool,
        log: TextIO = sys.stderr,
    ) -> None:
        from heli_sitl.sim.zenoh_pub import LOOPBACK_ANY, ZenohPublisher, default_endpoint

        self.ring = ring
        self.st = state  # a ZENOH_STATE record
        self.st[ZV.on], self.st[ZV.head], self.st[ZV.tail], self.st[ZV.dropped] = 1, 0, 0, 0
        self._state_key = f"heli_sitl/{vehicle_id}/state"
        self._sim_key = f"heli_sitl/{vehicle_id}/sim"
        self._home = home
        self._omega = float(omega_nominal)
        fallback = None if listen else [LOOPBACK_ANY]
        self.publisher = ZenohPublisher(
            connect, listen or [default_endpoint(instance)], log=log, scout=scout, fallback_listen=fallback,
            poll=self._drain,
        )  # fmt: skip

    def _drain(self) -> list:
        """The snapshots in the ring (in the publisher's thread)."""
        st, ring = self.st, self.ring
        head, tail = int(st[ZV.head]), int(st[ZV.tail])
        rows = [ring[k % ring.shape[0]].copy() for k in range(tail, head)]
        st[ZV.tail] = head
        home, omega = self._home, self._omega
        return [(self._state_key, lambda r=r: state_json(r, home, omega)) for r in rows]

    def publish_sim(self, d: dict[str, Any]) -> None:
        self.publisher.offer(self._sim_key, lambda: d)

    @property
    def published(self) -> int:
        return self.publisher.published

    @property
    def dropped(self) -> int:
        return self.publisher.dropped + int(self.st[ZV.dropped])

    def close(self) -> None:
        self.publisher.close()


def hz_interval(rate_hz: float) -> int | None:
    """The interval [us] of a rate (None: off)."""
    return round(1e6 / rate_hz) if rate_hz > 0 and math.isfinite(rate_hz) else None
