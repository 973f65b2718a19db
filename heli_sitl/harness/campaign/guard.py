"""Run one command under a wall-clock limit, taking its whole process group with it.

    python -m heli_sitl.harness.campaign.guard SECONDS PARENT_PID CPUS -- CMD ...

The command runs in a new session (its own process group: the SITL and autopilot that ``heli-sitl
fly`` starts are in it, and a terminal's Ctrl-C does not reach them). At the limit the group gets
SIGTERM, then SIGKILL, and the guard exits with :data:`TIMEOUT_EXIT` after printing
:data:`TIMEOUT_LINE` on stderr. When the process that started the guard dies (a campaign worker
killed mid-run), the kernel sends the guard SIGTERM (``PR_SET_PDEATHSIG``) and the group goes too,
so a lost worker leaves no flight running. ``CPUS`` (``0,2``; ``-`` for any) confines the command
to those CPUs. Otherwise the guard exits with the command's status.
"""

from __future__ import annotations

import ctypes
import os
import signal
import subprocess
import sys
import time

TIMEOUT_EXIT = 124
TIMEOUT_LINE = "campaign guard: time limit reached"
PR_SET_PDEATHSIG = 1


def _kill_group(pgid: int, grace_s: float = 5.0) -> None:
    """SIGTERM to the group, then SIGKILL to whatever is left after ``grace_s``."""
    try:
        os.killpg(pgid, signal.SIGTERM)
    except ProcessLookupError:
        return
    end = time.monotonic() + grace_s
    while time.monotonic() < end:
        try:
            os.killpg(pgid, 0)
        except ProcessLookupError:
            return
        time.sleep(0.05)
    try:
        os.killpg(pgid, signal.SIGKILL)
    except ProcessLookupError:
        pass


def main(argv: list[str]) -> int:
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # a terminal's Ctrl-C is the campaign's to handle
    limit_s, parent, cpus = float(argv[0]), int(argv[1]), argv[2]
    cmd = argv[4:] if argv[3] == "--" else argv[3:]
    if cpus != "-":
        os.sched_setaffinity(0, {int(c) for c in cpus.split(",")})
    try:
        ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGTERM, 0, 0, 0)
    except (OSError, AttributeError):
        pass  # not Linux: a killed worker may leave its run behind
    if os.getppid() != parent:  # the parent died before the death signal was armed
        return 1
    proc = subprocess.Popen(cmd, start_new_session=True)

    def stop(_signum: int, _frame: object) -> None:
        _kill_group(proc.pid, grace_s=2.0)
        os._exit(143)

    signal.signal(signal.SIGTERM, stop)
    try:
        rc = proc.wait(timeout=limit_s)
    except subprocess.TimeoutExpired:
        _kill_group(proc.pid)
        proc.wait()
        print(TIMEOUT_LINE, file=sys.stderr, flush=True)
        return TIMEOUT_EXIT
    try:  # anything the command left behind in its group
        os.killpg(proc.pid, signal.SIGKILL)
    except ProcessLookupError:
        pass
    return rc if rc >= 0 else 128 - rc


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
