"""Aerodynamic moments of the fuselage: the free-stream drag acting at a centre of pressure.

The fuselage drag of Eqs 30-32 without the rotor downwash (the free-stream part),

    X_f = -1/2 rho S_fx |u_a| u_a,  Y_f = -1/2 rho S_fy |v_a| v_a,  Z_f = -1/2 rho S_fz |w_a| w_a,

acts at a centre of pressure x_cp ahead of and z_cp below the CG (body axes, on the plane of
symmetry), giving M_fus = r_cp x F_f:

    dL = -z_cp Y_f,   dM = z_cp X_f - x_cp Z_f,   dN = x_cp Y_f.

A centre of pressure behind the CG (x_cp < 0) makes the fuselage weathercock-stable in yaw.
"""

from __future__ import annotations

from typing import Any

from heli_sitl.compiled import kernel
from heli_sitl.effects import layout as Lq
from heli_sitl.effects.base import EffectDef, Param, Vectors


@kernel
def moments(
    u_a: float,
    v_a: float,
    w_a: float,
    S_fx: float,
    S_fy: float,
    S_fz: float,
    rho: float,
    x_cp: float,
    z_cp: float,
) -> tuple[float, float, float]:
    """Fuselage moments (dL, dM, dN) [N*m], body frame."""
    X_f = -0.5 * rho * S_fx * abs(u_a) * u_a
    Y_f = -0.5 * rho * S_fy * abs(v_a) * v_a
    Z_f = -0.5 * rho * S_fz * abs(w_a) * w_a
    return -z_cp * Y_f, z_cp * X_f - x_cp * Z_f, x_cp * Y_f


def _write(values: dict[str, float], vec: Vectors, vehicle: Any) -> None:
    vec.q[Lq.Q_X_CP] = values["x_cp_m"]
    vec.q[Lq.Q_Z_CP] = values["z_cp_m"]


DEFINITION = EffectDef(
    name="fuselage_moment",
    summary="fuselage drag acting at a centre of pressure away from the CG",
    params=(
        Param("x_cp_m", "m", 0.0, -2.0, 2.0, "centre of pressure ahead of the CG", start=-0.05),
        Param("z_cp_m", "m", 0.0, -1.0, 1.0, "centre of pressure below the CG", start=0.02),
    ),
    main="x_cp_m",
    write=_write,
    channels=("p", "q", "r"),
)
