"""Model sub-commands: ``trim``, ``linearize``, ``hover-model`` and ``simulate``."""

from __future__ import annotations

import argparse
import json
import math
import sys
from typing import Any

import numpy as np


def add_parser(sub: Any, name: str) -> None:
    if name == "trim":
        p = sub.add_parser("trim", help="solve the full-state trim (hover by default)")
        _condition_args(p)
        p.add_argument(
            "--fine-tune",
            action="store_true",
            help="the paper's hover fine-tuning: solve C_la_mr and C_la_tr from the hover inputs",
        )
        p.add_argument("--delta-col", type=float, default=-0.1746, help="hover collective for --fine-tune")
        p.add_argument("--delta-ped", type=float, default=0.0, help="hover rudder for --fine-tune")
        p.set_defaults(func=cmd_trim)
    elif name == "linearize":
        p = sub.add_parser("linearize", help="linearize about a level trim (A, B, eigenvalues, derivatives)")
        _condition_args(p)
        p.add_argument(
            "--recursion-from-trim",
            action="store_true",
            help="start the 10-loop rotor recursions from this condition's own trim inflow "
            "(the paper's wording) instead of the hover values",
        )
        p.set_defaults(func=cmd_linearize)
    elif name == "hover-model":
        p = sub.add_parser("hover-model", help="the reduced hover model of Eq 51: eigenvalues, Eq 56 check")
        p.add_argument("--vehicle", metavar="FILE", help="vehicle TOML (default: bundled HeLion)")
        p.add_argument("--json", action="store_true", help="print JSON")
        p.set_defaults(func=cmd_hover_model)
    elif name == "simulate":
        p = sub.add_parser("simulate", help="run the model open-loop from a trim on a table of inputs")
        p.add_argument(
            "inputs", metavar="INPUTS.csv", help="CSV with time_s,delta_lat,delta_lon,delta_col,delta_ped"
        )
        p.add_argument("--out", metavar="OUT.csv", help="recording to write (default: standard output)")
        p.add_argument("--vehicle", metavar="FILE", help="vehicle TOML (default: bundled HeLion)")
        p.add_argument("--u", type=float, default=0.0, help="start from the level trim at this body u [m/s]")
        p.add_argument("--altitude", type=float, default=50.0, help="start height above ground [m]")
        p.add_argument("--max-step", type=float, default=0.002, help="largest RK4 step [s]")
        p.set_defaults(func=cmd_simulate)
    else:  # pragma: no cover - COMMANDS and this module are edited together
        raise KeyError(name)


def _condition_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--u", type=float, default=0.0, help="body-axis forward speed [m/s]")
    p.add_argument("--v", type=float, default=0.0, help="body-axis lateral speed [m/s]")
    p.add_argument("--climb", type=float, default=0.0, help="climb rate, up positive [m/s]")
    p.add_argument("--vehicle", metavar="FILE", help="vehicle TOML (default: bundled HeLion)")
    p.add_argument("--json", action="store_true", help="print JSON")


def _vehicle(args: argparse.Namespace):
    """The vehicle file's base model. Its ``[[effects]]`` are checked as ``sim`` checks them (an
    unknown or out-of-range entry is refused here too), though these commands use the base model."""
    from heli_sitl.effects import EffectSet
    from heli_sitl.model.params import load_vehicle

    vehicle = load_vehicle(args.vehicle)
    EffectSet.from_vehicle_file(args.vehicle)
    return vehicle


def _check_finite(**values: float) -> None:
    from heli_sitl.cli import CliError

    for name, v in values.items():
        if not math.isfinite(v):
            raise CliError(f"--{name} must be a finite number")


def _print(data: dict[str, Any], as_json: bool) -> None:
    if as_json:
        print(json.dumps(data, indent=2))
        return
    for key, value in data.items():
        if isinstance(value, float):
            print(f"{key:>14s}  {value: .6g}")
        else:
            print(f"{key:>14s}  {value}")


def cmd_trim(args: argparse.Namespace) -> int:
    from heli_sitl.model.trim import fine_tune, trim

    _check_finite(u=args.u, v=args.v, climb=args.climb)
    vehicle = _vehicle(args)
    if args.fine_tune:
        ft = fine_tune(vehicle, delta_col=args.delta_col, delta_ped=args.delta_ped)
        data = {"vehicle": vehicle.name, "delta_col": args.delta_col, "delta_ped": args.delta_ped}
        data.update(ft.values)
        data["residual"] = ft.residual
    else:
        t = trim(vehicle, u=args.u, v=args.v, climb=args.climb)
        data = {"vehicle": vehicle.name}
        data.update(t.as_dict())
    _print(data, args.json)
    return 0


def cmd_linearize(args: argparse.Namespace) -> int:
    from heli_sitl.model.linearize import linearize
    from heli_sitl.model.trim import trim

    _check_finite(u=args.u, v=args.v, climb=args.climb)
    vehicle = _vehicle(args)
    t = trim(vehicle, u=args.u, v=args.v, climb=args.climb)
    if args.recursion_from_trim:
        vehicle = vehicle.with_values(v_i_mr_0=t.outputs["v_i_mr"], v_i_tr_0=t.outputs["v_i_tr"])
        t = trim(vehicle, u=args.u, v=args.v, climb=args.climb)
    lin = linearize(t, vehicle.p)
    ev = lin.eigenvalues
    ev = ev[np.lexsort((ev.imag, ev.real))]
    data = {
        "vehicle": vehicle.name,
        "trim": t.as_dict(),
        "states": list(lin.states),
        "inputs": list(lin.inputs),
        "A": lin.A.tolist(),
        "B": lin.B.tolist(),
        "eigenvalues": [[float(z.real), float(z.imag)] for z in ev],
        "derivatives": lin.derivatives(),
    }
    if args.json:
        print(json.dumps(data, indent=2))
    else:
        d = data["derivatives"]
        print(f"linearized {vehicle.name} at u={args.u} v={args.v} climb={args.climb} m/s")
        for k in ("X_u", "Z_w", "M_q", "L_p", "N_r", "Y_v", "L_b_s", "M_a_s"):
            print(f"{k:>8s}  {d[k]: .5g}")
        print("eigenvalues:")
        for re, im in data["eigenvalues"]:
            print(f"  {re: .4f} {im:+.4f}i")
    return 0


def cmd_hover_model(args: argparse.Namespace) -> int:
    from heli_sitl.model import hover_model as hm

    vehicle = _vehicle(args)
    table5 = hm.from_table5(vehicle)
    predicted = hm.from_vehicle(vehicle)
    L_bs, M_as = hm.spring_derivatives(vehicle)
    data = {
        "vehicle": vehicle.name,
        "table5": {**table5.__dict__, "modes": hm.modes(table5)},
        "from_vehicle": {**predicted.__dict__, "modes": hm.modes(predicted)},
        "eq56": {
            "L_bs_over_M_as": table5.L_bs / table5.M_as,
            "J_yy_over_J_xx": vehicle["J_yy"] / vehicle["J_xx"],
        },
        "eq53": {"L_bs": L_bs, "M_as": M_as},
    }
    if args.json:
        print(json.dumps(data, indent=2))
    else:
        for label in ("table5", "from_vehicle"):
            print(f"{label}: " + ", ".join(f"{m['re']:.2f}{m['im']:+.2f}i" for m in data[label]["modes"]))
        e = data["eq56"]
        print(f"Eq 56: L_bs/M_as = {e['L_bs_over_M_as']:.3f}, J_yy/J_xx = {e['J_yy_over_J_xx']:.3f}")
    return 0


# the most RK4 steps `simulate` takes (a table spanning 1e9 s would take 5e11 steps): 2e7 steps of
# 2 ms are 11 h of flight, a few minutes of computing
SIMULATE_STEPS_MAX = 2e7


def cmd_simulate(args: argparse.Namespace) -> int:
    from heli_sitl import recording
    from heli_sitl.cli import CliError
    from heli_sitl.model import state as S
    from heli_sitl.model.integrate import simulate
    from heli_sitl.model.trim import trim

    _check_finite(u=args.u, altitude=args.altitude, max_step=args.max_step)
    if args.max_step <= 0:
        raise CliError("--max-step must be positive")
    vehicle = _vehicle(args)
    from heli_sitl.logs.csv import read_inputs_csv

    t, U = read_inputs_csv(args.inputs)
    if np.any(np.abs(U) > 1.0):
        raise CliError(f"{args.inputs}: inputs must lie in [-1, 1]")
    steps = float(np.sum(np.maximum(1.0, np.ceil(np.diff(t) / args.max_step - 1e-9))))
    if steps > SIMULATE_STEPS_MAX:
        raise CliError(
            f"{args.inputs}: {t[-1] - t[0]:.6g} s of inputs would take {steps:.3g} integration steps of at"
            f" most {args.max_step} s (the limit is {SIMULATE_STEPS_MAX:.0e}, about 11 hours of flight)"
        )
    tr = trim(vehicle, u=args.u)
    x = tr.x.copy()
    x[S.Z_N] = -args.altitude
    e = S.ext_neutral()
    X = np.empty((len(t), S.N_STATES))
    OUT = np.empty((len(t), S.N_OUT))
    X[0] = x
    # sample k holds input k from t[k] to t[k+1]; each interval is split into steps <= max_step
    for k in range(len(t) - 1):
        h = t[k + 1] - t[k]
        n = max(1, math.ceil(h / args.max_step - 1e-9))
        Xk, Ok = simulate(X[k], U[k : k + 1], vehicle.p, e, h, n)
        X[k + 1] = Xk[1]
        OUT[k] = Ok[0]
    _, O_last = simulate(X[-1], U[-1:], vehicle.p, e, 1e-3, 1)
    OUT[-1] = O_last[0]
    if not np.all(np.isfinite(X)):
        raise CliError(
            "the simulation diverged (non-finite state); the inputs drive the model out of its envelope"
        )
    rec = recording.from_model(t, U, X, OUT[:, [S.O_A_X, S.O_A_Y, S.O_A_Z]])
    if args.out:
        recording.write_csv(rec, args.out)
        print(f"wrote {len(t)} samples to {args.out}", file=sys.stderr)
    else:
        recording.write_csv(rec, sys.stdout)
    return 0
