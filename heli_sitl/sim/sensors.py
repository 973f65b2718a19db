"""Simulated sensors: IMU (accelerometer, gyro), magnetometer, barometer and GPS. Seeded.

Every sensor is truth plus errors; every random draw comes from the one ``numpy`` Generator given
to :class:`Sensors`, so the same seed gives the same readings. Error models:

- white noise of a noise density N: one sample at rate f has sigma = N sqrt(f);
- bias instability: a first-order Gauss-Markov process b_k+1 = a b_k + sigma_b sqrt(1 - a^2) n_k,
  a = exp(-dt / tau), stationary sigma sigma_b and correlation time tau;
- turn-on bias: a constant drawn once per run with sigma ``turn_on``.

Defaults are those of hobby-grade parts (see docs/sim.md for the sources):
IMU InvenSense MPU-6000 class, magnetometer HMC5883L class, barometer MS5611 class, GPS u-blox M8N
class. Frames: accelerometer, gyro and magnetometer in body axes; GPS in geodetic and NED.
"""

from __future__ import annotations

import dataclasses
import datetime as dt
import math
from dataclasses import dataclass, field

import numpy as np

from heli_sitl.compiled import kernel
from heli_sitl.effects import layout as LB
from heli_sitl.model import state as S
from heli_sitl.model.frames import home_frame, ned_to_body, ned_to_geodetic_at
from heli_sitl.sim.environment import isa_altitude, isa_pressure, isa_temperature
from heli_sitl.sim.geomag import FLIGHT_DATE
from heli_sitl.sim.layout import Record
from heli_sitl.sim.messages import hil_sensor_frame

DEG = math.pi / 180.0
G0 = 9.80665


@dataclass(frozen=True)
class ImuConfig:
    """IMU errors (per axis). Defaults: InvenSense MPU-6000 product specification (rev 3.4).

    Turn-on biases are what is left after the calibrations a user does before flying: the gyro's
    at-rest offset, and the accelerometer's level calibration (PX4's and ArduPilot's level-horizon
    and accelerometer calibrations). The accelerometer residual per axis: the zero-g drift since
    the calibration, the datasheet's +-35 mg over 0..70 C (X, Y) read as 2 sigma, 0.25 mg/K, over a
    flight 5 K from the calibration temperature (1.25 mg), with the levelness of the surface it was
    calibrated on, about 0.1 deg (1.7 mg): 2.1 mg, 0.02 m/s^2. Raw, before any calibration, the
    datasheet allows +-50 mg (X, Y) and +-80 mg (Z).
    """

    rate_hz: float = 250.0
    gyro_noise_density: float = 0.005 * DEG  # [rad/s/sqrt(Hz)] datasheet rate noise spectral density
    gyro_bias_instability: float = 15.0 * DEG / 3600.0  # [rad/s] typical Allan-deviation floor
    gyro_bias_tau: float = 100.0  # [s]
    gyro_turn_on: float = 0.2 * DEG  # [rad/s] residual after the usual at-rest calibration
    accel_noise_density: float = 400e-6 * G0  # [m/s^2/sqrt(Hz)] datasheet 400 ug/sqrt(Hz)
    accel_bias_instability: float = 0.2e-3 * G0  # [m/s^2]
    accel_bias_tau: float = 100.0  # [s]
    accel_turn_on: float = 0.02  # [m/s^2] residual after a level calibration (above)


@dataclass(frozen=True)
class MagConfig:
    """Local earth field and magnetometer errors. The field is the World Magnetic Model's at the
    home on ``date`` (:mod:`heli_sitl.sim.geomag`); an element given here replaces the model's."""

    rate_hz: float = 100.0
    field_nT: float | None = None  # total intensity [nT]
    declination_deg: float | None = None  # east positive
    inclination_deg: float | None = None  # down positive (negative: up, south of the dip equator)
    noise: float = 0.002  # [gauss] white, HMC5883L noise floor 2 mG
    turn_on: float = 0.0  # [gauss] residual hard-iron offset after calibration
    date: dt.date = FLIGHT_DATE

    def at(self, home: tuple[float, float, float]) -> MagConfig:
        """This configuration with the field elements it leaves open from the WMM at ``home``
        (latitude, longitude [deg], altitude [m MSL])."""
        if None not in (self.field_nT, self.declination_deg, self.inclination_deg):
            return self
        from heli_sitl.sim.geomag import wmm_field

        wmm = wmm_field(home[0], home[1], home[2], self.date)
        return dataclasses.replace(
            self,
            field_nT=wmm.field_nT if self.field_nT is None else self.field_nT,
            declination_deg=wmm.declination_deg if self.declination_deg is None else self.declination_deg,
            inclination_deg=wmm.inclination_deg if self.inclination_deg is None else self.inclination_deg,
        )

    def field_ned(self) -> np.ndarray:
        """The earth field in NED [gauss] (every element set: :meth:`at` a home first)."""
        if self.field_nT is None or self.declination_deg is None or self.inclination_deg is None:
            raise ValueError("the earth field is open: MagConfig.at(home) gives it")
        F = self.field_nT * 1e-5
        inc, dec = math.radians(self.inclination_deg), math.radians(self.declination_deg)
        H = F * math.cos(inc)
        return np.array([H * math.cos(dec), H * math.sin(dec), F * math.sin(inc)])


@dataclass(frozen=True)
class BaroConfig:
    """Barometer errors: MS5611 class (MS5611-01BA03 data sheet).

    Noise: the datasheet's RMS resolution is 0.012 mbar at OSR 4096; an installed sensor is
    noisier. Drift: the sensor's error changes with its temperature, the datasheet's +-1.5 mbar at
    25 C widening to +-2.5 mbar over -20..85 C, about 0.017 hPa/K; a swing of 3 K over a flight,
    following the installation's temperature with a time constant of about 5 minutes, is a
    Gauss-Markov drift of 0.05 hPa (0.4 m) and tau 300 s. The constant part of the error (the
    +-1.5 mbar) is taken out by the estimator's altitude reference at initialisation.
    """

    rate_hz: float = 50.0
    noise_hpa: float = 0.03  # white [hPa], about 0.25 m
    drift_hpa: float = 0.05  # Gauss-Markov sigma [hPa], about 0.4 m
    drift_tau: float = 300.0  # [s]
    temperature_offset: float = 0.0  # [K] ISA + dT day


@dataclass(frozen=True)
class GpsConfig:
    """GPS receiver: u-blox NEO-M8N class (2.5 m CEP, 0.05 m/s velocity accuracy).

    The position error is split by its time scale, as measured single-frequency errors are:

    - ``offset_*``: one constant per run. The largest single-frequency errors (ionospheric and
      tropospheric delay, broadcast orbits and clocks) change over tens of minutes to hours as the
      satellite geometry changes (Misra and Enge, *Global Positioning System: Signals,
      Measurements, and Performance*, 2nd ed. 2006, ch. 5); recorded errors of stationary L1
      receivers are strongly correlated in time (Sensors 2020, 20(21), 6050,
      doi:10.3390/s20216050; D. L. Wilson's measured autocorrelations of consumer receivers over
      70 minutes). Over a flight of minutes this part is one offset: it shifts every fix alike, so
      it moves the whole local frame, whose origin is the first fix.
    - ``wander_*``: what changes within a flight (multipath, the geometry moving), a first-order
      Gauss-Markov process with a correlation time of several minutes (an assumption within what
      those records show; the Sensors paper finds such Ornstein-Uhlenbeck models fit far better
      than white noise).
    - ``noise_*``: white noise of each fix.

    The three make the datasheet's absolute accuracy: sqrt(2.0^2 + 0.5^2 + 0.2^2) = 2.07 m per
    horizontal axis, 2.4 m CEP (u-blox NEO-M8 data sheet UBX-15031086: 2.5 m CEP, 24 h static).
    The harsher profile in which the whole absolute error wanders within a minute (the SITL's
    earlier default, as simulators commonly model it) is :data:`GPS_ABSOLUTE_WANDER`, or in a
    scenario ``[sensors.gps] offset_h = 0, offset_v = 0, wander_h = 2, wander_v = 3,
    wander_tau = 60``.
    """

    rate_hz: float = 5.0
    latency_s: float = 0.15
    offset_h: float = 2.0  # [m] constant over a run, sigma per horizontal axis
    offset_v: float = 3.0  # [m] vertical
    wander_h: float = 0.5  # [m] Gauss-Markov sigma per horizontal axis
    wander_v: float = 0.8  # [m] vertical
    wander_tau: float = 300.0  # [s]
    noise_h: float = 0.2  # [m] white per horizontal axis
    noise_v: float = 0.4  # [m]
    vel_noise_h: float = 0.05  # [m/s] per axis
    vel_noise_v: float = 0.1  # [m/s]
    satellites: int = 12


# the whole absolute error wandering with a one-minute correlation time (no constant part)
GPS_ABSOLUTE_WANDER = GpsConfig(offset_h=0.0, offset_v=0.0, wander_h=2.0, wander_v=3.0, wander_tau=60.0)


@dataclass(frozen=True)
class Outage:
    """A GPS fix loss from ``start_s`` for ``duration_s`` seconds of simulated time."""

    start_s: float
    duration_s: float


@dataclass(frozen=True)
class SensorConfig:
    imu: ImuConfig = field(default_factory=ImuConfig)
    mag: MagConfig = field(default_factory=MagConfig)
    baro: BaroConfig = field(default_factory=BaroConfig)
    gps: GpsConfig = field(default_factory=GpsConfig)
    gps_outages: tuple[Outage, ...] = ()


# the sensors' numbers, read by name from Python and by offset in the kernels (heli_sitl.sim.layout):
# the IMU's white-noise sigmas per sample, Gauss-Markov coefficients (b <- a b + q n) and turn-on
# biases (accel then gyro); the magnetometer's NED field, offset and noise [gauss]; the barometer's
# drift coefficients, noise [hPa], ISA + dT day, home altitude [m] and drift state [hPa]; the GPS
# wander coefficients (for a unit sigma), the sigmas of the wander, position and velocity noise per
# axis (N, E, D) and the constant offset [m]
IMU_CONSTANTS = Record(
    "ImuConstants", accel_sigma=1, gyro_sigma=1, accel_a=1, accel_q=1, gyro_a=1, gyro_q=1, turn_on=6
)
MAG_CONSTANTS = Record("MagConstants", field=3, offset=3, sigma=1)
BARO_STATE = Record("BaroState", a=1, q=1, sigma=1, dT=1, home_alt=1, drift=1)
GPS_CONSTANTS = Record("GpsConstants", a=1, q=1, wander_sigma=3, noise_sigma=3, vel_sigma=3, offset=3)
BLOCK = 1024  # IMU noise rows drawn at once
STREAM = 4 * BLOCK * 12  # standard normals held in the stream buffer
# Sensors.buf: the Gauss-Markov IMU biases (accel, gyro), the records above, the readings of the
# last frame (HIL_SENSOR's 13 values, xacc .. temperature), the GPS's constants, wander state, home
# frame (frames.home_frame), last report (measurement time [us], lat, lon [deg], alt [m], v_n, v_e,
# v_d [m/s]) and reported accuracies [m], the stream of standard normals and the IMU's block of
# noise rows; the GPS delay line (one row of true NED position and velocity per frame) follows it
SENSORS = Record(
    "Sensors", imu_bias=6, imu=IMU_CONSTANTS.size, mag=MAG_CONSTANTS.size, baro=BARO_STATE.size, values=13,
    gps_c=GPS_CONSTANTS.size, wander=3, geo=5, gps_out=7, eph=1, epv=1, stream=STREAM, noise=(BLOCK, 12),
)  # fmt: skip
# the counters: the IMU noise row used next, the stream's cursor, the truth rows recorded, the GPS
# delay [frames], the sensor period [us], the cursor beyond which the stream is refilled first
COUNTERS = Record("SensorCounters", np.int64, row=1, cursor=1, truth=1, delay=1, period_us=1, low=1)
IC, MC, BC, GC = IMU_CONSTANTS.offsets, MAG_CONSTANTS.offsets, BARO_STATE.offsets, GPS_CONSTANTS.offsets
SN, CN = SENSORS.offsets, COUNTERS.offsets
N_SENSORS = SENSORS.size
N_IMU_C, N_MAG_C, N_BARO, N_GPS_C = (
    IMU_CONSTANTS.size,
    MAG_CONSTANTS.size,
    BARO_STATE.size,
    GPS_CONSTANTS.size,
)


@kernel
def imu_sample(
    acc: np.ndarray,
    gyr: np.ndarray,
    noise: np.ndarray,
    bias: np.ndarray,
    c: np.ndarray,
    out: np.ndarray,
) -> None:
    """One IMU sample into ``out`` (accel 0:3, gyro 3:6); updates the Gauss-Markov ``bias`` (6).

    ``noise`` holds 12 standard normal draws; ``c`` is an ``IMU_CONSTANTS`` record.
    """
    for i in range(3):
        bias[i] = c[IC.accel_a] * bias[i] + c[IC.accel_q] * noise[6 + i]
        bias[3 + i] = c[IC.gyro_a] * bias[3 + i] + c[IC.gyro_q] * noise[9 + i]
        out[i] = acc[i] + c[IC.turn_on + i] + bias[i] + c[IC.accel_sigma] * noise[i]
        out[3 + i] = gyr[i] + c[IC.turn_on + 3 + i] + bias[3 + i] + c[IC.gyro_sigma] * noise[3 + i]


@kernel
def _imu_noise_row(sbuf: np.ndarray, st: np.ndarray) -> np.ndarray:
    """The IMU's next row of 12 standard normals; a spent block is refilled from the stream."""
    if st[CN.row] == BLOCK:
        k = st[CN.cursor]
        for i in range(BLOCK * 12):
            sbuf[SN.noise + i] = sbuf[SN.stream + k + i]
        st[CN.cursor] = k + BLOCK * 12
        st[CN.row] = 0
    r = SN.noise + 12 * st[CN.row]
    st[CN.row] += 1
    return sbuf[r : r + 12]


@kernel
def record_truth(sbuf: np.ndarray, st: np.ndarray, x: np.ndarray, v_ned: np.ndarray) -> None:
    """This frame's true NED position (x[0:3]) and velocity into the GPS delay line."""
    rows = (sbuf.shape[0] - N_SENSORS) // 6
    i = N_SENSORS + 6 * (st[CN.truth] % rows)
    for k in range(3):
        sbuf[i + k] = x[k]
        sbuf[i + 3 + k] = v_ned[k]
    st[CN.truth] += 1


@kernel
def needs_refill(st: np.ndarray) -> bool:
    """Whether the stream must be refilled before the next frame's draws (:meth:`Sensors._refill`)."""
    return st[CN.cursor] > st[CN.low]


@kernel
def sensor_frame(
    x: np.ndarray,
    y: np.ndarray,
    sbias: np.ndarray,
    v_ned: np.ndarray,
    sbuf: np.ndarray,
    st: np.ndarray,
    record: bool,
    do_mag: bool,
    do_baro: bool,
) -> None:
    """One sensor frame of the HIL_SENSOR readings into ``values`` (xacc .. temperature, 13) of
    ``sbuf`` (``Sensors.buf``; ``st``: its ``COUNTERS``).

    The models of :class:`Sensors`, in its draw order: (optionally) the truth recorded for the GPS
    delay line; the IMU (true specific force ``y[O_A_X:O_A_Z+1]`` and body rates ``x[P:R+1]``,
    plus the ``sensor_bias`` effect's ``sbias``, then white noise, Gauss-Markov and turn-on
    biases); if ``do_mag`` the magnetometer (the NED field rotated into body axes by the 3-2-1
    Euler angles, Eq 2, plus the offset and white noise [gauss]); if ``do_baro`` the barometer
    (ISA pressure at the home altitude - z [m], plus the Gauss-Markov drift and white noise
    [hPa]). Magnetometer and barometer readings not due keep their last values.
    """
    if record:
        record_truth(sbuf, st, x, v_ned)
    row = _imu_noise_row(sbuf, st)
    values = sbuf[SN.values : SN.values + 13]
    stream = sbuf[SN.stream : SN.stream + STREAM]
    acc = np.empty(3)
    gyr = np.empty(3)
    for i in range(3):
        gyr[i] = x[S.P + i] + sbias[LB.B_P + i]
        acc[i] = y[S.O_A_X + i] + sbias[LB.B_AX + i]
    out = values[0:6]
    imu_sample(acc, gyr, row, sbuf[SN.imu_bias : SN.imu_bias + 6], sbuf[SN.imu : SN.imu + N_IMU_C], out)
    if do_mag:
        # the earth field in body axes, R_n_b^T f (R_n_b of Eq 2, body to NED)
        mag_c = sbuf[SN.mag : SN.mag + N_MAG_C]
        f = MC.field
        m0, m1, m2 = ned_to_body(mag_c[f], mag_c[f + 1], mag_c[f + 2], x[S.PHI], x[S.THETA], x[S.PSI])
        values[6] = m0 + mag_c[MC.offset]
        values[7] = m1 + mag_c[MC.offset + 1]
        values[8] = m2 + mag_c[MC.offset + 2]
        if mag_c[MC.sigma] > 0:
            k = st[CN.cursor]
            for i in range(3):
                values[6 + i] = values[6 + i] + mag_c[MC.sigma] * stream[k + i]
            st[CN.cursor] = k + 3
    if do_baro:
        baro_c = sbuf[SN.baro : SN.baro + N_BARO]
        h = baro_c[BC.home_alt] - x[S.Z_N]
        T = isa_temperature(h) + baro_c[BC.dT]
        p = isa_pressure(h)
        k = st[CN.cursor]
        baro_c[BC.drift] = baro_c[BC.a] * baro_c[BC.drift] + baro_c[BC.q] * stream[k]
        p_hpa = p / 100.0 + baro_c[BC.drift] + baro_c[BC.sigma] * stream[k + 1]
        st[CN.cursor] = k + 2
        values[9] = p_hpa
        values[11] = isa_altitude(p_hpa * 100.0)
        values[12] = T - 273.15
    values[10] = 0.0


@kernel
def sensor_message(
    x: np.ndarray,
    y: np.ndarray,
    sbias: np.ndarray,
    v_ned: np.ndarray,
    sbuf: np.ndarray,
    st: np.ndarray,
    record: bool,
    do_mag: bool,
    do_baro: bool,
    buf: np.ndarray,
    off: int,
    time_usec: int,
    fields: int,
    seq: int,
    sysid: int,
    compid: int,
    scratch: np.ndarray,
) -> int:
    """:func:`sensor_frame`, then its HIL_SENSOR frame at ``buf[off:]``; returns the frame length."""
    sensor_frame(x, y, sbias, v_ned, sbuf, st, record, do_mag, do_baro)
    values = sbuf[SN.values : SN.values + 13]
    return hil_sensor_frame(buf, off, time_usec, values, fields, seq, sysid, compid, scratch)


@kernel
def gps_sample(sbuf: np.ndarray, st: np.ndarray, t_us: int) -> None:
    """One GPS report into ``gps_out`` of ``sbuf`` (``Sensors.buf``; ``st``: its ``COUNTERS``) =
    (measurement time [us], lat [deg], lon [deg], alt [m], v_n, v_e, v_d [m/s]): the true NED
    position and velocity ``delay`` frames old (the delay line), plus the constant offset, the
    Gauss-Markov wander (updated in place) and white noise, converted to geodetic (flat earth, the
    home frame ``geo`` as in ``messages.hil_state_quaternion_frame``).

    9 standard normals from the stream: wander 3, position noise 3, velocity noise 3.
    """
    n = (sbuf.shape[0] - N_SENSORS) // 6
    gps_c = sbuf[SN.gps_c : SN.gps_c + N_GPS_C]
    wander = sbuf[SN.wander : SN.wander + 3]
    out = sbuf[SN.gps_out : SN.gps_out + 7]
    stream = sbuf[SN.stream : SN.stream + STREAM]
    hist_n = st[CN.truth]
    lag = min(st[CN.delay], hist_n - 1)
    row = N_SENSORS + 6 * ((hist_n - 1 - lag) % n)
    out[0] = max(0, t_us - lag * st[CN.period_us])
    k = st[CN.cursor]
    st[CN.cursor] = k + 9
    pos = np.empty(3)
    for i in range(3):
        wander[i] = gps_c[GC.a] * wander[i] + gps_c[GC.q] * gps_c[GC.wander_sigma + i] * stream[k + i]
        pos[i] = (
            sbuf[row + i] + gps_c[GC.offset + i] + wander[i] + gps_c[GC.noise_sigma + i] * stream[k + 3 + i]
        )
        out[4 + i] = sbuf[row + 3 + i] + gps_c[GC.vel_sigma + i] * stream[k + 6 + i]
    out[1], out[2], out[3] = ned_to_geodetic_at(pos[0], pos[1], pos[2], sbuf[SN.geo : SN.geo + 5])


def _gm(tau: float, sigma: float, dt: float) -> tuple[float, float]:
    """Gauss-Markov coefficients (a, q) for b_k+1 = a b_k + q n_k."""
    a = math.exp(-dt / tau) if tau > 0 else 0.0
    return a, sigma * math.sqrt(max(0.0, 1.0 - a * a))


@dataclass
class GpsFix:
    """One GPS report."""

    time_usec: int
    lat_deg: float
    lon_deg: float
    alt_m: float
    vel_ned: tuple[float, float, float]
    eph_m: float
    epv_m: float
    fix: bool
    satellites: int


class Sensors:
    """All sensors of one vehicle: :meth:`frame` (IMU, magnetometer, barometer) every sensor frame,
    :meth:`sample_gps` at the GPS rate.

    Every draw after the constructor's comes, in the order the sensors ask for them, from one
    stream of standard normals that the Generator fills a block at a time (the same sequence as
    drawing each when needed): the IMU takes its noise 1024 rows of 12 at once, the magnetometer 3
    per sample, the barometer 2 and the GPS 9 per report. :meth:`frame` samples the IMU,
    magnetometer and barometer of one sensor frame in one compiled call (:func:`sensor_frame`).
    The numbers are one ``SENSORS`` record and the GPS delay line (``buf``) and one ``COUNTERS``
    record (``counters``).
    """

    BLOCK = BLOCK
    STREAM = STREAM

    def __init__(
        self,
        config: SensorConfig,
        period_us: int,
        home: tuple[float, float, float],
        rng: np.random.Generator,
    ) -> None:
        self.config = config
        self.rng = rng
        self.period_us = period_us
        self.home = home
        dt = period_us * 1e-6
        imu = config.imu
        a_a, q_a = _gm(imu.accel_bias_tau, imu.accel_bias_instability, dt)
        a_g, q_g = _gm(imu.gyro_bias_tau, imu.gyro_bias_instability, dt)
        turn_on = np.concatenate(
            [rng.normal(0.0, imu.accel_turn_on, 3), rng.normal(0.0, imu.gyro_turn_on, 3)]
        )
        imu_bias = np.concatenate(
            [rng.normal(0.0, imu.accel_bias_instability, 3), rng.normal(0.0, imu.gyro_bias_instability, 3)]
        )
        g = config.gps
        self.gps_delay = max(0, round(g.latency_s / dt))
        # the numbers of the compiled frame in one array: the SENSORS record (read here by name)
        # and after it the GPS delay line, one row per sensor frame
        self.buf = np.zeros(SENSORS.size + (self.gps_delay + 1) * 6)
        self.rec = self.buf[: SENSORS.size].view(SENSORS.dtype)
        r = self.rec
        # the stream of standard normals; its first block is the IMU's first
        self._stream = r["stream"][0]
        rng.standard_normal(out=self._stream)
        self._noise = r["noise"][0]
        self._noise[:] = self._stream[: BLOCK * 12].reshape(BLOCK, 12)
        self.counters = COUNTERS.new()  # read by name; _st is the kernels' view
        self._st = COUNTERS.flat(self.counters)
        c = self.counters
        c["row"], c["cursor"] = 0, BLOCK * 12
        c["delay"], c["period_us"] = self.gps_delay, period_us
        c["low"] = STREAM - (BLOCK * 12 + 64)  # refill when the cursor passes this
        mag_on = config.mag.turn_on
        mag_offset = mag_on * self._take(3) if mag_on > 0 else np.zeros(3)
        baro_a, baro_q = _gm(config.baro.drift_tau, config.baro.drift_hpa, 1.0 / config.baro.rate_hz)
        drift = config.baro.drift_hpa * float(self._take(1)[0]) if config.baro.drift_hpa > 0 else 0.0
        self.imu_bias = r["imu_bias"][0]
        self.imu_bias[:] = imu_bias
        self._imu_c = r["imu"][0]
        ic = self._imu_c.view(IMU_CONSTANTS.dtype)
        ic["accel_sigma"] = imu.accel_noise_density * math.sqrt(imu.rate_hz)
        ic["gyro_sigma"] = imu.gyro_noise_density * math.sqrt(imu.rate_hz)
        ic["accel_a"], ic["accel_q"], ic["gyro_a"], ic["gyro_q"] = a_a, q_a, a_g, q_g
        ic["turn_on"] = turn_on
        self._mag_c = r["mag"][0]
        m = self._mag_c.view(MAG_CONSTANTS.dtype)
        self.mag_config = config.mag.at(home)  # the field: the WMM's at the home unless given
        m["field"], m["offset"], m["sigma"] = self.mag_config.field_ned(), mag_offset, config.mag.noise
        self.mag_field, self.mag_offset = m["field"][0], m["offset"][0]
        self._baro_c = r["baro"][0]
        self.baro = self._baro_c.view(BARO_STATE.dtype)
        b = self.baro
        b["a"], b["q"], b["sigma"] = baro_a, baro_q, config.baro.noise_hpa
        b["dT"], b["home_alt"], b["drift"] = config.baro.temperature_offset, home[2], drift
        self.values = r["values"][0]  # the readings of the last frame (xacc .. temperature)
        self._hist = self.buf[SENSORS.size :].reshape(self.gps_delay + 1, 6)
        self.gps_a, self.gps_q = _gm(g.wander_tau, 1.0, 1.0 / g.rate_hz)
        self.gps_wander = r["wander"][0]
        self.gps_wander[:] = self._take(3) * np.array([g.wander_h, g.wander_h, g.wander_v])
        gc = r["gps_c"][0].view(GPS_CONSTANTS.dtype)
        gc["a"], gc["q"] = self.gps_a, self.gps_q
        gc["wander_sigma"] = (g.wander_h, g.wander_h, g.wander_v)
        gc["noise_sigma"] = (g.noise_h, g.noise_h, g.noise_v)
        gc["vel_sigma"] = (g.vel_noise_h, g.vel_noise_h, g.vel_noise_v)
        gc["offset"] = self._take(3) * np.array([g.offset_h, g.offset_h, g.offset_v])
        self.gps_offset = gc["offset"][0]
        self.geo = r["geo"][0]
        self.geo[:] = home_frame(*home)
        self._gps_out = r["gps_out"][0]
        self.gps_failed = False  # fix loss on command
        self.outages = tuple(config.gps_outages)
        self.eph = math.hypot(g.offset_h, g.wander_h, g.noise_h) * math.sqrt(2.0)
        self.epv = math.hypot(g.offset_v, g.wander_v, g.noise_v)
        r["eph"], r["epv"] = self.eph, self.epv

    # --- the stream of standard normals -------------------------------------------------------------
    def _refill(self) -> None:
        """Keep the unread part of the stream and draw the rest of the buffer after it."""
        st, buf = self._st, self._stream
        k = int(st[CN.cursor])
        rest = buf.size - k
        buf[:rest] = buf[k:]
        self.rng.standard_normal(out=buf[rest:])
        st[CN.cursor] = 0

    def refill_if_low(self) -> None:
        """Refill the stream when the next frame's draws might run past it (:func:`needs_refill`)."""
        if self._st[CN.cursor] > self._st[CN.low]:
            self._refill()

    def _take(self, n: int) -> np.ndarray:
        """The next ``n`` standard normals of the stream (a copy)."""
        self.refill_if_low()
        st = self._st
        k = int(st[CN.cursor])
        st[CN.cursor] = k + n
        return self._stream[k : k + n].copy()

    @property
    def baro_drift(self) -> float:
        """The barometer's Gauss-Markov drift now [hPa]."""
        return float(self.baro["drift"][0])

    # --- one sensor frame ---------------------------------------------------------------------------
    def frame(
        self,
        x: np.ndarray,
        y: np.ndarray,
        sensor_bias: np.ndarray,
        v_ned: np.ndarray,
        record: bool,
        mag: bool,
        baro: bool,
    ) -> np.ndarray:
        """The HIL_SENSOR readings (``values``, 13) of a frame with model state ``x`` and outputs
        ``y``; ``record``: the truth recorded for the GPS first (as :meth:`record_truth`);
        ``mag``, ``baro``: those sensors are due (else their last readings stay)."""
        self.refill_if_low()
        sensor_frame(x, y, sensor_bias, v_ned, self.buf, self._st, record, mag, baro)
        return self.values

    def frame_message(
        self,
        x: np.ndarray,
        y: np.ndarray,
        sensor_bias: np.ndarray,
        v_ned: np.ndarray,
        record: bool,
        mag: bool,
        baro: bool,
        buf: np.ndarray,
        time_usec: int,
        fields: int,
        seq: int,
        sysid: int,
        compid: int,
        scratch: np.ndarray,
    ) -> int:
        """:meth:`frame` and its HIL_SENSOR (``messages.hil_sensor_frame``) into ``buf`` in one compiled
        call; returns the frame's length."""
        self.refill_if_low()
        return sensor_message(
            x, y, sensor_bias, v_ned, self.buf, self._st, record, mag, baro, buf, 0, time_usec, fields, seq,
            sysid, compid, scratch,
        )  # fmt: skip

    # --- GPS ------------------------------------------------------------------------------------
    def record_truth(self, pos_ned: np.ndarray, vel_ned: tuple[float, float, float] | np.ndarray) -> None:
        """Remember this frame's true position and velocity for the GPS delay line."""
        record_truth(
            self.buf, self._st, np.asarray(pos_ned, dtype=np.float64), np.asarray(vel_ned, dtype=np.float64)
        )

    def fix_lost(self, t: float) -> bool:
        if self.gps_failed:
            return True
        return any(o.start_s <= t < o.start_s + o.duration_s for o in self.outages)

    def sample_gps(self, t_us: int) -> GpsFix:
        """The GPS report due at ``t_us``: the position ``latency_s`` old, with offset, wander and noise."""
        self.refill_if_low()
        gps_sample(self.buf, self._st, t_us)
        return self.last_fix(t_us)

    def last_fix(self, t_us: int) -> GpsFix:
        """The report :func:`gps_sample` left in ``gps_out``, due at ``t_us`` (fix or not)."""
        meas_us, lat, lon, alt, vn, ve, vd = self._gps_out.tolist()
        lost = self.fix_lost(t_us * 1e-6)
        return GpsFix(
            time_usec=int(meas_us),
            lat_deg=lat,
            lon_deg=lon,
            alt_m=alt,
            vel_ned=(vn, ve, vd),
            eph_m=self.eph,
            epv_m=self.epv,
            fix=not lost,
            satellites=2 if lost else self.config.gps.satellites,
        )
