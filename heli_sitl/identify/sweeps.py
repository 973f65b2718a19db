"""Flight-test recordings for identification, flown in-process on the nonlinear model.

A hover flight with a pilot-like stabilizing loop (low-gain attitude, velocity and position feedback
that closes well below the coupled rotor-fuselage modes, as a safety pilot does), gyro and attitude
sensor noise, light turbulence (the SITL's Dryden model) through the wind entries of the exogenous
vector, and an excitation
added to the pilot's commands: frequency sweeps on delta_lat / delta_lon (Tischler & Remple, ch. 5:
exponential sweep, C1 = 4, C2 = 0.0187) or a constant pedal for the pirouette. Every random source
is a seeded numpy Generator.

The result is a :class:`heli_sitl.recording.Recording` (recorded p, q, r, phi, theta with the sensor
noise; the inputs are the commands actually sent, pilot feedback included, which is what a flight
recorder logs). Control law, turbulence and excitation are pure functions; :func:`fly` is the loop.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from heli_sitl.model import state as S
from heli_sitl.model.integrate import WORK_SHAPE, rk4_step_into
from heli_sitl.model.params import Vehicle
from heli_sitl.model.trim import trim
from heli_sitl.recording import Recording, from_model
from heli_sitl.sim.environment import dryden_gusts, dryden_w20


@dataclass(frozen=True)
class Sweep:
    """An exponential frequency sweep on one input channel (amplitude in normalized servo units)."""

    channel: str = "delta_lat"
    omega_min: float = 0.3  # rad/s
    omega_max: float = 30.0  # rad/s
    duration_s: float = 90.0
    amplitude: float = 0.08
    start_s: float = 3.0  # trimmed hover before the sweep
    taper_omega: float = 2.0  # rad/s: below it the amplitude falls in proportion to the frequency

    def __post_init__(self) -> None:
        if self.channel not in S.INPUT_NAMES:
            raise ValueError(f"sweep channel must be one of {S.INPUT_NAMES}, got {self.channel!r}")
        if not 0 < self.omega_min < self.omega_max:
            raise ValueError("sweep needs 0 < omega_min < omega_max")
        if self.duration_s <= 0 or self.amplitude <= 0:
            raise ValueError("sweep duration and amplitude must be positive")


@dataclass(frozen=True)
class Pedal:
    """A constant pedal input (pirouette): delta_ped = value from start_s on, heading hold released."""

    value: float = 0.2
    start_s: float = 3.0


@dataclass(frozen=True)
class Pilot:
    """Gains of the stabilizing pilot, in flapping / pitch angle per unit error (vehicle independent).

    Attitude loop: desired TPP flapping = -k_att (angle - command) - k_rate (rate); outer loops: the
    attitude command from velocity and position errors in the heading frame [rad per m/s, rad per m].
    Crossover near 1 rad/s in attitude, well below the 16-24 rad/s rotor-fuselage modes.
    """

    k_att: float = 0.35
    k_rate: float = 0.03
    k_vel: float = 0.04
    k_pos: float = 0.01
    k_heading: float = 0.5  # 1/s of yaw-rate command per rad of heading error
    k_climb: float = 0.02  # rad of collective pitch per m/s
    k_height: float = 0.01  # rad of collective pitch per m
    lag_s: float = 0.2  # first-order lag of the pilot's corrections (a pilot does not act at 24 rad/s)


def pilot_lag(previous: np.ndarray, target: np.ndarray, dt: float, lag_s: float) -> np.ndarray:
    """One step of the pilot's first-order lag from ``previous`` towards ``target`` corrections."""
    if lag_s <= 0:
        return target.copy()
    a = math.exp(-dt / lag_s)
    return a * previous + (1.0 - a) * target


@dataclass(frozen=True)
class Conditions:
    """Sensor noise and turbulence (standard deviations) of the flight."""

    gyro_noise: float = 0.01  # rad/s on recorded p, q, r
    attitude_noise: float = 0.002  # rad on recorded phi, theta, psi
    turbulence: float = 0.3  # m/s: horizontal rms of the Dryden gusts at the flight's height (light)
    turbulence_airspeed: float = 5.0  # m/s: the air carrying the gust field past the vehicle (L / V)
    seed: int = 1


@dataclass
class FlightPlan:
    """What to fly: excitations, total duration, sample period, RK4 substeps."""

    excitations: list[Sweep | Pedal] = field(default_factory=list)
    duration_s: float | None = None
    dt: float = 0.01
    substeps: int = 4
    pilot: Pilot = field(default_factory=Pilot)
    conditions: Conditions = field(default_factory=Conditions)


def sweep_signal(t: np.ndarray, sw: Sweep) -> np.ndarray:
    """Exponential sweep: omega(t) = w_min + C2 (exp(C1 t / T) - 1) (w_max - w_min), zero outside."""
    C1, C2 = 4.0, 0.0187
    T = sw.duration_s
    tau = np.asarray(t, dtype=float) - sw.start_s
    inside = (tau >= 0.0) & (tau <= T)
    tc = np.clip(tau, 0.0, T)
    phase = sw.omega_min * tc + (sw.omega_max - sw.omega_min) * C2 * (
        T / C1 * (np.exp(C1 * tc / T) - 1.0) - tc
    )
    omega = sw.omega_min + C2 * (np.exp(C1 * tc / T) - 1.0) * (sw.omega_max - sw.omega_min)
    # a pilot sweeps the slow part gently (a long period at full amplitude drifts far from hover),
    # and fades in and out over half a second so the sweep starts and ends at trim
    taper = np.minimum(1.0, omega / sw.taper_omega) if sw.taper_omega > 0 else 1.0
    fade = np.clip(np.minimum(tc, T - tc) / 0.5, 0.0, 1.0)
    return np.where(inside, sw.amplitude * taper * fade * np.sin(phase), 0.0)


def excitation_table(t: np.ndarray, excitations: list[Sweep | Pedal]) -> tuple[np.ndarray, np.ndarray]:
    """(added inputs (n, 4), heading-hold flag (n,)) for the excitations."""
    U = np.zeros((t.size, S.N_INPUTS))
    hold = np.ones(t.size, dtype=bool)
    for ex in excitations:
        if isinstance(ex, Sweep):
            U[:, S.INPUT_NAMES.index(ex.channel)] += sweep_signal(t, ex)
        else:
            on = t >= ex.start_s
            U[on, S.DELTA_PED] += ex.value
            hold &= ~on
    return U, hold


def turbulence(n: int, dt: float, cond: Conditions, rng: np.random.Generator, height_m: float) -> np.ndarray:
    """(n, 3) NED gusts: the SITL's Dryden turbulence (MIL-F-8785C low altitude,
    ``environment.dryden_gusts``) at ``height_m``, of horizontal rms ``turbulence``, the gust field
    carried past at ``turbulence_airspeed`` from the north (u north, v east, w down)."""
    if cond.turbulence <= 0:
        return np.zeros((n, 3))
    W20 = dryden_w20(cond.turbulence, height_m)
    return dryden_gusts(n, dt, W20, height_m, cond.turbulence_airspeed, rng)


@dataclass(frozen=True)
class _Loop:
    """Pilot reference: trim inputs and state, linkage signs, heading."""

    u0: np.ndarray
    x0: np.ndarray
    lat_gain: float  # rad of b_s per unit delta_lat (B_lat + K_sb D_lat)
    lon_gain: float  # rad of a_s per unit delta_lon (A_lon + K_sb C_lon)
    K_col: float
    K_a: float


def pilot_command(y: np.ndarray, ref: _Loop, pilot: Pilot, hold_heading: bool) -> np.ndarray:
    """The stabilizing pilot's inputs from the measured state ``y`` (15) about the hover trim."""
    phi, theta, psi = y[S.PHI], y[S.THETA], y[S.PSI]
    c, s = math.cos(psi), math.sin(psi)
    dn, de = y[S.X_N] - ref.x0[S.X_N], y[S.Y_N] - ref.x0[S.Y_N]
    # position error and ground velocity in the heading frame (forward, right)
    x_h, y_h = c * dn + s * de, -s * dn + c * de
    u_h, v_h = y[S.U], y[S.V]  # body speeds; the attitude is small in hover
    theta_cmd = ref.x0[S.THETA] + pilot.k_vel * u_h + pilot.k_pos * x_h
    phi_cmd = ref.x0[S.PHI] - pilot.k_vel * v_h - pilot.k_pos * y_h
    b_s_cmd = -pilot.k_att * (phi - phi_cmd) - pilot.k_rate * y[S.P]
    a_s_cmd = -pilot.k_att * (theta - theta_cmd) - pilot.k_rate * y[S.Q]
    cmd = ref.u0.copy()
    cmd[S.DELTA_LAT] += b_s_cmd / ref.lat_gain
    cmd[S.DELTA_LON] += a_s_cmd / ref.lon_gain
    # collective: more blade pitch when sinking (w > 0) or low (z_n > z_0)
    d_theta_col = pilot.k_climb * y[S.W] + pilot.k_height * (y[S.Z_N] - ref.x0[S.Z_N])
    cmd[S.DELTA_COL] += d_theta_col / ref.K_col
    if hold_heading:
        r_cmd = -pilot.k_heading * math.remainder(psi - ref.x0[S.PSI], 2.0 * math.pi)
        cmd[S.DELTA_PED] += r_cmd / ref.K_a
    return cmd


def fly(vehicle: Vehicle, plan: FlightPlan, altitude: float = 50.0) -> Recording:
    """Fly ``plan`` from the hover trim and return the recording (sample period ``plan.dt``)."""
    if plan.duration_s is None:
        ends = [ex.start_s + ex.duration_s + 3.0 for ex in plan.excitations if isinstance(ex, Sweep)]
        ends += [ex.start_s + 20.0 for ex in plan.excitations if isinstance(ex, Pedal)]
        duration = max(ends, default=10.0)
    else:
        duration = plan.duration_s
    dt, sub = plan.dt, plan.substeps
    n = round(duration / dt) + 1
    t = np.arange(n) * dt
    tr = trim(vehicle)
    x = tr.x.copy()
    x[S.Z_N] = -altitude
    v = vehicle
    ref = _Loop(
        u0=tr.u.copy(),
        x0=x.copy(),
        lat_gain=v["B_lat"] + v["K_sb"] * v["D_lat"],
        lon_gain=v["A_lon"] + v["K_sb"] * v["C_lon"],
        K_col=v["K_col"],
        K_a=v["K_a"],
    )
    cond = plan.conditions
    rng = np.random.default_rng(cond.seed)
    gusts = turbulence(n, dt, cond, rng, altitude)
    gyro = cond.gyro_noise * rng.standard_normal((n, 3))
    att = cond.attitude_noise * rng.standard_normal((n, 3))
    U_ex, hold = excitation_table(t, plan.excitations)
    p = vehicle.p
    e = S.ext_neutral()
    X = np.empty((n, S.N_STATES))
    Y = np.empty((n, S.N_STATES))
    U = np.empty((n, S.N_INPUTS))
    A = np.empty((n, 3))
    work = np.empty(WORK_SHAPE)
    out = np.empty(S.N_OUT)
    x_next = np.empty(S.N_STATES)
    corr = np.zeros(S.N_INPUTS)  # the pilot's corrections about the trim inputs
    for k in range(n):
        y = x.copy()
        y[S.P : S.R + 1] += gyro[k]
        y[S.PHI : S.PSI + 1] += att[k]
        corr = pilot_lag(
            corr, pilot_command(y, ref, plan.pilot, bool(hold[k])) - ref.u0, dt, plan.pilot.lag_s
        )
        u = np.clip(ref.u0 + corr + U_ex[k], -1.0, 1.0)
        e[S.WIND_N : S.WIND_D + 1] = gusts[k]
        X[k], Y[k], U[k] = x, y, u
        h = dt / sub
        for j in range(sub):
            rk4_step_into(x, u, p, e, h, x_next, work, out)
            if j == 0:
                A[k] = out[S.O_A_X : S.O_A_Z + 1]
            x[:] = x_next
        if not np.all(np.isfinite(x)) or abs(x[S.PHI]) > 1.2 or abs(x[S.THETA]) > 1.2:
            raise RuntimeError(f"the stabilized flight diverged at t = {t[k]:.2f} s (attitude beyond 70 deg)")
    rec = from_model(t, U, Y, A)
    rec.source = f"in-process flight of {vehicle.name}, seed {cond.seed}"
    return rec


def sweep_plan(
    channel: str,
    duration_s: float = 90.0,
    amplitude: float = 0.08,
    seed: int = 1,
    omega_min: float = 0.3,
    omega_max: float = 30.0,
    **kw: float,
) -> FlightPlan:
    """A one-channel sweep flight (hover, sweep, hover) with the default pilot and light turbulence."""
    sw = Sweep(
        channel=channel, omega_min=omega_min, omega_max=omega_max, duration_s=duration_s, amplitude=amplitude
    )
    return FlightPlan(excitations=[sw], conditions=Conditions(seed=seed, **kw))


def pirouette_plan(value: float = 0.2, duration_s: float = 20.0, seed: int = 1) -> FlightPlan:
    """A hover pirouette: constant pedal, heading hold released."""
    return FlightPlan(
        excitations=[Pedal(value=value)], duration_s=duration_s, conditions=Conditions(seed=seed)
    )
