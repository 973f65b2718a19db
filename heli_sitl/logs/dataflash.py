"""DataFlash logs, read with pymavlink's DFReader: ArduPilot's ``.bin`` and its text ``.log`` form,
and PX4's older sdlog2 ``.px4log`` (the same FMT-described records).

ArduPilot (time stamps ``TimeUS``): ``ATT`` (Roll, Pitch, Yaw [deg]) -> phi theta psi; ``IMU``
(instance 0: GyrX..Z [rad/s] -> p q r, AccX..Z [m/s^2] -> a_x a_y a_z); ``XKF1`` (EKF3, core 0;
else ``NKF1``, EKF2: VN VE VD, PN PE PD) -> the NED velocity (with the attitude, u v w) and
position; ``ARM`` / ``EV`` (armed 10, disarmed 11, landed 18, not landed 28) -> the flight
segments; ``RPM`` / ``HELI`` -> ``extra["rotor_rpm"]``. Inputs through the input map from any
field by its name ``MSG.Field`` (``RATE.ROut``, ``CTUN.ThO``, ``RCOU.C1``); a map whose swashplate
geometry is ``"log"`` takes it from ``H_SW_TYPE``, ``H_SW_PHANG``, ``H_SW_COL_DIR`` and the
``SERVOn_FUNCTION``/``_TRIM``/``_REVERSED`` parameters.

PX4 sdlog2 (time from the ``TIME`` records): ``ATT`` (q, rates), ``IMU``, ``LPOS`` (X Y Z, VX VY
VZ), ``STAT`` (ArmS) and ``LAND`` (Landed); the aliases ``setpoint.roll/pitch/yaw/thrust`` are
``ATTC`` (actuator_controls_0), so the PX4 input maps read these logs too.

The vehicle must be a helicopter: ArduPilot's firmware string and ``Frame:`` message
(``MSG``/``VER``) with ``FRAME_CLASS`` or ``Q_ENABLE``; PX4's ``MAV_TYPE`` and ``SYS_AUTOSTART``.
"""

from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np

from heli_sitl import inputmap as im
from heli_sitl.logs import common as C
from heli_sitl.logs import grid as G
from heli_sitl.recording import Recording, RecordingError

MAGIC = b"\xa3\x95"
DEG = math.pi / 180.0
_FIELD = re.compile(r"^([A-Z0-9_]+)\.([A-Za-z0-9_]+)$")
PX4_ARMED_STATES = (2, 3)  # sdlog2 STAT.ArmS: ARMED, ARMED_ERROR
SD_SETPOINT = {"roll": "ATTC.Roll", "pitch": "ATTC.Pitch", "yaw": "ATTC.Yaw", "thrust": "ATTC.Thrust"}
EV_ARMED, EV_DISARMED, EV_LANDED, EV_NOT_LANDED = 10, 11, 18, 28
REQUIRED = ("attitude", "body rates", "velocity")


def _wanted(what: str, px4: bool) -> str:
    ap = {"attitude": "ATT", "body rates": "IMU gyro", "velocity": "XKF1 or NKF1"}
    sd = {"attitude": "ATT", "body rates": "IMU or ATT rates", "velocity": "LPOS"}
    return f"no {(sd if px4 else ap)[what]} records"


class _Log:
    """The messages of the types asked for, as :class:`~heli_sitl.logs.common.Topic` per type."""

    def __init__(self, path: str, where: str) -> None:
        from pymavlink import DFReader

        try:
            self.binary = _is_binary(path)
            if self.binary:
                self.log = _indexed(DFReader)(path, zero_time_base=True)
            else:
                self.log = DFReader.DFReader_text(path, zero_time_base=True)
        except Exception as exc:
            raise RecordingError(
                f"{where}: not a readable DataFlash log ({type(exc).__name__}: {exc})"
            ) from None
        self.where = where
        self.names = {f.name for f in self.log.formats.values()} if hasattr(self.log, "formats") else set()

    def read(
        self, fields: dict[str, set[str]]
    ) -> tuple[dict[str, C.Topic], dict[str, float], list[str], dict]:
        """Topics of ``fields`` (type -> field names), the parameters, the text messages and the
        version record."""
        if self.binary:
            return self._read_binary(fields)
        return self._read_records(fields)

    def _read_records(
        self, fields: dict[str, set[str]]
    ) -> tuple[dict[str, C.Topic], dict[str, float], list[str], dict]:
        """Record by record through DFReader (the text form)."""
        want = set(fields) | {"PARM", "MSG", "VER"}
        rows: dict[str, list[list[float]]] = {k: [] for k in fields}
        stamps: dict[str, list[float]] = {k: [] for k in fields}
        cols = {k: sorted(v) for k, v in fields.items()}
        params: dict[str, float] = {}
        texts: list[str] = []
        ver: dict = {}
        log = self.log
        log.rewind()
        while True:
            try:
                m = log.recv_match(type=list(want))
            except Exception as exc:
                raise RecordingError(
                    f"{self.where}: unreadable DataFlash record ({type(exc).__name__}: {exc})"
                ) from None
            if m is None:
                break
            kind = m.get_type()
            if kind == "PARM":
                params[str(m.Name)] = float(m.Value)
                continue
            if kind == "MSG":
                texts.append(str(m.Message))
                continue
            if kind == "VER":
                ver = m.to_dict()
                continue
            if kind not in rows or (kind in INSTANCED and _instance(m) != 0):
                continue
            us = getattr(m, "TimeUS", None)
            stamps[kind].append(us * 1e-6 if us is not None else float(m._timestamp))
            rows[kind].append([_num(getattr(m, c, math.nan)) for c in cols[kind]])
        topics = {}
        for k in fields:
            if stamps[k]:
                arr = np.array(rows[k], dtype=float).reshape(len(stamps[k]), -1)
                topics[k] = C.Topic(k, np.array(stamps[k]), {c: arr[:, i] for i, c in enumerate(cols[k])})
        return topics, params, texts, ver

    def _records(self, name: str):
        """All records of one message type of a binary log, decoded at once (numpy, from
        DFReader's index of record offsets and the FMT's struct): (records, format) or None."""
        fmt = next((f for f in self.log.formats.values() if f.name == name), None)
        if fmt is None or not self.log.offsets[fmt.type]:
            return None
        buf = np.frombuffer(self.log.data_map, dtype=np.uint8)
        offs = np.asarray(self.log.offsets[fmt.type], dtype=np.int64)
        offs = offs[offs + fmt.len <= len(buf)]
        dtype = np.dtype([(f"f{i}", _NP[c]) for i, c in enumerate(_struct_codes(fmt.msg_struct))])
        if dtype.itemsize != fmt.len - 3:
            raise RecordingError(f"{self.where}: the FMT of {name} does not match its length")
        raw = np.ascontiguousarray(buf[offs[:, None] + 3 + np.arange(dtype.itemsize)])
        return raw.view(dtype).ravel(), fmt, offs

    def _read_binary(
        self, fields: dict[str, set[str]]
    ) -> tuple[dict[str, C.Topic], dict[str, float], list[str], dict]:
        params: dict[str, float] = {}
        texts: list[str] = []
        ver: dict = {}
        got = self._records("PARM")
        if got is not None:
            rec, fmt, _ = got
            ni, vi = fmt.columns.index("Name"), fmt.columns.index("Value")
            for n, v in zip(rec[f"f{ni}"], rec[f"f{vi}"], strict=True):
                params[n.split(b"\0")[0].decode("ascii", "replace")] = float(v)
        got = self._records("MSG")
        if got is not None:
            rec, fmt, _ = got
            mi = fmt.columns.index("Message")
            texts = [m.split(b"\0")[0].decode("utf-8", "replace") for m in rec[f"f{mi}"]]
        got = self._records("VER")
        if got is not None:
            rec, fmt, _ = got
            for i, c in enumerate(fmt.columns):
                v = rec[f"f{i}"][-1]
                ver[c] = v.split(b"\0")[0].decode("utf-8", "replace") if isinstance(v, bytes) else v.item()
        time_src = None
        topics: dict[str, C.Topic] = {}
        for name, flds in fields.items():
            got = self._records(name)
            if got is None:
                continue
            rec, fmt, offs = got
            cols = {c: self._column(rec, fmt, c) for c in flds if c in fmt.columns}
            keep = np.ones(len(rec), dtype=bool)
            if name in INSTANCED:
                inst = next((c for c in ("I", "C", "Inst", "Instance") if c in fmt.columns), None)
                if inst is not None:
                    keep = self._column(rec, fmt, inst) == 0
            if "TimeUS" in fmt.columns:
                t = self._column(rec, fmt, "TimeUS") * 1e-6
            else:  # sdlog2: the time of the latest TIME record before each record
                if time_src is None:
                    time_src = self._time_records()
                t_offs, t_us = time_src
                j = np.searchsorted(t_offs, offs) - 1
                t = np.where(j >= 0, t_us[np.maximum(j, 0)] if len(t_us) else 0.0, np.nan) * 1e-6
                keep &= j >= 0
            topics[name] = C.Topic(name, t[keep], {c: v[keep] for c, v in cols.items()})
        return topics, params, texts, ver

    @staticmethod
    def _column(rec: np.ndarray, fmt, c: str) -> np.ndarray:
        i = fmt.columns.index(c)
        x = rec[f"f{i}"].astype(float)
        m = fmt.msg_mults[i]
        return x * m if m is not None else x

    def _time_records(self) -> tuple[np.ndarray, np.ndarray]:
        got = self._records("TIME")
        if got is None:
            return np.zeros(0, np.int64), np.zeros(0)
        rec, fmt, offs = got
        return offs, self._column(rec, fmt, "StartTime")


_NP = {
    "b": "i1", "B": "u1", "h": "<i2", "H": "<u2", "i": "<i4", "I": "<u4", "f": "<f4", "d": "<f8",
    "q": "<i8", "Q": "<u8", "e": "<f2", "4s": "S4", "16s": "S16", "64s": "S64",
}  # fmt: skip
INSTANCED = ("IMU", "XKF1", "NKF1", "RPM")


def _struct_codes(msg_struct: str) -> list[str]:
    return re.findall(r"\d+s|[a-zA-Z]", msg_struct.lstrip("<"))


def _indexed(DFReader):
    """DFReader's binary reader with its index of the records (formats, offsets per type) but
    without its clock search, which parses every record: the records are decoded here by type
    (:meth:`_Log._records`), with their own ``TimeUS`` or sdlog2's ``TIME`` records."""

    class Indexed(DFReader.DFReader_binary):
        def init_clock(self) -> None:
            self.clock = None

    return Indexed


def _is_binary(path: str) -> bool:
    with open(path, "rb") as fh:
        return fh.read(2) == MAGIC


def _instance(m) -> int:
    for key in ("I", "C", "Inst", "Instance"):
        v = getattr(m, key, None)
        if v is not None:
            return int(v)
    return 0


def _num(v) -> float:
    try:
        return float(v)
    except (TypeError, ValueError):
        return math.nan


def _fields_of(log: _Log, name: str) -> set[str]:
    fmt = next((f for f in log.log.formats.values() if f.name == name), None)
    return set(fmt.columns) if fmt is not None else set()


def read_dataflash(
    path: str | Path, inputs: im.InputMap | None = None, rate_hz: float = C.DEFAULT_RATE_HZ
) -> Recording:
    """A recording from a DataFlash log (see the module docstring)."""
    where = str(path)
    log = _Log(str(path), where)
    names = log.names
    present = {n: _fields_of(log, n) for n in names}
    px4 = (
        "LPOS" in names or "ATTC" in names or ("TIME" in names and "StartTime" in present.get("TIME", set()))
    )
    _, params, texts, ver = log.read({})
    firmware = ""
    frame_msg = next((s for s in texts if s.startswith("Frame:")), "")
    if ver.get("FWS"):
        firmware = str(ver["FWS"])
    elif texts:
        firmware = next(
            (s for s in texts if s.startswith("Ardu") or "Heli" in s or s.startswith("Blimp")), ""
        )
    if "SYS_AUTOSTART" in params or "FwGit" in ver:
        px4 = True
    meta: dict = {"format": "px4log (sdlog2)" if px4 else "dataflash"}
    if px4:
        meta["firmware"] = f"PX4 {str(ver.get('FwGit', ''))[:8]}".strip()
        meta["hardware"] = str(ver.get("Arch", ""))
        kind = C.px4_kind(params)
    else:
        meta["firmware"] = firmware
        kind = C.ardupilot_kind(firmware, params, frame_msg)
    meta["vehicle"] = kind.what
    if kind.helicopter is False:
        raise kind.refusal(where, _no_flight_note(log, px4, names))
    if kind.helicopter is None:
        meta.setdefault("warnings", []).append("the log does not say what the vehicle is")
    if inputs is None:
        inputs = im.load("px4-helicopter" if px4 else "ardupilot-tradheli")
    try:
        if inputs.swashplate_from_log and inputs.swashplate is None:
            sp = im.swashplate_px4(params) if px4 else im.swashplate_ardupilot(params)
            inputs = inputs.with_swashplate(sp)
        if any(isinstance(c.curve, str) for c in inputs.channels):
            from heli_sitl.logs.ulog import resolve_map

            inputs = resolve_map(inputs, params, meta)
    except im.InputMapError as exc:
        raise RecordingError(f"{where}: input map {inputs.name!r}: {exc}") from None
    spec = _px4_spec(present) if px4 else _ardupilot_spec(present)
    missing = [
        f"{what} ({_wanted(what, px4)})" for what, got in spec.items() if got is None and what in REQUIRED
    ]
    src_names: dict[str, tuple[str, str]] = {}
    for s in inputs.sources:
        name = SD_SETPOINT.get(s.split(".", 1)[1], "") if (px4 and s.startswith("setpoint.")) else s
        m = _FIELD.match(name)
        if not m or m.group(2) not in present.get(m.group(1), set()):
            missing.append(f"input source {s}" + (f" ({name})" if name != s else ""))
        else:
            src_names[s] = (m.group(1), m.group(2))
    fields: dict[str, set[str]] = {}
    for got in spec.values():
        if got is not None:
            fields.setdefault(got[0], set()).update(got[1])
    for msg, fld in src_names.values():
        fields.setdefault(msg, set()).add(fld)
    for msg, flds in _flight_fields(present, px4).items():
        fields.setdefault(msg, set()).update(flds)
    ref_map = None
    if inputs.uses_swashplate:  # the setpoints too, to check the swashplate against them
        ref_map = im.load("px4-helicopter" if px4 else "ardupilot-tradheli")
        if px4:
            ref_map = resolve_map_px4(ref_map, params)
        ref_names = {}
        for s in ref_map.sources:
            name = SD_SETPOINT.get(s.split(".", 1)[1], "") if (px4 and s.startswith("setpoint.")) else s
            m = _FIELD.match(name)
            if m and m.group(2) in present.get(m.group(1), set()):
                ref_names[s] = (m.group(1), m.group(2))
        if len(ref_names) == len(ref_map.sources):
            for msg, fld in ref_names.values():
                fields.setdefault(msg, set()).add(fld)
        else:
            ref_map = None
    rpm = next(
        (
            (m, f)
            for m, f in (("RPM", "rpm1"), ("RPM", "RPM"), ("HELI", "ERRPM"))
            if f in present.get(m, set())
        ),
        None,
    )
    if rpm:
        fields.setdefault(rpm[0], set()).add(rpm[1])
    topics, _, _, _ = log.read(fields) if not missing else ({}, {}, [], {})
    if not missing:  # declared by FMT but without records
        for what in REQUIRED:
            got = spec[what]
            if got is not None and (got[0] not in topics or len(topics[got[0]]) < 2):
                missing.append(f"{what} (no {got[0]} records)")
        for s, (msg, _) in src_names.items():
            if msg not in topics or len(topics[msg]) < 2:
                missing.append(f"input source {s} (no {msg} records)")
    if missing:
        unstated = " (and the log does not say what the vehicle is)" if kind.helicopter is None else ""
        raise RecordingError(f"{where}: missing in the log: {'; '.join(_grouped(missing))}{unstated}")
    period = 1.0 / rate_hz
    att_msg, att_f = spec["attitude"]  # type: ignore[misc]
    vel_msg, vel_f = spec["velocity"]  # type: ignore[misc]
    need = [att_msg, vel_msg, *(m for m, _ in src_names.values())]
    t0 = max(topics[m].t[0] for m in need)
    t1 = min(topics[m].t[-1] for m in need)
    if not t1 > t0 + 2 * period:
        raise RecordingError(f"{where}: the attitude, velocity and input records do not overlap in time")
    t = G.uniform_grid(G.aligned(t0 + period, period), t1 - period, period)
    chans: dict[str, np.ndarray] = {}
    att = topics[att_msg]
    if att_f[0] == "q1" or att_f[0] == "qw":
        q = C.quaternion_mean(att.t, att.cols(*att_f), t, period)
        chans.update(C.attitude_states(q))
    else:  # Euler angles: unwrapped heading, averaged
        e = att.cols(*att_f) * (DEG if not px4 else 1.0)
        e[:, 2] = np.unwrap(e[:, 2])
        phi, theta, psi = G.bin_mean(att.t, e, t, period).T
        chans.update(phi=phi, theta=theta, psi=psi)
    rate_msg, rate_f = spec["body rates"]  # type: ignore[misc]
    chans["p"], chans["q"], chans["r"] = G.bin_mean(
        topics[rate_msg].t, topics[rate_msg].cols(*rate_f), t, period
    ).T
    vel = G.bin_mean(topics[vel_msg].t, topics[vel_msg].cols(*vel_f), t, period)
    pos_msg, pos_f = spec["position"] if spec.get("position") else (None, ())
    if pos_msg is not None and pos_msg in topics:
        chans["x_n"], chans["y_n"], chans["z_n"] = G.bin_mean(
            topics[pos_msg].t, topics[pos_msg].cols(*pos_f), t, period
        ).T
    uvw = C.body_velocity(vel, chans["phi"], chans["theta"], chans["psi"])
    chans["u"], chans["v"], chans["w"] = uvw.T
    accel = None
    acc = spec.get("accelerometer")
    if acc is not None and acc[0] in topics:
        accel = G.bin_mean(topics[acc[0]].t, topics[acc[0]].cols(*acc[1]), t, period)
    srcs = {s: (topics[m].t, topics[m].fields[f]) for s, (m, f) in src_names.items()}
    U = C.inputs_on_grid(inputs, srcs, t, period)
    meta["input_map"] = inputs.name or inputs.describe()
    if ref_map is not None:
        ref_src = {s: (topics[m].t, topics[m].fields[f]) for s, (m, f) in ref_names.items()}
        ref = C.inputs_on_grid(ref_map, ref_src, t, period)
        what = "actuator controls (ATTC)" if px4 else "rate-controller outputs and collective (RATE, CTUN)"
        C.check_swashplate(inputs, srcs, ref, t, period, where, what)
    flying, why = _flight(topics, t, px4, meta)
    extra: dict[str, np.ndarray] = {"armed": flying.astype(float)}
    if rpm and rpm[0] in topics:
        extra["rotor_rpm"] = G.bin_mean(topics[rpm[0]].t, topics[rpm[0]].cols(rpm[1]), t, period)[:, 0]
    C.check_inputs(U, inputs, meta)
    return C.build_recording(t, U, chans, accel, flying, period, where, meta, extra, why)


def resolve_map_px4(imap: im.InputMap, params: dict) -> im.InputMap:
    from heli_sitl.logs.ulog import resolve_map

    return resolve_map(imap, params, {})


def _grouped(missing: list[str]) -> list[str]:
    """'input source a (why); input source b (why)' -> 'inputs a, b (why)'."""
    out: list[str] = []
    by_why: dict[str, list[str]] = {}
    for m in missing:
        if m.startswith("input source ") and m.endswith(")") and " (" in m:
            src, why = m[len("input source ") : -1].split(" (", 1)
            by_why.setdefault(why, []).append(src)
        else:
            out.append(m)
    out += [f"inputs {', '.join(srcs)} ({why})" for why, srcs in by_why.items()]
    return out


def _ardupilot_spec(present: dict[str, set[str]]) -> dict[str, tuple[str, tuple[str, ...]] | None]:
    def pick(options: list[tuple[str, tuple[str, ...]]]) -> tuple[str, tuple[str, ...]] | None:
        return next(((m, f) for m, f in options if set(f) <= present.get(m, set())), None)

    return {
        "attitude": pick([("ATT", ("Roll", "Pitch", "Yaw"))]),
        "body rates": pick([("IMU", ("GyrX", "GyrY", "GyrZ")), ("IMU", ("GyroX", "GyroY", "GyroZ"))]),
        "velocity": pick([("XKF1", ("VN", "VE", "VD")), ("NKF1", ("VN", "VE", "VD"))]),
        "position": pick([("XKF1", ("PN", "PE", "PD")), ("NKF1", ("PN", "PE", "PD"))]),
        "accelerometer": pick([("IMU", ("AccX", "AccY", "AccZ"))]),
    }


def _px4_spec(present: dict[str, set[str]]) -> dict[str, tuple[str, tuple[str, ...]] | None]:
    def pick(options: list[tuple[str, tuple[str, ...]]]) -> tuple[str, tuple[str, ...]] | None:
        return next(((m, f) for m, f in options if set(f) <= present.get(m, set())), None)

    return {
        "attitude": pick([("ATT", ("qw", "qx", "qy", "qz")), ("ATT", ("Roll", "Pitch", "Yaw"))]),
        "body rates": pick(
            [("IMU", ("GyroX", "GyroY", "GyroZ")), ("ATT", ("RollRate", "PitchRate", "YawRate"))]
        ),
        "velocity": pick([("LPOS", ("VX", "VY", "VZ"))]),
        "position": pick([("LPOS", ("X", "Y", "Z"))]),
        "accelerometer": pick([("IMU", ("AccX", "AccY", "AccZ"))]),
    }


def _flight_fields(present: dict[str, set[str]], px4: bool) -> dict[str, set[str]]:
    out: dict[str, set[str]] = {}
    if px4:
        if "ArmS" in present.get("STAT", set()):
            out["STAT"] = {"ArmS"}
        if "Landed" in present.get("LAND", set()):
            out["LAND"] = {"Landed"}
        return out
    if "ArmState" in present.get("ARM", set()):
        out["ARM"] = {"ArmState"}
    if "Id" in present.get("EV", set()):
        out["EV"] = {"Id"}
    return out


def _flight(topics: dict[str, C.Topic], t: np.ndarray, px4: bool, meta: dict) -> tuple[np.ndarray, str]:
    armed = landed = None
    if px4:
        if "STAT" in topics:
            st = topics["STAT"]
            armed = (st.t, np.isin(st.fields["ArmS"], PX4_ARMED_STATES).astype(float)[:, None])
        if "LAND" in topics:
            landed = (topics["LAND"].t, topics["LAND"].cols("Landed"))
    else:
        if "ARM" in topics:
            armed = (topics["ARM"].t, topics["ARM"].cols("ArmState"))
        if "EV" in topics:
            ev = topics["EV"]
            ids = ev.fields["Id"]
            a = np.isin(ids, (EV_ARMED, EV_DISARMED))
            if armed is None and a.any():
                armed = (ev.t[a], (ids[a] == EV_ARMED).astype(float)[:, None])
            ld = np.isin(ids, (EV_LANDED, EV_NOT_LANDED))
            if ld.any():
                landed = (ev.t[ld], (ids[ld] == EV_LANDED).astype(float)[:, None])
    if armed is None and landed is None:
        meta.setdefault("warnings", []).append("no arming or landing records: all of the log taken as flight")
    return C.flight_mask(t, armed, landed)


def _no_flight_note(log: _Log, px4: bool, names: set[str]) -> str:
    """'; it also holds no flight (...)' when the arming and landing records say so."""
    present = {n: _fields_of(log, n) for n in names}
    fields = _flight_fields(present, px4)
    if not fields:
        return ""
    topics, _, _, _ = log.read(fields)
    stamps = [tp.t for tp in topics.values() if len(tp)]
    if not stamps:
        return ""
    t = G.uniform_grid(min(s[0] for s in stamps), max(s[-1] for s in stamps), 0.1)
    flying, why = _flight(topics, t, px4, {})
    return f"; it also holds no flight ({why})" if not flying.any() else ""
