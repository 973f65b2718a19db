"""``heli-sitl warm-up``: compile every kernel now, so that no later command waits for it."""

from __future__ import annotations

import sys
from typing import Any

from heli_sitl import warmup


def add_parser(sub: Any, name: str) -> None:
    p = sub.add_parser(
        name, help="compile the model, the SITL, the autopilot and the diagnosis now (first run only)"
    )
    p.add_argument("--jobs", type=int, metavar="N", help="parts compiled at a time (default: one per CPU)")
    p.add_argument("--force", action="store_true", help="load every part again, even when the cache is warm")
    p.set_defaults(func=run)


def run(args: Any) -> int:
    from heli_sitl.cli import CliError

    if args.jobs is not None and args.jobs < 1:
        raise CliError("--jobs must be >= 1")
    built = warmup.built_parts()
    todo = list(warmup.PARTS) if args.force else [n for n in warmup.PARTS if n not in built]
    if not todo:
        print(f"{warmup.PROG}: already compiled", file=sys.stderr)
        return 0
    result = warmup.build(todo, warmup.PROG, jobs=args.jobs, cold=None if args.force else True)
    if len(result["parts"]) < len(todo):
        return 1  # a part failed (said in its line); the commands compile it on first use
    if not result["compiled"]:
        print(f"{warmup.PROG}: already compiled ({result['wall_s']:.1f} s to load)", file=sys.stderr)
    return 0
