"""Dynamic inflow: the main-rotor induced velocity lags its momentum-theory value.

    tau_lambda d(v_i)/dt = v_i,qs - v_i

v_i,qs is the quasi-steady induced velocity of Eqs 9-13 (Pitt-Peters' uniform inflow mode; time
constant of the order of 0.85 R / (0.75 pi v_i) ~ 0.05-0.1 s for HeLion). The thrust follows the
lagged inflow, T = k (w_bl - v_i) with Eq 9's gain k, so the thrust correction
dT = k (v_i,qs - v_i) acts along the rotor force direction of Eq 15 and through the moment arm
H_mr of Eq 16 (dX, dY, dZ, dL, dM). The change of induced power is neglected.
"""

from __future__ import annotations

import math
from typing import Any

from heli_sitl.compiled import kernel
from heli_sitl.effects import layout as Lq
from heli_sitl.effects.base import EffectDef, Param, Vectors


@kernel
def thrust_gain(rho: float, Omega: float, R_mr: float, C_la_mr: float, b_mr: float, c_mr: float) -> float:
    """Eq 9 gain k = rho Omega R^2 C_la b c / 4 [N*s/m]."""
    return rho * Omega * R_mr * R_mr * C_la_mr * b_mr * c_mr / 4.0


@kernel
def thrust_correction(
    dT: float, a_s: float, b_s: float, H_mr: float
) -> tuple[float, float, float, float, float]:
    """Force and moment of a thrust change dT [N]: (dX, dY, dZ, dL, dM), Eqs 15-16."""
    return (
        -dT * math.sin(a_s),
        dT * math.sin(b_s),
        -dT * math.cos(a_s) * math.cos(b_s),
        dT * H_mr * math.sin(b_s),
        dT * H_mr * math.sin(a_s),
    )


def _write(values: dict[str, float], vec: Vectors, vehicle: Any) -> None:
    vec.q[Lq.Q_TAU_LAMBDA] = values["tau_lambda_s"]


DEFINITION = EffectDef(
    name="dynamic_inflow",
    summary="first-order lag of the main rotor induced velocity",
    params=(Param("tau_lambda_s", "s", 0.0, 0.0, 1.0, "induced-velocity time constant", start=0.05),),
    main="tau_lambda_s",
    write=_write,
    channels=("w", "a_z"),
)
