"""The one JIT configuration of the project's compiled kernels (model, effects, SITL, autopilot).

``kernel`` compiles with numba, caches the machine code beside the source (start-up stays fast
after the first run) and uses numpy's floating-point error model (no Python division checks; a
division by zero gives inf or nan, as in numpy). ``parallel_kernel`` is the same with numba's
parallel loops.

A process that compiles says so: each top-level compile (not the kernels it calls, which compile
within it) calls :data:`on_compile` with the kernel's module; by default the first compile of each
module is announced on stderr. The commands build their kernels beforehand (:mod:`heli_sitl.warmup`),
so this is heard only for kernels no part of the warm-up covered.
"""

from __future__ import annotations

import sys
from collections.abc import Callable
from typing import Any

from numba import njit
from numba.core import event

from heli_sitl import warmup

kernel = njit(cache=True, error_model="numpy")
parallel_kernel = njit(cache=True, error_model="numpy", parallel=True)

_announced: set[str] = set()


def announce(module: str) -> None:
    """One line on stderr at the first compile of ``module`` in this process."""
    if module not in _announced:
        _announced.add(module)
        print(
            f"{warmup.PROG}: compiling {module}, first run only: a few seconds", file=sys.stderr, flush=True
        )


on_compile: Callable[[str], None] = announce  # replaceable (the warm-up workers report instead)


class _TopLevelCompiles(event.Listener):
    """numba's compile events; nested ones (a kernel's callees) are part of their caller's."""

    def __init__(self) -> None:
        self.depth = 0

    def on_start(self, ev: Any) -> None:
        self.depth += 1
        if self.depth == 1:
            on_compile(ev.data["dispatcher"].py_func.__module__)

    def on_end(self, ev: Any) -> None:
        self.depth -= 1


event.register("numba:compile", _TopLevelCompiles())
