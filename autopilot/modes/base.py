"""The flight-mode protocol, PX4's custom_mode encoding and the registry every mode joins once.

PX4 (``px4_custom_mode.h``) packs the mode into HEARTBEAT.custom_mode as ``main << 16 | sub << 24``;
MAVSDK and MAVProxy decode it that way. Main modes: MANUAL 1, ALTCTL 2, POSCTL 3, AUTO 4, ACRO 5,
OFFBOARD 6, STABILIZED 7; AUTO sub modes: READY 1, TAKEOFF 2, LOITER 3 (Hold), MISSION 4, RTL 5,
LAND 6, FOLLOW_TARGET 8.

A mode is one class: its PX4 (main, sub), the HEARTBEAT base_mode flags it sets, what it allows
(:meth:`FlightMode.allowed`), and the three calls the autopilot makes: :meth:`~FlightMode.enter` when
it becomes the mode, :meth:`~FlightMode.setpoint` every frame in flight (it writes the cascade's
setpoint through ``ap.put``), :meth:`~FlightMode.exit` when another mode takes over. The decorator
:func:`register` adds it to :data:`REGISTRY`; ``autopilot.modes`` imports every module of the package,
so a new mode is one new module.
"""

from __future__ import annotations

from enum import IntEnum
from typing import TYPE_CHECKING, ClassVar

if TYPE_CHECKING:
    from autopilot.core import Autopilot

MAIN_MANUAL, MAIN_ALTCTL, MAIN_POSCTL, MAIN_AUTO, MAIN_ACRO, MAIN_OFFBOARD, MAIN_STABILIZED = range(1, 8)
SUB_READY, SUB_TAKEOFF, SUB_LOITER, SUB_MISSION, SUB_RTL, SUB_LAND = range(1, 7)
SUB_FOLLOW_TARGET = 8

# HEARTBEAT base_mode flags (MAV_MODE_FLAG)
FLAG_CUSTOM, FLAG_AUTO, FLAG_GUIDED, FLAG_STABILIZE, FLAG_MANUAL = 1, 4, 8, 16, 64


def custom_mode(main: int, sub: int = 0) -> int:
    """PX4 custom_mode word of a main and sub mode."""
    return (int(main) << 16) | (int(sub) << 24)


def decode(word: int) -> tuple[int, int]:
    """(main, sub) of a PX4 custom_mode word."""
    return (int(word) >> 16) & 0xFF, (int(word) >> 24) & 0xFF


class Landed(IntEnum):
    """MAV_LANDED_STATE."""

    UNDEFINED = 0
    ON_GROUND = 1
    IN_AIR = 2
    TAKEOFF = 3
    LANDING = 4


class Phase(IntEnum):
    """The vehicle's own phase below the mode, PX4's takeoff state machine for a helicopter."""

    DISARMED = 0  # rotor stopped or spooling down, controller idle
    SPOOLUP = 1  # armed on the ground, rotor running up (COM_SPOOLUP_TIME), collective at zero thrust
    GROUND = 2  # armed, rotor at speed, on the ground: lifts off when the mode wants flight
    LIFTOFF = 3  # collective rising (ramp-up), still in ground contact
    FLYING = 4
    TOUCHDOWN = 5  # ground contact detected, collective lowered, waiting to disarm


ON_GROUND = (Phase.DISARMED, Phase.SPOOLUP, Phase.GROUND)


class FlightMode:
    """One flight mode of one autopilot; the class attributes say what it is, the methods what it does."""

    name: ClassVar[str]
    main: ClassVar[int]
    sub: ClassVar[int] = 0
    also: ClassVar[tuple[tuple[int, int], ...]] = ()  # other (main, sub) a DO_SET_MODE may use for it
    flags: ClassVar[int] = FLAG_AUTO | FLAG_STABILIZE  # base_mode flags besides CUSTOM and ARMED
    needs_position: ClassVar[bool] = True  # refused while the navigation estimate has diverged
    takes_off: ClassVar[bool] = False  # lifts off from the ground once the rotor is at speed

    def __init__(self, ap: Autopilot) -> None:
        self.ap = ap

    @classmethod
    def word(cls) -> int:
        return custom_mode(cls.main, cls.sub)

    def allowed(self) -> str:
        """Why the mode cannot be entered now ("" when it can)."""
        return ""

    def enter(self, previous: FlightMode) -> None:
        """Becomes the mode (``previous`` was it before)."""

    def exit(self) -> None:
        """Another mode takes over."""

    def setpoint(self, dt: float) -> None:
        """The cascade's setpoint for this frame in flight (``ap.put``)."""
        ap = self.ap
        ap.put(ap.hold_point, ap.zero3, ap.hold_yaw)

    def wants_flight(self) -> bool:
        """Lift off now (the rotor is at speed, the vehicle on the ground)."""
        return self.takes_off

    def landing(self) -> bool:
        """Descending to land (touchdown detection runs)."""
        return False

    def taking_off(self) -> bool:
        """Climbing out after lift-off (MAV_LANDED_STATE_TAKEOFF)."""
        return False

    def holding(self) -> bool:
        """Holding a point (the log's stage code 2; else tracking)."""
        return False


REGISTRY: dict[int, type[FlightMode]] = {}


def register(cls: type[FlightMode]) -> type[FlightMode]:
    """Add a mode to :data:`REGISTRY` under its custom_mode word (once)."""
    word = cls.word()
    if word in REGISTRY:
        raise ValueError(f"custom_mode {word:#x} registered twice ({REGISTRY[word].name}, {cls.name})")
    REGISTRY[word] = cls
    return cls
