"""The dialect, set up once: MAVLink 2, pymavlink's ``common`` message set, the ids and flags used here.

Importing this module selects MAVLink 2 and the ``common`` dialect for pymavlink (it otherwise
loads the much larger ``all`` dialect); every module of the project that speaks MAVLink imports
the dialect from here (``from heli_sitl.mavlink import mavlink``).
"""

from __future__ import annotations

import os

os.environ["MAVLINK20"] = "1"
os.environ.setdefault("MAVLINK_DIALECT", "common")

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

MSG_HEARTBEAT = mavlink.MAVLINK_MSG_ID_HEARTBEAT
MSG_STATUSTEXT = mavlink.MAVLINK_MSG_ID_STATUSTEXT
MSG_COMMAND_LONG = mavlink.MAVLINK_MSG_ID_COMMAND_LONG
MSG_RAW_RPM = mavlink.MAVLINK_MSG_ID_RAW_RPM
MSG_HIL_SENSOR = mavlink.MAVLINK_MSG_ID_HIL_SENSOR
MSG_HIL_GPS = mavlink.MAVLINK_MSG_ID_HIL_GPS
MSG_HIL_STATE_QUATERNION = mavlink.MAVLINK_MSG_ID_HIL_STATE_QUATERNION
MSG_HIL_ACTUATOR_CONTROLS = mavlink.MAVLINK_MSG_ID_HIL_ACTUATOR_CONTROLS

# HIL_SENSOR fields_updated (HIL_SENSOR_UPDATED_FLAGS)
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
PRESSURE_ALT_BIT = mavlink.HIL_SENSOR_UPDATED_PRESSURE_ALT
ARMED = mavlink.MAV_MODE_FLAG_SAFETY_ARMED  # the armed bit of HIL_ACTUATOR_CONTROLS.mode (128)
LOCKSTEP_FLAG = mavlink.HIL_ACTUATOR_CONTROLS_FLAGS_LOCKSTEP


def crc_extra(msg_id: int) -> int:
    """The CRC extra byte of message ``msg_id`` (KeyError for an id the dialect does not know)."""
    return mavlink.mavlink_map[msg_id].crc_extra


def crc_extra_table() -> np.ndarray:
    """CRC extra of every message id of the dialect, -1 for unknown ids (indexed by id)."""
    table = np.full(max(mavlink.mavlink_map) + 1, -1, dtype=np.int16)
    for i, cls in mavlink.mavlink_map.items():
        table[i] = cls.crc_extra
    return table


CRC_EXTRAS = crc_extra_table()


def link(sysid: int, compid: int) -> mavlink.MAVLink:
    """A pymavlink MAVLink 2 object of the dialect (message constructors, the reference decoder),
    tolerant of garbage (bad bytes become BAD_DATA messages)."""
    m = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=compid)
    m.robust_parsing = True
    return m
