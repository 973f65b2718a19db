"""The scheduler of the SITL's message rates: which message (or sample, or record) is due in a frame.

Every periodic thing of a frame is a stream with an interval and the simulated time it is next due,
both whole microseconds, in one int64 record (:data:`SCHEDULE`): the messages HEARTBEAT (1 Hz),
HIL_GPS (the GPS rate, or as asked), RAW_RPM (10 Hz), HIL_STATE_QUATERNION on the link (off until
asked) and in the tlog (``--tlog``), the magnetometer and barometer samples of HIL_SENSOR, and the
zenoh state and summary. An interval of 0 is a stream that is off.

The one rule (:func:`due`): a stream is due in the frame at ``t`` when ``t`` has reached its next
time; its next time then moves on by one interval, or to ``t`` plus one interval if that is still
not after ``t`` (a stream turned on late, or an interval shorter than the frame, does not
race to catch up). A changed interval (``MAV_CMD_SET_MESSAGE_INTERVAL``, :meth:`Schedule.set`)
takes effect from the next frame, on whole multiples of the interval, so that two streams of the
same interval fall on the same frames. The scheduler knows times only: what a stream sends is the
frame's (:mod:`heli_sitl.sim.frame`), who changes an interval the commands' (:mod:`commands`).
"""

from __future__ import annotations

import numpy as np

from heli_sitl.compiled import kernel
from heli_sitl.sim.layout import Record

STREAMS = ("heartbeat", "gps", "rpm", "state", "state_log", "mag", "baro", "zenoh_state", "zenoh_sim")
N_STREAMS = len(STREAMS)
(
    HEARTBEAT, GPS, RPM, STATE, STATE_LOG, MAG, BARO, ZENOH_STATE, ZENOH_SIM,
) = range(N_STREAMS)  # fmt: skip
SCHEDULE = Record("Schedule", np.int64, interval=N_STREAMS, next=N_STREAMS)
SC = SCHEDULE.offsets


@kernel
def due(sched: np.ndarray, stream: int, t_us: int) -> bool:
    """Whether ``stream`` is due in the frame at ``t_us`` (``sched``: a ``SCHEDULE`` record); if it
    is, its next time moves on."""
    iv = sched[SC.interval + stream]
    if iv <= 0 or t_us < sched[SC.next + stream]:
        return False
    nxt = sched[SC.next + stream] + iv
    sched[SC.next + stream] = nxt if nxt > t_us else t_us + iv
    return True


class Schedule:
    """The streams of one SITL: their intervals and next times, read and changed by name."""

    def __init__(self, mem: np.ndarray | None = None) -> None:
        self.buf = SCHEDULE.flat(SCHEDULE.new()) if mem is None else mem
        self.rec = self.buf.view(SCHEDULE.dtype)

    def start(self, name: str, interval_us: int | None, first_us: int = 0) -> None:
        """Stream ``name`` every ``interval_us`` from ``first_us`` (None or 0: off)."""
        k = STREAMS.index(name)
        self.buf[SC.interval + k] = interval_us or 0
        self.buf[SC.next + k] = first_us

    def set(self, name: str, interval_us: int | None, t_us: int, period_us: int) -> None:
        """A new interval for ``name`` while the frame at ``t_us`` is pending: from the next frame
        on, on whole multiples of the interval (None: off)."""
        first = t_us + period_us
        if interval_us:
            first = -(-first // interval_us) * interval_us
        self.start(name, interval_us, first)

    def interval(self, name: str) -> int | None:
        """The interval of ``name`` [us], None when it is off."""
        return int(self.buf[SC.interval + STREAMS.index(name)]) or None

    def is_due(self, name: str, t_us: int) -> bool:
        """:func:`due` by name (Python callers)."""
        return bool(due(self.buf, STREAMS.index(name), t_us))
