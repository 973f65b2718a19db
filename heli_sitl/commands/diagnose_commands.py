"""``heli-sitl diagnose``: locate and explain the mismatch between a recording and the model."""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path
from typing import Any


def add_parser(sub: Any, name: str) -> None:
    p = sub.add_parser(
        name,
        help="find where a recording and the model disagree, name the missing physics, fit it",
        description="Locate the mismatch between a flight recording and the vehicle model, select the "
        "missing physics from the effects catalog (or a parameter refit), fit it and show the held-out "
        "improvement.",
    )
    p.add_argument(
        "recording",
        metavar="REC",
        nargs="+",
        help="a flight log: PX4 .ulg, ArduPilot .bin/.log, PX4 .px4log, the recording .csv, or .tlog "
        "telemetry logs of one flight (e.g. the SITL link's and a ground station's, merged by the "
        "messages' own times)",
    )
    p.add_argument("--vehicle", metavar="FILE", help="vehicle TOML (default: bundled HeLion)")
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    p.add_argument("--report", metavar="DIR", help="write an HTML report with plots into DIR")
    p.add_argument("--write-vehicle", metavar="OUT.toml", help="write the fitted vehicle file")
    p.add_argument(
        "--states",
        choices=("truth", "estimate"),
        default="estimate",
        help="for .tlog input: states from the ground-truth or the estimator messages",
    )
    add_log_options(p)
    p.add_argument("--quiet", action="store_true", help="no progress messages on standard error")
    p.set_defaults(func=cmd_diagnose)


def add_log_options(p: Any) -> None:
    """``--inputs`` and ``--rate``: how a flight log is read (shared with ``identify --sweep``)."""
    p.add_argument(
        "--inputs",
        metavar="FILE|NAME",
        help="input map for .ulg/.bin/.log/.px4log: a TOML file with an [inputs] table, or a shipped "
        "map (px4-helicopter, px4-helicopter-servos, ardupilot-tradheli, ardupilot-tradheli-servos); "
        "default: the vehicle file's [inputs], else the log firmware's shipped map",
    )
    p.add_argument(
        "--rate",
        type=float,
        default=100.0,
        metavar="HZ",
        help="grid rate for .ulg/.bin/.log/.px4log (default 100 Hz)",
    )


def read_flight(paths: list[str], args: Any, vehicle: Any, states: str = "estimate"):
    """The recording of ``paths`` as the command's options say (input map, grid rate)."""
    from heli_sitl import logs

    inputs = args.inputs if args.inputs else getattr(vehicle, "inputs", None)
    return logs.read(paths, inputs=inputs, states=states, rate_hz=args.rate, min_duration_s=10.0)


def cmd_diagnose(args: Any) -> int:
    from heli_sitl.diagnose.run import diagnose, write_vehicle
    from heli_sitl.effects import EffectSet
    from heli_sitl.model.params import load_vehicle

    vehicle = load_vehicle(args.vehicle)
    effects = EffectSet.from_vehicle_file(args.vehicle)
    rec = read_flight(args.recording, args, vehicle, args.states)
    name = " + ".join(Path(q).name for q in args.recording)
    t0 = time.monotonic()

    def progress(msg: str) -> None:
        if not args.quiet:
            print(f"[{time.monotonic() - t0:6.1f} s] {msg}", file=sys.stderr, flush=True)

    diag = diagnose(rec, vehicle, effects, progress=progress)
    result = diag.as_json()
    if args.report:
        from heli_sitl.diagnose.report import write_report

        progress(f"writing the report to {args.report}")
        write_report(diag, args.report, name)
    if args.write_vehicle:
        if diag.described:
            write_vehicle(diag, args.write_vehicle, name)
            progress(f"wrote {args.write_vehicle}")
        else:
            progress(f"{args.write_vehicle} not written: {diag.verdict}")
    print(json.dumps(result, indent=1) if args.json else answer_text(result))
    return 0


def answer_text(result: dict[str, Any]) -> str:
    """The plain answer of a diagnosis' JSON ``result``: the verdict, then one line per finding."""
    out: list[str] = []
    out.append(result["verdict"])
    for m in result["mismatch"]:
        band = m["band_rad_s"]
        band_s = f", band {band[0]:.1f}-{band[1]:.1f} rad/s" if band else ""
        out.append(f"  mismatch: {m['axis']} ({', '.join(m['channels'])}), {m['regime']}{band_s}")
    for e in result["effects"]:
        pars = ", ".join(
            f"{k} = {v:.4g} +- {e['uncertainty'].get(k, float('nan')):.2g}"
            for k, v in e["parameters"].items()
        )
        out.append(f"  {e['name']}: {pars}; held-out error -{100 * e['held_out_improvement']:.0f}%")
    for g in result["evidence"]["parameters_out_of_range"]:
        out.append(
            f"  evidence: {g['parameter']} would be {g['value']:.4g} (the file's {g['file_value']:.4g}): "
            f"{g['why']}"
        )
    if result["evidence"]["replay_worse"]:
        out.append(
            f"  the fitted model's replays are worse in: {', '.join(result['evidence']['replay_worse'])}"
        )
    if result["recorded"]["missing"]:
        out.append(f"  not recorded: {', '.join(result['recorded']['missing'])}")
    for c, frac in result["recorded"]["partial"].items():
        out.append(f"  recorded in part: {c} ({100 * frac:.0f}% of the rows)")
    for nj in result["not_judged"]:
        out.append(f"  cannot judge {nj['candidate']}: {nj['reason']}")
    return "\n".join(out)
