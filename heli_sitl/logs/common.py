"""What the log readers share: the vehicle-type rules of each firmware, the flight mask, and the
assembly of a :class:`~heli_sitl.recording.Recording` from channels on a uniform grid."""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

from heli_sitl import inputmap as im
from heli_sitl.logs import grid as G
from heli_sitl.model.frames import ned_to_body, quat_to_euler
from heli_sitl.recording import ACCEL_COLUMNS, STATE_COLUMNS, Recording, RecordingError

DEFAULT_RATE_HZ = 100.0

# --- what the vehicle is --------------------------------------------------------------------------

# MAV_TYPE (MAVLink common.xml) of vehicles this project's model describes
HELICOPTER_MAV_TYPES = {4: "helicopter", 3: "coaxial helicopter"}
PX4_HELI_AIRFRAMES = {10: "helicopter (tail ESC)", 11: "helicopter (tail servo)", 12: "coaxial helicopter"}
PX4_CA_AIRFRAME = {
    0: "multirotor",
    1: "fixed wing",
    2: "standard VTOL",
    3: "tiltrotor VTOL",
    4: "tailsitter VTOL",
    5: "rover (Ackermann)",
    6: "rover (differential)",
    7: "motors only",
    8: "custom",
    9: "spacecraft",
    **PX4_HELI_AIRFRAMES,
}
# PX4's airframe numbering (ROMFS/px4fmu_common/init.d/airframes): ranges by kind
PX4_AUTOSTART_RANGES = (
    (1000, 1999, "simulation (HIL/SITL) airframe"),
    (2000, 2999, "fixed wing"),
    (3000, 3999, "flying wing"),
    (4000, 4999, "quadrotor (x)"),
    (5000, 5999, "quadrotor (+)"),
    (6000, 6999, "hexarotor (x)"),
    (7000, 7999, "hexarotor (+)"),
    (8000, 8999, "octorotor (x)"),
    (9000, 9999, "octorotor (+)"),
    (10000, 10999, "quadrotor (wide)"),
    (11000, 11999, "hexarotor (coaxial)"),
    (12000, 12999, "octorotor (coaxial)"),
    (13000, 13999, "VTOL"),
    (14000, 14999, "tricopter"),
    (15000, 15999, "quadrotor (h)"),
    (16000, 16999, "helicopter"),
    (17000, 17999, "autogyro"),
    (18000, 18999, "VTOL"),
    (24000, 24999, "quadrotor (other)"),
    (50000, 50999, "rover"),
    (60000, 60999, "boat"),
)


# MAVLink's current names of the VTOL types (older pymavlink dialects call some "RESERVED")
VTOL_MAV_TYPES = {
    19: "MAV_TYPE_VTOL_TAILSITTER_DUOROTOR",
    20: "MAV_TYPE_VTOL_TAILSITTER_QUADROTOR",
    21: "MAV_TYPE_VTOL_TILTROTOR",
    22: "MAV_TYPE_VTOL_FIXEDROTOR",
    23: "MAV_TYPE_VTOL_TAILSITTER",
    24: "MAV_TYPE_VTOL_TILTWING",
    25: "MAV_TYPE_VTOL_RESERVED5",
}


def mav_type_name(n: int) -> str:
    """``MAV_TYPE_HELICOPTER`` etc. from the project's MAVLink dialect (the number if unknown)."""
    from heli_sitl.mavlink import mavlink as common

    if int(n) in VTOL_MAV_TYPES:
        return VTOL_MAV_TYPES[int(n)]
    e = common.enums.get("MAV_TYPE", {}).get(int(n))
    return e.name if e is not None else f"MAV_TYPE {n}"


@dataclass
class VehicleKind:
    """What a log says the vehicle is: a helicopter or not, and the evidence, in words."""

    helicopter: bool | None  # None: the log does not say
    what: str
    evidence: list[str] = field(default_factory=list)

    def refusal(self, where: str, note: str = "") -> RecordingError:
        ev = f" ({'; '.join(self.evidence)})" if self.evidence else ""
        return RecordingError(
            f"{where}: the log is of a {self.what}{ev}, not a helicopter: the helicopter model cannot "
            f"describe it{note}"
        )


def px4_kind(
    params: Mapping[str, float], is_vtol: bool | None = None, vehicle_type: int | None = None
) -> VehicleKind:
    """The vehicle of a PX4 log from ``vehicle_status`` (is_vtol, vehicle_type) and the
    parameters MAV_TYPE, CA_AIRFRAME, SYS_AUTOSTART."""
    ev: list[str] = []
    mt = int(params["MAV_TYPE"]) if "MAV_TYPE" in params else None
    ca = int(params["CA_AIRFRAME"]) if "CA_AIRFRAME" in params else None
    sa = int(params["SYS_AUTOSTART"]) if "SYS_AUTOSTART" in params else None
    sa_kind = next((k for lo, hi, k in PX4_AUTOSTART_RANGES if sa is not None and lo <= sa <= hi), None)
    if is_vtol:
        ev.append("vehicle_status.is_vtol")
    if vehicle_type is not None and not is_vtol:
        ev.append(f"vehicle_status.vehicle_type {vehicle_type}")
    if mt is not None:
        ev.append(f"MAV_TYPE {mt} = {mav_type_name(mt)}")
    if ca is not None:
        ev.append(f"CA_AIRFRAME {ca} = {PX4_CA_AIRFRAME.get(ca, 'unknown')}")
    if sa is not None and sa > 0:
        ev.append(f"SYS_AUTOSTART {sa}" + (f", a {sa_kind}" if sa_kind else ""))
    if is_vtol or (mt is not None and 19 <= mt <= 25) or ca in (2, 3, 4):
        return VehicleKind(False, "VTOL", ev)
    if (mt in HELICOPTER_MAV_TYPES) or (ca in PX4_HELI_AIRFRAMES) or sa_kind == "helicopter":
        return VehicleKind(True, "helicopter", ev)
    if mt is not None and mt != 0:
        name = mav_type_name(mt).removeprefix("MAV_TYPE_").lower().replace("_", " ")
        if mt == 1:
            name = "fixed-wing aircraft"
        elif mt in (2, 13, 14, 15, 29):
            name = f"multicopter ({name})"
        return VehicleKind(False, name, ev)
    if ca is not None:
        return VehicleKind(False, PX4_CA_AIRFRAME.get(ca, f"CA_AIRFRAME {ca} vehicle"), ev)
    if vehicle_type == 2:
        return VehicleKind(False, "fixed-wing aircraft", ev)
    return VehicleKind(None, "vehicle of unstated type", ev)


ARDUCOPTER_FRAME_CLASS = {
    0: "undefined",
    1: "quad",
    2: "hexa",
    3: "octa",
    4: "octaquad",
    5: "Y6",
    6: "helicopter",
    7: "tri",
    8: "single copter",
    9: "coax copter",
    10: "bicopter",
    11: "dual helicopter",
    12: "dodecahexa",
    13: "helicopter quad",
    14: "deca",
    15: "scripting matrix",
    16: "6DoF scripting",
    17: "dynamic scripting matrix",
}
ARDUPILOT_HELI_CLASSES = {6, 11, 13}


def ardupilot_kind(firmware: str, params: Mapping[str, float], frame_msg: str = "") -> VehicleKind:
    """The vehicle of an ArduPilot log from its firmware string (``MSG``/``VER``), its
    ``Frame:`` message and FRAME_CLASS (Copter), Q_ENABLE (Plane)."""
    ev = [f"firmware {firmware!r}"] if firmware else []
    fw = firmware.lower()
    fc = int(params["FRAME_CLASS"]) if "FRAME_CLASS" in params else None
    if frame_msg:
        ev.append(f"{frame_msg!r}")
    if "plane" in fw:
        if int(params.get("Q_ENABLE", 0)) == 1:
            ev.append("Q_ENABLE 1")
            return VehicleKind(False, "QuadPlane VTOL", ev)
        return VehicleKind(False, "fixed-wing aircraft (ArduPlane)", ev)
    for key, what in (
        ("rover", "rover"),
        ("sub", "submarine"),
        ("blimp", "blimp"),
        ("tracker", "antenna tracker"),
    ):
        if key in fw:
            return VehicleKind(False, what, ev)
    heli_params = any(k.startswith("H_SW_") or k.startswith("H_RSC_") for k in params)
    if fc is not None:
        ev.append(f"FRAME_CLASS {fc} = {ARDUCOPTER_FRAME_CLASS.get(fc, 'unknown')}")
        if fc in ARDUPILOT_HELI_CLASSES:
            return VehicleKind(True, "helicopter", ev)
        if "copter" in fw or not fw:
            return VehicleKind(False, f"multicopter ({ARDUCOPTER_FRAME_CLASS.get(fc, fc)})", ev)
    if "heli" in fw or "heli" in frame_msg.lower() or heli_params:
        if heli_params:
            ev.append("TradHeli H_ parameters")
        return VehicleKind(True, "helicopter", ev)
    if "copter" in fw:
        return VehicleKind(False, "multicopter", ev)
    return VehicleKind(None, "vehicle of unstated type", ev)


# --- channels onto the grid and into a recording ------------------------------------------------


@dataclass
class Topic:
    """One logged topic: its time stamps [s] and its fields (arrays of the same length)."""

    name: str
    t: np.ndarray
    fields: dict[str, np.ndarray]

    def __len__(self) -> int:
        return int(self.t.shape[0])

    def cols(self, *names: str) -> np.ndarray:
        return np.column_stack([np.asarray(self.fields[n], dtype=float) for n in names])


def flight_mask(
    t: np.ndarray,
    armed: tuple[np.ndarray, np.ndarray] | None,
    landed: tuple[np.ndarray, np.ndarray] | None,
) -> tuple[np.ndarray, str]:
    """Rows in flight (armed and not landed, as far as the log says) and, when none, why not."""
    m = np.ones(len(t), dtype=bool)
    why = ""
    if armed is not None and len(armed[0]):
        a = G.held_value(armed[0], armed[1], t)[:, 0]
        m &= a > 0.5
        if not np.any(a > 0.5):
            why = "never armed"
    if landed is not None and len(landed[0]):
        ld = G.held_value(landed[0], landed[1], t)[:, 0]
        airborne = ld < 0.5  # NaN (before the first message) counts as landed
        m &= airborne
        if not why and not np.any(airborne):
            why = "landed throughout"
    if not why and not m.any():
        why = "never armed and off the ground at once"
    return m, why


def inputs_on_grid(
    imap: im.InputMap, sources: Mapping[str, tuple[np.ndarray, np.ndarray]], t: np.ndarray, period: float
) -> np.ndarray:
    """The map's deltas on the grid (n, 4): each source (time stamps, values) held and averaged
    over the row periods, then mapped."""
    missing = [s for s in imap.sources if s not in sources]
    if missing:
        raise im.InputMapError(f"source(s) of the input map not in the log: {', '.join(missing)}")
    V = np.column_stack([G.held_mean(*sources[s], t, period)[:, 0] for s in imap.sources])
    D = imap.apply(V)
    for j, ch in enumerate(imap.channels):  # a curve acts on each command, before the averaging
        if ch.curve and not isinstance(ch.curve, str):
            ts, x = sources[ch.source]
            one = im.InputMap((ch, ch, ch, ch), None, imap.name)
            D[:, j] = G.held_mean(ts, one.apply(np.asarray(x, dtype=float)[:, None])[:, 0], t, period)[:, 0]
    return D


INPUT_LIMIT = 1.05  # deltas beyond this the model never saw: the map's gain or offset is off


def check_inputs(U: np.ndarray, imap: im.InputMap, meta: dict) -> None:
    """Warn (in ``meta``) of mapped inputs outside the model's [-1, 1]."""
    for j, axis in enumerate(im.AXES):
        col = U[:, j][np.isfinite(U[:, j])]
        if col.size and float(np.max(np.abs(col))) > INPUT_LIMIT:
            meta.setdefault("warnings", []).append(
                f"{axis} reaches {float(np.max(np.abs(col))):.2f} through the input map "
                f"({imap.channels[j].source}): beyond the model's [-1, 1], check its gain and offset"
            )


def build_recording(
    t: np.ndarray,
    U: np.ndarray,
    chans: Mapping[str, np.ndarray],
    accel: np.ndarray | None,
    flying: np.ndarray,
    period: float,
    where: str,
    meta: dict,
    extra: Mapping[str, np.ndarray] | None = None,
    no_flight: str = "",
) -> Recording:
    """Rows in flight with every required channel finite, cut into segments; the rest dropped.
    ``chans`` holds the state columns on the grid (missing ones are not recorded)."""
    n = len(t)
    X = np.full((n, len(STATE_COLUMNS)), np.nan)
    for k, name in enumerate(STATE_COLUMNS):
        if name in chans:
            X[:, k] = chans[name]
    need = [STATE_COLUMNS.index(c) for c in ("u", "v", "w", "p", "q", "r", "phi", "theta")]
    good = flying & np.all(np.isfinite(X[:, need]), axis=1) & np.all(np.isfinite(U), axis=1)
    segs = G.segments_of(good, period)
    if not segs:
        if not flying.any():
            raise RecordingError(f"{where}: no flight segment in the log ({no_flight or 'never in flight'})")
        raise RecordingError(
            f"{where}: no flight segment of at least {G.MIN_SEGMENT_S:g} s with every required channel "
            "recorded (u v w p q r phi theta and the four inputs)"
        )
    rows = np.concatenate([np.arange(a, b) for a, b in segs])
    new_segs, k = [], 0
    for a, b in segs:
        new_segs.append((k, k + b - a))
        k += b - a
    ip = STATE_COLUMNS.index("psi")
    Xr = X[rows]
    for a, b in new_segs:  # heading continuous within each segment
        col = Xr[a:b, ip]
        ok = np.isfinite(col)
        if ok.any():
            col[ok] = np.unwrap(col[ok])
    meta = dict(meta)
    meta["segments_s"] = [(round(float(t[a]), 3), round(float(t[b - 1]), 3)) for a, b in segs]
    meta["not_recorded"] = [
        c for c in STATE_COLUMNS if not np.any(np.isfinite(Xr[:, STATE_COLUMNS.index(c)]))
    ]
    acc = None
    if accel is not None and np.any(np.isfinite(accel[rows])):
        acc = accel[rows]
    else:
        meta["not_recorded"] += list(ACCEL_COLUMNS)
    return Recording(
        time=np.round(t[rows], 6),
        inputs=U[rows],
        states=Xr,
        accel=acc,
        extra={k2: np.asarray(v)[rows] for k2, v in (extra or {}).items()},
        source=where,
        segments=new_segs,
        meta=meta,
    )


def attitude_states(q: np.ndarray) -> dict[str, np.ndarray]:
    """phi, theta, psi from quaternions (n, 4) (w, x, y, z), NaN rows kept NaN."""
    ok = np.all(np.isfinite(q), axis=1)
    out = {k: np.full(len(q), np.nan) for k in ("phi", "theta", "psi")}
    if ok.any():
        phi, theta, psi = quat_to_euler(q[ok])
        out["phi"][ok], out["theta"][ok], out["psi"][ok] = phi, theta, psi
    return out


def body_velocity(v_ned: np.ndarray, phi: np.ndarray, theta: np.ndarray, psi: np.ndarray) -> np.ndarray:
    """u v w (n, 3) from the NED velocity and the attitude (NaN where either is missing)."""
    out = np.full((len(phi), 3), np.nan)
    ok = np.all(np.isfinite(v_ned), axis=1) & np.isfinite(phi) & np.isfinite(theta) & np.isfinite(psi)
    if ok.any():
        u, v, w = np.vectorize(ned_to_body)(
            v_ned[ok, 0], v_ned[ok, 1], v_ned[ok, 2], phi[ok], theta[ok], psi[ok]
        )
        out[ok] = np.column_stack([u, v, w])
    return out


def quaternion_mean(t: np.ndarray, q: np.ndarray, grid: np.ndarray, period: float) -> np.ndarray:
    """Attitude quaternions averaged over the grid's bins (signs made continuous first)."""
    q = np.array(q, dtype=float)
    if len(q) > 1:
        flip = np.cumsum(np.concatenate([[0], (np.sum(q[1:] * q[:-1], axis=1) < 0).astype(int)])) % 2 == 1
        q[flip] *= -1.0
    m = G.bin_mean(t, q, grid, period)
    n = np.linalg.norm(m, axis=1, keepdims=True)
    return m / np.where(n > 0, n, math.nan)


AGREE_R = 0.95  # servo-derived and setpoint-derived inputs agree at least this well (correlation)


def _corr(a: np.ndarray, b: np.ndarray) -> float:
    ok = np.isfinite(a) & np.isfinite(b)
    if ok.sum() < 10:
        return math.nan
    a, b = a[ok] - a[ok].mean(), b[ok] - b[ok].mean()
    den = math.sqrt(float(a @ a) * float(b @ b))
    return float(a @ b) / den if den > 0 else math.nan


def check_swashplate(
    imap: im.InputMap,
    sources: Mapping[str, tuple[np.ndarray, np.ndarray]],
    reference: np.ndarray,
    t: np.ndarray,
    period: float,
    where: str,
    what: str,
) -> None:
    """Refuse a swashplate map whose inputs disagree with the same log's setpoints (``reference``,
    the deltas by the firmware's setpoint map): a servo direction, angle or sign that is wrong.
    Names the servo whose reversal would make them agree."""
    sp = imap.swashplate
    if sp is None:
        return
    V = np.column_stack([G.held_mean(*sources[s], t, period)[:, 0] for s in imap.sources])

    def agreement(m: im.InputMap) -> list[float]:
        U = m.apply(
            V
            if m.sources == imap.sources
            else np.column_stack([V[:, imap.sources.index(s)] for s in m.sources])
        )
        return [
            _corr(U[:, j], reference[:, j])
            for j, ch in enumerate(m.channels)
            if ch.source.startswith(im.SWASH_PREFIX) and np.nanstd(reference[:, j]) > 1e-4
        ]

    r = agreement(imap)
    if not r or min(x for x in r if math.isfinite(x)) >= AGREE_R:
        return
    worst = min(r)
    for i, s in enumerate(sp.servos):
        servos = list(sp.servos)
        servos[i] = replace_servo(s, reversed=not s.reversed)
        flipped = imap.with_swashplate(im.Swashplate(tuple(servos), sp.collective_sign, sp.kind))
        rf = agreement(flipped)
        if rf and min(rf) >= AGREE_R:
            raise RecordingError(
                f"{where}: the input map's swashplate disagrees with the log's {what} (correlation "
                f"{worst:.2f}); with servo {i + 1} ({s.source}, at {s.angle_deg:g} deg) reversed they agree "
                f"({min(rf):.3f}): that servo's direction in the map is wrong"
            )
    raise RecordingError(
        f"{where}: the input map's swashplate disagrees with the log's {what} (correlation "
        f"{worst:.2f} on the worst axis): check its servo angles, directions and signs"
    )


def replace_servo(s: im.Servo, **changes) -> im.Servo:
    from dataclasses import replace

    return replace(s, **changes)
