"""Flapback: tilt of the tip-path plane with the advance ratio.

A blade advancing into the relative wind gains lift, and the disc flaps up at the front and tilts
back (away from the wind); classical blade-element theory gives a_1 ~ 2 mu (4/3 theta_0 - lambda)
(Gessow and Myers; Padfield, Helicopter Flight Dynamics, Ch. 3). As a first-order effect of the
body-axis advance ratios mu_x = u_a / (Omega R_mr) and mu_y = v_a / (Omega R_mr):

    a_s,ss += k_mu mu_x,   b_s,ss -= k_mu mu_y

added to Eqs 47-48 as the flapping rates da_s = k_mu mu_x / tau_e, db_s = -k_mu mu_y / tau_e
(tau_e = tau_mr + tau_sb), so that the steady-state tilt is the above.
"""

from __future__ import annotations

from typing import Any

from heli_sitl.compiled import kernel
from heli_sitl.effects import layout as Lq
from heli_sitl.effects.base import EffectDef, Param, Vectors


@kernel
def flapping_rates(
    u_a: float, v_a: float, Omega: float, R_mr: float, tau_e: float, k_mu: float
) -> tuple[float, float]:
    """Additional flapping rates (da_s, db_s) [rad/s] from the advance ratio."""
    if k_mu == 0.0 or Omega <= 0.0:
        return 0.0, 0.0
    tip = Omega * R_mr
    return k_mu * (u_a / tip) / tau_e, -k_mu * (v_a / tip) / tau_e


def _write(values: dict[str, float], vec: Vectors, vehicle: Any) -> None:
    vec.q[Lq.Q_K_MU] = values["k_mu_rad"]


DEFINITION = EffectDef(
    name="flapback",
    summary="TPP tilt away from the relative wind, proportional to the advance ratio",
    params=(Param("k_mu_rad", "rad", 0.0, -3.0, 3.0, "TPP tilt per unit advance ratio", start=0.1),),
    main="k_mu_rad",
    write=_write,
    channels=("a_s", "b_s"),
)
