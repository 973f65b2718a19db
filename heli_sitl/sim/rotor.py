"""Main rotor speed: the engine and governor spool the rotor up and down.

The state is the speed ratio omega = Omega_mr / Omega_mr,nominal (the paper's 193.73 rad/s), which
enters the model as e[omega_ratio]: thrust, inflow, power and torque of both rotors follow the
rotor speed, and a stopped rotor produces none.

Run-up: a governor soft start raises the speed linearly from 0 to nominal in ``run_up_s`` (default
8 s, typical of hobby governors for a 90-size nitro helicopter, which take 5-15 s). Stop: the
speed falls linearly to zero in ``spool_down_s`` (default 12 s, engine cut, rotor coasting against
its profile drag). With the run command on and the rotor at speed, the governor holds it nominal.
"""

from __future__ import annotations

from dataclasses import dataclass

from heli_sitl.compiled import kernel


@dataclass(frozen=True)
class RotorConfig:
    run_up_s: float = 8.0
    spool_down_s: float = 12.0

    def steps(self, dt: float) -> tuple[float, float]:
        """(gain, loss) of the speed ratio in a step of ``dt`` seconds: dt / run_up_s, dt / spool_down_s."""
        return dt / self.run_up_s, dt / self.spool_down_s


@kernel
def spool(omega: float, run: bool, gain: float, loss: float) -> float:
    """The speed ratio one step later with the run command ``run`` (``gain``, ``loss``: the step's
    :meth:`RotorConfig.steps`)."""
    if run:
        return min(1.0, omega + gain)
    return max(0.0, omega - loss)


@kernel
def cyclic_authority(omega: float) -> float:
    """Fraction of the cyclic servo input that reaches the flapping equations (Eqs 47-48).

    The aerodynamic flapping response to cyclic pitch scales with the blade dynamic pressure,
    Omega^2; a stopped rotor does not flap (without this, the hub spring K_beta would tip a
    parked helicopter over under full cyclic). At nominal speed the paper's equations are unchanged.
    """
    return omega * omega
