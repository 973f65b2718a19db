"""MAVLink 2 helpers of the SITL link: the ``common`` dialect, message encoding, the telemetry log.

Importing this module selects MAVLink 2 and the ``common`` dialect for pymavlink (it otherwise
loads the much larger ``all`` dialect).
"""

from __future__ import annotations

import os

os.environ["MAVLINK20"] = "1"
os.environ.setdefault("MAVLINK_DIALECT", "common")

import struct
from pathlib import Path
from typing import BinaryIO

from pymavlink.dialects.v20 import common as mavlink

# HIL_SENSOR_UPDATED_FLAGS
ACCEL_BITS = (
    mavlink.HIL_SENSOR_UPDATED_XACC | mavlink.HIL_SENSOR_UPDATED_YACC | mavlink.HIL_SENSOR_UPDATED_ZACC
)
GYRO_BITS = (
    mavlink.HIL_SENSOR_UPDATED_XGYRO | mavlink.HIL_SENSOR_UPDATED_YGYRO | mavlink.HIL_SENSOR_UPDATED_ZGYRO
)
MAG_BITS = mavlink.HIL_SENSOR_UPDATED_XMAG | mavlink.HIL_SENSOR_UPDATED_YMAG | mavlink.HIL_SENSOR_UPDATED_ZMAG
BARO_BITS = (
    mavlink.HIL_SENSOR_UPDATED_ABS_PRESSURE
    | mavlink.HIL_SENSOR_UPDATED_PRESSURE_ALT
    | mavlink.HIL_SENSOR_UPDATED_TEMPERATURE
)
ARMED = mavlink.MAV_MODE_FLAG_SAFETY_ARMED

MSG_HIL_SENSOR = mavlink.MAVLINK_MSG_ID_HIL_SENSOR
MSG_HIL_GPS = mavlink.MAVLINK_MSG_ID_HIL_GPS
MSG_HIL_STATE_QUATERNION = mavlink.MAVLINK_MSG_ID_HIL_STATE_QUATERNION
MSG_HIL_ACTUATOR_CONTROLS = mavlink.MAVLINK_MSG_ID_HIL_ACTUATOR_CONTROLS


def link(sysid: int, compid: int) -> mavlink.MAVLink:
    """A MAVLink 2 encoder/decoder that tolerates garbage (bad bytes become BAD_DATA messages)."""
    m = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=compid)
    m.robust_parsing = True
    return m


class TlogWriter:
    """A telemetry log as pymavlink writes it: each message prefixed by a big-endian uint64 time [us].

    The time is ``base_us`` plus the simulated time, so the log replays at simulated speed and
    its times are the SITL's clock.
    """

    def __init__(self, path: str | Path, base_us: int) -> None:
        self.path = Path(path)
        self._fh: BinaryIO = open(self.path, "wb")
        self.base_us = int(base_us)
        self._pack = struct.Struct(">Q").pack

    def write(self, t_us: int, buf: bytes) -> None:
        self._fh.write(self._pack(self.base_us + t_us))
        self._fh.write(buf)

    def close(self) -> None:
        if not self._fh.closed:
            self._fh.close()
