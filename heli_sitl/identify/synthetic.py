"""Synthetic measurements of a known vehicle: what the five steps would measure on it.

For checking the procedure end to end (round trips) and for trying the tool: from a vehicle file, write
a measurements TOML (masses, suspension lines, pendulum periods, deflection tests, pitch curves, gyro
step) with seeded measurement noise, and fly the pirouette and the frequency sweeps in-process
(:mod:`heli_sitl.identify.sweeps`). The blade and paddle are taken as uniform from their root to tip.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from heli_sitl.identify import sweeps
from heli_sitl.identify.measurements import DIRECT_PARAMS
from heli_sitl.model.params import Vehicle
from heli_sitl.model.trim import trim
from heli_sitl.recording import write_csv

DIRECT = DIRECT_PARAMS


def _toml_value(v: object) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, int | float | np.floating):
        return repr(float(v)) if not float(v).is_integer() or isinstance(v, float) else str(int(v))
    if isinstance(v, list | tuple | np.ndarray):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    raise TypeError(type(v))


def _pts(rng: np.random.Generator, x: np.ndarray, y: np.ndarray, noise: float) -> tuple[list, list]:
    return [float(a) for a in x], [float(b) for b in y + noise * rng.standard_normal(y.size)]


def write_measurements(
    vehicle: Vehicle,
    out_dir: str | Path,
    seed: int = 1,
    sweep_duration_s: float = 90.0,
    fin_aspect_ratios: tuple[float, float] = (3.11, 2.52),
    blade_root: float = 0.08,
) -> Path:
    """Write ``steps.toml`` and its recordings into ``out_dir``; returns the TOML path."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    v = vehicle
    rng = np.random.default_rng(seed)
    L: list[str] = [f"# Synthetic measurements of vehicle '{v.name}' (seed {seed})", "format = 1", ""]
    L += [
        "[vehicle]",
        f"name = {_toml_value(v.name + ' (identified)')}",
        f"description = {_toml_value('identified from synthetic measurements of ' + v.name)}",
        "",
    ]
    # step 1
    L.append("[direct]")
    for k in DIRECT:
        L.append(f"{k} = {_toml_value(v[k])}")
    blade_mass = 3 * v["I_beta_mr"] / (v["R_mr"] ** 2 + v["R_mr"] * blade_root + blade_root**2)
    rin, rout = v["R_sb_in"], v["R_sb_out"]
    paddle_mass = 3 * v["I_beta_sb"] / (rout**2 + rout * rin + rin**2)
    L += ["", "[direct.main_rotor_blade]", f"mass = {blade_mass!r}", f"root_radius = {blade_root!r}"]
    L += ["", "[direct.stabilizer_paddle]", f"mass = {paddle_mass!r}", "rod_mass = 0.0", ""]
    # step 2: CG and locations, measurement frame with its origin at the nose datum
    cg = np.array([-0.55, 0.0, -0.18])
    comps = {
        "main_rotor_hub": cg + np.array([0.0, 0.0, -v["H_mr"]]),
        "tail_rotor_hub": cg + np.array([-v["D_tr"], 0.0, -v["H_tr"]]),
        "horizontal_stabilizer": cg + np.array([-v["D_hf"], 0.0, 0.02]),
        "vertical_stabilizer": cg + np.array([-v["D_vf"], 0.0, -v["H_vf"]]),
    }
    L.append("[ground.cg.components]")
    for k, x in comps.items():
        L.append(f"{k} = {_toml_value(np.round(x, 6))}")
    hangs = [comps["main_rotor_hub"], np.array([0.0, 0.0, -0.1]), cg + np.array([0.05, -0.25, -0.12])]
    for p in hangs:
        d = cg - p
        d = d / np.linalg.norm(d) + 0.001 * rng.standard_normal(3)
        L += [
            "",
            "[[ground.cg.suspension]]",
            f"point = {_toml_value(np.round(p, 6))}",
            f"direction = {_toml_value(d)}",
        ]
    # trifilar pendulum
    length, radius = 2.0, 0.30
    L += ["", "[ground.inertia]", f"mass = {v['m']!r}", f"line_length = {length}", f"radius = {radius}"]
    for axis in ("J_xx", "J_yy", "J_zz"):
        T = 2 * math.pi * math.sqrt(v[axis] * length / (v["m"] * v["g"] * radius**2))
        periods = T * (1 + 0.002 * rng.standard_normal(3))
        L.append(f"{axis} = {{ periods = {_toml_value(periods)} }}")
    # airfoil deflection tests
    L += ["", "[ground.linkage]"]
    x = np.array([-0.5, -0.25, 0.25, 0.5])
    for key, ratio in (
        ("A_lon", v["A_lon"]),
        ("C_lon", v["C_lon"]),
        ("B_lat", v["B_lat"]),
        ("D_lat", v["D_lat"]),
    ):
        xi, yi = _pts(rng, x, ratio * x, 0.001)
        L.append(f"{key} = {{ input = {_toml_value(xi)}, deflection = {_toml_value(yi)} }}")
    cs = np.array([-0.1, -0.05, 0.05, 0.1])
    for key in ("K_sb_lon", "K_sb_lat"):
        xi, yi = _pts(rng, cs, v["K_sb"] * cs, 0.0005)
        L.append(f"{key} = {{ input = {_toml_value(xi)}, deflection = {_toml_value(yi)} }}")
    # pitch curves
    dcol = np.linspace(-0.6, 0.6, 7)
    xi, yi = _pts(rng, dcol, v["K_col"] * dcol + v["theta_col_0"], 0.002)
    L += ["", "[ground.collective_pitch]", f"delta_col = {_toml_value(xi)}", f"theta_col = {_toml_value(yi)}"]
    dped = np.linspace(-0.3, 0.3, 7)
    xi, yi = _pts(rng, dped, v["K_ped"] * dped + v["theta_ped_0"], 0.002)
    L += ["", "[ground.tail_pitch]", f"delta_ped_bar = {_toml_value(xi)}", f"theta_ped = {_toml_value(yi)}"]
    # yaw gyro step on the ground (r = 0)
    t = np.arange(0.0, 2.0, 0.02)
    step, t0 = 0.2, 0.5
    kp, ki = v["K_P"] * v["K_a"], v["K_I"] * v["K_a"]
    y = np.where(t >= t0, kp * step + ki * step * (t - t0), 0.0) + 0.002 * rng.standard_normal(t.size)
    L += [
        "",
        "[ground.yaw_gyro_step]",
        f"step = {step}",
        f"step_time = {t0}",
        f"time = {_toml_value(np.round(t, 6))}",
        f"delta_ped_bar = {_toml_value(y)}",
    ]
    # step 3: fin triangles from their areas and aspect ratios
    L += ["", "[wind_tunnel]", "fin_airspeed = 24.0", "correct_aspect_ratio = false"]
    for fin, S, ar in (
        ("horizontal_stabilizer", v["S_hf"], fin_aspect_ratios[0]),
        ("vertical_stabilizer", v["S_vf"], fin_aspect_ratios[1]),
    ):
        b = math.sqrt(ar * S)
        L.append(f'{fin} = {{ base = {b!r}, height = {2 * S / b!r}, shape = "flat plate" }}')
    # step 4 recordings
    seeds = int(rng.integers(1, 2**31))
    pir = sweeps.fly(v, sweeps.pirouette_plan(seed=seeds))
    write_csv(pir, out / "pirouette.csv")
    names = []
    for j, ch in enumerate(("delta_lat", "delta_lon")):
        rec = sweeps.fly(v, sweeps.sweep_plan(ch, duration_s=sweep_duration_s, seed=seeds + j + 1))
        name = f"sweep_{ch.split('_')[1]}.csv"
        write_csv(rec, out / name)
        names.append(name)
    L += ["", "[flight]", 'pirouette = "pirouette.csv"', f"sweeps = {_toml_value(names)}"]
    # step 5: the hover inputs the pilot reads off the trimmed helicopter
    tr = trim(v)
    L += [
        "",
        "[fine_tuning]",
        f"delta_col = {float(tr.u[2])!r}",
        f"delta_ped = {tr.outputs['delta_ped_bar']!r}",
    ]
    L += ["", "[assumed]", f"alpha_st = {v['alpha_st']!r}", f"lambda_vf = {v['lambda_vf']!r}", ""]
    path = out / "steps.toml"
    path.write_text("\n".join(L), encoding="utf-8")
    return path
