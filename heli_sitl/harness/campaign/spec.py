"""Campaign files (TOML): the job kind, the axes, the runs they expand to, each with a stable id.

A campaign file names a job ``kind`` (``fly``, ``diagnose`` or ``identify``) and its ``[axes]``;
each axis is a list of values or a seeded random draw. The runs are the product of the axes (or, with
``[[group]]`` tables, the union of one product per group), optionally a seeded ``sample`` of them.
Everything a run needs is resolved here, on the machine that reads the file: the mission files'
text, the scenario and vehicle files it flies, the commands' arguments; a worker only writes them
into a temporary directory and runs the project's commands (``runner``). A run's id is a hash of the
canonical form of those resolved inputs, so the same file gives the same ids everywhere, and a run
whose inputs changed (another mission file, another vehicle value) gets another id.

Validation is that of the vehicle and scenario files: unknown keys, wrong types and values out of
range are one :class:`SpecError` naming the file and the key. docs/campaigns.md lists every key.
"""

from __future__ import annotations

import copy
import dataclasses
import hashlib
import itertools
import json
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from heli_sitl.harness.campaign import tomlw

KINDS = ("fly", "diagnose", "identify")
DEFAULT_TIMEOUT_S = {"fly": 600.0, "diagnose": 900.0, "identify": 600.0}
AXES = (
    "missions",
    "seeds",
    "wind_speed_m_s",
    "wind_from_deg",
    "turbulence_sigma_m_s",
    "sensors",
    "vehicles",
    "effects",
)
# the axes each kind can vary (the others do not enter its runs)
KIND_AXES = {
    "fly": set(AXES),
    "diagnose": {"missions", "seeds", "turbulence_sigma_m_s", "vehicles", "effects"},
    "identify": {"missions", "seeds", "turbulence_sigma_m_s", "vehicles"},
}
TOP = {
    "format",
    "name",
    "description",
    "kind",
    "timeout_s",
    "sample",
    "missions_dir",
    "vehicle",
    "turbulence_height_m",
    "baseline",
    "tolerance_pct",
    "axes",
    "group",
    "missions",
    "sensors",
    "vehicles",
    "effects",
}
NOMINAL = "nominal"
NO_EFFECTS = "none"
DEFAULT_SENSORS = "default"
# built-in sweep flights of the identify kind: step 4's two 90-s sweeps (docs/identify.md)
SWEEPS = {"sweeps90": {"duration_s": 90.0, "amplitude": 0.08, "omega_min": 0.3, "omega_max": 30.0}}
ID_LENGTH = 12


class SpecError(ValueError):
    """A campaign file that cannot be run; the message names the file, the key and the problem."""


@dataclass(frozen=True)
class Run:
    """One run: its id, the labels that go into the table, and what a worker needs to execute it."""

    run_id: str
    labels: dict[str, Any]
    payload: dict[str, Any]


@dataclass
class Campaign:
    """A validated campaign file and its runs, in a fixed order."""

    path: Path
    name: str
    kind: str
    description: str
    timeout_s: float
    runs: list[Run]
    axes_varied: list[str]
    spec_digest: str
    text: str
    mission_paths: dict[str, Path] = field(default_factory=dict)

    def by_id(self) -> dict[str, Run]:
        return {r.run_id: r for r in self.runs}


# --- small validators ---------------------------------------------------------------------------


class _Where:
    """The file and key path an error names."""

    def __init__(self, path: str, keys: tuple[str, ...] = ()) -> None:
        self.path, self.keys = path, keys

    def __truediv__(self, key: str) -> _Where:
        return _Where(self.path, (*self.keys, key))

    def error(self, msg: str) -> SpecError:
        where = ".".join(self.keys)
        return SpecError(f"{self.path}: '{where}' {msg}" if where else f"{self.path}: {msg}")


def _known(w: _Where, table: dict[str, Any], known: set[str] | tuple[str, ...]) -> None:
    unknown = sorted(set(table) - set(known))
    if unknown:
        what = "unknown key" if len(unknown) == 1 else "unknown keys"
        msg = f"{what} {', '.join(repr(k) for k in unknown)} (known: {', '.join(sorted(known))})"
        raise (w.error(msg) if w.keys else SpecError(f"{w.path}: {msg}"))


def _num(w: _Where, v: Any, low: float | None = None, high: float | None = None) -> float:
    if isinstance(v, bool) or not isinstance(v, int | float):
        raise w.error(f"must be a number, got {v!r}")
    x = float(v)
    if not math.isfinite(x):
        raise w.error(f"must be finite, got {v!r}")
    if low is not None and x < low:
        raise w.error(f"= {x:g} is below {low:g}")
    if high is not None and x > high:
        raise w.error(f"= {x:g} is above {high:g}")
    return x


def _int(w: _Where, v: Any, low: int = 0, high: int = 2**31 - 1) -> int:
    if isinstance(v, bool) or not isinstance(v, int):
        raise w.error(f"must be an integer, got {v!r}")
    if not low <= v <= high:
        raise w.error(f"= {v} is outside {low}..{high}")
    return int(v)


def _str(w: _Where, v: Any) -> str:
    if not isinstance(v, str) or not v:
        raise w.error(f"must be a non-empty string, got {v!r}")
    return v


def _table(w: _Where, v: Any) -> dict[str, Any]:
    if not isinstance(v, dict):
        raise w.error(f"must be a table, got {v!r}")
    return v


def _round(x: float) -> float:
    """A drawn value kept to 6 significant digits (readable files, ids that do not hinge on the last bit)."""
    return float(f"{x:.6g}")


# --- axes ---------------------------------------------------------------------------------------


def _int_axis(w: _Where, v: Any) -> list[int]:
    """A list of integers, ``{count, start}`` (consecutive) or ``{count, draw_seed}`` (random, distinct)."""
    if isinstance(v, list):
        if not v:
            raise w.error("must not be empty")
        return [_int(w / f"[{i}]", x) for i, x in enumerate(v)]
    t = _table(w, v)
    _known(w, t, {"count", "start", "draw_seed"})
    n = _int(w / "count", t.get("count"), 1, 100000)
    if ("start" in t) == ("draw_seed" in t):
        raise w.error("needs 'start' (consecutive) or 'draw_seed' (random), and not both")
    if "start" in t:
        s = _int(w / "start", t["start"])
        return list(range(s, s + n))
    rng = np.random.default_rng(_int(w / "draw_seed", t["draw_seed"]))
    return [int(x) for x in rng.choice(2**31 - 1, size=n, replace=False)]


def _float_axis(w: _Where, v: Any, low: float, high: float) -> list[float]:
    """A list of numbers, or ``{count, uniform = [lo, hi] | normal = [mean, sd], draw_seed}``."""
    if isinstance(v, list):
        if not v:
            raise w.error("must not be empty")
        return [_num(w / f"[{i}]", x, low, high) for i, x in enumerate(v)]
    t = _table(w, v)
    _known(w, t, {"count", "uniform", "normal", "draw_seed"})
    n = _int(w / "count", t.get("count"), 1, 100000)
    rng = np.random.default_rng(_int(w / "draw_seed", t.get("draw_seed")))
    if ("uniform" in t) == ("normal" in t):
        raise w.error("needs 'uniform = [low, high]' or 'normal = [mean, sd]', and not both")
    kind = "uniform" if "uniform" in t else "normal"
    pair = t[kind]
    if not isinstance(pair, list) or len(pair) != 2:
        raise (w / kind).error("must be a list of two numbers")
    a, b = (_num(w / kind, x) for x in pair)
    if kind == "uniform":
        if not low <= a < b <= high:
            raise (w / kind).error(f"must satisfy {low:g} <= low < high <= {high:g}")
        xs = rng.uniform(a, b, n)
    else:
        if b < 0:
            raise (w / kind).error("sd must not be negative")
        xs = np.clip(rng.normal(a, b, n), low, high)  # clipped to the axis's range (docs/campaigns.md)
    return [_round(float(x)) for x in xs]


def _name_axis(w: _Where, v: Any, known: dict[str, Any], builtin: str | None, what: str) -> list[str]:
    if isinstance(v, str):
        v = [v]
    if not isinstance(v, list) or not v:
        raise w.error(f"must be a non-empty list of {what} names")
    out = []
    for i, x in enumerate(v):
        name = _str(w / f"[{i}]", x)
        if name != builtin and name not in known:
            names = sorted([*known, *([builtin] if builtin else [])])
            raise (w / f"[{i}]").error(f"names no {what} {name!r} (defined: {', '.join(names) or 'none'})")
        out.append(name)
    return out


# --- definitions: sensors profiles, vehicle variants, effect cases, missions ----------------------


@dataclass(frozen=True)
class Variant:
    """A vehicle variant: a label and the base values it changes."""

    label: str
    values: dict[str, float]


@dataclass(frozen=True)
class EffectCase:
    """A set of effects with values, and the magnitude factor it was scaled by (NaN: none)."""

    label: str
    effects: tuple[dict[str, Any], ...]
    magnitude: float = math.nan


def _vehicle_variants(
    w: _Where, name: str, t: dict[str, Any], base_values: dict[str, float]
) -> list[Variant]:
    """``parameters = { m = 9.0, J_xx = { scale = 1.1 }, J_yy = { normal_rel = 0.05 } }``, with
    ``count`` and ``draw_seed`` when any value is drawn (variants NAME#1..NAME#count)."""
    _known(w, t, {"parameters", "count", "draw_seed", "description"})
    params = _table(w / "parameters", t.get("parameters", {}))
    drawn = any(isinstance(v, dict) and ({"normal_rel", "uniform_rel"} & set(v)) for v in params.values())
    count = _int(w / "count", t["count"], 1, 10000) if "count" in t else 1
    if drawn and "draw_seed" not in t:
        raise w.error("draws parameter values: give 'draw_seed' (and 'count')")
    if not drawn and ("count" in t or "draw_seed" in t):
        raise w.error("'count' and 'draw_seed' apply only to drawn values (normal_rel, uniform_rel)")
    rng = np.random.default_rng(_int(w / "draw_seed", t["draw_seed"]) if drawn else 0)
    rows: list[dict[str, float]] = [{} for _ in range(count)]
    for key in sorted(params):
        pw = w / "parameters" / key
        if key not in base_values:
            raise pw.error("is not a vehicle parameter")
        spec = params[key]
        base = base_values[key]
        if not isinstance(spec, dict):
            x = _num(pw, spec)
            for r in rows:
                r[key] = x
            continue
        _known(pw, spec, {"scale", "normal_rel", "uniform_rel"})
        if len(spec) != 1:
            raise pw.error("needs exactly one of scale, normal_rel, uniform_rel")
        ((how, k),) = spec.items()
        k = _num(pw / how, k, 0.0)
        if how == "scale":
            for r in rows:
                r[key] = _round(base * k)
        elif how == "normal_rel":
            for r, z in zip(rows, rng.standard_normal(count), strict=True):
                r[key] = _round(base * (1.0 + k * z))
        else:
            for r, z in zip(rows, rng.uniform(-1.0, 1.0, count), strict=True):
                r[key] = _round(base * (1.0 + k * z))
    if count == 1:
        return [Variant(name, rows[0])]
    return [Variant(f"{name}#{i + 1}", r) for i, r in enumerate(rows)]


def _effect_cases(w: _Where, name: str, t: dict[str, Any]) -> list[EffectCase]:
    """``EFFECT = { parameter = value, ... }`` for each catalog effect of the case; ``magnitudes =
    [0.5, 1, 2]`` scales every value (one case per factor, NAME@0.5x ...), ``exponents = { EFFECT =
    { parameter = power } }`` the power of the factor a parameter takes (default 1; -1 for a gain
    whose inverse is the magnitude, 0 to keep it)."""
    from heli_sitl.effects import CATALOG, EffectSet

    t = dict(t)
    mags_raw = t.pop("magnitudes", None)
    exps = _table(w / "exponents", t.pop("exponents", {}))
    t.pop("description", None)
    if not t:
        raise w.error("names no effect (a table per catalog effect: NAME = { parameter = value })")
    for eff in t:
        if eff not in CATALOG:
            raise (w / eff).error(f"is not a catalog effect (known: {', '.join(CATALOG)})")
        _table(w / eff, t[eff])
    for eff, e in exps.items():
        if eff not in t:
            raise (w / "exponents" / eff).error("is not an effect of this case")
        for p, x in _table(w / "exponents" / eff, e).items():
            if p not in t[eff]:
                raise (w / "exponents" / eff / p).error("is not a parameter given for this effect")
            _num(w / "exponents" / eff / p, x, -4.0, 4.0)
    mags = [math.nan] if mags_raw is None else _float_axis(w / "magnitudes", mags_raw, 1e-6, 1e6)
    out = []
    for m in mags:
        effects = []
        for eff in sorted(t):
            vals = {}
            for p, v in sorted(t[eff].items()):
                x = _num(w / eff / p, v)
                if not math.isnan(m):
                    x = _round(x * m ** exps.get(eff, {}).get(p, 1.0))
                vals[p] = x
            effects.append({"name": eff, **vals})
        try:
            EffectSet.from_spec(effects, where=f"{w.path}: effects.{name}")
        except ValueError as exc:
            raise SpecError(str(exc)) from None
        label = name if math.isnan(m) else f"{name}@{m:g}x"
        out.append(EffectCase(label, tuple(effects), m))
    return out


def _plan_fields(w: _Where, t: dict[str, Any], cls: type, skip: set[str]) -> dict[str, Any]:
    """The fields of a flight plan dataclass given in a ``[missions.NAME]`` table, checked by type."""
    fields = {f.name: f for f in dataclasses.fields(cls) if f.name not in skip}
    _known(w, t, {*fields, "description"})
    defaults = cls()
    out: dict[str, Any] = {}
    for k, v in t.items():
        if k == "description":
            continue
        d = getattr(defaults, k)
        if isinstance(d, bool):
            if not isinstance(v, bool):
                raise (w / k).error(f"must be true or false, got {v!r}")
            out[k] = v
        elif isinstance(d, tuple):
            if not isinstance(v, list) or len(v) != len(d):
                raise (w / k).error(f"must be a list of {len(d)} numbers")
            out[k] = [_num(w / k, x, 0.0) for x in v]
        else:
            out[k] = _num(w / k, v, 0.0)
    return out


# --- the file -----------------------------------------------------------------------------------


def _digest(*texts: str) -> str:
    h = hashlib.sha256()
    for t in texts:
        h.update(t.encode("utf-8"))
        h.update(b"\0")
    return h.hexdigest()[:16]


def run_id(canonical: dict[str, Any]) -> str:
    """The stable id of a run: a hash of the canonical JSON form of its resolved inputs."""
    text = json.dumps(canonical, sort_keys=True, separators=(",", ":"), allow_nan=True)
    return hashlib.sha256(text.encode("utf-8")).hexdigest()[:ID_LENGTH]


def load(path: str | Path) -> Campaign:
    """Read, validate and expand a campaign file."""
    p = Path(path)
    where = str(p)
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise SpecError(f"{where}: no such campaign file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise SpecError(f"{where}: cannot read ({exc})") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise SpecError(f"{where}: not valid TOML ({exc})") from None
    return _expand(data, p, text)


def _expand(data: dict[str, Any], path: Path, text: str) -> Campaign:
    from heli_sitl.model.params import DEFAULT_VEHICLE

    W = _Where(str(path))
    _known(W, data, TOP)
    if data.get("format", 1) != 1:
        raise (W / "format").error(f"= {data.get('format')!r} is not supported (1 is)")
    kind = data.get("kind")
    if kind not in KINDS:
        raise (W / "kind").error(f"must be one of {', '.join(KINDS)}, got {kind!r}")
    name = _str(W / "name", data.get("name", path.stem))
    description = str(data.get("description", ""))
    timeout_s = _num(W / "timeout_s", data.get("timeout_s", DEFAULT_TIMEOUT_S[kind]), 1.0, 86400.0)
    base_dir = path.parent

    vehicle_path = base_dir / _str(W / "vehicle", data["vehicle"]) if "vehicle" in data else DEFAULT_VEHICLE
    try:
        vehicle_text = vehicle_path.read_text(encoding="utf-8")
        vehicle_doc = tomllib.loads(vehicle_text)
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
        raise (W / "vehicle").error(f"cannot be read ({exc})") from None
    if "vehicle" in data:
        from heli_sitl.model.params import VehicleError, vehicle_from_dict

        try:
            vehicle_from_dict(vehicle_doc, f"{W.path}: vehicle {vehicle_path}")
        except VehicleError as exc:
            raise SpecError(str(exc)) from None
    if not isinstance(data.get("baseline", False), bool):
        raise (W / "baseline").error(f"must be true or false, got {data['baseline']!r}")
    base_values = {
        k: float(v["value"]) for k, v in vehicle_doc.get("parameters", {}).items() if isinstance(v, dict)
    }

    # definitions
    sensors_defs = {
        k: _table(W / "sensors" / k, v) for k, v in _table(W / "sensors", data.get("sensors", {})).items()
    }
    vehicles_defs: dict[str, list[Variant]] = {}
    for k, v in _table(W / "vehicles", data.get("vehicles", {})).items():
        if k == NOMINAL:
            raise (W / "vehicles" / k).error("is built in (the base vehicle): choose another name")
        vehicles_defs[k] = _vehicle_variants(
            W / "vehicles" / k, k, _table(W / "vehicles" / k, v), base_values
        )
    effects_defs: dict[str, list[EffectCase]] = {}
    for k, v in _table(W / "effects", data.get("effects", {})).items():
        if k == NO_EFFECTS:
            raise (W / "effects" / k).error("is built in (no effect): choose another name")
        effects_defs[k] = _effect_cases(W / "effects" / k, k, _table(W / "effects" / k, v))
    mission_defs = _table(W / "missions", data.get("missions", {}))
    if kind == "fly" and mission_defs:
        raise (W / "missions").error(
            "tables define manoeuvres of the diagnose and identify kinds; fly flies plans"
        )
    if kind != "fly" and ("baseline" in data or "turbulence_height_m" in data or "missions_dir" in data):
        bad = next(k for k in ("baseline", "turbulence_height_m", "missions_dir") if k in data)
        raise (W / bad).error("applies to the fly kind only")
    if kind != "identify" and "tolerance_pct" in data:
        raise (W / "tolerance_pct").error("applies to the identify kind only")

    ctx = _Context(
        W, kind, base_dir, data, vehicle_doc, vehicle_text, base_values, sensors_defs, vehicles_defs,
        effects_defs, mission_defs,
    )  # fmt: skip
    common = _table(W / "axes", data.get("axes", {}))
    groups_raw = data.get("group", [])
    if not isinstance(groups_raw, list):
        raise (W / "group").error("must be an array of tables ([[group]])")
    groups: list[tuple[str, dict[str, Any], _Where]] = []
    if not groups_raw:
        groups.append(("", common, W / "axes"))
    for i, g in enumerate(groups_raw):
        gw = W / f"group[{i}]"
        g = dict(_table(gw, g))
        gname = _str(gw / "name", g.pop("name", f"group{i + 1}"))
        groups.append((gname, {**common, **g}, gw))
    runs: list[Run] = []
    seen: set[str] = set()
    for gname, axes, gw in groups:
        _known(gw, axes, {*AXES, *(["name"] if gw is not W / "axes" else [])})
        for k in axes:
            if k not in KIND_AXES[kind]:
                raise (gw / k).error(
                    f"is not an axis of the {kind} kind (its axes: {', '.join(sorted(KIND_AXES[kind]))})"
                )
        for r in ctx.expand(gname, axes, gw):
            if r.run_id not in seen:
                seen.add(r.run_id)
                runs.append(r)
    if "sample" in data:
        sw = W / "sample"
        s = _table(sw, data["sample"])
        _known(sw, s, {"count", "seed"})
        n = _int(sw / "count", s.get("count"), 1, 10**7)
        rng = np.random.default_rng(_int(sw / "seed", s.get("seed")))
        if n < len(runs):
            keep = sorted(rng.choice(len(runs), size=n, replace=False).tolist())
            runs = [runs[i] for i in keep]
    if not runs:
        raise W.error("gives no runs")
    for r in runs:
        r.payload["timeout_s"] = timeout_s
    order = ["group", "mission", "seed", "wind_speed_m_s", "wind_from_deg", "turbulence_sigma_m_s",
             "sensors", "vehicle", "effects", "magnitude"]  # fmt: skip
    return Campaign(
        path=path,
        name=name,
        kind=kind,
        description=description,
        timeout_s=timeout_s,
        runs=runs,
        axes_varied=[k for k in order if len({repr(r.labels.get(k)) for r in runs}) > 1],
        spec_digest=_digest(text),
        text=text,
        mission_paths=ctx.mission_paths,
    )


@dataclass
class _Context:
    W: _Where
    kind: str
    base_dir: Path
    data: dict[str, Any]
    vehicle_doc: dict[str, Any]
    vehicle_text: str
    base_values: dict[str, float]
    sensors_defs: dict[str, dict[str, Any]]
    vehicles_defs: dict[str, list[Variant]]
    effects_defs: dict[str, list[EffectCase]]
    mission_defs: dict[str, Any]
    mission_paths: dict[str, Path] = field(default_factory=dict)
    _missions: dict[str, dict[str, Any]] = field(default_factory=dict)
    _checked: dict[str, Any] = field(default_factory=dict)  # validated documents by canonical JSON

    def _once(self, what: str, doc: Any, check: Any) -> Any:
        """``check()`` once per distinct document (many runs share a vehicle or a scenario)."""
        key = what + json.dumps(doc, sort_keys=True, default=str)
        if key not in self._checked:
            self._checked[key] = check()
        return self._checked[key]

    # missions ---------------------------------------------------------------------------------
    def missions(self, w: _Where, v: Any) -> list[str]:
        if self.kind == "fly":
            return self._fly_missions(w, v)
        builtin = self._builtin_missions()
        if isinstance(v, str):
            v = [v]
        if not isinstance(v, list) or not v:
            raise w.error("must be a non-empty list of mission names")
        out = []
        for i, x in enumerate(v):
            name = _str(w / f"[{i}]", x)
            if name not in self._missions:
                if name in self.mission_defs:
                    self._missions[name] = self._mission_def(name)
                elif name in builtin:
                    self._missions[name] = dict(builtin[name])
                else:
                    known = sorted({*builtin, *self.mission_defs})
                    raise (w / f"[{i}]").error(
                        f"names no {self.kind} mission {name!r} (known: {', '.join(known)})"
                    )
            out.append(name)
        return out

    def _builtin_missions(self) -> dict[str, dict[str, Any]]:
        if self.kind == "identify":
            return SWEEPS
        from heli_sitl.diagnose.flight import MANOEUVRES

        return {k: dataclasses.asdict(v) for k, v in MANOEUVRES.items()}

    def _mission_def(self, name: str) -> dict[str, Any]:
        w = self.W / "missions" / name
        t = _table(w, self.mission_defs[name])
        if self.kind == "diagnose":
            from heli_sitl.diagnose.flight import FlightPlan

            fields = _plan_fields(w, t, FlightPlan, set())
            full = dataclasses.asdict(FlightPlan())
            full.update(fields)
            if full["duration_s"] < 14.0:
                raise (w / "duration_s").error(
                    "must be at least 14 s (the diagnosis needs 12 windows of 1 s)"
                )
            return {k: list(v) if isinstance(v, tuple) else v for k, v in full.items()}
        _known(w, t, {*SWEEPS["sweeps90"], "description"})
        full = dict(SWEEPS["sweeps90"])
        for k, v in t.items():
            if k != "description":
                full[k] = _num(w / k, v, 0.0)
        if (
            full["duration_s"] < 20.0
            or not 0 < full["omega_min"] < full["omega_max"]
            or full["amplitude"] <= 0
        ):
            raise w.error("needs duration_s >= 20, 0 < omega_min < omega_max and a positive amplitude")
        return full

    def _fly_missions(self, w: _Where, v: Any) -> list[str]:
        d = self.base_dir / str(self.data.get("missions_dir", "."))
        if v == "all":
            plans = sorted(d.glob("*.plan"))
            if not plans:
                raise w.error(f"= 'all' but {d} holds no .plan file")
            v = [p.stem for p in plans]
        if isinstance(v, str):
            v = [v]
        if not isinstance(v, list) or not v:
            raise w.error("must be 'all' or a non-empty list of plans (names in missions_dir or .plan paths)")
        out = []
        for i, x in enumerate(v):
            entry = _str(w / f"[{i}]", x)
            plan = self.base_dir / entry if entry.endswith(".plan") else d / f"{entry}.plan"
            name = plan.name.removesuffix(".plan")
            if not plan.is_file():
                raise (w / f"[{i}]").error(f"names no mission: {plan} is not a file")
            if name in self.mission_paths and self.mission_paths[name] != plan:
                raise (w / f"[{i}]").error(f"two plans named {name!r}")
            if name not in self._missions:
                self._missions[name] = self._fly_mission(w / f"[{i}]", plan)
                self.mission_paths[name] = plan
            out.append(name)
        return out

    def _fly_mission(self, w: _Where, plan: Path) -> dict[str, Any]:
        from heli_sitl.sim.scenario import ScenarioError, scenario_from_dict

        stem = plan.name.removesuffix(".plan")
        files = {"plan": plan.read_text(encoding="utf-8")}
        expect = plan.with_name(f"{stem}.expect.toml")
        if expect.is_file():
            files["expect"] = expect.read_text(encoding="utf-8")
        scen_path = plan.with_name(f"{stem}.scenario.toml")
        scen: dict[str, Any] = {}
        if scen_path.is_file():
            files["scenario"] = scen_path.read_text(encoding="utf-8")
            try:
                scen = tomllib.loads(files["scenario"])
                scenario_from_dict(scen, str(scen_path))
            except (tomllib.TOMLDecodeError, ScenarioError) as exc:
                raise w.error(f"has a scenario that cannot be read ({exc})") from None
        baseline = plan.parent / "baselines" / f"{stem}.json"
        if self.data.get("baseline", False) is True and baseline.is_file():
            files["baseline"] = baseline.read_text(encoding="utf-8")
        return {"name": stem, "files": files, "scenario": scen, "digest": _digest(*files.values())}

    # one product ------------------------------------------------------------------------------
    def expand(self, group: str, axes: dict[str, Any], gw: _Where) -> list[Run]:
        if "missions" not in axes:
            raise gw.error("needs a 'missions' axis")
        values: dict[str, list[Any]] = {"missions": self.missions(gw / "missions", axes["missions"])}
        if "seeds" in axes:
            values["seeds"] = _int_axis(gw / "seeds", axes["seeds"])
        for k, lo, hi in (("wind_speed_m_s", 0.0, 30.0), ("wind_from_deg", -360.0, 360.0),
                          ("turbulence_sigma_m_s", 0.0, 10.0)):  # fmt: skip
            if k in axes:
                values[k] = _float_axis(gw / k, axes[k], lo, hi)
        if "sensors" in axes:
            values["sensors"] = _name_axis(
                gw / "sensors", axes["sensors"], self.sensors_defs, DEFAULT_SENSORS, "sensor profile"
            )
        if "vehicles" in axes:
            names = _name_axis(gw / "vehicles", axes["vehicles"], self.vehicles_defs, NOMINAL, "vehicle")
            values["vehicles"] = [
                v for n in names for v in (self.vehicles_defs.get(n) or [Variant(NOMINAL, {})])
            ]
        if "effects" in axes:
            names = _name_axis(gw / "effects", axes["effects"], self.effects_defs, NO_EFFECTS, "effect case")
            values["effects"] = [
                c for n in names for c in (self.effects_defs.get(n) or [EffectCase(NO_EFFECTS, ())])
            ]
        keys = list(values)
        runs = []
        for combo in itertools.product(*(values[k] for k in keys)):
            runs.append(self._run(group, dict(zip(keys, combo, strict=True)), gw))
        return runs

    # one run ----------------------------------------------------------------------------------
    def _run(self, group: str, a: dict[str, Any], gw: _Where) -> Run:
        variant: Variant = a.get("vehicles", Variant(NOMINAL, {}))
        case: EffectCase = a.get("effects", EffectCase(NO_EFFECTS, ()))
        mission = self._missions[a["missions"]]
        labels: dict[str, Any] = {
            "group": group,
            "mission": a["missions"],
            "vehicle": variant.label,
            "effects": case.label,
            "magnitude": case.magnitude,
        }
        custom = bool(variant.values or case.effects)
        vehicle_text = (
            self._once("vehicle", [variant.values, case.effects], lambda: self._vehicle_text(variant, case))
            if custom
            else None
        )
        canon: dict[str, Any] = {
            "kind": self.kind,
            "vehicle": {"base": _digest(self.vehicle_text), "values": variant.values},
            "effects": list(case.effects),
        }
        if self.kind == "fly":
            if vehicle_text is None and "vehicle" in self.data:
                vehicle_text = self.vehicle_text
            payload = self._fly_payload(a, mission, labels, canon, vehicle_text)
        else:
            seed = a.get("seeds", 1)
            labels["seed"] = seed
            sigma = a.get("turbulence_sigma_m_s")
            plan = dict(mission)
            if self.kind == "diagnose":
                if sigma is not None:
                    plan["turbulence_m_s"] = sigma
                labels["turbulence_sigma_m_s"] = plan["turbulence_m_s"]
            else:
                plan["turbulence"] = 0.3 if sigma is None else sigma
                labels["turbulence_sigma_m_s"] = plan["turbulence"]
            canon.update(mission={"name": a["missions"], **plan}, seed=seed)
            payload = {
                "kind": self.kind,
                "mission": a["missions"],
                "plan": plan,
                "seed": seed,
                "vehicle_toml": vehicle_text,
                "model_toml": self.vehicle_text if "vehicle" in self.data else None,
                "truth": {"effects": list(case.effects), "values": variant.values},
            }
            if self.kind == "identify":
                payload["tolerance_pct"] = _num(
                    self.W / "tolerance_pct", self.data.get("tolerance_pct", 10.0), 0.0, 1000.0
                )
                canon["tolerance_pct"] = payload["tolerance_pct"]
        rid = run_id(canon)
        payload["run_id"] = rid
        return Run(rid, labels, payload)

    def _vehicle_text(self, variant: Variant, case: EffectCase) -> str:
        from heli_sitl.model.params import VehicleError, vehicle_from_dict

        doc = copy.deepcopy(self.vehicle_doc)
        for k, v in variant.values.items():
            doc["parameters"][k]["value"] = v
        if case.effects:
            doc["effects"] = [dict(e) for e in case.effects]
        doc.setdefault("vehicle", {})["name"] = (
            f"{doc.get('vehicle', {}).get('name', 'vehicle')} ({variant.label})"
        )
        try:
            vehicle_from_dict(doc, f"{self.W.path}: vehicles.{variant.label.split('#')[0]}")
        except VehicleError as exc:
            raise SpecError(str(exc)) from None
        return tomlw.dumps(
            doc, header=f"vehicle variant {variant.label!r}, effects {case.label!r} (campaign)"
        )

    def _fly_payload(
        self,
        a: dict[str, Any],
        mission: dict[str, Any],
        labels: dict[str, Any],
        canon: dict[str, Any],
        vehicle_text: str | None,
    ) -> dict[str, Any]:
        from heli_sitl.sim.environment import dryden_scales
        from heli_sitl.sim.scenario import ScenarioError, scenario_from_dict

        scen = copy.deepcopy(mission["scenario"])
        scen.setdefault("format", 1)
        base = self._once("base", scen, lambda: scenario_from_dict(scen, "scenario"))
        seed = a.get("seeds", base.seed if base.seed is not None else 1)
        # steady wind: the mission's unless an axis gives speed or direction (the other kept)
        n, e, _d = base.physics.wind.steady_ned
        speed0 = math.hypot(n, e)
        from0 = math.degrees(math.atan2(-e, -n)) % 360.0 if speed0 > 0 else 0.0
        speed = a.get("wind_speed_m_s", speed0)
        frm = a.get("wind_from_deg", from0)
        if "wind_speed_m_s" in a or "wind_from_deg" in a:
            scen["wind"] = {"speed": speed, "from_deg": frm}
        # turbulence: sigma of the horizontal gusts at the reference height -> W20 (MIL-F-8785C)
        h_ref = _num(self.W / "turbulence_height_m", self.data.get("turbulence_height_m", 5.0), 0.5, 300.0)
        per_w20 = dryden_scales(h_ref, 1.0)[1][0]
        if "turbulence_sigma_m_s" in a:
            sigma = a["turbulence_sigma_m_s"]
            scen["turbulence"] = {"W20": _round(sigma / per_w20)}
        else:
            sigma = _round(base.physics.wind.turbulence_W20 * per_w20)
        profile = a.get("sensors", DEFAULT_SENSORS)
        if profile != DEFAULT_SENSORS:
            merged = copy.deepcopy(_table(self.W / "scenario", scen.get("sensors", {})))
            for unit, t in self.sensors_defs[profile].items():
                merged.setdefault(unit, {})
                if not isinstance(t, dict):
                    raise (self.W / "sensors" / profile / unit).error("must be a table of sensor settings")
                merged[unit].update(t)
            scen["sensors"] = merged
        scen.pop("seed", None)
        try:
            where = f"{self.W.path}: sensors.{profile} in mission {mission['name']}"
            self._once("scenario", scen, lambda: scenario_from_dict(scen, where))
        except ScenarioError as exc:
            raise SpecError(str(exc)) from None
        labels.update(
            seed=seed, wind_speed_m_s=_round(speed), wind_from_deg=_round(frm), turbulence_sigma_m_s=sigma,
            sensors=profile,
        )  # fmt: skip
        scenario_text = tomlw.dumps(scen, header=f"mission {mission['name']}, campaign run scenario")
        canon.update(
            mission={"name": mission["name"], "digest": mission["digest"]},
            seed=seed,
            scenario=scen,
            baseline="baseline" in mission["files"],
        )
        return {
            "kind": "fly",
            "mission": mission["name"],
            "files": mission["files"],
            "scenario_toml": scenario_text,
            "vehicle_toml": vehicle_text,
            "seed": seed,
            "baseline": "baseline" in mission["files"],
        }
