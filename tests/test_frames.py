"""Frame conversions: rotation matrix properties and exact round trips."""

from __future__ import annotations

import math

import numpy as np
import pytest

from heli_sitl.model import frames

rng = np.random.default_rng(7)
ANGLES = [
    (float(rng.uniform(-1.4, 1.4)), float(rng.uniform(-1.4, 1.4)), float(rng.uniform(-math.pi, math.pi)))
    for _ in range(25)
]


@pytest.mark.parametrize(("phi", "theta", "psi"), ANGLES)
def test_rotation_is_orthonormal_and_matches_vector_form(phi, theta, psi):
    R = frames.R_n_b(phi, theta, psi)
    assert np.allclose(R @ R.T, np.eye(3), atol=1e-14)
    assert np.linalg.det(R) == pytest.approx(1.0)
    v = np.array([1.5, -2.0, 0.7])
    assert np.allclose(frames.body_to_ned(*v, phi, theta, psi), R @ v, atol=1e-14)
    assert np.allclose(frames.ned_to_body(*(R @ v), phi, theta, psi), v, atol=1e-13)


@pytest.mark.parametrize(("phi", "theta", "psi"), ANGLES)
def test_quaternion_round_trip(phi, theta, psi):
    q = frames.euler_to_quat(phi, theta, psi)
    assert np.linalg.norm(q) == pytest.approx(1.0)
    assert np.allclose(frames.quat_to_R(q), frames.R_n_b(phi, theta, psi), atol=1e-14)
    assert np.allclose(frames.quat_to_euler(q), (phi, theta, psi), atol=1e-12)


def test_rotation_composes_yaw_pitch_roll():
    phi, theta, psi = 0.3, -0.2, 1.1

    def rx(a):
        return np.array([[1, 0, 0], [0, math.cos(a), -math.sin(a)], [0, math.sin(a), math.cos(a)]])

    def ry(a):
        return np.array([[math.cos(a), 0, math.sin(a)], [0, 1, 0], [-math.sin(a), 0, math.cos(a)]])

    def rz(a):
        return np.array([[math.cos(a), -math.sin(a), 0], [math.sin(a), math.cos(a), 0], [0, 0, 1]])

    assert np.allclose(frames.R_n_b(phi, theta, psi), rz(psi) @ ry(theta) @ rx(phi), atol=1e-14)


def test_euler_rates_inverse_of_body_rates():
    phi, theta = 0.4, -0.3
    rates = np.array(frames.euler_rates(0.1, -0.2, 0.3, phi, theta))
    # omega = S^-1 euler_dot (the standard inverse kinematic matrix)
    S_inv = np.array(
        [
            [1, 0, -math.sin(theta)],
            [0, math.cos(phi), math.sin(phi) * math.cos(theta)],
            [0, -math.sin(phi), math.cos(phi) * math.cos(theta)],
        ]
    )
    assert np.allclose(S_inv @ rates, [0.1, -0.2, 0.3], atol=1e-14)


def test_gravity_is_rotated_ned_gravity():
    g = 9.781
    for phi, theta, psi in ANGLES[:5]:
        expected = frames.R_n_b(phi, theta, psi).T @ np.array([0.0, 0.0, g])
        assert np.allclose(frames.gravity_body(g, phi, theta), expected, atol=1e-13)


def test_wrap_pi():
    assert frames.wrap_pi(3 * math.pi / 2) == pytest.approx(-math.pi / 2)
    assert frames.wrap_pi(-0.1) == pytest.approx(-0.1)
