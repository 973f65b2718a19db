"""Vehicle parameters: the schema, the TOML loader and the flat vector the compiled model reads.

The schema (names, SI units, physical bounds) belongs to the model; the values belong to a vehicle
file such as ``heli_sitl/vehicles/helion.toml``. Loading checks every key, unit and bound and raises
:class:`VehicleError` naming the offending key.

The model kernels read parameters from one float64 vector ``p``; the integer index of each name is a
module constant here (``M``, ``R_MR``, ...), so ``p[M]`` is the mass. Derived quantities (Omega_tr,
tau_mr, tau_sb, ...) are computed once when the vector is built and stored behind the base values.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from heli_sitl.model.flapping import lock_number_mr, lock_number_sb, tau_mr_of, tau_sb_of

VEHICLES_DIR = Path(__file__).resolve().parent.parent / "vehicles"
DEFAULT_VEHICLE = VEHICLES_DIR / "helion.toml"

INF = math.inf


class VehicleError(ValueError):
    """A vehicle file that cannot be used; the message names the file and the key."""


@dataclass(frozen=True)
class Spec:
    """Schema entry of one parameter: unit, physical bounds (inclusive unless ``open_low``)."""

    unit: str
    low: float
    high: float
    meaning: str
    open_low: bool = False
    integer: bool = False


# name -> Spec. Order fixes the index in the parameter vector.
SCHEMA: dict[str, Spec] = {
    # Table 2
    "I_beta_mr": Spec("kg*m^2", 0.0, INF, "main rotor blade inertia about the hub", open_low=True),
    "I_beta_sb": Spec("kg*m^2", 0.0, INF, "stabilizer bar inertia about the hub", open_low=True),
    "R_mr": Spec("m", 0.0, INF, "main rotor radius", open_low=True),
    "R_sb_in": Spec("m", 0.0, INF, "stabilizer bar inner radius"),
    "R_sb_out": Spec("m", 0.0, INF, "stabilizer bar outer radius", open_low=True),
    "R_tr": Spec("m", 0.0, INF, "tail rotor radius", open_low=True),
    "S_fx": Spec("m^2", 0.0, INF, "effective longitudinal fuselage drag area"),
    "S_fy": Spec("m^2", 0.0, INF, "effective lateral fuselage drag area"),
    "S_fz": Spec("m^2", 0.0, INF, "effective vertical fuselage drag area"),
    "S_hf": Spec("m^2", 0.0, INF, "horizontal stabilizer area"),
    "S_vf": Spec("m^2", 0.0, INF, "vertical stabilizer area"),
    "b_mr": Spec("1", 1.0, 12.0, "main rotor blade number", integer=True),
    "b_tr": Spec("1", 1.0, 12.0, "tail rotor blade number", integer=True),
    "c_mr": Spec("m", 0.0, INF, "main rotor blade chord", open_low=True),
    "c_sb": Spec("m", 0.0, INF, "stabilizer bar paddle chord", open_low=True),
    "c_tr": Spec("m", 0.0, INF, "tail rotor blade chord", open_low=True),
    "e_mr": Spec("m", 0.0, INF, "effective hinge offset of the main rotor"),
    "g": Spec("m/s^2", 0.0, INF, "local acceleration of gravity", open_low=True),
    "m": Spec("kg", 0.0, INF, "helicopter mass", open_low=True),
    "n_tr": Spec("1", 0.0, INF, "gear ratio of the tail rotor to the main rotor", open_low=True),
    "Omega_mr": Spec("rad/s", 0.0, INF, "main rotor rotating speed", open_low=True),
    "rho": Spec("kg/m^3", 0.0, INF, "air density", open_low=True),
    # Table 3
    "D_hf": Spec("m", -INF, INF, "horizontal stabilizer location behind the CG"),
    "D_tr": Spec("m", 0.0, INF, "tail rotor hub location behind the CG", open_low=True),
    "D_vf": Spec("m", -INF, INF, "vertical stabilizer location behind the CG"),
    "H_mr": Spec("m", -INF, INF, "main rotor hub location above the CG"),
    "H_tr": Spec("m", -INF, INF, "tail rotor hub location above the CG"),
    "H_vf": Spec("m", -INF, INF, "vertical stabilizer location above the CG"),
    "J_xx": Spec("kg*m^2", 0.0, INF, "rolling moment of inertia", open_low=True),
    "J_yy": Spec("kg*m^2", 0.0, INF, "pitching moment of inertia", open_low=True),
    "J_zz": Spec("kg*m^2", 0.0, INF, "yawing moment of inertia", open_low=True),
    "A_lon": Spec("rad", -INF, INF, "linkage gain of theta_cyc_as to delta_lon"),
    "B_lat": Spec("rad", -INF, INF, "linkage gain of theta_cyc_bs to delta_lat"),
    "C_lon": Spec("rad", -INF, INF, "linkage gain of stabilizer bar cyclic to delta_lon"),
    "D_lat": Spec("rad", -INF, INF, "linkage gain of stabilizer bar cyclic to delta_lat"),
    "K_sb": Spec("1", -INF, INF, "ratio of main blade cyclic to stabilizer bar flapping"),
    "K_col": Spec("rad", -INF, INF, "ratio of theta_col to delta_col"),
    "K_ped": Spec("1", -INF, INF, "ratio of theta_ped to the rudder servo deflection"),
    "theta_col_0": Spec("rad", -INF, INF, "offset of theta_col at delta_col = 0"),
    "theta_ped_0": Spec("rad", -INF, INF, "offset of theta_ped at zero servo deflection"),
    # wind tunnel
    "C_D0": Spec("1", 0.0, INF, "drag coefficient of the main rotor blade"),
    "C_la_hf": Spec("1/rad", 0.0, INF, "lift curve slope of the horizontal stabilizer"),
    "C_la_vf": Spec("1/rad", 0.0, INF, "lift curve slope of the vertical stabilizer"),
    # flight test
    "K_beta": Spec("N*m", 0.0, INF, "main rotor spring constant"),
    "K_a": Spec("rad/s", -INF, INF, "ratio of yaw rate to normalized rudder input"),
    "K_P": Spec("s", -INF, INF, "proportional gain of the yaw rate feedback controller"),
    "K_I": Spec("1", -INF, INF, "integral gain of the yaw rate feedback controller"),
    # fine tuning
    "C_la_mr": Spec("1/rad", 0.0, INF, "lift curve slope of the main rotor blade", open_low=True),
    "C_la_tr": Spec("1/rad", 0.0, INF, "lift curve slope of the tail rotor blade", open_low=True),
    "C_la_sb": Spec("1/rad", 0.0, INF, "lift curve slope of the stabilizer bar paddle", open_low=True),
    "A_bs": Spec("1/s", -INF, INF, "flapping coupling of a_s to b_s"),
    "B_as": Spec("1/s", -INF, INF, "flapping coupling of b_s to a_s"),
    # unstated in the paper
    "alpha_st": Spec("rad", 0.0, math.pi / 2, "critical angle of attack of the stabilizers", open_low=True),
    "lambda_vf": Spec("1", 0.0, 1.0, "vertical fin exposure to the tail rotor wake"),
    "v_i_mr_0": Spec("m/s", 0.0, INF, "start value of the main rotor inflow recursion"),
    "v_i_tr_0": Spec("m/s", 0.0, INF, "start value of the tail rotor inflow recursion"),
}

BASE_NAMES: tuple[str, ...] = tuple(SCHEMA)

# Derived quantities stored behind the base values.
DERIVED_NAMES: tuple[str, ...] = (
    "Omega_tr",  # n_tr * Omega_mr
    "gamma_mr",  # Eq 44
    "tau_mr",  # Eq 43
    "gamma_sb",  # Eq 41
    "tau_sb",  # Eq 40
    "tan_alpha_st",
)

NAMES: tuple[str, ...] = BASE_NAMES + DERIVED_NAMES
N_PARAMS = len(NAMES)
INDEX: dict[str, int] = {name: i for i, name in enumerate(NAMES)}

# Index constants for the compiled kernels (upper-case paper symbol).
I_BETA_MR = INDEX["I_beta_mr"]
I_BETA_SB = INDEX["I_beta_sb"]
R_MR = INDEX["R_mr"]
R_SB_IN = INDEX["R_sb_in"]
R_SB_OUT = INDEX["R_sb_out"]
R_TR = INDEX["R_tr"]
S_FX = INDEX["S_fx"]
S_FY = INDEX["S_fy"]
S_FZ = INDEX["S_fz"]
S_HF = INDEX["S_hf"]
S_VF = INDEX["S_vf"]
B_MR = INDEX["b_mr"]
B_TR = INDEX["b_tr"]
C_MR = INDEX["c_mr"]
C_SB = INDEX["c_sb"]
C_TR = INDEX["c_tr"]
E_MR = INDEX["e_mr"]
G = INDEX["g"]
M = INDEX["m"]
N_TR = INDEX["n_tr"]
OMEGA_MR = INDEX["Omega_mr"]
RHO = INDEX["rho"]
D_HF = INDEX["D_hf"]
D_TR = INDEX["D_tr"]
D_VF = INDEX["D_vf"]
H_MR = INDEX["H_mr"]
H_TR = INDEX["H_tr"]
H_VF = INDEX["H_vf"]
J_XX = INDEX["J_xx"]
J_YY = INDEX["J_yy"]
J_ZZ = INDEX["J_zz"]
A_LON = INDEX["A_lon"]
B_LAT = INDEX["B_lat"]
C_LON = INDEX["C_lon"]
D_LAT = INDEX["D_lat"]
K_SB = INDEX["K_sb"]
K_COL = INDEX["K_col"]
K_PED = INDEX["K_ped"]
THETA_COL_0 = INDEX["theta_col_0"]
THETA_PED_0 = INDEX["theta_ped_0"]
C_D0 = INDEX["C_D0"]
C_LA_HF = INDEX["C_la_hf"]
C_LA_VF = INDEX["C_la_vf"]
K_BETA = INDEX["K_beta"]
K_A = INDEX["K_a"]
K_P = INDEX["K_P"]
K_I = INDEX["K_I"]
C_LA_MR = INDEX["C_la_mr"]
C_LA_TR = INDEX["C_la_tr"]
C_LA_SB = INDEX["C_la_sb"]
A_BS = INDEX["A_bs"]
B_AS = INDEX["B_as"]
ALPHA_ST = INDEX["alpha_st"]
LAMBDA_VF = INDEX["lambda_vf"]
V_I_MR_0 = INDEX["v_i_mr_0"]
V_I_TR_0 = INDEX["v_i_tr_0"]
OMEGA_TR = INDEX["Omega_tr"]
GAMMA_MR = INDEX["gamma_mr"]
TAU_MR = INDEX["tau_mr"]
GAMMA_SB = INDEX["gamma_sb"]
TAU_SB = INDEX["tau_sb"]
TAN_ALPHA_ST = INDEX["tan_alpha_st"]


@dataclass(frozen=True)
class Entry:
    """One parameter as the vehicle file gives it."""

    value: float
    unit: str
    source: str
    note: str = ""
    limits: tuple[float, float] | None = None


@dataclass(frozen=True)
class Vehicle:
    """A validated vehicle: its name, its parameter entries and the flat vector ``p``."""

    name: str
    entries: dict[str, Entry]
    p: np.ndarray = field(repr=False)
    path: Path | None = None
    description: str = ""
    inputs: Any = None  # the vehicle file's [inputs] table as a heli_sitl.inputmap.InputMap, if any

    def __getitem__(self, name: str) -> float:
        return float(self.p[INDEX[name]])

    def values(self) -> dict[str, float]:
        """Base parameter values by name."""
        return {k: e.value for k, e in self.entries.items()}

    def with_values(self, **changes: float) -> Vehicle:
        """A copy with some base values replaced (derived quantities recomputed and validated)."""
        entries = dict(self.entries)
        for key, value in changes.items():
            if key not in SCHEMA:
                raise VehicleError(f"unknown parameter '{key}'")
            old = entries[key]
            entries[key] = Entry(float(value), old.unit, old.source, old.note, old.limits)
        for key in changes:
            _check_value(key, entries[key].value, "change")
        return Vehicle(self.name, entries, build_vector(entries), self.path, self.description, self.inputs)


def _check_value(key: str, value: float, where: str) -> None:
    spec = SCHEMA[key]
    if not math.isfinite(value):
        raise VehicleError(f"{where}: parameter '{key}' must be a finite number, got {value}")
    too_low = value <= spec.low if spec.open_low else value < spec.low
    if too_low or value > spec.high:
        bound = f"> {spec.low}" if spec.open_low else f">= {spec.low}"
        raise VehicleError(
            f"{where}: parameter '{key}' = {value} {spec.unit} is physically impossible "
            f"({spec.meaning} must be {bound} and <= {spec.high})"
        )
    if spec.integer and value != int(value):
        raise VehicleError(f"{where}: parameter '{key}' must be a whole number, got {value}")


def build_vector(entries: dict[str, Entry]) -> np.ndarray:
    """The flat parameter vector, base values then derived quantities."""
    p = np.zeros(N_PARAMS)
    for name in BASE_NAMES:
        p[INDEX[name]] = entries[name].value
    v = {name: entries[name].value for name in BASE_NAMES}
    if v["R_sb_out"] <= v["R_sb_in"]:
        raise VehicleError("parameter 'R_sb_out' must be larger than 'R_sb_in'")
    if 8.0 * v["e_mr"] >= 3.0 * v["R_mr"]:
        raise VehicleError("parameter 'e_mr' is too large for 'R_mr' (Eq 43 needs 8 e_mr < 3 R_mr)")
    gamma_mr = lock_number_mr(v["rho"], v["c_mr"], v["C_la_mr"], v["R_mr"], v["I_beta_mr"])
    gamma_sb = lock_number_sb(v["rho"], v["c_sb"], v["C_la_sb"], v["R_sb_out"], v["R_sb_in"], v["I_beta_sb"])
    p[OMEGA_TR] = v["n_tr"] * v["Omega_mr"]
    p[GAMMA_MR] = gamma_mr
    p[TAU_MR] = tau_mr_of(gamma_mr, v["Omega_mr"], v["e_mr"], v["R_mr"])
    p[GAMMA_SB] = gamma_sb
    p[TAU_SB] = tau_sb_of(gamma_sb, v["Omega_mr"])
    p[TAN_ALPHA_ST] = math.tan(v["alpha_st"])
    return p


def _parse_entry(key: str, raw: Any, where: str) -> Entry:
    if not isinstance(raw, dict):
        raise VehicleError(
            f"{where}: parameter '{key}' must be a table such as "
            f'{{ value = 1.0, unit = "{SCHEMA[key].unit}", source = "..." }}'
        )
    allowed = {"value", "unit", "source", "note", "limits"}
    extra = set(raw) - allowed
    if extra:
        raise VehicleError(f"{where}: parameter '{key}' has unknown field(s) {sorted(extra)}")
    for req in ("value", "unit", "source"):
        if req not in raw:
            raise VehicleError(f"{where}: parameter '{key}' lacks its '{req}'")
    value = raw["value"]
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise VehicleError(f"{where}: parameter '{key}' value must be a number, got {value!r}")
    unit = raw["unit"]
    if unit != SCHEMA[key].unit:
        raise VehicleError(
            f"{where}: parameter '{key}' has unit '{unit}', expected '{SCHEMA[key].unit}' (SI)"
        )
    value = float(value)
    _check_value(key, value, where)
    limits = raw.get("limits")
    if limits is not None:
        ok = (
            isinstance(limits, list)
            and len(limits) == 2
            and all(isinstance(x, int | float) and not isinstance(x, bool) for x in limits)
            and limits[0] < limits[1]
        )
        if not ok:
            raise VehicleError(f"{where}: parameter '{key}' limits must be [low, high] with low < high")
        if not limits[0] <= value <= limits[1]:
            raise VehicleError(f"{where}: parameter '{key}' = {value} lies outside its limits {limits}")
        limits = (float(limits[0]), float(limits[1]))
    return Entry(value, unit, str(raw["source"]), str(raw.get("note", "")), limits)


def vehicle_from_dict(data: dict[str, Any], where: str = "vehicle", path: Path | None = None) -> Vehicle:
    """Validate a parsed vehicle document and build its :class:`Vehicle`."""
    top_allowed = {"format", "vehicle", "parameters", "effects", "inputs"}
    extra = set(data) - top_allowed
    if extra:
        raise VehicleError(f"{where}: unknown top-level key(s) {sorted(extra)}")
    if data.get("format", 1) != 1:
        raise VehicleError(f"{where}: unsupported format {data.get('format')!r} (this version reads 1)")
    meta = data.get("vehicle", {})
    if not isinstance(meta, dict):
        raise VehicleError(f"{where}: [vehicle] must be a table")
    params = data.get("parameters")
    if not isinstance(params, dict):
        raise VehicleError(f"{where}: missing [parameters] table")
    unknown = [k for k in params if k not in SCHEMA]
    if unknown:
        raise VehicleError(f"{where}: unknown parameter '{unknown[0]}'")
    missing = [k for k in SCHEMA if k not in params]
    if missing:
        raise VehicleError(f"{where}: missing parameter '{missing[0]}'")
    entries = {k: _parse_entry(k, params[k], where) for k in BASE_NAMES}
    inputs = None
    if "inputs" in data:  # how the logs' commands become the model's inputs (heli_sitl.inputmap)
        from heli_sitl import inputmap

        try:
            inputs = inputmap.from_dict(data["inputs"], "[inputs]")
        except inputmap.InputMapError as exc:
            raise VehicleError(f"{where}: {exc}") from None
    return Vehicle(
        name=str(meta.get("name", "unnamed")),
        entries=entries,
        p=build_vector(entries),
        path=path,
        description=str(meta.get("description", "")),
        inputs=inputs,
    )


def load_vehicle(path: str | Path | None = None) -> Vehicle:
    """Load and validate a vehicle TOML file (default: the bundled HeLion)."""
    path = Path(path) if path is not None else DEFAULT_VEHICLE
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise VehicleError(f"{path}: no such vehicle file") from None
    except OSError as exc:
        raise VehicleError(f"{path}: cannot read vehicle file ({exc.strerror})") from None
    except UnicodeDecodeError:
        raise VehicleError(f"{path}: vehicle file is not UTF-8 text") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise VehicleError(f"{path}: not valid TOML ({exc})") from None
    return vehicle_from_dict(data, where=str(path), path=path)
