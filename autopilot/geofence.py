"""Geofence and rally points, as the MAVLink mission protocol carries them (mission types 1 and 2).

Fence items (MAV_CMD): NAV_FENCE_POLYGON_VERTEX_INCLUSION 5001 / _EXCLUSION 5002 (param1: the
polygon's vertex count; consecutive items form one polygon), NAV_FENCE_CIRCLE_INCLUSION 5003 /
_EXCLUSION 5004 (param1: radius [m]), NAV_FENCE_RETURN_POINT 5000. Rally points: NAV_RALLY_POINT 5100.
As in PX4, a position is inside the fence when it lies in at least one inclusion area (if there is
any) and in no exclusion area; GF_MAX_HOR_DIST and GF_MAX_VER_DIST (0: off) bound the distance from
home and the height above it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from autopilot import mission as M

POLY_IN, POLY_OUT, CIRCLE_IN, CIRCLE_OUT, RETURN_POINT = 5001, 5002, 5003, 5004, 5000
RALLY_POINT = 5100
FENCE_COMMANDS = {POLY_IN, POLY_OUT, CIRCLE_IN, CIRCLE_OUT, RETURN_POINT}


def _inside_polygon(n: float, e: float, poly: np.ndarray) -> bool:
    """Even-odd rule for a horizontal point in a polygon of NED vertices (rows n, e)."""
    inside = False
    k = len(poly)
    for i in range(k):
        n1, e1 = poly[i]
        n2, e2 = poly[(i + 1) % k]
        if (e1 > e) != (e2 > e) and n < (n2 - n1) * (e - e1) / (e2 - e1) + n1:
            inside = not inside
    return inside


@dataclass
class Fence:
    """The uploaded fence: the items as sent and the areas in NED about the estimator's origin."""

    items: list[M.Item] = field(default_factory=list)
    polygons: list[tuple[bool, np.ndarray]] = field(default_factory=list)  # (inclusion, vertices n, e)
    circles: list[tuple[bool, float, float, float]] = field(default_factory=list)  # (inclusion, n, e, r)

    @property
    def empty(self) -> bool:
        return not self.polygons and not self.circles

    def inside(self, n: float, e: float) -> bool:
        has_inclusion = any(inc for inc, _ in self.polygons) or any(c[0] for c in self.circles)
        in_inclusion = False
        for inc, poly in self.polygons:
            hit = _inside_polygon(n, e, poly)
            if hit and not inc:
                return False
            in_inclusion |= hit and inc
        for inc, cn, ce, r in self.circles:
            hit = math.hypot(n - cn, e - ce) <= r
            if hit and not inc:
                return False
            in_inclusion |= hit and inc
        return in_inclusion or not has_inclusion


class FenceError(ValueError):
    """A fence upload that cannot be used; ``result`` is the MAV_MISSION_RESULT."""

    def __init__(self, message: str, result: int = 1) -> None:
        super().__init__(message)
        self.result = result


def check_fence_items(items: list[M.Item]) -> None:
    """Raise FenceError when the items are not a well-formed fence (PX4 refuses the upload then)."""
    i = 0
    while i < len(items):
        it = items[i]
        if it.command not in FENCE_COMMANDS:
            raise FenceError(f"fence item {i}: command {it.command} is no fence item", 3)
        for v in (it.lat, it.lon):
            if not math.isfinite(v) or abs(v) > 180.0:
                raise FenceError(f"fence item {i}: position invalid", 10)
        if it.command in (POLY_IN, POLY_OUT):
            count = int(it.params[0]) if math.isfinite(it.params[0]) else 0
            if count < 3 or i + count > len(items):
                raise FenceError(f"fence item {i}: a polygon needs 3 or more vertices", 6)
            if any(items[j].command != it.command for j in range(i, i + count)):
                raise FenceError(f"fence item {i}: polygon vertices interrupted", 6)
            i += count
            continue
        if it.command in (CIRCLE_IN, CIRCLE_OUT) and not (math.isfinite(it.params[0]) and it.params[0] >= 0):
            raise FenceError(f"fence item {i}: circle radius invalid", 6)
        i += 1


def build_fence(items: list[M.Item], to_ned) -> Fence:
    """A :class:`Fence` of checked items; ``to_ned(lat, lon)`` gives (n, e) about the origin."""
    f = Fence(items=list(items))
    i = 0
    while i < len(items):
        it = items[i]
        if it.command in (POLY_IN, POLY_OUT):
            count = int(it.params[0])
            pts = np.array([to_ned(items[j].lat, items[j].lon) for j in range(i, i + count)])
            f.polygons.append((it.command == POLY_IN, pts))
            i += count
            continue
        if it.command in (CIRCLE_IN, CIRCLE_OUT):
            n, e = to_ned(it.lat, it.lon)
            f.circles.append((it.command == CIRCLE_IN, n, e, float(it.params[0])))
        i += 1
    return f


def check_rally_items(items: list[M.Item]) -> None:
    for i, it in enumerate(items):
        if it.command != RALLY_POINT:
            raise FenceError(f"rally item {i}: command {it.command} is no rally point", 3)
        if (
            not all(math.isfinite(v) for v in (it.lat, it.lon, it.alt))
            or abs(it.lat) > 90
            or abs(it.lon) > 180
        ):
            raise FenceError(f"rally item {i}: position invalid", 10)
