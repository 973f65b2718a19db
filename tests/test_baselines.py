"""Statistical baselines (heli_sitl.harness.baselines): the rank-sum shift test against an exhaustive
permutation count and scipy's exact Mann-Whitney, the single-flight band's false-alarm rate by
simulation, the file round trip, the command that writes and checks baselines from a campaign, and the
committed baselines themselves. No flights: the missions' flights are tests/test_missions.py's."""

from __future__ import annotations

import itertools
import json
import math
import tomllib
from pathlib import Path

import numpy as np
import pytest
from scipy import stats

from heli_sitl.harness import baselines as B

ROOT = Path(__file__).resolve().parent.parent


def _brute_pvalue(new, ref) -> float:
    """P(the mid-rank sum of k values drawn from the pool >= the observed one), every k-subset counted."""
    pool = np.concatenate([new, ref])
    ranks = stats.rankdata(pool)
    k = len(new)
    observed = ranks[:k].sum()
    sums = [ranks[list(c)].sum() for c in itertools.combinations(range(len(pool)), k)]
    return float(np.mean(np.asarray(sums) >= observed - 1e-9))


@pytest.mark.parametrize("k,n", [(1, 5), (3, 7), (5, 10), (4, 4)])
def test_rank_sum_pvalue_is_the_exact_permutation_probability(k, n):
    rng = np.random.default_rng(10 * k + n)
    for _ in range(5):
        new, ref = rng.normal(0.5, 1.0, k), rng.normal(0.0, 1.0, n)
        p = B.rank_sum_pvalue(new, ref)
        assert p == pytest.approx(_brute_pvalue(new, ref), abs=1e-12)
        exact = stats.mannwhitneyu(new, ref, alternative="greater", method="exact").pvalue
        assert p == pytest.approx(exact, abs=1e-12)
    # ties (a metric at its resolution: the same touchdown speed twice) take mid-ranks
    new, ref = np.array([0.35, 0.36, 0.36]), np.array([0.34, 0.35, 0.35, 0.36, 0.33, 0.34])
    assert B.rank_sum_pvalue(new, ref) == pytest.approx(_brute_pvalue(new, ref), abs=1e-12)


def test_shift_test_false_alarms_at_most_alpha_and_finds_a_real_shift():
    """Under no change (both from one population) the test fires at most alpha of the time; a shift of
    two standard deviations of the log is found nearly always with 10 new flights against 10."""
    rng = np.random.default_rng(3)
    alpha = 0.05
    null = [B.rank_sum_pvalue(rng.lognormal(0, 0.3, 10), rng.lognormal(0, 0.3, 10)) for _ in range(600)]
    assert np.mean(np.asarray(null) <= alpha) <= alpha + 0.025  # 0.025: 2.8 binomial sd of 600 draws
    shifted = [B.rank_sum_pvalue(rng.lognormal(0.6, 0.3, 10), rng.lognormal(0, 0.3, 10)) for _ in range(200)]
    assert np.mean(np.asarray(shifted) <= alpha) > 0.85


def test_the_flight_band_is_exceeded_at_its_stated_rate():
    """A log-normal population (the band's model): one new flight exceeds the band made of 10
    samples with the band's probability (here 5 %, to be measurable in 4000 draws)."""
    rng = np.random.default_rng(7)
    hits = 0
    trials = 4000
    for _ in range(trials):
        s = rng.lognormal(-1.0, 0.4, 10)
        hits += rng.lognormal(-1.0, 0.4) > B.prediction_bound(s, 1e-9, alpha=0.05)
    # the t interval is exact in the log; the band is never below the largest sample, which only lowers it
    assert 0.035 < hits / trials < 0.06


def test_a_band_is_never_below_the_largest_sample_and_floors_by_unit():
    s = np.array([0.0, 0.0, 0.0, 0.0, 0.01])
    assert B.prediction_bound(s, B.floor_of("overshoot_max_m")) >= 0.01
    assert B.floor_of("touchdown_speed_ms") == 0.01 and B.floor_of("flight_time_s") == 0.1
    assert B.floor_of("speed_overshoot_pct") == 1.0 and B.floor_of("est_heading_rms_deg") == 0.01


def _flights(seeds, scale: float = 1.0, mission: str = "m") -> list[dict]:
    rng = np.random.default_rng(seeds[0])
    return [
        {
            "seed": s, "status": "pass", "reason": "", "mission": mission,
            "cross_track_max_m": scale * rng.lognormal(0.0, 0.2),
            "touchdown_speed_ms": 0.35 + 0.01 * rng.random(),
            "flight_time_s": 50.0 + rng.random(), "est_position_abs_rms_m": 7.0, "lockstep_steps": 14000.0,
        }
        for s in seeds
    ]  # fmt: skip


def test_a_baseline_judges_one_flight_by_its_band_and_survives_its_file(tmp_path):
    b = B.from_flights("m", _flights(range(1, 11)), list(range(1, 11)))
    # the errors and the flight time are gated; the GPS offset at arming and the counts are not
    assert sorted(b.metrics) == ["cross_track_max_m", "flight_time_s", "touchdown_speed_ms"]
    b.save(tmp_path / "m.json")
    again = B.Baseline.load(tmp_path / "m.json")
    assert again.seeds == list(range(1, 11))
    d = again.metrics["cross_track_max_m"]
    assert d.n == 10 and d.band == pytest.approx(b.metrics["cross_track_max_m"].band, rel=1e-5)
    assert d.band > d.samples.max() > d.quantile(0.5)
    ok = {k: v.quantile(0.5) for k, v in again.metrics.items()}
    assert again.check_flight(ok) == []
    worse = dict(ok, cross_track_max_m=d.band * 1.01)
    fails = again.check_flight(worse)
    assert len(fails) == 1 and "cross_track_max_m" in fails[0] and "above the baseline's band" in fails[0]
    missing = dict(ok)
    del missing["touchdown_speed_ms"]
    assert "touchdown_speed_ms: in the baseline but not measured" in again.check_flight(missing)
    (tmp_path / "old.json").write_text(json.dumps({"metrics": {"x_m": 1.0}}))
    with pytest.raises(B.BaselineError, match="not a baseline of format 2"):
        B.Baseline.load(tmp_path / "old.json")


def _campaign(directory: Path, flights: list[dict]) -> Path:
    directory.mkdir()
    rows = []
    for f in flights:
        row = {"kind": "fly", "mission": f["mission"], "seed": f["seed"], "status": f["status"], "reason": ""}
        row.update({f"m_{k}": v for k, v in f.items() if isinstance(v, float)})
        rows.append(json.dumps(row))
    (directory / "results.jsonl").write_text("\n".join(rows) + "\n")
    return directory


def test_baselines_command_writes_from_a_campaign_and_finds_a_shift(tmp_path, capsys):
    made = _campaign(tmp_path / "made", _flights(range(1, 11)) + _flights(range(1, 11), mission="n"))
    out = tmp_path / "baselines"
    assert B.main([str(made), "--why", "test", "--out", str(out)]) == 0
    assert sorted(p.name for p in out.iterdir()) == ["m.json", "n.json"]
    assert B.Baseline.load(out / "m.json").why == "test"
    same = _campaign(tmp_path / "same", _flights(range(21, 31)) + _flights(range(21, 31), mission="n"))
    assert B.main([str(same), "--check", "--out", str(out)]) == 0
    worse = _campaign(tmp_path / "worse", _flights(range(21, 31), scale=2.0))
    capsys.readouterr()
    assert B.main([str(worse), "--check", "--out", str(out)]) == 1
    lines = capsys.readouterr().out.splitlines()
    assert any(line.startswith("m: cross_track_max_m shifted") for line in lines), lines
    assert not any("touchdown_speed_ms" in line for line in lines), lines
    replay = _campaign(tmp_path / "replay", _flights(range(1, 11)))
    assert B.main([str(replay), "--check", "--out", str(out)]) == 1
    assert "are the baseline's own" in capsys.readouterr().out
    failed = _flights(range(1, 11))
    failed[3]["status"] = "crash"
    assert B.main([str(_campaign(tmp_path / "bad", failed)), "--why", "x", "--out", str(tmp_path / "o")]) == 2
    assert "a baseline is made of passing flights" in capsys.readouterr().err


def test_the_committed_baselines_are_distributions_over_seeds_the_ci_does_not_fly():
    """Each mission's baseline holds at least 10 flights, none of them on the seed of the mission's
    scenario: the CI's flight (tests/test_missions.py) is a new draw, not a replay of a sample."""
    for path in sorted((ROOT / "missions" / "baselines").glob("*.json")):
        b = B.Baseline.load(path)
        seed = tomllib.loads(path.parent.parent.joinpath(f"{path.stem}.scenario.toml").read_text())["seed"]
        assert len(b.seeds) >= 10 and seed not in b.seeds, path.name
        assert {"flight_time_s", "touchdown_speed_ms", "land_error_m"} <= set(b.metrics), path.name
        for d in b.metrics.values():
            assert d.n == len(b.seeds) and math.isfinite(d.band) and d.band >= d.samples.max()
