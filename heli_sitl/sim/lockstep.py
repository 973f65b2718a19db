"""The lockstep rule: which answer advances simulated time.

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
"""

from __future__ import annotations

from heli_sitl.compiled import kernel

STALE_WINDOW_US = 1_000_000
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
