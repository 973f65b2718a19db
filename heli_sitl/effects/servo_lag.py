"""Servo lag: a first-order servo on each input channel.

    tau_s,i d(delta_eff,i)/dt = delta_i - delta_eff,i

tau_s,i = 0 passes the command through. The lagged positions are states of the augmented model.
"""

from __future__ import annotations

from typing import Any

from heli_sitl.compiled import kernel
from heli_sitl.effects import layout as Lq
from heli_sitl.effects.base import EffectDef, Param, Vectors

CHANNELS = ("lat", "lon", "col", "ped")


@kernel
def lag_rate(command: float, position: float, tau: float) -> float:
    """First-order servo rate [1/s]; zero when the lag is off (tau <= 0)."""
    if tau <= 0.0:
        return 0.0
    return (command - position) / tau


def _write(values: dict[str, float], vec: Vectors, vehicle: Any) -> None:
    for i, ch in enumerate(CHANNELS):
        vec.q[Lq.Q_TAU_LAT + i] = values[f"tau_{ch}_s"]


DEFINITION = EffectDef(
    name="servo_lag",
    summary="first-order lag of each servo",
    params=tuple(
        Param(f"tau_{ch}_s", "s", 0.0, 0.0, 0.5, f"time constant of the delta_{ch} servo", start=0.03)
        for ch in CHANNELS
    ),
    main="tau_lon_s",
    write=_write,
    channels=("a_s", "b_s", "w", "a_z", "r"),
)
