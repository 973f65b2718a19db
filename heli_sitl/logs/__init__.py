"""Flight logs in: one entry point, :func:`read`, for every format, one
:class:`~heli_sitl.recording.Recording` out.

The format is chosen by content (magic bytes), the extension only where the content does not say
(text files): PX4 ULog (``.ulg``), DataFlash (ArduPilot ``.bin`` and text ``.log``, PX4 sdlog2
``.px4log``), MAVLink telemetry logs (``.tlog``) and the documented CSV. Commands in a log become
the paper's inputs through an input map (:mod:`heli_sitl.inputmap`): the one given, else the
vehicle file's ``[inputs]``, else the shipped default of the log's firmware.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

from heli_sitl import inputmap as im
from heli_sitl.logs.common import DEFAULT_RATE_HZ
from heli_sitl.recording import Recording, RecordingError

__all__ = ["DEFAULT_RATE_HZ", "FORMATS", "Format", "detect", "read"]


@dataclass(frozen=True)
class Format:
    """A log format: its name, its file name endings and how to tell it by its first bytes."""

    name: str
    extensions: tuple[str, ...]
    sniff: Callable[[bytes], bool]


def _is_tlog(head: bytes) -> bool:
    # 8-byte time stamp, then a MAVLink 1 (0xFE) or 2 (0xFD) frame
    return len(head) > 9 and head[8] in (0xFE, 0xFD)


def _is_text_dataflash(head: bytes) -> bool:
    return head.lstrip().startswith(b"FMT,")


def _is_text(head: bytes) -> bool:
    try:
        head.decode("utf-8")
    except UnicodeDecodeError:
        return False
    return b"\x00" not in head


FORMATS: tuple[Format, ...] = (
    Format("ulog", (".ulg",), lambda h: h.startswith(b"ULog\x01\x12\x35")),
    Format("dataflash", (".bin", ".px4log"), lambda h: h.startswith(b"\xa3\x95")),
    Format("dataflash-text", (".log",), _is_text_dataflash),
    Format("tlog", (".tlog",), _is_tlog),
    Format("csv", (".csv",), _is_text),
)
_BY_NAME = {f.name: f for f in FORMATS}


def detect(path: str | Path) -> str:
    """The format of a log file (a :data:`FORMATS` name); RecordingError when none fits."""
    p = Path(path)
    try:
        with p.open("rb") as fh:
            head = fh.read(4096)
    except FileNotFoundError:
        raise RecordingError(f"{path}: no such file") from None
    except OSError as exc:
        raise RecordingError(f"{path}: cannot read ({exc.strerror})") from None
    if not head:
        raise RecordingError(f"{path}: the file is empty")
    ext = p.suffix.lower()
    # content first; among the formats that the content fits, the one of the extension
    fits = [f for f in FORMATS if f.sniff(head)]
    for f in fits:
        if ext in f.extensions:
            return f.name
    binary = [f for f in fits if f.name not in ("csv", "tlog")]
    if binary:
        return binary[0].name
    if ext == ".tlog" and _is_tlog(head):
        return "tlog"
    if fits and fits[0].name == "tlog" and ext not in (".csv", ".txt"):
        return "tlog"
    if _is_text(head) and b"time_s" in head.split(b"\n", 1)[0]:
        return "csv"
    names = "PX4 ULog, DataFlash (.bin, .log, .px4log), MAVLink .tlog, the recording CSV"
    raise RecordingError(f"{path}: not a log format this tool reads ({names})")


def read(
    path: str | Path | Sequence[str | Path],
    *,
    inputs: im.InputMap | str | Path | None = None,
    states: str = "estimate",
    rate_hz: float = DEFAULT_RATE_HZ,
    min_duration_s: float = 0.0,
    average_inputs: bool = True,
) -> Recording:
    """Read one flight from ``path`` (several paths only for .tlog logs of one flight).

    ``inputs``: the input map (an :class:`~heli_sitl.inputmap.InputMap`, a shipped map's name or
    a TOML file), for ULog and DataFlash; default the shipped map of the log's firmware.
    ``states``: for .tlog, the SITL's ground truth (``"truth"``) or the autopilot's estimate.
    ``rate_hz``: the grid of ULog and DataFlash logs. ``min_duration_s``: refuse a recording whose
    longest segment is shorter. Raises :class:`~heli_sitl.recording.RecordingError` with one line.
    """
    from heli_sitl.logs import csv, dataflash, tlog, ulog

    paths = [path] if isinstance(path, str | Path) else list(path)
    if not paths:
        raise RecordingError("no log given")
    kinds = [detect(p) for p in paths]
    if len(paths) > 1 and any(k != "tlog" for k in kinds):
        raise RecordingError("several logs: only .tlog logs of one flight can be given together")
    if not (rate_hz > 0 and rate_hz <= 1000):
        raise RecordingError(f"rate {rate_hz} Hz: give a grid rate in (0, 1000] Hz")
    imap = _input_map(inputs)
    kind = kinds[0]
    if kind == "csv":
        rec = csv.read_csv(paths[0], min_duration_s=min_duration_s)
    elif kind == "tlog":
        rec = tlog.read_tlog(paths, states=states, average_inputs=average_inputs)
    elif kind == "ulog":
        rec = ulog.read_ulog(paths[0], imap, rate_hz)
    else:
        rec = dataflash.read_dataflash(paths[0], imap, rate_hz)
    if kind not in ("csv",) and min_duration_s > 0:
        longest = max(rec.time[b - 1] - rec.time[a] for a, b in rec.segments)
        if longest < min_duration_s:
            raise RecordingError(
                f"{rec.source}: too short to judge ({longest:.2f} s of contiguous flight, "
                f"at least {min_duration_s:.1f} s needed)"
            )
    rec.meta.setdefault("format", kind)
    return rec


def _input_map(inputs: im.InputMap | str | Path | None) -> im.InputMap | None:
    if inputs is None or isinstance(inputs, im.InputMap):
        return inputs
    try:
        return im.load(inputs)
    except im.InputMapError as exc:
        raise RecordingError(str(exc)) from None
