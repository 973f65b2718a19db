"""The candidate explanations of a mismatch: every catalog effect, and refits of vehicle parameters.

A candidate is a set of free parameters (with bounds, start values and scale) and a map from
their values to a model spec. Effects come from ``heli_sitl.effects.CATALOG``; parameter
candidates are the vehicle parameters whose file gives fitting limits (``limits = [low, high]``),
reported as ``parameter:<name>``, and the input gains ``parameter:input_gain_<axis>``: a factor on
one of the four inputs as the log's input map gives them (a map whose gain is off, or whose sign is
reversed, is caught as such, not as new physics).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from heli_sitl.diagnose.core import ModelSpec
from heli_sitl.effects import CATALOG


@dataclass(frozen=True)
class Free:
    """One free parameter of a candidate."""

    name: str
    unit: str
    low: float
    high: float
    start: float
    log: bool
    neutral: float

    def to_x(self, value: float) -> float:
        return math.log(value) if self.log else value

    def from_x(self, x: float) -> float:
        return math.exp(x) if self.log else x

    @property
    def x_bounds(self) -> tuple[float, float]:
        return (self.to_x(self.low), self.to_x(self.high))

    @property
    def x_scale(self) -> float:
        return 1.0 if self.log else max(abs(self.high - self.low) / 20.0, 1e-6)


@dataclass(frozen=True)
class Candidate:
    """An effect to add (``kind == "effect"``) or a vehicle parameter to refit (``"parameter"``)."""

    name: str
    kind: str
    free: tuple[Free, ...]
    target: str  # the effect name or the vehicle parameter name

    def spec(self, current: ModelSpec, values: dict[str, float]) -> ModelSpec:
        """``current`` with this candidate's parameters set to ``values`` (others as they are)."""
        if self.kind == "parameter":
            return ModelSpec(
                current.vehicle.with_values(**{self.target: values[self.target]}), current.effects
            )
        old = next((e.values for e in current.effects.effects if e.name == self.target), {})
        return ModelSpec(current.vehicle, current.effects.with_effect(self.target, {**old, **values}))

    @property
    def main(self) -> str:
        return CATALOG[self.target].main if self.kind == "effect" else self.target


def effect_candidate(name: str, only: tuple[str, ...] | None = None) -> Candidate:
    d = CATALOG[name]
    free = tuple(
        Free(p.name, p.unit, p.low, p.high, p.start if p.start is not None else p.neutral, p.log, p.neutral)
        for p in d.params
        if p.fitted and (only is None or p.name in only)
    )
    return Candidate(name, "effect", free, name)


def parameter_candidate(vehicle, name: str) -> Candidate:
    entry = vehicle.entries[name]
    lo, hi = entry.limits
    value = entry.value
    log = lo > 0.0
    return Candidate(
        f"parameter:{name}", "parameter", (Free(name, entry.unit, lo, hi, value, log, value),), name
    )


# input gain k of each axis: the model sees k * delta, i.e. its linkage gains on that input scaled
# by k (Eqs 14, 47-48, 50: theta_col = K_col delta_col + theta_col_0, the cyclic gains A_lon, C_lon /
# B_lat, D_lat, the gyro's pedal gain K_a); k < 0 means the map's sign is reversed
INPUT_GAINS: dict[str, tuple[str, ...]] = {
    "lat": ("B_lat", "D_lat"),
    "lon": ("A_lon", "C_lon"),
    "col": ("K_col",),
    "ped": ("K_a",),
}
INPUT_GAIN_RANGE = (-2.0, 2.0)


@dataclass(frozen=True)
class InputGainCandidate(Candidate):
    """``parameter:input_gain_<axis>``: the input scaled by a factor (the linkage gains of the base
    vehicle times it, so that refits never compound)."""

    base: tuple[tuple[str, float], ...] = ()

    def spec(self, current: ModelSpec, values: dict[str, float]) -> ModelSpec:
        k = values[self.target]
        return ModelSpec(current.vehicle.with_values(**{n: k * v for n, v in self.base}), current.effects)

    @property
    def main(self) -> str:
        return self.target


def input_gain_candidate(vehicle, axis: str) -> Candidate:
    name = f"input_gain_{axis}"
    lo, hi = INPUT_GAIN_RANGE
    base = tuple((n, vehicle.entries[n].value) for n in INPUT_GAINS[axis])
    return InputGainCandidate(
        f"parameter:{name}", "parameter", (Free(name, "1", lo, hi, 1.0, False, 1.0),), name, base
    )


# what a candidate needs beyond the required channels (time, inputs, u v w p q r phi theta): per
# effect, the channels every parameter needs (key None) or one parameter needs
NEEDS: dict[str, dict[str | None, tuple[str, ...]]] = {
    "ground_effect": {None: ("z_n",)},
    "sensor_bias": {
        "gyro_r_rad_s": ("psi",),  # seen kinematically in psi_dot; in r_dot the integrator absorbs it
        "accel_x_m_s2": ("a_x",),
        "accel_y_m_s2": ("a_y",),
        "accel_z_m_s2": ("a_z",),
    },
}


@dataclass(frozen=True)
class NotJudged:
    """A candidate (or some of its parameters) the recording cannot judge, and why."""

    candidate: str
    parameters: tuple[str, ...]  # the parameters not judged (all of the candidate's: not judged at all)
    missing: tuple[str, ...]  # the channels it lacks
    reason: str

    def as_json(self) -> dict:
        return {
            "candidate": self.candidate,
            "parameters": list(self.parameters),
            "missing": list(self.missing),
            "reason": self.reason,
        }


def judgeable(
    cands: list[Candidate], recorded: dict[str, float], n_segments: int = 1
) -> tuple[list[Candidate], list[NotJudged]]:
    """The candidates restricted to what the recording can judge, and what it cannot.

    ``recorded`` gives each optional channel's recorded fraction of the judged rows. A candidate
    whose needed channel is recorded nowhere is left out (or only the parameters that need it); one
    recorded over part of the recording is judged there only, and said so. Without a recorded
    heading the wind is fitted in the frame of the heading integrated from the rates (its direction
    relative to the heading at the start), which over several segments (each with its own unknown
    heading) is no steady wind at all."""
    kept: list[Candidate] = []
    out: list[NotJudged] = []
    for c in cands:
        if c.kind != "effect":
            kept.append(c)
            continue
        needs = NEEDS.get(c.target, {})
        lacking: dict[str, tuple[str, ...]] = {}
        for f in c.free:
            need = needs.get(None, ()) + needs.get(f.name, ())
            miss = tuple(ch for ch in need if recorded.get(ch, 1.0) <= 0.0)
            if miss:
                lacking[f.name] = miss
        partial = sorted(
            {
                ch
                for f in c.free
                for ch in needs.get(None, ()) + needs.get(f.name, ())
                if 0 < recorded.get(ch, 1.0) < 1
            }
        )
        if c.target == "wind" and recorded.get("psi", 1.0) <= 0.0:
            if n_segments > 1:
                lacking = {f.name: ("psi",) for f in c.free}
            else:
                out.append(
                    NotJudged(
                        c.name,
                        (),
                        ("psi",),
                        "its direction: without a recorded heading the wind is fitted in the frame of the "
                        "heading integrated from the rates (north = the heading at the start)",
                    )
                )
        miss_all = tuple(sorted({ch for m in lacking.values() for ch in m}))
        if lacking and len(lacking) == len(c.free):
            out.append(
                NotJudged(
                    c.name,
                    tuple(f.name for f in c.free),
                    miss_all,
                    "not judged: needs " + ", ".join(miss_all),
                )
            )
            continue
        if lacking:
            out.append(
                NotJudged(
                    c.name,
                    tuple(lacking),
                    miss_all,
                    f"{', '.join(lacking)} not judged: need(s) {', '.join(miss_all)}",
                )
            )
            c = Candidate(c.name, c.kind, tuple(f for f in c.free if f.name not in lacking), c.target)
        for ch in partial:
            frac = recorded[ch]
            out.append(
                NotJudged(
                    c.name,
                    (),
                    (ch,),
                    f"judged only where {ch} is recorded ({100 * frac:.0f}% of the rows)",
                )
            )
        kept.append(c)
    return kept, out


def all_candidates(vehicle) -> list[Candidate]:
    """Every effect of the catalog, then every vehicle parameter with fitting limits, then the
    four input gains."""
    out = [effect_candidate(n) for n in CATALOG]
    out += [parameter_candidate(vehicle, n) for n, e in vehicle.entries.items() if e.limits is not None]
    out += [input_gain_candidate(vehicle, a) for a in INPUT_GAINS]
    return out


def start_vector(c: Candidate) -> np.ndarray:
    return np.array([f.to_x(min(max(f.start, f.low), f.high)) for f in c.free])
