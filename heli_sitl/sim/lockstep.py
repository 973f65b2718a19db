"""The lockstep rule: which answer advances simulated time.

The SITL sends the frame of time ``pending_us`` and advances one period when the answer to it
arrives. An answer whose ``time_usec`` is an older frame's time (on a period boundary, before the
pending frame and within 1 s of it: a repeated answer, or the answer to a frame sent while
freewheeling) is stale: counted, not applied, time does not advance. Any other ``time_usec``
(the pending frame's, 0, or a time the SITL never sent) answers the pending frame.
"""

from __future__ import annotations

from heli_sitl.compiled import kernel

STALE_WINDOW_US = 1_000_000


@kernel
def is_stale(time_usec: int, pending_us: int, period_us: int) -> bool:
    """Whether an answer stamped ``time_usec`` is stale while frame ``pending_us`` is pending."""
    return (
        0 < time_usec < pending_us
        and time_usec % period_us == 0
        and pending_us - time_usec <= STALE_WINDOW_US
    )
