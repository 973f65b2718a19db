"""Optional physics components ("effects") that the paper's model leaves out, and their set.

Each effect lives in its own module (equations and references in its docstring) and is described
by an :class:`~heli_sitl.effects.base.EffectDef`. An :class:`EffectSet` is a list of effects with
parameter values; it validates a specification, reads and writes the vehicle TOML's top-level
``effects`` array::

    [[effects]]
    name = "actuator_delay"
    delta_lon_s = 0.05

and produces the flat vectors the compiled augmented model reads (``augmented``). A
:class:`Runtime` steps the augmented model sample by sample for a simulator loop.
"""

from __future__ import annotations

import math
import tomllib
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from heli_sitl.effects import (
    actuator_delay,
    cg_offset,
    dynamic_inflow,
    flapback,
    fuselage_moment,
    ground_effect,
    inertia_product,
    rotor_speed_droop,
    sensor_bias,
    servo_lag,
    wind,
)
from heli_sitl.effects import layout as Lq
from heli_sitl.effects.augmented import aug_step, initial_effect_states
from heli_sitl.effects.base import EffectDef, Param, Vectors
from heli_sitl.model import state as S

CATALOG: dict[str, EffectDef] = {
    d.name: d
    for d in (
        actuator_delay.DEFINITION,
        servo_lag.DEFINITION,
        ground_effect.DEFINITION,
        rotor_speed_droop.DEFINITION,
        flapback.DEFINITION,
        wind.DEFINITION,
        dynamic_inflow.DEFINITION,
        fuselage_moment.DEFINITION,
        inertia_product.DEFINITION,
        cg_offset.DEFINITION,
        sensor_bias.DEFINITION,
    )
}

__all__ = ["CATALOG", "EffectDef", "EffectError", "EffectSet", "Param", "Runtime", "Vectors"]


class EffectError(ValueError):
    """An effect specification that cannot be used; the message names the entry and the key."""


@dataclass(frozen=True)
class Effect:
    """One catalog effect with its parameter values (SI)."""

    definition: EffectDef
    values: dict[str, float]

    @property
    def name(self) -> str:
        return self.definition.name

    def as_dict(self) -> dict[str, Any]:
        return {"name": self.name, **self.values}


@dataclass(frozen=True)
class EffectSet:
    """An ordered set of effects (each name at most once)."""

    effects: tuple[Effect, ...] = ()

    @classmethod
    def from_spec(cls, spec: list[dict[str, Any]] | None, where: str = "effects") -> EffectSet:
        """Validate a list of ``{"name": ..., parameter: value, ...}`` (unset parameters neutral)."""
        if spec is None:
            return cls()
        if not isinstance(spec, list):
            raise EffectError(f"{where}: must be an array of tables ([[effects]])")
        out: list[Effect] = []
        seen: set[str] = set()
        for i, entry in enumerate(spec):
            loc = f"{where}[{i}]"
            if not isinstance(entry, dict):
                raise EffectError(f"{loc}: must be a table with a 'name'")
            name = entry.get("name")
            if name not in CATALOG:
                raise EffectError(f"{loc}: unknown effect {name!r} (known: {', '.join(CATALOG)})")
            if name in seen:
                raise EffectError(f"{loc}: effect '{name}' given twice")
            seen.add(name)
            d = CATALOG[name]
            values = d.neutral()
            for key, value in entry.items():
                if key == "name":
                    continue
                if key not in values:
                    raise EffectError(
                        f"{loc}: effect '{name}' has no parameter '{key}' (parameters: {', '.join(d.names)})"
                    )
                if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
                    raise EffectError(f"{loc}: '{name}.{key}' must be a finite number, got {value!r}")
                prm = d.param(key)
                if not (min(prm.low, prm.neutral) <= value <= max(prm.high, prm.neutral)):
                    raise EffectError(
                        f"{loc}: '{name}.{key}' = {value} {prm.unit} is outside [{prm.low}, {prm.high}]"
                        f" ({prm.meaning})"
                    )
                values[key] = float(value)
            out.append(Effect(d, values))
        return cls(tuple(out))

    @classmethod
    def from_vehicle_file(cls, path: str | Path | None) -> EffectSet:
        """The effects of a vehicle TOML file (none for the bundled vehicle or a file without any)."""
        if path is None:
            return cls()
        try:
            data = tomllib.loads(Path(path).read_text(encoding="utf-8"))
        except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
            raise EffectError(f"{path}: cannot read effects ({exc})") from None
        return cls.from_spec(data.get("effects"), where=f"{path}: effects")

    def to_spec(self) -> list[dict[str, Any]]:
        return [e.as_dict() for e in self.effects]

    def to_toml(self) -> str:
        """The ``[[effects]]`` blocks of a vehicle TOML."""
        lines: list[str] = []
        for e in self.effects:
            lines += ["[[effects]]", f'name = "{e.name}"']
            for k, v in e.values.items():
                prm = e.definition.param(k)
                lines.append(f"{k} = {v!r}  # {prm.unit}: {prm.meaning}")
            lines.append("")
        return "\n".join(lines)

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(e.name for e in self.effects)

    @property
    def n_states(self) -> int:
        """Number of states the augmented model carries (fixed layout, used or not)."""
        return Lq.N_XA

    def with_effect(self, name: str, values: dict[str, float]) -> EffectSet:
        """A copy with one effect added or replaced."""
        d = CATALOG[name]
        full = d.neutral() | {k: float(v) for k, v in values.items()}
        kept = tuple(e for e in self.effects if e.name != name)
        return EffectSet((*kept, Effect(d, full)))

    def vectors(self, vehicle: Any) -> Vectors:
        """Kernel parameters, input delays and measurement biases of this set for ``vehicle``."""
        vec = Vectors(Lq.q_neutral(), np.zeros(4), np.zeros(Lq.N_BIAS))
        for e in self.effects:
            e.definition.write(e.values, vec, vehicle)
        return vec

    def runtime(self, vehicle: Any, dt: float, substeps: int = 1) -> Runtime:
        return Runtime(self.vectors(vehicle), vehicle.p, dt, substeps)


@dataclass
class Runtime:
    """Sample-by-sample stepping of the augmented model for a simulator loop.

    ``step(x, u, e_env)`` delays the commands (ring buffer, linear interpolation), advances the
    model and the effect states by one sample period and returns the outputs; ``measure`` adds the
    sensor biases to the body rates and the accelerometer.
    """

    vec: Vectors
    p: np.ndarray
    dt: float
    substeps: int = 1
    xa: np.ndarray | None = None
    _hist: deque = field(default_factory=deque)

    def reset(self, x: np.ndarray, u: np.ndarray, e_env: np.ndarray | None = None) -> None:
        e = S.ext_neutral() if e_env is None else e_env
        self.xa = initial_effect_states(x, np.asarray(u, float), self.p, e, self.vec.q)
        n = math.ceil(float(np.max(self.vec.delay)) / self.dt) + 2
        self._hist = deque([np.asarray(u, float).copy()] * n, maxlen=n)

    def delayed(self, u: np.ndarray) -> np.ndarray:
        """Push the command ``u`` and return the delayed command seen by the servos."""
        self._hist.append(np.asarray(u, float).copy())
        hist = self._hist
        out = np.empty(4)
        for i in range(4):
            s = self.vec.delay[i] / self.dt
            k = math.floor(s)
            f = s - k
            a = hist[-1 - k][i]
            b = hist[-2 - k][i] if k + 2 <= len(hist) else a
            out[i] = (1.0 - f) * a + f * b
        return out

    def step(self, x: np.ndarray, u: np.ndarray, e_env: np.ndarray | None = None) -> np.ndarray:
        """Advance ``x`` (15, in place) by one period under the command ``u``; returns the outputs."""
        if self.xa is None:
            self.reset(x, u, e_env)
        e = S.ext_neutral() if e_env is None else np.ascontiguousarray(e_env, dtype=float)
        out = np.empty(S.N_OUT)
        aug_step(x, self.xa, self.delayed(u), self.p, e, self.vec.q, self.dt, self.substeps, out)
        return out

    def measure(self, x: np.ndarray, out: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(body rates, accelerometer) as the biased sensors report them."""
        return sensor_bias.measure(x[S.P : S.R + 1], out[S.O_A_X : S.O_A_Z + 1], self.vec.bias)
