"""Telemetry logs as pymavlink writes and reads them: each frame prefixed by a big-endian uint64
time [us]."""

from __future__ import annotations

import struct
from pathlib import Path
from typing import BinaryIO

TLOG_STAMP = struct.Struct(">Q")


class TlogWriter:
    """A telemetry log; each frame is stamped ``base_us`` plus the time given (the SITL gives its
    simulated time, so the log replays at simulated speed and its times are the SITL's clock)."""

    def __init__(self, path: str | Path, base_us: int) -> None:
        self.path = Path(path)
        self._fh: BinaryIO = open(self.path, "wb")
        self.base_us = int(base_us)
        self._pack = TLOG_STAMP.pack

    def write(self, t_us: int, buf: bytes) -> None:
        self._fh.write(self._pack(self.base_us + t_us))
        self._fh.write(buf)

    def write_raw(self, data: bytes) -> None:
        """Stamped frames already laid out (stamp, frame, stamp, frame, ...)."""
        self._fh.write(data)

    def close(self) -> None:
        if not self._fh.closed:
            self._fh.close()
