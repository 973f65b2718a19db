"""What the lockstep summary of a flight with the bundled autopilot may show on a busy machine."""

from __future__ import annotations


def stale_answers_explained(s: dict) -> bool:
    """Whether every stale answer in the SITL's summary ``s`` has a cause that loses no frame: the
    SITL re-sends a frame whose answer has not come within 0.2 s of wall time (a busy machine can
    delay one) and the autopilot answers the copy again, stale; frames sent while free-wheeling
    before the first answer are answered late, stale; one answer may be in flight at the stop."""
    return s["stale_answers"] <= s["freewheel_steps"] + s["resends"] + 1
