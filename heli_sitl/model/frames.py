"""Frame conversions: the one place where body, NED, Euler angles and quaternions meet.

Frames: NED (local north-east-down, taken as inertial) and body (x forward, y right, z down).
Euler angles are the 3-2-1 sequence (psi yaw, theta pitch, phi roll). ``R_n_b`` maps body-frame
vectors to NED (the paper's R_n/b, Eq 2); its transpose maps NED to body. Quaternions are
``(w, x, y, z)``, scalar first, rotating body to NED (the MAVLink convention).
"""

from __future__ import annotations

import math

import numpy as np

from heli_sitl.compiled import kernel


@kernel
def R_n_b(phi: float, theta: float, psi: float) -> np.ndarray:
    """Rotation matrix from body to NED, Eq 2."""
    s_phi, c_phi = math.sin(phi), math.cos(phi)
    s_th, c_th = math.sin(theta), math.cos(theta)
    s_psi, c_psi = math.sin(psi), math.cos(psi)
    R = np.empty((3, 3))
    R[0, 0] = c_th * c_psi
    R[0, 1] = s_phi * s_th * c_psi - c_phi * s_psi
    R[0, 2] = c_phi * s_th * c_psi + s_phi * s_psi
    R[1, 0] = c_th * s_psi
    R[1, 1] = s_phi * s_th * s_psi + c_phi * c_psi
    R[1, 2] = c_phi * s_th * s_psi - s_phi * c_psi
    R[2, 0] = -s_th
    R[2, 1] = s_phi * c_th
    R[2, 2] = c_phi * c_th
    return R


@kernel
def body_to_ned(
    vx_b: float, vy_b: float, vz_b: float, phi: float, theta: float, psi: float
) -> tuple[float, float, float]:
    """Vector in body axes to NED axes (R_n_b v_b), Eq 1."""
    s_phi, c_phi = math.sin(phi), math.cos(phi)
    s_th, c_th = math.sin(theta), math.cos(theta)
    s_psi, c_psi = math.sin(psi), math.cos(psi)
    v_n = (
        c_th * c_psi * vx_b
        + (s_phi * s_th * c_psi - c_phi * s_psi) * vy_b
        + (c_phi * s_th * c_psi + s_phi * s_psi) * vz_b
    )
    v_e = (
        c_th * s_psi * vx_b
        + (s_phi * s_th * s_psi + c_phi * c_psi) * vy_b
        + (c_phi * s_th * s_psi - s_phi * c_psi) * vz_b
    )
    v_d = -s_th * vx_b + s_phi * c_th * vy_b + c_phi * c_th * vz_b
    return v_n, v_e, v_d


@kernel
def ned_to_body(
    v_n: float, v_e: float, v_d: float, phi: float, theta: float, psi: float
) -> tuple[float, float, float]:
    """Vector in NED axes to body axes (R_n_b^T v_n)."""
    s_phi, c_phi = math.sin(phi), math.cos(phi)
    s_th, c_th = math.sin(theta), math.cos(theta)
    s_psi, c_psi = math.sin(psi), math.cos(psi)
    vx = c_th * c_psi * v_n + c_th * s_psi * v_e - s_th * v_d
    vy = (
        (s_phi * s_th * c_psi - c_phi * s_psi) * v_n
        + (s_phi * s_th * s_psi + c_phi * c_psi) * v_e
        + s_phi * c_th * v_d
    )
    vz = (
        (c_phi * s_th * c_psi + s_phi * s_psi) * v_n
        + (c_phi * s_th * s_psi - s_phi * c_psi) * v_e
        + c_phi * c_th * v_d
    )
    return vx, vy, vz


@kernel
def euler_rates(p: float, q: float, r: float, phi: float, theta: float) -> tuple[float, float, float]:
    """Euler angle rates from body rates, (phi_dot, theta_dot, psi_dot) = S omega, Eqs 3-4."""
    s_phi, c_phi = math.sin(phi), math.cos(phi)
    c_th = math.cos(theta)
    t_th = math.tan(theta)
    phi_dot = p + s_phi * t_th * q + c_phi * t_th * r
    theta_dot = c_phi * q - s_phi * r
    psi_dot = (s_phi * q + c_phi * r) / c_th
    return phi_dot, theta_dot, psi_dot


@kernel
def gravity_body(g: float, phi: float, theta: float) -> tuple[float, float, float]:
    """Gravity acceleration in body axes, F_b,g / m of Eq 6."""
    return (
        -g * math.sin(theta),
        g * math.sin(phi) * math.cos(theta),
        g * math.cos(phi) * math.cos(theta),
    )


@kernel
def euler_to_wxyz(phi: float, theta: float, psi: float) -> tuple[float, float, float, float]:
    """Quaternion components (w, x, y, z), body to NED, from 3-2-1 Euler angles."""
    cr, sr = math.cos(phi / 2), math.sin(phi / 2)
    cp, sp = math.cos(theta / 2), math.sin(theta / 2)
    cy, sy = math.cos(psi / 2), math.sin(psi / 2)
    return (
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    )


def euler_to_quat(phi: float, theta: float, psi: float) -> np.ndarray:
    """Quaternion (w, x, y, z), body to NED, from 3-2-1 Euler angles (:func:`euler_to_wxyz`)."""
    return np.array(euler_to_wxyz(phi, theta, psi))


def quat_to_euler(q: np.ndarray) -> tuple:
    """3-2-1 Euler angles (phi, theta, psi) from a quaternion (w, x, y, z), body to NED; ``q`` of
    shape (4,) gives floats, (n, 4) gives arrays of n."""
    if np.ndim(q) == 2:
        w, x, y, z = (np.asarray(q, dtype=float) / np.linalg.norm(q, axis=1, keepdims=True)).T
        return (
            np.arctan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y)),
            np.arcsin(np.clip(2 * (w * y - z * x), -1.0, 1.0)),
            np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z)),
        )
    w, x, y, z = (float(c) for c in q)
    n = math.sqrt(w * w + x * x + y * y + z * z)
    w, x, y, z = w / n, x / n, y / n, z / n
    phi = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    s = max(-1.0, min(1.0, 2 * (w * y - z * x)))
    theta = math.asin(s)
    psi = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return phi, theta, psi


def quat_to_R(q: np.ndarray) -> np.ndarray:
    """Rotation matrix body to NED from a quaternion (w, x, y, z)."""
    w, x, y, z = (float(c) for c in np.asarray(q) / np.linalg.norm(q))
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def wrap_pi(angle: float) -> float:
    """Angle wrapped to [-pi, pi)."""
    return (angle + math.pi) % (2 * math.pi) - math.pi


# --- geodetic <-> flat-earth NED ------------------------------------------------------------------
# WGS-84 ellipsoid; NED is tangent at a home point, valid for the few kilometres a flight covers.
WGS84_A = 6378137.0  # semi-major axis [m]
WGS84_E2 = 6.69437999014e-3  # first eccentricity squared


def earth_radii(lat_rad: float) -> tuple[float, float]:
    """Meridian (R_N) and prime-vertical (R_E) radii of curvature at a latitude [m]."""
    s = math.sin(lat_rad)
    d = 1.0 - WGS84_E2 * s * s
    return WGS84_A * (1.0 - WGS84_E2) / d**1.5, WGS84_A / math.sqrt(d)


def home_frame(lat0_deg: float, lon0_deg: float, alt0_m: float) -> np.ndarray:
    """The flat-earth frame at a home, as :func:`ned_to_geodetic_at` takes it: (lat0 [deg], lon0 [deg],
    alt0 [m], R_N + alt0 [m], (R_E + alt0) cos(lat0) [m]), the metres per radian of latitude and of
    longitude there."""
    lat0 = math.radians(lat0_deg)
    R_N, R_E = earth_radii(lat0)
    return np.array([lat0_deg, lon0_deg, alt0_m, R_N + alt0_m, (R_E + alt0_m) * math.cos(lat0)])


@kernel
def ned_to_geodetic_at(x_n: float, y_n: float, z_n: float, home: np.ndarray) -> tuple[float, float, float]:
    """Flat-earth NED [m] in the frame ``home`` (:func:`home_frame`) to (lat [deg], lon [deg], alt [m])."""
    lat = home[0] + (x_n / home[3]) * (180.0 / math.pi)
    lon = home[1] + (y_n / home[4]) * (180.0 / math.pi)
    return lat, lon, home[2] - z_n


def ned_to_geodetic(
    x_n: float, y_n: float, z_n: float, lat0_deg: float, lon0_deg: float, alt0_m: float
) -> tuple[float, float, float]:
    """Flat-earth NED [m] around a home (lat0, lon0 [deg], alt0 [m]) to (lat [deg], lon [deg], alt [m])."""
    return ned_to_geodetic_at(x_n, y_n, z_n, home_frame(lat0_deg, lon0_deg, alt0_m))


def geodetic_to_ned(
    lat_deg: float, lon_deg: float, alt_m: float, lat0_deg: float, lon0_deg: float, alt0_m: float
) -> tuple[float, float, float]:
    """Inverse of :func:`ned_to_geodetic`: (lat, lon [deg], alt [m]) to flat-earth NED [m]."""
    lat0 = math.radians(lat0_deg)
    R_N, R_E = earth_radii(lat0)
    dlon = (lon_deg - lon0_deg + 180.0) % 360.0 - 180.0
    x_n = math.radians(lat_deg - lat0_deg) * (R_N + alt0_m)
    y_n = math.radians(dlon) * (R_E + alt0_m) * math.cos(lat0)
    return x_n, y_n, alt0_m - alt_m
