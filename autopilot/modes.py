"""Flight modes with PX4's semantics and PX4's custom_mode encoding.

PX4 (``px4_custom_mode.h``) packs the mode into HEARTBEAT.custom_mode as ``main << 16 | sub << 24``;
MAVSDK and MAVProxy decode it that way. Main modes: MANUAL 1, ALTCTL 2, POSCTL 3, AUTO 4, ACRO 5,
OFFBOARD 6, STABILIZED 7; AUTO sub modes: READY 1, TAKEOFF 2, LOITER 3 (Hold), MISSION 4, RTL 5,
LAND 6.

The helicopter flies in the autonomous modes only: Hold (AUTO.LOITER) is the default, also on the
ground; Takeoff, Mission, RTL, Land and Offboard. The landed state follows MAV_LANDED_STATE.
"""

from __future__ import annotations

from enum import IntEnum

MAIN_MANUAL, MAIN_ALTCTL, MAIN_POSCTL, MAIN_AUTO, MAIN_ACRO, MAIN_OFFBOARD, MAIN_STABILIZED = (
    1,
    2,
    3,
    4,
    5,
    6,
    7,
)
SUB_READY, SUB_TAKEOFF, SUB_LOITER, SUB_MISSION, SUB_RTL, SUB_LAND = 1, 2, 3, 4, 5, 6


class Mode(IntEnum):
    """The modes this autopilot flies; values are the PX4 custom_mode words."""

    HOLD = (MAIN_AUTO << 16) | (SUB_LOITER << 24)
    TAKEOFF = (MAIN_AUTO << 16) | (SUB_TAKEOFF << 24)
    MISSION = (MAIN_AUTO << 16) | (SUB_MISSION << 24)
    RTL = (MAIN_AUTO << 16) | (SUB_RTL << 24)
    LAND = (MAIN_AUTO << 16) | (SUB_LAND << 24)
    OFFBOARD = MAIN_OFFBOARD << 16
    POSCTL = MAIN_POSCTL << 16  # accepted as Hold (no sticks in this simulator)


def custom_mode(main: int, sub: int = 0) -> int:
    """PX4 custom_mode word of a main and sub mode."""
    return (int(main) << 16) | (int(sub) << 24)


def decode(word: int) -> tuple[int, int]:
    """(main, sub) of a PX4 custom_mode word."""
    return (int(word) >> 16) & 0xFF, (int(word) >> 24) & 0xFF


def mode_from(main: int, sub: int) -> Mode | None:
    """The mode a DO_SET_MODE (main, sub) asks for, or None when this autopilot does not fly it."""
    if main == MAIN_AUTO:
        return {
            SUB_LOITER: Mode.HOLD, SUB_TAKEOFF: Mode.TAKEOFF, SUB_MISSION: Mode.MISSION,
            SUB_RTL: Mode.RTL, SUB_LAND: Mode.LAND, SUB_READY: Mode.HOLD,
        }.get(sub)  # fmt: skip
    if main == MAIN_OFFBOARD:
        return Mode.OFFBOARD
    if main == MAIN_POSCTL:
        return Mode.HOLD
    return None


def mode_name(mode: Mode) -> str:
    return {
        Mode.HOLD: "HOLD", Mode.TAKEOFF: "TAKEOFF", Mode.MISSION: "MISSION", Mode.RTL: "RTL",
        Mode.LAND: "LAND", Mode.OFFBOARD: "OFFBOARD", Mode.POSCTL: "POSCTL",
    }[mode]  # fmt: skip


class Landed(IntEnum):
    """MAV_LANDED_STATE."""

    UNDEFINED = 0
    ON_GROUND = 1
    IN_AIR = 2
    TAKEOFF = 3
    LANDING = 4


class Phase(IntEnum):
    """The vehicle's own phase, below the mode: what the rotor and the controller are doing."""

    DISARMED = 0  # rotor stopped or spooling down, controller idle
    SPOOLUP = 1  # armed on the ground, rotor running up, collective at zero thrust
    GROUND = 2  # armed, rotor at speed, waiting on the ground (a takeoff will lift off)
    LIFTOFF = 3  # collective rising, still in ground contact
    FLYING = 4
    TOUCHDOWN = 5  # ground contact detected, collective lowered, waiting to disarm
