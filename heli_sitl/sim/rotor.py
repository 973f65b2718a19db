"""Main rotor speed: the engine and governor spool the rotor up and down.

The state is the speed ratio omega = Omega_mr / Omega_mr,nominal (the paper's 193.73 rad/s), which
enters the model as e[omega_ratio]: thrust, inflow, power and torque of both rotors follow the
rotor speed, and a stopped rotor produces none.

The command is a speed setpoint (a ratio of nominal, 0..1) that the engine and governor follow
within two rates. Run-up: the speed rises at most at nominal / ``run_up_s`` (default 8 s, the
soft start of hobby governors for a 90-size nitro helicopter, which take 5-15 s). Stop or slow
down: the speed falls at most at nominal / ``spool_down_s`` (default 12 s, engine cut, rotor
coasting against its profile drag). At its setpoint the governor holds the speed there.

A run switch (the bundled autopilot's ``controls[4]``) is the setpoint 1 or 0: the rotor runs up
in ``run_up_s`` on its own. A governor setpoint from the throttle (PX4's main motor output, which
PX4 ramps from 0 over ``COM_SPOOLUP_TIME``, 10 s in its helicopter defaults) is followed as it
ramps, so the rotor reaches nominal speed when PX4's spool-up completes and PX4 takes it as ready.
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
def spool(omega: float, setpoint: float, gain: float, loss: float) -> float:
    """The speed ratio one step later towards ``setpoint`` (0..1), rising by at most ``gain`` and
    falling by at most ``loss`` (the step's :meth:`RotorConfig.steps`)."""
    if omega < setpoint:
        return min(setpoint, omega + gain)
    return max(setpoint, omega - loss)


@kernel
def cyclic_authority(omega: float) -> float:
    """Fraction of the cyclic servo input that reaches the flapping equations (Eqs 47-48).

    The aerodynamic flapping response to cyclic pitch scales with the blade dynamic pressure,
    Omega^2; a stopped rotor does not flap (without this, the hub spring K_beta would tip a
    parked helicopter over under full cyclic). At nominal speed the paper's equations are unchanged.
    """
    return omega * omega
