"""The diagnosis of recordings that do not hold every channel, or hold it only in part.

A NaN means "not recorded" (the Recording contract), and ``segments`` are the contiguous row ranges.
Real logs lack the flapping angles, often the position, the heading or the accelerometer, and have
gaps: the diagnosis judges what the recorded channels can judge, leaves out what they cannot, and
says which catalog effects (or parameters) it could not judge for lack of which channel.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from heli_sitl.diagnose.catalog import all_candidates, judgeable
from heli_sitl.diagnose.core import Evaluator, ModelSpec, prepare
from heli_sitl.diagnose.flight import PLAUSIBLE, FlightPlan, fly
from heli_sitl.diagnose.run import diagnose
from heli_sitl.effects import EffectSet
from heli_sitl.model.params import load_vehicle
from heli_sitl.recording import STATE_COLUMNS, Recording, RecordingError

PLAN = FlightPlan(duration_s=45.0, turbulence_m_s=0.1)
OPTIONAL = ("x_n", "y_n", "z_n", "psi", "a_s", "b_s")


@pytest.fixture(scope="module")
def vehicle():
    return load_vehicle()


def _minimal(rec: Recording, step: int = 2) -> Recording:
    """Only u v w p q r phi theta and the four inputs, every ``step``-th row (50 Hz from 100 Hz)."""
    X = rec.states[::step].copy()
    for name in OPTIONAL:
        X[:, STATE_COLUMNS.index(name)] = np.nan
    return Recording(rec.time[::step].copy(), rec.inputs[::step].copy(), X, None, source="minimal")


@pytest.fixture(scope="module")
def clean(vehicle):
    return fly(vehicle, EffectSet(), PLAN, seed=61)


def test_minimal_recording_at_50_hz_names_the_delay_and_lists_what_it_cannot_judge(vehicle):
    """u v w p q r phi theta and the inputs at 50 Hz: a 40 ms delay is still named and fitted; ground
    effect (no height), the gyro's yaw bias (no heading), the accelerometer biases (no
    accelerometer) and the wind's direction are listed as not judged."""
    spec = [{"name": "actuator_delay", **PLAUSIBLE["actuator_delay"]}]
    rec = _minimal(fly(vehicle, EffectSet.from_spec(spec), PLAN, seed=62))
    d = diagnose(rec, vehicle)
    out = d.as_json()
    assert d.prep.channels == ("u", "v", "w", "p", "q", "r", "phi", "theta")
    assert [e["name"] for e in out["effects"]] == ["actuator_delay"]
    assert out["effects"][0]["parameters"]["delta_lon_s"] == pytest.approx(0.04, rel=0.25)
    assert out["recorded"]["missing"] == [*OPTIONAL, "a_x", "a_y", "a_z"]
    nj = {e["candidate"]: e for e in out["not_judged"]}
    assert nj["ground_effect"]["parameters"] == ["k_ge"] and nj["ground_effect"]["missing"] == ["z_n"]
    assert set(nj["sensor_bias"]["parameters"]) == {
        "gyro_r_rad_s",
        "accel_x_m_s2",
        "accel_y_m_s2",
        "accel_z_m_s2",
    }
    assert set(nj["sensor_bias"]["missing"]) == {"psi", "a_x", "a_y", "a_z"}
    assert nj["wind"]["missing"] == ["psi"] and "direction" in nj["wind"]["reason"]
    # no candidate was fitted on what it needs and cannot have
    fitted = {f.name: set(f.values) for r in d.rounds for f in r}
    assert "ground_effect" not in fitted
    assert fitted.get("sensor_bias", set()) <= {"gyro_p_rad_s", "gyro_q_rad_s"}
    assert out["fit"]["before"]["rms"]["psi"] is None  # no heading to compare the replays with


def test_wind_without_heading_is_judged_in_magnitude(vehicle):
    """Without psi the heading is integrated from the rates (Eq 3) from zero: the steady wind is
    found in the frame of the heading at the start, with the right magnitude."""
    spec = [{"name": "wind", **PLAUSIBLE["wind"]}]
    full = fly(vehicle, EffectSet.from_spec(spec), PLAN, seed=63)
    out = diagnose(_minimal(full), vehicle).as_json()
    assert out["effects"] and out["effects"][0]["name"] == "wind"
    par = out["effects"][0]["parameters"]
    found = np.array([par.get("wind_n_m_s", 0.0), par.get("wind_e_m_s", 0.0)])
    truth = np.array([PLAUSIBLE["wind"]["wind_n_m_s"], PLAUSIBLE["wind"]["wind_e_m_s"]])
    assert np.linalg.norm(found) == pytest.approx(np.linalg.norm(truth), rel=0.15)
    # and its direction, once turned by the (unrecorded) heading at the start
    psi0 = float(full.states[0, STATE_COLUMNS.index("psi")])
    c, s = math.cos(psi0), math.sin(psi0)
    turned = np.array([c * found[0] - s * found[1], s * found[0] + c * found[1]])
    assert np.linalg.norm(turned - truth) <= 0.25 * np.linalg.norm(truth)


def test_segments_keep_every_derivative_and_window_inside(vehicle, clean):
    """Two flights' halves joined without continuity (the second 2 m higher, 1 rad turned) but given
    as two segments: no window or valid sample reaches across the joint, and the clean recording
    gets "no missing physics found"; the same rows as one segment show the joint as a huge error."""
    X = clean.states.copy()
    n = len(clean)
    k = n // 2
    X[k:, STATE_COLUMNS.index("z_n")] -= 2.0
    X[k:, STATE_COLUMNS.index("psi")] += 1.0
    X[k:, STATE_COLUMNS.index("u")] += 0.5
    joined = Recording(clean.time, clean.inputs, X, clean.accel, segments=[(0, k), (k, n)])
    prep = prepare(joined)
    assert prep.segments == [(0, k), (k, n)]
    for i0, i1 in prep.windows:
        assert i1 <= k - prep.sg_len or i0 >= k + prep.sg_len
    assert not prep.valid[k - prep.sg_len // 2 - 1 : k + prep.sg_len // 2 + 1].any()
    out = diagnose(joined, vehicle).as_json()
    assert out["verdict"] == "no missing physics found", out["effects"]
    assert out["recorded"]["segments"] == 2
    # control: as one segment, the joint is a derivative spike far above the noise
    one = prepare(Recording(clean.time, clean.inputs, X, clean.accel))
    ev = Evaluator(one, ModelSpec(vehicle, EffectSet()))
    res = ev.residuals(vehicle.p, EffectSet().vectors(vehicle))
    u = one.channels.index("u")
    assert np.max(np.abs(res[k - 5 : k + 5, u])) > 20.0 * np.median(np.abs(res[one.valid[:, u], u]))


def test_a_gap_in_a_required_channel_splits_the_segment(clean):
    X = clean.states.copy()
    k = len(clean) // 2
    X[k : k + 150, STATE_COLUMNS.index("q")] = np.nan
    prep = prepare(Recording(clean.time, clean.inputs, X, clean.accel))
    assert prep.segments == [(0, k), (k + 150, len(clean))]
    assert prep.n_dropped == 150
    assert all(i1 <= k or i0 >= k + 150 for i0, i1 in prep.windows)


def test_spans_of_optional_channels_are_masked_where_not_recorded(vehicle, clean):
    """z_n missing over a span: the heave channels (which ground effect acts on) are not judged
    there, the others are; ground effect is said to be judged only where the height is recorded.
    The accelerometer missing over another span: its channels are left out there only. psi missing
    over a span: the heading is integrated through it, and only its own channel is left out."""
    X = clean.states.copy()
    A = clean.accel.copy()
    n = len(clean)
    z_gap = slice(n // 5, n // 5 + 800)
    a_gap = slice(n // 2, n // 2 + 500)
    p_gap = slice(3 * n // 4, 3 * n // 4 + 300)
    X[z_gap, STATE_COLUMNS.index("z_n")] = np.nan
    A[a_gap] = np.nan
    X[p_gap, STATE_COLUMNS.index("psi")] = np.nan
    prep = prepare(Recording(clean.time, clean.inputs, X, A))
    ch = prep.channels
    assert ch == ("u", "v", "w", "p", "q", "r", "phi", "theta", "psi", "a_s", "b_s", "a_x", "a_y", "a_z")
    inner = slice(z_gap.start + 20, z_gap.stop - 20)
    for name in ("w", "a_z"):
        assert not prep.valid[inner, ch.index(name)].any()
    for name in ("u", "q", "r", "a_x"):
        assert prep.valid[inner, ch.index(name)].all()
    inner_a = slice(a_gap.start + 20, a_gap.stop - 20)
    assert not prep.valid[inner_a, ch.index("a_y")].any() and prep.valid[inner_a, ch.index("w")].all()
    inner_p = slice(p_gap.start + 20, p_gap.stop - 20)
    assert not prep.valid[inner_p, ch.index("psi")].any() and prep.valid[inner_p, ch.index("r")].all()
    # the integrated heading follows the true one through the 3-s span
    psi_true = np.unwrap(clean.states[:, STATE_COLUMNS.index("psi")])
    assert np.max(np.abs(prep.X[p_gap, 11] - psi_true[p_gap])) < 0.02
    assert prep.recorded["z_n"] == pytest.approx(1 - 800 / n, abs=1e-9)
    _, nj = judgeable(all_candidates(vehicle), prep.recorded)
    ge = [e for e in nj if e.candidate == "ground_effect"]
    assert len(ge) == 1 and ge[0].parameters == () and "only where z_n is recorded" in ge[0].reason


def test_a_required_channel_not_recorded_at_all_is_one_clear_error(clean):
    X = clean.states.copy()
    X[:, STATE_COLUMNS.index("theta")] = np.nan
    with pytest.raises(RecordingError, match=r"required channel.*theta"):
        prepare(Recording(clean.time, clean.inputs, X, clean.accel, source="f.csv"))
