"""The MAVLink parameter protocol: list (streamed a value per frame), read, set; PX4's types.

Parameters are typed as PX4 types them: INT32 where PX4 has an integer, else REAL32. An INT32 value
travels bytewise in the float field (MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE, as PX4 and MAVSDK
do); a PARAM_SET is read by the type it names, so an integer parameter set as REAL32 (a float holding
an integral value, as MAVProxy sends it) is accepted as well as the bytewise INT32 MAVSDK sends.
"""

from __future__ import annotations

import struct
from typing import TYPE_CHECKING

from autopilot.params import BY_NAME, TABLE, ParamError
from heli_sitl.mavlink import mavlink

if TYPE_CHECKING:
    from autopilot.gcs.link import GcsLink

NAMES = [p.name for p in TABLE]
INDEX = {n: i for i, n in enumerate(NAMES)}
PARAMS_PER_FRAME = 1
REAL32, INT32 = mavlink.MAV_PARAM_TYPE_REAL32, mavlink.MAV_PARAM_TYPE_INT32
_INT_TYPES = {
    mavlink.MAV_PARAM_TYPE_UINT8: "<B", mavlink.MAV_PARAM_TYPE_INT8: "<b",
    mavlink.MAV_PARAM_TYPE_UINT16: "<H", mavlink.MAV_PARAM_TYPE_INT16: "<h",
    mavlink.MAV_PARAM_TYPE_UINT32: "<I", INT32: "<i",
}  # fmt: skip
_F = struct.Struct("<f")


def to_wire(name: str, value: float) -> tuple[float, int]:
    """(param_value, param_type) of a value: an INT32 as its bytes in the float field."""
    if BY_NAME[name].integer:
        return _F.unpack(struct.pack("<i", int(value)))[0], INT32
    return float(value), REAL32


def from_wire(value: float, kind: int) -> float:
    """The number a PARAM_SET carries, read by the type it names (integers bytewise)."""
    fmt = _INT_TYPES.get(kind)
    if fmt is None:
        return float(value)
    raw = _F.pack(value)
    size = struct.calcsize(fmt)
    return float(struct.unpack(fmt, raw[:size])[0])


def param_name(raw) -> str:
    if isinstance(raw, bytes):
        raw = raw.decode("ascii", "replace")
    return raw.split("\x00", 1)[0]


def send_value(link: GcsLink, i: int) -> None:
    name = NAMES[i]
    value, kind = to_wire(name, link.ap.params[name])
    link.send(link.mav.param_value_encode(name.encode(), value, kind, len(NAMES), i))


def stream(link: GcsLink) -> None:
    """Send the next PARAMS_PER_FRAME values of a requested parameter list to who asked for it."""
    if link.param_next is None:
        return
    end = min(link.param_next + PARAMS_PER_FRAME, len(NAMES))
    for addr in link.param_to:
        link.reply_to = addr
        for i in range(link.param_next, end):
            send_value(link, i)
    link.reply_to = None
    link.param_next = end
    if end == len(NAMES):
        link.param_next = 0 if link.param_then else None
        link.param_to, link.param_then = link.param_then, set()


def request_list(link: GcsLink, m) -> None:
    if link.param_next is None:
        link.param_next, link.param_to = 0, {link.reply_to}
    elif len(link.param_then) < link.stations_max:  # (answers go to accepted stations only)
        link.param_then.add(link.reply_to)


def request_read(link: GcsLink, m) -> None:
    name = param_name(m.param_id)
    if m.param_index >= 0:
        if m.param_index < len(NAMES):
            send_value(link, m.param_index)
        return
    if name in INDEX:
        send_value(link, INDEX[name])
    else:
        link.statustext(4, f"Unknown parameter {name}"[:50])


def param_set(link: GcsLink, m) -> None:
    """PARAM_SET: range-checked; the PARAM_VALUE echo carries the value in force (old one if refused)."""
    name = param_name(m.param_id)
    if name not in INDEX:
        link.statustext(4, f"Unknown parameter {name}"[:50])
        return
    try:
        link.ap.params.set(name, from_wire(m.param_value, m.param_type))
    except ParamError as exc:
        link.statustext(4, f"Param refused: {exc}"[:50])
    sender, link.reply_to = link.reply_to, None  # the echo to every station: all see the change
    send_value(link, INDEX[name])
    link.reply_to = sender


HANDLERS = {"PARAM_REQUEST_LIST": request_list, "PARAM_REQUEST_READ": request_read, "PARAM_SET": param_set}
