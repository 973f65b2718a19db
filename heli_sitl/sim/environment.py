"""The atmosphere and the wind: ISA standard atmosphere, steady wind, Dryden turbulence.

Frames: NED. Heights in metres; the Dryden forms of MIL-F-8785C are written in feet, as the
specification does, and converted at the boundary.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.linalg import expm

from heli_sitl.compiled import kernel
from heli_sitl.sim.layout import Record

# ISA (ICAO Doc 7488) troposphere constants
ISA_T0 = 288.15  # sea-level temperature [K]
ISA_P0 = 101325.0  # sea-level pressure [Pa]
ISA_LAPSE = 0.0065  # temperature lapse rate [K/m]
ISA_R = 287.05287  # specific gas constant of dry air [J/(kg K)]
ISA_G0 = 9.80665  # standard gravity [m/s^2]
ISA_EXP = ISA_G0 / (ISA_R * ISA_LAPSE)  # 5.25588

FT = 0.3048  # metres per foot
KNOT = 0.514444  # metres per second per knot

# MIL-F-8785C: wind speed at 20 ft for the named intensities (light 15 kt, moderate 30 kt, severe 45 kt)
W20_INTENSITY: dict[str, float] = {"light": 15 * KNOT, "moderate": 30 * KNOT, "severe": 45 * KNOT}


@kernel
def isa_temperature(h_m: float) -> float:
    """ISA troposphere temperature [K] at geopotential altitude h [m]: T0 - L h."""
    return ISA_T0 - ISA_LAPSE * h_m


@kernel
def isa_pressure(h_m: float) -> float:
    """ISA troposphere static pressure [Pa] at geopotential altitude h [m]: p0 (T / T0)^(g0 / (R L))."""
    return ISA_P0 * ((ISA_T0 - ISA_LAPSE * h_m) / ISA_T0) ** ISA_EXP


@kernel
def isa_altitude(p_pa: float) -> float:
    """Pressure altitude [m] of a static pressure [Pa] (inverse of :func:`isa_pressure`)."""
    return ISA_T0 / ISA_LAPSE * (1.0 - (p_pa / ISA_P0) ** (1.0 / ISA_EXP))


@kernel
def isa_pressure_ratio(h_from: float, h_to: float) -> float:
    """p(h_to) / p(h_from) in the ISA troposphere: (T(h_to) / T(h_from))^(g0 / (R L))."""
    return ((ISA_T0 - ISA_LAPSE * h_to) / (ISA_T0 - ISA_LAPSE * h_from)) ** ISA_EXP


def isa(h_m: float, dT: float = 0.0) -> tuple[float, float, float]:
    """ISA troposphere at geopotential altitude h [m]: (temperature [K], pressure [Pa], density [kg/m^3]).

    ``dT`` offsets the temperature (an ISA+dT day) without changing the pressure law.
    """
    p = isa_pressure(h_m)
    T = isa_temperature(h_m) + dT
    return T, p, p / (ISA_R * T)


def dryden_scales(h_m: float, W20: float) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
    """MIL-F-8785C low-altitude (h < 1000 ft) scale lengths (L_u, L_v, L_w) [m] and intensities [m/s].

    L_w = h, L_u = L_v = h / (0.177 + 0.000823 h)^1.2, sigma_w = 0.1 W20,
    sigma_u = sigma_v = sigma_w / (0.177 + 0.000823 h)^0.4, with h in feet, clamped to [10, 1000] ft.
    """
    h = min(max(h_m / FT, 10.0), 1000.0)
    k = 0.177 + 0.000823 * h
    L_w = h * FT
    L_uv = h / k**1.2 * FT
    s_w = 0.1 * W20
    s_uv = s_w / k**0.4
    return (L_uv, L_uv, L_w), (s_uv, s_uv, s_w)


def _dryden_matrices(V: float, L: tuple[float, float, float]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """State-space (A, B, C') of the three Dryden shaping filters driven by unit white noise.

    u: H_u = sqrt(2 L_u / (pi V)) / (1 + T_u s); v, w: H = sqrt(L / (pi V)) (1 + sqrt(3) T s) / (1 + T s)^2,
    T = L / V (per unit sigma). States: [x_u, x1_v, x2_v, x1_w, x2_w]; C' maps the states to the
    three gusts (before the sigma scaling).
    """
    A = np.zeros((5, 5))
    B = np.zeros((5, 3))
    C = np.zeros((3, 5))
    T_u = L[0] / V
    A[0, 0] = -1.0 / T_u
    B[0, 0] = 1.0 / T_u
    C[0, 0] = math.sqrt(2.0 * L[0] / (math.pi * V))
    for ch, (i, Lc) in enumerate(((1, L[1]), (3, L[2])), start=1):
        T = Lc / V
        A[i, i] = -1.0 / T
        A[i + 1, i] = 1.0 / T
        A[i + 1, i + 1] = -1.0 / T
        B[i, ch] = 1.0 / T
        K = math.sqrt(Lc / (math.pi * V))
        C[ch, i] = K * math.sqrt(3.0)
        C[ch, i + 1] = K * (1.0 - math.sqrt(3.0))
    return A, B, C


class Dryden:
    """Dryden turbulence, MIL-F-8785C low-altitude form, as seen by a vehicle moving through it.

    The continuous shaping filters are driven by white noise of two-sided intensity pi (so that the
    one-sided spectra of the specification integrate to sigma^2) and discretized exactly (Van Loan)
    for the step ``dt``. The discretization is redone when the airspeed V or the height changes by
    more than 5 %. V is the speed of the vehicle relative to the mean wind, at least ``V_min``
    (at hover the turbulence is carried past by the mean wind; below V_min the frozen-field
    assumption gives no meaningful time scale).

    Gust axes: u along the mean wind (north when calm), v to its right, w down.
    """

    def __init__(
        self,
        W20: float,
        dt: float,
        rng: np.random.Generator,
        V_min: float = 1.0,
        mem: np.ndarray | None = None,
    ) -> None:
        self.W20 = float(W20)
        self.dt = float(dt)
        self.rng = rng
        # all numbers of the filters in one DRYDEN record (``mem``: its memory, a float64 array of
        # DRYDEN.size given by the owner, e.g. the vehicle's; else its own), these views of it
        # updated in place: the discretization (Ad, the noise factor Lq, C', the sigmas, the (V, h)
        # it was made for, V = 0: none yet), the state, the gusts, the block of white noise (the
        # same sequence drawn a block at a time) and the row of it used next
        self.buf = DRYDEN.flat(DRYDEN.new()) if mem is None else mem
        self.rec = self.buf.view(DRYDEN.dtype)  # read by name; the views below are of it
        r = self.rec
        r["V_min"] = V_min
        self.V_min = float(V_min)
        self._Ad = r["Ad"][0]
        self._Ad[:] = np.eye(5)
        self._Lq = r["Lq"][0]
        self._C = r["C"][0]
        self._sigma = r["sigma"][0]
        self._key = r["key"][0]
        self.state = r["x"][0]
        self._noise = r["noise"][0]
        self._row = r["row"]
        self._row[:] = NOISE_BLOCK
        self.gust = r["gust"][0]

    def _discretize(self, V: float, h: float) -> None:
        L, sigma = dryden_scales(h, self.W20)
        A, B, C = _dryden_matrices(V, L)
        q = math.pi  # two-sided white-noise intensity
        n = 5
        M = np.zeros((2 * n, 2 * n))
        M[:n, :n] = -A
        M[:n, n:] = q * (B @ B.T)
        M[n:, n:] = A.T
        E = expm(M * self.dt)  # Van Loan
        Ad = E[n:, n:].T
        Qd = Ad @ E[:n, n:]
        Qd = 0.5 * (Qd + Qd.T)
        w, U = np.linalg.eigh(Qd)
        self._Ad[:] = Ad
        self._Lq[:] = U * np.sqrt(np.clip(w, 0.0, None))
        self._C[:] = C
        self._sigma[:] = sigma
        self._key[:] = (V, h)

    def _refill(self) -> None:
        """The next block of standard normals."""
        self.rng.standard_normal(out=self._noise)
        self._row[:] = 0

    def step(self, h_m: float, V: float) -> np.ndarray:
        """Advance one step; gusts (u_g, v_g, w_g) [m/s] in the gust axes."""
        return self.advance(h_m, V).copy()

    def advance(self, h_m: float, V: float) -> np.ndarray:
        """:meth:`step` into the array ``gust`` (updated in place by the next step)."""
        while True:
            code = dryden_advance_buf(self.buf, h_m, V)
            if code == DRYDEN_OK:
                return self.gust
            self.prepare(code, h_m, V)

    def prepare(self, code: int, h_m: float, V: float) -> None:
        """What :func:`dryden_advance` asked for before it can step: a new discretization
        (``DRYDEN_DISCRETIZE``) or a new block of noise (``DRYDEN_NOISE``)."""
        if code == DRYDEN_DISCRETIZE:
            self._discretize(max(V, self.V_min), max(h_m, 10.0 * FT))
        else:
            self._refill()


def dryden_w20(sigma_uv: float, h_m: float) -> float:
    """The wind speed at 20 ft W20 [m/s] whose MIL-F-8785C low-altitude horizontal intensity at
    height ``h_m`` is ``sigma_uv`` [m/s] (:func:`dryden_scales` solved for W20)."""
    h = min(max(h_m / FT, 10.0), 1000.0)
    return 10.0 * sigma_uv * (0.177 + 0.000823 * h) ** 0.4


def dryden_gusts(
    n: int, dt: float, W20: float, h_m: float, V: float, rng: np.random.Generator, V_min: float = 1.0
) -> np.ndarray:
    """``n`` steps of ``dt`` of the SITL's Dryden turbulence at a constant height ``h_m`` [m] and
    airspeed ``V`` [m/s]: (n, 3) gusts (u along the mean wind, v to its right, w down) [m/s].

    The same filters and the same draws the SITL flies (:class:`Dryden`), for offline use (flights
    of the model without the SITL)."""
    d = Dryden(W20, dt, rng, V_min)
    out = np.empty((n, 3))
    for k in range(n):
        out[k] = d.advance(h_m, V)
    return out


NOISE_BLOCK = 256
DRYDEN_OK, DRYDEN_DISCRETIZE, DRYDEN_NOISE = 0, 1, 2
# the Dryden filters' numbers: the discretization (Ad, the noise factor Lq, C', the sigmas, the
# (V, h) it was made for), the state x, the gusts, the least airspeed, the block of white noise and
# the row of it used next (a whole number); the wind's: steady (NED), the gust axes
# (cos, sin of the mean wind's direction), the wind now (NED)
DRYDEN = Record(
    "Dryden", Ad=(5, 5), Lq=(5, 5), C=(3, 5), sigma=3, key=2, x=5, gust=3, V_min=1, row=1,
    noise=(NOISE_BLOCK, 5),
)  # fmt: skip
WIND = Record("Wind", steady=3, axes=2, value=3)
DF, WF = DRYDEN.offsets, WIND.offsets


@kernel
def dryden_advance(
    Ad: np.ndarray,
    Lq: np.ndarray,
    C: np.ndarray,
    sigma: np.ndarray,
    noise: np.ndarray,
    st: np.ndarray,
    key: np.ndarray,
    V_min: float,
    x: np.ndarray,
    out: np.ndarray,
    h_m: float,
    V: float,
) -> int:
    """One step of :class:`Dryden` at height ``h_m`` [m] and airspeed ``V`` [m/s], gusts into ``out``.

    Returns ``DRYDEN_OK``, or without stepping ``DRYDEN_DISCRETIZE`` when V or h (clamped to
    ``V_min`` and 10 ft) moved more than 5 % from those of the discretization, ``DRYDEN_NOISE``
    when the noise block is spent. ``st``: the row of ``noise`` used next (a whole number, float).
    """
    V = max(V, V_min)
    h = max(h_m, 10.0 * FT)
    kV, kh = key[0], key[1]
    if kV == 0.0 or abs(V - kV) > 0.05 * kV or abs(h - kh) > 0.05 * kh:
        return DRYDEN_DISCRETIZE
    row = int(st[0])
    if row == noise.shape[0]:
        return DRYDEN_NOISE
    _dryden_step(Ad, Lq, C, sigma, noise[row], x, out)
    st[0] = row + 1
    return DRYDEN_OK


@kernel
def dryden_advance_buf(dbuf: np.ndarray, h_m: float, V: float) -> int:
    """:func:`dryden_advance` on the arrays of a ``DRYDEN`` record (``Dryden.buf``)."""
    return dryden_advance(
        dbuf[DF.Ad : DF.Ad + 25].reshape((5, 5)), dbuf[DF.Lq : DF.Lq + 25].reshape((5, 5)),
        dbuf[DF.C : DF.C + 15].reshape((3, 5)), dbuf[DF.sigma : DF.sigma + 3],
        dbuf[DF.noise : DF.noise + NOISE_BLOCK * 5].reshape((NOISE_BLOCK, 5)), dbuf[DF.row : DF.row + 1],
        dbuf[DF.key : DF.key + 2], dbuf[DF.V_min], dbuf[DF.x : DF.x + 5], dbuf[DF.gust : DF.gust + 3],
        h_m, V,
    )  # fmt: skip


@kernel
def _dryden_step(
    Ad: np.ndarray,
    Lq: np.ndarray,
    C: np.ndarray,
    sigma: np.ndarray,
    n: np.ndarray,
    x: np.ndarray,
    out: np.ndarray,
) -> None:
    """x <- Ad x + Lq n; out <- sigma * (C x): one step of the discretized Dryden filters."""
    y = np.empty(5)
    for i in range(5):
        a = 0.0
        b = 0.0
        for j in range(5):
            a += Ad[i, j] * x[j]
            b += Lq[i, j] * n[j]
        y[i] = a + b
    for i in range(5):
        x[i] = y[i]
    for i in range(3):
        acc = 0.0
        for j in range(5):
            acc += C[i, j] * x[j]
        out[i] = sigma[i] * acc


@dataclass(frozen=True)
class WindConfig:
    """Steady wind (NED, the velocity of the air [m/s]) and turbulence (W20 [m/s], 0 = none)."""

    steady_ned: tuple[float, float, float] = (0.0, 0.0, 0.0)
    turbulence_W20: float = 0.0


class Wind:
    """The wind the vehicle flies in: a steady vector plus Dryden turbulence (when W20 > 0).

    ``mem``, ``dryden_mem``: the memory of its ``WIND`` record and of the filters' ``DRYDEN``
    record, given by the owner (the vehicle's); else its own.
    """

    def __init__(
        self,
        config: WindConfig,
        dt: float,
        rng: np.random.Generator,
        mem: np.ndarray | None = None,
        dryden_mem: np.ndarray | None = None,
    ) -> None:
        self.config = config
        self.buf = WIND.flat(WIND.new()) if mem is None else mem
        self.rec = self.buf.view(WIND.dtype)  # read by name; steady, axes and value below are views of it
        r = self.rec
        self.steady = r["steady"][0]
        self.steady[:] = np.asarray(config.steady_ned, dtype=float)
        self.dryden = (
            Dryden(config.turbulence_W20, dt, rng, mem=dryden_mem) if config.turbulence_W20 > 0 else None
        )
        self.gust_axes = self.dryden.gust if self.dryden is not None else np.array([0.0, 0.0, 0.0])
        self.value = r["value"][0]  # NED [m/s], updated in place
        self.value[:] = self.steady
        # the gust axes: u_g along the mean wind (the air's motion over the ground), else north
        st = self.steady
        chi = math.atan2(st[1], st[0]) if (st[0] or st[1]) else 0.0
        self.axes = r["axes"][0]
        self.axes[:] = (math.cos(chi), math.sin(chi))

    def step(self, height_m: float, v_ned: np.ndarray) -> np.ndarray:
        """Advance one step for a vehicle at ``height_m`` above ground moving at ``v_ned``; wind NED."""
        d = self.dryden
        if d is None:
            return self.value
        while True:
            code = wind_step_buf(d.buf, self.buf, height_m, v_ned)
            if code == DRYDEN_OK:
                return self.value
            d.prepare(code, height_m, wind_airspeed(self.steady, v_ned))


@kernel
def wind_airspeed(steady: np.ndarray, v_ned: np.ndarray) -> float:
    """Speed of the vehicle relative to the mean wind [m/s] (the Dryden filters' V)."""
    rn, re, rd = steady[0] - v_ned[0], steady[1] - v_ned[1], steady[2] - v_ned[2]
    return math.sqrt(rn * rn + re * re + rd * rd)


@kernel
def wind_step(
    Ad: np.ndarray,
    Lq: np.ndarray,
    C: np.ndarray,
    sigma: np.ndarray,
    noise: np.ndarray,
    st: np.ndarray,
    key: np.ndarray,
    V_min: float,
    x: np.ndarray,
    gust: np.ndarray,
    steady: np.ndarray,
    axes: np.ndarray,
    value: np.ndarray,
    height_m: float,
    v_ned: np.ndarray,
) -> int:
    """:meth:`Wind.step` compiled: the Dryden gusts (``dryden_advance``) rotated from the gust
    axes (u along the mean wind, ``axes`` = (cos, sin) of its direction) to NED and added to the
    steady wind, into ``value``. Returns the code of :func:`dryden_advance` (not OK: nothing done).
    """
    code = dryden_advance(
        Ad, Lq, C, sigma, noise, st, key, V_min, x, gust, height_m, wind_airspeed(steady, v_ned)
    )
    if code != DRYDEN_OK:
        return code
    c, s = axes[0], axes[1]
    value[0] = steady[0] + c * gust[0] - s * gust[1]
    value[1] = steady[1] + s * gust[0] + c * gust[1]
    value[2] = steady[2] + gust[2]
    return DRYDEN_OK


@kernel
def wind_step_buf(dbuf: np.ndarray, wbuf: np.ndarray, height_m: float, v_ned: np.ndarray) -> int:
    """:func:`wind_step` on the arrays of a ``DRYDEN`` record (``dbuf``) and a ``WIND`` record
    (``wbuf``)."""
    return wind_step(
        dbuf[DF.Ad : DF.Ad + 25].reshape((5, 5)), dbuf[DF.Lq : DF.Lq + 25].reshape((5, 5)),
        dbuf[DF.C : DF.C + 15].reshape((3, 5)), dbuf[DF.sigma : DF.sigma + 3],
        dbuf[DF.noise : DF.noise + NOISE_BLOCK * 5].reshape((NOISE_BLOCK, 5)), dbuf[DF.row : DF.row + 1],
        dbuf[DF.key : DF.key + 2], dbuf[DF.V_min], dbuf[DF.x : DF.x + 5], dbuf[DF.gust : DF.gust + 3],
        wbuf[WF.steady : WF.steady + 3], wbuf[WF.axes : WF.axes + 2], wbuf[WF.value : WF.value + 3],
        height_m, v_ned,
    )  # fmt: skip
