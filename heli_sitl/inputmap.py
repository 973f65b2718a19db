"""The input map: from what a flight controller calls its commands to the paper's four inputs.

A flight controller logs (and a PX4 SITL client sends) its commands in its own terms: torque and
thrust setpoints, rate-controller outputs, swashplate servo positions in [-1, 1] or in PWM. The
model wants ``delta_lat, delta_lon, delta_col, delta_ped`` (normalised servo inputs, Table 3).
An :class:`InputMap` says, per delta, which source it comes from and with which sign, gain and
offset::

    delta = sign * gain * (curve(x) - offset)

where ``x`` is a named source (a log field, or an axis of the swashplate below) and ``curve`` an
optional piecewise-linear curve over [0, 1] (PX4's ``CA_HELI_PITCH_C*`` collective curve).

A :class:`Swashplate` turns servo positions back into collective, pitch (longitudinal cyclic) and
roll (lateral cyclic). Its forward mixing is PX4's
(``ActuatorEffectivenessHelicopter::updateSetpoint``)::

    s_i = k_i * collective + L_i cos(a_i) * pitch - L_i sin(a_i) * roll + trim_i

with ``a_i`` the servo's azimuth (0 at the front, positive towards the right), ``L_i`` its arm
length and ``k_i`` its collective factor (1, or 0 for the cyclic servos of an H1 head).
ArduPilot's ``AP_MotorsHeli_Swash`` is the same family: roll and pitch factors 0.45 cos(a + 90 -
phase) and 0.45 cos(a - phase) on a 0..1 collective, rescaled by ``2 x - 1``, i.e. ``L = 0.9 x``
the type's scale, ``a`` less the phase angle, and the collective in [-1, 1]. Servo positions in
PWM are normalised as ``(pwm - center) / half_range`` (reversed servos negated). The inverse is the
least-squares solution (exact for three servos; four servos over-determine it, and the residual
says whether the servos agree with the geometry).

Everything but a curve is affine in the sources, so a map is compiled once into a matrix:
:meth:`InputMap.apply` is one matrix product over many rows, :meth:`InputMap.apply_frame` a few
multiply-adds in plain Python for one frame (the SITL's per-frame use). No I/O here: maps come
from dicts (a vehicle file's ``[inputs]`` table, a ``--inputs`` file) through :func:`from_dict`.
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

AXES = ("delta_lat", "delta_lon", "delta_col", "delta_ped")
SWASH_AXES = ("collective", "pitch", "roll")
SWASH_PREFIX = "swashplate."
LOG_CURVE = "log"  # a channel's curve (or a swashplate's geometry) taken from the log's parameters

SHIPPED_DIR = Path(__file__).resolve().parent / "vehicles" / "inputs"


class InputMapError(ValueError):
    """An input map that cannot be used; the message names the key."""


@dataclass(frozen=True)
class Channel:
    """One delta from one source: ``sign * gain * (curve(x) - offset)``."""

    source: str
    sign: float = 1.0
    gain: float = 1.0
    offset: float = 0.0
    curve: tuple[float, ...] | str = ()  # points over [0, 1] equally spaced, or LOG_CURVE

    @property
    def scale(self) -> float:
        return self.sign * self.gain


@dataclass(frozen=True)
class Servo:
    """One swashplate servo: where it sits, how it mixes, how its position is logged."""

    source: str
    angle_deg: float  # azimuth of the servo's link: 0 at the front, +90 on the right
    arm_length: float = 1.0
    collective: float = 1.0  # collective factor (0: a cyclic-only servo of an H1 head)
    trim: float = 0.0  # normalised position at zero collective, pitch and roll (PX4 CA_SV_CSn_TRIM)
    reversed: bool = False
    pwm_center: float | None = None  # the source is PWM [us] centred here, else normalised
    pwm_half_range: float = 500.0  # [us] per unit of normalised position

    def coefficients(self) -> tuple[float, float, float]:
        """(collective, pitch, roll) factors of the forward mixing."""
        a = math.radians(self.angle_deg)
        return (self.collective, self.arm_length * math.cos(a), -self.arm_length * math.sin(a))

    def normalise(self) -> tuple[float, float]:
        """(scale, offset) with normalised position = scale * source + offset."""
        d = -1.0 if self.reversed else 1.0
        if self.pwm_center is None:
            return d, 0.0
        return d / self.pwm_half_range, -d * self.pwm_center / self.pwm_half_range


# Swashplate types as ArduPilot's AP_MotorsHeli_Swash defines them: (azimuth deg, relative scale,
# collective factor) per servo; the cyclic arm is CYCLIC_ARM x scale.
SWASH_TYPES: dict[str, tuple[tuple[float, float, float], ...]] = {
    "H3-120": ((-60.0, 1.0, 1.0), (60.0, 1.0, 1.0), (180.0, 1.0, 1.0)),
    "H3-140": ((-45.0, math.sqrt(2.0), 1.0), (45.0, math.sqrt(2.0), 1.0), (180.0, 1.0, 1.0)),
    "H1": ((-90.0, 1.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0)),
    "H4-90": ((-90.0, 1.0, 1.0), (90.0, 1.0, 1.0), (180.0, 1.0, 1.0), (0.0, 1.0, 1.0)),
    "H4-45": ((-45.0, 1.0, 1.0), (45.0, 1.0, 1.0), (-135.0, 1.0, 1.0), (135.0, 1.0, 1.0)),
}
ARDUPILOT_TYPE = {0: "custom", 1: "H1", 2: "H3-140", 3: "H3-120", 4: "H4-90", 5: "H4-45"}  # H_SW_TYPE
CYCLIC_ARM = 0.9  # ArduPilot: 0.45 per unit of roll or pitch on a 0..1 range, rescaled to -1..1


@dataclass(frozen=True)
class Swashplate:
    """Servo geometry of a swashplate; ``collective_sign`` -1 for a reversed collective
    (ArduPilot ``H_SW_COL_DIR`` 1: the plate moves down for positive pitch)."""

    servos: tuple[Servo, ...]
    collective_sign: float = 1.0
    kind: str = "custom"

    def matrix(self) -> np.ndarray:
        """Forward mixing (n_servos, 3): normalised servo positions less trims from
        (collective, pitch, roll)."""
        M = np.array([s.coefficients() for s in self.servos], dtype=float).reshape(-1, 3)
        M[:, 0] *= self.collective_sign
        return M

    def inverse(self) -> np.ndarray:
        """Least-squares inverse (3, n_servos); raises when the servos cannot give all three axes."""
        M = self.matrix()
        if M.shape[0] < 3 or np.linalg.matrix_rank(M) < 3:
            raise InputMapError(
                f"swashplate ({self.kind}, {len(self.servos)} servos): the servos do not determine "
                "collective, pitch and roll (need three independent servos)"
            )
        return np.linalg.pinv(M)

    @property
    def trims(self) -> np.ndarray:
        return np.array([s.trim for s in self.servos])


def swashplate_of_type(
    kind: str,
    sources: Sequence[str],
    phase_deg: float = 0.0,
    cyclic_arm: float = CYCLIC_ARM,
    collective_reversed: bool = False,
    reversed: Sequence[bool] | None = None,
    pwm_center: Sequence[float | None] | None = None,
    pwm_half_range: float = 500.0,
) -> Swashplate:
    """A swashplate of a named type (``SWASH_TYPES``) with ArduPilot's phase angle convention."""
    if kind not in SWASH_TYPES:
        raise InputMapError(f"swashplate type {kind!r} unknown (one of {', '.join(SWASH_TYPES)})")
    table = SWASH_TYPES[kind]
    if len(sources) != len(table):
        raise InputMapError(f"swashplate {kind} has {len(table)} servos, {len(sources)} sources given")
    rev = list(reversed) if reversed is not None else [False] * len(table)
    ctr = list(pwm_center) if pwm_center is not None else [None] * len(table)
    servos = tuple(
        Servo(
            source=src,
            angle_deg=a - phase_deg,
            arm_length=cyclic_arm * scale,
            collective=col,
            reversed=bool(rv),
            pwm_center=c,
            pwm_half_range=pwm_half_range,
        )
        for (a, scale, col), src, rv, c in zip(table, sources, rev, ctr, strict=True)
    )
    return Swashplate(servos, -1.0 if collective_reversed else 1.0, kind)


def swashplate_px4(
    params: Mapping[str, float], sources: Sequence[str] | None = None, first_servo: int | None = None
) -> Swashplate:
    """PX4's swashplate from its parameters: ``CA_SP0_COUNT``, ``CA_SP0_ANGn`` [deg],
    ``CA_SP0_ARM_Ln``, ``CA_SV_CSn_TRIM``. The servo sources default to
    ``actuator_servos.control[i]``, the first after the tail servo when ``CA_AIRFRAME`` is 11."""
    if "CA_SP0_COUNT" not in params:
        raise InputMapError("no CA_SP0_COUNT parameter: PX4's swashplate geometry is not known")
    n = min(max(int(params["CA_SP0_COUNT"]), 3), 4)
    if first_servo is None:
        first_servo = 1 if int(params.get("CA_AIRFRAME", 10)) == 11 else 0
    srcs = (
        list(sources)
        if sources is not None
        else [f"actuator_servos.control[{first_servo + i}]" for i in range(n)]
    )
    servos = []
    for i in range(n):
        for key in (f"CA_SP0_ANG{i}", f"CA_SP0_ARM_L{i}"):
            if key not in params:
                raise InputMapError(f"no {key} parameter: PX4's swashplate geometry is not known")
        servos.append(
            Servo(
                source=srcs[i],
                angle_deg=float(params[f"CA_SP0_ANG{i}"]),
                arm_length=float(params[f"CA_SP0_ARM_L{i}"]),
                trim=float(params.get(f"CA_SV_CS{i}_TRIM", 0.0)),
            )
        )
    return Swashplate(tuple(servos), 1.0, f"PX4 {n}-servo")


def swashplate_ardupilot(params: Mapping[str, float], prefix: str = "RCOU.C") -> Swashplate:
    """ArduPilot TradHeli's swashplate from its parameters: ``H_SW_TYPE``, ``H_SW_PHANG``,
    ``H_SW_COL_DIR`` (``H_SW_H3_SVn_POS`` for the generic H3), the outputs whose
    ``SERVOn_FUNCTION`` is Motor1..4 (33..36) with their ``SERVOn_TRIM`` and ``SERVOn_REVERSED``."""
    sw_type = int(params.get("H_SW_TYPE", params.get("H_SWASH_TYPE", 3)))
    kind = ARDUPILOT_TYPE.get(sw_type)
    if kind is None:
        raise InputMapError(f"H_SW_TYPE {sw_type} is not a swashplate type ArduPilot defines")
    n = 4 if kind.startswith("H4") else 3
    outputs = []
    for motor in range(n):
        chans = [c for c in range(1, 33) if int(params.get(f"SERVO{c}_FUNCTION", -1)) == 33 + motor]
        outputs.append(chans[0] if chans else motor + 1)
    srcs = [f"{prefix}{c}" for c in outputs]
    rev = [bool(int(params.get(f"SERVO{c}_REVERSED", 0))) for c in outputs]
    ctr = [float(params.get(f"SERVO{c}_TRIM", 1500.0)) for c in outputs]
    phase = float(params.get("H_SW_PHANG", params.get("H_PHANG", 0.0)))
    col_rev = int(params.get("H_SW_COL_DIR", params.get("H_COL_DIR", 0))) == 1
    if kind == "custom":
        angles = [float(params.get(f"H_SW_H3_SV{i + 1}_POS", d)) for i, d in enumerate((-60.0, 60.0, 180.0))]
        servos = tuple(
            Servo(s, a - phase, CYCLIC_ARM, 1.0, 0.0, r, c)
            for s, a, r, c in zip(srcs, angles, rev, ctr, strict=True)
        )
        return Swashplate(servos, -1.0 if col_rev else 1.0, "H3 generic")
    return swashplate_of_type(kind, srcs, phase, collective_reversed=col_rev, reversed=rev, pwm_center=ctr)


def _interp_curve(x: np.ndarray | float, curve: tuple[float, ...]) -> np.ndarray | float:
    """PX4's math::interpolateN: ``curve`` at equally spaced points over [0, 1], clamped."""
    pts = np.linspace(0.0, 1.0, len(curve))
    return np.interp(x, pts, curve)


@dataclass(frozen=True)
class InputMap:
    """Per delta a :class:`Channel`; optionally a :class:`Swashplate` whose axes are sources named
    ``swashplate.collective``, ``swashplate.pitch``, ``swashplate.roll``."""

    channels: tuple[Channel, Channel, Channel, Channel]
    swashplate: Swashplate | None = None
    name: str = ""
    notes: str = ""
    swashplate_from_log: bool = False  # geometry to be read from the log's parameters
    _compiled: tuple = field(default=(), init=False, compare=False, repr=False)

    def __post_init__(self) -> None:
        if len(self.channels) != 4:
            raise InputMapError(f"an input map has four channels ({', '.join(AXES)})")
        for axis, ch in zip(AXES, self.channels, strict=True):
            if ch.source.startswith(SWASH_PREFIX):
                if ch.source[len(SWASH_PREFIX) :] not in SWASH_AXES:
                    raise InputMapError(
                        f"{axis}: source {ch.source!r}: the swashplate's axes are "
                        + ", ".join(SWASH_PREFIX + a for a in SWASH_AXES)
                    )
                if self.swashplate is None and not self.swashplate_from_log:
                    raise InputMapError(f"{axis}: source {ch.source!r} needs a [swashplate] table")

    # -- the compiled affine form ------------------------------------------------------------
    @property
    def uses_swashplate(self) -> bool:
        return any(ch.source.startswith(SWASH_PREFIX) for ch in self.channels)

    def _compile(self) -> tuple:
        """(sources, A (4, k), b (4,), curves, frame): deltas = A @ values + b, except the channels
        with a curve (j, source index, curve), which are computed apart."""
        if self.needs_log:
            raise InputMapError("the map takes a curve or its swashplate from the log: resolve it first")
        sources: list[str] = []

        def idx(name: str) -> int:
            if name not in sources:
                sources.append(name)
            return sources.index(name)

        swash: dict[str, list[tuple[int, float]]] = {}
        swash_b: dict[str, float] = {}
        if self.uses_swashplate:
            assert self.swashplate is not None
            sp = self.swashplate
            P = sp.inverse()  # (3, n)
            cols = [idx(s.source) for s in sp.servos]
            for a, axis in enumerate(SWASH_AXES):
                swash[axis] = []
                swash_b[axis] = 0.0
                for j, s in enumerate(sp.servos):
                    sc, off = s.normalise()
                    swash[axis].append((cols[j], float(P[a, j]) * sc))
                    swash_b[axis] += float(P[a, j]) * (off - s.trim)
        terms: list[list[tuple[int, float]]] = []
        consts: list[float] = []
        curves: list[tuple[int, int, tuple[float, ...]]] = []
        for j, ch in enumerate(self.channels):
            if ch.source.startswith(SWASH_PREFIX):
                axis = ch.source[len(SWASH_PREFIX) :]
                terms.append(swash[axis])
                consts.append(swash_b[axis])
                if ch.curve:
                    raise InputMapError(
                        f"{AXES[j]}: a curve applies to a logged source, not a swashplate axis"
                    )
            else:
                terms.append([(idx(ch.source), 1.0)])
                consts.append(0.0)
                if ch.curve:
                    curves.append((j, terms[-1][0][0], ch.curve))  # type: ignore[arg-type]
        A = np.zeros((4, len(sources)))
        b = np.zeros(4)
        for j, ch in enumerate(self.channels):
            if any(c[0] == j for c in curves):
                continue
            for m, w in terms[j]:
                A[j, m] += ch.scale * w
            b[j] = ch.scale * (consts[j] - ch.offset)
        frame = tuple(
            tuple((m, float(A[j, m])) for m in range(len(sources)) if A[j, m] != 0.0) for j in range(4)
        )
        return tuple(sources), A, b, tuple(curves), frame

    def compiled(self) -> tuple:
        if not self._compiled:
            object.__setattr__(self, "_compiled", self._compile())
        return self._compiled

    @property
    def sources(self) -> tuple[str, ...]:
        """The source names, in the order :meth:`apply` and :meth:`apply_frame` take them."""
        return self.compiled()[0]

    def apply(self, values: np.ndarray) -> np.ndarray:
        """Deltas (..., 4) from source values (..., k) in :attr:`sources` order (vectorised)."""
        _, A, b, curves, _ = self.compiled()
        V = np.asarray(values, dtype=float)
        D = V @ A.T + b
        for j, m, curve in curves:
            ch = self.channels[j]
            D[..., j] = ch.scale * (_interp_curve(V[..., m], curve) - ch.offset)
        return D

    def apply_frame(self, values: Sequence[float]) -> tuple[float, float, float, float]:
        """Deltas of one frame from its source values in :attr:`sources` order (plain Python)."""
        _, _, b, curves, frame = self.compiled()
        out = [float(b[0]), float(b[1]), float(b[2]), float(b[3])]
        for j in range(4):
            acc = out[j]
            for m, w in frame[j]:
                acc += w * values[m]
            out[j] = acc
        for j, m, curve in curves:
            ch = self.channels[j]
            out[j] = ch.scale * (float(_interp_curve(values[m], curve)) - ch.offset)
        return out[0], out[1], out[2], out[3]

    def apply_sources(self, sources: Mapping[str, np.ndarray]) -> np.ndarray:
        """Deltas (n, 4) from a mapping of source name to samples (n,); missing sources named."""
        missing = [s for s in self.sources if s not in sources]
        if missing:
            raise InputMapError(
                f"input map {self.name or ''}: source(s) not in the log: {', '.join(missing)}"
            )
        V = np.column_stack([np.asarray(sources[s], dtype=float) for s in self.sources])
        return self.apply(V)

    def servo_residual(self, sources: Mapping[str, np.ndarray]) -> np.ndarray | None:
        """Per servo, the part of its normalised position that the geometry does not explain
        (n, n_servos); None without a swashplate. Zero for three servos by construction."""
        sp = self.swashplate
        if sp is None:
            return None
        S = np.column_stack(
            [
                s.normalise()[0] * np.asarray(sources[s.source], dtype=float) + s.normalise()[1] - s.trim
                for s in sp.servos
            ]
        )
        M = sp.matrix()
        return S - (S @ sp.inverse().T) @ M.T

    # -- variants -----------------------------------------------------------------------------
    def with_swashplate(self, sp: Swashplate) -> InputMap:
        return InputMap(self.channels, sp, self.name, self.notes, False)

    def with_curves(self, curve: tuple[float, ...]) -> InputMap:
        """Channels whose curve is to come from the log get ``curve``."""
        chans = tuple(replace(c, curve=curve) if c.curve == LOG_CURVE else c for c in self.channels)
        return InputMap(chans, self.swashplate, self.name, self.notes, self.swashplate_from_log)  # type: ignore[arg-type]

    def with_channel(self, axis: str, **changes: Any) -> InputMap:
        j = AXES.index(axis)
        chans = list(self.channels)
        chans[j] = replace(chans[j], **changes)
        return InputMap(tuple(chans), self.swashplate, self.name, self.notes, self.swashplate_from_log)  # type: ignore[arg-type]

    def referenced(self) -> set[str]:
        """Every source the map names (the channels' and the swashplate servos'), resolved or not."""
        out = {c.source for c in self.channels if not c.source.startswith(SWASH_PREFIX)}
        if self.swashplate is not None:
            out |= {s.source for s in self.swashplate.servos}
        return out

    @property
    def needs_log(self) -> bool:
        """Does the map take a curve or the swashplate geometry from the log's parameters?"""
        return (self.swashplate_from_log and self.swashplate is None) or any(
            isinstance(c.curve, str) for c in self.channels
        )

    def describe(self) -> str:
        parts = []
        for axis, c in zip(AXES, self.channels, strict=True):
            s = f"{axis} = {'-' if c.sign < 0 else ''}{c.gain:g} x ({c.source}"
            s += f" - {c.offset:g})" if c.offset else ")"
            parts.append(s)
        sp = f"; swashplate {self.swashplate.kind}" if self.swashplate is not None else ""
        return "; ".join(parts) + sp


# --- validation of a map's table ---------------------------------------------------------------

_CHANNEL_KEYS = {"source", "sign", "gain", "offset", "curve"}
_SERVO_KEYS = {"source", "angle_deg", "arm_length", "collective", "trim", "reversed", "pwm"}
_SWASH_KEYS = {"type", "geometry", "sources", "servos", "phase_deg", "collective_reversed", "pwm", "reversed"}
_TOP_KEYS = {"name", "notes", "swashplate", *AXES}


def _number(where: str, key: str, v: Any, positive: bool = False) -> float:
    if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(float(v)):
        raise InputMapError(f"{where}: '{key}' must be a finite number, got {v!r}")
    if positive and v <= 0:
        raise InputMapError(f"{where}: '{key}' must be positive, got {v!r}")
    return float(v)


def _unknown(where: str, raw: Mapping[str, Any], allowed: set[str]) -> None:
    extra = sorted(set(raw) - allowed)
    if extra:
        raise InputMapError(f"{where}: unknown key(s) {extra} (allowed: {', '.join(sorted(allowed))})")


def _channel(where: str, raw: Any) -> Channel:
    if isinstance(raw, str):
        raw = {"source": raw}
    if not isinstance(raw, dict):
        raise InputMapError(f'{where}: must be a table such as {{ source = "...", sign = 1, gain = 1.0 }}')
    _unknown(where, raw, _CHANNEL_KEYS)
    src = raw.get("source")
    if not isinstance(src, str) or not src:
        raise InputMapError(f"{where}: 'source' must name the log field (a string)")
    sign = raw.get("sign", 1)
    if sign not in (1, -1) or isinstance(sign, bool):
        raise InputMapError(f"{where}: 'sign' must be 1 or -1, got {sign!r}")
    gain = _number(where, "gain", raw.get("gain", 1.0), positive=True)
    offset = _number(where, "offset", raw.get("offset", 0.0))
    curve_raw = raw.get("curve", ())
    curve: tuple[float, ...] | str
    if curve_raw == LOG_CURVE:
        curve = LOG_CURVE
    elif isinstance(curve_raw, list | tuple):
        curve = tuple(_number(where, "curve", x) for x in curve_raw)
        if len(curve) == 1:
            raise InputMapError(f"{where}: 'curve' needs at least two points")
    else:
        raise InputMapError(f"{where}: 'curve' must be a list of numbers or \"{LOG_CURVE}\"")
    return Channel(src, float(sign), gain, offset, curve)


def _pwm(where: str, raw: Any) -> tuple[float | None, float]:
    """(center, half range) from ``pwm = [min, center, max]`` (or [min, max])."""
    if raw is None:
        return None, 500.0
    if not isinstance(raw, list) or len(raw) not in (2, 3):
        raise InputMapError(f"{where}: 'pwm' must be [min, max] or [min, center, max] in microseconds")
    vals = [_number(where, "pwm", x) for x in raw]
    lo, hi = vals[0], vals[-1]
    ctr = vals[1] if len(vals) == 3 else 0.5 * (lo + hi)
    if not lo < ctr < hi:
        raise InputMapError(f"{where}: 'pwm' must be increasing (min < center < max), got {raw}")
    return ctr, 0.5 * (hi - lo)


def _swashplate(where: str, raw: Any) -> tuple[Swashplate | None, bool]:
    if not isinstance(raw, dict):
        raise InputMapError(f"{where}: must be a table")
    _unknown(where, raw, _SWASH_KEYS)
    if raw.get("geometry") == LOG_CURVE:
        if set(raw) - {"geometry"}:
            raise InputMapError(f'{where}: geometry = "log" takes the whole geometry from the log')
        return None, True
    if "geometry" in raw:
        raise InputMapError(f"{where}: 'geometry' can only be \"log\"")
    col_rev = raw.get("collective_reversed", False)
    if not isinstance(col_rev, bool):
        raise InputMapError(f"{where}: 'collective_reversed' must be true or false")
    phase = _number(where, "phase_deg", raw.get("phase_deg", 0.0))
    if "servos" in raw:
        if "type" in raw and raw["type"] != "custom":
            raise InputMapError(f"{where}: give either 'type' and 'sources', or 'servos'")
        servos_raw = raw["servos"]
        if not isinstance(servos_raw, list) or not 3 <= len(servos_raw) <= 4:
            raise InputMapError(f"{where}: 'servos' must be a list of three or four servo tables")
        servos = []
        for i, s in enumerate(servos_raw):
            w = f"{where}.servos[{i}]"
            if not isinstance(s, dict):
                raise InputMapError(f"{w}: must be a table")
            _unknown(w, s, _SERVO_KEYS)
            if not isinstance(s.get("source"), str):
                raise InputMapError(f"{w}: 'source' must name the log field of the servo")
            if "angle_deg" not in s:
                raise InputMapError(f"{w}: 'angle_deg' (azimuth, 0 at the front, 90 on the right) is needed")
            rev = s.get("reversed", False)
            if not isinstance(rev, bool):
                raise InputMapError(f"{w}: 'reversed' must be true or false")
            ctr, half = _pwm(w, s.get("pwm"))
            servos.append(
                Servo(
                    s["source"],
                    _number(w, "angle_deg", s["angle_deg"]) - phase,
                    _number(w, "arm_length", s.get("arm_length", 1.0)),
                    _number(w, "collective", s.get("collective", 1.0)),
                    _number(w, "trim", s.get("trim", 0.0)),
                    rev,
                    ctr,
                    half,
                )
            )
        sp = Swashplate(tuple(servos), -1.0 if col_rev else 1.0, "custom")
    else:
        kind = raw.get("type")
        if kind not in SWASH_TYPES:
            raise InputMapError(f"{where}: 'type' must be one of {', '.join(SWASH_TYPES)} (or give 'servos')")
        srcs = raw.get("sources")
        n = len(SWASH_TYPES[kind])
        if not isinstance(srcs, list) or len(srcs) != n or not all(isinstance(s, str) for s in srcs):
            raise InputMapError(f"{where}: 'sources' must list the {n} servos' log fields of a {kind} plate")
        rev = raw.get("reversed", [False] * n)
        if not isinstance(rev, list) or len(rev) != n or not all(isinstance(r, bool) for r in rev):
            raise InputMapError(f"{where}: 'reversed' must be a list of {n} true/false values")
        ctr, half = _pwm(where, raw.get("pwm"))
        sp = swashplate_of_type(kind, srcs, phase, CYCLIC_ARM, col_rev, rev, [ctr] * n, half)
    sp.inverse()  # the geometry must determine all three axes
    return sp, False


def from_dict(raw: Any, where: str = "inputs") -> InputMap:
    """Validate an ``[inputs]`` table and build its :class:`InputMap`."""
    if not isinstance(raw, dict):
        raise InputMapError(f"{where}: must be a table")
    _unknown(where, raw, _TOP_KEYS)
    missing = [a for a in AXES if a not in raw]
    if missing:
        raise InputMapError(f"{where}: missing channel(s) {', '.join(missing)}")
    sp, from_log = (None, False)
    if "swashplate" in raw:
        sp, from_log = _swashplate(f"{where}.swashplate", raw["swashplate"])
    chans = tuple(_channel(f"{where}.{a}", raw[a]) for a in AXES)
    for key in ("name", "notes"):
        if key in raw and not isinstance(raw[key], str):
            raise InputMapError(f"{where}: '{key}' must be a string")
    return InputMap(chans, sp, str(raw.get("name", "")), str(raw.get("notes", "")), from_log)  # type: ignore[arg-type]


def shipped() -> dict[str, Path]:
    """The shipped input maps by name (``heli_sitl/vehicles/inputs/NAME.toml``)."""
    return {p.stem: p for p in sorted(SHIPPED_DIR.glob("*.toml"))}


def load(name_or_path: str | Path) -> InputMap:
    """An input map from a TOML file (its ``[inputs]`` table) or a shipped map's name."""
    maps = shipped()
    path = maps.get(str(name_or_path), Path(name_or_path))
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise InputMapError(
            f"{name_or_path}: no such input map file (shipped maps: {', '.join(maps)})"
        ) from None
    except (OSError, UnicodeDecodeError) as exc:
        raise InputMapError(f"{path}: cannot read the input map ({exc})") from None
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise InputMapError(f"{path}: not valid TOML ({exc})") from None
    if "inputs" not in doc:
        raise InputMapError(f"{path}: no [inputs] table")
    return from_dict(doc["inputs"], f"{path}: [inputs]")
