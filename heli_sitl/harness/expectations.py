"""Mission expectations (tolerance bands, named events, limits) and the metric baselines of CI.

An expectations file ``NAME.expect.toml`` sits beside ``NAME.plan``::

    max_time_s = 120                 # simulated seconds from start to disarm
    [limits]                         # metric name -> largest allowed value
    touchdown_speed_ms = 0.5
    [[band]]                         # a quantity inside [low, high] for at least min_duration_s
    name = "dash"   quantity = "speed_h"   low = 13.5   high = 14.5   min_duration_s = 4.0
    [[event]]                        # an event that must happen (:data:`EVENTS`), optionally its detail
    name = "mode"   detail = "AUTO.RTL"

The limits are what the mission must do on any seed; the regression gate is the mission's baseline,
its metrics over many seeds (``missions/baselines/NAME.json``, :mod:`heli_sitl.harness.baselines`).
"""

from __future__ import annotations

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
    if "baseline" in data:
        raise ExpectationError(
            f"{p}: [baseline] slack is gone: a mission's baseline is its distribution over seeds "
            "(baselines/NAME.json, docs/harness.md)"
        )
    unknown = set(data) - {"max_time_s", "limits", "band", "event", "description"}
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
