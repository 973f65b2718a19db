"""``heli-sitl px4-airframe``: a PX4 SITL airframe script for a vehicle, derived from its model."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any


def add_parser(sub: Any, name: str) -> None:
    p = sub.add_parser(
        name, help="write a PX4 SITL airframe for a vehicle (outputs, swashplate, curves, gains)"
    )
    p.add_argument("--vehicle", metavar="FILE", help="vehicle TOML (default: bundled HeLion)")
    p.add_argument("-o", "--output", metavar="FILE", help="write the script here (default: stdout)")
    p.set_defaults(func=run)


def run(args: Any) -> int:
    from heli_sitl.cli import CliError
    from heli_sitl.model.params import VehicleError, load_vehicle
    from heli_sitl.px4 import airframe

    try:
        vehicle = load_vehicle(args.vehicle)
    except VehicleError as exc:
        raise CliError(str(exc)) from None
    name = Path(args.vehicle).stem if args.vehicle else "HeLion"
    text = airframe.render(airframe.derive(vehicle), name)
    if args.output is None:
        sys.stdout.write(text)
        return 0
    out = Path(args.output)
    if not out.resolve().parent.is_dir():
        raise CliError(f"{out}: the directory does not exist")
    out.write_text(text, encoding="utf-8")
    return 0
