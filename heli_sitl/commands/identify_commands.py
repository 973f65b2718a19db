"""The ``identify`` sub-command: the paper's five-step parameter determination.

``heli-sitl identify --sweep LOG [LOG ...]`` runs step 4's frequency-domain identification
alone; ``heli-sitl identify STEPS.toml`` runs all five steps and writes the vehicle file.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import Any


def add_parser(sub: Any, name: str) -> None:
    p = sub.add_parser(
        name,
        help="determine a helicopter's parameters (five steps) or identify the Eq 51 hover model from sweeps",
        description="Five-step parameter determination: STEPS.toml gives all five steps; --sweep gives "
        "step 4's frequency-domain identification of the coupled rotor-fuselage hover model alone.",
    )
    p.add_argument("steps", nargs="?", metavar="STEPS.toml", help="measurements file of the five steps")
    p.add_argument(
        "--sweep",
        nargs="+",
        metavar="LOG",
        help="hover frequency-sweep recording(s): .csv, .ulg, .bin, .log, .px4log or .tlog",
    )
    p.add_argument(
        "--vehicle",
        metavar="FILE",
        help="with --sweep: vehicle TOML giving the linkage ratios (default: bundled HeLion)",
    )
    p.add_argument("--out", metavar="VEHICLE.toml", help="write the identified vehicle file here")
    p.add_argument("--report", metavar="DIR", help="write Bode plots with coherence and the tables here")
    p.add_argument("--coherence-min", type=float, default=0.6, help="coherence threshold (default 0.6)")
    p.add_argument(
        "--delay",
        type=float,
        default=None,
        metavar="S",
        help="fixed equivalent input delay of the model [s] (default 0, or the STEPS file's)",
    )
    p.add_argument("--json", action="store_true", help="print JSON")
    from heli_sitl.commands.diagnose_commands import add_log_options

    add_log_options(p)
    p.set_defaults(func=cmd_identify)


def _clean(x: Any) -> Any:
    if isinstance(x, dict):
        return {k: _clean(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_clean(v) for v in x]
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x


def cmd_identify(args: argparse.Namespace) -> int:
    from heli_sitl.cli import CliError
    from heli_sitl.identify import flight, pipeline, report

    if bool(args.steps) == bool(args.sweep):
        raise CliError("give either STEPS.toml (all five steps) or --sweep REC.csv ... (step 4 alone)")
    if not 0.0 < args.coherence_min < 1.0:
        raise CliError("--coherence-min must be between 0 and 1")
    if args.delay is not None and not (math.isfinite(args.delay) and 0 <= args.delay < 1.0):
        raise CliError("--delay must be a number of seconds in [0, 1)")
    if args.sweep:
        from heli_sitl.commands.diagnose_commands import read_flight
        from heli_sitl.model.params import load_vehicle

        v = load_vehicle(args.vehicle)
        recs = [read_flight([p], args, v) for p in args.sweep]
        link = flight.Linkage(v["A_lon"], v["B_lat"], v["C_lon"], v["D_lat"], v["K_sb"])
        fit = flight.identify_hover(
            recs,
            link,
            tau_e0=v["tau_mr"] + v["tau_sb"],
            coherence_min=args.coherence_min,
            delay_s=args.delay or 0.0,
        )
        data = fit.as_dict()
        data["checks"] = {
            "eq56": flight.inertia_check(fit, v["J_xx"], v["J_yy"]),
            "K_beta": flight.spring_constant(fit, v["m"], v["g"], v["H_mr"], v["J_xx"], v["J_yy"]),
        }
        if args.report:
            report.write_report(
                Path(args.report), fit, title=f"Hover identification ({', '.join(args.sweep)})"
            )
        if args.out:
            raise CliError("--out needs STEPS.toml (a vehicle file needs all five steps)")
        _emit(data, args.json, fit)
        return 0
    res = pipeline.run(args.steps, delay_s=args.delay)
    if args.out:
        Path(args.out).write_text(pipeline.vehicle_toml(res), encoding="utf-8")
    if args.report:
        report.write_report(
            Path(args.report), res.hover_fit, result=res, title=f"Parameter determination: {res.name}"
        )
    data = res.as_dict()
    if args.out:
        data["vehicle_file"] = str(args.out)
    _emit(data, args.json, res.hover_fit, res)
    return 0


def _emit(data: dict[str, Any], as_json: bool, fit: Any, res: Any = None) -> None:
    if as_json:
        print(json.dumps(_clean(data), indent=2))
        return
    out = sys.stdout
    if res is not None:
        out.write(f"{res.name}: {len(res.params)} parameters\n")
        for k, d in res.params.items():
            out.write(f"  {k:12s} {d.value:12.6g}   step {d.step}: {d.method}\n")
    out.write("Eq 51 hover model (frequency-domain identification)\n")
    for k, p in data["parameters"].items() if res is None else data["frequency_domain"]["parameters"].items():
        out.write(
            f"  {k:7s} {p['value']:10.4f} {p['unit']:6s} CR {p['cr_bound_percent']:6.2f} %  "
            f"insensitivity {p['insensitivity_percent']:6.2f} %\n"
        )
    out.write(f"  J_ave {fit.J_ave:.1f}\n")
    for m in fit.modes[::2]:
        out.write(
            f"  eigenvalue {m['re']:.2f} +- {abs(m['im']):.2f}i "
            f"(zeta {m['zeta']:.3f}, wn {m['wn']:.2f} rad/s)\n"
        )
    checks = data.get("checks", {})
    if "eq56" in checks:
        c = checks["eq56"]
        out.write(
            f"  Eq 56: L_bs/M_as {c['L_bs_over_M_as']:.3f}, J_yy/J_xx {c['J_yy_over_J_xx']:.3f} "
            f"({c['difference_percent']:+.2f} %)\n"
        )
    if "K_beta" in checks:
        k = checks["K_beta"]
        out.write(
            f"  K_beta (Eq 53): {k['K_beta']:.2f} N*m "
            f"(roll {k['from_roll']:.2f}, pitch {k['from_pitch']:.2f})\n"
        )
    for w in fit.warnings:
        out.write(f"  warning: {w}\n")
