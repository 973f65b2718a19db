"""What every optional physics component declares: its parameters (SI) and how they enter the model.

An effect is data plus pure functions: the parameter table (name, unit, neutral value, plausible
bounds, meaning), the parameter the diagnosis reports it by (``main``), and ``write``, which places
the values into the flat vectors the compiled augmented model reads (see ``layout``).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np


@dataclass(frozen=True)
class Param:
    """One effect parameter: SI unit, neutral value (effect off), plausible fit bounds, meaning."""

    name: str
    unit: str
    neutral: float
    low: float
    high: float
    meaning: str
    start: float | None = None  # start value of a fit (default: neutral)
    log: bool = False  # fitted on a logarithmic scale (positive, wide-ranging values)
    fitted: bool = True  # False: held at its given value by the diagnosis


@dataclass(frozen=True)
class Vectors:
    """The flat vectors the augmented model reads (see ``layout``).

    q: kernel parameters (N_Q); delay: input delays [s] (4); bias: measurement biases
    (gyro p q r [rad/s], accelerometer x y z [m/s^2]) (6).
    """

    q: np.ndarray
    delay: np.ndarray
    bias: np.ndarray


@dataclass(frozen=True)
class EffectDef:
    """A named, parameterized model component of the catalog."""

    name: str
    summary: str
    params: tuple[Param, ...]
    main: str
    write: Callable[[dict[str, float], Vectors, Any], None]  # (values, vectors, vehicle) -> None
    channels: tuple[str, ...]  # equation-error channels it acts on first (its held-out error)

    def param(self, name: str) -> Param:
        for prm in self.params:
            if prm.name == name:
                return prm
        raise KeyError(name)

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(prm.name for prm in self.params)

    def neutral(self) -> dict[str, float]:
        return {prm.name: prm.neutral for prm in self.params}
