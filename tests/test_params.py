"""Vehicle files: the bundled HeLion loads; broken files fail with a message naming the key."""

from __future__ import annotations

import tomllib

import pytest

from heli_sitl.model.params import DEFAULT_VEHICLE, SCHEMA, VehicleError, load_vehicle, vehicle_from_dict


def _doc() -> dict:
    return tomllib.loads(DEFAULT_VEHICLE.read_text())


def _write(tmp_path, text: str):
    path = tmp_path / "v.toml"
    path.write_text(text)
    return path


def test_helion_has_every_schema_parameter_with_source(helion):
    assert set(helion.entries) == set(SCHEMA)
    for name, entry in helion.entries.items():
        assert entry.unit == SCHEMA[name].unit
        assert entry.source
    # values the paper leaves unstated say so, with a reason
    for name in ("alpha_st", "lambda_vf"):
        assert helion.entries[name].source == "unstated"
        assert len(helion.entries[name].note) > 20
    assert helion["alpha_st"] == pytest.approx(0.349066, abs=1e-6)
    assert helion["m"] == 9.75 and helion["Omega_mr"] == 193.73


def _mutated(tmp_path, mutate) -> str:
    doc = _doc()
    mutate(doc)
    lines = ["[parameters]"]
    for k, e in doc["parameters"].items():
        fields = ", ".join(f"{f} = {v!r}".replace("'", '"') for f, v in e.items() if f != "limits")
        lines.append(f"{k} = {{ {fields} }}")
    return str(_write(tmp_path, "\n".join(lines) + "\n"))


@pytest.mark.parametrize(
    ("mutate", "message"),
    [
        (lambda d: d["parameters"].pop("J_yy"), "missing parameter 'J_yy'"),
        (lambda d: d["parameters"].update(J_qq={"value": 1.0, "unit": "kg*m^2", "source": "x"}),
         "unknown parameter 'J_qq'"),
        (lambda d: d["parameters"]["m"].update(value=-9.75), "'m' = -9.75 kg is physically impossible"),
        (lambda d: d["parameters"]["R_mr"].update(value=0.0), "'R_mr' = 0.0 m is physically impossible"),
        (lambda d: d["parameters"]["R_mr"].update(unit="cm"), "'R_mr' has unit 'cm', expected 'm'"),
        (lambda d: d["parameters"]["rho"].update(value="dense"), "'rho' value must be a number"),
        (lambda d: d["parameters"]["g"].pop("unit"), "'g' lacks its 'unit'"),
        (lambda d: d["parameters"]["b_mr"].update(value=2.5), "'b_mr' must be a whole number"),
        (lambda d: d["parameters"]["R_sb_in"].update(value=0.4), "'R_sb_out' must be larger than 'R_sb_in'"),
    ],
)  # fmt: skip
def test_bad_vehicle_file_names_the_key(tmp_path, mutate, message):
    path = _mutated(tmp_path, mutate)
    with pytest.raises(VehicleError) as err:
        load_vehicle(path)
    assert message in str(err.value)


def test_unreadable_files(tmp_path):
    with pytest.raises(VehicleError, match="no such vehicle file"):
        load_vehicle(tmp_path / "absent.toml")
    with pytest.raises(VehicleError, match="not valid TOML"):
        load_vehicle(_write(tmp_path, "[parameters\nm = 1"))
    with pytest.raises(VehicleError, match=r"missing \[parameters\] table"):
        load_vehicle(_write(tmp_path, "format = 1\n"))
    with pytest.raises(VehicleError, match="unknown top-level key"):
        vehicle_from_dict({"parameters": {}, "rotor": 1})


def test_limits_are_checked(tmp_path):
    doc = _doc()
    doc["parameters"]["m"]["limits"] = [10.0, 12.0]
    with pytest.raises(VehicleError, match=r"'m' = 9\.75 lies outside its limits"):
        vehicle_from_dict(doc)


def test_with_values_recomputes_derived(helion):
    heavier = helion.with_values(C_la_mr=2 * helion["C_la_mr"])
    assert heavier["gamma_mr"] == pytest.approx(2 * helion["gamma_mr"])
    assert heavier["tau_mr"] == pytest.approx(helion["tau_mr"] / 2)
    assert helion["C_la_mr"] == 5.52  # the original is unchanged
    with pytest.raises(VehicleError, match="physically impossible"):
        helion.with_values(m=0.0)


def test_another_helicopter_is_a_file_not_code(tmp_path):
    doc = _doc()
    doc["parameters"]["m"]["value"] = 6.0
    doc["parameters"]["R_mr"]["value"] = 0.6
    v = vehicle_from_dict(doc)
    from heli_sitl.model.trim import trim

    t = trim(v)
    # hover thrust carries the lighter weight plus a downwash download of a few percent
    assert 6.0 * v["g"] < t.outputs["T_mr"] < 1.05 * 6.0 * v["g"]
