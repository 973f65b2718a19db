"""Ground effect on the main rotor thrust (Cheeseman and Bennett, 1955).

    T_IGE / T_OGE = 1 / (1 - k_ge (R_mr / (4 z_r))^2),   z_r = -z_n + H_mr

z_r is the height of the rotor hub above the ground [m] (NED z_n = 0 at ground level, the hub H_mr
above the CG; the small tilt of the shaft is neglected). k_ge = 1 is the image-method result of
Cheeseman and Bennett; k_ge = 0 removes the effect. The factor multiplies the thrust gain of Eq 9
through the exogenous thrust factor k_T_mr. It is limited to 2 (z_r >= R_mr / 4 sqrt(2 k_ge)).
"""

from __future__ import annotations

from typing import Any

from heli_sitl.compiled import kernel
from heli_sitl.effects import layout as Lq
from heli_sitl.effects.base import EffectDef, Param, Vectors


@kernel
def thrust_factor(z_n: float, R_mr: float, H_mr: float, k_ge: float) -> float:
    """Cheeseman-Bennett thrust factor T_IGE / T_OGE at CG height -z_n [1]."""
    if k_ge == 0.0:
        return 1.0
    z_r = max(-z_n + H_mr, 0.05 * R_mr)
    s = k_ge * (R_mr / (4.0 * z_r)) ** 2
    return 1.0 / (1.0 - min(s, 0.5))


def _write(values: dict[str, float], vec: Vectors, vehicle: Any) -> None:
    vec.q[Lq.Q_K_GE] = values["k_ge"]


DEFINITION = EffectDef(
    name="ground_effect",
    summary="main rotor thrust gain near the ground (Cheeseman-Bennett)",
    params=(Param("k_ge", "1", 0.0, 0.0, 4.0, "factor of the Cheeseman-Bennett term", start=0.5),),
    main="k_ge",
    write=_write,
    channels=("w", "a_z"),
)
