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

PX4 can linearise its servos (``CA_MAX_SVO_THROW`` > 0, the throw angle theta_max of a servo
arm at full deflection): it sends ``asin(sin(theta_max) s) / theta_max`` for the mixed position
``s``, which the map undoes (``sin(theta_max y) / sin(theta_max)``) before inverting the plate.

An optional ``rotor`` channel says how the main rotor's speed is commanded: a ``switch`` (run at
``threshold`` and above, the SITL's rotor then runs up on its own) or a ``governor`` setpoint (the
throttle, ``full`` giving the nominal rotor speed: PX4 ramps its throttle over
``COM_SPOOLUP_TIME`` and the rotor follows it).

A map is compiled once into one flat program (:data:`PROGRAM`): per source its index in the input
vector, its normalisation and linearisation, then the affine matrix and the curves, and the rotor
channel. :func:`program_deltas` runs it on one frame (compiled; the SITL calls it from its
lockstep step), :meth:`InputMap.apply` on many rows. Live, the sources are HIL_ACTUATOR_CONTROLS
channels: ``controls[i]``, or PX4's actuator names placed by its output functions
(:func:`px4_output_channels`). No I/O here: maps come from dicts (a vehicle file's ``[inputs]``
table, a ``--inputs`` file) through :func:`from_dict`.
"""

from __future__ import annotations

import math
import re
import tomllib
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from heli_sitl.compiled import kernel
from heli_sitl.sim.layout import Record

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
    max_throw_deg: float = 0.0  # PX4 CA_MAX_SVO_THROW: servo linearisation (0: off)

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
    ``CA_SP0_ARM_Ln``, ``CA_SV_CSn_TRIM`` and ``CA_MAX_SVO_THROW`` [deg] (PX4 1.16 on; absent or 0:
    no servo linearisation). The servo sources default to ``actuator_servos.control[i]``, the first
    after the tail servo when ``CA_AIRFRAME`` is 11."""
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
    throw = float(params.get("CA_MAX_SVO_THROW", 0.0))
    if not 0.0 <= throw < 90.0:
        raise InputMapError(f"CA_MAX_SVO_THROW {throw:g}: the servo throw must be 0 (off) up to below 90 deg")
    return Swashplate(tuple(servos), 1.0, f"PX4 {n}-servo", throw)


# PX4's output functions (PWM_MAIN_FUNCn): Motor1..12 are 101..112, Servo1..8 are 201..208
PX4_MOTOR1, PX4_SERVO1 = 101, 201
PX4_OUTPUTS = 16  # HIL_ACTUATOR_CONTROLS channels, PWM_MAIN_FUNC1..16


def px4_alias(name: str, params: Mapping[str, float]) -> str:
    """PX4's actuator behind an alias: ``tail`` is ``actuator_motors.control[1]`` (a tail ESC,
    ``CA_AIRFRAME`` 10) or ``actuator_servos.control[0]`` (a tail servo, 11); others unchanged."""
    if name == "tail":
        ca = int(params.get("CA_AIRFRAME", 10))
        return "actuator_servos.control[0]" if ca == 11 else "actuator_motors.control[1]"
    return name


def px4_output_channels(params: Mapping[str, float]) -> dict[str, int]:
    """The HIL_ACTUATOR_CONTROLS channel of each of PX4's actuators, by its output functions: the
    output ``i`` (0-based) with ``PWM_MAIN_FUNC{i+1}`` Motor ``m`` (101 + m) carries
    ``actuator_motors.control[m]``, Servo ``s`` (201 + s) ``actuator_servos.control[s]``
    (``SimulatorMavlink`` sends ``actuator_outputs_sim`` in output order)."""
    out: dict[str, int] = {}
    for i in range(PX4_OUTPUTS):
        f = int(params.get(f"PWM_MAIN_FUNC{i + 1}", 0))
        if PX4_MOTOR1 <= f < PX4_MOTOR1 + 12:
            out.setdefault(f"actuator_motors.control[{f - PX4_MOTOR1}]", i)
        elif PX4_SERVO1 <= f < PX4_SERVO1 + 8:
            out.setdefault(f"actuator_servos.control[{f - PX4_SERVO1}]", i)
    return out


def px4_live(imap: InputMap, params: Mapping[str, float]) -> tuple[InputMap, Callable[[str], int]]:
    """A PX4 map made ready for HIL_ACTUATOR_CONTROLS: its swashplate geometry from ``params`` if
    the map takes it from the log, servos reversed where ``PWM_MAIN_REV`` says so, and the channel
    of each source (PX4's actuator names and aliases placed by :func:`px4_output_channels`;
    ``controls[i]`` as it is)."""
    chans = px4_output_channels(params)

    def channel_of(name: str) -> int:
        if _CONTROL.match(name):
            return control_channel(name)
        actuator = px4_alias(name, params)
        if actuator not in chans:
            placed = sorted(chans.items(), key=lambda kv: kv[1])
            have = ", ".join(f"{k} -> controls[{v}]" for k, v in placed)
            raise InputMapError(
                f"source {name!r} ({actuator}): no PWM_MAIN_FUNCn output carries it "
                f"(outputs: {have or 'none'})"
            )
        return chans[actuator]

    if imap.swashplate_from_log and imap.swashplate is None:
        imap = imap.with_swashplate(swashplate_px4(params))
    if any(isinstance(c.curve, str) for c in imap.channels):
        raise InputMapError(
            f"input map {imap.name or ''}: a curve from the log applies to logged setpoints, not to "
            "HIL_ACTUATOR_CONTROLS outputs"
        )
    sp = imap.swashplate
    rev = int(params.get("PWM_MAIN_REV", 0))
    if sp is not None and rev:
        servos = tuple(
            replace(s, reversed=s.reversed != bool(rev >> channel_of(s.source) & 1)) for s in sp.servos
        )
        imap = imap.with_swashplate(replace(sp, servos=servos))
    return imap, channel_of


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


@dataclass(frozen=True)
class Rotor:
    """How the main rotor's speed is commanded: a ``switch`` (run at ``threshold`` and above) or a
    ``governor`` setpoint (speed ratio = source / ``full``, within 0..1)."""

    source: str
    mode: str = "switch"
    threshold: float = 0.5
    full: float = 1.0


ROTOR_MODES = ("switch", "governor")

# --- the compiled form ------------------------------------------------------------------------
K_MAX = 16  # sources of a program (HIL_ACTUATOR_CONTROLS carries 16 channels)
CURVE_MAX = 16  # points of a curve
# per source: its index in the input vector, normalisation (scale, offset) and linearisation throw
# [rad] (0: none); the affine part deltas = A y + b over the normalised, de-linearised sources y;
# per delta an optional curve of one source (index, points, count, scale, offset); the rotor channel
# (source index or -1, mode 0 switch / 1 governor, threshold or full-speed throttle)
PROGRAM = Record(
    "InputProgram", k=1, src=K_MAX, scale=K_MAX, offset=K_MAX, throw=K_MAX, A=(4, K_MAX), b=4,
    curve_src=4, curve_n=4, curve_scale=4, curve_offset=4, curve=(4, CURVE_MAX),
    rotor_src=1, rotor_mode=1, rotor_param=1,
)  # fmt: skip
PG = PROGRAM.offsets


@kernel
def _curve_at(prog: np.ndarray, j: int, x: float) -> float:
    """PX4's math::interpolateN: curve ``j``'s points equally spaced over [0, 1], clamped."""
    n = int(prog[PG.curve_n + j])
    c = PG.curve + j * CURVE_MAX
    if not x > 0.0:  # also NaN: the first point (a NaN source is caught by the rules' finiteness)
        return prog[c] if x <= 0.0 else x
    if x >= 1.0:
        return prog[c + n - 1]
    f = x * (n - 1)
    i = int(f)
    return prog[c + i] + (f - i) * (prog[c + i + 1] - prog[c + i])


@kernel
def program_deltas(values: np.ndarray, prog: np.ndarray, out: np.ndarray) -> None:
    """The four deltas of one frame into ``out`` from the input vector ``values`` (a program of
    :data:`PROGRAM`: each source normalised, de-linearised, then the affine part and the curves)."""
    for i in range(4):
        out[i] = prog[PG.b + i]
    k = int(prog[PG.k])
    for j in range(k):
        y = prog[PG.scale + j] * values[int(prog[PG.src + j])] + prog[PG.offset + j]
        th = prog[PG.throw + j]
        if th > 0.0:  # undo PX4's asin(sin(th) s) / th
            y = math.sin(min(1.0, max(-1.0, y)) * th) / math.sin(th)
        for i in range(4):
            a = prog[PG.A + i * K_MAX + j]
            if a != 0.0:
                out[i] += a * y
    for i in range(4):
        m = int(prog[PG.curve_src + i])
        if m >= 0:
            x = values[int(prog[PG.src + m])]
            out[i] = prog[PG.curve_scale + i] * (_curve_at(prog, i, x) - prog[PG.curve_offset + i])


@kernel
def program_rotor(values: np.ndarray, prog: np.ndarray) -> float:
    """The rotor speed setpoint (0..1) of one frame; NaN where the rotor source is not finite or
    the map has no rotor channel."""
    m = int(prog[PG.rotor_src])
    if m < 0:
        return np.nan
    v = values[m]
    if not np.isfinite(v):
        return np.nan
    if prog[PG.rotor_mode] == 0.0:
        return 1.0 if v >= prog[PG.rotor_param] else 0.0
    return min(1.0, max(0.0, v / prog[PG.rotor_param]))


@kernel
def _apply_rows(V: np.ndarray, prog: np.ndarray, D: np.ndarray) -> None:
    for r in range(V.shape[0]):
        program_deltas(V[r], prog, D[r])


_CONTROL = re.compile(r"^controls\[(\d+)\]$")


def is_control(name: str) -> bool:
    """Is ``name`` a HIL_ACTUATOR_CONTROLS channel (``controls[i]``)?"""
    return _CONTROL.match(name) is not None


def needs_px4(imap: InputMap) -> bool:
    """Does a live map need PX4's parameters (its geometry from them, or PX4 actuator names)?"""
    names = imap.referenced() | ({imap.rotor.source} if imap.rotor else set())
    return imap.swashplate_from_log or not all(is_control(n) for n in names)


def control_channel(name: str) -> int:
    """The HIL_ACTUATOR_CONTROLS channel of a source named ``controls[i]`` (i in 0..15)."""
    m = _CONTROL.match(name)
    if not m or not 0 <= int(m.group(1)) < 16:
        raise InputMapError(
            f"source {name!r} is not a HIL_ACTUATOR_CONTROLS channel (controls[0] .. controls[15])"
        )
    return int(m.group(1))


@dataclass(frozen=True)
class InputMap:
    """Per delta a :class:`Channel`; optionally a :class:`Swashplate` whose axes are sources named
    ``swashplate.collective``, ``swashplate.pitch``, ``swashplate.roll``, and a :class:`Rotor`."""

    channels: tuple[Channel, Channel, Channel, Channel]
    swashplate: Swashplate | None = None
    name: str = ""
    notes: str = ""
    swashplate_from_log: bool = False  # geometry to be read from the log's parameters
    rotor: Rotor | None = None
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
                if ch.curve:
                    raise InputMapError(f"{axis}: a curve applies to a logged source, not a swashplate axis")

    # -- the compiled form ---------------------------------------------------------------------
    @property
    def uses_swashplate(self) -> bool:
        return any(ch.source.startswith(SWASH_PREFIX) for ch in self.channels)

    def _compile(self) -> tuple[tuple[str, ...], np.ndarray]:
        """(sources, program): the program with source ``j`` at index ``j`` of the input vector."""
        if self.needs_log:
            raise InputMapError("the map takes a curve or its swashplate from the log: resolve it first")
        sources: list[str] = []
        pre: list[tuple[float, float, float]] = []  # per source: scale, offset, throw [rad]

        def idx(name: str, norm: tuple[float, float, float] = (1.0, 0.0, 0.0)) -> int:
            if name in sources:
                j = sources.index(name)
                if pre[j] != norm:
                    raise InputMapError(f"source {name!r} is used both as a servo and as a plain value")
                return j
            sources.append(name)
            pre.append(norm)
            return len(sources) - 1

        swash: dict[str, list[tuple[int, float]]] = {}
        swash_b: dict[str, float] = {}
        if self.uses_swashplate:
            assert self.swashplate is not None
            sp = self.swashplate
            P = sp.inverse()  # (3, n)
            throw = math.radians(sp.max_throw_deg)
            cols = [idx(s.source, (*s.normalise(), throw)) for s in sp.servos]
            for a, axis in enumerate(SWASH_AXES):
                swash[axis] = [(cols[j], float(P[a, j])) for j in range(len(sp.servos))]
                swash_b[axis] = -sum(float(P[a, j]) * s.trim for j, s in enumerate(sp.servos))
        prog = PROGRAM.new()
        r = prog[0]
        r["curve_src"] = -1
        for j, ch in enumerate(self.channels):
            if ch.source.startswith(SWASH_PREFIX):
                axis = ch.source[len(SWASH_PREFIX) :]
                for m, w in swash[axis]:
                    r["A"][j, m] += ch.scale * w
                r["b"][j] = ch.scale * (swash_b[axis] - ch.offset)
            elif ch.curve:
                curve = ch.curve
                assert isinstance(curve, tuple)
                if len(curve) > CURVE_MAX:
                    raise InputMapError(f"{AXES[j]}: a curve has at most {CURVE_MAX} points")
                r["curve_src"][j] = idx(ch.source)
                r["curve_n"][j] = len(curve)
                r["curve"][j, : len(curve)] = curve
                r["curve_scale"][j], r["curve_offset"][j] = ch.scale, ch.offset
            else:
                r["A"][j, idx(ch.source)] += ch.scale
                r["b"][j] = -ch.scale * ch.offset
        if len(sources) > K_MAX:
            raise InputMapError(f"an input map reads at most {K_MAX} sources ({len(sources)} given)")
        r["k"] = len(sources)
        r["src"][: len(sources)] = np.arange(len(sources))
        for j, (sc, off, th) in enumerate(pre):
            r["scale"][j], r["offset"][j], r["throw"][j] = sc, off, th
        r["rotor_src"] = -1
        return tuple(sources), PROGRAM.flat(prog).copy()

    def compiled(self) -> tuple[tuple[str, ...], np.ndarray]:
        if not self._compiled:
            object.__setattr__(self, "_compiled", self._compile())
        return self._compiled

    @property
    def sources(self) -> tuple[str, ...]:
        """The source names, in the order :meth:`apply` and :meth:`apply_frame` take them."""
        return self.compiled()[0]

    def program(self, channel_of: Callable[[str], int] = control_channel) -> np.ndarray:
        """The program for a live input vector: ``channel_of(source)`` is each source's index in it
        (default: sources named ``controls[i]``, HIL_ACTUATOR_CONTROLS' channels), the rotor channel
        included (required)."""
        sources, prog = self.compiled()
        out = prog.copy()
        for j, name in enumerate(sources):
            out[PG.src + j] = channel_of(name)
        if self.rotor is None:
            raise InputMapError(f"input map {self.name or ''}: no rotor channel (a [inputs] 'rotor' table)")
        out[PG.rotor_src] = channel_of(self.rotor.source)
        out[PG.rotor_mode] = ROTOR_MODES.index(self.rotor.mode)
        out[PG.rotor_param] = self.rotor.threshold if self.rotor.mode == "switch" else self.rotor.full
        return out

    def apply(self, values: np.ndarray) -> np.ndarray:
        """Deltas (..., 4) from source values (..., k) in :attr:`sources` order."""
        _, prog = self.compiled()
        V = np.asarray(values, dtype=float)
        flat = np.ascontiguousarray(V.reshape(-1, V.shape[-1]) if V.ndim else V.reshape(1, 1))
        D = np.zeros((flat.shape[0], 4))
        _apply_rows(flat, prog, D)
        return D.reshape(*V.shape[:-1], 4)

    def apply_frame(self, values: Sequence[float]) -> tuple[float, float, float, float]:
        """Deltas of one frame from its source values in :attr:`sources` order."""
        _, prog = self.compiled()
        out = np.zeros(4)
        program_deltas(np.asarray(values, dtype=float), prog, out)
        return float(out[0]), float(out[1]), float(out[2]), float(out[3])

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
        th = math.radians(sp.max_throw_deg)
        cols = []
        for s in sp.servos:
            y = s.normalise()[0] * np.asarray(sources[s.source], dtype=float) + s.normalise()[1]
            if th > 0.0:
                y = np.sin(np.clip(y, -1.0, 1.0) * th) / math.sin(th)
            cols.append(y - s.trim)
        S = np.column_stack(cols)
        M = sp.matrix()
        return S - (S @ sp.inverse().T) @ M.T

    # -- the forward direction ----------------------------------------------------------------
    def outputs(
        self,
        deltas: Sequence[float],
        run: float,
        channel_of: Callable[[str], int] = control_channel,
        n: int = 16,
    ) -> np.ndarray:
        """The ``n`` output values a flight controller mixing as this map assumes sends for
        ``deltas`` and the rotor command ``run`` (0..1): each source's value that the map reads back
        as the deltas (the swashplate mixed forward, servo linearisation and normalisation undone
        backwards), placed by ``channel_of``. A switch rotor gets 1 (or its threshold if above) when
        ``run``, a governor ``run`` times its full-speed value. Channels with a curve cannot be
        mixed forward."""
        if self.needs_log:
            raise InputMapError("the map takes a curve or its swashplate from the log: resolve it first")
        values: dict[str, float] = {}
        axes = {a: 0.0 for a in SWASH_AXES}
        for j, ch in enumerate(self.channels):
            if ch.curve:
                raise InputMapError(f"{AXES[j]}: a channel with a curve cannot be mixed forward")
            v = float(deltas[j]) / ch.scale + ch.offset
            if ch.source.startswith(SWASH_PREFIX):
                axes[ch.source[len(SWASH_PREFIX) :]] = v
            else:
                values[ch.source] = v
        sp = self.swashplate
        if sp is not None and self.uses_swashplate:
            th = math.radians(sp.max_throw_deg)
            pos = sp.matrix() @ np.array([axes[a] for a in SWASH_AXES]) + sp.trims
            for s, y in zip(sp.servos, pos, strict=True):
                if th > 0.0:  # PX4's getLinearServoOutput
                    y = math.asin(math.sin(th) * min(1.0, max(-1.0, float(y)))) / th
                sc, off = s.normalise()
                values[s.source] = (float(y) - off) / sc
        r = self.rotor
        if r is not None:
            values[r.source] = (
                (max(r.threshold, 1.0) if run >= 0.5 else 0.0) if r.mode == "switch" else run * r.full
            )
        out = np.zeros(n)
        for name, v in values.items():
            out[channel_of(name)] = v
        return out

    # -- variants -----------------------------------------------------------------------------
    def with_swashplate(self, sp: Swashplate) -> InputMap:
        return replace(self, swashplate=sp, swashplate_from_log=False)

    def with_curves(self, curve: tuple[float, ...]) -> InputMap:
        """Channels whose curve is to come from the log get ``curve``."""
        chans = tuple(replace(c, curve=curve) if c.curve == LOG_CURVE else c for c in self.channels)
        return replace(self, channels=chans)

    def with_channel(self, axis: str, **changes: Any) -> InputMap:
        j = AXES.index(axis)
        chans = list(self.channels)
        chans[j] = replace(chans[j], **changes)
        return replace(self, channels=tuple(chans))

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
        r = self.rotor
        if r is not None:
            sp += f"; rotor {r.mode} from {r.source}" + (
                f" (run at >= {r.threshold:g})" if r.mode == "switch" else f" (nominal speed at {r.full:g})"
            )
        return "; ".join(parts) + sp


# --- validation of a map's table ---------------------------------------------------------------

_CHANNEL_KEYS = {"source", "sign", "gain", "offset", "curve"}
_SERVO_KEYS = {"source", "angle_deg", "arm_length", "collective", "trim", "reversed", "pwm"}
_SWASH_KEYS = {"type", "geometry", "sources", "servos", "phase_deg", "collective_reversed", "pwm", "reversed"}
_ROTOR_KEYS = {"source", "mode", "threshold", "full"}
_TOP_KEYS = {"name", "notes", "swashplate", "rotor", *AXES}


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


def _rotor(where: str, raw: Any) -> Rotor:
    if not isinstance(raw, dict):
        raise InputMapError(f'{where}: must be a table such as {{ source = "controls[4]", mode = "switch" }}')
    _unknown(where, raw, _ROTOR_KEYS)
    src = raw.get("source")
    if not isinstance(src, str) or not src:
        raise InputMapError(f"{where}: 'source' must name the rotor's command (a string)")
    mode = raw.get("mode", "switch")
    if mode not in ROTOR_MODES:
        raise InputMapError(f"{where}: 'mode' must be one of {', '.join(ROTOR_MODES)}, got {mode!r}")
    if (mode == "switch" and "full" in raw) or (mode == "governor" and "threshold" in raw):
        raise InputMapError(f"{where}: a switch takes 'threshold', a governor 'full'")
    threshold = _number(where, "threshold", raw.get("threshold", 0.5))
    full = _number(where, "full", raw.get("full", 1.0), positive=True)
    return Rotor(src, mode, threshold, full)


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
    rotor = _rotor(f"{where}.rotor", raw["rotor"]) if "rotor" in raw else None
    return InputMap(chans, sp, str(raw.get("name", "")), str(raw.get("notes", "")), from_log, rotor)  # type: ignore[arg-type]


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
