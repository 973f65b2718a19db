"""Mission expectations (tolerance bands, named events, limits) and the metric baselines of CI.

An expectations file ``NAME.expect.toml`` sits beside ``NAME.plan``::

    max_time_s = 120                 # simulated seconds from start to disarm
    [limits]                         # metric name -> largest allowed value
    touchdown_speed_ms = 0.5
    [[band]]                         # a quantity inside [low, high] for at least min_duration_s
    name = "dash"   quantity = "speed_h"   low = 13.5   high = 14.5   min_duration_s = 4.0
    [[event]]                        # an event that must happen (:data:`EVENTS`), optionally its detail
    name = "mode"   detail = "AUTO.RTL"
    [baseline]                       # regression slack: new <= base * (1 + rel) + abs (abs_max for peaks)
    rel = 0.3   abs = 0.05   abs_max = 0.5

Baselines (``missions/baselines/NAME.json``) hold the scalar metrics of an accepted flight; they move
only when someone rewrites them with ``heli-sitl fly --write-baseline`` and commits the change.
"""

from __future__ import annotations

import json
import math
import tomllib
from pathlib import Path

from heli_sitl.harness.metrics import speed_band_duration
from heli_sitl.harness.record import Flight

QUANTITIES = ("speed_h", "climb")
# the events a flight record holds (heli_sitl.harness.record): the ground station's and the truth's
EVENTS = ("armed", "disarmed", "mode", "landed_state", "item_reached", "mission_done", "takeoff", "touchdown")
# metrics compared with the baseline: all "lower is better"
REGRESSION_SUFFIXES = ("_m", "_ms", "_deg", "_pct")


class ExpectationError(ValueError):
    """An expectations or baseline file that cannot be read."""


def load(path: str | Path) -> dict:
    p = Path(path)
    try:
        data = tomllib.loads(p.read_text())
    except (OSError, tomllib.TOMLDecodeError) as exc:
        raise ExpectationError(f"{p}: {exc}") from exc
    unknown = set(data) - {"max_time_s", "limits", "band", "event", "baseline", "description"}
    if unknown:
        raise ExpectationError(f"{p}: unknown keys {sorted(unknown)}")
    for e in data.get("event", []):
        if e.get("name") not in EVENTS:
            raise ExpectationError(f"{p}: event {e.get('name')!r}: name must be one of {', '.join(EVENTS)}")
        extra = sorted(set(e) - {"name", "detail"})
        if extra:
            raise ExpectationError(f"{p}: event {e.get('name')!r}: unknown keys {extra}")
    for b in data.get("band", []):
        if b.get("quantity") not in QUANTITIES:
            raise ExpectationError(f"{p}: band {b.get('name')!r}: quantity must be one of {QUANTITIES}")
        for k in ("low", "high", "min_duration_s"):
            if not isinstance(b.get(k), int | float):
                raise ExpectationError(f"{p}: band {b.get('name')!r}: {k} must be a number")
    return data


def check(expect: dict, metrics: dict, flight: Flight) -> list[str]:
    """Failures (empty: all expectations met)."""
    fails = []
    t_max = expect.get("max_time_s")
    if t_max is not None and not metrics.get("flight_time_s", math.inf) <= t_max:
        fails.append(f"flight time {metrics.get('flight_time_s')} s > {t_max} s")
    for name, limit in expect.get("limits", {}).items():
        v = metrics.get(name)
        if v is None or not isinstance(v, int | float) or not math.isfinite(v):
            fails.append(f"{name}: not measured")
        elif v > limit:
            fails.append(f"{name} = {v:.3f} > {limit}")
    for b in expect.get("band", []):
        dur = speed_band_duration(flight, b["low"], b["high"], vertical=b["quantity"] == "climb")
        metrics.setdefault("bands", {})[b.get("name", b["quantity"])] = dur
        if dur < b["min_duration_s"]:
            fails.append(
                f"band {b.get('name')!r}: {b['quantity']} in [{b['low']}, {b['high']}] for {dur:.2f} s "
                f"< {b['min_duration_s']} s"
            )
    seen = {(e["name"], e["detail"]) for e in metrics.get("events", [])}
    for e in expect.get("event", []):
        want = e.get("detail")
        if not any(n == e["name"] and (want is None or d == want) for n, d in seen):
            what = f"{e['name']!r}" + (f" ({want})" if want is not None else "")
            fails.append(f"event {what} did not happen")
    return fails


def scalar_metrics(metrics: dict) -> dict[str, float]:
    """The regression metrics: finite scalars whose names end in a unit of error, and the flight time."""
    out = {}
    for k, v in metrics.items():
        if (
            isinstance(v, int | float)
            and math.isfinite(v)
            and (k.endswith(REGRESSION_SUFFIXES) or k == "flight_time_s")
        ):
            out[k] = float(v)
    return out


def compare_baseline(
    metrics: dict, baseline_path: str | Path, rel: float = 0.3, abs_: float = 0.05, abs_max: float = 0.5
) -> list[str]:
    """Regressions against a committed baseline: a metric worse than base * (1 + rel) + abs.

    Peak metrics (``*_max_*``, ``overshoot*``) get the larger slack ``abs_max``: one gust or one GPS
    jump moves a peak more than an RMS, and a flight whose SITL free-wheeled a frame before lockstep
    (its summary's freewheel_steps) sees other noise samples.
    """
    p = Path(baseline_path)
    try:
        base = json.loads(p.read_text())["metrics"]
    except (OSError, KeyError, json.JSONDecodeError) as exc:
        raise ExpectationError(f"{p}: not a baseline file ({exc})") from exc
    now = scalar_metrics(metrics)
    fails = []
    for k, b in base.items():
        if k not in now:
            fails.append(f"{k}: in the baseline but not measured")
            continue
        peak = "_max_" in k or k.startswith("overshoot")
        lim = b * (1.0 + rel) + (abs_max if peak else abs_)
        if now[k] > lim:
            fails.append(f"{k} = {now[k]:.4g} worse than baseline {b:.4g} (limit {lim:.4g})")
    return fails


def write_baseline(metrics: dict, path: str | Path, why: str) -> None:
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    Path(path).write_text(
        json.dumps({"why": why, "metrics": scalar_metrics(metrics)}, indent=2, sort_keys=True) + "\n"
    )
