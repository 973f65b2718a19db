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

import math
from dataclasses import dataclass, field

import numpy as np

from heli_sitl.compiled import kernel
from heli_sitl.effects import layout as LB
from heli_sitl.model import state as S
from heli_sitl.model.frames import home_frame, ned_to_body, ned_to_geodetic_at
from heli_sitl.sim.environment import isa_altitude, isa_pressure, isa_temperature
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
    """Local earth field and magnetometer errors. Field defaults: NUS campus, Singapore."""

    rate_hz: float = 100.0
    field_nT: float = 41800.0  # total intensity [nT]
    declination_deg: float = 0.2  # east positive
    inclination_deg: float = -15.5  # down positive (negative: the field points up, south of the dip equator)
    noise: float = 0.002  # [gauss] white, HMC5883L noise floor 2 mG
    turn_on: float = 0.0  # [gauss] residual hard-iron offset after calibration

    def field_ned(self) -> np.ndarray:
        """The earth field in NED [gauss]."""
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

    ``noise`` holds 12 standard normal draws; ``c`` = (sigma_acc, sigma_gyr, a_acc, q_acc, a_gyr,
    q_gyr) followed by the turn-on biases (6).
    """
    for i in range(3):
        bias[i] = c[2] * bias[i] + c[3] * noise[6 + i]
        bias[3 + i] = c[4] * bias[3 + i] + c[5] * noise[9 + i]
        out[i] = acc[i] + c[6 + i] + bias[i] + c[0] * noise[i]
        out[3 + i] = gyr[i] + c[9 + i] + bias[3 + i] + c[1] * noise[3 + i]


# the counters of Sensors._st: IMU noise row used next, stream cursor, truth rows recorded
ST_ROW, ST_CURSOR, ST_TRUTH = 0, 1, 2


@kernel
def _imu_noise_row(st: np.ndarray, stream: np.ndarray, noise: np.ndarray) -> np.ndarray:
    """The IMU's next row of 12 standard normals; a spent block is refilled from the stream."""
    block = noise.shape[0]
    if st[ST_ROW] == block:
        k = st[ST_CURSOR]
        flat = noise.reshape(block * 12)
        for i in range(block * 12):
            flat[i] = stream[k + i]
        st[ST_CURSOR] = k + block * 12
        st[ST_ROW] = 0
    row = noise[st[ST_ROW]]
    st[ST_ROW] += 1
    return row


@kernel
def _record_truth(st: np.ndarray, hist: np.ndarray, x: np.ndarray, v_ned: np.ndarray) -> None:
    """This frame's true NED position (x[0:3]) and velocity into the GPS delay line."""
    i = st[ST_TRUTH] % hist.shape[0]
    for k in range(3):
        hist[i, k] = x[k]
        hist[i, 3 + k] = v_ned[k]
    st[ST_TRUTH] += 1


@kernel
def sensor_frame(
    x: np.ndarray,
    y: np.ndarray,
    sbias: np.ndarray,
    v_ned: np.ndarray,
    st: np.ndarray,
    stream: np.ndarray,
    noise: np.ndarray,
    imu_bias: np.ndarray,
    imu_c: np.ndarray,
    mag_c: np.ndarray,
    baro_c: np.ndarray,
    hist: np.ndarray,
    record: bool,
    do_mag: bool,
    do_baro: bool,
    values: np.ndarray,
) -> None:
    """One sensor frame of the HIL_SENSOR readings into ``values`` (xacc .. temperature, 13).

    The models of :class:`Sensors`, in its draw order: (optionally) the truth recorded for the GPS
    delay line; the IMU (true specific force ``y[O_A_X:O_A_Z+1]`` and body rates ``x[P:R+1]``,
    plus the ``sensor_bias`` effect's ``sbias``, then white noise, Gauss-Markov and turn-on
    biases); if ``do_mag`` the magnetometer (the NED field rotated into body axes by the 3-2-1
    Euler angles, Eq 2, plus the offset and white noise ``mag_c[6]`` [gauss]); if ``do_baro`` the
    barometer (ISA pressure at ``baro_c[4]`` - z [m], plus the Gauss-Markov drift and white
    noise [hPa]). Magnetometer and barometer readings not due keep their last values.
    ``mag_c`` = (field NED 3, offset 3, sigma); ``baro_c`` = (a, q, sigma, dT, home altitude,
    drift state).
    """
    if record:
        _record_truth(st, hist, x, v_ned)
    row = _imu_noise_row(st, stream, noise)
    acc = np.empty(3)
    gyr = np.empty(3)
    for i in range(3):
        gyr[i] = x[S.P + i] + sbias[LB.B_P + i]
        acc[i] = y[S.O_A_X + i] + sbias[LB.B_AX + i]
    out = values[0:6]
    imu_sample(acc, gyr, row, imu_bias, imu_c, out)
    if do_mag:
        # the earth field in body axes, R_n_b^T f (R_n_b of Eq 2, body to NED)
        m0, m1, m2 = ned_to_body(mag_c[0], mag_c[1], mag_c[2], x[S.PHI], x[S.THETA], x[S.PSI])
        values[6] = m0 + mag_c[3]
        values[7] = m1 + mag_c[4]
        values[8] = m2 + mag_c[5]
        if mag_c[6] > 0:
            k = st[ST_CURSOR]
            for i in range(3):
                values[6 + i] = values[6 + i] + mag_c[6] * stream[k + i]
            st[ST_CURSOR] = k + 3
    if do_baro:
        h = baro_c[4] - x[S.Z_N]
        T = isa_temperature(h) + baro_c[3]
        p = isa_pressure(h)
        k = st[ST_CURSOR]
        baro_c[5] = baro_c[0] * baro_c[5] + baro_c[1] * stream[k]
        p_hpa = p / 100.0 + baro_c[5] + baro_c[2] * stream[k + 1]
        st[ST_CURSOR] = k + 2
        values[9] = p_hpa
        values[11] = isa_altitude(p_hpa * 100.0)
        values[12] = T - 273.15
    values[10] = 0.0


# offsets in Sensors.buf: IMU Gauss-Markov biases (6), IMU constants (12), magnetometer (7),
# barometer (6), the readings (13), the GPS delay line (rows of 6)
S_IMU_BIAS, S_IMU_C, S_MAG_C, S_BARO_C, S_VALUES, S_HIST = 0, 6, 18, 25, 31, 44


@kernel
def sensor_message(
    x: np.ndarray,
    y: np.ndarray,
    sbias: np.ndarray,
    v_ned: np.ndarray,
    st: np.ndarray,
    stream: np.ndarray,
    noise: np.ndarray,
    sbuf: np.ndarray,
    record: bool,
    do_mag: bool,
    do_baro: bool,
    buf: np.ndarray,
    time_usec: int,
    fields: int,
    seq: int,
    sysid: int,
    compid: int,
    scratch: np.ndarray,
) -> int:
    """:func:`sensor_frame` on the arrays of ``Sensors.buf`` (``sbuf``, offsets ``S_*``), then its
    HIL_SENSOR frame at ``buf[0:]``; returns the frame length."""
    values = sbuf[S_VALUES:S_HIST]
    hist = sbuf[S_HIST:].reshape(((sbuf.shape[0] - S_HIST) // 6, 6))
    sensor_frame(
        x, y, sbias, v_ned, st, stream, noise, sbuf[S_IMU_BIAS:S_IMU_C], sbuf[S_IMU_C:S_MAG_C],
        sbuf[S_MAG_C:S_BARO_C], sbuf[S_BARO_C:S_VALUES], hist, record, do_mag, do_baro, values,
    )  # fmt: skip
    return hil_sensor_frame(buf, 0, time_usec, values, fields, seq, sysid, compid, scratch)


@kernel
def gps_sample(
    hist: np.ndarray,
    st: np.ndarray,
    stream: np.ndarray,
    delay: int,
    period_us: int,
    t_us: int,
    gps_c: np.ndarray,
    wander: np.ndarray,
    geo: np.ndarray,
    out: np.ndarray,
) -> None:
    """One GPS report into ``out`` = (measurement time [us], lat [deg], lon [deg], alt [m],
    v_n, v_e, v_d [m/s]): the true NED position and velocity ``delay`` frames old (the delay line
    ``hist``), plus the constant offset, the Gauss-Markov wander (updated in place) and white
    noise, converted to geodetic (flat earth, ``geo`` as in ``messages.hil_state_quaternion_frame``).

    ``gps_c`` = (a, q, wander sigmas 3, noise sigmas 3, velocity noise sigmas 3, offset 3);
    9 standard normals from the stream: wander 3, position noise 3, velocity noise 3.
    """
    n = hist.shape[0]
    hist_n = st[ST_TRUTH]
    lag = min(delay, hist_n - 1)
    row = (hist_n - 1 - lag) % n
    out[0] = max(0, t_us - lag * period_us)
    k = st[ST_CURSOR]
    st[ST_CURSOR] = k + 9
    pos = np.empty(3)
    for i in range(3):
        wander[i] = gps_c[0] * wander[i] + gps_c[1] * gps_c[2 + i] * stream[k + i]
        pos[i] = hist[row, i] + gps_c[11 + i] + wander[i] + gps_c[5 + i] * stream[k + 3 + i]
        out[4 + i] = hist[row, 3 + i] + gps_c[8 + i] * stream[k + 6 + i]
    out[1], out[2], out[3] = ned_to_geodetic_at(pos[0], pos[1], pos[2], geo)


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
    """

    BLOCK = 1024  # IMU noise rows drawn at once
    STREAM = 4 * BLOCK * 12  # standard normals held in the stream buffer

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
        self._imu_c = np.concatenate(
            [
                [
                    imu.accel_noise_density * math.sqrt(imu.rate_hz),
                    imu.gyro_noise_density * math.sqrt(imu.rate_hz),
                ],
                [a_a, q_a, a_g, q_g],
                turn_on,
            ]
        )
        self.imu_bias = np.concatenate(
            [rng.normal(0.0, imu.accel_bias_instability, 3), rng.normal(0.0, imu.gyro_bias_instability, 3)]
        )
        # the stream of standard normals; its first block is the IMU's first
        self._stream = np.empty(self.STREAM)
        rng.standard_normal(out=self._stream)
        self._low = self.STREAM - (self.BLOCK * 12 + 64)  # refill when the cursor passes this
        self._noise = self._stream[: self.BLOCK * 12].reshape(self.BLOCK, 12).copy()
        self._st = np.array([0, self.BLOCK * 12, 0], dtype=np.int64)
        # magnetometer: (field NED, offset, sigma)
        self.mag_field = config.mag.field_ned()
        mag_on = config.mag.turn_on
        self.mag_offset = mag_on * self._take(3) if mag_on > 0 else np.zeros(3)
        self._mag_c = np.concatenate([self.mag_field, self.mag_offset, [config.mag.noise]])
        # barometer: (a, q, sigma, dT, home altitude, drift)
        baro_a, baro_q = _gm(config.baro.drift_tau, config.baro.drift_hpa, 1.0 / config.baro.rate_hz)
        drift = config.baro.drift_hpa * float(self._take(1)[0]) if config.baro.drift_hpa > 0 else 0.0
        self._baro_c = np.array(
            [baro_a, baro_q, config.baro.noise_hpa, config.baro.temperature_offset, home[2], drift]
        )
        # the readings of the last frame (xacc .. temperature, HIL_SENSOR's order)
        self.values = np.zeros(13)
        # GPS: delay line of the true position/velocity, one row per sensor frame
        g = config.gps
        self.gps_delay = max(0, round(g.latency_s / dt))
        self._hist = np.zeros((self.gps_delay + 1, 6))
        self.gps_a, q = _gm(g.wander_tau, 1.0, 1.0 / g.rate_hz)
        self.gps_q = q
        self.gps_wander = self._take(3) * np.array([g.wander_h, g.wander_h, g.wander_v])
        self.gps_offset = self._take(3) * np.array([g.offset_h, g.offset_h, g.offset_v])
        self._gps_c = np.concatenate(
            [
                [self.gps_a, self.gps_q, g.wander_h, g.wander_h, g.wander_v, g.noise_h, g.noise_h, g.noise_v],
                [g.vel_noise_h, g.vel_noise_h, g.vel_noise_v],
                self.gps_offset,
            ]
        )
        self.geo = home_frame(*home)
        self._gps_out = np.zeros(7)
        # the IMU, magnetometer and barometer numbers and the delay line in one array (fewer
        # arguments to pass the compiled frame), the attributes views of it (offsets S_*)
        self.buf = np.concatenate(
            [self.imu_bias, self._imu_c, self._mag_c, self._baro_c, self.values, self._hist.ravel()]
        )
        self.imu_bias = self.buf[S_IMU_BIAS:S_IMU_C]
        self._imu_c = self.buf[S_IMU_C:S_MAG_C]
        self._mag_c = self.buf[S_MAG_C:S_BARO_C]
        self._baro_c = self.buf[S_BARO_C:S_VALUES]
        self.values = self.buf[S_VALUES:S_HIST]
        self._hist = self.buf[S_HIST:].reshape(self.gps_delay + 1, 6)
        self._frame_args = (
            self._st,
            self._stream,
            self._noise,
            self.imu_bias,
            self._imu_c,
            self._mag_c,
            self._baro_c,
            self._hist,
        )  # sensor_frame's state and parameters
        self.gps_failed = False  # fix loss on command
        self.outages = tuple(config.gps_outages)
        self.eph = math.hypot(g.offset_h, g.wander_h, g.noise_h) * math.sqrt(2.0)
        self.epv = math.hypot(g.offset_v, g.wander_v, g.noise_v)

    # --- the stream of standard normals -------------------------------------------------------------
    def _refill(self) -> None:
        """Keep the unread part of the stream and draw the rest of the buffer after it."""
        st, buf = self._st, self._stream
        k = int(st[ST_CURSOR])
        rest = buf.size - k
        buf[:rest] = buf[k:]
        self.rng.standard_normal(out=buf[rest:])
        st[ST_CURSOR] = 0

    def _take(self, n: int) -> np.ndarray:
        """The next ``n`` standard normals of the stream (a copy)."""
        st = self._st
        if st[ST_CURSOR] > self._low:
            self._refill()
        k = int(st[ST_CURSOR])
        st[ST_CURSOR] = k + n
        return self._stream[k : k + n].copy()

    @property
    def baro_drift(self) -> float:
        """The barometer's Gauss-Markov drift now [hPa]."""
        return float(self._baro_c[5])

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
        if self._st[ST_CURSOR] > self._low:
            self._refill()
        sensor_frame(
            x, y, sensor_bias, v_ned, self._st, self._stream, self._noise, self.imu_bias, self._imu_c,
            self._mag_c, self._baro_c, self._hist, record, mag, baro, self.values,
        )  # fmt: skip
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
        if self._st[ST_CURSOR] > self._low:
            self._refill()
        return sensor_message(
            x, y, sensor_bias, v_ned, self._st, self._stream, self._noise, self.buf, record, mag, baro,
            buf, time_usec, fields, seq, sysid, compid, scratch,
        )  # fmt: skip

    # --- GPS ------------------------------------------------------------------------------------
    @property
    def _hist_n(self) -> int:
        return int(self._st[ST_TRUTH])

    def record_truth(self, pos_ned: np.ndarray, vel_ned: tuple[float, float, float]) -> None:
        """Remember this frame's true position and velocity for the GPS delay line."""
        i = self._hist_n % self._hist.shape[0]
        self._hist[i, :3] = pos_ned
        self._hist[i, 3:] = vel_ned
        self._st[ST_TRUTH] += 1

    def fix_lost(self, t: float) -> bool:
        if self.gps_failed:
            return True
        return any(o.start_s <= t < o.start_s + o.duration_s for o in self.outages)

    def sample_gps(self, t_us: int) -> GpsFix:
        """The GPS report due at ``t_us``: the position ``latency_s`` old, with offset, wander and noise."""
        if self._st[ST_CURSOR] > self._low:
            self._refill()
        o = self._gps_out
        gps_sample(
            self._hist, self._st, self._stream, self.gps_delay, self.period_us, t_us, self._gps_c,
            self.gps_wander, self.geo, o,
        )  # fmt: skip
        meas_us, lat, lon, alt, vn, ve, vd = o.tolist()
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
