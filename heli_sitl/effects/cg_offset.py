"""CG offset: the centre of gravity displaced by (dx, dy, dz) from the reference point of the model.

All distances of Tables 2-3 (H_mr, D_tr, ...) are measured from the reference point; the forces
still act there, but the body now turns about the CG, so every force F = (X, Y, Z) of Eq 8 gains a
moment about the CG (gravity acts at the CG and gives none):

    dM_b = -r_cg x F:   dL = -(dy Z - dz Y),  dM = -(dz X - dx Z),  dN = -(dx Y - dy X)

(body axes: dx forward, dy right, dz down). In hover Z ~ -m g, so a CG ahead of the hub
(dx > 0) pitches the nose down.
"""

from __future__ import annotations

from typing import Any

from heli_sitl.compiled import kernel
from heli_sitl.effects import layout as Lq
from heli_sitl.effects.base import EffectDef, Param, Vectors


@kernel
def moments(X: float, Y: float, Z: float, dx: float, dy: float, dz: float) -> tuple[float, float, float]:
    """Additional moments (dL, dM, dN) [N*m] about the displaced CG."""
    return -(dy * Z - dz * Y), -(dz * X - dx * Z), -(dx * Y - dy * X)


def _write(values: dict[str, float], vec: Vectors, vehicle: Any) -> None:
    vec.q[Lq.Q_CG_X] = values["dx_m"]
    vec.q[Lq.Q_CG_Y] = values["dy_m"]
    vec.q[Lq.Q_CG_Z] = values["dz_m"]


DEFINITION = EffectDef(
    name="cg_offset",
    summary="centre of gravity away from the reference point",
    params=(
        Param("dx_m", "m", 0.0, -0.2, 0.2, "CG ahead of the reference point", start=0.002),
        Param("dy_m", "m", 0.0, -0.2, 0.2, "CG right of the reference point", start=0.002),
        Param("dz_m", "m", 0.0, -0.3, 0.3, "CG below the reference point"),
    ),
    main="dx_m",
    write=_write,
    channels=("p", "q"),
)
