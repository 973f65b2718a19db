"""Yaw-rate feedback controller (gyro): a PI compensator on the yaw-rate error, Eqs 49-50."""

from __future__ import annotations

from heli_sitl.compiled import kernel


@kernel
def gyro(
    delta_ped: float, r: float, delta_ped_int: float, K_a: float, K_P: float, K_I: float
) -> tuple[float, float]:
    """Integrator rate and servo deflection (delta_ped_int_dot, delta_ped_bar), Eq 50.

    delta_ped_bar = K_P (K_a delta_ped - r) + K_I delta_ped_int; with K_a < 0 a positive pedal
    commands a nose-left yaw rate.
    """
    err = K_a * delta_ped - r
    return err, K_P * err + K_I * delta_ped_int
