"""The one MAVLink layer of the project, shared by the SITL, the autopilot and the log readers.

- :mod:`~heli_sitl.mavlink.dialect`: MAVLink 2 and the ``common`` dialect set up once; message
  ids, ``HIL_SENSOR`` field bits, the armed flag, CRC extras.
- :mod:`~heli_sitl.mavlink.framing`: the one framing routine (compiled), the byte writers, and
  ``pack``/``frame_v2`` for Python callers; :class:`~heli_sitl.mavlink.framing.Sender`.
- :mod:`~heli_sitl.mavlink.stream`: the one checked stream decoder (``scan``, ``StreamDecoder``).
- :mod:`~heli_sitl.mavlink.codecs`: the hot codecs of the lockstep (HIL_SENSOR, HIL_GPS,
  HIL_STATE_QUATERNION, HIL_ACTUATOR_CONTROLS, RAW_RPM, HEARTBEAT).
- :mod:`~heli_sitl.mavlink.tlog`: telemetry-log writing.

Tests check every codec byte for byte against pymavlink (tests/test_mavlink.py).
"""

from heli_sitl.mavlink.dialect import mavlink

__all__ = ["mavlink"]
