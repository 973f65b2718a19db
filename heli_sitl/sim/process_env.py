"""The environment of a process that runs in lockstep with another (the SITL, the autopilot).

BLAS single-threaded: the matrices are small (the Dryden filters' discretization), and BLAS worker
threads that wake for them then spin on the CPU the other process needs (the hover mission at
--speed max with the two processes on two CPUs: 27.9x with the threads, 31.0x without, four runs
each). Imports nothing heavy: it must run before numpy is first imported.
"""

from __future__ import annotations

import os

LOCKSTEP_ENV: dict[str, str] = {"OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1"}


def lockstep_process() -> None:
    """Set :data:`LOCKSTEP_ENV` where the user did not set it (call before numpy is imported)."""
    for key, value in LOCKSTEP_ENV.items():
        os.environ.setdefault(key, value)
