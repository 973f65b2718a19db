"""PX4 ULog (``.ulg``), read with pyulog (the definitions; the data section indexed by a compiled
scan of its message headers and decoded topic by topic with numpy, or by pyulog where damaged).

Topics (instance 0; time stamps ``timestamp_sample`` where the topic has it, else ``timestamp``):

- ``vehicle_attitude`` (q, body to NED) -> phi theta psi; with ``vehicle_local_position`` (x y z,
  vx vy vz, NED) -> x_n y_n z_n and the body velocity u v w;
- ``sensor_combined``'s gyro -> p q r, and its accelerometer -> a_x a_y a_z (the IMU's own
  samples, each the mean over its ``*_integral_dt`` before its stamp, so placed at the middle of
  that interval); else ``vehicle_angular_velocity`` and ``vehicle_acceleration`` (low-passed by
  PX4: ``meta["rates"]`` says how much lag that adds);
- ``actuator_armed`` (armed) and ``vehicle_land_detected`` (landed) -> the flight segments;
  ``rpm`` -> ``extra["rotor_rpm"]``;
- the inputs through the input map (:mod:`heli_sitl.inputmap`), from any field of the log by its
  name ``topic.field`` (``actuator_servos.control[2]``), or from the aliases ``setpoint.roll``,
  ``setpoint.pitch``, ``setpoint.yaw`` (``vehicle_torque_setpoint.xyz[i]``, PX4 1.14 on, else
  ``actuator_controls_0.control[i]``), ``setpoint.thrust`` (``-vehicle_thrust_setpoint.xyz[2]``,
  else ``actuator_controls_0.control[3]``) and ``tail`` (``actuator_motors.control[1]`` with
  ``CA_AIRFRAME`` 10, ``actuator_servos.control[0]`` with 11). A map whose swashplate geometry or
  collective curve is ``"log"`` takes it from ``CA_SP0_*``, ``CA_SV_CSn_TRIM`` and
  ``CA_HELI_PITCH_C0..4``.

The vehicle must be a helicopter (``vehicle_status.is_vtol`` and ``vehicle_type``, ``MAV_TYPE``,
``CA_AIRFRAME``, ``SYS_AUTOSTART``): any other is refused with what it is.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from heli_sitl import inputmap as im
from heli_sitl.compiled import kernel
from heli_sitl.logs import common as C
from heli_sitl.logs import grid as G
from heli_sitl.recording import Recording, RecordingError

MAGIC = b"ULog\x01\x12\x35"
STATE_TOPICS = (
    "vehicle_attitude",
    "vehicle_angular_velocity",
    "vehicle_local_position",
    "vehicle_acceleration",
    "sensor_combined",
    "actuator_armed",
    "vehicle_land_detected",
    "vehicle_status",
    "rpm",
)
SETPOINT_TOPICS = ("vehicle_torque_setpoint", "vehicle_thrust_setpoint", "actuator_controls_0")
PITCH_CURVE = tuple(f"CA_HELI_PITCH_C{i}" for i in range(5))
_FIELD = re.compile(r"^([A-Za-z0-9_]+)\.(.+)$")


# --- the data section, read fast ------------------------------------------------------------------
# pyulog parses the definitions (header, formats, info, parameters); its data parser handles one
# message at a time in Python (about 4 us each: 14 s for a 20-minute log of 3.5 million messages).
# Here the data section is indexed by a compiled scan of the message headers and each topic's
# records are decoded at once with numpy; a damaged section (an unknown message type) is left to
# pyulog's parser, which resynchronises on the sync markers.
_ULOG_NP = {
    "int8_t": "i1", "uint8_t": "u1", "int16_t": "<i2", "uint16_t": "<u2", "int32_t": "<i4",
    "uint32_t": "<u4", "int64_t": "<i8", "uint64_t": "<u8", "float": "<f4", "double": "<f8",
    "bool": "u1", "char": "S1",
}  # fmt: skip
_KNOWN_TYPES = np.zeros(256, dtype=np.bool_)
for _c in "FIMPQADRLCSOB":
    _KNOWN_TYPES[ord(_c)] = True


@kernel
def _scan(buf, pos, known, offs, ids):  # pragma: no cover - compiled
    """Offsets and ids of the D (data) and A (subscription) messages from ``pos``, up to the
    arrays' capacity: (count, next position, damaged)."""
    n = 0
    end = buf.shape[0]
    while pos + 3 <= end and n < offs.shape[0]:
        size = np.int64(buf[pos]) | (np.int64(buf[pos + 1]) << 8)
        kind = buf[pos + 2]
        if not known[kind]:
            return n, pos, True
        if pos + 3 + size > end:
            return n, end, False  # a message cut by the end of the file
        if kind == 68 or kind == 65:  # 'D', 'A'
            offs[n] = pos
            ids[n] = (np.int64(buf[pos + 3]) | (np.int64(buf[pos + 4]) << 8)) if kind == 68 else -1
            n += 1
        pos += 3 + size
    return n, pos, False


@kernel
def _gather(buf, offs, skip, width, out):  # pragma: no cover - compiled
    for i in range(offs.shape[0]):
        o = offs[i] + skip
        for j in range(width):
            out[i, j] = buf[o + j]


def _flat_fields(formats: dict, name: str, prefix: str = "") -> list[tuple[str, str]]:
    """(field name as pyulog names it, numpy type) of a format, nested types and arrays flattened."""
    out: list[tuple[str, str]] = []
    for typ, n, fname in formats[name].fields:
        names = [f"{prefix}{fname}[{i}]" for i in range(n)] if n > 0 else [prefix + fname]
        for nm in names:
            if typ in _ULOG_NP:
                out.append((nm, _ULOG_NP[typ]))
            else:
                out += _flat_fields(formats, typ, nm + ".")
    return out


class _Definitions:
    """What pyulog parsed of the definitions, and where the data section starts."""

    def __init__(self, path: str) -> None:
        import io

        from pyulog import ULog

        class Handle(io.BufferedReader):
            def close(self) -> None:
                self.stop = self.tell()
                super().close()

        fh = Handle(io.FileIO(path, "rb"))
        self.ulog = ULog(fh, parse_header_only=True, disable_str_exceptions=True)
        self.data_start = fh.stop


def _read_fast(path: str, names: set[str]) -> tuple[object, dict[str, C.Topic]] | None:
    """(pyulog's definitions, instance 0 of each topic in ``names``), or None when the data
    section is damaged (then pyulog reads it)."""
    d = _Definitions(path)
    ulog = d.ulog
    if ulog.has_data_appended:
        return None
    buf = np.fromfile(path, dtype=np.uint8)
    offs_all, ids_all = [], []
    pos = d.data_start
    cap = 1 << 20
    while True:
        offs = np.empty(cap, dtype=np.int64)
        ids = np.empty(cap, dtype=np.int64)
        n, pos, damaged = _scan(buf, pos, _KNOWN_TYPES, offs, ids)
        if damaged:
            return None
        offs_all.append(offs[:n])
        ids_all.append(ids[:n])
        if n < cap:
            break
    offs = np.concatenate(offs_all)
    ids = np.concatenate(ids_all)
    subs: dict[int, tuple[str, int]] = {}
    for o in offs[ids < 0]:
        size = int(buf[o]) | (int(buf[o + 1]) << 8)
        multi = int(buf[o + 3])
        msg_id = int(buf[o + 4]) | (int(buf[o + 5]) << 8)
        subs[msg_id] = (bytes(buf[o + 6 : o + 3 + size]).decode("utf-8", "replace"), multi)
    formats = ulog._message_formats
    data = ids >= 0
    offs, ids = offs[data], ids[data]
    topics: dict[str, C.Topic] = {}
    for msg_id, (name, multi) in subs.items():
        if name not in names or multi != 0 or name not in formats:
            continue
        sel = offs[ids == msg_id]
        if len(sel) == 0:
            continue
        fields = _flat_fields(formats, name)
        while fields and fields[-1][0].startswith("_padding"):  # not written at a message's end
            fields.pop()
        dtype = np.dtype([(f"f{i}", t) for i, (_, t) in enumerate(fields)])
        sizes = buf[sel].astype(np.int64) | (buf[sel + 1].astype(np.int64) << 8)
        if np.any(sizes - 2 < dtype.itemsize):
            return None
        raw = np.empty((len(sel), dtype.itemsize), dtype=np.uint8)
        _gather(buf, sel, 5, dtype.itemsize, raw)
        rec = raw.view(dtype).ravel()
        cols = {f: rec[f"f{i}"] for i, (f, _) in enumerate(fields) if not f.startswith("_padding")}
        stamp = cols.get("timestamp_sample")
        if stamp is None or not np.all(stamp > 0):
            stamp = cols["timestamp"]
        topics[name] = C.Topic(name, np.asarray(stamp, dtype=float) * 1e-6, cols)
    return ulog, topics


def _topics(ulog, names: set[str]) -> dict[str, C.Topic]:
    """Instance 0 of each topic, time [s] from its sample stamps."""
    out: dict[str, C.Topic] = {}
    for d in ulog.data_list:
        if d.name not in names or d.multi_id != 0 or d.name in out:
            continue
        data = d.data
        stamp = data.get("timestamp_sample")
        if stamp is None or not np.all(stamp > 0):
            stamp = data["timestamp"]
        out[d.name] = C.Topic(d.name, np.asarray(stamp, dtype=float) * 1e-6, dict(data))
    return out


def _source(topics: dict[str, C.Topic], name: str, params: dict) -> tuple[np.ndarray, np.ndarray] | str:
    """(time [s], values) of one input source, or why it is not in the log."""
    if name.startswith("setpoint."):
        axis = name.split(".", 1)[1]
        i = {"roll": 0, "pitch": 1, "yaw": 2}.get(axis)
        if i is not None and "vehicle_torque_setpoint" in topics:
            tp = topics["vehicle_torque_setpoint"]
            return tp.t, np.asarray(tp.fields[f"xyz[{i}]"], dtype=float)
        if axis == "thrust" and "vehicle_thrust_setpoint" in topics:
            tp = topics["vehicle_thrust_setpoint"]
            return tp.t, -np.asarray(tp.fields["xyz[2]"], dtype=float)
        j = {"roll": 0, "pitch": 1, "yaw": 2, "thrust": 3}.get(axis)
        if j is not None and "actuator_controls_0" in topics:
            tp = topics["actuator_controls_0"]
            return tp.t, np.asarray(tp.fields[f"control[{j}]"], dtype=float)
        return f"{name} (vehicle_torque_setpoint / vehicle_thrust_setpoint, or actuator_controls_0)"
    name = im.px4_alias(name, params)
    m = _FIELD.match(name)
    if not m:
        return f"{name} (not a topic.field name)"
    topic, fld = m.groups()
    if topic not in topics:
        return f"{name} (no {topic} topic)"
    if fld not in topics[topic].fields:
        return f"{name} ({topic} has no field {fld})"
    tp = topics[topic]
    return tp.t, np.asarray(tp.fields[fld], dtype=float)


def _topic_of(name: str, params: dict) -> set[str]:
    if name.startswith("setpoint."):
        return set(SETPOINT_TOPICS)
    if name == "tail":
        return {"actuator_servos", "actuator_motors"}
    m = _FIELD.match(name)
    return {m.group(1)} if m else set()


def resolve_map(imap: im.InputMap, params: dict, meta: dict) -> im.InputMap:
    """The map with what it takes from the log (swashplate geometry, collective curve) filled in."""
    if imap.swashplate_from_log and imap.swashplate is None:
        imap = imap.with_swashplate(im.swashplate_px4(params))
    if any(isinstance(c.curve, str) for c in imap.channels):
        if all(k in params for k in PITCH_CURVE):
            curve = tuple(float(params[k]) for k in PITCH_CURVE)
        else:
            curve = (-1.0, 1.0)
            meta.setdefault("warnings", []).append(
                "no CA_HELI_PITCH_C* parameters: the collective taken as linear in the thrust "
                "setpoint (0..1 -> -1..1)"
            )
        imap = imap.with_curves(curve)
    return imap


def read_ulog(
    path: str | Path, inputs: im.InputMap | None = None, rate_hz: float = C.DEFAULT_RATE_HZ
) -> Recording:
    """A recording from a PX4 ULog (see the module docstring)."""
    from pyulog import ULog

    where = str(path)
    if inputs is None:
        inputs = im.load("px4-helicopter")
    wanted = set(STATE_TOPICS)
    for s in inputs.referenced():
        wanted |= _topic_of(s, {})
    wanted |= {"actuator_servos", "actuator_motors", *SETPOINT_TOPICS}
    try:
        fast = _read_fast(str(path), wanted)
        if fast is not None:
            ulog, topics = fast
        else:
            ulog = ULog(str(path), message_name_filter_list=sorted(wanted), disable_str_exceptions=True)
            topics = _topics(ulog, wanted)
    except Exception as exc:  # pyulog raises several kinds on a damaged file
        raise RecordingError(f"{where}: not a readable ULog ({type(exc).__name__}: {exc})") from None
    params = dict(ulog.initial_parameters)
    info = ulog.msg_info_dict
    meta: dict = {
        "format": "ulog",
        "firmware": f"PX4 {info.get('ver_sw_branch', '')} {str(info.get('ver_sw', ''))[:8]}".strip(),
        "hardware": str(info.get("ver_hw", "")),
        "log_start_s": round(ulog.start_timestamp * 1e-6, 6),
    }
    status = topics.get("vehicle_status")
    is_vtol = (
        bool(np.any(status.fields["is_vtol"])) if status is not None and "is_vtol" in status.fields else None
    )
    vtype = None
    if status is not None and "vehicle_type" in status.fields and len(status):
        vtype = int(np.bincount(np.asarray(status.fields["vehicle_type"], dtype=int)).argmax())
    kind = C.px4_kind(params, is_vtol, vtype)
    meta["vehicle"] = kind.what
    if kind.helicopter is False:
        raise kind.refusal(where)
    if kind.helicopter is None:
        meta.setdefault("warnings", []).append("the log does not say what the vehicle is")
    missing = []
    att = topics.get("vehicle_attitude")
    if att is None or "q[0]" not in att.fields:
        missing.append("vehicle_attitude (attitude)")
    rates = topics.get("vehicle_angular_velocity")
    sc = topics.get("sensor_combined")
    if rates is None and (sc is None or "gyro_rad[0]" not in sc.fields):
        missing.append("vehicle_angular_velocity or sensor_combined (body rates)")
    lpos = topics.get("vehicle_local_position")
    if lpos is None or "vx" not in lpos.fields:
        missing.append("vehicle_local_position (velocity)")
    try:
        imap = resolve_map(inputs, params, meta)
    except im.InputMapError as exc:
        raise RecordingError(f"{where}: input map {inputs.name!r}: {exc}") from None
    srcs: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    for s in imap.sources:
        got = _source(topics, s, params)
        if isinstance(got, str):
            missing.append(f"input source {got}")
        else:
            srcs[s] = got
    if missing:
        raise RecordingError(f"{where}: missing in the log: {'; '.join(missing)}")
    assert att is not None and lpos is not None
    period = 1.0 / rate_hz
    t0 = max(att.t[0], lpos.t[0], *(v[0][0] for v in srcs.values()))
    t1 = min(att.t[-1], lpos.t[-1], *(v[0][-1] for v in srcs.values()))
    if not t1 > t0 + 2 * period:
        raise RecordingError(f"{where}: the attitude, position and input topics do not overlap in time")
    t = G.uniform_grid(G.aligned(t0 + period, period), t1 - period, period)
    q = C.quaternion_mean(att.t, att.cols("q[0]", "q[1]", "q[2]", "q[3]"), t, period)
    chans = C.attitude_states(q)
    if sc is not None and "gyro_rad[0]" in sc.fields:
        # the IMU's own samples: each the mean over gyro_integral_dt before its stamp
        tg = sc.t - 0.5e-6 * np.asarray(sc.fields.get("gyro_integral_dt", 0), dtype=float)
        pqr = G.bin_mean(tg, sc.cols("gyro_rad[0]", "gyro_rad[1]", "gyro_rad[2]"), t, period)
        meta["rates"] = "sensor_combined"
    else:
        assert rates is not None
        pqr = G.bin_mean(rates.t, rates.cols("xyz[0]", "xyz[1]", "xyz[2]"), t, period)
        cut = params.get("IMU_GYRO_CUTOFF")
        lag_ms = 1e3 * 2**0.5 / (2 * np.pi * cut) if cut else 0.0  # a 2nd-order Butterworth's delay
        lag = f" (low-passed at IMU_GYRO_CUTOFF {cut:g} Hz: about {lag_ms:.1f} ms of lag)"
        meta["rates"] = "vehicle_angular_velocity" + (lag if cut else "")
    chans["p"], chans["q"], chans["r"] = pqr.T
    pos = G.bin_mean(lpos.t, lpos.cols("x", "y", "z"), t, period)
    vel = G.bin_mean(lpos.t, lpos.cols("vx", "vy", "vz"), t, period)
    for flag, cols in (("xy_valid", (0, 1)), ("z_valid", (2,))):
        if flag in lpos.fields:
            bad = G.held_value(lpos.t, lpos.cols(flag), t)[:, 0] < 0.5
            pos[np.ix_(bad, list(cols))] = np.nan
    for flag, cols in (("v_xy_valid", (0, 1)), ("v_z_valid", (2,))):
        if flag in lpos.fields:
            bad = G.held_value(lpos.t, lpos.cols(flag), t)[:, 0] < 0.5
            vel[np.ix_(bad, list(cols))] = np.nan
    chans["x_n"], chans["y_n"], chans["z_n"] = pos.T
    uvw = C.body_velocity(vel, chans["phi"], chans["theta"], chans["psi"])
    chans["u"], chans["v"], chans["w"] = uvw.T
    acc_topic = topics.get("vehicle_acceleration")
    accel = None
    if sc is not None and "accelerometer_m_s2[0]" in sc.fields:
        rel = np.asarray(sc.fields.get("accelerometer_timestamp_relative", 0), dtype=float)
        ta = sc.t + 1e-6 * (
            rel - 0.5 * np.asarray(sc.fields.get("accelerometer_integral_dt", 0), dtype=float)
        )
        accel = G.bin_mean(ta, sc.cols(*(f"accelerometer_m_s2[{i}]" for i in range(3))), t, period)
    elif acc_topic is not None and "xyz[0]" in acc_topic.fields:
        accel = G.bin_mean(acc_topic.t, acc_topic.cols("xyz[0]", "xyz[1]", "xyz[2]"), t, period)
    try:
        U = C.inputs_on_grid(imap, srcs, t, period)
    except im.InputMapError as exc:
        raise RecordingError(f"{where}: {exc}") from None
    meta["input_map"] = imap.name or imap.describe()
    if imap.uses_swashplate and any(n in topics for n in SETPOINT_TOPICS):
        ref_map = resolve_map(im.load("px4-helicopter"), params, {})
        ref_src = {s: _source(topics, s, params) for s in ref_map.sources}
        if all(not isinstance(v, str) for v in ref_src.values()):
            ref = C.inputs_on_grid(ref_map, ref_src, t, period)  # type: ignore[arg-type]
            C.check_swashplate(imap, srcs, ref, t, period, where, "torque and thrust setpoints")
    armed = topics.get("actuator_armed")
    landed = topics.get("vehicle_land_detected")
    flying, why = C.flight_mask(
        t,
        (armed.t, armed.cols("armed")) if armed is not None else None,
        (landed.t, landed.cols("landed")) if landed is not None else None,
    )
    if armed is None and landed is None:
        meta.setdefault("warnings", []).append(
            "no actuator_armed or vehicle_land_detected: all of it taken as flight"
        )
    extra: dict[str, np.ndarray] = {"armed": flying.astype(float)}
    rpm = topics.get("rpm")
    if rpm is not None:
        key = next((k for k in ("indicated_frequency_rpm", "rpm_estimate") if k in rpm.fields), None)
        if key is not None:
            extra["rotor_rpm"] = G.bin_mean(rpm.t, rpm.cols(key), t, period)[:, 0]
    C.check_inputs(U, imap, meta)
    return C.build_recording(t, U, chans, accel, flying, period, where, meta, extra, why)
