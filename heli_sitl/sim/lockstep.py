"""When simulated time advances: the lockstep rule, the start before the first answer, the pacing.

The SITL sends the frame of time ``pending_us`` and advances one period when the answer to it
arrives. A client silent for the re-send wait (0.2 s of wall time) gets the pending frame again,
same ``time_usec`` and content (:func:`resends_to`), except PX4: its ``simulator_mavlink`` would
take the copy as a new IMU sample with zero dt (``SimulatorMavlink::update_sensors``: the FIFO
sample's ``dt = time - timestamp_sample`` is 0; ``VehicleAngularVelocity`` drops a gyro FIFO sample
with dt 0, so no control output follows it, and ``VehicleIMU::UpdateAccel`` logs a "timestamp
error" for the repeated ``timestamp_sample``), and over TCP it has the first copy
already: PX4 is only slow, so the SITL waits. A PX4 client is known by the HEARTBEAT its simulator
module sends when it starts (``MAV_AUTOPILOT_PX4``).

An answer whose ``time_usec`` is an older frame's time (on a period boundary, before the
pending frame and within 1 s of it: a repeated answer, or the answer to a frame sent while
freewheeling) is stale: counted, not applied, time does not advance. Any other ``time_usec``
(the pending frame's, 0, or a time the SITL never sent) answers the pending frame.

Before a client's first answer the SITL freewheels (PX4's convention: its clock starts from the
frames) unless it was told to wait for the answer (``--no-freewheel``). ``--speed K`` holds
simulated time to K times the wall clock (:class:`Pacer`); a client slower than that runs slower,
and the pacing never races to catch up more than it fell behind.
"""

from __future__ import annotations

import time

from heli_sitl.compiled import kernel

STALE_WINDOW_US = 1_000_000
CATCH_UP_S = 0.02  # the most the pacing makes up after falling behind
CLIENT_UNKNOWN = -1  # no HEARTBEAT from the client yet (the bundled autopilot sends none)
MAV_AUTOPILOT_PX4 = 12


def resends_to(client_autopilot: int) -> bool:
    """Whether a silent client gets the pending frame again (all but PX4, see the module docstring)."""
    return client_autopilot != MAV_AUTOPILOT_PX4


@kernel
def is_stale(time_usec: int, pending_us: int, period_us: int) -> bool:
    """Whether an answer stamped ``time_usec`` is stale while frame ``pending_us`` is pending."""
    return (
        0 < time_usec < pending_us
        and time_usec % period_us == 0
        and pending_us - time_usec <= STALE_WINDOW_US
    )


class Pacer:
    """Simulated time held to ``speed`` times the wall clock (None: as fast as it goes), and the
    real-time factor achieved in lockstep."""

    def __init__(self, speed: float | None, period_us: int) -> None:
        self.speed = speed
        self.period_us = period_us
        self._wall = 0.0  # the wall time of simulated time _t_us
        self._t_us = 0
        self.lockstep_wall = 0.0  # wall seconds spent in lockstep

    def anchor(self, t_us: int) -> None:
        """Simulated time ``t_us`` is now (a client connected, lockstep began)."""
        self._wall, self._t_us = time.perf_counter(), t_us

    def due(self, t_us: int) -> float:
        """The wall time at which simulated time ``t_us`` is due (at speed 1 in freewheel at max)."""
        speed = self.speed or 1.0
        return self._wall + (t_us - self._t_us) * 1e-6 / speed

    def wait(self, t_us: int) -> None:
        """Sleep until simulated time ``t_us`` is due (no-op at --speed max); behind by more than
        CATCH_UP_S (a slow client, a stall), re-anchor instead of racing to catch up."""
        if self.speed is None:
            return
        due = self.due(t_us)
        now = time.perf_counter()
        if due > now:
            time.sleep(due - now)
        elif now - due > CATCH_UP_S:
            self._wall, self._t_us = now, t_us - self.period_us
