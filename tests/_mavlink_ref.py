"""pymavlink as the reference encoder of the MAVLink tests: its own ``pack``, the sequence advanced."""

from __future__ import annotations

from heli_sitl.mavlink.dialect import link, mavlink

__all__ = ["link", "mavlink", "ref_pack"]


def ref_pack(mav: mavlink.MAVLink, msg: mavlink.MAVLink_message) -> bytes:
    """``msg`` packed by pymavlink with ``mav`` (its framing, not ours), advancing ``mav.seq``."""
    buf = msg.pack(mav)
    mav.seq = (mav.seq + 1) & 0xFF
    return bytes(buf)
