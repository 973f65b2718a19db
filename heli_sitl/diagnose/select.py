"""Selection: fit each candidate on the training windows, test it on the held-out windows.

Fit. The candidate's free parameters minimize the weighted equation error on the training windows
(nonlinear least squares, trust region; log scale for wide-ranging positive parameters).

Identifiability. Cramer-Rao bounds from the Fisher information of the fit, as in the paper's
Table 5: Cov = s^2 tau (J^T J)^-1, with s^2 the residual variance and tau the integral correlation
time of the residuals (the residuals are coloured, so the samples are not independent; tau
inflates the bound to the effective number of samples). A parameter is identifiable when its bound
is at most 20% of its value (the usual frequency-domain identification guideline; the
insensitivity, the bound with the other parameters fixed, is reported beside it). Unidentifiable
parameters of a multi-parameter effect are returned to their neutral value and the rest refitted.

Ranking. The identifiable candidates are ranked by the Akaike information criterion of their
training residuals, AIC = n_eff ln(SSE) + 2 k, n_eff the number of training samples over the
residual correlation time (the same for every candidate of a round); a candidate must lower it.

Test. Only the top-ranked candidate is tested on the held-out windows, which neither the fit nor
the ranking saw: the per-window weighted squared errors of the current model and of the candidate
are compared by a one-sided paired t-test across windows (windows are long against the residual
correlation time, so they are close to independent) at alpha = 0.01; one test per round, so the
level needs no multiplicity correction. The test is two-fold: the candidate is also fitted on the
held-out windows and judged on the training windows, and both folds' window differences enter the
one t-test. It must also reduce the error by at least 2%.

Forward selection. A passing candidate joins the model and the next-best candidates are refitted
on top of it, until the top candidate fails.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import least_squares
from scipy.stats import t as student_t

from heli_sitl.diagnose.catalog import Candidate, Free, start_vector
from heli_sitl.diagnose.core import Evaluator, ModelSpec, correlation_time
from heli_sitl.effects import CATALOG

ALPHA = 0.01
MAX_CR = 0.20
MIN_GAIN = 0.02
PROFILE_ROUNDS = 3  # least-squares runs alternating with the integrator start value
PROFILE_TOL = 2e-4  # ... repeated while the start value moves more than this [1]
AIC_MARGIN = 2.0  # the top candidate must lead every other explanation by this much AIC
TIME_SCAN_S = (0.01, 0.02, 0.04, 0.08, 0.16)  # coarse scan of the start of delays and time constants [s]


# effects that model one physical path in two forms: a close second of the same path does not make
# the first a guess about where the physics is (a 40 ms delay and a 40 ms first-order lag of the
# commands look alike below the sample rate of a 50 Hz log)
KIN = (frozenset({"actuator_delay", "servo_lag"}),)


def paired_improvement(w_a: np.ndarray, w_b: np.ndarray) -> tuple[float, float]:
    """One-sided paired t-test that the per-window errors ``w_b`` are below ``w_a``: (t, p)."""
    d = w_a - w_b
    n = d.size
    if n < 2:
        return 0.0, 1.0
    sd = float(np.std(d, ddof=1))
    t = float(np.mean(d) / (sd / math.sqrt(n))) if sd > 0 else 0.0
    return t, float(student_t.sf(t, n - 1))


def _kin(a: Candidate, b: Candidate) -> bool:
    return a.target == b.target or any({a.target, b.target} <= k for k in KIN)


def _determined(f: Free, value: float, cr_pct: float) -> bool:
    """Is the estimate of ``f`` identified: Cramer-Rao bound at most MAX_CR of the value, and
    inside its plausible range? At a limit the least-squares minimum lies outside the range: the
    value is the limit, not an estimate, and the Fisher bound does not describe it."""
    lo, hi = f.x_bounds
    x = f.to_x(value) if not (f.log and value <= 0) else lo
    at_limit = min(x - lo, hi - x) <= 1e-4 * (hi - lo)
    return cr_pct <= 100 * MAX_CR and not at_limit


@dataclass
class Fit:
    """A fitted and tested candidate."""

    candidate: Candidate
    values: dict[str, float]
    spec: ModelSpec
    cr: dict[str, float] = field(default_factory=dict)  # 1-sigma Cramer-Rao bound, SI
    cr_pct: dict[str, float] = field(default_factory=dict)
    insens_pct: dict[str, float] = field(default_factory=dict)
    int0: float = math.nan  # yaw-gyro integrator start value the fit used
    profiled: bool = False  # ... re-estimated for the fitted model (the tested candidate)
    heldout_sse: float = math.nan
    window_sse: np.ndarray | None = None
    gain: float = math.nan  # held-out error reduction, all channels
    gain_mismatch: float = math.nan  # held-out error reduction on the mismatch channels
    t_stat: float = math.nan
    p_value: float = math.nan
    fold_b: dict[str, float] = field(default_factory=dict)  # the fit on the other fold
    identifiable: bool = False
    train_sse: float = math.nan
    bic: float = math.nan
    passed: bool = False
    reason: str = ""
    pruned: tuple[str, ...] = ()
    cv_window_sse: np.ndarray | None = None  # per-window errors of both folds (cross_validate)

    @property
    def name(self) -> str:
        return self.candidate.name

    def row(self) -> dict:
        return {
            "name": self.name,
            "parameters": dict(self.values),
            "uncertainty": dict(self.cr),
            "cramer_rao_pct": {k: round(v, 2) for k, v in self.cr_pct.items()},
            "held_out_improvement": round(self.gain_mismatch, 4),
            "held_out_improvement_all_channels": round(self.gain, 4),
            "t": round(self.t_stat, 3),
            "p": self.p_value,
            "passed": self.passed,
            "reason": self.reason,
        }


class Selector:
    """Fits and tests candidates against one evaluator."""

    def __init__(self, ev: Evaluator, mismatch_channels: np.ndarray, stride: int = 4) -> None:
        self.ev = ev
        self.mismatch = mismatch_channels
        self.train = ev.prep.mask(True)
        self.test_windows = ~ev.prep.train
        self.stride = stride
        self.n_candidates = 1
        self.n_eff = 1.0
        self.base_window_sse: np.ndarray | None = None  # the base model's, per window (all channels)

    # -- fitting ------------------------------------------------------------------------------
    def _fit(
        self,
        cand: Candidate,
        current: ModelSpec,
        free: tuple[Free, ...],
        mask: np.ndarray | None = None,
        profile: bool = False,
        start: dict[str, float] | None = None,
    ) -> tuple:
        """Least-squares fit of ``free`` (from ``start``, default the candidate's start values) on
        the training windows (or ``mask``). The yaw-gyro integrator start value is the current
        model's; with ``profile`` it is re-estimated for the fitted model and the fit repeated
        while it moves (the profiled nuisance of ``Evaluator.integrator_start``)."""
        idx = np.flatnonzero(self.train if mask is None else mask)[:: self.stride]
        ev = self.ev
        x0 = start_vector(Candidate(cand.name, cand.kind, free, cand.target))
        lo = np.array([f.x_bounds[0] for f in free])
        hi = np.array([f.x_bounds[1] for f in free])
        sc = np.array([f.x_scale for f in free])
        x0 = np.clip(x0, lo + 1e-9 * (hi - lo), hi - 1e-9 * (hi - lo))

        def values_of(z: np.ndarray) -> dict[str, float]:
            x = x0 + sc * z
            return {f.name: f.from_x(float(xi)) for f, xi in zip(free, x, strict=True)}

        def fun(z: np.ndarray, int0: float) -> np.ndarray:
            spec = cand.spec(current, values_of(z))
            return ev.residuals(spec.vehicle.p, spec.vectors(), int0)[idx].ravel()

        int0 = ev.integrator_start(current.vehicle.p, current.vectors())
        z = np.zeros(len(free))
        if start is not None:
            xs = np.array([f.to_x(start[f.name]) for f in free])
            z = np.clip((xs - x0) / sc, (lo - x0) / sc, (hi - x0) / sc)
        elif all(f.unit == "s" and not f.log for f in free):
            # delays and time constants: the equation error is not convex in them (a delay of
            # the multisine's faster components wraps in phase), so a least-squares run from one
            # start value can stop at a local minimum; the start is the best of a coarse scan of
            # one common value
            best = math.inf
            for v in TIME_SCAN_S:
                xs = np.clip(np.full(len(free), v), lo, hi)
                zs = (xs - x0) / sc
                cost = float(np.sum(fun(zs, int0) ** 2))
                if cost < best:
                    best, z = cost, zs
        for it in range(PROFILE_ROUNDS if profile else 1):
            sol = least_squares(
                fun,
                z,
                args=(int0,),
                bounds=((lo - x0) / sc, (hi - x0) / sc),
                diff_step=1e-3,
                x_scale=1.0,
                max_nfev=40 * len(free) if it == 0 else 10 * len(free),
                method="trf",
            )
            z = sol.x
            if not profile:
                break
            spec = cand.spec(current, values_of(z))
            new = ev.integrator_start(spec.vehicle.p, spec.vectors(), int0)
            moved = abs(new - int0) > PROFILE_TOL
            int0 = new
            if not moved:
                break
        self._last_int0 = int0
        vals = values_of(sol.x)
        N = sol.fun.size
        s2 = 2.0 * sol.cost / max(N - len(free), 1)
        tau = max(correlation_time(sol.fun.reshape(idx.size, -1), ev.prep.dt * self.stride), 1.0)
        JtJ = sol.jac.T @ sol.jac
        x = x0 + sc * sol.x
        cov_x = np.full((len(free), len(free)), np.inf)
        try:
            cov_x = s2 * tau * np.linalg.inv(JtJ) * np.outer(sc, sc)
        except np.linalg.LinAlgError:
            pass
        insens = np.sqrt(s2 * tau / np.maximum(np.diag(JtJ), 1e-300)) * sc
        cr = {}
        cr_pct = {}
        ins_pct = {}
        for i, f in enumerate(free):
            d = math.sqrt(max(cov_x[i, i], 0.0)) if np.isfinite(cov_x[i, i]) else math.inf
            v = vals[f.name]
            sd = v * d if f.log else d
            si = v * insens[i] if f.log else insens[i]
            cr[f.name] = sd
            cr_pct[f.name] = 100.0 * sd / abs(v) if v != 0 else math.inf
            ins_pct[f.name] = 100.0 * si / abs(v) if v != 0 else math.inf
        del x
        self._last_train = (2.0 * sol.cost, idx.size / tau)
        return vals, np.array([cr[f.name] for f in free]), tau, (cr, cr_pct, ins_pct)

    def fit(self, cand: Candidate, current: ModelSpec) -> Fit:
        """Fit ``cand`` on top of ``current``, prune unidentifiable parameters, test it."""
        vals, crs, pruned = self._fit_identifiable(cand, current, cand.free, (), False, None)
        return self._finish(cand, current, vals, crs, pruned, False)

    def refine(self, fit: Fit, current: ModelSpec) -> Fit:
        """``fit`` refitted from its values with the integrator start value profiled (the
        candidate a round tests), pruned parameters kept neutral."""
        cand = fit.candidate
        free = tuple(f for f in cand.free if f.name in fit.values)
        vals, crs, pruned = self._fit_identifiable(cand, current, free, fit.pruned, True, fit.values)
        return self._finish(cand, current, vals, crs, pruned, True)

    def _fit_identifiable(
        self,
        cand: Candidate,
        current: ModelSpec,
        free: tuple[Free, ...],
        pruned: tuple[str, ...],
        profile: bool,
        start: dict[str, float] | None,
    ) -> tuple[dict[str, float], tuple, tuple[str, ...]]:
        """Fit, then return the parameters that are not identified (:func:`_determined`) to
        neutral and refit the rest, until all are (at least one is kept): (values, bounds, pruned)."""
        while True:
            vals, _, _, crs = self._fit(cand, current, free, profile=profile, start=start)
            cr_pct = crs[1]
            bad = [f for f in free if not _determined(f, vals[f.name], cr_pct[f.name])]
            if not bad or len(free) == 1:
                return vals, crs, pruned
            if len(bad) == len(free):  # keep the best-determined one
                bad.remove(min(bad, key=lambda f: cr_pct[f.name]))
            pruned += tuple(f.name for f in bad)
            free = tuple(f for f in free if f not in bad)
            if start is not None:
                start = {k: v for k, v in vals.items() if k not in pruned}

    def _finish(
        self, cand: Candidate, current: ModelSpec, vals: dict, crs: tuple, pruned: tuple, profiled: bool
    ) -> Fit:
        cr, cr_pct, ins_pct = crs
        full = {f.name: f.neutral for f in cand.free if f.name in pruned}
        spec = cand.spec(current, {**full, **vals})
        fit = Fit(cand, vals, spec, cr, cr_pct, ins_pct, pruned=pruned)
        fit.int0, fit.profiled = self._last_int0, profiled
        by_name = {f.name: f for f in cand.free}
        fit.identifiable = all(_determined(by_name[k], v, cr_pct[k]) for k, v in vals.items())
        sse, _ = self._last_train
        fit.train_sse = sse
        n_eff = self.n_eff
        fit.bic = float(n_eff * math.log(max(sse, 1e-300)) + 2.0 * len(vals))
        self.test(fit, current)
        if not fit.identifiable:
            fit.passed = False
            fit.reason = (
                "not identifiable (Cramer-Rao bound above 20% of the value, or at a limit of its range)"
            )
        return fit

    def current_bic(self, current: ModelSpec) -> float:
        idx = np.flatnonzero(self.train)[:: self.stride]
        r = self.ev.residuals(current.vehicle.p, current.vectors())[idx]
        tau = max(correlation_time(r, self.ev.prep.dt * self.stride), 1.0)
        self.n_eff = idx.size / tau  # shared by every candidate of the round
        return float(self.n_eff * math.log(float(np.sum(r * r))))

    # -- testing ------------------------------------------------------------------------------
    def heldout(self, spec: ModelSpec, int0: float | None = None) -> np.ndarray:
        """Residuals of ``spec`` everywhere (integrator start ``int0``, default its profiled one)."""
        return self.ev.residuals(spec.vehicle.p, spec.vectors(), int0)

    def test(self, fit: Fit, current: ModelSpec) -> None:
        """Held-out comparison of ``fit`` (fitted on the training windows) with ``current``."""
        ev = self.ev
        res_c = self.heldout(current)
        res_f = self.heldout(fit.spec, fit.int0)
        w = self.test_windows
        mism = self.channels_of(fit.candidate)
        fit.window_sse = ev.window_sse(res_f)[w]
        fit.heldout_sse = float(fit.window_sse.sum())
        self._decide(
            fit,
            ev.window_sse(res_c)[w],
            fit.window_sse,
            ev.window_sse(res_c, mism)[w].sum(),
            ev.window_sse(res_f, mism)[w].sum(),
        )

    def channels_of(self, cand: Candidate) -> np.ndarray:
        """Channels of a candidate's held-out error: those its effect acts on (declared with the
        effect, not chosen from the data), else the located mismatch channels."""
        chans = self.ev.prep.channels
        if cand.kind == "effect":
            own = [chans.index(c) for c in CATALOG[cand.target].channels if c in chans]
            if own:
                return np.array(own)
        return self.mismatch

    def _decide(
        self, fit: Fit, w_c: np.ndarray, w_f: np.ndarray, m_c: float, m_f: float, w_b: float | None = None
    ) -> None:
        """Pass or fail on the held-out windows: significant, at least MIN_GAIN of the current
        model's error, and at least MIN_GAIN of the base model's (``w_b``, the same windows): a
        candidate that takes a fifth of what the effects already found left, when that is a
        thousandth of the mismatch, fits the numerical residue of the recording, not physics."""
        fit.t_stat, fit.p_value = paired_improvement(w_c, w_f)
        fit.gain = float(1.0 - w_f.sum() / w_c.sum())
        fit.gain_mismatch = float(1.0 - m_f / m_c) if m_c > 0 else fit.gain
        share = float((w_c.sum() - w_f.sum()) / w_b) if w_b else fit.gain
        if fit.p_value >= ALPHA:
            fit.passed, fit.reason = False, f"held-out improvement not significant (p = {fit.p_value:.2g})"
        elif fit.gain < MIN_GAIN:
            fit.passed, fit.reason = False, f"held-out improvement {100 * fit.gain:.1f}% below 2%"
        elif share < MIN_GAIN:
            fit.passed = False
            fit.reason = (
                f"held-out improvement {100 * fit.gain:.1f}% of what the model already explains "
                f"leaves, {100 * share:.2g}% of the base model's error: below 2%"
            )
        else:
            fit.passed, fit.reason = True, "significant held-out improvement, identifiable"

    def cross_validate(self, fit: Fit, current: ModelSpec) -> None:
        """Two-fold test: also fit on the held-out windows and test on the training windows.

        The paired window differences of both folds (each window judged by a fit that did not see
        it) enter one t-test, doubling the windows behind the held-out verdict.
        """
        ev = self.ev
        cand = fit.candidate
        free = tuple(f for f in cand.free if f.name in fit.values)
        vals_b = self._fit(
            cand, current, free, mask=ev.prep.mask(False), profile=fit.profiled, start=fit.values
        )[0]
        full = {f.name: f.neutral for f in cand.free if f.name in fit.pruned}
        spec_b = cand.spec(current, {**full, **vals_b})
        res_c = self.heldout(current)
        res_a = self.heldout(fit.spec, fit.int0)
        res_b = self.heldout(spec_b, self._last_int0)
        tw, aw = self.test_windows, ~self.test_windows
        wc = ev.window_sse(res_c)
        mism = self.channels_of(cand)
        mc = ev.window_sse(res_c, mism)
        w_c = np.concatenate([wc[tw], wc[aw]])
        w_f = np.concatenate([ev.window_sse(res_a)[tw], ev.window_sse(res_b)[aw]])
        m_c = float(mc[tw].sum() + mc[aw].sum())
        m_f = float(ev.window_sse(res_a, mism)[tw].sum() + ev.window_sse(res_b, mism)[aw].sum())
        w_b = None if self.base_window_sse is None else float(self.base_window_sse.sum())
        self._decide(fit, w_c, w_f, m_c, m_f, w_b)
        fit.fold_b = vals_b
        fit.cv_window_sse = w_f


def forward_select(
    sel: Selector,
    base: ModelSpec,
    candidates: list[Candidate],
    max_effects: int = 3,
    progress: Callable[[str], None] | None = None,
    keep: int = 6,
) -> tuple[list[Fit], list[list[Fit]]]:
    """Forward selection; returns the selected fits in order and every round's fits.

    Each round fits every candidate on the training windows and ranks the identifiable ones by AIC
    on the training residuals (effective sample count). Only the top-ranked candidate is tested on
    the held-out windows (one test per round at ALPHA, so no multiplicity correction is needed:
    the held-out data played no part in choosing it). If it passes it joins the model and the next
    round refits the ``keep`` next-best candidates on top of it; if not, the selection stops.
    """
    current = base
    selected: list[Fit] = []
    rounds: list[list[Fit]] = []
    pool = list(candidates)
    sel.base_window_sse = sel.ev.window_sse(sel.heldout(base))  # every window: both folds judge
    for r in range(max_effects):
        bic0 = sel.current_bic(current)
        fits = []
        for i, cand in enumerate(pool):
            if progress:
                progress(f"round {r + 1}: fitting {cand.name} ({i + 1}/{len(pool)})")
            fits.append(sel.fit(cand, current))
        rounds.append(fits)
        ranked = sorted((f for f in fits if f.identifiable and f.bic < bic0), key=lambda f: f.bic)
        for f in fits:
            if f.identifiable and f.bic >= bic0:
                f.passed, f.reason = False, "no better than the current model on the training windows (AIC)"
        if not ranked:
            break
        rival = next((f for f in ranked[1:] if not _kin(f.candidate, ranked[0].candidate)), None)
        close = rival is not None and rival.bic - ranked[0].bic < AIC_MARGIN
        best = sel.refine(ranked[0], current)
        fits[fits.index(ranked[0])] = best
        for f in ranked[1:]:
            f.passed = False
            f.reason = f"ranked below {best.name} on the training windows (AIC)"
        if not best.identifiable:
            break
        sel.cross_validate(best, current)
        if not best.passed:
            break
        if close:
            # another explanation is as well supported on the training windows: the held-out
            # windows must tell them apart (both folds, paired one-sided t-test at ALPHA; with the
            # test against the current model an intersection-union test, so still at ALPHA)
            other = sel.refine(rival, current)
            fits[fits.index(rival)] = other
            if other.identifiable:
                sel.cross_validate(other, current)
                _, p = paired_improvement(other.cv_window_sse, best.cv_window_sse)
                if p >= ALPHA:
                    best.passed = False
                    best.reason = (
                        f"not distinguishable from {other.name}: within {AIC_MARGIN:g} AIC units on "
                        "the training windows, and not significantly better on the held-out windows"
                    )
                    break
            other.passed = False
            other.reason = f"close to {best.name} on the training windows, worse on the held-out windows"
        best.reason = "selected: best on training (AIC), significant held-out improvement, identifiable"
        selected.append(best)
        current = best.spec
        pool = [f.candidate for f in ranked[1 : 1 + keep] if f.candidate.target != best.candidate.target]
        if not pool:
            break
    return selected, rounds
