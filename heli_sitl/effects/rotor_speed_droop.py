"""Rotor speed as a state: droop under power demand, restored by a proportional governor.

    J_rot Omega_nom^2 omega d(omega)/dt = P_e - P_mr(omega),   P_e = P_0 + K_gov (1 - omega)

omega = Omega_mr / Omega_nom (the tail rotor follows through the gear ratio), P_mr the main rotor
power of Eqs 17-21 at the current rotor speed, P_e the engine power: P_0 at nominal speed plus the
governor's proportional correction K_gov [W per unit speed ratio]. J_rot is the rotating inertia
about the shaft referred to the main rotor [kg*m^2]. In steady flight omega = 1 - (P_mr - P_0) / K_gov.
P_0 <= 0 means "the hover power of the vehicle".
"""

from __future__ import annotations

from typing import Any

from heli_sitl.compiled import kernel
from heli_sitl.effects import layout as Lq
from heli_sitl.effects.base import EffectDef, Param, Vectors


@kernel
def omega_rate(omega: float, P_mr: float, J_rot: float, K_gov: float, P_0: float, Omega_nom: float) -> float:
    """d(omega)/dt of the rotor speed ratio [1/s]."""
    w = max(omega, 0.2)
    P_e = P_0 + K_gov * (1.0 - omega)
    return (P_e - P_mr) / (J_rot * Omega_nom * Omega_nom * w)


def hover_power(vehicle: Any) -> float:
    """Main rotor power in hover trim [W] (the default P_0)."""
    from heli_sitl.model.dynamics import outputs
    from heli_sitl.model.trim import trim

    key = vehicle.p.tobytes()
    if key not in _HOVER_CACHE:
        tr = trim(vehicle)
        _HOVER_CACHE[key] = float(outputs(tr.x, tr.u, vehicle.p)["P_mr"])
    return _HOVER_CACHE[key]


_HOVER_CACHE: dict[bytes, float] = {}


def _write(values: dict[str, float], vec: Vectors, vehicle: Any) -> None:
    vec.q[Lq.Q_DROOP_ON] = 1.0
    vec.q[Lq.Q_J_ROT] = values["J_rot_kgm2"]
    vec.q[Lq.Q_K_GOV] = values["K_gov_W"]
    P_0 = values["P_0_W"]
    vec.q[Lq.Q_P_0] = P_0 if P_0 > 0.0 else hover_power(vehicle)


DEFINITION = EffectDef(
    name="rotor_speed_droop",
    summary="rotor speed state driven by power demand with a proportional governor",
    params=(
        Param(
            "K_gov_W", "W", 1e9, 300.0, 1e7, "governor gain: engine power per unit speed error", 2e4, log=True
        ),
        Param(
            "J_rot_kgm2",
            "kg*m^2",
            0.3,
            0.01,
            10.0,
            "rotating inertia referred to the main rotor",
            0.3,
            log=True,
        ),
        Param("P_0_W", "W", 0.0, 0.0, 1e5, "engine power at nominal speed (0: hover power)", fitted=False),
    ),
    main="K_gov_W",
    write=_write,
    channels=("w", "a_z"),
)
