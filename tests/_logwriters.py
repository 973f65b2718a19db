"""Writers of real flight-log formats for the tests and benchmarks (not part of the package).

- :class:`ULogWriter`: PX4's ULog, written from the format's specification (PX4 docs, "ULog File
  Format": a 16-byte header with the magic ``ULog\\x01\\x12\\x35``, then messages of ``uint16 size,
  uint8 type`` and a payload: flag bits ``B``, formats ``F`` (``name:type field;...``), info ``I``,
  parameters ``P``, subscriptions ``A`` and data ``D`` with the message id first and the
  ``uint64 timestamp`` [us] as the first field). pyulog 1.3 has ``ULog.write_ulog``, but it
  serialises a ULog it has parsed (there is no public way to build one) and packs sample by
  sample in Python, too slow for a 20-minute log; records here are packed with numpy and
  interleaved in time order as PX4's logger writes them.
- :class:`DataFlashWriter`: ArduPilot's DataFlash, from its documentation (the ``LogStructure.h``
  format characters; records ``0xA3 0x95 type payload``; the ``FMT`` record, type 128, ``BBnNZ``:
  type, length, name[4], format[16], labels[64]), in the binary form and in the text ``.log``
  form (``NAME, v1, v2, ...`` lines after ``FMT`` lines).
"""

from __future__ import annotations

import struct
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

ULOG_MAGIC = b"ULog\x01\x12\x35"
ULOG_TYPES = {
    "int8_t": "i1",
    "uint8_t": "u1",
    "int16_t": "<i2",
    "uint16_t": "<u2",
    "int32_t": "<i4",
    "uint32_t": "<u4",
    "int64_t": "<i8",
    "uint64_t": "<u8",
    "float": "<f4",
    "double": "<f8",
    "bool": "u1",
    "char": "S1",
}


def _msg(kind: str, payload: bytes) -> bytes:
    return struct.pack("<HB", len(payload), ord(kind)) + payload


class ULogWriter:
    """Build a ULog file: formats, info, parameters, then topics of arrays (time-ordered on write)."""

    def __init__(self, start_us: int = 0) -> None:
        self.start_us = int(start_us)
        self.formats: dict[str, list[tuple[str, str]]] = {}
        self.info: list[bytes] = []
        self.params: list[bytes] = []
        self.topics: list[tuple[str, int, np.ndarray]] = []  # (name, multi_id, records)

    def format(self, name: str, fields: Sequence[tuple[str, str]]) -> None:
        """A message format: fields (type, name), ``timestamp`` first (added when missing)."""
        fields = list(fields)
        if not fields or fields[0][1] != "timestamp":
            fields.insert(0, ("uint64_t", "timestamp"))
        self.formats[name] = fields

    def add_info(self, key: str, value: str | int) -> None:
        if isinstance(value, str):
            k = f"char[{len(value.encode())}] {key}".encode()
            self.info.append(_msg("I", bytes([len(k)]) + k + value.encode()))
        else:
            k = f"int32_t {key}".encode()
            self.info.append(_msg("I", bytes([len(k)]) + k + struct.pack("<i", value)))

    def add_param(self, name: str, value: int | float) -> None:
        if isinstance(value, int):
            k = f"int32_t {name}".encode()
            self.params.append(_msg("P", bytes([len(k)]) + k + struct.pack("<i", value)))
        else:
            k = f"float {name}".encode()
            self.params.append(_msg("P", bytes([len(k)]) + k + struct.pack("<f", value)))

    def _dtype(self, name: str) -> np.dtype:
        out = []
        for typ, fname in self.formats[name]:
            base = typ.split("[")[0]
            n = int(typ.split("[")[1].rstrip("]")) if "[" in typ else 0
            dt = ULOG_TYPES[base]
            out.append((fname, dt, (n,)) if n else (fname, dt))
        return np.dtype(out)

    def data(self, name: str, t_us: np.ndarray, values: Mapping[str, np.ndarray], multi_id: int = 0) -> None:
        """Samples of a topic: ``values`` by field name (arrays for array fields), 0 when absent."""
        dt = self._dtype(name)
        rec = np.zeros(len(t_us), dtype=dt)
        rec["timestamp"] = np.asarray(t_us, dtype=np.uint64)
        for k, v in values.items():
            rec[k] = v
        self.topics.append((name, multi_id, rec))

    def write(self, path: str | Path) -> None:
        out = bytearray(ULOG_MAGIC + bytes([1]) + struct.pack("<Q", self.start_us))
        out += _msg("B", bytes(8) + bytes(8) + bytes(24))
        for name, fields in self.formats.items():
            out += _msg("F", (name + ":" + "".join(f"{t} {f};" for t, f in fields)).encode())
        for b in self.info + self.params:
            out += b
        blocks = []
        for msg_id, (name, multi_id, rec) in enumerate(self.topics):
            out += _msg("A", struct.pack("<BH", multi_id, msg_id) + name.encode())
            size = rec.dtype.itemsize + 2
            head = np.zeros(len(rec), dtype=[("size", "<u2"), ("type", "u1"), ("id", "<u2")])
            head["size"], head["type"], head["id"] = size, ord("D"), msg_id
            raw = np.empty((len(rec), 5 + rec.dtype.itemsize), dtype=np.uint8)
            raw[:, :5] = head.view(np.uint8).reshape(len(rec), 5)
            raw[:, 5:] = rec.view(np.uint8).reshape(len(rec), rec.dtype.itemsize)
            blocks.append((rec["timestamp"].astype(np.int64), raw))
        # interleave all records by time stamp (stable: topics in order at equal stamps)
        ts = np.concatenate([b[0] for b in blocks]) if blocks else np.zeros(0, np.int64)
        which = np.concatenate([np.full(len(b[0]), i) for i, b in enumerate(blocks)]) if blocks else ts
        order = np.lexsort((which, ts))
        sizes = np.array([b[1].shape[1] for b in blocks])
        rec_size = sizes[which[order]]
        dest = np.concatenate([[0], np.cumsum(rec_size)[:-1]])
        body = np.empty(int(rec_size.sum()), dtype=np.uint8)
        pos = np.empty(len(order), dtype=np.int64)
        pos[order] = dest
        for i, (_, raw) in enumerate(blocks):
            d = pos[which == i]  # this topic's records, in their own order
            body[d[:, None] + np.arange(raw.shape[1])] = raw
        Path(path).write_bytes(bytes(out) + body.tobytes())


# --- DataFlash -------------------------------------------------------------------------------------

DF_HEAD = b"\xa3\x95"
DF_TYPES = {
    "b": "b",
    "B": "B",
    "h": "h",
    "H": "H",
    "i": "i",
    "I": "I",
    "f": "f",
    "d": "d",
    "n": "4s",
    "N": "16s",
    "Z": "64s",
    "c": "h",
    "C": "H",
    "e": "i",
    "E": "I",
    "L": "i",
    "M": "B",
    "q": "q",
    "Q": "Q",
}
DF_SCALE = {"c": 100.0, "C": 100.0, "e": 100.0, "E": 100.0, "L": 1e7}


class DataFlashWriter:
    """Build a DataFlash log: message definitions (name, format, labels), then records."""

    def __init__(self) -> None:
        self.defs: dict[str, tuple[int, str, list[str]]] = {}
        self.records: list[tuple[int, str, tuple]] = []  # (time_us, name, values)
        self.define("FMT", "BBnNZ", "Type,Length,Name,Format,Columns", msg_type=128)

    def define(self, name: str, fmt: str, labels: str, msg_type: int | None = None) -> None:
        t = msg_type if msg_type is not None else 129 + len(self.defs)
        self.defs[name] = (t, fmt, labels.split(","))

    def add(self, name: str, time_us: int, *values: object) -> None:
        self.records.append((int(time_us), name, values))

    def add_many(self, name: str, columns: Sequence[np.ndarray]) -> None:
        """Records of one message from columns (the first is TimeUS)."""
        cols = [np.asarray(c) for c in columns]
        for row in zip(*cols, strict=True):
            self.add(name, int(row[0]), *row)

    def _pack(self, name: str, values: tuple) -> bytes:
        t, fmt, _ = self.defs[name]
        vals = []
        for ch, v in zip(fmt, values, strict=True):
            if ch in "nNZ":
                v = v.encode() if isinstance(v, str) else bytes(v)
            elif ch in DF_SCALE:
                v = round(float(v) * DF_SCALE[ch])
            elif ch in "fd":
                v = float(v)
            else:
                v = int(v)
            vals.append(v)
        return DF_HEAD + bytes([t]) + struct.pack("<" + "".join(DF_TYPES[c] for c in fmt), *vals)

    def _fmt_records(self) -> list[tuple[str, tuple]]:
        out = []
        for name, (t, fmt, labels) in self.defs.items():
            length = 3 + struct.calcsize("<" + "".join(DF_TYPES[c] for c in fmt))
            out.append(("FMT", (t, length, name, fmt, ",".join(labels))))
        return out

    def write(self, path: str | Path) -> None:
        """The binary form (``.bin``)."""
        out = bytearray()
        for name, vals in self._fmt_records():
            out += self._pack(name, vals)
        for _, name, vals in sorted(self.records, key=lambda r: r[0]):
            out += self._pack(name, vals)
        Path(path).write_bytes(bytes(out))

    def write_text(self, path: str | Path) -> None:
        """The text form (``.log``): one comma-separated line per record."""
        lines = []
        for _, (t, length, name, fmt, labels) in self._fmt_records():
            lines.append(f"FMT, {t}, {length}, {name}, {fmt}, {labels}")
        for _, name, vals in sorted(self.records, key=lambda r: r[0]):
            _, fmt, _ = self.defs[name]
            cells = []
            for ch, v in zip(fmt, vals, strict=True):
                cells.append(str(v) if ch in "nNZ" else repr(float(v)) if ch in "fdcCeEL" else str(int(v)))
            lines.append(", ".join([name, *cells]))
        Path(path).write_text("\n".join(lines) + "\n")
