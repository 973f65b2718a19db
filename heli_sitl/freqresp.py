"""Frequency responses from time histories: windowed, overlapped spectra and composite windowing.

This is the frequency-response step of frequency-domain system identification as CIFER does it
(Tischler & Remple, *Aircraft and Rotorcraft System Identification*, 2nd ed., AIAA 2012, ch. 7-9):

1. Each record is cut into segments of a window length T_win, overlapped by ``overlap`` (0.5 by
   default), mean removed and Hann-tapered. The windowed Fourier transform of every segment is
   evaluated directly at the requested frequencies (a chirp-z style evaluation, so the frequency grid is
   free and logarithmic, not tied to the FFT bins).
2. Auto and cross spectra are averaged over all segments of all records (records are never joined
   across their ends): one-sided densities G [unit^2 / Hz] with the usual Hann window normalization.
3. SISO: H = G_xy / G_xx, coherence gamma^2 = |G_xy|^2 / (G_xx G_yy).
   MISO (several inputs): H = G_yx G_xx^-1 per frequency, partial coherence of every input with the
   other inputs conditioned out, multiple coherence of every output. This removes the part of an
   output caused by a correlated secondary input (closed-loop flight, cross-axis pilot inputs).
4. Composite: one window length trades low-frequency reach (long windows) against random error (short
   windows, more averages). Spectra from several windows are combined per frequency with weights
   1 / eps_r^2, eps_r = sqrt(1 - gamma^2) / (|gamma| sqrt(2 n_avg)) the normalized random error of the
   response magnitude (Bendat & Piersol); the weighted mean is the closed form of CIFER's weighted
   least-squares composite. A window contributes only at frequencies with at least ``min_cycles``
   periods inside it, and only if the records give it at least ``min_segments`` segments (and more
   than the number of inputs): with few averages the coherence estimate is biased towards 1 and would
   earn the window a weight it does not deserve.

API (stable):

- :func:`estimate` ``(t_or_dt, x, y, windows_s=..., overlap=0.5, omega=None) -> FrequencyResponse``
  SISO; ``x`` and ``y`` may be arrays or lists of arrays (several records).
- :func:`estimate_miso` ``(t_or_dt, X, Y, ...) -> MisoResponse``; ``X`` (n, n_in), ``Y`` (n, n_out) or
  lists of them.
- :func:`bode` ``(H) -> (mag_dB, phase_deg)``; :func:`log_grid`; :func:`random_error`;
  :func:`usable_windows` (the windows a set of records supports).

Frequencies are in rad/s throughout.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

DEFAULT_WINDOWS_S = (5.0, 10.0, 20.0, 30.0)


@dataclass(frozen=True)
class FrequencyResponse:
    """A SISO frequency response y/x on the grid ``omega`` [rad/s].

    H complex, coherence gamma^2 in [0, 1], Gxx Gyy (real) and Gxy (complex) one-sided spectral
    densities [unit^2/Hz], n_avg the effective number of averages behind each point (composite) and
    random_error the normalized random error of |H|.
    """

    omega: np.ndarray
    H: np.ndarray
    coherence: np.ndarray
    Gxx: np.ndarray
    Gyy: np.ndarray
    Gxy: np.ndarray
    n_avg: np.ndarray
    random_error: np.ndarray

    def bode(self) -> tuple[np.ndarray, np.ndarray]:
        """(magnitude dB, phase deg, unwrapped along frequency)."""
        return bode(self.H)

    def select(self, mask: np.ndarray) -> FrequencyResponse:
        """The points where ``mask`` is true."""
        return FrequencyResponse(*(getattr(self, f)[mask] for f in _FR_FIELDS))


_FR_FIELDS = ("omega", "H", "coherence", "Gxx", "Gyy", "Gxy", "n_avg", "random_error")


@dataclass(frozen=True)
class MisoResponse:
    """Conditioned responses of n_out outputs to n_in simultaneous inputs on ``omega`` [rad/s].

    H (n_w, n_out, n_in) complex; coherence (n_w, n_out, n_in) partial coherence of each input with the
    other inputs removed; multiple_coherence (n_w, n_out); G (n_w, n_out, n_in + 1, n_in + 1) the
    composite spectral matrix of (x_1 .. x_n_in, y_o) for each output o (each output has its own
    composite weights).
    """

    omega: np.ndarray
    H: np.ndarray
    coherence: np.ndarray
    multiple_coherence: np.ndarray
    G: np.ndarray
    n_avg: np.ndarray

    def pair(self, out: int, inp: int) -> FrequencyResponse:
        """One conditioned input-output pair as a :class:`FrequencyResponse`."""
        n_in = self.H.shape[2]
        g2 = self.coherence[:, out, inp]
        return FrequencyResponse(
            omega=self.omega,
            H=self.H[:, out, inp],
            coherence=g2,
            Gxx=self.G[:, out, inp, inp].real,
            Gyy=self.G[:, out, n_in, n_in].real,
            Gxy=self.G[:, out, inp, n_in],
            n_avg=self.n_avg[:, out],
            random_error=random_error(g2, self.n_avg[:, out]),
        )


def bode(H: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Magnitude [dB] and phase [deg] of complex responses; phase unwrapped along the first axis."""
    H = np.asarray(H)
    mag = 20.0 * np.log10(np.maximum(np.abs(H), 1e-300))
    phase = np.degrees(np.unwrap(np.angle(H), axis=0))
    return mag, phase


def log_grid(omega_min: float, omega_max: float, n: int = 100) -> np.ndarray:
    """``n`` logarithmically spaced frequencies [rad/s]."""
    if not 0 < omega_min < omega_max:
        raise ValueError(f"frequency range must satisfy 0 < min < max, got {omega_min}..{omega_max} rad/s")
    return np.geomspace(omega_min, omega_max, n)


def random_error(coherence: np.ndarray, n_avg: np.ndarray | float) -> np.ndarray:
    """Normalized random error of |H|: sqrt(1 - gamma^2) / (|gamma| sqrt(2 n_avg))."""
    g2 = np.clip(np.asarray(coherence, dtype=float), 1e-12, 1.0)
    return np.sqrt(1.0 - g2) / (np.sqrt(g2) * np.sqrt(2.0 * np.maximum(n_avg, 1e-12)))


def _as_records(data: np.ndarray | Sequence[np.ndarray], ndim: int, name: str) -> list[np.ndarray]:
    if isinstance(data, np.ndarray):
        data = [data]
    recs = []
    for a in data:
        a = np.asarray(a, dtype=float)
        if a.ndim == 1 and ndim == 2:
            a = a[:, None]
        if a.ndim != ndim:
            raise ValueError(f"{name}: expected {ndim}-D arrays, got shape {a.shape}")
        if not np.all(np.isfinite(a)):
            raise ValueError(f"{name}: contains non-finite values")
        recs.append(a)
    if not recs:
        raise ValueError(f"{name}: no records")
    return recs


def _sample_period(t_or_dt: float | np.ndarray | Sequence[np.ndarray]) -> float:
    if np.isscalar(t_or_dt):
        dt = float(t_or_dt)  # type: ignore[arg-type]
    else:
        ts = [np.asarray(t_or_dt, dtype=float)] if isinstance(t_or_dt, np.ndarray) else list(t_or_dt)
        diffs = np.concatenate([np.diff(np.asarray(t, dtype=float)) for t in ts])
        if diffs.size == 0:
            raise ValueError("time: at least two samples are needed")
        dt = float(np.median(diffs))
        if np.max(np.abs(diffs - dt)) > 1e-3 * dt:
            raise ValueError("time: samples are not evenly spaced (resample the recording first)")
    if not (math.isfinite(dt) and dt > 0):
        raise ValueError(f"sample period must be positive, got {dt}")
    return dt


def _segment_spectra(
    Z: list[np.ndarray], dt: float, window_s: float, overlap: float, omega: np.ndarray
) -> tuple[np.ndarray, int]:
    """Averaged spectral matrix G (n_w, nz, nz) of the records Z (each (n, nz)) for one window."""
    nw = round(window_s / dt)
    if nw < 8:
        raise ValueError(f"window {window_s} s is shorter than 8 samples")
    step = max(1, round(nw * (1.0 - overlap)))
    k = np.arange(nw)
    w = 0.5 - 0.5 * np.cos(2.0 * np.pi * k / nw)  # Hann
    # windowed DFT basis at the requested frequencies, (nw, n_w)
    E = w[:, None] * np.exp(-1j * np.outer(k * dt, omega))
    nz = Z[0].shape[1]
    G = np.zeros((omega.size, nz, nz), dtype=complex)
    count = 0
    for z in Z:
        n = z.shape[0]
        starts = range(0, n - nw + 1, step)
        for s in starts:
            seg = z[s : s + nw]
            seg = seg - seg.mean(axis=0)
            F = seg.T @ E  # (nz, n_w)
            G += np.einsum("iw,jw->wij", F.conj(), F)
            count += 1
    if count == 0:
        return G, 0
    scale = 2.0 * dt / (np.sum(w**2) * count)
    return G * scale, count


def _segment_count(lengths: list[int], dt: float, window_s: float, overlap: float) -> int:
    """Number of segments ``_segment_spectra`` cuts from records of these lengths."""
    nw = round(window_s / dt)
    step = max(1, round(nw * (1.0 - overlap)))
    return sum((n - nw) // step + 1 for n in lengths if n >= nw)


def usable_windows(
    lengths: Sequence[int],
    dt: float,
    windows_s: Sequence[float],
    overlap: float = 0.5,
    n_in: int = 1,
    min_segments: int = 6,
) -> list[float]:
    """The window lengths [s] that records of these sample counts support (enough segments)."""
    need = max(min_segments, n_in + 2)
    return sorted(
        w
        for w in {float(x) for x in windows_s}
        if w > 0 and _segment_count(list(lengths), dt, w, overlap) >= need
    )


def _effective_averages(count: int, overlap: float) -> float:
    """Independent averages behind ``count`` Hann segments overlapped by ``overlap`` (Welch 1967)."""
    if count <= 1:
        return float(count)
    # correlation of adjacent Hann segments at 50 % overlap is 0.167^2 in variance terms
    rho = 0.167 if abs(overlap - 0.5) < 0.26 else 0.0
    return count / (1.0 + 2.0 * rho**2)


def _miso_from_G(G: np.ndarray, n_in: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """H (n_w, n_out, n_in), partial coherence (n_w, n_out, n_in), multiple coherence (n_w, n_out)."""
    Gxx = G[:, :n_in, :n_in]
    Gxy = G[:, :n_in, n_in:]  # E[X^* Y]
    Gyy = G[:, n_in:, n_in:]
    n_w, n_out = G.shape[0], G.shape[1] - n_in
    H = np.zeros((n_w, n_out, n_in), dtype=complex)
    part = np.zeros((n_w, n_out, n_in))
    mult = np.zeros((n_w, n_out))
    for f in range(n_w):
        try:
            Hf = np.linalg.solve(Gxx[f], Gxy[f])  # (n_in, n_out): Gxx H^T = Gxy
        except np.linalg.LinAlgError:
            Hf = np.linalg.lstsq(Gxx[f], Gxy[f], rcond=None)[0]
        H[f] = Hf.T
        for o in range(n_out):
            gyy = Gyy[f, o, o].real
            explained = np.real(np.conj(Gxy[f, :, o]) @ Hf[:, o])
            mult[f, o] = explained / gyy if gyy > 0 else 0.0
            for i in range(n_in):
                others = [j for j in range(n_in) if j != i]
                # condition x_i and y_o on the other inputs
                if others:
                    Goo = Gxx[f][np.ix_(others, others)]
                    Gio = Gxx[f][i, others]
                    Gyo = np.conj(Gxy[f][others, o])  # E[Y^* X_others]
                    try:
                        inv = np.linalg.inv(Goo)
                    except np.linalg.LinAlgError:
                        inv = np.linalg.pinv(Goo)
                    g_ii = Gxx[f, i, i] - Gio @ inv @ np.conj(Gio)
                    g_yy = Gyy[f, o, o] - Gyo @ inv @ np.conj(Gyo)
                    g_iy = Gxy[f, i, o] - Gio @ inv @ Gxy[f][others, o]
                else:
                    g_ii, g_yy, g_iy = Gxx[f, i, i], Gyy[f, o, o], Gxy[f, i, o]
                den = np.real(g_ii) * np.real(g_yy)
                part[f, o, i] = abs(g_iy) ** 2 / den if den > 0 else 0.0
    return H, np.clip(part, 0.0, 1.0), np.clip(mult, 0.0, 1.0)


def _window_set(
    dt: float, windows_s: Sequence[float], records: list[np.ndarray], overlap: float
) -> list[float]:
    if not 0.0 <= overlap < 1.0:
        raise ValueError(f"overlap must be in [0, 1), got {overlap}")
    longest = max(r.shape[0] for r in records) * dt
    wins = sorted({float(w) for w in windows_s if w > 0 and w <= longest + 1e-9})
    if not wins:
        raise ValueError(
            f"no window fits the records (longest record {longest:.1f} s, windows {list(windows_s)} s)"
        )
    return wins


def estimate_miso(
    t_or_dt: float | np.ndarray | Sequence[np.ndarray],
    X: np.ndarray | Sequence[np.ndarray],
    Y: np.ndarray | Sequence[np.ndarray],
    windows_s: Sequence[float] = DEFAULT_WINDOWS_S,
    overlap: float = 0.5,
    omega: np.ndarray | None = None,
    min_cycles: float = 2.0,
    min_segments: int = 6,
) -> MisoResponse:
    """Composite conditioned MISO responses of outputs ``Y`` to inputs ``X`` (see the module doc).

    ``t_or_dt`` is the sample period [s] or the time vector(s). ``omega`` defaults to 100 log-spaced
    points from the lowest frequency the longest window resolves to 0.8 times Nyquist.
    """
    dt = _sample_period(t_or_dt)
    Xs = _as_records(X, 2, "inputs")
    Ys = _as_records(Y, 2, "outputs")
    if len(Xs) != len(Ys) or any(a.shape[0] != b.shape[0] for a, b in zip(Xs, Ys, strict=True)):
        raise ValueError("inputs and outputs must have the same records and lengths")
    n_in, n_out = Xs[0].shape[1], Ys[0].shape[1]
    wins = _window_set(dt, windows_s, Xs, overlap)
    need = max(min_segments, n_in + 2)
    wins = [w for w in wins if _segment_count([x.shape[0] for x in Xs], dt, w, overlap) >= need]
    if not wins:
        raise ValueError(
            f"no window gives {need} segments (windows {sorted(windows_s)} s, "
            f"longest record {max(x.shape[0] for x in Xs) * dt:.1f} s): use shorter windows or longer records"
        )
    if omega is None:
        omega = log_grid(2.0 * np.pi * min_cycles / wins[-1], 0.8 * np.pi / dt, 100)
    omega = np.asarray(omega, dtype=float)
    Z = [np.hstack([x, y]) for x, y in zip(Xs, Ys, strict=True)]
    nz = n_in + n_out
    num = np.zeros((omega.size, n_out, nz, nz), dtype=complex)
    wsum = np.zeros((omega.size, n_out))
    navg = np.zeros((omega.size, n_out))
    for win in wins:
        G, count = _segment_spectra(Z, dt, win, overlap, omega)
        n_d = _effective_averages(count, overlap)
        _, _, mult = _miso_from_G(G, n_in)
        ok = omega >= 2.0 * np.pi * min_cycles / win
        err = random_error(mult, n_d)  # (n_w, n_out)
        wgt = np.where(ok[:, None], 1.0 / np.maximum(err, 1e-6) ** 2, 0.0)
        num += wgt[:, :, None, None] * G[:, None, :, :]
        wsum += wgt
        navg += wgt * n_d
    if np.any(wsum.sum(axis=1) == 0):
        bad = omega[wsum.sum(axis=1) == 0]
        raise ValueError(
            f"no window resolves {bad.min():.3g}..{bad.max():.3g} rad/s "
            f"(longest window {wins[-1]:.1f} s; use longer records or a higher minimum frequency)"
        )
    H = np.zeros((omega.size, n_out, n_in), dtype=complex)
    part = np.zeros((omega.size, n_out, n_in))
    mult = np.zeros((omega.size, n_out))
    Gc = np.zeros((omega.size, n_out, n_in + 1, n_in + 1), dtype=complex)
    for o in range(n_out):
        Go = num[:, o] / np.maximum(wsum[:, o], 1e-300)[:, None, None]
        idx = [*range(n_in), n_in + o]
        Gc[:, o] = Go[:, idx][:, :, idx]
        Hi, Pi, Mi = _miso_from_G(Gc[:, o], n_in)
        H[:, o] = Hi[:, 0]
        part[:, o] = Pi[:, 0]
        mult[:, o] = Mi[:, 0]
    n_eff = navg / np.maximum(wsum, 1e-300)
    return MisoResponse(omega=omega, H=H, coherence=part, multiple_coherence=mult, G=Gc, n_avg=n_eff)


def estimate(
    t_or_dt: float | np.ndarray | Sequence[np.ndarray],
    x: np.ndarray | Sequence[np.ndarray],
    y: np.ndarray | Sequence[np.ndarray],
    windows_s: Sequence[float] = DEFAULT_WINDOWS_S,
    overlap: float = 0.5,
    omega: np.ndarray | None = None,
    min_cycles: float = 2.0,
    min_segments: int = 6,
) -> FrequencyResponse:
    """Composite SISO response y/x with coherence (see the module doc for the method)."""
    xs = _as_records(x, 1, "input")
    ys = _as_records(y, 1, "output")
    m = estimate_miso(
        t_or_dt,
        [a[:, None] for a in xs],
        [b[:, None] for b in ys],
        windows_s,
        overlap,
        omega,
        min_cycles,
        min_segments,
    )
    return m.pair(0, 0)
