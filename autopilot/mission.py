"""Missions: the items the executor flies, QGroundControl ``.plan`` files, straight-line tracking.

Items follow MAVLink's MISSION_ITEM_INT: ``command`` (MAV_CMD), ``frame`` (MAV_FRAME), params 1-4,
``x``/``y`` latitude/longitude [degE7 as int, or deg here as float], ``z`` altitude [m]. Supported:

- NAV_WAYPOINT (16): p1 hold time [s], p2 acceptance radius [m] (0: NAV_ACC_RAD), p4 yaw [deg]
  (NaN: face along the track);
- NAV_LOITER_TIME (19): p1 time [s] at the position;
- NAV_RETURN_TO_LAUNCH (20); NAV_LAND (21) at x, y (0, 0: where it is); NAV_TAKEOFF (22) to z;
- NAV_DELAY (93): p1 delay [s] holding where the last item left the vehicle (p1 -1, a time of
  day: not flown, refused);
- DO_CHANGE_SPEED (178): p1 speed type (0 air, 1 ground: horizontal; 2 climb; 3 descent), p2 speed
  [m/s] (-1 or NaN: unchanged);
- payload commands PX4 accepts in a mission and this vehicle, which carries no camera, gimbal or
  servo, passes over as done (PX4 does the same without the payload): camera and video capture,
  camera trigger, mount/gimbal control, region of interest (:data:`PAYLOAD`).

A mission that starts on the ground without a NAV_TAKEOFF first climbs vertically to the first
item's height (at least MIS_TAKEOFF_ALT), as PX4's mission takeoff does.

Frames: GLOBAL (0) / GLOBAL_INT (5) with AMSL altitude, GLOBAL_RELATIVE_ALT (3) /
GLOBAL_RELATIVE_ALT_INT (6) with altitude above home, MISSION (2) for DO commands.

Tracking: between two waypoints the reference point moves along the straight 3-D line at the
commanded speed, accelerating and braking at MPC_ACC_HOR, with the vertical speed limited to the
climb/descent limits; the controller follows the reference point and its velocity (feed-forward).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

NAV_WAYPOINT = 16
NAV_LOITER_TIME = 19
NAV_RETURN_TO_LAUNCH = 20
NAV_LAND = 21
NAV_TAKEOFF = 22
NAV_DELAY = 93
DO_CHANGE_SPEED = 178
# MAV_CMD ids of payload commands (PX4's mission parser accepts them): DO_SET_ROI_LOCATION 195,
# DO_SET_ROI_WPNEXT_OFFSET 196, DO_SET_ROI_NONE 197, DO_CONTROL_VIDEO 200, DO_SET_ROI 201,
# DO_DIGICAM_CONFIGURE 202, DO_DIGICAM_CONTROL 203, DO_MOUNT_CONFIGURE 204, DO_MOUNT_CONTROL 205,
# DO_SET_CAM_TRIGG_DIST 206, DO_SET_CAM_TRIGG_INTERVAL 214, SET_CAMERA_MODE 530, SET_CAMERA_ZOOM 531,
# SET_CAMERA_FOCUS 532, DO_GIMBAL_MANAGER_PITCHYAW 1000, DO_GIMBAL_MANAGER_CONFIGURE 1001,
# IMAGE_START_CAPTURE 2000, IMAGE_STOP_CAPTURE 2001, DO_TRIGGER_CONTROL 2003, VIDEO_START_CAPTURE 2500,
# VIDEO_STOP_CAPTURE 2501
PAYLOAD = frozenset(
    {195, 196, 197, 200, 201, 202, 203, 204, 205, 206, 214, 530, 531, 532, 1000, 1001, 2000, 2001, 2003,
     2500, 2501}
)  # fmt: skip
SUPPORTED = {
    NAV_WAYPOINT, NAV_LOITER_TIME, NAV_RETURN_TO_LAUNCH, NAV_LAND, NAV_TAKEOFF, NAV_DELAY, DO_CHANGE_SPEED,
} | PAYLOAD  # fmt: skip
NAV_COMMANDS = {NAV_WAYPOINT, NAV_LOITER_TIME, NAV_RETURN_TO_LAUNCH, NAV_LAND, NAV_TAKEOFF}

FRAME_GLOBAL, FRAME_MISSION, FRAME_GLOBAL_REL = 0, 2, 3
FRAME_GLOBAL_INT, FRAME_GLOBAL_REL_INT = 5, 6
FRAMES_AMSL = {FRAME_GLOBAL, FRAME_GLOBAL_INT}
FRAMES_REL = {FRAME_GLOBAL_REL, FRAME_GLOBAL_REL_INT}


class MissionError(ValueError):
    """A mission or plan file that cannot be flown; ``result`` is the MAV_MISSION_RESULT."""

    def __init__(self, message: str, result: int = 1) -> None:
        super().__init__(message)
        self.result = result


@dataclass
class Item:
    seq: int
    command: int
    frame: int = FRAME_GLOBAL_REL_INT
    params: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
    lat: float = 0.0  # deg
    lon: float = 0.0  # deg
    alt: float = 0.0  # m
    autocontinue: bool = True


# MAV_MISSION_RESULT
UNSUPPORTED_FRAME, UNSUPPORTED = 2, 3
INVALID_PARAM1, INVALID_PARAM2, INVALID_PARAM5_X, INVALID_PARAM6_Y, INVALID_PARAM7 = 6, 7, 10, 11, 12


def check_item(item: Item) -> None:
    """Raise MissionError (with its MAV_MISSION_RESULT) when the executor cannot fly ``item``."""
    n = item.seq
    if item.command not in SUPPORTED:
        raise MissionError(f"item {n}: command {item.command} not supported", UNSUPPORTED)
    if item.command in NAV_COMMANDS and item.command != NAV_RETURN_TO_LAUNCH:
        if item.frame not in FRAMES_AMSL | FRAMES_REL:
            raise MissionError(f"item {n}: frame {item.frame} not supported", UNSUPPORTED_FRAME)
        for v, result in (
            (item.lat, INVALID_PARAM5_X),
            (item.lon, INVALID_PARAM6_Y),
            (item.alt, INVALID_PARAM7),
        ):
            if not math.isfinite(v):
                raise MissionError(f"item {n}: coordinate not finite", result)
        if not -90.0 <= item.lat <= 90.0:
            raise MissionError(f"item {n}: latitude out of range", INVALID_PARAM5_X)
        if not -180.0 <= item.lon <= 180.0:
            raise MissionError(f"item {n}: longitude out of range", INVALID_PARAM6_Y)
        if item.command != NAV_LAND and item.alt < -50.0 and item.frame in FRAMES_REL:
            raise MissionError(f"item {n}: altitude {item.alt} m below home", INVALID_PARAM7)
    if item.command == NAV_WAYPOINT:
        hold, acc = item.params[0], item.params[1]
        if not (math.isfinite(hold) and 0.0 <= hold <= 3600.0):
            raise MissionError(f"item {n}: hold time invalid", INVALID_PARAM1)
        if not (math.isfinite(acc) and acc >= 0.0):
            raise MissionError(f"item {n}: acceptance radius invalid", INVALID_PARAM2)
    if item.command == NAV_LOITER_TIME and not (math.isfinite(item.params[0]) and item.params[0] >= 0.0):
        raise MissionError(f"item {n}: loiter time invalid", INVALID_PARAM1)
    if item.command == NAV_DELAY and not (math.isfinite(item.params[0]) and 0.0 <= item.params[0] <= 3600.0):
        raise MissionError(f"item {n}: delay must be 0 to 3600 s (no time of day)", INVALID_PARAM1)


# ------------------------------------------------------------------------------------------------------
# QGroundControl .plan files
# ------------------------------------------------------------------------------------------------------
def _number(where: str, value: object) -> float:
    """A plan's number (JSON null: NaN, as QGroundControl writes an unset parameter)."""
    if value is None:
        return math.nan
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise MissionError(f"{where} is {value!r}, not a number")
    return float(value)


def _integer(where: str, value: object) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise MissionError(f"{where} is {value!r}, not an integer")
    return value


def read_plan(path: str | Path) -> tuple[list[Item], tuple[float, float, float] | None]:
    """Items and planned home (lat, lon, alt) of a QGroundControl ``.plan`` file (simple items only).

    Anything malformed raises MissionError naming the file, the item and the field."""
    p = Path(path)
    try:
        data = json.loads(p.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise MissionError(f"{p}: not a readable plan file ({exc})") from exc
    if (
        not isinstance(data, dict)
        or data.get("fileType") != "Plan"
        or not isinstance(data.get("mission"), dict)
    ):
        raise MissionError(f"{p}: not a QGroundControl plan (fileType 'Plan' with a 'mission' object)")
    mission = data["mission"]
    raw_items = mission.get("items", [])
    if not isinstance(raw_items, list):
        raise MissionError(f"{p}: mission 'items' must be a list")
    items: list[Item] = []
    for k, raw in enumerate(raw_items):
        where = f"{p}: item {k}"
        if not isinstance(raw, dict):
            raise MissionError(f"{where}: not an object")
        if raw.get("type") != "SimpleItem":
            raise MissionError(f"{where}: only SimpleItem is supported, not {raw.get('type')!r}")
        raw_params = raw.get("params")
        if not isinstance(raw_params, list) or len(raw_params) != 7:
            raise MissionError(f"{where}: 'params' must be a list of 7 numbers")
        params = [_number(f"{where}: params[{j}]", v) for j, v in enumerate(raw_params)]
        if "command" not in raw:
            raise MissionError(f"{where}: no 'command'")
        autocontinue = raw.get("autoContinue", True)
        if not isinstance(autocontinue, bool):
            raise MissionError(f"{where}: autoContinue is {autocontinue!r}, not true or false")
        item = Item(
            seq=len(items), command=_integer(f"{where}: command", raw["command"]),
            frame=_integer(f"{where}: frame", raw.get("frame", FRAME_GLOBAL_REL)),
            params=(params[0], params[1], params[2], params[3]), lat=params[4], lon=params[5],
            alt=params[6], autocontinue=autocontinue,
        )  # fmt: skip
        if item.command == NAV_RETURN_TO_LAUNCH or item.command not in NAV_COMMANDS:
            item.lat = 0.0 if not math.isfinite(item.lat) else item.lat
            item.lon = 0.0 if not math.isfinite(item.lon) else item.lon
            item.alt = 0.0 if not math.isfinite(item.alt) else item.alt
        try:
            check_item(item)
        except MissionError as exc:
            raise MissionError(f"{p}: {exc}", exc.result) from exc
        items.append(item)
    if not items:
        raise MissionError(f"{p}: the mission has no items")
    home = mission.get("plannedHomePosition")
    if home is None:
        return items, None
    if not isinstance(home, list) or len(home) != 3:
        raise MissionError(f"{p}: plannedHomePosition must be [latitude, longitude, altitude]")
    lat, lon, alt = (_number(f"{p}: plannedHomePosition[{j}]", v) for j, v in enumerate(home))
    if not (-90.0 <= lat <= 90.0 and -180.0 <= lon <= 180.0 and math.isfinite(alt)):
        raise MissionError(f"{p}: plannedHomePosition {home} out of range")
    return items, (lat, lon, alt)


def write_plan(
    path: str | Path, items: list[Item], home: tuple[float, float, float], cruise: float = 5.0
) -> None:
    """Write ``items`` as a QGroundControl ``.plan`` file (version 1, mission version 2)."""
    out = []
    for i, it in enumerate(items):
        out.append(
            {
                "type": "SimpleItem", "autoContinue": it.autocontinue, "command": it.command,
                "doJumpId": i + 1, "frame": it.frame,
                "params": [None if not math.isfinite(v) else v for v in it.params] + [it.lat, it.lon, it.alt],
            }
        )  # fmt: skip
    data = {
        "fileType": "Plan", "version": 1, "groundStation": "heli-sitl",
        "geoFence": {"circles": [], "polygons": [], "version": 2},
        "rallyPoints": {"points": [], "version": 2},
        "mission": {
            "version": 2, "firmwareType": 12, "vehicleType": 4, "cruiseSpeed": cruise, "hoverSpeed": cruise,
            "globalPlanAltitudeMode": 1, "items": out, "plannedHomePosition": list(home),
        },
    }  # fmt: skip
    Path(path).write_text(json.dumps(data, indent=4) + "\n")


# ------------------------------------------------------------------------------------------------------
# straight-line tracking
# ------------------------------------------------------------------------------------------------------
@dataclass
class Track:
    """A reference point moving from ``a`` to ``b`` (NED [m]) at up to ``speed``, accel-limited.

    ``s`` is the distance travelled along the line, ``v`` the reference speed along it.
    """

    a: np.ndarray
    b: np.ndarray
    speed: float
    accel: float
    v_up: float
    v_dn: float
    s: float = 0.0
    v: float = 0.0
    acc: float = 0.0  # reference acceleration along the line [m/s^2]
    length: float = field(init=False)
    unit: np.ndarray = field(init=False)

    def __post_init__(self) -> None:
        d = self.b - self.a
        self.length = float(np.linalg.norm(d))
        self.unit = d / self.length if self.length > 1e-9 else np.zeros(3)
        # the start point and direction as floats for step (a track is never moved once made)
        self._a = tuple(np.asarray(self.a, dtype=float).tolist())
        self._unit = tuple(self.unit.tolist())
        # vertical speed limit scales the speed along a climbing or descending line
        if abs(self.unit[2]) > 1e-9:
            lim = self.v_up if self.unit[2] < 0 else self.v_dn
            self.speed = min(self.speed, lim / abs(self.unit[2]))

    def step(self, dt: float, v0: float | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Advance the reference by ``dt`` [s]; returns its position and velocity (NED)."""
        v_prev = self.v
        remaining = self.length - self.s
        v_brake = math.sqrt(max(2.0 * self.accel * remaining, 0.0))
        target = min(self.speed, v_brake)
        if self.v < target:
            self.v = min(target, self.v + self.accel * dt)
        else:
            self.v = max(target, self.v - self.accel * dt)
        self.s = min(self.length, self.s + self.v * dt)
        if self.s >= self.length:
            self.v = 0.0
        self.acc = (self.v - v_prev) / dt if dt > 0 else 0.0
        # elementwise in Python floats (the same products and sums as numpy's, fewer array operations)
        (a0, a1, a2), (u0, u1, u2), s, v = self._a, self._unit, self.s, self.v
        return np.array((a0 + u0 * s, a1 + u1 * s, a2 + u2 * s)), np.array((u0 * v, u1 * v, u2 * v))

    def accel_ned(self) -> np.ndarray:
        u0, u1, u2 = self._unit
        acc = self.acc
        return np.array((u0 * acc, u1 * acc, u2 * acc))

    @property
    def cruising(self) -> bool:
        """At the commanded speed on a mostly horizontal line (not accelerating or braking)."""
        return self.speed > 2.0 and self.v >= self.speed - 1e-9 and abs(self.unit[2]) < 0.5

    @property
    def done(self) -> bool:
        return self.s >= self.length

    def errors(self, p: np.ndarray) -> tuple[float, float]:
        """(cross-track [m], along-track [m]: ahead of the reference positive) of a position ``p``."""
        r = p - self.a
        along = float(r @ self.unit)
        cross = float(np.linalg.norm(r - along * self.unit))
        return cross, along - self.s
