"""Processes for the tests: a process's children and whether it still runs (from /proc, Linux),
and where a console script of the environment is."""

from __future__ import annotations

import shutil
import sys
from pathlib import Path


def children(pid: int) -> list[int]:
    """The process ids of ``pid``'s children (of all its threads)."""
    out: list[int] = []
    for task in Path(f"/proc/{pid}/task").iterdir():
        out += [int(c) for c in (task / "children").read_text().split()]
    return out


def alive(pid: int) -> bool:
    """Whether ``pid`` exists and is not a zombie."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except FileNotFoundError:
        return False
    return stat.rsplit(")", 1)[1].split()[0] != "Z"


def script(name: str) -> str:
    """The console script ``name`` of the environment running the tests (beside its Python, so that
    a virtual environment need not be activated), else the one on PATH."""
    here = Path(sys.executable).parent / name
    return str(here) if here.exists() else (shutil.which(name) or name)
