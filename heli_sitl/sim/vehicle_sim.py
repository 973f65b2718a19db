"""Physics stepping of the simulated vehicle: the model composed with ground, rotor speed and wind.

No I/O here. One call to :meth:`VehicleSim.advance` moves the vehicle by one sensor period with the
inputs held (zero-order hold), in ``substeps`` RK4 steps of the model ``x_dot = f(x, u, p, e)``:

- e[wind_n..wind_d]: steady wind plus Dryden turbulence (``environment``), updated once a period;
- e[omega_ratio]: the rotor speed from the spool-up model (``rotor``), updated once a period;
- e[dX..dN]: the skid contact force and moment (``ground``), re-evaluated at every RK4 stage
  (contact is the stiffest part of the system);
- effects: optional physics components, objects with ``apply(t, x, u, e) -> (u, e)`` (called at
  the start of every period, may change the inputs and the exogenous vector held over it) and
  ``advance(t, dt, x, u)`` (called after the period with the new state).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from heli_sitl.compiled import kernel
from heli_sitl.effects import EffectSet
from heli_sitl.effects.augmented import NZ, aug_derivatives, initial_effect_states
from heli_sitl.effects.augmented import WORK_LEN as AUG_WORK_LEN
from heli_sitl.effects.layout import N_BIAS, N_Q
from heli_sitl.model import state as S
from heli_sitl.model.frames import body_to_ned
from heli_sitl.model.params import N_PARAMS, Vehicle
from heli_sitl.sim import ground, rotor
from heli_sitl.sim.environment import DRYDEN, DRYDEN_OK, WIND, Wind, WindConfig, wind_airspeed, wind_step_buf
from heli_sitl.sim.layout import Record


class Effect(Protocol):
    """An optional physics component acting on the vehicle each period."""

    def apply(
        self, t: float, x: np.ndarray, u: np.ndarray, e: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]: ...

    def advance(self, t: float, dt: float, x: np.ndarray, u: np.ndarray) -> None: ...


@kernel
def _deriv_contact(
    z: np.ndarray,
    u: np.ndarray,
    p: np.ndarray,
    e: np.ndarray,
    q: np.ndarray,
    gp: np.ndarray,
    e_work: np.ndarray,
    F: np.ndarray,
    z_dot: np.ndarray,
    out: np.ndarray,
    aug_work: np.ndarray,
) -> int:
    """Rates of z = (model state, effect states) with the skid contact force added to e[dX..dN].

    The augmented model of ``heli_sitl.effects`` (with neutral effect parameters ``q`` it is the
    paper's model exactly).
    """
    x = z[: S.N_STATES]
    n = ground.contact(x, gp, F)
    for i in range(e.shape[0]):
        e_work[i] = e[i]
    e_work[S.DX] += F[0]
    e_work[S.DY] += F[1]
    e_work[S.DZ] += F[2]
    e_work[S.DL] += F[3]
    e_work[S.DM] += F[4]
    e_work[S.DN] += F[5]
    aug_derivatives(
        x, z[S.N_STATES :], u, p, e_work, q, z_dot[: S.N_STATES], z_dot[S.N_STATES :], out, aug_work
    )
    return n


@kernel
def advance_period(
    x: np.ndarray,
    u: np.ndarray,
    p: np.ndarray,
    e: np.ndarray,
    q: np.ndarray,
    gp: np.ndarray,
    dt: float,
    substeps: int,
    out_start: np.ndarray,
    out_end: np.ndarray,
    work: np.ndarray,
) -> int:
    """Advance ``x`` (model and effect states, NZ) in place by ``dt`` in ``substeps`` RK4 steps.

    ``out_start`` receives the model outputs at the start (with ``u``), ``out_end`` at the end of
    the period (with ``u`` still held: what the accelerometer reads at the new time). ``work`` is a
    scratch array of (WORK_ROWS, WORK_COLS); rows 0-7 and W_AUG are used here. Returns the number
    of contact points touching at the end.
    """
    k1, k2, k3, k4, tmp = work[0], work[1], work[2], work[3], work[4]
    e_work = work[5, : e.shape[0]]
    F = work[6, :6]
    scratch = work[7, : S.N_OUT]
    aug_work = work[W_AUG]
    n = x.shape[0]
    h = dt / substeps
    for j in range(substeps):
        if j == 0:
            _deriv_contact(x, u, p, e, q, gp, e_work, F, k1, out_start, aug_work)
        else:
            _deriv_contact(x, u, p, e, q, gp, e_work, F, k1, scratch, aug_work)
        for i in range(n):
            tmp[i] = x[i] + 0.5 * h * k1[i]
        _deriv_contact(tmp, u, p, e, q, gp, e_work, F, k2, scratch, aug_work)
        for i in range(n):
            tmp[i] = x[i] + 0.5 * h * k2[i]
        _deriv_contact(tmp, u, p, e, q, gp, e_work, F, k3, scratch, aug_work)
        for i in range(n):
            tmp[i] = x[i] + h * k3[i]
        _deriv_contact(tmp, u, p, e, q, gp, e_work, F, k4, scratch, aug_work)
        for i in range(n):
            x[i] = x[i] + h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
    return _deriv_contact(x, u, p, e, q, gp, e_work, F, k1, out_end, aug_work)


W_X_PREV, W_U_EFF, W_AUG = 8, 9, 10  # rows of the scratch array used by step_vehicle
WORK_ROWS = 11
WORK_COLS = max(NZ, S.N_EXT, S.N_OUT, AUG_WORK_LEN)


@kernel
def _valid(x: np.ndarray) -> bool:
    """A state the model can continue from: finite, bounded, pitch away from the Euler singularity."""
    for i in range(S.N_STATES):
        if not (abs(x[i]) < 1e7):  # also false for NaN
            return False
    return abs(x[S.THETA]) < 1.56


@kernel
def step_vehicle(
    x: np.ndarray,
    u: np.ndarray,
    k_cyclic: float,
    p: np.ndarray,
    e: np.ndarray,
    q: np.ndarray,
    gp: np.ndarray,
    dt: float,
    substeps: int,
    out_start: np.ndarray,
    out_end: np.ndarray,
    work: np.ndarray,
    v_ned: np.ndarray,
) -> int:
    """One sensor period: cyclic authority applied to ``u``, :func:`advance_period`, domain check.

    ``x`` holds the model state and the effect states (NZ).
    If the model leaves its domain (tumbling through pitch +-90 deg, where the Euler angles of
    Eqs 3-4 are singular, or values beyond any flight) the vehicle stops where it was: the state
    before the period with zero velocities, rates and flapping. Writes the NED velocity at the end
    into ``v_ned``. Returns the number of touching contact points, plus 1000 if it stopped.
    """
    n = x.shape[0]
    x_prev = work[W_X_PREV]
    u_eff = work[W_U_EFF, : u.shape[0]]
    for i in range(n):
        x_prev[i] = x[i]
    for i in range(u.shape[0]):
        u_eff[i] = u[i]
    u_eff[S.DELTA_LAT] *= k_cyclic
    u_eff[S.DELTA_LON] *= k_cyclic
    code = advance_period(x, u_eff, p, e, q, gp, dt, substeps, out_start, out_end, work)
    if not _valid(x):
        for i in range(n):
            x[i] = x_prev[i]
        for i in range(S.U, S.R + 1):
            x[i] = 0.0
        x[S.A_S] = 0.0
        x[S.B_S] = 0.0
        code = 1000 + advance_period(x_prev, u_eff, p, e, q, gp, 0.0, 1, out_start, out_end, work)
    v_ned[0], v_ned[1], v_ned[2] = body_to_ned(x[S.U], x[S.V], x[S.W], x[S.PHI], x[S.THETA], x[S.PSI])
    return code


# the vehicle's numbers the compiled period reads and writes, one record: the rotor speed ratio and its
# gain and loss per period (rotor.RotorConfig.steps), the skids' height, the hard-landing sink rate,
# the period [s], the sink rate of the last touchdown, the exogenous vector e, the outputs at the
# start and at the end of the last period, the NED velocity now, step_vehicle's scratch, the state
# z (model then effect states), the held inputs u, the parameters p, the effects' q, the ground's
# vector, the sensor_bias effect's offsets, the wind's and the Dryden filters' records
VEHICLE = Record(
    "Vehicle", omega=1, gain=1, loss=1, skid_height=1, hard_landing=1, dt=1, sink=1, e=S.N_EXT,
    out_start=S.N_OUT, out=S.N_OUT, v_ned=3, work=(WORK_ROWS, WORK_COLS), z=NZ, u=S.N_INPUTS,
    p=N_PARAMS, q=N_Q, gp=ground.GP_SIZE, bias=N_BIAS, wind=WIND.size, dryden=DRYDEN.size,
)  # fmt: skip
# and its whole numbers: the frame count (time is frame * period), the contact points touching now
# and after the period before, the times the model left its domain, whether the last period ended in
# a touchdown, the RK4 substeps, whether there is turbulence, the period [us]
VEHICLE_INTS = Record(
    "VehicleInts", np.int64, frame=1, touching=1, was_touching=1, diverged=1, touchdown=1, substeps=1,
    turbulence=1, period_us=1,
)  # fmt: skip
V, VI = VEHICLE.offsets, VEHICLE_INTS.offsets
N_WIND, N_DRYDEN = WIND.size, DRYDEN.size
WD = WIND.offsets


@kernel
def period_step(buf: np.ndarray, ibuf: np.ndarray, rotor_sp: float) -> int:
    """One period without effects, compiled: the rotor speed ratio spooled towards the setpoint
    ``rotor_sp`` (``rotor.spool``), the wind stepped at the height of the skids above the ground
    and the airspeed of the last NED velocity (``environment.wind_step``, with turbulence), both
    into ``e``, then :func:`step_vehicle` with the cyclic authority omega^2.

    ``buf``, ``ibuf``: a ``VEHICLE`` and a ``VEHICLE_INTS`` record (``VehicleSim.buf``, ``.ibuf``).
    Returns the code of :func:`step_vehicle`, or a negative Dryden code (-1 discretize, -2 noise)
    before anything is changed.
    """
    z = buf[V.z : V.z + NZ]
    e = buf[V.e : V.e + S.N_EXT]
    v_ned = buf[V.v_ned : V.v_ned + 3]
    if ibuf[VI.turbulence]:
        wbuf = buf[V.wind : V.wind + N_WIND]
        dbuf = buf[V.dryden : V.dryden + N_DRYDEN]
        code = wind_step_buf(dbuf, wbuf, -z[S.Z_N] - buf[V.skid_height], v_ned)
        if code != DRYDEN_OK:
            return -code
        e[S.WIND_N] = wbuf[WD.value]
        e[S.WIND_E] = wbuf[WD.value + 1]
        e[S.WIND_D] = wbuf[WD.value + 2]
    omega = rotor.spool(buf[V.omega], rotor_sp, buf[V.gain], buf[V.loss])
    buf[V.omega] = omega
    e[S.OMEGA_RATIO] = omega
    work = buf[V.work : V.work + WORK_ROWS * WORK_COLS].reshape((WORK_ROWS, WORK_COLS))
    return step_vehicle(
        z,
        buf[V.u : V.u + S.N_INPUTS],
        rotor.cyclic_authority(omega),
        buf[V.p : V.p + N_PARAMS],
        e,
        buf[V.q : V.q + N_Q],
        buf[V.gp : V.gp + ground.GP_SIZE],
        buf[V.dt],
        ibuf[VI.substeps],
        buf[V.out_start : V.out_start + S.N_OUT],
        buf[V.out : V.out + S.N_OUT],
        work,
        v_ned,
    )


@kernel
def after_period(buf: np.ndarray, ibuf: np.ndarray, code: int, sink: float) -> None:
    """The bookkeeping of a period that ended with :func:`step_vehicle`'s ``code``: the contact
    points touching, the domain count, the frame count, and a touchdown (contact after none:
    ``touchdown`` set, its sink rate ``sink`` [m/s, the NED down velocity before the period])."""
    ibuf[VI.touching] = code % 1000
    if code >= 1000:
        ibuf[VI.diverged] += 1
    ibuf[VI.frame] += 1
    touching = ibuf[VI.touching] > 0
    ibuf[VI.touchdown] = touching and not ibuf[VI.was_touching]
    if ibuf[VI.touchdown]:
        buf[V.sink] = sink
    ibuf[VI.was_touching] = touching


@kernel
def advance_fast(buf: np.ndarray, ibuf: np.ndarray, rotor_sp: float) -> int:
    """:func:`period_step` then :func:`after_period`: one period of the vehicle without effects.
    Returns the code of :func:`period_step` (negative: nothing done, the Dryden filters first)."""
    sink = buf[V.v_ned + 2]
    code = period_step(buf, ibuf, rotor_sp)
    if code >= 0:
        after_period(buf, ibuf, code, sink)
    return code


@dataclass
class Touchdown:
    """A touchdown: simulated time [s], sink rate at contact [m/s], and whether it was hard."""

    t: float
    sink_rate: float
    hard: bool


@dataclass
class StartPose:
    """Where the vehicle starts, resting on its skids: NED position [m] and heading [rad]."""

    north: float = 0.0
    east: float = 0.0
    heading: float = 0.0


@dataclass
class PhysicsConfig:
    period_us: int = 4000
    substeps: int = 2
    start: StartPose = field(default_factory=StartPose)
    wind: WindConfig = field(default_factory=WindConfig)
    skids: ground.SkidConfig = field(default_factory=ground.SkidConfig)
    rotor: rotor.RotorConfig = field(default_factory=rotor.RotorConfig)


class VehicleSim:
    """The simulated vehicle: state, held inputs, rotor speed, wind, ground contact; no I/O.

    Its numbers are one ``VEHICLE`` record (``buf``) and one ``VEHICLE_INTS`` record (``ibuf``),
    read by name in Python (``rec``, ``irec``) and by offset in the compiled period. Time is kept
    as an integer frame count; ``t_us`` is ``frame * period_us``.
    """

    def __init__(
        self,
        vehicle: Vehicle,
        config: PhysicsConfig,
        rng: np.random.Generator,
        effects: Sequence[Effect] = (),
        effect_set: EffectSet | None = None,
    ) -> None:
        self.vehicle = vehicle
        self.config = config
        self.rec = VEHICLE.new()  # read by name; the arrays below are views of it
        self.buf = VEHICLE.flat(self.rec)  # the same memory as the compiled period reads it
        self.irec = VEHICLE_INTS.new()
        self.ibuf = VEHICLE_INTS.flat(self.irec)
        r, ir = self.rec, self.irec
        self.p = r["p"][0]
        self.p[:] = vehicle.p
        self.gp = r["gp"][0]
        self.gp[:] = config.skids.vector()
        self.dt = config.period_us * 1e-6
        r["dt"] = self.dt
        self.substeps = int(config.substeps)
        ir["substeps"] = self.substeps
        ir["period_us"] = config.period_us
        self.effects = list(effects)
        self.wind = Wind(config.wind, self.dt, rng, mem=r["wind"][0], dryden_mem=r["dryden"][0])
        ir["turbulence"] = self.wind.dryden is not None
        m, g = vehicle["m"], vehicle["g"]
        # optional physics of the vehicle file (none: the paper's model exactly)
        self.effect_set = effect_set if effect_set is not None else EffectSet()
        self._runtime = self.effect_set.runtime(vehicle, self.dt)
        self.q = r["q"][0]
        self.q[:] = self._runtime.vec.q
        self.sensor_bias = r["bias"][0]  # the sensor_bias effect's offsets (Runtime.measure)
        self.sensor_bias[:] = self._runtime.vec.bias
        self._delays = bool(np.any(self._runtime.vec.delay > 0.0))
        self.z = r["z"][0]  # model state then effect states
        self.x = self.z[: S.N_STATES]  # the model state (a view of z)
        self.x[:] = S.state_from(
            x_n=config.start.north,
            y_n=config.start.east,
            z_n=config.skids.rest_height(m, g),
            psi=config.start.heading,
        )
        self.u = r["u"][0]  # servo commands as received
        self.run = 0.0  # rotor speed setpoint, 0..1 (after the armed gate; True/False: run/stop)
        rc = config.rotor
        r["gain"], r["loss"] = rc.steps(self.dt)
        r["skid_height"] = config.skids.height
        r["hard_landing"] = config.skids.hard_landing_speed
        self.e = r["e"][0]
        self.e[:] = S.ext_neutral()
        self.e[S.OMEGA_RATIO] = 0.0
        self.e[S.WIND_N : S.WIND_D + 1] = self.wind.value
        self.out_start = r["out_start"][0]  # outputs at the start of the last period (CSV row)
        self.out = r["out"][0]  # outputs now (accelerometer truth)
        self._work = r["work"][0]
        self.z[S.N_STATES :] = initial_effect_states(self.x, self.u, self.p, self.e, self.q)
        if self._delays:
            self._runtime.reset(self.x, self.u, self.e)
        self.touchdowns: list[Touchdown] = []
        # the resting state: the outputs at rest (accelerometer -g), contact established
        ir["touching"] = advance_period(
            self.z.copy(), self.u, self.p, self.e, self.q, self.gp, 0.0, 1, self.out_start, self.out,
            self._work,
        )  # fmt: skip
        ir["was_touching"] = ir["touching"] > 0
        self.v_ned_now = r["v_ned"][0]  # NED velocity of the CG now [m/s]
        self.fast = not self.effects and not self._delays  # one compiled call a period
        # load the compiled code of advance now (on copies: nothing here changes)
        wind_airspeed(self.wind.steady, self.v_ned_now)
        advance_fast(self.buf.copy(), self.ibuf.copy(), 0.0)

    @property
    def omega(self) -> float:
        """Rotor speed ratio Omega_mr / Omega_mr,nominal now."""
        return float(self.rec["omega"][0])

    @omega.setter
    def omega(self, value: float) -> None:
        self.rec["omega"] = value

    @property
    def frame(self) -> int:
        return int(self.ibuf[VI.frame])

    @property
    def touching(self) -> int:
        """Contact points touching the ground now."""
        return int(self.ibuf[VI.touching])

    @property
    def diverged(self) -> int:
        """Times the model left its domain and the vehicle was stopped."""
        return int(self.ibuf[VI.diverged])

    @property
    def t_us(self) -> int:
        return int(self.ibuf[VI.frame]) * self.config.period_us

    @property
    def t(self) -> float:
        return int(self.ibuf[VI.frame]) * self.dt

    @property
    def on_ground(self) -> bool:
        return self.ibuf[VI.touching] > 0

    @property
    def accel(self) -> np.ndarray:
        """True specific force at the CG now, body axes [m/s^2]."""
        return self.out[S.O_A_X : S.O_A_Z + 1]

    def imu_truth(self) -> tuple[np.ndarray, np.ndarray]:
        """(specific force, body rates) as the IMU senses them before its own noise and bias.

        Equal to the truth unless the vehicle file lists a ``sensor_bias`` effect.
        """
        rates, accel = self._runtime.measure(self.x, self.out)
        return accel, rates

    def v_ned(self) -> tuple[float, float, float]:
        """NED velocity of the CG now [m/s]."""
        v = self.v_ned_now
        return float(v[0]), float(v[1]), float(v[2])

    def set_inputs(self, u: np.ndarray, run: float) -> None:
        """Hold servo inputs ``u`` (4) and the rotor speed setpoint (or run command) from now on."""
        self.u[:] = u
        self.run = float(run)

    def prepare_wind(self, code: int) -> None:
        """What a negative code of :func:`period_step` asked for: the Dryden filters' new
        discretization or noise block."""
        w = self.wind
        height = -self.x[S.Z_N] - self.config.skids.height
        w.dryden.prepare(code, height, wind_airspeed(w.steady, self.v_ned_now))  # type: ignore[union-attr]

    def advance(self) -> Touchdown | None:
        """One sensor period of physics; returns a touchdown event if one happened in it."""
        if not self.fast:
            return self._advance_effects()
        code = advance_fast(self.buf, self.ibuf, float(self.run))
        while code < 0:  # the Dryden filters need a new discretization or noise block first
            self.prepare_wind(-code)
            code = advance_fast(self.buf, self.ibuf, float(self.run))
        return self.touchdown()

    def touchdown(self) -> Touchdown | None:
        """The touchdown the last period ended in (kept in ``touchdowns``), else None."""
        if not self.ibuf[VI.touchdown]:
            return None
        sink = float(self.rec["sink"][0])
        event = Touchdown(self.t, sink, bool(sink > self.rec["hard_landing"][0]))
        self.touchdowns.append(event)
        return event

    def _advance_effects(self) -> Touchdown | None:
        """:meth:`advance` with effect objects or actuator delays (step by step in Python)."""
        x = self.x
        t = self.t
        self.omega = rotor.spool(self.omega, float(self.run), self.rec["gain"][0], self.rec["loss"][0])
        e = self.e
        if self.wind.dryden is not None:
            e[S.WIND_N : S.WIND_D + 1] = self.wind.step(-x[S.Z_N] - self.config.skids.height, self.v_ned_now)
        e[S.OMEGA_RATIO] = self.omega
        u = self._runtime.delayed(self.u) if self._delays else self.u
        if self.effects:
            e = e.copy()
            u = u.copy()
            for eff in self.effects:
                u, e = eff.apply(t, x, u, e)
            u = np.ascontiguousarray(u, dtype=np.float64)
            e = np.ascontiguousarray(e, dtype=np.float64)
        sink = float(self.v_ned_now[2])
        code = step_vehicle(
            self.z, u, rotor.cyclic_authority(self.omega), self.p, e, self.q, self.gp, self.dt,
            self.substeps, self.out_start, self.out, self._work, self.v_ned_now,
        )  # fmt: skip
        after_period(self.buf, self.ibuf, code, sink)
        event = self.touchdown()
        for eff in self.effects:
            eff.advance(t, self.dt, x, self._work[W_U_EFF, : S.N_INPUTS])
        return event
