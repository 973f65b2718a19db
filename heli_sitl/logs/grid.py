"""Multi-rate log topics onto one uniform grid, and the segments of a flight.

Every topic of a log has its own rate and its own time stamps. The recording has one uniform
grid (period ``h``): a row at ``t_k`` holds

- for a sampled signal (states, sensors), the mean over ``[t_k - h/2, t_k + h/2]`` of the signal
  interpolated linearly between its samples (:func:`bin_mean`): an average over the output period,
  the anti-aliasing filter of the decimation (a moving average of width ``h``, zeros at multiples
  of the output rate), centred so that it adds no delay; a slower topic is interpolated;
- for a command (held by the flight controller from one sample to the next), the mean of the held
  value over ``[t_k, t_k + h)``, the row period in which it acts (:func:`held_mean`).

A topic that falls silent for longer than its gap limit leaves its rows NaN there (not
interpolated across); the readers cut the flight into segments where a required channel is missing
(:func:`segments_of`).
"""

from __future__ import annotations

import math

import numpy as np

GAP_FACTOR = 5.0  # a topic's gap: longer than this many of its median sample periods ...
MIN_GAP_S = 0.1  # ... and longer than this [s]
MIN_SEGMENT_S = 2.0  # shorter runs of good rows are not a segment of a flight


def uniform_grid(t_start: float, t_end: float, period: float) -> np.ndarray:
    """Times t_start, t_start + period, ... up to t_end (rounded to the microsecond)."""
    n = math.floor((t_end - t_start) / period + 1e-9) + 1
    return np.round(t_start + period * np.arange(max(n, 0)), 6)


def aligned(t: float, period: float) -> float:
    """The first multiple of ``period`` at or after ``t`` (grids on round times of the log's clock)."""
    return math.ceil(t / period - 1e-9) * period


def gap_limit(t: np.ndarray) -> float:
    """The longest interval between samples of a topic that is not a gap [s]."""
    if len(t) < 3:
        return math.inf
    return max(GAP_FACTOR * float(np.median(np.diff(t))), MIN_GAP_S)


def _sorted(t: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Samples in time order, one per time stamp (the last wins)."""
    t = np.asarray(t, dtype=float)
    v = np.asarray(v, dtype=float).reshape(len(t), -1)
    if len(t) > 1 and np.any(np.diff(t) <= 0):
        order = np.argsort(t, kind="stable")
        t, v = t[order], v[order]
        keep = np.append(np.diff(t) > 0, True)
        t, v = t[keep], v[keep]
    return t, v


def bin_mean(t: np.ndarray, v: np.ndarray, grid: np.ndarray, period: float) -> np.ndarray:
    """Mean of the linearly interpolated samples ``v`` (n, c) at ``t`` over each centred bin
    ``[g - period/2, g + period/2]`` of ``grid``; NaN where the bin reaches outside the samples or
    across a gap of the topic. Non-finite samples count as a gap."""
    t, v = _sorted(t, v)
    out = np.full((len(grid), v.shape[1]), np.nan)
    if len(t) < 2 or len(grid) == 0:
        return out
    bad = ~np.all(np.isfinite(v), axis=1)
    v = np.where(bad[:, None], 0.0, v)
    dt = np.diff(t)
    gap = (dt > gap_limit(t)) | bad[:-1] | bad[1:]
    slope = np.diff(v, axis=0) / dt[:, None]
    F = np.vstack([np.zeros((1, v.shape[1])), np.cumsum(0.5 * (v[:-1] + v[1:]) * dt[:, None], axis=0)])
    G = np.concatenate([[0], np.cumsum(gap)])

    def integral(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        j = np.clip(np.searchsorted(t, x, side="right") - 1, 0, len(t) - 2)
        d = (x - t[j])[:, None]
        return F[j] + v[j] * d + 0.5 * slope[j] * d * d, j

    a = grid - 0.5 * period
    b = grid + 0.5 * period
    Fa, ja = integral(a)
    Fb, jb = integral(b)
    ok = (a >= t[0]) & (b <= t[-1]) & (G[jb + 1] - G[ja] == 0)
    out[ok] = (Fb[ok] - Fa[ok]) / period
    return out


def _forward_fill(v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Non-finite values replaced by the last finite one of their column (0 before the first);
    and the index of each column's first finite value (len(v) if none)."""
    v = v.copy()
    first = np.full(v.shape[1], len(v))
    for c in range(v.shape[1]):
        ok = np.isfinite(v[:, c])
        if ok.all():
            first[c] = 0
            continue
        if not ok.any():
            v[:, c] = 0.0
            continue
        idx = np.where(ok, np.arange(len(v)), 0)
        np.maximum.accumulate(idx, out=idx)
        first[c] = int(np.argmax(ok))
        v[:, c] = np.where(np.arange(len(v)) < first[c], 0.0, v[idx, c])
    return v, first


def held_mean(t: np.ndarray, v: np.ndarray, grid: np.ndarray, period: float) -> np.ndarray:
    """Mean over each row period ``[g, g + period)`` of the commands ``v`` (n, c) held from each
    time stamp ``t`` to the next (the last for one of its periods); NaN before the first command,
    after the last and over gaps. A non-finite value holds the last finite one of its channel."""
    t, v = _sorted(t, v)
    out = np.full((len(grid), v.shape[1]), np.nan)
    if len(t) == 0 or len(grid) == 0:
        return out
    v, first = _forward_fill(v)
    limit = gap_limit(t)
    step = float(np.median(np.diff(t))) if len(t) > 1 else period
    tt = np.append(t, t[-1] + min(step, limit))
    dt = np.diff(tt)
    cum = np.vstack([np.zeros((1, v.shape[1])), np.cumsum(v * dt[:, None], axis=0)])
    G = np.concatenate([[0], np.cumsum(np.append(dt[:-1] > limit, False))])

    def integral(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        j = np.clip(np.searchsorted(tt, x, side="right") - 1, 0, len(t) - 1)
        return cum[j] + v[j] * (np.minimum(x, tt[-1]) - tt[j])[:, None], j

    a, b = grid, grid + period
    Ia, ja = integral(a)
    Ib, _ = integral(b)
    jb = np.clip(np.searchsorted(tt, b, side="left") - 1, 0, len(t) - 1)
    ok = (a >= t[0]) & (b <= tt[-1] + 1e-9) & (G[jb + 1] - G[ja] == 0)
    out[ok] = (Ib[ok] - Ia[ok]) / period
    for c in range(v.shape[1]):
        if first[c] > 0:
            out[a < (tt[first[c]] if first[c] < len(t) else np.inf), c] = np.nan
    return out


def held_value(t: np.ndarray, v: np.ndarray, grid: np.ndarray) -> np.ndarray:
    """The value in force at each grid time (a state held from one message to the next, e.g. armed
    or landed); NaN before the first message."""
    t, v = _sorted(t, v)
    out = np.full((len(grid), v.shape[1]), np.nan)
    if len(t) == 0:
        return out
    j = np.searchsorted(t, grid, side="right") - 1
    ok = j >= 0
    out[ok] = v[j[ok]]
    return out


def runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """Half-open index ranges of the True runs of ``mask``."""
    m = np.concatenate([[False], np.asarray(mask, dtype=bool), [False]])
    d = np.diff(m.astype(np.int8))
    return list(zip(np.flatnonzero(d == 1).tolist(), np.flatnonzero(d == -1).tolist(), strict=True))


def segments_of(mask: np.ndarray, period: float, min_s: float = MIN_SEGMENT_S) -> list[tuple[int, int]]:
    """The runs of good rows at least ``min_s`` long."""
    n_min = max(2, math.ceil(min_s / period))
    return [(a, b) for a, b in runs(mask) if b - a >= n_min]
