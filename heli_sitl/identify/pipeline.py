"""The five-step parameter determination, from a measurements TOML to a vehicle file.

The measurements TOML (``STEPS.toml``, see docs/identify.md for every key) has the tables
``[direct]`` (step 1), ``[ground]`` (step 2), ``[wind_tunnel]`` (step 3), ``[flight]`` (step 4),
``[fine_tuning]`` (step 5) and ``[assumed]`` (values the procedure does not determine). Recording paths
are relative to the TOML file. :func:`run` returns every parameter with its step, method and
statistics; :func:`vehicle_toml` renders them in the vehicle-file format of
``heli_sitl/vehicles/helion.toml`` (loadable by ``load_vehicle``).
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from heli_sitl.identify import airfoils, finetune, flight, measurements
from heli_sitl.identify.measurements import MeasurementError
from heli_sitl.logs import read as read_log
from heli_sitl.model.flapping import lock_number_mr, lock_number_sb, tau_mr_of, tau_sb_of
from heli_sitl.model.params import SCHEMA, Vehicle, vehicle_from_dict

AIRFOIL_PARAMS = {
    "main_rotor_blade": "C_la_mr",
    "tail_rotor_blade": "C_la_tr",
    "stabilizer_bar": "C_la_sb",
    "horizontal_stabilizer": "C_la_hf",
    "vertical_stabilizer": "C_la_vf",
}
DEFAULT_SHAPES = {
    "main_rotor_blade": "NACA 0012",
    "tail_rotor_blade": "NACA 0012",
    "stabilizer_bar": "NACA 0012",
    "horizontal_stabilizer": "flat plate",
    "vertical_stabilizer": "flat plate",
}


@dataclass
class Determined:
    """One parameter as determined: value, step (1-5 or 0 for assumed), method and statistics."""

    value: float
    step: int
    method: str
    stats: dict[str, float] = field(default_factory=dict)
    note: str = ""


@dataclass
class Result:
    name: str
    description: str
    params: dict[str, Determined]
    table4: dict[str, airfoils.Airfoil]
    hover_fit: flight.HoverFit
    checks: dict[str, Any]
    fine_tune: finetune.FineTuneResult
    vehicle: Vehicle

    def as_dict(self) -> dict[str, Any]:
        return {
            "vehicle": self.name,
            "parameters": {
                k: {"value": d.value, "unit": SCHEMA[k].unit, "step": d.step, "method": d.method, **d.stats}
                for k, d in self.params.items()
            },
            "table4": {
                k: {
                    "reynolds": a.reynolds,
                    "aspect_ratio": a.aspect_ratio,
                    "C_la": a.C_la,
                    "C_D0": a.C_D0,
                    "dataset": a.dataset,
                }
                for k, a in self.table4.items()
            },
            "frequency_domain": self.hover_fit.as_dict(),
            "checks": self.checks,
            "hover_balance": {**self.fine_tune.trim, "residual": self.fine_tune.residual},
        }


def _get(d: dict, key: str, where: str) -> Any:
    if not isinstance(d, dict) or key not in d:
        raise MeasurementError(f"{where}: missing '{key}'")
    return d[key]


def _num(d: dict, key: str, where: str) -> float:
    v = _get(d, key, where)
    if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
        raise MeasurementError(f"{where}.{key}: must be a finite number, got {v!r}")
    return float(v)


def load_steps(path: str | Path) -> tuple[dict[str, Any], Path]:
    """Parse a measurements TOML; returns (document, directory for relative paths)."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise MeasurementError(f"{p}: no such measurements file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise MeasurementError(f"{p}: cannot read ({exc})") from None
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise MeasurementError(f"{p}: not valid TOML ({exc})") from None
    for section in ("direct", "ground", "wind_tunnel", "flight", "fine_tuning"):
        if section not in doc:
            raise MeasurementError(f"{p}: missing [{section}] table (step data)")
    _check_keys(doc, p)
    return doc, p.parent


_DIRECT_KEYS = {*measurements.DIRECT_PARAMS, "main_rotor_blade", "stabilizer_paddle"}
_KNOWN = {
    "": {"format", "vehicle", "direct", "ground", "wind_tunnel", "flight", "fine_tuning", "assumed"},
    "direct": _DIRECT_KEYS,
    "ground": {"cg", "inertia", "linkage", "collective_pitch", "tail_pitch", "yaw_gyro_step"},
    "wind_tunnel": {"fin_airspeed", "mu", "correct_aspect_ratio", *AIRFOIL_PARAMS},
    "flight": {"pirouette", "sweeps", "coherence_min", "omega_range", "windows_s", "input_delay_s"},
    "fine_tuning": {"delta_col", "delta_ped"},
    "assumed": {"alpha_st", "lambda_vf"},
}


def _check_keys(doc: dict[str, Any], path: Path) -> None:
    """Unknown keys are typos more often than not: name the first one."""
    for section, known in _KNOWN.items():
        table = doc if section == "" else doc.get(section, {})
        if not isinstance(table, dict):
            raise MeasurementError(f"{path}: [{section}] must be a table")
        extra = sorted(set(table) - known)
        if extra:
            where = f"[{section}]" if section else "top level"
            raise MeasurementError(f"{path}: unknown key '{extra[0]}' in {where} (known: {sorted(known)})")


def step1(doc: dict[str, Any]) -> dict[str, Determined]:
    """Direct measurement: Table 2, with the blade and paddle inertias from their masses."""
    d = doc["direct"]
    out: dict[str, Determined] = {}
    for k in measurements.DIRECT_PARAMS:
        out[k] = Determined(_num(d, k, "direct"), 1, "direct measurement")
    blade = _get(d, "main_rotor_blade", "direct")
    I_mr = measurements.blade_inertia(
        _num(blade, "mass", "direct.main_rotor_blade"),
        float(blade.get("root_radius", 0.0)),
        out["R_mr"].value,
    )
    out["I_beta_mr"] = Determined(I_mr, 1, "uniform blade from its mass, root to tip")
    pad = _get(d, "stabilizer_paddle", "direct")
    I_sb = measurements.paddle_inertia(
        _num(pad, "mass", "direct.stabilizer_paddle"),
        out["R_sb_in"].value,
        out["R_sb_out"].value,
        float(pad.get("rod_mass", 0.0)),
    )
    out["I_beta_sb"] = Determined(I_sb, 1, "uniform paddle (and rod half) from its mass")
    return out


def step2(doc: dict[str, Any], m: float, g: float) -> dict[str, Determined]:
    """Ground tests: CG and locations (A), trifilar inertias (B), linkage (C), pitch curves and gyro (D)."""
    gr = doc["ground"]
    out: dict[str, Determined] = {}
    cgd = _get(gr, "cg", "ground")
    lines = _get(cgd, "suspension", "ground.cg")
    cg = measurements.cg_from_suspension(
        [_get(s, "point", "ground.cg.suspension") for s in lines],
        [_get(s, "direction", "ground.cg.suspension") for s in lines],
    )
    comps = _get(cgd, "components", "ground.cg")
    for k, val in measurements.locations(cg.position, comps).items():
        out[k] = Determined(val, 2, "CG from suspension lines", {"residual_m": cg.residual, "n": cg.n})
    inert = _get(gr, "inertia", "ground")
    mass = float(inert.get("mass", m))
    for axis in ("J_xx", "J_yy", "J_zz"):
        spec = _get(inert, axis, "ground.inertia")
        where = f"ground.inertia.{axis}"
        fit = measurements.trifilar_fit(
            mass,
            g,
            float(spec.get("radius", inert.get("radius", math.nan))),
            float(spec.get("line_length", inert.get("line_length", math.nan))),
            _get(spec, "periods", where),
            float(inert.get("rig_mass", 0.0)),
            inert.get("rig_period"),
        )
        out[axis] = Determined(
            fit.value, 2, "trifilar pendulum", {"residual_kg_m2": fit.residual, "n": fit.n}
        )
    link = _get(gr, "linkage", "ground")
    for k in ("A_lon", "B_lat", "C_lon", "D_lat"):
        t = _get(link, k, "ground.linkage")
        f = measurements.ratio_fit(f"ground.linkage.{k}", _get(t, "input", k), _get(t, "deflection", k))
        out[k] = Determined(f.value, 2, "airfoil deflection test", {"residual_rad": f.residual, "n": f.n})
    ks = []
    for k in ("K_sb_lon", "K_sb_lat"):
        if k in link:
            t = link[k]
            ks.append(
                measurements.ratio_fit(f"ground.linkage.{k}", _get(t, "input", k), _get(t, "deflection", k))
            )
    if not ks:
        raise MeasurementError(
            "ground.linkage: missing 'K_sb_lon' or 'K_sb_lat' (stabilizer-bar deflection test)"
        )
    K_sb = sum(f.value for f in ks) / len(ks)
    out["K_sb"] = Determined(
        K_sb,
        2,
        "airfoil deflection test (mean of directions)",
        {
            "residual_rad": max(f.residual for f in ks),
            "spread": max(f.value for f in ks) - min(f.value for f in ks),
        },
    )
    col = _get(gr, "collective_pitch", "ground")
    s, o = measurements.line_fit(
        "ground.collective_pitch",
        _get(col, "delta_col", "ground.collective_pitch"),
        _get(col, "theta_col", "ground.collective_pitch"),
    )
    out["K_col"] = Determined(
        s.value, 2, "collective pitch curve, least squares", {"residual_rad": s.residual, "n": s.n}
    )
    out["theta_col_0"] = Determined(
        o.value, 2, "collective pitch curve, least squares", {"residual_rad": o.residual, "n": o.n}
    )
    tail = _get(gr, "tail_pitch", "ground")
    s, o = measurements.line_fit(
        "ground.tail_pitch",
        _get(tail, "delta_ped_bar", "ground.tail_pitch"),
        _get(tail, "theta_ped", "ground.tail_pitch"),
    )
    out["K_ped"] = Determined(
        s.value, 2, "tail pitch curve, least squares", {"residual_rad": s.residual, "n": s.n}
    )
    out["theta_ped_0"] = Determined(
        o.value, 2, "tail pitch curve, least squares", {"residual_rad": o.residual, "n": o.n}
    )
    gy = _get(gr, "yaw_gyro_step", "ground")
    kp, ki = measurements.gyro_step_fit(
        _get(gy, "time", "ground.yaw_gyro_step"),
        _get(gy, "delta_ped_bar", "ground.yaw_gyro_step"),
        _num(gy, "step", "ground.yaw_gyro_step"),
        _num(gy, "step_time", "ground.yaw_gyro_step"),
    )
    out["_KP_Ka"] = Determined(
        kp.value, 2, "yaw gyro step response, least squares", {"residual_rad": kp.residual, "n": kp.n}
    )
    out["_KI_Ka"] = Determined(
        ki.value, 2, "yaw gyro step response, least squares", {"residual_rad": ki.residual, "n": ki.n}
    )
    return out


def step3(
    doc: dict[str, Any], v: dict[str, float]
) -> tuple[dict[str, Determined], dict[str, airfoils.Airfoil]]:
    """Wind-tunnel estimates: Table 4 and the lift slopes (temporary for the rotors) and C_D0."""
    wt = doc["wind_tunnel"]
    fins, shapes = {}, dict(DEFAULT_SHAPES)
    for fin in ("horizontal_stabilizer", "vertical_stabilizer"):
        f = _get(wt, fin, "wind_tunnel")
        fins[fin] = {
            "base": _num(f, "base", f"wind_tunnel.{fin}"),
            "height": _num(f, "height", f"wind_tunnel.{fin}"),
        }
        if "shape" in f:
            shapes[fin] = str(f["shape"])
    for k in ("main_rotor_blade", "tail_rotor_blade", "stabilizer_bar"):
        if isinstance(wt.get(k), dict) and "shape" in wt[k]:
            shapes[k] = str(wt[k]["shape"])
    t4 = airfoils.table4(
        v,
        fins,
        _num(wt, "fin_airspeed", "wind_tunnel"),
        shapes,
        float(wt.get("mu", airfoils.MU_AIR)),
        bool(wt.get("correct_aspect_ratio", False)),
    )
    out = {}
    for name, par in AIRFOIL_PARAMS.items():
        a = t4[name]
        out[par] = Determined(
            a.C_la,
            3,
            f"wind-tunnel data '{a.dataset}'",
            {"reynolds": a.reynolds, "aspect_ratio": a.aspect_ratio},
            note=a.source,
        )
    mr = t4["main_rotor_blade"]
    if mr.C_D0 is None:
        raise MeasurementError(f"wind tunnel: data set '{mr.dataset}' has no C_D0 for the main rotor blade")
    out["C_D0"] = Determined(mr.C_D0, 3, f"wind-tunnel data '{mr.dataset}'", note=mr.source)
    return out, t4


def _entries(params: dict[str, Determined]) -> dict[str, dict[str, Any]]:
    return {
        k: {"value": d.value, "unit": SCHEMA[k].unit, "source": f"step {d.step}: {d.method}"}
        for k, d in params.items()
        if k in SCHEMA
    }


def run(path: str | Path, delay_s: float | None = None) -> Result:
    """All five steps on a measurements TOML."""
    doc, base = load_steps(path)
    meta = doc.get("vehicle", {})
    P = step1(doc)
    m, g = P["m"].value, P["g"].value
    P.update(step2(doc, m, g))
    vals = {k: d.value for k, d in P.items()}
    s3, t4 = step3(doc, vals)
    P.update(s3)
    # step 4: pirouette, then the frequency-domain identification
    fl_doc = doc["flight"]
    pir = read_log(base / str(_get(fl_doc, "pirouette", "flight")))
    ka = flight.pirouette_gain(pir)
    P["K_a"] = Determined(ka.value, 4, "pirouette, r / delta_ped", {"residual_rad_s": ka.residual, "n": ka.n})
    kpka, kika = P.pop("_KP_Ka"), P.pop("_KI_Ka")
    P["K_P"] = Determined(
        kpka.value / ka.value, 4, "K_P K_a (gyro step) / K_a (pirouette)", {"K_P_K_a": kpka.value}
    )
    P["K_I"] = Determined(
        kika.value / ka.value, 4, "K_I K_a (gyro step) / K_a (pirouette)", {"K_I_K_a": kika.value}
    )
    sweeps_files = _get(fl_doc, "sweeps", "flight")
    if isinstance(sweeps_files, str):
        sweeps_files = [sweeps_files]
    recs = [read_log(base / str(f)) for f in sweeps_files]
    link = flight.Linkage(
        P["A_lon"].value, P["B_lat"].value, P["C_lon"].value, P["D_lat"].value, P["K_sb"].value
    )
    # the wind-tunnel estimate of tau_mr + tau_sb (Eqs 40, 43) starts the fit and is checked after it
    v = {k: d.value for k, d in P.items()}
    tau_mr0 = tau_mr_of(
        lock_number_mr(v["rho"], v["c_mr"], v["C_la_mr"], v["R_mr"], v["I_beta_mr"]),
        v["Omega_mr"],
        v["e_mr"],
        v["R_mr"],
    )
    tau_sb0 = tau_sb_of(
        lock_number_sb(v["rho"], v["c_sb"], v["C_la_sb"], v["R_sb_out"], v["R_sb_in"], v["I_beta_sb"]),
        v["Omega_mr"],
    )
    omega_range = fl_doc.get("omega_range")
    fit = flight.identify_hover(
        recs,
        link,
        tau_e0=tau_mr0 + tau_sb0,
        coherence_min=float(fl_doc.get("coherence_min", 0.6)),
        omega_range=tuple(omega_range) if omega_range else None,
        windows_s=tuple(fl_doc.get("windows_s", flight.DEFAULT_WINDOWS_S)),
        delay_s=float(fl_doc.get("input_delay_s", 0.0)) if delay_s is None else delay_s,
    )
    checks: dict[str, Any] = {
        "eq56": flight.inertia_check(fit, v["J_xx"], v["J_yy"]),
        "wind_tunnel_tau_e": {"tau_mr_plus_tau_sb": tau_mr0 + tau_sb0, "identified": fit.values["tau_e"]},
    }
    kb = flight.spring_constant(fit, m, g, v["H_mr"], v["J_xx"], v["J_yy"])
    checks["K_beta"] = kb
    if kb["K_beta"] < 0:
        raise MeasurementError(
            f"K_beta from Eq 53 is negative ({kb['K_beta']:.1f} N*m): the identified spring derivatives are "
            "smaller than m g H_mr / J; check H_mr and the inertias"
        )
    P["K_beta"] = Determined(
        kb["K_beta"],
        4,
        "Eq 53, mean of roll and pitch",
        {"from_roll": kb["from_roll"], "from_pitch": kb["from_pitch"]},
    )
    # step 5: fine-tuning on the vehicle of steps 1-4
    assumed = doc.get("assumed", {})
    P["alpha_st"] = Determined(
        float(assumed.get("alpha_st", math.radians(20.0))), 0, "assumed (not determined by the five steps)"
    )
    P["lambda_vf"] = Determined(
        float(assumed.get("lambda_vf", 0.0)), 0, "assumed (not determined by the five steps)"
    )
    vi0 = math.sqrt(m * g / (2 * v["rho"] * math.pi * v["R_mr"] ** 2))
    P["v_i_mr_0"] = Determined(vi0, 0, "momentum theory, T = m g")
    P["v_i_tr_0"] = Determined(vi0, 0, "placeholder until the hover balance")
    P["A_bs"] = Determined(0.0, 0, "placeholder")
    P["B_as"] = Determined(0.0, 0, "placeholder")
    prelim = vehicle_from_dict({"parameters": _entries(P)}, where="steps 1-4")
    ftd = doc["fine_tuning"]
    ft = finetune.fine_tuning(
        prelim,
        _num(ftd, "delta_col", "fine_tuning"),
        _num(ftd, "delta_ped", "fine_tuning"),
        fit.values["tau_e"],
        fit.values["A_bs_c"],
        fit.values["B_as_c"],
    )
    res = {"hover_balance_residual": ft.residual}
    P["C_la_mr"] = Determined(ft.values["C_la_mr"], 5, "hover balance", dict(res))
    P["C_la_tr"] = Determined(ft.values["C_la_tr"], 5, "hover balance", dict(res))
    P["C_la_sb"] = Determined(
        ft.values["C_la_sb"],
        5,
        "Eqs 40-41 from tau_sb = tau_e - tau_mr",
        {"tau_mr": ft.values["tau_mr"], "tau_sb": ft.values["tau_sb"]},
    )
    P["A_bs"] = Determined(
        ft.values["A_bs"], 5, "A_bs_c tau_e / tau_mr", {"cr_bound_percent": fit.cr_percent["A_bs_c"]}
    )
    P["B_as"] = Determined(
        ft.values["B_as"], 5, "B_as_c tau_e / tau_mr", {"cr_bound_percent": fit.cr_percent["B_as_c"]}
    )
    P["v_i_mr_0"] = Determined(ft.trim["v_i_mr"], 5, "hover balance (start of the inflow recursion)")
    P["v_i_tr_0"] = Determined(ft.trim["v_i_tr"], 5, "hover balance (start of the inflow recursion)")
    order = {k: i for i, k in enumerate(SCHEMA)}
    P = dict(sorted(P.items(), key=lambda kv: order[kv[0]]))
    name = str(meta.get("name", Path(path).stem))
    desc = str(meta.get("description", "identified by the five-step parameter determination"))
    doc_v = {"format": 1, "vehicle": {"name": name, "description": desc}, "parameters": _entries(P)}
    vehicle = vehicle_from_dict(doc_v, where="identified vehicle")
    return Result(name, desc, P, t4, fit, checks, ft, vehicle)


def _esc(s: str) -> str:
    return s.replace("\\", "\\\\").replace('"', '\\"')


def _fmt(v: float) -> str:
    return repr(float(v))


def vehicle_toml(result: Result) -> str:
    """The identified vehicle in the vehicle-file format (one inline table per parameter)."""
    lines = [
        f"# {result.name}: parameters from the five-step parameter determination (heli-sitl identify).",
        "# source: the step and method that determined each value; step 0: assumed, not determined.",
        "",
        "format = 1",
        "",
        "[vehicle]",
        f'name = "{_esc(result.name)}"',
        f'description = "{_esc(result.description)}"',
        "",
        "[parameters]",
    ]
    step_titles = {
        1: "direct measurement",
        2: "ground tests",
        3: "wind-tunnel estimates",
        4: "flight tests",
        5: "fine-tuning",
        0: "assumed",
    }
    for step in (1, 2, 3, 4, 5, 0):
        items = [(k, d) for k, d in result.params.items() if d.step == step]
        if not items:
            continue
        lines.append(f"# --- step {step}: {step_titles[step]} ---")
        for k, d in items:
            note = f', note = "{_esc(d.note)}"' if d.note else ""
            lines.append(
                f'{k} = {{ value = {_fmt(d.value)}, unit = "{SCHEMA[k].unit}", '
                f'source = "step {d.step}: {_esc(d.method)}"{note} }}'
            )
    return "\n".join(lines) + "\n"
