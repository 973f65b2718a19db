"""Product of inertia J_xz of the (symmetric) fuselage, which Eq 7 leaves out.

With J = [[J_xx, 0, -J_xz], [0, J_yy, 0], [-J_xz, 0, J_zz]] Euler's equations are

    J_xx p' - J_xz (r' + p q) + (J_zz - J_yy) q r = L
    J_yy q' + (J_xx - J_zz) p r + J_xz (p^2 - r^2) = M
    J_zz r' - J_xz (p' - q r) + (J_yy - J_xx) p q = N

Given the diagonal model's rates p0', q0', r0' (Eq 7 with the same moments) the true rates solve a
2x2 system; the difference is applied as the equivalent moments dL = J_xx (p' - p0'),
dM = J_yy (q' - q0'), dN = J_zz (r' - r0').
"""

from __future__ import annotations

from typing import Any

from heli_sitl.compiled import kernel
from heli_sitl.effects import layout as Lq
from heli_sitl.effects.base import EffectDef, Param, Vectors


@kernel
def rates(
    p: float,
    q: float,
    r: float,
    p0_dot: float,
    q0_dot: float,
    r0_dot: float,
    J_xx: float,
    J_yy: float,
    J_zz: float,
    J_xz: float,
) -> tuple[float, float, float]:
    """Body angular accelerations (p', q', r') with the product of inertia [rad/s^2]."""
    if J_xz == 0.0:
        return p0_dot, q0_dot, r0_dot
    a = J_xx * p0_dot + J_xz * p * q
    b = J_zz * r0_dot - J_xz * q * r
    det = J_xx * J_zz - J_xz * J_xz
    p_dot = (J_zz * a + J_xz * b) / det
    r_dot = (J_xz * a + J_xx * b) / det
    q_dot = q0_dot - J_xz * (p * p - r * r) / J_yy
    return p_dot, q_dot, r_dot


def _write(values: dict[str, float], vec: Vectors, vehicle: Any) -> None:
    vec.q[Lq.Q_J_XZ] = values["J_xz_kgm2"]


DEFINITION = EffectDef(
    name="inertia_product",
    summary="product of inertia J_xz coupling roll and yaw",
    params=(Param("J_xz_kgm2", "kg*m^2", 0.0, -0.4, 0.4, "product of inertia J_xz", start=0.01),),
    main="J_xz_kgm2",
    write=_write,
    channels=("p", "r"),
)
