"""The flight log a ground station downloads (LOG_REQUEST_LIST / LOG_DATA): a ULog file in memory.

ULog is PX4's log format (docs.px4.io, "ULog File Format"): a 16-byte header (magic ``ULog``, 0x01
0x12 0x35, version 1, start time [us]), a flag-bits message, then messages each with a 3-byte header
(uint16 size, uint8 type): ``I`` information, ``F`` a topic's format, ``A`` a subscription, ``D`` data.
The autopilot logs from boot (PX4's SDLOG_MODE 1) the topic ``vehicle_state`` at LOG_RATE_HZ of
simulated time; the buffer is bounded (MAX_BYTES), past which the oldest rows are no longer kept.
"""

from __future__ import annotations

import struct

from autopilot.estimator import P0, V0

LOG_RATE_HZ = 10.0
MAX_BYTES = 16 << 20
TOPIC = "vehicle_state"
FIELDS = (
    ("uint64_t", "timestamp"), ("float", "x"), ("float", "y"), ("float", "z"), ("float", "vx"),
    ("float", "vy"), ("float", "vz"), ("float", "roll"), ("float", "pitch"), ("float", "yaw"),
    ("float", "height"),
    ("uint32_t", "custom_mode"), ("uint8_t", "armed"), ("uint8_t", "phase"),
)  # fmt: skip
_ROW = struct.Struct("<HQ10fIBB")  # msg_id, then the fields in order
MSG_ID = 0


def _msg(kind: bytes, body: bytes) -> bytes:
    return struct.pack("<HB", len(body), kind[0]) + body


class ULogBuffer:
    """The session's log: the definitions once, then a data row per ``record``."""

    def __init__(self, t0_us: int = 0) -> None:
        head = b"ULog\x01\x12\x35" + b"\x01" + struct.pack("<Q", t0_us)
        flags = _msg(b"B", bytes(8) + bytes(8) + bytes(24))
        info = b"".join(
            _msg(b"I", bytes([len(k)]) + k + v)
            for k, v in ((b"char[8] sys_name", b"heli-ap "), (b"char[10] ver_hw", b"HELI_SITL "))
        )
        fmt = f"{TOPIC}:" + "".join(f"{t} {n};" for t, n in FIELDS)
        defs = _msg(b"F", fmt.encode()) + _msg(b"A", struct.pack("<BH", 0, MSG_ID) + TOPIC.encode())
        self.data = bytearray(head + flags + info + defs)
        self._header = len(self.data)
        self._next_t = 0.0
        self.rows = 0

    def record(self, ap) -> None:
        """Append the autopilot's state as a row when one is due (simulated time)."""
        if ap.t < self._next_t or not ap.est.initialised:
            return
        self._next_t = ap.t + 1.0 / LOG_RATE_HZ
        if len(self.data) > MAX_BYTES:
            return
        x = ap.est.x.tolist()
        phi, theta, psi = ap.est.euler()
        state = (ap.height(), int(ap.mode), int(ap.armed), int(ap.phase))
        body = _ROW.pack(MSG_ID, ap.t_us, *x[P0 : P0 + 3], *x[V0 : V0 + 3], phi, theta, psi, *state)
        self.data += struct.pack("<HB", len(body), ord("D")) + body
        self.rows += 1
