"""The MAVLink mission protocol for the three mission types: 0 mission, 1 geofence, 2 rally points.

Upload (MISSION_COUNT, MISSION_REQUEST_INT / MISSION_ITEM_INT, MISSION_ACK), download
(MISSION_REQUEST_LIST, MISSION_COUNT, MISSION_REQUEST_INT, MISSION_ITEM_INT), MISSION_CLEAR_ALL and
MISSION_SET_CURRENT. As in PX4 an upload is accepted in flight too; the new items replace the old at
the acknowledgement. Mission items are checked one by one as they arrive, a fence or rally set as a
whole (a polygon is only known complete at its last vertex); a refusal names the MAV_MISSION_RESULT.
"""

from __future__ import annotations

import time
from typing import TYPE_CHECKING

from autopilot import geofence as F
from autopilot import mission as M
from heli_sitl.mavlink import mavlink

if TYPE_CHECKING:
    from autopilot.gcs.link import GcsLink

MISSION, FENCE, RALLY = 0, 1, 2
# an upload is abandoned after UPLOAD_TIMEOUT s of simulated time AND UPLOAD_TIMEOUT_WALL_S wall seconds
# without an item; a request is repeated after 0.5 s simulated AND 0.25 s wall: ground stations answer in
# wall time, which is far apart in simulated time at --speed max
UPLOAD_TIMEOUT = 5.0
UPLOAD_TIMEOUT_WALL_S = 2.5


def stored(link: GcsLink, kind: int) -> list[M.Item]:
    ap = link.ap
    return {MISSION: ap.mission.items, FENCE: ap.fence.items, RALLY: ap.rally}[kind]


def _store(link: GcsLink, kind: int, items: list[M.Item]) -> None:
    ap = link.ap
    if kind == MISSION:
        ap.set_mission(items)
    elif kind == FENCE:
        ap.set_fence(items)
    else:
        ap.set_rally(items)


def _ack(link: GcsLink, src: tuple[int, int], result: int, kind: int) -> None:
    link.send(link.mav.mission_ack_encode(*src, result, kind))


def count(link: GcsLink, m) -> None:
    src = (m.get_srcSystem(), m.get_srcComponent())
    kind = getattr(m, "mission_type", 0)
    if kind not in (MISSION, FENCE, RALLY):
        _ack(link, src, mavlink.MAV_MISSION_UNSUPPORTED, kind)
        return
    if m.count == 0:
        try:
            _store(link, kind, [])
        except (M.MissionError, F.FenceError) as exc:
            _ack(link, src, exc.result, kind)
            return
        _ack(link, src, mavlink.MAV_MISSION_ACCEPTED, kind)
        return
    now = time.monotonic()
    link.upload = {
        "count": m.count, "kind": kind, "items": [], "t": link.ap.t, "t_req": link.ap.t, "wall": now,
        "wall_req": now, "src": src, "addr": link.reply_to,
    }  # fmt: skip
    link.send(link.mav.mission_request_int_encode(*src, 0, kind))


def item(link: GcsLink, m) -> None:
    up = link.upload
    kind = getattr(m, "mission_type", 0)
    if up is None or kind != up["kind"]:
        return
    n = len(up["items"])
    if m.seq != n:
        link.send(link.mav.mission_request_int_encode(*up["src"], n, kind))  # ask again for the one we need
        return
    frame = m.frame
    lat, lon = m.x * 1e-7, m.y * 1e-7
    if frame == M.FRAME_MISSION:
        lat, lon = 0.0, 0.0
    it = M.Item(
        seq=m.seq, command=m.command, frame=frame, params=(m.param1, m.param2, m.param3, m.param4),
        lat=lat, lon=lon, alt=m.z, autocontinue=bool(m.autocontinue),
    )  # fmt: skip
    if it.frame in (M.FRAME_GLOBAL, M.FRAME_GLOBAL_REL):
        it.frame = M.FRAME_GLOBAL_INT if it.frame == M.FRAME_GLOBAL else M.FRAME_GLOBAL_REL_INT
    if kind == MISSION:
        try:
            M.check_item(it)
        except M.MissionError as exc:
            link.upload = None
            link.statustext(4, f"Mission rejected: {exc}"[:50])
            _ack(link, up["src"], exc.result, kind)
            return
    up["items"].append(it)
    up["t"] = up["t_req"] = link.ap.t
    up["wall"] = up["wall_req"] = time.monotonic()
    if len(up["items"]) < up["count"]:
        link.send(link.mav.mission_request_int_encode(*up["src"], len(up["items"]), kind))
        return
    link.upload = None
    try:
        _store(link, kind, up["items"])
    except (M.MissionError, F.FenceError) as exc:
        link.statustext(4, f"{('Mission', 'Geofence', 'Rally')[kind]} rejected: {exc}"[:50])
        _ack(link, up["src"], exc.result, kind)
        return
    _ack(link, up["src"], mavlink.MAV_MISSION_ACCEPTED, kind)


def watch_upload(link: GcsLink) -> None:
    """Per frame while an upload runs: ask again for a lost item, give up after the timeout."""
    up = link.upload
    t = link.ap.t
    wall = time.monotonic()
    if t - up["t"] > UPLOAD_TIMEOUT and wall - up["wall"] > UPLOAD_TIMEOUT_WALL_S:
        link.upload = None
    elif t - up["t_req"] > 0.5 and wall - up["wall_req"] > 0.25:  # request or item lost: again
        up["t_req"], up["wall_req"] = t, wall
        link.reply_to = up["addr"]
        link.send(link.mav.mission_request_int_encode(*up["src"], len(up["items"]), up["kind"]))
        link.reply_to = None


def request_list(link: GcsLink, m) -> None:
    src = (m.get_srcSystem(), m.get_srcComponent())
    kind = m.mission_type
    if kind not in (MISSION, FENCE, RALLY):
        _ack(link, src, mavlink.MAV_MISSION_UNSUPPORTED, kind)
        return
    link.send(link.mav.mission_count_encode(*src, len(stored(link, kind)), kind))


def send_item(link: GcsLink, m) -> None:
    src = (m.get_srcSystem(), m.get_srcComponent())
    kind = m.mission_type
    if kind not in (MISSION, FENCE, RALLY):
        _ack(link, src, mavlink.MAV_MISSION_UNSUPPORTED, kind)
        return
    items = stored(link, kind)
    if not 0 <= m.seq < len(items):
        _ack(link, src, mavlink.MAV_MISSION_INVALID_SEQUENCE, kind)
        return
    it = items[m.seq]
    current = int(kind == MISSION and m.seq == link.ap.mission.current)
    link.send(
        link.mav.mission_item_int_encode(
            *src, it.seq, it.frame, it.command, current, int(it.autocontinue), *it.params,
            round(it.lat * 1e7), round(it.lon * 1e7), it.alt, kind,
        )
    )  # fmt: skip


def clear_all(link: GcsLink, m) -> None:
    src = (m.get_srcSystem(), m.get_srcComponent())
    kind = m.mission_type
    if kind in (MISSION, FENCE, RALLY):
        _store(link, kind, [])
    elif kind == mavlink.MAV_MISSION_TYPE_ALL:
        for k in (MISSION, FENCE, RALLY):
            _store(link, k, [])
    _ack(link, src, mavlink.MAV_MISSION_ACCEPTED, kind)


def set_current(link: GcsLink, m) -> None:
    result, why = link.ap.mission_set_current(m.seq)
    if result != 0:
        link.statustext(4, f"Set current denied: {why}")
    link.stream_now("mission_current")


HANDLERS = {
    "MISSION_COUNT": count, "MISSION_ITEM_INT": item, "MISSION_REQUEST_LIST": request_list,
    "MISSION_REQUEST_INT": send_item, "MISSION_REQUEST": send_item, "MISSION_CLEAR_ALL": clear_all,
    "MISSION_SET_CURRENT": set_current,
}  # fmt: skip
