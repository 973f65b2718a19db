"""Flight modes with PX4's semantics and PX4's custom_mode encoding, one module per mode.

:mod:`autopilot.modes.base` holds the protocol and the registry; importing this package imports every
mode module, and :class:`Mode` is the enumeration of the registered custom_mode words (``Mode.HOLD``,
``Mode.MISSION``, ...), the values HEARTBEAT carries and the flight log records.
"""

from __future__ import annotations

import importlib
import pkgutil
from enum import IntEnum

from autopilot.modes.base import (
    ON_GROUND,
    REGISTRY,
    FlightMode,
    Landed,
    Phase,
    custom_mode,
    decode,
    register,
)

for _info in pkgutil.iter_modules(__path__):
    if _info.name != "base":
        importlib.import_module(f"{__name__}.{_info.name}")

Mode = IntEnum("Mode", {cls.name: word for word, cls in sorted(REGISTRY.items())})
Mode.__doc__ = "The modes this autopilot flies; values are the PX4 custom_mode words."

_BY_MAIN_SUB: dict[tuple[int, int], Mode] = {}
for _word, _cls in REGISTRY.items():
    for _key in ((_cls.main, _cls.sub), *_cls.also):
        _BY_MAIN_SUB[_key] = Mode(_word)


def mode_from(main: int, sub: int) -> Mode | None:
    """The mode a DO_SET_MODE (main, sub) asks for, or None when this autopilot does not fly it."""
    got = _BY_MAIN_SUB.get((int(main), int(sub)))
    if got is None and int(main) not in (4,):  # outside AUTO the sub mode is not part of the mode
        got = _BY_MAIN_SUB.get((int(main), 0))
    return got


def mode_name(mode: int) -> str:
    return Mode(mode).name


__all__ = [
    "ON_GROUND", "REGISTRY", "FlightMode", "Landed", "Mode", "Phase", "custom_mode", "decode", "mode_from",
    "mode_name", "register",
]  # fmt: skip
