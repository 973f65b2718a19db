"""Sensor bias: constant offsets of the rate gyros and the accelerometers.

    p_meas = p + b_p,  q_meas = q + b_q,  r_meas = r + b_r          [rad/s]
    a_meas = F_b / m + b_a  (a_x, a_y, a_z)                          [m/s^2]

The biases act on the measured outputs only, never on the dynamics.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from heli_sitl.effects import layout as Lq
from heli_sitl.effects.base import EffectDef, Param, Vectors

NAMES = ("gyro_p_rad_s", "gyro_q_rad_s", "gyro_r_rad_s", "accel_x_m_s2", "accel_y_m_s2", "accel_z_m_s2")


def measure(rates: np.ndarray, accel: np.ndarray, bias: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Measured rates (..., 3) and specific force (..., 3) with the biases added."""
    return rates + bias[Lq.B_P : Lq.B_R + 1], accel + bias[Lq.B_AX : Lq.B_AZ + 1]


def _write(values: dict[str, float], vec: Vectors, vehicle: Any) -> None:
    for i, name in enumerate(NAMES):
        vec.bias[i] = values[name]


DEFINITION = EffectDef(
    name="sensor_bias",
    summary="constant gyro and accelerometer biases",
    params=tuple(
        Param(
            n,
            "rad/s" if n.startswith("gyro") else "m/s^2",
            0.0,
            -1.0 if n.startswith("gyro") else -3.0,
            1.0 if n.startswith("gyro") else 3.0,
            f"bias of the {n.split('_')[0]} {n.split('_')[1]} axis",
        )
        for n in NAMES
    ),
    main="gyro_q_rad_s",
    write=_write,
    channels=("phi", "theta", "psi", "a_x", "a_y", "a_z"),
)
