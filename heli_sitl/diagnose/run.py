"""The diagnosis: locate the mismatch, select the missing physics, show the fit, write the model."""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from heli_sitl.diagnose.catalog import (
    INPUT_GAIN_RANGE,
    Candidate,
    InputGainCandidate,
    NotJudged,
    all_candidates,
    judgeable,
)
from heli_sitl.diagnose.core import ACCEL_CHANNELS, OPTIONAL_STATES, Evaluator, ModelSpec, Prepared, prepare
from heli_sitl.diagnose.locate import Location, direct_parts, locate, relocate
from heli_sitl.diagnose.replay import Replays, replay
from heli_sitl.diagnose.select import Fit, Selector, forward_select
from heli_sitl.effects import CATALOG, EffectSet
from heli_sitl.model.params import Vehicle
from heli_sitl.recording import Recording, RecordingError

MIN_WINDOWS = 12
GROSS_DRIFT = 0.35  # a parameter refit further than this from the file's value (relative) is no drift
REPLAY_WORSE = 1.25  # a held-out replay channel whose error the fitted model makes this much worse
NO_MODEL = "the model does not describe this vehicle: identify it first"
MAX_RATE_HZ = 125.0  # recordings faster than this are thinned to it (see thinning)


@dataclass
class Diagnosis:
    """Everything the diagnosis found, for the JSON answer and the report."""

    prep: Prepared
    evaluator: Evaluator
    base: ModelSpec
    final: ModelSpec
    location: Location
    selected: list[Fit]
    rounds: list[list[Fit]]
    before: Replays
    after: Replays
    res_base: np.ndarray
    res_final: np.ndarray
    not_judged: list[NotJudged] = field(default_factory=list)

    @property
    def out_of_range(self) -> list[dict[str, Any]]:
        """Selected parameter refits that no drift explains (see gross_refits)."""
        return gross_refits(self.base, self.selected)

    @property
    def described(self) -> bool:
        """Does the base model describe the vehicle (no selected refit out of range)?"""
        return not self.out_of_range

    @property
    def found(self) -> bool:
        return bool(self.selected) and self.described

    @property
    def verdict(self) -> str:
        if not self.described:
            return NO_MODEL
        return "missing physics found" if self.found else "no missing physics found"

    def evidence(self) -> dict[str, Any]:
        """Why the verdict: the refits out of range, and the held-out replay channels the fitted
        model makes worse by REPLAY_WORSE or more."""
        b, a = self.before.rms(), self.after.rms()
        worse = [
            c
            for c in b
            if self.selected and math.isfinite(b[c]) and math.isfinite(a[c]) and a[c] > REPLAY_WORSE * b[c]
        ]
        return {"parameters_out_of_range": self.out_of_range, "replay_worse": worse}

    def as_json(self) -> dict[str, Any]:
        effects = []
        for f in self.selected if self.found else []:
            effects.append(
                {
                    "name": f.name,
                    "parameters": {k: _num(v) for k, v in f.values.items()},
                    "uncertainty": {k: _num(v) for k, v in f.cr.items()},
                    "held_out_improvement": _num(round(f.gain_mismatch, 4)),
                }
            )
        return {
            "verdict": self.verdict,
            "mismatch": [a.as_json() for a in self.location.axes] if self.selected else [],
            "effects": effects,
            "fit": {
                "before": {"rms": {k: _num(v) for k, v in self.before.rms().items()}},
                "after": {"rms": {k: _num(v) for k, v in self.after.rms().items()}},
            },
            "recorded": self.recorded(),
            "not_judged": [nj.as_json() for nj in self.not_judged],
            "evidence": self.evidence(),
        }

    def recorded(self) -> dict[str, Any]:
        """The optional channels the recording lacks (wholly, or the recorded fraction of those it
        holds in part), the judged segments and the rows left out of them."""
        frac = self.prep.recorded
        names = (*OPTIONAL_STATES, *ACCEL_CHANNELS)
        return {
            "missing": [c for c in names if frac.get(c, 0.0) <= 0.0],
            "partial": {c: round(frac[c], 4) for c in names if 0.0 < frac.get(c, 0.0) < 1.0},
            "segments": len(self.prep.segments),
            "rows_not_judged": self.prep.n_dropped,
        }


def gross_refits(base: ModelSpec, selected: list[Fit]) -> list[dict[str, Any]]:
    """The selected parameter refits that no drift explains: further than GROSS_DRIFT from the
    vehicle file's value, of the other sign, or at a limit of the range. A model that needs such a
    value does not describe the vehicle (another helicopter, another linkage or controller): the
    parameters must be identified (``heli-sitl identify``), not patched one by one. An input
    map's gain may be reversed (named as such): only its size counts."""
    out = []
    for f in selected:
        if f.candidate.kind != "parameter":
            continue
        name = f.candidate.target
        v = f.values[name]
        if isinstance(f.candidate, InputGainCandidate):
            v0, (lo, hi) = 1.0, INPUT_GAIN_RANGE
            rel, flipped = abs(abs(v) - 1.0), False
        else:
            entry = base.vehicle.entries[name]
            v0 = entry.value
            lo, hi = entry.limits or (-math.inf, math.inf)
            rel = abs(v - v0) / abs(v0) if v0 != 0 else math.inf
            flipped = v * v0 < 0
        at_limit = min(v - lo, hi - v) <= 1e-3 * (hi - lo)
        if rel > GROSS_DRIFT or flipped or at_limit:
            why = (
                "at a limit of its range"
                if at_limit
                else ("of the other sign" if flipped else f"{100 * rel:.0f}% off")
            )
            out.append({"parameter": name, "value": v, "file_value": v0, "why": why})
    return out


def _num(v: float) -> float | None:
    return float(v) if math.isfinite(v) else None


def thinning(rec: Recording) -> int:
    """The row step that brings ``rec`` to at most MAX_RATE_HZ: the equation error is smoothed
    over 0.2 s and the fit uses every fourth row, so rows faster than that add cost, not
    information (a 250-Hz SITL truth is diagnosed at 125 Hz)."""
    dt = rec.sample_period
    if not math.isfinite(dt) or dt <= 0.0:
        return 1
    return max(1, math.ceil(1.0 / (dt * MAX_RATE_HZ) - 1e-6))


def diagnose(
    rec: Recording,
    vehicle: Vehicle,
    effects: EffectSet | None = None,
    progress: Callable[[str], None] | None = None,
    window_s: float = 1.0,
    horizon_s: float = 2.0,
    candidates: list[Candidate] | None = None,
) -> Diagnosis:
    """Diagnose ``rec`` against ``vehicle`` (with the ``effects`` it already has)."""
    say = progress or (lambda _msg: None)
    k = thinning(rec)
    if k > 1:
        say(f"rows thinned {k}:1 to {1.0 / (k * rec.sample_period):.0f} Hz (commands averaged over each row)")
        rec = rec.thinned(k)
    prep = prepare(rec, window_s=window_s)
    if len(prep.windows) < MIN_WINDOWS:
        raise RecordingError(
            f"{rec.source or 'recording'}: too short to judge "
            f"({len(prep.windows)} windows of {window_s:g} s, at least {MIN_WINDOWS} needed, "
            f"i.e. about {MIN_WINDOWS * window_s + 1:g} s)"
        )
    base = ModelSpec(vehicle, effects or EffectSet())
    say("equation error of the base model")
    ev = Evaluator(prep, base)
    vec0 = base.vectors()
    res0 = ev.residuals(vehicle.p, vec0)
    model0 = ev.model_channels(vehicle.p, vec0)
    say("locating the mismatch (channels, regimes, windows, frequency responses)")
    loc = locate(ev, res0, model0, direct_parts(ev, base))
    sel = Selector(ev, loc.channel_mask(prep.channels))
    cands = candidates if candidates is not None else all_candidates(vehicle)
    present = set(base.effects.names)
    cands = [c for c in cands if c.kind == "parameter" or c.target not in present]
    cands, not_judged = judgeable(cands, prep.recorded, len(prep.segments))
    selected, rounds = forward_select(sel, base, cands, progress=say)
    final = selected[-1].spec if selected else base
    say("short-horizon replays on the held-out windows")
    before = replay(ev, base, horizon_s)
    after = replay(ev, final, horizon_s) if selected else before
    res1 = ev.residuals(final.vehicle.p, final.vectors()) if selected else res0
    if selected:
        declared = tuple(
            c for f in selected if f.candidate.kind == "effect" for c in CATALOG[f.candidate.target].channels
        )
        loc = relocate(ev, loc, res0, res1, model0, declared)
    return Diagnosis(prep, ev, base, final, loc, selected, rounds, before, after, res0, res1, not_judged)


def _toml_value(v: Any) -> str:
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, list | tuple):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    return repr(float(v))


def vehicle_toml(diag: Diagnosis, recording_name: str) -> str:
    """The vehicle file of the fitted model: refitted parameters and the selected effects."""
    veh = diag.final.vehicle
    refit = {f.candidate.target for f in diag.selected if f.candidate.kind == "parameter"}
    lines = [
        "# Vehicle model fitted by the heli-sitl mismatch diagnosis",
        f"# recording: {recording_name}",
        "",
        "format = 1",
        "",
        "[vehicle]",
        f"name = {json.dumps(veh.name)}",
        f"description = {json.dumps(veh.description)}",
        "",
        "[parameters]",
    ]
    for name, e in veh.entries.items():
        fields = [f"value = {_toml_value(e.value)}", f"unit = {json.dumps(e.unit)}"]
        src = f"diagnosis fit ({recording_name})" if name in refit else e.source
        fields.append(f"source = {json.dumps(src)}")
        if e.note:
            fields.append(f"note = {json.dumps(e.note)}")
        if e.limits is not None:
            lo, hi = e.limits
            fields.append(f"limits = [{min(lo, e.value)!r}, {max(hi, e.value)!r}]")
        lines.append(f"{name} = {{ {', '.join(fields)} }}")
    lines.append("")
    lines.append(diag.final.effects.to_toml())
    return "\n".join(lines)


def write_vehicle(diag: Diagnosis, path: str | Path, recording_name: str) -> None:
    Path(path).write_text(vehicle_toml(diag, recording_name), encoding="utf-8")
