"""The SITL's commands: what a ``COMMAND_LONG`` addressed to it does, and the result it is answered.

``MAV_CMD_SET_MESSAGE_INTERVAL`` (HIL_STATE_QUATERNION and HIL_GPS) changes a stream of the
scheduler (:mod:`schedule`); ``MAV_CMD_INJECT_FAILURE`` (the five sensor units) starts or clears a
fault (:mod:`faults`) or the GPS receiver's own fix loss (:mod:`sensors`). Anything else is
unsupported. The commands change only those: never the vehicle, its inputs or the clock.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

from heli_sitl.mavlink import dialect as D
from heli_sitl.mavlink.dialect import mavlink
from heli_sitl.sim.faults import FaultSet
from heli_sitl.sim.schedule import Schedule
from heli_sitl.sim.sensors import Sensors

DEFAULT_STATE_INTERVAL_US = 20000  # HIL_STATE_QUATERNION when asked with interval 0: 50 Hz
DEFAULT_GPS_INTERVAL_US = 200000  # HIL_GPS when asked with interval 0: 5 Hz

FAILURE_UNITS = {
    mavlink.FAILURE_UNIT_SENSOR_GYRO: "gyro",
    mavlink.FAILURE_UNIT_SENSOR_ACCEL: "accel",
    mavlink.FAILURE_UNIT_SENSOR_MAG: "mag",
    mavlink.FAILURE_UNIT_SENSOR_BARO: "baro",
    mavlink.FAILURE_UNIT_SENSOR_GPS: "gps",
}
FAILURE_TYPES = {
    mavlink.FAILURE_TYPE_OK: None,
    mavlink.FAILURE_TYPE_OFF: "off",
    mavlink.FAILURE_TYPE_STUCK: "stuck",
    mavlink.FAILURE_TYPE_WRONG: "wrong",
}
_STREAM_OF = {D.MSG_HIL_STATE_QUATERNION: "state", D.MSG_HIL_GPS: "gps"}


class Commands:
    """The commands of one SITL (system id ``sysid``); ``announce(text)`` is told what a command
    did (the server makes it a STATUSTEXT)."""

    def __init__(
        self,
        sysid: int,
        period_us: int,
        schedule: Schedule,
        faults: FaultSet,
        sensors: Sensors,
        announce: Callable[[str], None],
    ) -> None:
        self.sysid = sysid
        self.period_us = period_us
        self.schedule = schedule
        self.faults = faults
        self.sensors = sensors
        self.announce = announce

    def for_us(self, msg: Any) -> bool:
        """Whether ``msg`` (a COMMAND_LONG) is addressed to this SITL (system 0 is everyone)."""
        return msg.target_system in (0, self.sysid)

    def handle(self, msg: Any, t_us: int) -> int:
        """Carry out the COMMAND_LONG ``msg`` while the frame at ``t_us`` is pending; the result."""
        if msg.command == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL:
            return self.set_interval(msg.param1, msg.param2, t_us)
        if msg.command == mavlink.MAV_CMD_INJECT_FAILURE:
            return self.inject_failure(msg.param1, msg.param2, t_us * 1e-6)
        return mavlink.MAV_RESULT_UNSUPPORTED

    def set_interval(self, msg_id: float, interval_us: float, t_us: int) -> int:
        """MAV_CMD_SET_MESSAGE_INTERVAL: interval in simulated time, rounded to whole frames (0: the
        default, -1: off)."""
        if not (math.isfinite(msg_id) and math.isfinite(interval_us)):
            return mavlink.MAV_RESULT_DENIED
        stream = _STREAM_OF.get(int(msg_id))
        if stream is None:
            return mavlink.MAV_RESULT_DENIED
        if interval_us < 0:
            value: int | None = None
        elif interval_us == 0:
            value = DEFAULT_STATE_INTERVAL_US if stream == "state" else DEFAULT_GPS_INTERVAL_US
        else:
            value = max(1, round(interval_us / self.period_us)) * self.period_us
        self.schedule.set(stream, value, t_us, self.period_us)
        return mavlink.MAV_RESULT_ACCEPTED

    def inject_failure(self, unit_id: float, type_id: float, t: float) -> int:
        """MAV_CMD_INJECT_FAILURE: OK, OFF, STUCK and WRONG of the five sensor units."""
        unit = FAILURE_UNITS.get(int(unit_id)) if math.isfinite(unit_id) else None
        if unit is None or not math.isfinite(type_id) or int(type_id) not in FAILURE_TYPES:
            return mavlink.MAV_RESULT_UNSUPPORTED
        kind = FAILURE_TYPES[int(type_id)]
        if unit == "gps" and kind in (None, "off"):  # the receiver's own fix loss
            self.sensors.gps_failed = kind == "off"
            self.faults.command(unit, None, t)
        else:
            self.faults.command(unit, kind, t)
        self.announce(f"fault injected: {unit} {kind}" if kind else f"fault cleared: {unit}")
        return mavlink.MAV_RESULT_ACCEPTED
