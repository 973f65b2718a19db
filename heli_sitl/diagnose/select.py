"""Selection: fit each candidate on the training windows, test it on the held-out windows.

Fit. The candidate's free parameters minimize the weighted equation error on the training windows
(nonlinear least squares, trust region; log scale for wide-ranging positive parameters).

Identifiability. Cramer-Rao bounds from the Fisher information of the fit, as in the paper's
Table 5: Cov = s^2 tau (J^T J)^-1, with s^2 the residual variance and tau the integral correlation
time of the residuals (the residuals are coloured, so the samples are not independent; tau
inflates the bound to the effective number of samples). A parameter is identifiable when its bound
is at most 20% of its value and its insensitivity (the bound with the other parameters fixed) at
most 10%, the usual frequency-domain identification guidelines. Unidentifiable parameters of a
multi-parameter effect are returned to their neutral value and the rest refitted.

Test. On the held-out windows, which the fit never saw, the per-window weighted squared error of
the current model and of the candidate are compared by a one-sided paired t-test across windows
(windows are long against the residual correlation time, so they are close to independent); the
level is alpha / (number of candidates) (Bonferroni), alpha = 0.01. A candidate must also reduce
the held-out error by at least ``min_gain`` (2%) of its total.

Forward selection. The best passing candidate (smallest held-out error; a parameter refit or a
smaller candidate wins ties within 1%) joins the model, and the remaining passing candidates are
refitted on top of it, until none passes.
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

ALPHA = 0.01
MAX_CR = 0.20
MAX_INSENS = 0.10
MIN_GAIN = 0.02


@dataclass
class Fit:
    """A fitted and tested candidate."""

    candidate: Candidate
    values: dict[str, float]
    spec: ModelSpec
    cr: dict[str, float] = field(default_factory=dict)  # 1-sigma Cramer-Rao bound, SI
    cr_pct: dict[str, float] = field(default_factory=dict)
    insens_pct: dict[str, float] = field(default_factory=dict)
    heldout_sse: float = math.nan
    window_sse: np.ndarray | None = None
    gain: float = math.nan  # held-out error reduction, all channels
    gain_mismatch: float = math.nan  # held-out error reduction on the mismatch channels
    t_stat: float = math.nan
    p_value: float = math.nan
    passed: bool = False
    reason: str = ""
    pruned: tuple[str, ...] = ()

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

    def __init__(self, ev: Evaluator, mismatch_channels: np.ndarray, stride: int = 2) -> None:
        self.ev = ev
        self.mismatch = mismatch_channels
        self.train = ev.prep.mask(True)
        self.test_windows = ~ev.prep.train
        self.stride = stride
        self.n_candidates = 1

    # -- fitting ------------------------------------------------------------------------------
    def _fit(self, cand: Candidate, current: ModelSpec, free: tuple[Free, ...]) -> tuple[dict, np.ndarray, float]:
        idx = np.flatnonzero(self.train)[:: self.stride]
        ev = self.ev
        x0 = start_vector(Candidate(cand.name, cand.kind, free, cand.target))
        lo = np.array([f.x_bounds[0] for f in free])
        hi = np.array([f.x_bounds[1] for f in free])
        sc = np.array([f.x_scale for f in free])
        x0 = np.clip(x0, lo + 1e-9 * (hi - lo), hi - 1e-9 * (hi - lo))

        def values_of(z: np.ndarray) -> dict[str, float]:
            x = x0 + sc * z
            return {f.name: f.from_x(float(xi)) for f, xi in zip(free, x, strict=True)}

        def fun(z: np.ndarray) -> np.ndarray:
            spec = cand.spec(current, values_of(z))
            return ev.residuals(spec.vehicle.p, spec.vectors())[idx].ravel()

        sol = least_squares(
            fun, np.zeros(len(free)), bounds=((lo - x0) / sc, (hi - x0) / sc), diff_step=1e-3,
            x_scale=1.0, max_nfev=40 * len(free), method="trf",
        )  # fmt: skip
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
        return vals, np.array([cr[f.name] for f in free]), tau, (cr, cr_pct, ins_pct)

    def fit(self, cand: Candidate, current: ModelSpec) -> Fit:
        """Fit ``cand`` on top of ``current``, prune unidentifiable parameters, test it."""
        free = cand.free
        pruned: list[str] = []
        while True:
            vals, _, _, (cr, cr_pct, ins_pct) = self._fit(cand, current, free)
            bad = [f for f in free if cr_pct[f.name] > 100 * MAX_CR or ins_pct[f.name] > 100 * MAX_INSENS]
            if not bad or len(free) == 1:
                break
            worst = max(bad, key=lambda f: cr_pct[f.name])
            pruned.append(worst.name)
            free = tuple(f for f in free if f is not worst)
        full = {f.name: f.neutral for f in cand.free if f.name in pruned}
        spec = cand.spec(current, {**full, **vals})
        fit = Fit(cand, vals, spec, cr, cr_pct, ins_pct, pruned=tuple(pruned))
        ok_id = all(cr_pct[k] <= 100 * MAX_CR and ins_pct[k] <= 100 * MAX_INSENS for k in vals)
        self.test(fit, current)
        if not ok_id:
            fit.passed = False
            fit.reason = "not identifiable (Cramer-Rao bound above 20% or insensitivity above 10%)"
        return fit

    # -- testing ------------------------------------------------------------------------------
    def heldout(self, spec: ModelSpec) -> np.ndarray:
        res = self.ev.residuals(spec.vehicle.p, spec.vectors())
        return res

    def test(self, fit: Fit, current: ModelSpec, current_res: np.ndarray | None = None) -> None:
        ev = self.ev
        res_c = self.heldout(current) if current_res is None else current_res
        res_f = self.heldout(fit.spec)
        w_c = ev.window_sse(res_c)[self.test_windows]
        w_f = ev.window_sse(res_f)[self.test_windows]
        m_c = ev.window_sse(res_c, self.mismatch)[self.test_windows].sum()
        m_f = ev.window_sse(res_f, self.mismatch)[self.test_windows].sum()
        d = w_c - w_f
        n = d.size
        sd = float(np.std(d, ddof=1)) if n > 1 else math.inf
        fit.t_stat = float(np.mean(d) / (sd / math.sqrt(n))) if sd > 0 else 0.0
        fit.p_value = float(student_t.sf(fit.t_stat, n - 1)) if n > 1 else 1.0
        fit.heldout_sse = float(w_f.sum())
        fit.window_sse = w_f
        fit.gain = float(1.0 - w_f.sum() / w_c.sum())
        fit.gain_mismatch = float(1.0 - m_f / m_c) if m_c > 0 else fit.gain
        level = ALPHA / max(self.n_candidates, 1)
        if fit.p_value >= level:
            fit.passed, fit.reason = False, f"held-out improvement not significant (p = {fit.p_value:.2g})"
        elif fit.gain < MIN_GAIN:
            fit.passed, fit.reason = False, f"held-out improvement {100 * fit.gain:.1f}% below 2%"
        else:
            fit.passed, fit.reason = True, "significant held-out improvement, identifiable"


def _better(a: Fit, b: Fit) -> bool:
    """Is ``a`` preferred to ``b``: clearly smaller held-out error, or a tie and simpler."""
    if a.heldout_sse < 0.99 * b.heldout_sse:
        return True
    if b.heldout_sse < 0.99 * a.heldout_sse:
        return False
    ka = (a.candidate.kind != "parameter", len(a.values))
    kb = (b.candidate.kind != "parameter", len(b.values))
    return ka < kb


def forward_select(
    sel: Selector,
    base: ModelSpec,
    candidates: list[Candidate],
    max_effects: int = 3,
    progress: Callable[[str], None] | None = None,
) -> tuple[list[Fit], list[list[Fit]]]:
    """Forward selection; returns the selected fits in order and every round's fits."""
    sel.n_candidates = len(candidates)
    current = base
    selected: list[Fit] = []
    rounds: list[list[Fit]] = []
    pool = list(candidates)
    for r in range(max_effects):
        fits = []
        res_c = sel.heldout(current)
        for i, cand in enumerate(pool):
            if progress:
                progress(f"round {r + 1}: fitting {cand.name} ({i + 1}/{len(pool)})")
            f = sel.fit(cand, current)
            if res_c is not None:
                pass
            fits.append(f)
        rounds.append(fits)
        passing = [f for f in fits if f.passed]
        if not passing:
            break
        best = passing[0]
        for f in passing[1:]:
            if _better(f, best):
                best = f
        selected.append(best)
        current = best.spec
        pool = [f.candidate for f in passing if f is not best and f.candidate.target != best.candidate.target]
        if not pool:
            break
    return selected, rounds
