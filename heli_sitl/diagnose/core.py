"""Equation error of the (augmented) model against a recording: the measurement of model mismatch.

At every recorded sample the model's state rates are evaluated at the recorded state and inputs
(with the effect states and the unrecorded yaw-gyro integrator of Eq 50 filtered along the
recording) and compared with the rates the recording implies (central differences). Both sides are
smoothed by the same Savitzky-Golay filter, so the comparison is band-limited to the rigid-body
band and unbiased for the parts of the model that are linear in the states.

Channels: the rates of u v w (Eq 6), p q r (Eq 7), phi theta psi (Eqs 3-4), a_s b_s (Eqs 47-48) and,
when recorded, the accelerometer a_x a_y a_z (F_b / m). The recording is cut into windows that
alternate between training and held-out use.

What a recording holds (the :class:`~heli_sitl.recording.Recording` contract: NaN is "not
recorded", ``segments`` are the contiguous row ranges). Required everywhere the diagnosis judges:
time, the four inputs and u v w p q r phi theta; a row without one of them ends a segment. Optional:

- ``a_s``, ``b_s`` (no flight controller logs them): where not recorded they are filtered along the
  recording through Eqs 47-48, and their channels are left out there;
- ``psi``: where not recorded the heading is integrated from Eq 3 (from the last recorded value, or
  zero at a segment start); it enters the model only through a wind's direction;
- ``z_n``: only ground effect (and the ground-contact test) need the height; where it is not
  recorded the rotor is taken out of ground effect and, if it is recorded elsewhere, the heave
  channels (the ones ground effect acts on) are left out there;
- ``x_n``, ``y_n``: no equation needs them;
- the accelerometer: its channels where recorded.

Every derivative, filter and integration runs inside one segment: windows lie inside segments, clear
of the smoother's reach of either end, and the effect states and the integrator restart at each
segment (each segment's integrator start value is its own nuisance).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.signal import savgol_filter

from heli_sitl.effects import EffectSet
from heli_sitl.effects import layout as Lq
from heli_sitl.effects.actuator_delay import delayed_inputs
from heli_sitl.effects.augmented import along_recording
from heli_sitl.effects.base import Vectors
from heli_sitl.model import state as S
from heli_sitl.model.params import Vehicle
from heli_sitl.recording import Recording, RecordingError

STATE_CHANNELS = ("u", "v", "w", "p", "q", "r", "phi", "theta", "psi", "a_s", "b_s")
ACCEL_CHANNELS = ("a_x", "a_y", "a_z")
REQUIRED_STATES = ("u", "v", "w", "p", "q", "r", "phi", "theta")
OPTIONAL_STATES = ("x_n", "y_n", "z_n", "psi", "a_s", "b_s")
HEAVE_CHANNELS = ("w", "a_z")  # the channels whose model side needs the height (ground effect)
AXES: dict[str, tuple[str, ...]] = {
    "longitudinal": ("u", "a_x"),
    "lateral": ("v", "a_y"),
    "heave": ("w", "a_z"),
    "roll": ("b_s", "p", "phi"),
    "pitch": ("a_s", "q", "theta"),
    "yaw": ("r", "psi"),
}
NUISANCE_BLOCK_S = 8.0  # the unrecorded yaw-gyro integrator gets one offset per block of this length
INT_STEP = 0.01  # finite-difference step of the integrator sensitivity [1]
INT_ITER = 4  # Gauss-Newton iterations of the integrator start value
INT_TOL = 2e-5  # ... stopped below this step [1]
INPUT_OF_AXIS = {"roll": 0, "pitch": 1, "heave": 2, "yaw": 3, "longitudinal": 1, "lateral": 0}
FAR_Z_N = -1.0e3  # the height given to rows without a recorded z_n: out of ground effect [m]


def axis_of(channel: str) -> str:
    for axis, chans in AXES.items():
        if channel in chans:
            return axis
    raise KeyError(channel)


@dataclass
class Prepared:
    """A recording cut into windows, with its measured rates and regime variables."""

    t: np.ndarray
    dt: float
    U: np.ndarray
    X: np.ndarray  # (n, 15), integrator column zero, unrecorded optional states filled (see module)
    accel: np.ndarray | None
    channels: tuple[str, ...]
    Y: np.ndarray  # measured rates / specific force (n, C), smoothed
    windows: list[tuple[int, int]]
    train: np.ndarray  # bool per window
    sg_len: int
    regimes: dict[str, np.ndarray] = field(default_factory=dict)
    segments: list[tuple[int, int]] = field(default_factory=list)  # the judged row ranges
    valid: np.ndarray | None = None  # (n, C): the channel is measured and modelled at that row
    flap_recorded: np.ndarray | None = None  # (n,) a_s, b_s recorded (else filtered)
    recorded: dict[str, float] = field(default_factory=dict)  # optional channel -> recorded fraction
    n_dropped: int = 0  # rows outside every judged segment

    def __post_init__(self) -> None:
        if not self.segments:
            self.segments = [(0, self.n)]
        if self.valid is None:
            self.valid = np.ones(self.Y.shape, dtype=bool)
        if self.flap_recorded is None:
            self.flap_recorded = np.ones(self.n, dtype=bool)

    @property
    def n(self) -> int:
        return int(self.t.shape[0])

    @property
    def flapping(self) -> bool:
        """a_s, b_s recorded on every row."""
        return bool(np.all(self.flap_recorded))

    def mask(self, train: bool) -> np.ndarray:
        m = np.zeros(self.n, dtype=bool)
        for (i0, i1), tr in zip(self.windows, self.train, strict=True):
            if tr == train:
                m[i0:i1] = True
        return m

    def window_ids(self) -> np.ndarray:
        ids = np.full(self.n, -1)
        for k, (i0, i1) in enumerate(self.windows):
            ids[i0:i1] = k
        return ids

    def segment_ids(self) -> np.ndarray:
        ids = np.full(self.n, -1)
        for k, (i0, i1) in enumerate(self.segments):
            ids[i0:i1] = k
        return ids

    def segment_end(self, i: int) -> int:
        """End (exclusive) of the segment holding row ``i``."""
        for i0, i1 in self.segments:
            if i0 <= i < i1:
                return i1
        return i


def _sg_len(dt: float, smooth_s: float) -> int:
    n = max(5, round(smooth_s / dt))
    return n + 1 if n % 2 == 0 else n


def smooth(Y: np.ndarray, sg_len: int) -> np.ndarray:
    # the windows keep clear of the ends, so the cheap edge rule is good enough
    return savgol_filter(Y, sg_len, 2, axis=0, mode="nearest")


def smooth_segments(Y: np.ndarray, sg_len: int, segments: list[tuple[int, int]]) -> np.ndarray:
    """:func:`smooth` inside each segment (rows outside every segment are zero)."""
    out = np.zeros_like(Y)
    for i0, i1 in segments:
        if i1 - i0 > sg_len:
            out[i0:i1] = smooth(Y[i0:i1], sg_len)
    return out


def runs(ok: np.ndarray) -> list[tuple[int, int]]:
    """Half-open ranges of consecutive True entries."""
    d = np.diff(np.concatenate([[0], ok.astype(np.int8), [0]]))
    return list(zip(np.flatnonzero(d == 1).tolist(), np.flatnonzero(d == -1).tolist(), strict=True))


def _grow_invalid(ok: np.ndarray, reach: int) -> np.ndarray:
    """Rows whose neighbourhood of ``reach`` rows either side is all True."""
    bad = ~ok
    if not bad.any() or reach <= 0:
        return ok.copy()
    c = np.concatenate([[0], np.cumsum(bad)])
    n = ok.size
    lo = np.clip(np.arange(n) - reach, 0, n)
    hi = np.clip(np.arange(n) + reach + 1, 0, n)
    return (c[hi] - c[lo]) == 0


def _fill(v: np.ndarray, ok: np.ndarray) -> np.ndarray:
    """``v`` with its unrecorded rows linearly interpolated (held at the ends); zero if none recorded."""
    if ok.all():
        return v.copy()
    if not ok.any():
        return np.zeros_like(v)
    i = np.arange(v.size)
    return np.interp(i, i[ok], v[ok])


def _heading(X: np.ndarray, t: np.ndarray, ok: np.ndarray, segments: list[tuple[int, int]]) -> np.ndarray:
    """psi, unwrapped, inside each segment; where not recorded, Eq 3's psi_dot = (q sin phi + r cos
    phi) / cos theta is integrated (trapezoid) from the last recorded value (zero at a segment start);
    a recorded stretch after such a span is shifted by whole turns to join it."""
    psi = np.zeros(X.shape[0])
    phi, th = X[:, S.PHI], X[:, S.THETA]
    rate = (X[:, S.Q] * np.sin(phi) + X[:, S.R] * np.cos(phi)) / np.cos(th)
    for i0, i1 in segments:
        parts = sorted(
            [(a, b, True) for a, b in runs(ok[i0:i1])] + [(a, b, False) for a, b in runs(~ok[i0:i1])]
        )
        for a, b, recorded in parts:
            a, b = a + i0, b + i0
            pred = 0.0 if a == i0 else psi[a - 1] + 0.5 * (rate[a - 1] + rate[a]) * (t[a] - t[a - 1])
            if recorded:
                run = np.unwrap(X[a:b, S.PSI])
                if a > i0:
                    run = run + 2 * math.pi * round((pred - run[0]) / (2 * math.pi))
                psi[a:b] = run
            else:
                inc = 0.5 * (rate[a : b - 1] + rate[a + 1 : b]) * np.diff(t[a:b])
                psi[a:b] = pred + np.concatenate([[0.0], np.cumsum(inc)])
    return psi


GROUND_BAND_M = 0.03  # a window whose height stays this close to the lowest height is on the ground


def in_flight(rec: Recording, X: np.ndarray, i0: int, i1: int, z_ok: np.ndarray | None = None) -> bool:
    """Is the helicopter flying during samples i0..i1? Not when the log says the rotor is not
    running, nor when it sits at the lowest height of the recording (on its skids: ground reaction
    forces are outside the model). Without a recorded height only the log's flags can tell."""
    for key in ("rotor_run", "armed"):
        if key in rec.extra and np.any(rec.extra[key][i0:i1] <= 0):
            return False
    if z_ok is None:
        z_ok = np.ones(X.shape[0], dtype=bool)
    if not z_ok.any():
        return True
    h = -X[:, S.Z_N]
    h_min = float(np.min(h[z_ok]))
    mine = z_ok[i0:i1]
    if not mine.any():
        return True
    return not (h_min < 1.0 and float(np.max(h[i0:i1][mine])) - h_min < GROUND_BAND_M)


def _segments(rec: Recording, row_ok: np.ndarray, min_rows: int) -> list[tuple[int, int]]:
    """The recording's segments split where a required channel is not recorded, short ones dropped."""
    out = []
    for a, b in rec.segments:
        for c, d in runs(row_ok[a:b]):
            if d - c >= min_rows:
                out.append((a + c, a + d))
    return out


def prepare(rec: Recording, window_s: float = 1.0, smooth_s: float = 0.2) -> Prepared:
    """Cut ``rec`` into alternating training / held-out windows and measure its rates."""
    t = np.asarray(rec.time, dtype=float)
    where = rec.source or "recording"
    n = len(t)
    X = rec.model_states(0.0)
    ok_state = np.isfinite(X)
    missing = [c for c in REQUIRED_STATES if not ok_state[:, S.STATE_NAMES.index(c)].any()]
    missing += [c for j, c in enumerate(S.INPUT_NAMES) if not np.isfinite(rec.inputs[:, j]).any()]
    if missing:
        raise RecordingError(
            f"{where}: required channel(s) not recorded: {', '.join(missing)} (the diagnosis needs time, "
            "the four inputs and u v w p q r phi theta)"
        )
    dt = rec.sample_period
    sg = _sg_len(dt, smooth_s)
    h = sg // 2
    wn = max(round(window_s / dt), 2 * sg)
    req = [S.STATE_NAMES.index(c) for c in REQUIRED_STATES]
    row_ok = np.all(ok_state[:, req], axis=1) & np.all(np.isfinite(rec.inputs), axis=1) & np.isfinite(t)
    segments = _segments(rec, row_ok, 2 * sg + wn // 2)
    in_seg = np.zeros(n, dtype=bool)
    for a, b in segments:
        in_seg[a:b] = True
    # optional states: what is recorded (within the judged rows), and the fill where it is not
    rec_of = {c: ok_state[:, S.STATE_NAMES.index(c)] & in_seg for c in OPTIONAL_STATES}
    flap_ok = rec_of["a_s"] & rec_of["b_s"]
    z_ok = rec_of["z_n"]
    psi_ok = rec_of["psi"]
    U = np.where(np.isfinite(rec.inputs), rec.inputs, 0.0)
    X = np.where(ok_state, X, 0.0)
    for j in req:
        X[:, j] = np.where(in_seg, X[:, j], 0.0)
    X[:, S.A_S] = np.where(flap_ok, X[:, S.A_S], 0.0)
    X[:, S.B_S] = np.where(flap_ok, X[:, S.B_S], 0.0)
    X[:, S.Z_N] = np.where(z_ok, X[:, S.Z_N], FAR_Z_N)
    X[:, S.PSI] = _heading(X, t, psi_ok, segments)
    accel_ok = None
    if rec.accel is not None:
        accel_ok = np.isfinite(rec.accel) & in_seg[:, None]
        if not accel_ok.any():
            accel_ok = None
    n_in = max(int(in_seg.sum()), 1)
    recorded = {c: float(rec_of[c].sum()) / n_in for c in OPTIONAL_STATES}
    for i, c in enumerate(ACCEL_CHANNELS):
        recorded[c] = 0.0 if accel_ok is None else float(accel_ok[:, i].sum()) / n_in
    # channels: the required states' rates, the optional ones where recorded somewhere
    state_ch = list(REQUIRED_STATES)
    if psi_ok.any():
        state_ch.append("psi")
    if flap_ok.any():
        state_ch += ["a_s", "b_s"]
    acc_ch = [c for i, c in enumerate(ACCEL_CHANNELS) if accel_ok is not None and accel_ok[:, i].any()]
    chans = tuple(state_ch + acc_ch)
    C = len(chans)
    # measured rates: central differences inside each segment, then the same smoothing filter as the
    # model side (one linear filter on both); a sample is valid when everything its stencil reaches
    # (one row for the difference, h rows for the smoother) is recorded and inside its segment
    raw = np.zeros((n, C))
    meas_ok = np.zeros((n, C), dtype=bool)
    for c, name in enumerate(chans):
        if name in ACCEL_CHANNELS:
            i = ACCEL_CHANNELS.index(name)
            mine = accel_ok[:, i]
            raw[:, c] = _fill(np.where(mine, rec.accel[:, i], 0.0), mine)
            meas_ok[:, c] = mine
        else:
            j = S.STATE_NAMES.index(name)
            mine = flap_ok if name in ("a_s", "b_s") else (psi_ok if name == "psi" else in_seg)
            col = _fill(X[:, j], mine) if name != "psi" else X[:, j]
            for a, b in segments:
                raw[a:b, c] = np.gradient(col[a:b], t[a:b])
            meas_ok[:, c] = mine
    Y = smooth_segments(raw, sg, segments)
    valid = np.zeros((n, C), dtype=bool)
    # the model side needs the height where ground effect could act: heave channels where z_n is
    # recorded elsewhere but not here are left out (without any height, ground effect is not judged)
    model_ok = np.ones(n, dtype=bool)
    if z_ok.any() and not z_ok[in_seg].all():
        model_ok = z_ok
    for a, b in segments:
        core = np.zeros(b - a, dtype=bool)
        core[h + 1 : b - a - h - 1] = True
        for c, name in enumerate(chans):
            reach = h if name in ACCEL_CHANNELS else h + 1
            m = _grow_invalid(meas_ok[a:b, c], reach)
            if name in HEAVE_CHANNELS:
                m &= _grow_invalid(model_ok[a:b], h)
            valid[a:b, c] = m & core
    # windows inside segments, clear of the smoother's edges; a window next to one on the ground (or
    # with the rotor stopped) holds the liftoff, the touchdown or the spin-up: left out as well
    windows: list[tuple[int, int]] = []
    for a, b in segments:
        for w0 in range(a + sg, b - sg, wn):
            w1 = min(w0 + wn, b - sg)
            if w1 - w0 >= wn // 2:
                windows.append((w0, w1))
    flying = [in_flight(rec, X, *w, z_ok) for w in windows]
    windows = [w for k, w in enumerate(windows) if all(flying[max(k - 1, 0) : k + 2])]
    windows = [w for w in windows if valid[w[0] : w[1]].any()]
    train = np.array([k % 2 == 0 for k in range(len(windows))], dtype=bool)
    cphi, sphi = np.cos(X[:, S.PHI]), np.sin(X[:, S.PHI])
    cth, sth = np.cos(X[:, S.THETA]), np.sin(X[:, S.THETA])
    u, v, w = X[:, S.U], X[:, S.V], X[:, S.W]
    v_d = -sth * u + sphi * cth * v + cphi * cth * w  # heading-free rows of Eq 1
    v_h = np.sqrt(np.maximum(u * u + v * v + w * w - v_d * v_d, 0.0))
    regimes = {
        "speed_m_s": v_h,
        "climb_rate_m_s": -v_d,
        "collective": U[:, 2],
        "yaw_rate_rad_s": X[:, S.R],
    }
    if z_ok.any():
        regimes["height_m"] = np.where(z_ok, -X[:, S.Z_N], np.nan)
    acc = None
    if accel_ok is not None:
        acc = np.where(accel_ok, rec.accel, 0.0)
    return Prepared(
        t,
        dt,
        U,
        X,
        acc,
        chans,
        Y,
        windows,
        train,
        sg,
        regimes,
        segments,
        valid,
        flap_ok | ~in_seg,
        recorded,
        int(n - in_seg.sum()),
    )


@dataclass
class ModelSpec:
    """A model to compare: the vehicle (possibly with refitted parameters) and its effects."""

    vehicle: Vehicle
    effects: EffectSet

    def vectors(self) -> Vectors:
        return self.effects.vectors(self.vehicle)


def delayed(prep: Prepared, cmd: np.ndarray, delay: np.ndarray) -> np.ndarray:
    """The commands seen through the delays, inside each segment (never across a gap)."""
    if not np.any(delay > 0):
        return cmd
    out = cmd.copy()
    for a, b in prep.segments:
        out[a:b] = delayed_inputs(prep.t[a:b], cmd[a:b], delay)
    return out


def along(
    prep: Prepared,
    p: np.ndarray,
    vec: Vectors,
    int0: np.ndarray,
    e0: np.ndarray,
    inputs: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The model along the recording, segment by segment (``along_recording``: the effect states and
    the integrator restart at each segment, from ``int0[k]`` for segment k). Returns the state rates
    (n, 15), outputs, integrator (n,), effect states, TPP angles used (n, 2), and the states given
    to the model (gyro biases removed)."""
    cmd = prep.U if inputs is None else inputs
    # the commands are held over each sample period, so the centred rate at t_k sees, on average,
    # the command of t_k - dt/2 where it acts directly: half a sample of delay belongs to the
    # sampling, not to the vehicle (the servo states are driven by the held commands themselves)
    U = delayed(prep, cmd, vec.delay)
    Uh = delayed(prep, cmd, vec.delay + 0.5 * prep.dt)
    X = prep.X.copy()
    X[:, S.P : S.R + 1] -= vec.bias[Lq.B_P : Lq.B_R + 1]
    n = prep.n
    XD = np.zeros((n, S.N_STATES))
    OUT = np.zeros((n, S.N_OUT))
    INT = np.zeros(n)
    XA = np.zeros((n, Lq.N_XA))
    FL = np.zeros((n, 2))
    for k, (a, b) in enumerate(prep.segments):
        XD[a:b], OUT[a:b], INT[a:b], XA[a:b], FL[a:b] = along_recording(
            X[a:b], U[a:b], Uh[a:b], prep.t[a:b], p, e0, vec.q, float(int0[k]), prep.flap_recorded[a:b]
        )
    return XD, OUT, INT, XA, FL, X


class Evaluator:
    """Equation-error residuals of model specs against one prepared recording."""

    def __init__(self, prep: Prepared, base: ModelSpec) -> None:
        self.prep = prep
        self.e0 = S.ext_neutral()
        self._state_idx = [S.STATE_NAMES.index(c) for c in prep.channels if c in STATE_CHANNELS]
        self.window_id = prep.window_ids()
        self.segment_id = prep.segment_ids()
        self.n_seg = len(prep.segments)
        # blocks of whole windows of one segment, at least NUISANCE_BLOCK_S long, each with its own
        # integrator offset
        self.blocks: list[tuple[int, int]] = []
        for a, b in prep.segments:
            wins = [w for w in prep.windows if a <= w[0] < b]
            blocks: list[tuple[int, int]] = []
            if not wins:
                continue
            start = wins[0][0]
            for k, (_i0, i1) in enumerate(wins):
                last = k == len(wins) - 1
                if prep.t[i1 - 1] - prep.t[start] >= NUISANCE_BLOCK_S or last:
                    blocks.append((start, i1))
                    start = i1
            if len(blocks) > 1 and prep.t[blocks[-1][1] - 1] - prep.t[blocks[-1][0]] < 0.5 * NUISANCE_BLOCK_S:
                blocks[-2:] = [(blocks[-2][0], blocks[-1][1])]
            self.blocks += blocks
        vec = base.vectors()
        self.ok = (self.window_id >= 0)[:, None] & prep.valid
        # sensitivity of the channels to the unrecorded yaw-gyro integrator (Eq 50), at the base model
        # (each segment's start value moves that segment's rows only)
        self.int0 = np.zeros(self.n_seg)
        self._int0_cache: dict[bytes, np.ndarray] = {}
        m0 = self.model_channels(base.vehicle.p, vec, self.int0)
        m1 = self.model_channels(base.vehicle.p, vec, self.int0 + INT_STEP)
        self.int_sens = np.where(prep.valid, (m1 - m0) / INT_STEP, 0.0)
        # a first start value with the channels weighted by their spread, then the robust residual
        # scale of the base model (which fixes the channel weights of every comparison), then the
        # start value profiled with those weights, as every model's is
        r = prep.Y - m0
        self._int_w = 1.0 / (np.array([np.std(r[self.ok[:, c], c]) for c in range(r.shape[1])]) + 1e-9) ** 2
        self.int0 = self.integrator_start(base.vehicle.p, vec)
        r0 = prep.Y - self.model_channels(base.vehicle.p, vec, self.int0)
        sig = []
        for c in range(r0.shape[1]):
            x = r0[self.ok[:, c], c]
            sig.append(1.4826 * np.median(np.abs(x - np.median(x))) + 1e-9 if x.size else 1.0)
        self.sigma = np.array(sig)
        self._int_w = 1.0 / self.sigma**2
        self._int0_cache.clear()
        self.int0 = self.integrator_start(base.vehicle.p, vec)

    def integrator_start(self, p: np.ndarray, vec: Vectors, start: np.ndarray | None = None) -> np.ndarray:
        """The yaw-gyro integrator's value at the start of each segment that fits the model
        ``(p, vec)`` best: a nuisance profiled out of every model compared (Gauss-Newton on the
        weighted equation error of all windows, with the base model's sensitivity; cached).

        The channels respond strongly and not quite linearly to this unrecorded state, so a model
        evaluated at another model's value carries a spurious, slightly nonlinear yaw residual that
        a wrong parameter could absorb."""
        key = p.tobytes() + vec.q.tobytes() + vec.delay.tobytes() + vec.bias.tobytes()
        if key in self._int0_cache:
            return self._int0_cache[key]
        ok = self.ok
        s = np.where(ok, self.int_sens, 0.0)
        seg = self.segment_id
        den = np.array([float(np.sum(self._int_w * s[seg == k] ** 2)) for k in range(self.n_seg)])
        x = (self.int0 if start is None else np.asarray(start, dtype=float)).copy()
        if np.any(den > 0):
            for _ in range(INT_ITER):
                r = np.where(ok, self.prep.Y - self.model_channels(p, vec, x), 0.0)
                num = np.array(
                    [float(np.sum(self._int_w * s[seg == k] * r[seg == k])) for k in range(self.n_seg)]
                )
                step = np.clip(np.where(den > 0, num / np.where(den > 0, den, 1.0), 0.0), -0.2, 0.2)
                x += step
                if float(np.max(np.abs(step))) < INT_TOL:
                    break
        self._int0_cache[key] = x
        return x

    def model_channels(
        self,
        p: np.ndarray,
        vec: Vectors,
        int0: np.ndarray | None = None,
        inputs: np.ndarray | None = None,
    ) -> np.ndarray:
        """The model's smoothed channels along the recording (integrator start values ``int0``,
        default the ones profiled for this model; ``inputs`` in place of the recorded commands)."""
        prep = self.prep
        if int0 is None:
            int0 = self.integrator_start(p, vec)
        XD, OUT, _, _, _, _ = along(prep, p, vec, np.broadcast_to(int0, (self.n_seg,)), self.e0, inputs)
        cols = [XD[:, i] for i in self._state_idx]
        for c in prep.channels:
            if c in ACCEL_CHANNELS:
                i = ACCEL_CHANNELS.index(c)
                cols.append(OUT[:, S.O_A_X + i] + vec.bias[Lq.B_AX + i])
        M = np.column_stack(cols)
        if not np.all(np.isfinite(M)):  # a parameter far outside the envelope: a large, finite misfit
            M = np.nan_to_num(M, nan=1e6, posinf=1e6, neginf=-1e6)
        return smooth_segments(M, prep.sg_len, prep.segments)

    def residuals(self, p: np.ndarray, vec: Vectors, int0: np.ndarray | None = None) -> np.ndarray:
        """Weighted residuals (n, C) (measured minus model, over the channel scales; zero where a
        channel is not valid); the integrator start values ``int0`` default to the ones profiled
        for this model."""
        res = np.where(self.prep.valid, (self.prep.Y - self.model_channels(p, vec, int0)) / self.sigma, 0.0)
        sens = self.int_sens / self.sigma
        for i0, i1 in self.blocks:
            s = sens[i0:i1]
            den = float(np.sum(s * s))
            if den > 0:
                res[i0:i1] -= (float(np.sum(res[i0:i1] * s)) / den) * s
        return res

    def window_sse(self, res: np.ndarray, channels: np.ndarray | None = None) -> np.ndarray:
        """Sum of squared weighted residuals of each window (over ``channels``, default all)."""
        r2 = res * res if channels is None else res[:, channels] ** 2
        tot = r2.sum(axis=1)
        c = np.concatenate([[0.0], np.cumsum(tot)])
        w = np.array(self.prep.windows, dtype=int).reshape(-1, 2)
        return c[w[:, 1]] - c[w[:, 0]]


def correlation_time(res: np.ndarray, dt: float, max_lag_s: float = 2.0) -> float:
    """Integral correlation time of residual columns (1 + 2 sum rho_k) in samples, averaged."""
    taus = []
    L = int(max_lag_s / dt)
    for c in res.T:
        c = c - c.mean()
        v = float(np.dot(c, c))
        if v <= 0:
            continue
        acc = 1.0
        for k in range(1, min(L, len(c) // 4)):
            rho = float(np.dot(c[:-k], c[k:])) / v
            if rho < 0.05:
                break
            acc += 2.0 * rho
        taus.append(acc)
    return float(np.mean(taus)) if taus else 1.0


def finite(x: float) -> float:
    return float(x) if math.isfinite(x) else float("nan")
