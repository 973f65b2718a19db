"""Write the bundled missions (QGroundControl .plan files) from their definitions here.

    python missions/generate.py

Positions are given in metres north/east of home and converted with the project's flat-earth
conversion; altitudes are above home (MAV_FRAME_GLOBAL_RELATIVE_ALT_INT).
"""

from __future__ import annotations

import math
from pathlib import Path

from autopilot import mission as M
from heli_sitl.model.frames import ned_to_geodetic

HOME = (1.2966, 103.7764, 25.0)  # the SITL's default home: NUS campus, Singapore
NAN = math.nan
HERE = Path(__file__).parent


def wp(n: float, e: float, alt: float, hold: float = 0.0, acc: float = 0.0, yaw: float = NAN) -> tuple:
    return (M.NAV_WAYPOINT, (hold, acc, 0.0, yaw), n, e, alt)


def takeoff(alt: float) -> tuple:
    return (M.NAV_TAKEOFF, (0.0, 0.0, 0.0, NAN), 0.0, 0.0, alt)


def loiter(n: float, e: float, alt: float, time_s: float) -> tuple:
    return (M.NAV_LOITER_TIME, (time_s, 0.0, 0.0, NAN), n, e, alt)


def land(n: float, e: float) -> tuple:
    return (M.NAV_LAND, (0.0, 0.0, 0.0, NAN), n, e, 0.0)


def speed(v: float, kind: int = 1) -> tuple:
    return (M.DO_CHANGE_SPEED, (float(kind), v, -1.0, 0.0), None, None, 0.0)


def rtl() -> tuple:
    return (M.NAV_RETURN_TO_LAUNCH, (0.0, 0.0, 0.0, 0.0), None, None, 0.0)


MISSIONS = {
    "hover": [takeoff(5.0), loiter(0.0, 0.0, 5.0, 25.0), land(0.0, 0.0)],
    "takeoff_land": [takeoff(4.0), land(0.0, 0.0)],
    "box": [
        takeoff(5.0),
        speed(5.0),
        wp(0, 0, 5),
        wp(20, 0, 5),
        wp(20, 20, 5),
        wp(0, 20, 5),
        wp(0, 0, 5),
        land(0.0, 0.0),
    ],
    "dash": [takeoff(5.0), wp(0, 0, 5), speed(14.0), wp(230, 0, 5, hold=2.0), land(230.0, 0.0)],
    "sideslip": [
        takeoff(5.0),
        wp(0, 0, 5, yaw=0.0),
        speed(7.0),
        wp(0, 130, 5, hold=2.0, yaw=0.0),
        land(0.0, 130.0),
    ],
    "climb": [takeoff(5.0), speed(2.0, kind=2), wp(0, 0, 30, hold=1.0), land(0.0, 0.0)],
    "rtl": [takeoff(5.0), speed(5.0), wp(25, 25, 8), rtl()],
}


def items(defs: list[tuple]) -> list[M.Item]:
    out = []
    for k, (cmd, params, n, e, alt) in enumerate(defs):
        if n is None:
            out.append(M.Item(seq=k, command=cmd, frame=M.FRAME_MISSION, params=params))
            continue
        lat, lon, _ = ned_to_geodetic(n, e, 0.0, *HOME)
        out.append(
            M.Item(seq=k, command=cmd, frame=M.FRAME_GLOBAL_REL, params=params, lat=lat, lon=lon, alt=alt)
        )
    return out


if __name__ == "__main__":
    for name, defs in MISSIONS.items():
        M.write_plan(HERE / f"{name}.plan", items(defs), HOME)
        print(f"wrote {name}.plan")
