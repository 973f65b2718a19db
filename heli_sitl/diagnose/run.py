"""The diagnosis: locate the mismatch, select the missing physics, show the fit, write the model."""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from heli_sitl.diagnose.catalog import Candidate, NotJudged, all_candidates, judgeable
from heli_sitl.diagnose.core import ACCEL_CHANNELS, OPTIONAL_STATES, Evaluator, ModelSpec, Prepared, prepare
from heli_sitl.diagnose.locate import Location, direct_parts, locate, relocate
from heli_sitl.diagnose.replay import Replays, replay
from heli_sitl.diagnose.select import Fit, Selector, forward_select
from heli_sitl.effects import CATALOG, EffectSet
from heli_sitl.model.params import Vehicle
from heli_sitl.recording import Recording, RecordingError

MIN_WINDOWS = 12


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
    def found(self) -> bool:
        return bool(self.selected)

    def as_json(self) -> dict[str, Any]:
        effects = []
        for f in self.selected:
            effects.append(
                {
                    "name": f.name,
                    "parameters": {k: _num(v) for k, v in f.values.items()},
                    "uncertainty": {k: _num(v) for k, v in f.cr.items()},
                    "held_out_improvement": _num(round(f.gain_mismatch, 4)),
                }
            )
        return {
            "verdict": "missing physics found" if self.found else "no missing physics found",
            "mismatch": [a.as_json() for a in self.location.axes] if self.found else [],
            "effects": effects,
            "fit": {
                "before": {"rms": {k: _num(v) for k, v in self.before.rms().items()}},
                "after": {"rms": {k: _num(v) for k, v in self.after.rms().items()}},
            },
            "recorded": self.recorded(),
            "not_judged": [nj.as_json() for nj in self.not_judged],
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


def _num(v: float) -> float | None:
    return float(v) if math.isfinite(v) else None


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
