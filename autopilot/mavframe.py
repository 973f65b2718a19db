"""MAVLink 2 framing of telemetry messages without pymavlink's message objects.

:class:`Framer` packs one message type from its field values (in the order of pymavlink's
``<name>_encode``) into the bytes ``<name>_encode(...).pack(mav)`` gives on an unsigned link: the
payload in wire order, framed by ``heli_sitl.mavlink.framing.frame_v2`` with ``mav``'s sequence
number and ids (the sequence number is read, not advanced, as ``pack`` does). Signed links keep
pymavlink's packing (the signature needs its state).
"""

from __future__ import annotations

import inspect
import struct
from typing import Any

from heli_sitl.mavlink import mavlink
from heli_sitl.mavlink.framing import frame_v2


class Framer:
    """Packs messages of the pymavlink class ``cls`` (fields given as to its ``_encode``)."""

    def __init__(self, cls: type[mavlink.MAVLink_message]) -> None:
        self.cls = cls
        self.msg_id: int = cls.id
        self._crc_extra: int = cls.crc_extra
        self._payload = struct.Struct(cls.unpacker.format)
        names = list(cls.fieldnames)
        # the extension fields' defaults, as the constructor supplies them when they are left out
        params = list(inspect.signature(cls.__init__).parameters.values())[1:]
        if [p.name for p in params] != names:
            raise ValueError(f"{cls.__name__}: constructor parameters differ from the fields")
        self._required = sum(p.default is inspect.Parameter.empty for p in params)
        self._defaults = tuple(p.default for p in params[self._required :])
        length = dict(zip(cls.ordered_fieldnames, cls.array_lengths, strict=True))
        self._order = tuple(names.index(n) for n in cls.ordered_fieldnames)
        self._arrays = tuple(length[names[i]] > 0 for i in self._order)
        # the fast case: wire order is the encode order and every field a scalar
        self._direct = self._order == tuple(range(len(names))) and not any(self._arrays)

    def pack(self, mav: mavlink.MAVLink, *fields: Any) -> bytes:
        """The frame of one message with ``fields``; omitted trailing extension fields take their
        defaults."""
        n = len(fields)
        if n < self._required:
            raise TypeError(f"{self.cls.__name__}: {self._required} fields needed, {n} given")
        if n < self._required + len(self._defaults):
            fields = fields + self._defaults[n - self._required :]
        if self._direct:
            payload = self._payload.pack(*fields)
        else:
            args: list = []
            for i, is_array in zip(self._order, self._arrays, strict=True):
                if is_array:
                    args.extend(fields[i])
                else:
                    args.append(fields[i])
            payload = self._payload.pack(*args)
        return frame_v2(mav.seq, mav.srcSystem, mav.srcComponent, self.msg_id, self._crc_extra, payload)

    def message(self, *fields: Any) -> mavlink.MAVLink_message:
        """The pymavlink message with ``fields`` (for a signed link)."""
        return self.cls(*fields)
