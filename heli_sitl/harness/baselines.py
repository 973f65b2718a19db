"""Statistical baselines: each mission's metrics over many seeds, stored as a distribution.

A baseline (``missions/baselines/NAME.json``) holds, for every regression metric of a mission (the
"lower is better" errors and the flight time, :func:`gated`), the values of ``n`` flights of the
mission's own scenario on ``n`` seeds (the sample, sorted), their median, 90th and 99th percentiles,
and the single-flight tolerance band. It is made from a campaign (docs/harness.md, "Baselines")::

    heli-sitl campaign missions/campaigns/baselines.toml --out baselines.campaign
    python -m heli_sitl.harness.baselines baselines.campaign --why "what changed"

Two judgements use it:

- **One flight** (``heli-sitl fly`` with any seed): a metric above its band fails. The band is the
  upper bound of a one-sided prediction interval for one new flight: the metric's logarithm (after
  adding a floor of one unit of resolution, so that zeros and near-zeros are defined) is taken as
  normal with the sample's mean and standard deviation, and the bound is exceeded by a flight of
  the same population with probability :data:`FLIGHT_ALPHA` (Student's t with n - 1 degrees of
  freedom, widened by sqrt(1 + 1/n) for the estimated mean); never below the sample's largest value.
- **A shift** (the CI regression, tests/test_missions.py, or a campaign of new seeds): ``k`` new
  flights on seeds outside the sample against the ``n`` of the sample, per metric a one-sided
  Wilcoxon-Mann-Whitney rank-sum test (exact: the permutation distribution of the new flights'
  mid-rank sum among all ``n + k``); a metric whose p-value is at most :data:`SHIFT_ALPHA` fails.
  Under no change every k-subset of the n + k flights is equally likely, so the false-alarm rate
  per metric is at most :data:`SHIFT_ALPHA` whatever the metric's distribution.
"""

from __future__ import annotations

import argparse
import functools
import json
import math
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

FORMAT = 2
# per metric: a flight of an unchanged autopilot above the band. The CI flies every mission once and
# judges about 130 metrics in all: by Bonferroni's inequality a false alarm in at most 1.3 % of runs
FLIGHT_ALPHA = 1e-4
SHIFT_ALPHA = 0.001  # per metric: k flights of an unchanged autopilot found shifted
# metrics compared with the baseline: all "lower is better"; and the flight time
REGRESSION_SUFFIXES = ("_m", "_ms", "_deg", "_pct")
# not regression metrics: the simulated GPS receiver's error at arming, which places the whole frame
# (no estimator can see it without another absolute reference: docs/sim.md), not what the autopilot does
NOT_GATED = frozenset({"est_position_abs_rms_m"})
# the floor added before the logarithm: one unit of each metric's resolution
# (the longer suffix first: "_ms" before "_s")
FLOORS = {"_pct": 1.0, "_deg": 0.01, "_ms": 0.01, "_m": 0.01, "_s": 0.1}


class BaselineError(ValueError):
    """A baseline file or campaign table that cannot be used; the message names it."""


def gated(name: str, value: Any) -> bool:
    """Whether a reported metric is a regression metric (a finite error, or the flight time)."""
    return (
        isinstance(value, int | float)
        and not isinstance(value, bool)
        and math.isfinite(value)
        and name not in NOT_GATED
        and (name.endswith(REGRESSION_SUFFIXES) or name == "flight_time_s")
    )


def floor_of(name: str) -> float:
    for suffix, f in FLOORS.items():
        if name.endswith(suffix):
            return f
    return 0.01


@functools.lru_cache(maxsize=256)
def _t_quantile(p: float, dof: int) -> float:
    from scipy import stats

    return float(stats.t.ppf(p, dof))


def prediction_bound(samples: np.ndarray, floor: float, alpha: float = FLIGHT_ALPHA) -> float:
    """The value one more flight of the population of ``samples`` exceeds with probability ``alpha``
    (module docstring: log-normal after the floor, Student's t), never below the largest sample."""
    samples = np.asarray(samples, dtype=float)
    n = samples.size
    if n < 3:
        return float(samples.max())
    y = np.log(samples + floor)
    mu, sd = float(y.mean()), float(y.std(ddof=1))
    bound = math.exp(mu + _t_quantile(1.0 - alpha, n - 1) * sd * math.sqrt(1.0 + 1.0 / n)) - floor
    return max(bound, float(samples.max()))


@dataclass
class Distribution:
    """One metric over the baseline's flights, with its single-flight band (computed when made)."""

    name: str
    samples: np.ndarray  # sorted
    floor: float
    band: float = math.nan

    def __post_init__(self) -> None:
        if not math.isfinite(self.band):
            self.band = prediction_bound(self.samples, self.floor)

    @property
    def n(self) -> int:
        return int(self.samples.size)

    def quantile(self, q: float) -> float:
        return float(np.quantile(self.samples, q))

    def as_dict(self) -> dict[str, Any]:
        return {
            "n": self.n,
            "median": _sig(self.quantile(0.5)),
            "q90": _sig(self.quantile(0.9)),
            "q99": _sig(self.quantile(0.99)),
            "band": _sig(self.band),
            "floor": self.floor,
            "samples": [_sig(v) for v in self.samples],
        }


def _sig(v: float) -> float:
    return float(f"{v:.6g}")


def rank_sum_pvalue(new: list[float] | np.ndarray, ref: list[float] | np.ndarray) -> float:
    """One-sided p-value that ``new`` is stochastically larger than ``ref``: the exact permutation
    distribution of the new values' mid-rank sum among the pooled values (ties get mid-ranks)."""
    new, ref = np.asarray(new, dtype=float), np.asarray(ref, dtype=float)
    k, pooled = new.size, np.concatenate([new, ref])
    if k == 0 or ref.size == 0:
        return 1.0
    order = np.argsort(pooled, kind="mergesort")
    ranks = np.empty(pooled.size)
    sorted_vals = pooled[order]
    i = 0
    while i < pooled.size:  # mid-ranks, doubled so that they are integers
        j = i
        while j + 1 < pooled.size and sorted_vals[j + 1] == sorted_vals[i]:
            j += 1
        ranks[order[i : j + 1]] = i + j + 2  # 2 x the mid-rank (1-based)
        i = j + 1
    r = ranks.astype(int)
    observed = int(r[:k].sum())
    # ways[j][s]: subsets of j of the pooled values whose doubled ranks sum to s
    top = int(r.sum())
    ways = np.zeros((k + 1, top + 1))
    ways[0, 0] = 1.0
    for v in r:
        ways[1:, v:] += ways[:-1, : top + 1 - v].copy()
    total = ways[k].sum()
    return float(ways[k, observed:].sum() / total)


@dataclass
class Baseline:
    """A mission's metric distributions and where they came from."""

    mission: str
    metrics: dict[str, Distribution]
    seeds: list[int] = field(default_factory=list)
    why: str = ""
    made: dict[str, Any] = field(default_factory=dict)  # commit, campaign spec, conditions

    @classmethod
    def load(cls, path: str | Path) -> Baseline:
        p = Path(path)
        try:
            data = json.loads(p.read_text())
            if data.get("format") != FORMAT:
                raise BaselineError(f"{p}: not a baseline of format {FORMAT} (a distribution over seeds)")
            metrics = {
                k: Distribution(
                    k, np.sort(np.asarray(v["samples"], dtype=float)), float(v["floor"]), float(v["band"])
                )
                for k, v in data["metrics"].items()
            }
        except (OSError, KeyError, TypeError, ValueError) as exc:
            if isinstance(exc, BaselineError):
                raise
            raise BaselineError(f"{p}: not a baseline file ({exc})") from None
        return cls(
            data.get("mission", p.stem),
            metrics,
            data.get("seeds", []),
            data.get("why", ""),
            data.get("made", {}),
        )

    def save(self, path: str | Path) -> None:
        data = {
            "format": FORMAT,
            "mission": self.mission,
            "why": self.why,
            "made": self.made,
            "seeds": self.seeds,
            "flight_alpha": FLIGHT_ALPHA,
            "shift_alpha": SHIFT_ALPHA,
            "metrics": {k: d.as_dict() for k, d in sorted(self.metrics.items())},
        }
        Path(path).parent.mkdir(parents=True, exist_ok=True)
        Path(path).write_text(json.dumps(data, indent=1) + "\n")

    def check_flight(self, metrics: dict[str, Any]) -> list[str]:
        """One flight against the bands: the failures (empty: within every band)."""
        fails = []
        for k, d in self.metrics.items():
            v = metrics.get(k)
            if not isinstance(v, int | float) or not math.isfinite(v):
                fails.append(f"{k}: in the baseline but not measured")
                continue
            band = d.band
            if v > band:
                fails.append(
                    f"{k} = {v:.4g} above the baseline's band {band:.4g} "
                    f"(median {d.quantile(0.5):.4g}, 90% {d.quantile(0.9):.4g} of {d.n} flights)"
                )
        return fails

    def shift_test(self, flights: list[dict[str, Any]], alpha: float = SHIFT_ALPHA) -> list[dict[str, Any]]:
        """k flights (their metrics) against the sample, per metric: name, p-value, shifted, the new
        values and the baseline's median."""
        out = []
        for k, d in sorted(self.metrics.items()):
            vals = [f.get(k) for f in flights]
            vals = [float(v) for v in vals if isinstance(v, int | float) and math.isfinite(v)]
            p = rank_sum_pvalue(vals, d.samples) if len(vals) == len(flights) else 0.0
            out.append(
                {"metric": k, "p": p, "shifted": p <= alpha, "new": vals, "median": d.quantile(0.5), "n": d.n}
            )
        return out


def from_flights(mission: str, flights: list[dict[str, Any]], seeds: list[int]) -> Baseline:
    """A baseline from the metrics of ``flights`` (dicts of ``heli-sitl fly --json``'s numbers)."""
    names = sorted({k for f in flights for k, v in f.items() if gated(k, v)})
    metrics = {}
    for k in names:
        vals = [f.get(k) for f in flights]
        if not all(gated(k, v) for v in vals):
            continue  # not measured on every flight: not a regression metric of this mission
        metrics[k] = Distribution(k, np.sort(np.asarray(vals, dtype=float)), floor_of(k))
    return Baseline(mission, metrics, sorted(seeds))


def read_campaign(directory: Path) -> dict[str, list[dict[str, Any]]]:
    """The flights of a fly campaign's journal by mission: each a dict of its metrics and labels."""
    path = Path(directory) / "results.jsonl"
    if not path.is_file():
        raise BaselineError(f"{directory}: no campaign journal (results.jsonl)")
    by_mission: dict[str, list[dict[str, Any]]] = {}
    for line in path.read_text(encoding="utf-8").splitlines():
        try:
            row = json.loads(line)
        except json.JSONDecodeError:
            continue
        if row.get("kind") != "fly":
            continue
        flight = {k[2:]: v for k, v in row.items() if k.startswith("m_")}
        flight.update(
            seed=row.get("seed"), status=row.get("status"), reason=row.get("reason", ""),
            turbulence_sigma_m_s=row.get("turbulence_sigma_m_s"), run_id=row.get("run_id"),
        )  # fmt: skip
        by_mission.setdefault(str(row.get("mission")), []).append(flight)
    return by_mission


def check_campaign(by_mission: dict[str, list[dict[str, Any]]], baselines_dir: Path) -> list[str]:
    """The shift test of each mission's flights in a campaign against its baseline: the shifted
    metrics, one line each (empty: no shift found)."""
    out = []
    for mission, flights in sorted(by_mission.items()):
        path = baselines_dir / f"{mission}.json"
        if not path.is_file():
            out.append(f"{mission}: no baseline {path}")
            continue
        b = Baseline.load(path)
        overlap = sorted({int(f["seed"]) for f in flights} & set(b.seeds))
        if overlap:
            out.append(f"{mission}: seeds {overlap} are the baseline's own; a shift test needs new seeds")
            continue
        for r in b.shift_test(flights):
            if r["shifted"]:
                vals = ", ".join(f"{v:.4g}" for v in sorted(r["new"]))
                out.append(
                    f"{mission}: {r['metric']} shifted (p = {r['p']:.2g} <= {SHIFT_ALPHA}): {len(r['new'])} "
                    f"new flights [{vals}] against the median {r['median']:.4g} of {r['n']}"
                )
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m heli_sitl.harness.baselines",
        description="write missions/baselines/NAME.json from a fly campaign over seeds (--why), or test "
        "a campaign of new seeds for a shift against them (--check)",
    )
    parser.add_argument("campaign", type=Path, help="the campaign directory (its results.jsonl)")
    what = parser.add_mutually_exclusive_group(required=True)
    what.add_argument("--why", help="write the baselines: why they move (kept in each file)")
    what.add_argument("--check", action="store_true", help="test the campaign's flights for a shift")
    parser.add_argument(
        "--out",
        type=Path,
        default=Path("missions/baselines"),
        help="the baselines (default missions/baselines)",
    )
    parser.add_argument("--commit", default="", help="with --why: the commit the flights were flown from")
    args = parser.parse_args(argv)
    try:
        by_mission = read_campaign(args.campaign)
        if args.check:
            shifts = check_campaign(by_mission, args.out)
            for line in shifts:
                print(line)
            n = sum(len(f) for f in by_mission.values())
            print(f"{len(by_mission)} missions, {n} flights: {len(shifts)} shifted metrics or problems")
            return 1 if shifts else 0
    except BaselineError as exc:
        print(f"baselines: error: {exc}", file=sys.stderr)
        return 2
    spec = args.campaign / "spec.toml"
    for mission, flights in sorted(by_mission.items()):
        bad = [f for f in flights if f["status"] != "pass"]
        if bad:
            print(
                f"baselines: error: {mission}: {len(bad)} of {len(flights)} flights did not pass "
                f"(seed {bad[0]['seed']}: {bad[0]['reason']}); a baseline is made of passing flights",
                file=sys.stderr,
            )
            return 2
    for mission, flights in sorted(by_mission.items()):
        b = from_flights(mission, flights, [int(f["seed"]) for f in flights])
        b.why = args.why
        b.made = {"commit": args.commit, "campaign": spec.read_text() if spec.is_file() else ""}
        b.save(args.out / f"{mission}.json")
        print(
            f"{mission}: {len(flights)} flights, {len(b.metrics)} metrics -> {args.out / (mission + '.json')}"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
