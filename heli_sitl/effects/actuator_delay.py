"""Actuator (transport) delay: a pure delay per input channel.

    delta_eff,i(t) = delta_i(t - tau_d,i),  i in {lat, lon, col, ped}

The commands are sampled, so the delayed command is interpolated linearly between samples (a
delay that is not a whole number of sample periods stays a smooth function of tau_d). Sources:
radio link, servo dead time and the command pipeline of a real helicopter.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from heli_sitl.effects.base import EffectDef, Param, Vectors

CHANNELS = ("lat", "lon", "col", "ped")


def delayed_inputs(time: np.ndarray, U: np.ndarray, delay: np.ndarray) -> np.ndarray:
    """The input table (n, 4) seen through the delays [s] (before the first sample: the first value)."""
    out = np.array(U, dtype=float, copy=True)
    for i in range(U.shape[1]):
        if delay[i] > 0.0:
            out[:, i] = np.interp(time - delay[i], time, U[:, i])
    return out


def _write(values: dict[str, float], vec: Vectors, vehicle: Any) -> None:
    for i, ch in enumerate(CHANNELS):
        vec.delay[i] = values[f"delta_{ch}_s"]


DEFINITION = EffectDef(
    name="actuator_delay",
    summary="pure delay of each input channel",
    params=tuple(
        Param(f"delta_{ch}_s", "s", 0.0, 0.0, 0.3, f"delay of delta_{ch}", start=0.02) for ch in CHANNELS
    ),
    main="delta_lon_s",
    write=_write,
    channels=("a_s", "b_s", "w", "a_z", "r"),
)
