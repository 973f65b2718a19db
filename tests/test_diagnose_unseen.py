"""The diagnosis on a recording of another generator and another helicopter: a model mismatch is
called one, not missing physics.

The recording comes from tests/_diagnose_paper.py: the paper's equations written again (the full
inertia tensor, RK4 at 2 ms, a discrete LQR of its own, Dryden turbulence, its own sensor noise, no
flapping angles recorded), flying a 600-size trainer (tests/data/trainer600.toml: another rotor,
mass, inertias, linkage and gyro), on a seed no campaign or other test uses. The diagnosis is given
the bundled HeLion model. Flown and diagnosed once (a module fixture).
"""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))
import _diagnose_paper as G

from heli_sitl.commands.diagnose_commands import answer_text
from heli_sitl.diagnose.run import NO_MODEL, diagnose
from heli_sitl.model.params import load_vehicle

TRAINER = Path(__file__).parent / "data" / "trainer600.toml"


@pytest.fixture(scope="module")
def other_vehicle():
    plan = G.Plan(kind="mixed", duration_s=60.0, turbulence_m_s=0.15, rate_hz=50.0)
    return diagnose(G.fly(G.Flight(vehicle_file=TRAINER), plan, seed=731002), load_vehicle())


def test_another_helicopter_is_called_a_model_mismatch_not_missing_physics(other_vehicle):
    out = other_vehicle.as_json()
    assert out["verdict"] == NO_MODEL, (out["verdict"], [f.name for f in other_vehicle.selected])
    assert out["effects"] == []  # nothing fitted is named
    assert out["mismatch"], "where the model fails is still said"
    gross = out["evidence"]["parameters_out_of_range"]
    assert gross and all(g["why"] for g in gross), gross
    # the plain answer says it with its evidence
    text = answer_text(out)
    assert text.splitlines()[0] == NO_MODEL and "evidence:" in text
