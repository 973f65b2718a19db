"""Step 4, flight tests: K_a from a pirouette, and the frequency-domain identification of Eqs 51-52.

Frequency-domain identification as CIFER does it (Tischler & Remple, *Aircraft and Rotorcraft System
Identification*, 2nd ed., 2012, ch. 7-11):

- Responses: the hover sweep recordings give the conditioned MISO responses of (p, q) to (delta_lat,
  delta_lon) by composite windowing (:mod:`heli_sitl.freqresp`). The on-axis pairs p/delta_lat and
  q/delta_lon (the paper's Fig 8) are always fitted; the off-axis pairs p/delta_lon and q/delta_lat
  join the fit over their coherent bands (at least 5 points), because the on-axis responses depend on
  the two coupling terms only through their product: without the off-axis data the couplings are not
  separately identifiable (their insensitivities and CR bounds say so).
- Frequencies: per response, n_omega = 20 points log-spaced over the widest contiguous band where
  the coherence is at least 0.6; bands below the threshold are reported with the likely reason.
- Cost, Eq 55: J_ave = (1/n_TF) sum_s (20/n_omega) sum_omega W_gamma [(|F_c| - |F|)^2 + 0.01745
  (angle F_c - angle F)^2], magnitudes in dB, phases in deg, W_gamma = 2.4964 (1 - exp(-gamma^2))^2.
  With n_omega = 20 the factor 20/n_omega is 1 and this is the paper's expression.
- Parameters: L_bs, M_as, tau_e = tau_mr + tau_sb, A_bs_c = tau_mr A_bs / tau_e, B_as_c = tau_mr B_as /
  tau_e; the input gains follow from the ground-test linkage ratios by Eq 54.
- Statistics from the Gauss-Newton Hessian H of the summed cost J = sum_s J_s: Cramer-Rao bound
  CR_i = sqrt((H^-1)_ii) and insensitivity I_i = 1 / sqrt(H_ii), both in percent of the parameter;
  guidelines CR <= 20 %, I <= 10 %, J_ave <= 100.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import least_squares

from heli_sitl import freqresp as fr
from heli_sitl.model import hover_model as hm
from heli_sitl.recording import Recording

PARAM_NAMES = ("L_bs", "M_as", "tau_e", "A_bs_c", "B_as_c")
PARAM_UNITS = {"L_bs": "1/s^2", "M_as": "1/s^2", "tau_e": "s", "A_bs_c": "1/s", "B_as_c": "1/s"}
PARAM_MEANING = {
    "L_bs": "lateral rotor spring derivative",
    "M_as": "longitudinal rotor spring derivative",
    "tau_e": "effective rotor time constant tau_mr + tau_sb",
    "A_bs_c": "coupling tau_mr A_bs / (tau_mr + tau_sb)",
    "B_as_c": "coupling tau_mr B_as / (tau_mr + tau_sb)",
}
# (output, input, output index, input index); the first two (on-axis) are required, the off-axis two
# are used where coherent: on-axis responses alone fix only the product of the two coupling terms.
PAIRS = (
    ("p", "delta_lat", 0, 0),
    ("q", "delta_lon", 1, 1),
    ("p", "delta_lon", 0, 1),
    ("q", "delta_lat", 1, 0),
)
W_PHASE = 0.01745
DEFAULT_WINDOWS_S = (4.0, 8.0, 15.0, 30.0)


class IdentificationError(ValueError):
    """Flight data that cannot give the parameters; the message says which response, band and why."""


@dataclass(frozen=True)
class Linkage:
    """Bell-Hiller linkage ratios from the ground tests (Table 3, category C)."""

    A_lon: float
    B_lat: float
    C_lon: float
    D_lat: float
    K_sb: float = 1.0

    def input_gains(self, tau_e: float) -> tuple[float, float]:
        """(A_lon_eff, B_lat_eff) of Eq 54 [rad/s]."""
        return (self.A_lon + self.K_sb * self.C_lon) / tau_e, (self.B_lat + self.K_sb * self.D_lat) / tau_e


@dataclass(frozen=True)
class Band:
    """A frequency band [rad/s] of a response with low coherence, and why."""

    response: str
    omega_lo: float
    omega_hi: float
    mean_coherence: float
    reason: str

    def message(self, threshold: float) -> str:
        return (
            f"{self.response}: coherence below {threshold} from {self.omega_lo:.3g} to {self.omega_hi:.3g} "
            f"rad/s (mean {self.mean_coherence:.2f}): {self.reason}"
        )


@dataclass
class ResponseData:
    """One measured response and the points of the fit."""

    name: str
    pair: int  # index into PAIRS
    response: fr.FrequencyResponse  # the whole composite response
    fit: fr.FrequencyResponse  # the n_omega points used
    low_bands: list[Band]


@dataclass
class HoverFit:
    """Result of the Eq 51 identification."""

    values: dict[str, float]
    cr_percent: dict[str, float]
    insensitivity_percent: dict[str, float]
    J_ave: float
    J: dict[str, float]
    hover: hm.HoverParams
    modes: list[dict[str, float]]
    responses: list[ResponseData]
    delay_s: float
    warnings: list[str] = field(default_factory=list)

    def as_dict(self) -> dict:
        return {
            "parameters": {
                k: {
                    "value": self.values[k],
                    "unit": PARAM_UNITS[k],
                    "cr_bound_percent": self.cr_percent[k],
                    "insensitivity_percent": self.insensitivity_percent[k],
                    "meaning": PARAM_MEANING[k],
                }
                for k in PARAM_NAMES
            },
            "input_gains": {"A_lon_eff": self.hover.A_lon_eff, "B_lat_eff": self.hover.B_lat_eff},
            "J_ave": self.J_ave,
            "J": self.J,
            "eigenvalues": self.modes,
            "frequency_points": {
                r.name: {
                    "n": int(r.fit.omega.size),
                    "omega_min": float(r.fit.omega.min()),
                    "omega_max": float(r.fit.omega.max()),
                }
                for r in self.responses
            },
            "input_delay_s": self.delay_s,
            "warnings": self.warnings,
        }


# --- pirouette -------------------------------------------------------------------------------------


@dataclass(frozen=True)
class GainFit:
    value: float
    residual: float  # rms [unit of the output]
    n: int


def pirouette_gain(rec: Recording, settle_rate: float = 0.05) -> GainFit:
    """K_a = r / delta_ped over the steady part of a pirouette (Eq 49 at rest: r = K_a delta_ped).

    Steady samples: pedal held (at least half its largest deflection) and the 1-s smoothed yaw
    acceleration below ``settle_rate`` rad/s^2.
    """
    t, d, r = rec.time, rec.column("delta_ped"), rec.column("r")
    if len(t) < 20:
        raise IdentificationError(
            f"{rec.source or 'pirouette'}: too short for a pirouette ({len(t)} samples)"
        )
    dt = rec.sample_period
    k = max(1, round(1.0 / dt))
    r_s = np.convolve(r, np.ones(k) / k, mode="same")
    r_dot = np.gradient(r_s, t)
    peak = float(np.max(np.abs(d)))
    if peak < 1e-3:
        raise IdentificationError(f"{rec.source or 'pirouette'}: delta_ped is zero throughout: no pirouette")
    steady = (np.abs(d) >= 0.5 * peak) & (np.abs(r_dot) < settle_rate)
    steady[: k // 2] = False
    steady[len(t) - k // 2 :] = False
    if steady.sum() * dt < 2.0:
        raise IdentificationError(
            f"{rec.source or 'pirouette'}: less than 2 s of steady yaw rate with the pedal held "
            f"({steady.sum() * dt:.1f} s): hold the pedal longer"
        )
    ds, rs = d[steady], r[steady]
    K_a = float(ds @ rs / (ds @ ds))
    res = float(np.sqrt(np.mean((rs - K_a * ds) ** 2)))
    return GainFit(K_a, res, int(steady.sum()))


# --- frequency responses ---------------------------------------------------------------------------


def hover_responses(
    recordings: Sequence[Recording],
    windows_s: Sequence[float] = DEFAULT_WINDOWS_S,
    omega: np.ndarray | None = None,
) -> fr.MisoResponse:
    """Conditioned responses of (p, q) to (delta_lat, delta_lon) from hover sweep recordings.

    Only delta_lat, delta_lon, p and q are used (the flapping, position, heading and accelerometer
    need not be recorded); each segment of a recording is a record of its own (the spectra never
    reach across a gap)."""
    if not recordings:
        raise IdentificationError("no sweep recordings given")
    parts = []
    for rec in recordings:
        for name in ("delta_lat", "delta_lon", "p", "q"):
            if not rec.recorded(name):
                raise IdentificationError(
                    f"{rec.source or 'sweep'}: {name} is not recorded (step 4 needs it)"
                )
        for k in range(len(rec.segments)):
            seg = rec.segment(k)
            cols = np.column_stack([seg.column(c) for c in ("delta_lat", "delta_lon", "p", "q")])
            if not np.all(np.isfinite(cols)):
                raise IdentificationError(
                    f"{rec.source or 'sweep'}: delta_lat, delta_lon, p or q not recorded over part of "
                    f"segment {k + 1} (t = {seg.time[0]:.2f}-{seg.time[-1]:.2f} s)"
                )
            if len(seg) > 1:
                parts.append(seg)
    recordings = parts
    dts = [rec.sample_period for rec in recordings]
    if max(dts) - min(dts) > 1e-6 * max(dts):
        raise IdentificationError(f"sweep recordings have different sample periods {sorted(set(dts))} s")
    X = [np.column_stack([rec.column("delta_lat"), rec.column("delta_lon")]) for rec in recordings]
    Y = [np.column_stack([rec.column("p"), rec.column("q")]) for rec in recordings]
    dt = dts[0]
    if omega is None:
        usable = fr.usable_windows([len(rec) for rec in recordings], dt, windows_s, n_in=2)
        if not usable:
            longest = max(len(rec) for rec in recordings) * dt
            raise IdentificationError(
                f"sweeps: too short for the windows {list(windows_s)} s (longest recording {longest:.1f} s)"
            )
        w_lo = max(0.1, 2.0 * 2.0 * math.pi / usable[-1])
        omega = fr.log_grid(w_lo, min(60.0, 0.5 * math.pi / dt), 120)
    try:
        return fr.estimate_miso(dt, X, Y, windows_s=windows_s, omega=omega)
    except ValueError as exc:
        raise IdentificationError(f"sweeps: {exc}") from None


def _bands(mask: np.ndarray) -> list[tuple[int, int]]:
    out, start = [], None
    for i, m in enumerate(mask):
        if m and start is None:
            start = i
        if not m and start is not None:
            out.append((start, i - 1))
            start = None
    if start is not None:
        out.append((start, len(mask) - 1))
    return out


def low_coherence_bands(name: str, r: fr.FrequencyResponse, threshold: float = 0.6) -> list[Band]:
    """Bands where the coherence is below ``threshold``, each with the likely reason."""
    good = r.coherence >= threshold
    # input power where the response is good: a band with 1 % of it is not excited by the sweep
    ref = float(np.median(r.Gxx[good])) if good.any() else float(np.max(r.Gxx, initial=0.0))
    bands = []
    for i0, i1 in _bands(r.coherence < threshold):
        sl = slice(i0, i1 + 1)
        g = float(np.mean(r.coherence[sl]))
        if ref <= 0 or float(np.median(r.Gxx[sl])) < 1e-2 * ref:
            reason = "the input has (almost) no power there: the sweep does not cover this band"
        elif g < 0.1:
            reason = "the output does not follow the input there: no excitation of this axis, or noise"
        else:
            reason = (
                "the input is excited but the output is not linearly related to it there "
                "(sensor noise, turbulence, nonlinearity, or a weak response)"
            )
        bands.append(Band(name, float(r.omega[i0]), float(r.omega[i1]), g, reason))
    return bands


def select_points(
    name: str,
    r: fr.FrequencyResponse,
    threshold: float = 0.6,
    n_omega: int = 20,
    omega_range: tuple[float, float] | None = None,
) -> ResponseData:
    """The n_omega log-spaced fit points with coherence >= threshold (nearest grid points)."""
    in_range = np.ones(r.omega.size, dtype=bool)
    if omega_range is not None:
        in_range = (r.omega >= omega_range[0]) & (r.omega <= omega_range[1])
    sub = r.select(in_range)
    bands = low_coherence_bands(name, sub, threshold)
    ok = sub.coherence >= threshold
    if ok.sum() < 5:
        lo, hi = float(sub.omega.min()), float(sub.omega.max())
        why = bands[0].reason if bands else "too few points"
        raise IdentificationError(
            f"{name}: coherence below {threshold} almost everywhere in {lo:.3g}..{hi:.3g} rad/s "
            f"(max {float(sub.coherence.max()):.2f}, {int(ok.sum())} points above): {why}"
        )
    # the widest contiguous band (in log frequency) of good coherence, as one picks a CIFER fit range:
    # isolated coherent points elsewhere are chance, not a response
    runs = _bands(ok)
    i0, i1 = max(runs, key=lambda b: (math.log(sub.omega[b[1]] / sub.omega[b[0]]), b[1] - b[0]))
    if i1 - i0 + 1 < 5:
        raise IdentificationError(
            f"{name}: no band of at least 5 consecutive frequency points with coherence >= {threshold} "
            f"(widest {sub.omega[i0]:.3g}..{sub.omega[i1]:.3g} rad/s)"
        )
    good = sub.select(np.arange(sub.omega.size)[i0 : i1 + 1])
    targets = np.geomspace(good.omega.min(), good.omega.max(), n_omega)
    idx = np.unique([int(np.argmin(np.abs(np.log(good.omega / w)))) for w in targets])
    return ResponseData(name=name, pair=-1, response=r, fit=good.select(idx), low_bands=bands)


# --- the Eq 51 fit ---------------------------------------------------------------------------------


def _hover(theta: np.ndarray, link: Linkage) -> hm.HoverParams:
    L, M, tau, a, b = (float(v) for v in theta)
    A_eff, B_eff = link.input_gains(tau)
    return hm.HoverParams(L, M, tau, a, b, A_eff, B_eff)


def model_response(
    theta: np.ndarray, link: Linkage, omega: np.ndarray, pair: int, delay_s: float
) -> np.ndarray:
    """Model response of one input-output pair (index into PAIRS) at ``omega``."""
    A, B, _ = hm.state_space(_hover(theta, link))
    _, _, o, i = PAIRS[pair]
    M = 1j * omega[:, None, None] * np.eye(4)[None] - A[None]
    x = np.linalg.solve(M, np.broadcast_to(B[:, i], (omega.size, 4))[..., None])[..., 0]
    return x[:, o] * np.exp(-1j * omega * delay_s)  # C selects p (o = 0) or q (o = 1), Eq 52


def _weights(coherence: np.ndarray) -> np.ndarray:
    return 2.4964 * (1.0 - np.exp(-coherence)) ** 2


def _residuals(theta: np.ndarray, data: list[ResponseData], link: Linkage, delay_s: float) -> np.ndarray:
    res = []
    for d in data:
        Hc = model_response(theta, link, d.fit.omega, d.pair, delay_s)
        mag_m = 20.0 * np.log10(np.abs(d.fit.H))
        mag_c = 20.0 * np.log10(np.maximum(np.abs(Hc), 1e-12))
        dph = np.degrees(np.angle(Hc / d.fit.H))  # wrapped phase difference
        scale = np.sqrt(_weights(d.fit.coherence) * 20.0 / d.fit.omega.size)
        res.append(scale * (mag_c - mag_m))
        res.append(scale * math.sqrt(W_PHASE) * dph)
    return np.concatenate(res)


def cost(
    theta: np.ndarray, data: list[ResponseData], link: Linkage, delay_s: float = 0.0
) -> dict[str, float]:
    """J per response and J_ave of Eq 55."""
    r = _residuals(theta, data, link, delay_s)
    out, k = {}, 0
    for d in data:
        n = 2 * d.fit.omega.size
        out[d.name] = float(np.sum(r[k : k + n] ** 2))
        k += n
    out["J_ave"] = float(np.mean([out[d.name] for d in data]))
    return out


def _start(data: list[ResponseData], tau_e0: float) -> list[np.ndarray]:
    """Start values: spring derivatives from the resonance frequencies, couplings of both signs."""
    starts = []
    peaks = []
    for d in data[:2]:
        # the resonance inside the coherent fit band (outside it a noise peak can be higher)
        r = d.response
        band = (r.omega >= d.fit.omega.min()) & (r.omega <= d.fit.omega.max()) & (r.coherence >= 0.6)
        w, mag = r.omega[band], np.abs(r.H[band])
        peaks.append(float(w[int(np.argmax(mag))]))
    L0, M0 = peaks[0] ** 2, peaks[1] ** 2
    for a0, b0 in ((2.0, 2.0), (-2.0, -2.0), (2.0, -2.0), (-2.0, 2.0)):
        starts.append(np.array([L0, M0, tau_e0, a0, b0]))
    return starts


def statistics(
    theta: np.ndarray, data: list[ResponseData], link: Linkage, delay_s: float
) -> tuple[dict[str, float], dict[str, float], np.ndarray]:
    """CR bounds and insensitivities [%] from the Gauss-Newton Hessian of J = sum_s J_s."""
    h = 1e-6 * np.maximum(np.abs(theta), 1e-3)
    r0 = _residuals(theta, data, link, delay_s)
    Jr = np.empty((r0.size, theta.size))
    for i in range(theta.size):
        tp, tm = theta.copy(), theta.copy()
        tp[i] += h[i]
        tm[i] -= h[i]
        Jr[:, i] = (_residuals(tp, data, link, delay_s) - _residuals(tm, data, link, delay_s)) / (2 * h[i])
    H = 2.0 * Jr.T @ Jr
    try:
        cov = np.linalg.inv(H)
    except np.linalg.LinAlgError:
        cov = np.linalg.pinv(H)
    cr = {n: float(100.0 * math.sqrt(max(cov[i, i], 0.0)) / abs(theta[i])) for i, n in enumerate(PARAM_NAMES)}
    ins = {n: float(100.0 / math.sqrt(H[i, i]) / abs(theta[i])) for i, n in enumerate(PARAM_NAMES)}
    return cr, ins, H


def identify_hover(
    recordings: Sequence[Recording] | fr.MisoResponse,
    link: Linkage,
    tau_e0: float = 0.3,
    coherence_min: float = 0.6,
    n_omega: int = 20,
    omega_range: tuple[float, float] | None = None,
    windows_s: Sequence[float] = DEFAULT_WINDOWS_S,
    delay_s: float = 0.0,
    off_axis: bool = True,
    off_axis_min: float = 2.0,
) -> HoverFit:
    """Identify the Eq 51 parameters from hover sweep recordings (or their MISO responses).

    ``delay_s`` is a known, fixed equivalent input delay applied to the model (e.g. half the sample
    period for sampled-and-held commands); it is not identified. Off-axis responses are fitted from
    ``off_axis_min`` [rad/s] up: below it the weak off-axis responses are shaped by the translational
    dynamics and the pilot's loop, which Eq 51 leaves out.
    """
    miso = recordings if isinstance(recordings, fr.MisoResponse) else hover_responses(recordings, windows_s)
    data = []
    notes = []
    for k, (name, inp, o, i) in enumerate(PAIRS):
        if k >= 2 and not off_axis:
            break
        try:
            rng = omega_range
            if k >= 2:
                lo = max(off_axis_min, omega_range[0]) if omega_range else off_axis_min
                rng = (lo, omega_range[1] if omega_range else math.inf)
            d = select_points(f"{name}/{inp}", miso.pair(o, i), coherence_min, n_omega, rng)
        except IdentificationError as exc:
            if k < 2:
                raise
            notes.append(f"off-axis response left out of the fit: {exc}")
            continue
        d.pair = k
        data.append(d)
    best = None
    lo = np.array([1.0, 1.0, 0.01, -50.0, -50.0])
    hi = np.array([1e5, 1e5, 5.0, 50.0, 50.0])
    for x0 in _start(data, tau_e0):
        x0 = np.clip(x0, lo * 1.01, hi * 0.99)
        sol = least_squares(
            _residuals,
            x0,
            args=(data, link, delay_s),
            bounds=(lo, hi),
            x_scale=np.abs(x0) + np.array([1, 1, 0.05, 1, 1]),
            xtol=1e-12,
            ftol=1e-12,
            gtol=1e-12,
            max_nfev=400,
        )
        if best is None or sol.cost < best.cost:
            best = sol
    theta = best.x
    J = cost(theta, data, link, delay_s)
    cr, ins, _ = statistics(theta, data, link, delay_s)
    hp = _hover(theta, link)
    warnings = notes + [b.message(coherence_min) for d in data[:2] for b in d.low_bands]
    if J["J_ave"] > 100.0:
        warnings.append(
            f"J_ave = {J['J_ave']:.1f} exceeds the guideline of 100: the model does not match well"
        )
    for n in PARAM_NAMES:
        if cr[n] > 20.0:
            warnings.append(f"{n}: Cramer-Rao bound {cr[n]:.1f} % exceeds 20 %: poorly identifiable")
        if ins[n] > 10.0:
            warnings.append(f"{n}: insensitivity {ins[n]:.1f} % exceeds 10 %: the fit hardly depends on it")
    return HoverFit(
        values=dict(zip(PARAM_NAMES, map(float, theta), strict=True)),
        cr_percent=cr,
        insensitivity_percent=ins,
        J_ave=J["J_ave"],
        J={k: v for k, v in J.items() if k != "J_ave"},
        hover=hp,
        modes=hm.modes(hp),
        responses=data,
        delay_s=delay_s,
        warnings=warnings,
    )


# --- checks after the fit (the paper's four steps) -------------------------------------------------


def inertia_check(fit: HoverFit, J_xx: float, J_yy: float) -> dict[str, float]:
    """Eq 56: L_bs / M_as against J_yy / J_xx, and their difference [%]."""
    r_id = fit.values["L_bs"] / fit.values["M_as"]
    r_j = J_yy / J_xx
    return {"L_bs_over_M_as": r_id, "J_yy_over_J_xx": r_j, "difference_percent": 100.0 * (r_id - r_j) / r_j}


def spring_constant(
    fit: HoverFit, m: float, g: float, H_mr: float, J_xx: float, J_yy: float
) -> dict[str, float]:
    """K_beta from Eq 53 with the roll and the pitch spring derivative, and their average [N*m]."""
    k_roll = fit.values["L_bs"] * J_xx - m * g * H_mr
    k_pitch = fit.values["M_as"] * J_yy - m * g * H_mr
    return {"from_roll": k_roll, "from_pitch": k_pitch, "K_beta": 0.5 * (k_roll + k_pitch)}
