"""The ``heli-sitl`` command: sub-commands, each in its own module under ``heli_sitl.commands``.

Every error a user can cause ends in one line on stderr, ``heli-sitl: error: ...``, and a non-zero
exit status; never a traceback. Ctrl-C, at any moment, ends in one line and exit status 130. On a
cold cache a sub-command first compiles the kernels it runs (:data:`COMPILES`,
:mod:`heli_sitl.warmup`), saying so at once; on a warm one that costs nothing.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
from collections.abc import Sequence

# sub-command name -> module in heli_sitl.commands providing ``add_parser`` and ``run``
COMMANDS: dict[str, str] = {
    "diagnose": "diagnose_commands",
    "trim": "model_commands",
    "linearize": "model_commands",
    "hover-model": "model_commands",
    "simulate": "model_commands",
    "identify": "identify_commands",
    "fly": "fly_commands",
    "campaign": "campaign_commands",
    "run": "run_commands",
    "sim": "sim_commands",
    "monitor": "sim_commands",
    "px4-airframe": "px4_commands",
    "warm-up": "warmup_commands",
}

# the compiled parts (heli_sitl.warmup.PARTS) each sub-command runs, built before it on a cold cache
COMPILES: dict[str, tuple[str, ...]] = {
    "diagnose": ("model", "diagnosis"),
    "trim": ("model",),
    "linearize": ("model",),
    "hover-model": ("model",),
    "simulate": ("model",),
    "identify": ("model",),
    "fly": ("sitl", "autopilot"),
    "run": ("sitl", "autopilot"),
    "sim": ("sitl",),
    "px4-airframe": ("model",),
}


# the sub-commands whose process runs in lockstep with another (heli_sitl.sim.process_env)
LOCKSTEP_COMMANDS = frozenset({"sim"})


class CliError(Exception):
    """An error to report as one line, with exit status ``code``."""

    def __init__(self, message: str, code: int = 2) -> None:
        super().__init__(message)
        self.code = code


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # one line, exit 2, no usage dump
        self.exit(2, f"{self.prog}: error: {message}\n")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="heli-sitl",
        description="The HeLion helicopter model, its lockstep MAVLink SITL, and the tools around it.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    sub.required = True
    for name, module in COMMANDS.items():
        mod = importlib.import_module(f"heli_sitl.commands.{module}")
        mod.add_parser(sub, name)
    return parser


def _process_env(argv: Sequence[str]) -> None:
    """The lockstep environment for a sub-command in :data:`LOCKSTEP_COMMANDS` (named first in
    ``argv``), before the sub-command modules import numpy."""
    name = next((a for a in argv if not a.startswith("-")), None)
    if name in LOCKSTEP_COMMANDS:
        from heli_sitl.sim.process_env import lockstep_process

        lockstep_process()


def main(argv: Sequence[str] | None = None) -> int:
    try:
        _process_env(sys.argv[1:] if argv is None else argv)
        parser = build_parser()
        args = parser.parse_args(argv)
        from heli_sitl import warmup

        warmup.PROG = f"heli-sitl {args.command}"
        warmup.ensure(COMPILES.get(args.command, ()), warmup.PROG)
        return int(args.func(args) or 0)
    except CliError as exc:
        print(f"heli-sitl: error: {exc}", file=sys.stderr)
        return exc.code
    except (ValueError, OSError, RuntimeError) as exc:
        # model, vehicle and recording errors carry their own clear message
        if os.environ.get("HELI_SITL_DEBUG"):
            raise
        print(f"heli-sitl: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("heli-sitl: interrupted", file=sys.stderr)
        return 130
