"""The GCS link (docs/gcs.md), one module per part: ``link`` (socket, poll, dispatch), ``streams``
(telemetry, each at its rate), ``commands`` (COMMAND_LONG / COMMAND_INT), ``missions`` (the mission,
geofence and rally protocol), ``params`` (the parameter protocol), ``setpoints`` (offboard, sticks,
follow target) and ``logs`` (log download)."""

from autopilot.core import ACCEPTED, DENIED, FAILED
from autopilot.gcs.link import GcsLink
from autopilot.modes import decode

__all__ = ["ACCEPTED", "DENIED", "FAILED", "GcsLink", "decode"]
