"""Steady wind: a constant NED wind vector added to the wind of Eq 5.

    V_a = V_b - R_b/n (w_n, w_e, w_d)

(w_n, w_e, w_d) [m/s] is the velocity of the air over the ground in NED (w_n > 0: air moving north,
i.e. a wind from the south). It enters through the exogenous entries wind_n, wind_e, wind_d.
"""

from __future__ import annotations

from typing import Any

from heli_sitl.effects import layout as Lq
from heli_sitl.effects.base import EffectDef, Param, Vectors


def _write(values: dict[str, float], vec: Vectors, vehicle: Any) -> None:
    vec.q[Lq.Q_WIND_N] = values["wind_n_m_s"]
    vec.q[Lq.Q_WIND_E] = values["wind_e_m_s"]
    vec.q[Lq.Q_WIND_D] = values["wind_d_m_s"]


DEFINITION = EffectDef(
    name="wind",
    summary="steady wind vector (NED)",
    params=(
        Param("wind_n_m_s", "m/s", 0.0, -20.0, 20.0, "wind velocity, north component", start=0.5),
        Param("wind_e_m_s", "m/s", 0.0, -20.0, 20.0, "wind velocity, east component", start=0.5),
        Param("wind_d_m_s", "m/s", 0.0, -5.0, 5.0, "wind velocity, down component"),
    ),
    main="wind_n_m_s",
    write=_write,
    channels=("u", "v", "w", "a_x", "a_y", "a_z"),
)
