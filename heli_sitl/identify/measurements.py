"""Steps 1 and 2 of the parameter determination: direct measurement and ground tests.

Pure functions from raw measurements to model parameters, each fit returning its residual:

- blade and paddle inertias about the rotor shaft from their masses (uniform slender bodies),
- CG as the least-squares intersection of the suspension lines, and the six hub / fin locations
  (Table 3, category A) relative to it,
- moments of inertia from trifilar-pendulum periods, J = m g r^2 T^2 / (4 pi^2 L) (category B),
- Bell-Hiller linkage ratios from the airfoil deflection tests, least squares through the origin
  (category C),
- K_col, theta_col_0 and K_ped, theta_ped_0 by least squares on the pitch curves (Fig 4), and the lumped
  K_P K_a and K_I K_a from the yaw-gyro step response (category D).

Frames: the measurement frame is body axes (x forward, y right, z down) with any origin; D_* are
distances behind the CG (x_cg - x), H_* heights above it (z_cg - z). SI units.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

# Table 2 quantities taken as measured (the step-1 entries of a measurements file)
DIRECT_PARAMS: tuple[str, ...] = (
    "R_mr",
    "R_sb_in",
    "R_sb_out",
    "R_tr",
    "S_fx",
    "S_fy",
    "S_fz",
    "S_hf",
    "S_vf",
    "b_mr",
    "b_tr",
    "c_mr",
    "c_sb",
    "c_tr",
    "e_mr",
    "g",
    "m",
    "n_tr",
    "Omega_mr",
    "rho",
)


class MeasurementError(ValueError):
    """A measurement that cannot give a parameter; the message names it and says why."""


@dataclass(frozen=True)
class Fit:
    """A fitted value with its residual (rms, in the unit of the fitted data) and data count."""

    value: float
    residual: float
    n: int


def _finite_positive(name: str, value: float) -> float:
    v = float(value)
    if not math.isfinite(v) or v <= 0:
        raise MeasurementError(f"{name} must be a positive number, got {value}")
    return v


# --- step 1: inertias from masses -------------------------------------------------------------------


def rod_inertia(mass: float, r_in: float, r_out: float) -> float:
    """Inertia [kg m^2] about the shaft of a uniform slender body from radius r_in to r_out.

    I = m (r_out^2 + r_out r_in + r_in^2) / 3 (a rod about one end when r_in = 0).
    """
    m = _finite_positive("mass", mass)
    if not 0 <= r_in < r_out:
        raise MeasurementError(f"radii must satisfy 0 <= inner < outer, got {r_in} and {r_out} m")
    return m * (r_out**2 + r_out * r_in + r_in**2) / 3.0


def blade_inertia(blade_mass: float, root_radius: float, R_mr: float) -> float:
    """I_beta_mr: one main rotor blade from its root (grip) to the tip R_mr, about the shaft."""
    return rod_inertia(blade_mass, root_radius, R_mr)


def paddle_inertia(paddle_mass: float, R_sb_in: float, R_sb_out: float, rod_mass: float = 0.0) -> float:
    """I_beta_sb: one stabilizer-bar paddle (R_sb_in to R_sb_out) plus, optionally, the rod half from the
    shaft to the paddle (``rod_mass`` for that half), about the shaft."""
    inertia = rod_inertia(paddle_mass, R_sb_in, R_sb_out)
    if rod_mass:
        inertia += rod_inertia(rod_mass, 0.0, R_sb_in)
    return inertia


# --- step 2: CG from suspension lines ---------------------------------------------------------------


@dataclass(frozen=True)
class CG:
    position: np.ndarray  # in the measurement frame [m]
    residual: float  # rms distance of the CG from the suspension lines [m]
    n: int


def cg_from_suspension(points: np.ndarray, directions: np.ndarray) -> CG:
    """Least-squares intersection of suspension lines (a point on each and its direction).

    Minimizes sum_i |(I - d_i d_i^T)(c - p_i)|^2; needs two non-parallel lines at least.
    """
    P = np.asarray(points, dtype=float).reshape(-1, 3)
    D = np.asarray(directions, dtype=float).reshape(-1, 3)
    if P.shape[0] != D.shape[0]:
        raise MeasurementError("CG: every suspension line needs a point and a direction")
    if P.shape[0] < 2:
        raise MeasurementError(f"CG: {P.shape[0]} suspension line(s); at least 2 (3 recommended) are needed")
    norms = np.linalg.norm(D, axis=1)
    if np.any(norms == 0) or not np.all(np.isfinite(norms)):
        raise MeasurementError("CG: a suspension line has a zero or invalid direction")
    D = D / norms[:, None]
    A = np.zeros((3, 3))
    b = np.zeros(3)
    for p, d in zip(P, D, strict=True):
        Pr = np.eye(3) - np.outer(d, d)
        A += Pr
        b += Pr @ p
    if np.linalg.cond(A) > 1e8:
        raise MeasurementError(
            "CG: the suspension lines are (nearly) parallel; hang the helicopter elsewhere"
        )
    c = np.linalg.solve(A, b)
    dist = [np.linalg.norm((np.eye(3) - np.outer(d, d)) @ (c - p)) for p, d in zip(P, D, strict=True)]
    return CG(c, float(np.sqrt(np.mean(np.square(dist)))), int(P.shape[0]))


def locations(cg: np.ndarray, components: dict[str, np.ndarray]) -> dict[str, float]:
    """Table 3 category A from the component positions: D_hf, D_tr, D_vf, H_mr, H_tr, H_vf [m]."""
    need = {
        "main_rotor_hub": ("H_mr",),
        "tail_rotor_hub": ("D_tr", "H_tr"),
        "horizontal_stabilizer": ("D_hf",),
        "vertical_stabilizer": ("D_vf", "H_vf"),
    }
    out = {}
    for comp, names in need.items():
        if comp not in components:
            raise MeasurementError(f"CG: position of '{comp}' missing")
        x = np.asarray(components[comp], dtype=float)
        for n in names:
            out[n] = float(cg[0] - x[0]) if n.startswith("D") else float(cg[2] - x[2])
    return out


# --- step 2: trifilar pendulum ----------------------------------------------------------------------


def trifilar_inertia(mass: float, g: float, radius: float, line_length: float, period: float) -> float:
    """J = m g r^2 T^2 / (4 pi^2 L) [kg m^2] (trifilar pendulum, small oscillations)."""
    m = _finite_positive("trifilar: mass", mass)
    r = _finite_positive("trifilar: radius", radius)
    L = _finite_positive("trifilar: line length", line_length)
    T = float(period)
    if not math.isfinite(T) or T <= 0:
        raise MeasurementError(f"trifilar: period must be positive, got {period} s")
    return m * g * r**2 * T**2 / (4.0 * math.pi**2 * L)


def trifilar_fit(
    mass: float,
    g: float,
    radius: float,
    line_length: float,
    periods: list[float],
    rig_mass: float = 0.0,
    rig_period: float | None = None,
) -> Fit:
    """Moment of inertia from repeated period timings, minus the rig's own inertia if given.

    The residual is the standard deviation of J over the timings [kg m^2].
    """
    Ts = [float(T) for T in periods]
    if not Ts:
        raise MeasurementError("trifilar: no periods given")
    for T in Ts:
        if not math.isfinite(T) or T <= 0:
            raise MeasurementError(f"trifilar: period must be positive, got {T} s")
    tare = 0.0
    if rig_period is not None:
        tare = trifilar_inertia(rig_mass, g, radius, line_length, rig_period)
    Js = [trifilar_inertia(mass + rig_mass, g, radius, line_length, T) - tare for T in Ts]
    J = float(np.mean(Js))
    if J <= 0:
        raise MeasurementError(
            "trifilar: the inertia comes out non-positive (rig heavier than the helicopter?)"
        )
    return Fit(J, float(np.std(Js)), len(Js))


# --- step 2: linear fits ----------------------------------------------------------------------------


def ratio_fit(name: str, x: list[float], y: list[float]) -> Fit:
    """y = k x through the origin by least squares (a linkage ratio); residual rms of y."""
    xa, ya = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    if xa.shape != ya.shape or xa.ndim != 1:
        raise MeasurementError(f"{name}: input and deflection lists must have the same length")
    if xa.size < 2:
        raise MeasurementError(
            f"{name}: {xa.size} point(s); at least 2 are needed for a ratio with a residual"
        )
    if not (np.all(np.isfinite(xa)) and np.all(np.isfinite(ya))):
        raise MeasurementError(f"{name}: values must be finite numbers")
    den = float(xa @ xa)
    if den == 0:
        raise MeasurementError(f"{name}: every input is zero")
    k = float(xa @ ya) / den
    return Fit(k, float(np.sqrt(np.mean((ya - k * xa) ** 2))), int(xa.size))


def line_fit(name: str, x: list[float], y: list[float]) -> tuple[Fit, Fit]:
    """y = slope x + offset by least squares; (slope, offset), both carrying the rms residual of y.

    Needs at least three points: two points fit any line exactly and leave no residual to judge.
    """
    xa, ya = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    if xa.shape != ya.shape or xa.ndim != 1:
        raise MeasurementError(f"{name}: the two lists must have the same length")
    if xa.size < 3:
        raise MeasurementError(
            f"{name}: {xa.size} point(s); a pitch curve needs at least 3 (the paper uses 7) so the "
            "straight-line fit has a residual"
        )
    if not (np.all(np.isfinite(xa)) and np.all(np.isfinite(ya))):
        raise MeasurementError(f"{name}: values must be finite numbers")
    if float(np.ptp(xa)) == 0:
        raise MeasurementError(f"{name}: all inputs are equal; vary the input over its working range")
    A = np.column_stack([xa, np.ones_like(xa)])
    (slope, offset), *_ = np.linalg.lstsq(A, ya, rcond=None)
    res = float(np.sqrt(np.mean((ya - A @ [slope, offset]) ** 2)))
    return Fit(float(slope), res, int(xa.size)), Fit(float(offset), res, int(xa.size))


def gyro_step_fit(
    time: list[float], delta_ped_bar: list[float], step: float, step_time: float
) -> tuple[Fit, Fit]:
    """(K_P K_a, K_I K_a) from the servo response to a pedal step ``step`` at ``step_time``, r = 0.

    With the helicopter on the ground (r = 0), Eqs 49-50 give delta_ped_bar(t) = K_P K_a step +
    K_I K_a step (t - t_step) after the step: a straight line whose intercept and slope are fitted.
    The residual is the rms of delta_ped_bar [rad].
    """
    t, y = np.asarray(time, dtype=float), np.asarray(delta_ped_bar, dtype=float)
    if t.shape != y.shape or t.ndim != 1:
        raise MeasurementError("yaw gyro step: time and delta_ped_bar must have the same length")
    if not step or not math.isfinite(step):
        raise MeasurementError("yaw gyro step: the step size must be a non-zero number")
    after = t >= step_time
    if after.sum() < 3:
        raise MeasurementError("yaw gyro step: fewer than 3 samples after the step")
    tau = t[after] - step_time
    A = np.column_stack([np.full(tau.size, step), step * tau])
    (kp, ki), *_ = np.linalg.lstsq(A, y[after], rcond=None)
    res = float(np.sqrt(np.mean((y[after] - A @ [kp, ki]) ** 2)))
    n = int(after.sum())
    return Fit(float(kp), res, n), Fit(float(ki), res, n)
