"""The actuator rules: what a HIL_ACTUATOR_CONTROLS message does to the inputs the vehicle holds.

One implementation, used live by the SITL (per message, from its compiled lockstep step) and
offline on recorded messages (:func:`held_inputs`, on arrays):

- The message's ``controls`` go through the input map's compiled program
  (:func:`heli_sitl.inputmap.program_deltas`) to ``delta_lat``, ``delta_lon``, ``delta_col``,
  ``delta_ped`` (the paper's normalized servo inputs). The default program is the bundled
  autopilot's direct map (``heli-sitl-direct``: ``controls[0..3]`` are the deltas themselves,
  ``controls[4]`` the rotor run switch); a PX4 helicopter's outputs go through
  ``px4-helicopter-servos`` (throttle, tail, swashplate servos).
- A delta beyond +-1 is clamped to +-1 (counted); a non-finite delta is refused and that channel
  keeps its last value (counted).
- The rotor channel sets the rotor speed setpoint (a ratio of nominal, 0..1): a switch gives 1 at
  its threshold and above (the direct map: ``controls[4]`` >= 0.5) and 0 below, a governor the
  throttle over its full-speed throttle. A non-finite value is refused (counted) and the setpoint
  is unchanged. The rotor model (:mod:`heli_sitl.sim.rotor`) follows the setpoint within its
  run-up and spool-down rates.
- ``mode`` bit 128 (``MAV_MODE_FLAG_SAFETY_ARMED``) is the armed flag; the rotor's setpoint acts only
  when armed (:func:`rotor_setpoint`). The servo channels act whether armed or not.

Whether a message answers the pending frame at all (a stale answer) is the lockstep rule
(:mod:`heli_sitl.sim.lockstep`), decided before these rules are applied.
"""

from __future__ import annotations

import numpy as np

from heli_sitl import inputmap as im
from heli_sitl.compiled import kernel
from heli_sitl.mavlink.dialect import ARMED

# the command state a message updates: rotor setpoint and armed flag held; counters of one message
ACTUATOR_STATE = np.dtype([("rotor_sp", "f8"), ("armed", "?"), ("nonfinite", "i8"), ("clamped", "i8")])

DIRECT = im.load("heli-sitl-direct").program()  # the bundled autopilot's direct map, compiled


@kernel
def apply_controls(controls: np.ndarray, mode: int, prog: np.ndarray, u: np.ndarray, cmd: np.ndarray) -> None:
    """Apply one message's ``controls`` (16) and ``mode`` through the input program ``prog`` to the
    held servo inputs ``u`` (4) and to ``cmd`` (an ``ACTUATOR_STATE`` record array of one: rotor
    setpoint and armed flag held, and this message's counts of non-finite and clamped values)."""
    c = cmd[0]
    d = np.empty(4)
    im.program_deltas(controls, prog, d)
    nonfinite = 0
    clamped = 0
    for i in range(4):
        v = d[i]
        if not np.isfinite(v):
            nonfinite += 1
        elif v > 1.0 or v < -1.0:
            clamped += 1
            u[i] = 1.0 if v > 1.0 else -1.0
        else:
            u[i] = v
    sp = im.program_rotor(controls, prog)
    if np.isfinite(sp):
        c.rotor_sp = sp
    elif prog[im.PG.rotor_src] >= 0:
        nonfinite += 1
    c.armed = (mode & ARMED) != 0
    c.nonfinite = nonfinite
    c.clamped = clamped


@kernel
def rotor_setpoint(cmd: np.ndarray) -> float:
    """The rotor speed setpoint the vehicle follows: the commanded one when armed, else 0 (stop)."""
    return cmd[0].rotor_sp if cmd[0].armed else 0.0


@kernel
def rotor_run(cmd: np.ndarray) -> bool:
    """The rotor is commanded to turn: armed with a setpoint above zero."""
    return cmd[0].armed and cmd[0].rotor_sp > 0.0


@kernel
def _held(controls, mode, prog, u0, sp0, u, sp, armed, nonfinite, clamped) -> None:
    cmd = np.zeros(1, dtype=ACTUATOR_STATE)
    cmd[0].rotor_sp = sp0
    held = u0.copy()
    for k in range(controls.shape[0]):
        apply_controls(controls[k], mode[k], prog, held, cmd)
        u[k] = held
        sp[k] = cmd[0].rotor_sp
        armed[k] = cmd[0].armed
        nonfinite[k] = cmd[0].nonfinite
        clamped[k] = cmd[0].clamped


def held_inputs(
    controls: np.ndarray,
    mode: np.ndarray,
    u0: np.ndarray | None = None,
    run0: bool = False,
    program: np.ndarray | None = None,
) -> dict[str, np.ndarray]:
    """The rules applied in order to recorded messages: ``controls`` (n, >= 5), ``mode`` (n,),
    through ``program`` (default: the direct map, :data:`DIRECT`).

    Returns ``u`` (n, 4) the servo inputs held after each message (from ``u0``, default centred),
    ``rotor_sp`` the rotor setpoint and ``run_cmd`` (setpoint above zero) and ``armed`` (n,) after
    each, the rotor ``run`` (commanded and armed), and the per-message counts ``nonfinite`` and
    ``clamped``.
    """
    c = np.zeros((len(controls), 16))
    src = np.asarray(controls, dtype=np.float64).reshape(len(controls), -1)
    c[:, : min(16, src.shape[1])] = src[:, :16]
    m = np.asarray(mode, dtype=np.int64).reshape(len(c))
    n = len(c)
    out = {
        "u": np.zeros((n, 4)),
        "rotor_sp": np.zeros(n),
        "armed": np.zeros(n, dtype=bool),
        "nonfinite": np.zeros(n, dtype=np.int64),
        "clamped": np.zeros(n, dtype=np.int64),
    }
    u0 = np.zeros(4) if u0 is None else np.asarray(u0, dtype=np.float64)
    prog = DIRECT if program is None else program
    _held(
        c, m, prog, u0, 1.0 if run0 else 0.0, out["u"], out["rotor_sp"], out["armed"], out["nonfinite"],
        out["clamped"],
    )  # fmt: skip
    out["run_cmd"] = out["rotor_sp"] > 0.0
    out["run"] = out["run_cmd"] & out["armed"]
    return out
