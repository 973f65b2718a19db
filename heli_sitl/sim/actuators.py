"""The actuator rules: what a HIL_ACTUATOR_CONTROLS message does to the inputs the vehicle holds.

One implementation, used live by the SITL (per message, from its compiled lockstep step) and
offline on recorded messages (:func:`held_inputs`, on arrays):

- ``controls[0..3]`` are ``delta_lat``, ``delta_lon``, ``delta_col``, ``delta_ped`` (the paper's
  normalized servo inputs). A value beyond +-1 is clamped to +-1 (counted); a non-finite value is
  refused and that channel keeps its last value (counted).
- ``controls[4]`` is the rotor run command: run at >= 0.5, stop below; a non-finite value is refused
  (counted) and the command is unchanged.
- ``mode`` bit 128 (``MAV_MODE_FLAG_SAFETY_ARMED``) is the armed flag; the rotor runs only when
  commanded and armed (:func:`rotor_run`). The servo channels act whether armed or not.

Whether a message answers the pending frame at all (a stale answer) is the lockstep rule
(:mod:`heli_sitl.sim.lockstep`), decided before these rules are applied.
"""

from __future__ import annotations

import numpy as np

from heli_sitl.compiled import kernel
from heli_sitl.mavlink.dialect import ARMED

RUN_THRESHOLD = 0.5

# the command state a message updates: held run command and armed flag; counters of one message
ACTUATOR_STATE = np.dtype([("run_cmd", "?"), ("armed", "?"), ("nonfinite", "i8"), ("clamped", "i8")])


@kernel
def apply_controls(controls: np.ndarray, mode: int, u: np.ndarray, cmd: np.ndarray) -> None:
    """Apply one message's ``controls`` (16) and ``mode`` to the held servo inputs ``u`` (4) and to
    ``cmd`` (an ``ACTUATOR_STATE`` record array of one: run command and armed flag held, and this
    message's counts of non-finite and clamped values)."""
    c = cmd[0]
    nonfinite = 0
    clamped = 0
    for i in range(4):
        v = controls[i]
        if not np.isfinite(v):
            nonfinite += 1
        elif v > 1.0 or v < -1.0:
            clamped += 1
            u[i] = 1.0 if v > 1.0 else -1.0
        else:
            u[i] = v
    v = controls[4]
    if np.isfinite(v):
        c.run_cmd = v >= RUN_THRESHOLD
    else:
        nonfinite += 1
    c.armed = (mode & ARMED) != 0
    c.nonfinite = nonfinite
    c.clamped = clamped


@kernel
def rotor_run(cmd: np.ndarray) -> bool:
    """The rotor runs when commanded and armed."""
    return cmd[0].run_cmd and cmd[0].armed


@kernel
def _held(controls, mode, u0, run0, u, run, armed, nonfinite, clamped) -> None:
    cmd = np.zeros(1, dtype=ACTUATOR_STATE)
    cmd[0].run_cmd = run0
    held = u0.copy()
    for k in range(controls.shape[0]):
        apply_controls(controls[k], mode[k], held, cmd)
        u[k] = held
        run[k] = cmd[0].run_cmd
        armed[k] = cmd[0].armed
        nonfinite[k] = cmd[0].nonfinite
        clamped[k] = cmd[0].clamped


def held_inputs(
    controls: np.ndarray, mode: np.ndarray, u0: np.ndarray | None = None, run0: bool = False
) -> dict[str, np.ndarray]:
    """The rules applied in order to recorded messages: ``controls`` (n, >= 5), ``mode`` (n,).

    Returns ``u`` (n, 4) the servo inputs held after each message (from ``u0``, default centred),
    ``run_cmd`` and ``armed`` (n,) after each, the rotor ``run`` (commanded and armed), and the
    per-message counts ``nonfinite`` and ``clamped``.
    """
    c = np.zeros((len(controls), 16))
    src = np.asarray(controls, dtype=np.float64).reshape(len(controls), -1)
    c[:, : min(16, src.shape[1])] = src[:, :16]
    m = np.asarray(mode, dtype=np.int64).reshape(len(c))
    n = len(c)
    out = {
        "u": np.zeros((n, 4)),
        "run_cmd": np.zeros(n, dtype=bool),
        "armed": np.zeros(n, dtype=bool),
        "nonfinite": np.zeros(n, dtype=np.int64),
        "clamped": np.zeros(n, dtype=np.int64),
    }
    u0 = np.zeros(4) if u0 is None else np.asarray(u0, dtype=np.float64)
    _held(c, m, u0, bool(run0), out["u"], out["run_cmd"], out["armed"], out["nonfinite"], out["clamped"])
    out["run"] = out["run_cmd"] & out["armed"]
    return out
