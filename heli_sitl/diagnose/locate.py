"""Locate the mismatch: which channels and axes, which regime, which time windows, which band.

Channels. The base model's equation-error residual of a channel is noise and turbulence when the
model is right, and partly predictable from the flight condition when it is not. A linear
black-box regression of the residual on the states, inputs, input rates and simple nonlinear
terms is fitted on the training windows; a channel is a mismatch channel when that regression
predicts a fraction of the held-out residual (R^2 >= 0.05) that a one-sided paired t-test across
held-out windows finds significant at 0.01 / (number of channels).

Regime. The mismatch energy of an axis is binned by speed, height above ground, climb rate,
collective and yaw rate (quartiles); the bin with the largest mean energy relative to the whole
recording names the regime. Time windows: the windows with more than twice the median energy.

Band. As in the paper's identification step, frequency responses with coherence from the axis'
input to the measured and to the model's rate (conditioned on the other three inputs) are
compared; the band is where they differ by more than 20% at coherence >= 0.6. A delay shows as a
phase that falls linearly with frequency in the input's direct path: the recorded direct part
(recording minus the model's state-driven part) against the model's, conditioned on the other
inputs, fitted over the coherent band (``phase_delay``).
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field

import numpy as np
from scipy.stats import t as student_t

from heli_sitl import freqresp
from heli_sitl.diagnose.core import AXES, INPUT_OF_AXIS, Evaluator, ModelSpec, axis_of, runs
from heli_sitl.model import state as S
from heli_sitl.recording import INPUT_COLUMNS

R2_MIN = 0.05
ALPHA = 0.01
REGIME_LABELS = {
    "speed_m_s": "speed {lo:.1f}-{hi:.1f} m/s",
    "height_m": "height above ground {lo:.2f}-{hi:.2f} m",
    "climb_rate_m_s": "climb rate {lo:.2f}-{hi:.2f} m/s",
    "collective": "collective {lo:.3f}-{hi:.3f}",
    "yaw_rate_rad_s": "yaw rate {lo:.2f}-{hi:.2f} rad/s",
}


@dataclass
class AxisMismatch:
    axis: str
    channels: list[str]
    regime: str
    windows_s: list[list[float]]
    band_rad_s: list[float] | None
    phase_delay_s: float | None = None
    regime_table: dict[str, list[tuple[float, float, float]]] = field(default_factory=dict)
    freq: dict[str, np.ndarray] = field(default_factory=dict)

    def as_json(self) -> dict:
        return {
            "axis": self.axis,
            "channels": self.channels,
            "regime": self.regime,
            "windows_s": self.windows_s,
            "band_rad_s": self.band_rad_s,
        }


@dataclass
class Location:
    r2: dict[str, float]
    p: dict[str, float]
    mismatch_channels: list[str]
    axes: list[AxisMismatch]
    direct: np.ndarray | None = None  # the base model's direct input parts (see direct_parts)

    def channel_mask(self, channels: tuple[str, ...]) -> np.ndarray:
        idx = [channels.index(c) for c in self.mismatch_channels]
        return np.array(idx if idx else list(range(len(channels))), dtype=int)


def _regressors(ev: Evaluator) -> np.ndarray:
    """The black-box regressors, built only on channels recorded on every judged row (the TPP
    angles and the height are optional)."""
    prep = ev.prep
    X = prep.X
    U = prep.U
    ok = ev.window_id >= 0
    names = ["u", "v", "w", "p", "q", "r", "phi", "theta"]
    if bool(np.all(prep.flap_recorded[ok])):
        names += ["a_s", "b_s"]
    cols = [np.ones(prep.n)]
    for name in names:
        cols.append(X[:, S.STATE_NAMES.index(name)])
    for i in range(4):
        cols.append(U[:, i])
        du = np.zeros(prep.n)
        for a, b in prep.segments:
            du[a:b] = np.gradient(U[a:b, i], prep.t[a:b])
        cols.append(du)
    u, v, w = X[:, S.U], X[:, S.V], X[:, S.W]
    cols += [np.abs(u) * u, np.abs(v) * v, np.abs(w) * w, u * u + v * v]
    height = prep.regimes.get("height_m")
    if height is not None and bool(np.all(np.isfinite(height[ok]))):
        h = np.maximum(np.nan_to_num(height, nan=1e3), 0.05)
        cols.append(1.0 / (h + 0.3) ** 2)
    cols.append(X[:, S.P] ** 2 + X[:, S.R] ** 2)
    Phi = np.column_stack(cols)
    sd = Phi[ok].std(axis=0) if ok.any() else Phi.std(axis=0)
    sd[sd == 0] = 1.0
    sd[0] = 1.0
    return Phi / sd


def mismatch_channels(ev: Evaluator, res: np.ndarray) -> tuple[dict, dict, list[str]]:
    prep = ev.prep
    Phi = _regressors(ev)
    tr = prep.mask(True)
    test_w = ~prep.train
    r2, pv, chosen = {}, {}, []
    nC = res.shape[1]
    for c, name in enumerate(prep.channels):
        rows = tr & prep.valid[:, c]  # each channel's regression on the rows where it is valid
        if rows.sum() <= Phi.shape[1]:
            r2[name], pv[name] = 0.0, 1.0
            continue
        beta, *_ = np.linalg.lstsq(Phi[rows], res[rows, c], rcond=None)
        pred = np.where(prep.valid[:, c], Phi @ beta, 0.0)
        before = np.array([np.sum(res[i0:i1, c] ** 2) for i0, i1 in prep.windows])[test_w]
        after = np.array([np.sum((res[i0:i1, c] - pred[i0:i1]) ** 2) for i0, i1 in prep.windows])[test_w]
        d = before - after
        r2[name] = float(1.0 - after.sum() / before.sum()) if before.sum() > 0 else 0.0
        sd = float(np.std(d, ddof=1)) if d.size > 1 else 0.0
        tval = float(np.mean(d) / (sd / math.sqrt(d.size))) if sd > 0 else 0.0
        pv[name] = float(student_t.sf(tval, d.size - 1)) if d.size > 1 else 1.0
        if r2[name] >= R2_MIN and pv[name] < ALPHA / nC:
            chosen.append(name)
    return r2, pv, chosen


def _regime(ev: Evaluator, energy: np.ndarray) -> tuple[str, dict]:
    prep = ev.prep
    ok = ev.window_id >= 0
    mean_all = float(energy[ok].mean()) if ok.any() else 0.0
    best = ("all regimes", 1.0)
    table = {}
    for key, var in prep.regimes.items():
        known = ok & np.isfinite(var)
        if known.sum() < 8:
            continue
        v = var[known]
        en = energy[known]
        edges = np.quantile(v, [0.0, 0.25, 0.5, 0.75, 1.0])
        rows = []
        for lo, hi in itertools.pairwise(edges):
            sel = (v >= lo) & (v <= hi)
            ratio = float(en[sel].mean() / mean_all) if sel.any() and mean_all > 0 else 0.0
            rows.append((float(lo), float(hi), ratio))
            if ratio > best[1] * 1.0 and ratio >= 1.3:
                best = (REGIME_LABELS[key].format(lo=lo, hi=hi) + f" ({ratio:.1f}x the mean mismatch)", ratio)
        table[key] = rows
    return best[0], table


def direct_parts(ev: Evaluator, spec: ModelSpec) -> np.ndarray:
    """The part of every model channel each input drives directly (4, n, C): the model along the
    recording minus the same model with that input held at its mean (the recorded states are the
    same on both sides, so what is left is the input's path that bypasses them: control
    derivatives, the yaw gyro, and any effect states the input drives)."""
    p, vec = spec.vehicle.p, spec.vectors()
    int0 = ev.integrator_start(p, vec)
    full = ev.model_channels(p, vec, int0)
    ok = ev.window_id >= 0
    out = np.empty((4, *full.shape))
    for j in range(4):
        U = ev.prep.U.copy()
        U[:, j] = float(np.mean(U[ok, j])) if ok.any() else float(np.mean(U[:, j]))
        out[j] = full - ev.model_channels(p, vec, int0, inputs=U)
    return out


def records(ev: Evaluator, c: int) -> list[tuple[int, int]]:
    """The row ranges where channel ``c`` is valid on judged windows: the records of a frequency
    response (never joined across a gap, a segment end or an unrecorded span)."""
    ok = (ev.window_id >= 0) & ev.prep.valid[:, c]
    return [(a, b) for a, b in runs(ok) if b - a >= 4 * ev.prep.sg_len]


def phase_delay(
    ev: Evaluator, c: int, i: int, model: np.ndarray, direct: np.ndarray, wins: tuple, omega: np.ndarray
) -> float | None:
    """Delay [s] of input ``i``'s direct path in channel ``c``: the phase slope of the recorded
    direct part against the model's, over the band where they are coherent.

    The recorded direct part is what the recording implies once the model's state-driven part is
    removed, ``Y - model + sum_j D_j`` (D_j the model's direct parts); with the model right it is
    ``sum_j D_j``, so the conditioned response from D_i is 1, and with the input delayed by tau it
    is ``exp(-i omega tau)``; a first-order lag tau shows as about tau at low frequency. The phase
    is fitted through the origin, ``phi = -omega tau``, at coherence >= 0.6."""
    prep = ev.prep
    D = direct[:, :, c].T  # (n, 4)
    var = D.var(axis=0)
    keep = [j for j in range(4) if var[j] > 1e-6 * max(var.max(), 1e-300)]
    if i not in keep:
        return None
    y = prep.Y[:, c] - model[:, c] + D.sum(axis=1)
    recs = records(ev, c)
    try:
        fr = freqresp.estimate_miso(
            prep.dt,
            [D[a:b][:, keep] for a, b in recs],
            [y[a:b, None] for a, b in recs],
            windows_s=wins,
            omega=omega,
        )
    except ValueError:
        return None
    k = keep.index(i)
    H, coh = fr.H[:, 0, k], fr.coherence[:, 0, k]
    good = coh >= 0.6
    if good.sum() < 4:
        return None
    w = omega[good]
    ph = np.unwrap(np.angle(H[good]))
    ph -= 2 * math.pi * round(float(ph[0]) / (2 * math.pi))  # the lowest coherent point near 0
    tau = float(-np.sum(w * ph) / np.sum(w * w))
    return tau if tau > 0 else None


def _band(
    ev: Evaluator, axis: str, model: np.ndarray, direct: np.ndarray | None
) -> tuple[list[float] | None, float | None, dict]:
    prep = ev.prep
    name = next(c for c in AXES[axis] if c in prep.channels)
    c = prep.channels.index(name)
    recs = records(ev, c)
    if not recs:
        return None, None, {}
    dur = max(prep.t[b - 1] - prep.t[a] for a, b in recs)
    wins = tuple(w for w in (4.0, 8.0, 16.0) if w <= dur / 2) or (dur / 3,)
    omega = freqresp.log_grid(2 * math.pi * 2 / max(wins), min(30.0, 0.8 * math.pi / prep.dt), 40)
    try:
        fr = freqresp.estimate_miso(
            prep.dt,
            [prep.U[a:b] for a, b in recs],
            [np.column_stack([prep.Y[a:b, c], model[a:b, c]]) for a, b in recs],
            windows_s=wins,
            omega=omega,
        )
    except ValueError:
        return None, None, {}
    i = INPUT_OF_AXIS[axis]
    Hm, Hb = fr.H[:, 0, i], fr.H[:, 1, i]
    coh = np.minimum(fr.coherence[:, 0, i], fr.coherence[:, 1, i])
    rel = np.abs(Hm - Hb) / np.maximum(np.abs(Hb), 1e-12)
    good = coh >= 0.6
    bad = good & (rel > 0.2)
    band = [float(omega[bad].min()), float(omega[bad].max())] if bad.any() else None
    delay = None if direct is None else phase_delay(ev, c, i, model, direct, wins, omega)
    info = {
        "omega": omega,
        "H_rec": Hm,
        "H_model": Hb,
        "coherence": coh,
        "input": INPUT_COLUMNS[i],
        "output": name + "_dot",
    }
    return band, delay, info


def _axes(
    ev: Evaluator,
    chans: list[str],
    energy_of: np.ndarray,
    model: np.ndarray,
    windows_from: np.ndarray,
    direct: np.ndarray | None = None,
) -> list[AxisMismatch]:
    prep = ev.prep
    axes: list[AxisMismatch] = []
    for axis in AXES:
        mine = [c for c in chans if axis_of(c) == axis]
        if not mine:
            continue
        idx = [prep.channels.index(c) for c in mine]
        energy = np.sum(energy_of[:, idx], axis=1)
        regime, table = _regime(ev, energy)
        wse = np.array([windows_from[i0:i1][:, idx].sum(axis=1).mean() for i0, i1 in prep.windows])
        med = float(np.median(wse))
        top = [k for k in np.argsort(-wse)[:5] if wse[k] > 2.0 * med]
        windows = [
            [float(prep.t[prep.windows[k][0]]), float(prep.t[prep.windows[k][1] - 1])] for k in sorted(top)
        ]
        band, delay, info = _band(ev, axis, model, direct)
        axes.append(AxisMismatch(axis, mine, regime, windows, band, delay, table, info))
    return axes


def locate(ev: Evaluator, res: np.ndarray, model: np.ndarray, direct: np.ndarray | None = None) -> Location:
    """Where the base model's residuals ``res`` (weighted, (n, C)) say the mismatch lives
    (``model`` its channels, ``direct`` their parts driven directly by each input)."""
    r2, pv, chans = mismatch_channels(ev, res)
    return Location(r2, pv, chans, _axes(ev, chans, res**2, model, res**2, direct), direct)


def explained_channels(ev: Evaluator, res0: np.ndarray, res1: np.ndarray) -> list[str]:
    """Channels whose held-out error the fitted model lowers by at least 5%, significantly (paired
    t-test across held-out windows at 0.01)."""
    prep = ev.prep
    test_w = ~prep.train
    out = []
    for c, name in enumerate(prep.channels):
        b = np.array([np.sum(res0[i0:i1, c] ** 2) for i0, i1 in prep.windows])[test_w]
        a = np.array([np.sum(res1[i0:i1, c] ** 2) for i0, i1 in prep.windows])[test_w]
        d = b - a
        sd = float(np.std(d, ddof=1)) if d.size > 1 else 0.0
        tval = float(np.mean(d) / (sd / math.sqrt(d.size))) if sd > 0 else 0.0
        p = float(student_t.sf(tval, d.size - 1)) if d.size > 1 else 1.0
        if a.sum() <= 0.95 * b.sum() and p < ALPHA:
            out.append(name)
    return out


def relocate(
    ev: Evaluator,
    loc: Location,
    res0: np.ndarray,
    res1: np.ndarray,
    model: np.ndarray,
    declared: tuple[str, ...] = (),
) -> Location:
    """The location once a model explains part of the mismatch: the black-box mismatch channels
    plus the channels the fitted model significantly improves and the ``declared`` channels of the
    selected effects whose held-out error fell by 5%; regimes and windows from the explained error
    (res0^2 - res1^2, where it lives)."""
    extra = [c for c in explained_channels(ev, res0, res1) if c not in loc.mismatch_channels]
    ok = ev.prep.mask(False)
    for c in declared:  # where a selected effect acts and has lowered the held-out error by 5%
        if c in ev.prep.channels and c not in extra and c not in loc.mismatch_channels:
            j = ev.prep.channels.index(c)
            if np.sum(res1[ok, j] ** 2) <= 0.95 * np.sum(res0[ok, j] ** 2):
                extra.append(c)
    chans = [c for c in ev.prep.channels if c in loc.mismatch_channels or c in extra]
    explained = np.maximum(res0**2 - res1**2, 0.0)
    axes = _axes(ev, chans, explained, model, explained, loc.direct)
    return Location(loc.r2, loc.p, chans, axes, loc.direct)
