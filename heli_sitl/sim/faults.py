"""Sensor faults injected into the SITL's readings: from the scenario (``[[fault]]``) or on command.

A fault acts on one sensor unit for a span of simulated time and is one of three kinds, the
MAVLink ``FAILURE_TYPE`` names of ``MAV_CMD_INJECT_FAILURE``:

- ``off``: the unit delivers nothing (GPS: no fix; IMU, magnetometer, barometer: the reading is
  left out of HIL_SENSOR's ``fields_updated``);
- ``wrong``: a constant offset is added to the reading (GPS: NED position [m], the velocity
  unchanged, as a multipath or spoofing jump; accel [m/s^2],
  gyro [rad/s], mag [gauss]: body axes; baro: pressure altitude [m], the pressure made consistent);
- ``stuck``: the last good reading is repeated.

The sensor models themselves (:mod:`sensors`) are untouched: faults act on their outputs. Pure
functions of (reading, fault, time); the server applies them to each frame.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from heli_sitl.sim.environment import isa_pressure_ratio

UNITS = ("gps", "accel", "gyro", "mag", "baro")
TYPES = ("off", "wrong", "stuck")
VALUE_SIZE = {"gps": 3, "accel": 3, "gyro": 3, "mag": 3, "baro": 1}
# "wrong" on command (MAV_CMD_INJECT_FAILURE carries no value): a gross error of each unit
DEFAULT_WRONG = {
    "gps": (50.0, 0.0, 0.0),  # a 50 m jump north
    "accel": (0.0, 0.0, 2.0),  # 2 m/s^2 on the z axis
    "gyro": (0.0, 0.0, 0.2),  # 0.2 rad/s on the yaw axis
    "mag": (0.3, 0.0, 0.0),  # 0.3 gauss on the x axis
    "baro": (20.0,),  # 20 m of pressure altitude
}


@dataclass(frozen=True)
class Fault:
    """One fault of ``unit`` of kind ``type`` from ``start_s`` for ``duration_s`` simulated seconds."""

    unit: str
    type: str
    start_s: float = 0.0
    duration_s: float = math.inf
    value: tuple[float, ...] = ()

    def __post_init__(self) -> None:
        if self.unit not in UNITS:
            raise ValueError(f"fault unit {self.unit!r} unknown (known: {', '.join(UNITS)})")
        if self.type not in TYPES:
            raise ValueError(f"fault type {self.type!r} unknown (known: {', '.join(TYPES)})")
        if self.type == "wrong" and len(self.value) != VALUE_SIZE[self.unit]:
            raise ValueError(
                f"a 'wrong' {self.unit} fault needs value = a list of {VALUE_SIZE[self.unit]} number(s)"
            )
        if not all(math.isfinite(v) for v in self.value):
            raise ValueError("fault value must be finite")
        if not (self.start_s >= 0.0 and self.duration_s > 0.0):
            raise ValueError("fault start_s must be >= 0 and duration_s > 0")

    def active(self, t: float) -> bool:
        return self.start_s <= t < self.start_s + self.duration_s


class FaultSet:
    """The faults of a run: the scenario's schedule plus those commanded over MAVLink."""

    def __init__(self, scheduled: tuple[Fault, ...] = ()) -> None:
        self.scheduled = tuple(scheduled)
        self.commanded: dict[str, Fault] = {}
        self._held: dict[str, tuple[float, ...]] = {}  # the last good reading per unit (stuck)
        self.any = bool(self.scheduled)

    def command(self, unit: str, kind: str | None, t: float) -> None:
        """A fault of ``unit`` from ``t`` on (``kind`` None: the commanded fault cleared)."""
        if kind is None:
            self.commanded.pop(unit, None)
        else:
            value = DEFAULT_WRONG[unit] if kind == "wrong" else ()
            self.commanded[unit] = Fault(unit, kind, t, math.inf, value)
        self.any = bool(self.scheduled or self.commanded)

    def active(self, unit: str, t: float) -> Fault | None:
        """The fault acting on ``unit`` at ``t`` (a commanded one first), else None."""
        f = self.commanded.get(unit)
        if f is not None and f.active(t):
            return f
        for f in self.scheduled:
            if f.unit == unit and f.active(t):
                return f
        return None

    def apply(self, unit: str, t: float, reading: tuple[float, ...]) -> tuple[float, ...] | None:
        """``reading`` as the faulty unit delivers it at ``t``; None when it delivers nothing."""
        f = self.active(unit, t)
        if f is None:
            self._held[unit] = reading
            return reading
        if f.type == "off":
            return None
        if f.type == "stuck":
            return self._held.setdefault(unit, reading)
        return apply_offset(unit, reading, f.value)


def apply_offset(unit: str, reading: tuple[float, ...], value: tuple[float, ...]) -> tuple[float, ...]:
    """A ``wrong`` reading: the offset added (baro: ``reading`` = (p_hPa, alt_m, T_degC))."""
    if unit == "baro":
        p_hpa, alt, temp = reading
        dh = value[0]
        # the pressure that the ISA troposphere gives at the shifted altitude
        return (p_hpa * isa_pressure_ratio(alt, alt + dh), alt + dh, temp)
    # GPS: reading = (n, e, d, v_n, v_e, v_d), the offset moves the position only
    return tuple(r + v for r, v in zip(reading, value, strict=False)) + reading[len(value) :]
