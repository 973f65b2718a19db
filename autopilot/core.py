"""The autopilot without its links: sensors in, servo commands out, one call per sensor frame.

:class:`Autopilot` owns the estimator, the controller, the flight mode, the vehicle phase (rotor
run-up, lift-off, flight, touchdown) and the mission executor. Its clock is the ``time_usec`` of the
sensor frames it is given; it never reads the wall clock. The GCS and SITL links (``gcs.py``,
``sim_link.py``) call the command methods and :meth:`Autopilot.sensor_frame`; they hold no logic.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field

import numpy as np

from autopilot import control as C
from autopilot import mission as M
from autopilot.estimator import Estimator, EstimatorConfig
from autopilot.modes import Landed, Mode, Phase, mode_name
from autopilot.params import ParamTable
from heli_sitl.model.frames import geodetic_to_ned, ned_to_geodetic
from heli_sitl.model.params import Vehicle, load_vehicle

# MAV_RESULT
ACCEPTED, TEMPORARILY_REJECTED, DENIED, UNSUPPORTED, FAILED = 0, 1, 2, 3, 4
FORCE_MAGIC = 21196  # MAV_CMD_COMPONENT_ARM_DISARM param2: force
ALONG_CRUISE = 0.2  # weight of the along-track position error at cruise speed


@dataclass
class Offboard:
    """The last offboard setpoint (NED): position and/or velocity, yaw, and its simulated time."""

    pos: np.ndarray | None = None
    vel: np.ndarray | None = None
    yaw: float | None = None
    t: float = -1e9


@dataclass
class Event:
    t: float
    name: str
    detail: str = ""


@dataclass
class _Leg:
    seq: int
    track: M.Track
    yaw: float
    hold: float = 0.0
    acc_rad: float = 1.0
    reached_t: float = -1.0


@dataclass
class MissionState:
    items: list[M.Item] = field(default_factory=list)
    current: int = 0
    leg: _Leg | None = None
    stage: str = "idle"  # idle, takeoff, nav, hold, land, rtl, done
    need_takeoff: bool = False  # lifted off in Mission: climb before the first item unless a takeoff
    speed: float = 5.0
    climb: float = 1.0
    descent: float = 1.0


class Autopilot:
    """One helicopter's flight software, stepped by sensor frames in simulated time."""

    def __init__(self, vehicle: Vehicle | None = None, est_config: EstimatorConfig | None = None) -> None:
        self.vehicle = vehicle or load_vehicle()
        self.params = ParamTable(C.derive_gains(self.vehicle))
        self.ctl = C.Controller(self.vehicle, self.params)
        cfg = est_config or EstimatorConfig(g=self.vehicle["g"])
        self.est = Estimator(cfg)
        self.col_hover = float(self.ctl.trim.tab_u[0, 4])
        self.mode = Mode.HOLD
        self.phase = Phase.DISARMED
        self.armed = False
        self.t = 0.0
        self.t_us = 0
        self.t_phase = 0.0
        self.home: np.ndarray | None = None  # NED of the take-off point
        # queues the links drain; bounded, so a run without a GCS link or a log cannot grow them
        self.events: deque[Event] = deque(maxlen=10000)
        self.status: deque[tuple[int, str]] = deque(maxlen=100)  # (MAV_SEVERITY, text) for STATUSTEXT
        self.reached: deque[int] = deque(maxlen=1000)
        self.mission = MissionState()
        self.offboard = Offboard()
        self.controls = np.zeros(5)
        self._hold_point = np.zeros(3)
        self._hold_yaw = 0.0
        self._track: M.Track | None = None  # takeoff / RTL track
        self._rtl_stage = ""
        self._land_timer = 0.0
        self._touch_t = -1.0
        self._takeoff_alt = 0.0
        self.ref_pos = np.zeros(3)
        self.ref_vel = np.zeros(3)
        self.frames = 0
        # simulated time [s] of the last sample of each sensor (GPS: of the last 3D fix), for health
        self.sensor_t = {"imu": -1e9, "mag": -1e9, "baro": -1e9, "gps": -1e9}
        # "", "gcs" (link lost: Hold, then RTL), "gps" (no fix: level, descend), "ekf" (the estimate
        # diverged: Land without horizontal position control)
        self.failsafe = ""
        self._failsafe_t = 0.0
        # GPS innovation monitor: the simulated time of the first of an unbroken run of fixes each of
        # which had a component rejected by the estimator's gate (None: the last fix passed)
        self._gps_rej_since: float | None = None
        self._gps_rej_seen = 0
        self.gcs_lost = False
        self._warm_up()

    def _warm_up(self) -> None:
        """Run every compiled kernel once on scratch copies, so the first sensor frame is answered at
        once (loading the compiled code takes tens of milliseconds)."""
        est = Estimator(self.est.cfg)
        ctl = C.Controller(self.vehicle, self.params)
        z3 = np.zeros(3)
        est.imu(0.0, z3, np.array([0.0, 0.0, -9.8]))
        est.gps(0.0, z3, z3)
        est.mag(np.array([0.4, 0.0, -0.1]))
        est.baro(0.0)
        est.imu(1.2, z3, np.array([0.0, 0.0, -9.8]))
        est.gps(1.2, z3, z3)
        est.imu(1.204, z3, np.array([0.0, 0.0, -9.8]))
        est.mag(np.array([0.4, 0.0, -0.1]))
        est.baro(0.0)
        est.gps(1.2, z3, z3)
        ctl.step(0.004)
        ctl.step_from_state(est.x, z3, 0.004, np.zeros(5))

    # ------------------------------------------------------------------------------------------------
    # sensor input
    # ------------------------------------------------------------------------------------------------
    def gps(self, t_valid_us: int, lat: float, lon: float, alt: float, vel_ned: np.ndarray, fix: int) -> None:
        """A GPS fix (lat/lon [deg], alt [m MSL], velocity NED [m/s]) valid at ``t_valid_us``."""
        if fix < 3:
            return
        self.sensor_t["gps"] = self.t
        if self.est.origin is None:
            self.est.origin = (lat, lon, alt)
        ned = np.array(geodetic_to_ned(lat, lon, alt, *self.est.origin))
        self.est.gps(t_valid_us * 1e-6, ned, np.asarray(vel_ned, dtype=float))
        self._watch_gps_innovations()

    def _watch_gps_innovations(self) -> None:
        """After each fused fix: extend or end the run of fixes the estimator's gate rejected."""
        est = self.est
        if not est.initialised:
            return
        rejected = est.rejected["gps"]
        if rejected > self._gps_rej_seen:  # a component of this fix failed the gate
            if self._gps_rej_since is None:
                self._gps_rej_since = self.t
        else:
            self._gps_rej_since = None
        self._gps_rej_seen = rejected

    def divergence(self) -> str:
        """Why the navigation estimate can no longer be trusted, or "" while it can.

        From the estimator's own health signals: the GPS innovations failing the gate on every fix
        for ``HELI_EKF_REJ_T`` while the receiver reports a 3D fix (the estimate and the measurement
        disagree and the filter refuses the measurement), or the horizontal position or velocity
        standard deviation beyond ``COM_POS_FS_EPH`` / ``COM_VEL_FS_EVH`` (the covariance says it).
        """
        est = self.est
        if not est.initialised:
            return ""
        P = self.params
        since = self._gps_rej_since
        fix = self.t - self.sensor_t["gps"] <= P["COM_POS_FS_DELAY"]
        if fix and since is not None and self.t - since > P["HELI_EKF_REJ_T"]:
            return f"GPS rejected {self.t - since:.1f} s"
        sd_n, sd_e, sd_vn, sd_ve = est.horizontal_std()
        eph = math.hypot(sd_n, sd_e)
        if eph > P["COM_POS_FS_EPH"]:
            return f"eph {eph:.1f} m"
        evh = math.hypot(sd_vn, sd_ve)
        if evh > P["COM_VEL_FS_EVH"]:
            return f"evh {evh:.1f} m/s"
        return ""

    def sensor_frame(
        self, t_us: int, accel: np.ndarray, gyro: np.ndarray, mag: np.ndarray | None, baro_alt: float | None
    ) -> np.ndarray:
        """One HIL_SENSOR frame: estimate, decide, control. Returns controls[0..4] (4: rotor run)."""
        dt = (t_us - self.t_us) * 1e-6 if self.frames else 0.004
        self.t_us = t_us
        self.t = t_us * 1e-6
        self.frames += 1
        est = self.est
        est.imu(self.t, gyro, accel)
        self.sensor_t["imu"] = self.t
        if baro_alt is not None:
            est.baro(baro_alt)
            self.sensor_t["baro"] = self.t
        if mag is not None:
            est.mag(mag)
            self.sensor_t["mag"] = self.t
        self._gyro = gyro
        self._decide(dt)
        return self.controls

    # ------------------------------------------------------------------------------------------------
    # state reported to the GCS
    # ------------------------------------------------------------------------------------------------
    @property
    def landed_state(self) -> Landed:
        if self.phase in (Phase.DISARMED, Phase.SPOOLUP, Phase.GROUND, Phase.TOUCHDOWN):
            return Landed.ON_GROUND
        if self.phase == Phase.LIFTOFF or (self.mode == Mode.TAKEOFF and self.phase == Phase.FLYING):
            return Landed.TAKEOFF
        if self._landing():
            return Landed.LANDING
        return Landed.IN_AIR

    def stage_code(self) -> int:
        """What the vehicle is doing, for the log: 0 other, 1 tracking, 2 holding a point, 3 landing."""
        if self.phase != Phase.FLYING:
            return 0
        if self._landing():
            return 3
        if self.mode == Mode.HOLD or (self.mode == Mode.MISSION and self.mission.stage in ("hold", "done")):
            return 2
        return 1

    def height(self) -> float:
        """Height above the take-off point [m] (estimated)."""
        if self.home is None:  # before the first arming, home is where the vehicle stands
            return 0.0
        return float(self.home[2] - self.est.pos[2])

    def geodetic(self) -> tuple[float, float, float]:
        """Estimated (lat, lon [deg], alt [m MSL])."""
        if self.est.origin is None:
            return 0.0, 0.0, 0.0
        p = self.est.pos
        return ned_to_geodetic(float(p[0]), float(p[1]), float(p[2]), *self.est.origin)

    def home_geodetic(self) -> tuple[float, float, float] | None:
        if self.est.origin is None:
            return None
        h = self.home if self.home is not None else self.est.pos
        return ned_to_geodetic(float(h[0]), float(h[1]), float(h[2]), *self.est.origin)

    # ------------------------------------------------------------------------------------------------
    # commands (COMMAND_LONG / COMMAND_INT handlers call these); each returns (MAV_RESULT, reason)
    # ------------------------------------------------------------------------------------------------
    def prearm(self) -> str:
        """Empty when arming is allowed, else the first failing check."""
        ok, why = self.est.converged()
        if not ok:
            return why
        if self.est.std()[6] > self.params["COM_ARM_EKF_POS"]:
            return "position estimate too uncertain"
        why = self.divergence()
        if why:
            return f"estimate diverged ({why})"
        phi, theta, _ = self.est.euler()
        if max(abs(phi), abs(theta)) > math.radians(15):
            return "vehicle not level"
        return ""

    def arm(self, force: bool = False) -> tuple[int, str]:
        if self.armed:
            return ACCEPTED, ""
        why = "" if force else self.prearm()
        if why:
            self._say(4, f"Arming denied: {why}")
            return DENIED, why
        self.armed = True
        self.home = self.est.pos.copy()
        self._hold_point = self.est.pos.copy()
        self._hold_yaw = self.est.euler()[2]
        self._set_phase(Phase.SPOOLUP)
        self._event("armed")
        self._say(6, "Armed: rotor run-up")
        return ACCEPTED, ""

    def disarm(self, force: bool = False) -> tuple[int, str]:
        if not self.armed:
            return ACCEPTED, ""
        if self.phase in (Phase.LIFTOFF, Phase.FLYING) and not force:
            self._say(4, "Disarming denied: not landed")
            return DENIED, "not landed"
        self._disarm("by command")
        return ACCEPTED, ""

    def _no_position(self) -> tuple[int, str] | None:
        """A refusal while the estimate has diverged: only the failsafe landing flies then."""
        if self.failsafe != "ekf":
            return None
        self._say(4, "Denied: navigation estimate diverged")
        return DENIED, "navigation estimate diverged"

    def set_mode(self, mode: Mode) -> tuple[int, str]:
        if mode == Mode.POSCTL:
            mode = Mode.HOLD
        if mode != Mode.LAND and (refusal := self._no_position()):
            return refusal
        if mode == Mode.MISSION and not self.mission.items:
            self._say(4, "Mission mode denied: no mission")
            return DENIED, "no mission"
        if mode == Mode.OFFBOARD and self.t - self.offboard.t > self.params["COM_OF_LOSS_T"]:
            self._say(4, "Offboard denied: no setpoint")
            return DENIED, "no offboard setpoint"
        # on the ground the mode is only selected (as in PX4): the flight starts after arming
        self._enter(mode)
        return ACCEPTED, ""

    def takeoff(self, alt_rel: float | None = None) -> tuple[int, str]:
        if refusal := self._no_position():
            return refusal
        if alt_rel is not None and math.isfinite(alt_rel) and alt_rel > 0:
            self._takeoff_alt = float(alt_rel)
        else:
            self._takeoff_alt = self.params["MIS_TAKEOFF_ALT"]
        if not self.armed:
            res = self.arm()
            if res[0] != ACCEPTED:
                return res
        self._enter(Mode.TAKEOFF)
        return ACCEPTED, ""

    def land(self) -> tuple[int, str]:
        if not self.armed:
            return DENIED, "not armed"
        self._enter(Mode.LAND)
        return ACCEPTED, ""

    def rtl(self) -> tuple[int, str]:
        if not self.armed or self.home is None:
            return DENIED, "not armed"
        if refusal := self._no_position():
            return refusal
        self._enter(Mode.RTL)
        return ACCEPTED, ""

    def mission_start(self, first: int = 0) -> tuple[int, str]:
        if not self.mission.items:
            return DENIED, "no mission"
        if not 0 <= first < len(self.mission.items):
            return DENIED, "first item out of range"
        if refusal := self._no_position():
            return refusal
        self.mission.current = first
        self.mission.stage = "idle"
        self.mission.leg = None
        if not self.armed:
            res = self.arm()
            if res[0] != ACCEPTED:
                return res
        self._enter(Mode.MISSION)
        return ACCEPTED, ""

    def mission_set_current(self, seq: int) -> tuple[int, str]:
        """Make item ``seq`` the next to fly (MISSION_SET_CURRENT, DO_SET_MISSION_CURRENT)."""
        if not 0 <= seq < len(self.mission.items):
            return DENIED, "item out of range"
        self.mission.current = seq
        self.mission.leg = None
        self.mission.stage = "idle"
        return ACCEPTED, ""

    def change_speed(self, speed: float) -> tuple[int, str]:
        """DO_CHANGE_SPEED: the horizontal speed of missions and returns [m/s]."""
        if not math.isfinite(speed) or speed < 0:
            return ACCEPTED, ""  # -1 or NaN: unchanged
        if speed == 0 or speed > self.params["MPC_XY_VEL_MAX"]:
            return DENIED, f"speed {speed:g} m/s out of range"
        self.mission.speed = float(speed)
        return ACCEPTED, ""

    def reposition(self, ned: np.ndarray, yaw: float | None) -> tuple[int, str]:
        """DO_REPOSITION: hold at ``ned`` (NED of the origin) [m], heading ``yaw`` [rad] when given."""
        if not self.armed or self.phase != Phase.FLYING:
            return DENIED, "not flying"
        if refusal := self._no_position():
            return refusal
        if not np.all(np.isfinite(ned)) or float(self.home[2] - ned[2]) < 1.0:
            return DENIED, "position out of range"
        if float(np.hypot(*(ned[:2] - self.est.pos[:2]))) > 2000.0:
            return DENIED, "position too far"
        self._enter(Mode.HOLD)
        self._hold_point = np.asarray(ned, dtype=float).copy()
        if yaw is not None and math.isfinite(yaw):
            self._hold_yaw = float(yaw)
        return ACCEPTED, ""

    def sim_link(self, lost: bool) -> None:
        """The SITL link closed (``lost``) or is back: the vehicle is frozen meanwhile, so the
        autopilot only waits and resumes where it was (its clock is the SITL's)."""
        self._say(4, "SITL link lost: waiting" if lost else "SITL link back: resuming")
        self._event("sim_link", "lost" if lost else "back")

    def gcs_link(self, lost: bool) -> None:
        """The GCS link says a ground station stopped (``lost``) or resumed sending heartbeats."""
        if lost == self.gcs_lost:
            return
        self.gcs_lost = lost
        if not lost:
            self._say(6, "GCS link regained")
            if self.failsafe == "gcs":
                self.failsafe = ""
            return
        if self.armed and self.phase == Phase.FLYING and self.mode not in (Mode.RTL, Mode.LAND):
            self.failsafe = "gcs"
            self._failsafe_t = self.t
            self._say(3, "Failsafe: GCS link lost, Hold")
            self._event("failsafe", "gcs")
            self._enter(Mode.HOLD)
        else:
            self._say(4, "GCS link lost")

    def _check_failsafes(self) -> None:
        """Per frame in flight: the GCS link-loss RTL timer, the GPS-loss descent and the landing on
        a diverged estimate."""
        P = self.params
        if self.failsafe == "gcs" and self.t - self._failsafe_t >= P["HELI_DLL_RTL_T"]:
            self.failsafe = ""
            self._say(3, "Failsafe: GCS link still lost, RTL")
            self._enter(Mode.RTL)
        gps_lost = self.t - self.sensor_t["gps"] > P["COM_POS_FS_DELAY"]
        if gps_lost and self.failsafe not in ("gps", "ekf") and self.phase == Phase.FLYING:
            self.failsafe = "gps"
            self._failsafe_t = self.t
            self._hold_yaw = self.est.euler()[2]
            self._say(2, "Failsafe: GPS lost, level and descend")
            self._event("failsafe", "gps")
        elif self.failsafe == "gps" and not gps_lost:
            self.failsafe = ""
            self._say(4, "GPS regained: Hold")
            self._enter(Mode.HOLD)
            if self.mode == Mode.HOLD:  # already in Hold: hold where the fix is now
                self._hold_point = self.est.pos.copy()
        if self.failsafe not in ("gps", "ekf"):
            why = self.divergence()
            if why:
                self.failsafe = "ekf"
                self._failsafe_t = self.t
                self._say(2, f"Failsafe: EKF diverged, land ({why})")
                self._event("failsafe", "ekf")
                self._enter(Mode.LAND)
                self._hold_yaw = self.est.euler()[2]

    def set_mission(self, items: list[M.Item]) -> None:
        """Replace the mission (already checked item by item)."""
        for it in items:
            M.check_item(it)
        self.mission = MissionState(items=list(items), speed=self.params["MPC_XY_CRUISE"])
        if self.mode == Mode.MISSION:
            self._enter(Mode.HOLD)

    def offboard_setpoint(self, pos: np.ndarray | None, vel: np.ndarray | None, yaw: float | None) -> None:
        """An offboard setpoint (NED); ``yaw`` None keeps the heading (the last one set, else the present)."""
        if yaw is None:
            yaw = self.offboard.yaw if self.offboard.yaw is not None else self.est.euler()[2]
        self.offboard = Offboard(pos=pos, vel=vel, yaw=yaw, t=self.t)

    # ------------------------------------------------------------------------------------------------
    # decisions
    # ------------------------------------------------------------------------------------------------
    def _say(self, severity: int, text: str) -> None:
        self.status.append((severity, text[:50]))

    def _event(self, name: str, detail: str = "") -> None:
        self.events.append(Event(self.t, name, detail))

    def _set_phase(self, phase: Phase) -> None:
        self.phase = phase
        self.t_phase = self.t

    def _disarm(self, why: str) -> None:
        self.armed = False
        self.failsafe = ""
        self._set_phase(Phase.DISARMED)
        self.ctl.reset()
        self._event("disarmed", why)
        self._say(6, f"Disarmed ({why})")

    def _enter(self, mode: Mode) -> None:
        if mode == self.mode and mode != Mode.MISSION:
            return
        resumed = mode == Mode.MISSION and self.mode != Mode.MISSION
        self.mode = mode
        p = self.est.pos.copy()
        v = self.est.vel
        if mode == Mode.HOLD:
            # stop: the hold point is where a braking vehicle comes to rest
            a = self.params["MPC_ACC_HOR"]
            self._hold_point = p.copy()
            self._hold_point[:2] += v[:2] * np.hypot(v[0], v[1]) / (2 * a)
            if self.phase in (Phase.DISARMED, Phase.SPOOLUP, Phase.GROUND):
                self._hold_point = p.copy()
            self._hold_yaw = self.est.euler()[2]
        elif mode == Mode.TAKEOFF:
            self._track = None
        elif mode == Mode.RTL:
            self._rtl_stage = "climb"
            self._track = None
        elif mode == Mode.LAND:
            self._hold_point = p.copy()
            self._hold_yaw = self.est.euler()[2]
        elif resumed and self.mission.stage in ("takeoff", "nav", "hold"):
            # resumed after another mode (a pause in Hold): the current item again, from here
            self.mission.leg = None
            self.mission.stage = "idle"
        self._event("mode", mode_name(mode))
        self._say(6, f"Mode {mode_name(mode)}")

    def _landing(self) -> bool:
        if self.mode == Mode.LAND or self.failsafe in ("gps", "ekf"):
            return True
        if self.mode == Mode.RTL and self._rtl_stage == "land":
            return True
        if self.mode == Mode.MISSION and self.mission.stage == "rtl" and self._rtl_stage == "land":
            return True
        return self.mode == Mode.MISSION and self.mission.stage == "land"

    def _wants_flight(self) -> bool:
        if self.mode in (Mode.TAKEOFF, Mode.OFFBOARD):
            return True
        return self.mode == Mode.MISSION and self.mission.stage != "done"

    def _decide(self, dt: float) -> None:
        est = self.est
        c = self.controls
        if self.phase == Phase.DISARMED:
            c[:] = (0.0, 0.0, self.ctl.col0, 0.0, 0.0)
            return
        t_in = self.t - self.t_phase
        if self.phase == Phase.SPOOLUP:
            c[:] = (0.0, 0.0, self.ctl.col0, 0.0, 1.0)
            if t_in >= self.params["COM_SPOOLUP_TIME"]:
                self._set_phase(Phase.GROUND)
                self._event("rotor_ready")
            return
        if self.phase == Phase.GROUND:
            c[:] = (0.0, 0.0, self.ctl.col0, 0.0, 1.0)
            if self._wants_flight():
                self.ctl.reset()
                self._hold_point = est.pos.copy()
                self._hold_yaw = est.euler()[2]
                self._set_phase(Phase.LIFTOFF)
                self._liftoff_vd = 0.0
                self._event("liftoff_start")
                if self.mode == Mode.MISSION:
                    self.mission.need_takeoff = True
            elif t_in > 10.0:
                self._disarm("no takeoff")
            return
        if self.phase == Phase.TOUCHDOWN:
            # lower the collective to zero thrust, then disarm
            f = min(1.0, t_in / 1.0)
            c[0] = c[1] = c[3] = 0.0
            c[2] = c[2] + (self.ctl.col0 - c[2]) * f
            c[4] = 1.0
            if t_in >= self.params["COM_DISARM_LAND"]:
                self._disarm("landed")
                if self.mode == Mode.MISSION:
                    self.mission.stage = "done"
            return
        # LIFTOFF and FLYING: the cascade runs
        sp = self.ctl.sp
        sp[C.SP_INTEGRATE] = 2.0 if self.phase == Phase.FLYING else 1.0
        if self.phase == Phase.FLYING:
            self._check_failsafes()
        self._setpoint(dt)
        if self.phase == Phase.LIFTOFF and self.height() > 0.4:
            self._set_phase(Phase.FLYING)
            self._event("takeoff")
        self.ctl.step_from_state(est.x, self._gyro, dt, c)
        if self._landing() and self.phase == Phase.FLYING:
            self._detect_touchdown(dt)

    def _detect_touchdown(self, dt: float) -> None:
        """Ground contact: descent commanded, no descent measured, thrust well below hover for 0.5 s."""
        vd = float(self.est.vel[2])
        col0 = self.ctl.col0
        thrust_frac = (col0 - self.controls[2]) / (col0 - self.col_hover)
        if self.ctl.diag[2] > 0.2 and abs(vd) < 0.15 and thrust_frac < 0.8:
            self._land_timer += dt
        else:
            self._land_timer = 0.0
        if self._land_timer > 0.5:
            self._land_timer = 0.0
            self._set_phase(Phase.TOUCHDOWN)
            self._event("touchdown")
            self._say(6, "Landing detected")

    # ------------------------------------------------------------------------------------------------
    # setpoints per mode
    # ------------------------------------------------------------------------------------------------
    def _put(
        self, pos: np.ndarray, vel: np.ndarray, yaw: float, pos_xy: bool = True, pos_z: bool = True,
        acc: np.ndarray | None = None, track: M.Track | None = None,
    ) -> None:  # fmt: skip
        sp = self.ctl.sp
        sp[C.SP_ALONG] = 1.0
        if track is not None and track.cruising:
            sp[C.SP_UN], sp[C.SP_UE] = track.unit[0], track.unit[1]
            sp[C.SP_ALONG] = ALONG_CRUISE
        if acc is None:
            sp[C.SP_AN] = sp[C.SP_AE] = 0.0
        else:
            sp[C.SP_AN], sp[C.SP_AE] = acc[0], acc[1]
        sp[0:3] = pos
        sp[3:6] = vel
        sp[C.SP_PSI] = yaw
        sp[C.SP_POS_XY] = 1.0 if pos_xy else 0.0
        sp[C.SP_POS_Z] = 1.0 if pos_z else 0.0
        self.ref_pos[:] = pos
        self.ref_vel[:] = vel

    def _new_track(self, a: np.ndarray, b: np.ndarray, speed: float, v_up: float | None = None) -> M.Track:
        P = self.params
        return M.Track(
            a=a.copy(), b=b.copy(), speed=speed, accel=P["MPC_ACC_HOR"],
            v_up=v_up if v_up is not None else P["MPC_Z_VEL_MAX_UP"], v_dn=P["MPC_Z_VEL_MAX_DN"],
        )  # fmt: skip

    def _land_setpoint(self, dt: float) -> None:
        """Descend over the hold point: fast above MPC_LAND_ALT1, then at MPC_LAND_SPEED."""
        P = self.params
        vd = P["MPC_Z_VEL_MAX_DN"] if self.height() > P["MPC_LAND_ALT1"] else P["MPC_LAND_SPEED"]
        self._put(self._hold_point, np.array([0.0, 0.0, vd]), self._hold_yaw, pos_z=False)

    def _setpoint(self, dt: float) -> None:
        mode = self.mode
        if self.failsafe in ("gps", "ekf") and self.phase == Phase.FLYING:
            # no trusted horizontal position: no position control; zero horizontal velocity on the
            # estimate's velocity (level attitude; GPS velocity is gated apart from the position, and
            # without a fix it is inertial), descent on the vertical estimate (barometer-aided),
            # whatever the mode; touchdown then disarms. GPS loss descends slowly all the way, a
            # diverged estimate as Land does (MPC_Z_VEL_MAX_DN above MPC_LAND_ALT1)
            P = self.params
            fast = self.failsafe == "ekf" and self.height() > P["MPC_LAND_ALT1"]
            v = np.array([0.0, 0.0, P["MPC_Z_VEL_MAX_DN"] if fast else P["MPC_LAND_SPEED"]])
            self._put(self.est.pos, v, self._hold_yaw, pos_xy=False, pos_z=False)
            return
        if self.phase == Phase.LIFTOFF:
            # climb-rate ramp in ground contact: the vertical loop lifts the vehicle off
            a_up = self.params["MPC_ACC_UP_MAX"]
            self._liftoff_vd = max(-self.params["MPC_TKO_SPEED"], self._liftoff_vd - a_up * dt)
            self._put(self._hold_point, np.array([0.0, 0.0, self._liftoff_vd]), self._hold_yaw, pos_z=False)
            return
        if mode == Mode.HOLD:
            self._put(self._hold_point, np.zeros(3), self._hold_yaw)
        elif mode == Mode.TAKEOFF:
            self._takeoff_setpoint(dt, self._takeoff_alt or self.params["MIS_TAKEOFF_ALT"], done=Mode.HOLD)
        elif mode == Mode.LAND:
            self._land_setpoint(dt)
        elif mode == Mode.RTL:
            self._rtl_setpoint(dt)
        elif mode == Mode.OFFBOARD:
            self._offboard_setpoint()
        elif mode == Mode.MISSION:
            self._mission_setpoint(dt)

    def _takeoff_setpoint(self, dt: float, alt: float, done: Mode | None) -> bool:
        """Climb to ``alt`` above home over the lift-off point; True when there."""
        if self._track is None:
            b = self._hold_point.copy()
            b[2] = self.home[2] - alt
            a = self.est.pos.copy()
            a[:2] = b[:2]
            self._track = self._new_track(a, b, 10.0, v_up=self.params["MPC_TKO_SPEED"])
        pos, vel = self._track.step(dt)
        self._put(pos, vel, self._hold_yaw)
        if self._track.done and abs(self.height() - alt) < 0.5:
            target = self._track.b.copy()
            self._track = None
            if done is not None:
                self._event("takeoff_done")
                self._enter(done)
                self._hold_point[2] = target[2]  # hold at the takeoff altitude, as PX4 does
            return True
        return False

    def _rtl_setpoint(self, dt: float) -> None:
        P = self.params
        home = self.home
        if self._rtl_stage == "climb":
            alt = max(P["RTL_RETURN_ALT"], self.height())
            if self._track is None:
                a = self.est.pos.copy()
                b = a.copy()
                b[2] = home[2] - alt
                self._track = self._new_track(a, b, 10.0)
            pos, vel = self._track.step(dt)
            self._put(pos, vel, self._hold_yaw)
            if self._track.done:
                self._rtl_stage = "return"
                self._track = None
        elif self._rtl_stage == "return":
            if self._track is None:
                a = self.ref_pos.copy()
                b = home.copy()
                b[2] = a[2]
                self._track = self._new_track(a, b, P["MPC_XY_CRUISE"])
                d = b - a
                if math.hypot(d[0], d[1]) > 2.0:
                    self._hold_yaw = math.atan2(d[1], d[0])
            pos, vel = self._track.step(dt)
            self._put(pos, vel, self._hold_yaw, acc=self._track.accel_ned(), track=self._track)
            e = self.est.pos - self._track.b
            if self._track.done and math.hypot(e[0], e[1]) < P["NAV_ACC_RAD"]:
                self._rtl_stage = "land"
                self._hold_point = self._track.b.copy()
                self._track = None
                self._event("rtl_home")
        else:
            self._land_setpoint(dt)

    def _offboard_setpoint(self) -> None:
        ob = self.offboard
        if self.t - ob.t > self.params["COM_OF_LOSS_T"]:
            self._say(4, "Offboard setpoint lost: Hold")
            self._enter(Mode.HOLD)
            self._put(self._hold_point, np.zeros(3), self._hold_yaw)
            return
        yaw = ob.yaw if ob.yaw is not None else self._hold_yaw
        if ob.pos is not None:
            self._put(ob.pos, ob.vel if ob.vel is not None else np.zeros(3), yaw)
        else:
            # velocity control: the reference integrates the velocity setpoint, position loop off
            self._put(self.est.pos, ob.vel, yaw, pos_xy=False, pos_z=False)

    # ------------------------------------------------------------------------------------------------
    # mission executor
    # ------------------------------------------------------------------------------------------------
    def item_ned(self, item: M.Item) -> np.ndarray:
        """NED [m] of a mission item's position (lat = lon = 0: the current horizontal position)."""
        lat0, lon0, alt0 = self.est.origin
        home_amsl = alt0 - (self.home[2] if self.home is not None else self.est.pos[2])
        alt_amsl = item.alt + home_amsl if item.frame in M.FRAMES_REL else item.alt
        if item.lat == 0.0 and item.lon == 0.0:
            p = self.ref_pos.copy()
            p[2] = alt0 - alt_amsl
            return p
        return np.array(geodetic_to_ned(item.lat, item.lon, alt_amsl, lat0, lon0, alt0))

    def _mission_setpoint(self, dt: float) -> None:
        ms = self.mission
        P = self.params
        while ms.stage in ("idle", "next"):
            if ms.current >= len(ms.items):
                ms.stage = "done"
                self._event("mission_done")
                self._say(6, "Mission finished: Hold")
                self._enter(Mode.HOLD)
                self._put(self._hold_point, np.zeros(3), self._hold_yaw)
                return
            it = ms.items[ms.current]
            if it.command in M.PAYLOAD:  # no camera, gimbal or servo on board: passed over
                self._item_reached(it.seq)
                continue
            if it.command == M.DO_CHANGE_SPEED:
                kind, v = int(it.params[0]), it.params[1]
                if math.isfinite(v) and v > 0:
                    if kind in (0, 1):
                        ms.speed = min(v, P["MPC_XY_VEL_MAX"])
                    elif kind == 2:
                        ms.climb = v
                    elif kind == 3:
                        ms.descent = v
                self._item_reached(it.seq)
                continue
            self._start_item(it)
        if ms.stage == "land":
            self._land_setpoint(dt)
            return
        if ms.stage == "rtl":
            self._rtl_setpoint(dt)
            return
        if ms.stage == "done":
            self._put(self._hold_point, np.zeros(3), self._hold_yaw)
            return
        leg = ms.leg
        it = ms.items[ms.current]
        pos, vel = leg.track.step(dt)
        self._put(pos, vel, leg.yaw, acc=leg.track.accel_ned(), track=leg.track)
        if ms.stage in ("nav", "takeoff"):
            e = self.est.pos - leg.track.b
            if leg.track.done and math.hypot(e[0], e[1]) < leg.acc_rad and abs(e[2]) < max(leg.acc_rad, 0.7):
                if ms.stage == "takeoff":  # the mission takeoff is done: now the item itself
                    ms.need_takeoff = False
                    ms.stage = "idle"
                    return
                if it.command == M.NAV_LAND:
                    ms.stage = "land"
                    self._hold_point = leg.track.b.copy()
                    self._hold_yaw = leg.yaw
                    return
                ms.stage = "hold"
                leg.reached_t = self.t
        if ms.stage == "hold" and self.t - leg.reached_t >= leg.hold:
            self._item_reached(it.seq)

    def _item_reached(self, seq: int) -> None:
        self.reached.append(seq)
        self._event("item_reached", str(seq))
        self.mission.current += 1
        self.mission.stage = "next"

    def _start_item(self, it: M.Item) -> None:
        ms = self.mission
        P = self.params
        if ms.leg is not None:  # legs join: the next starts where the last one ended
            start = ms.leg.track.b.copy()
        else:  # the first leg starts over the hold point, at the present height
            start = self._hold_point.copy()
            start[2] = self.est.pos[2]
        yaw = ms.leg.yaw if ms.leg is not None else self._hold_yaw
        if it.command == M.NAV_RETURN_TO_LAUNCH:
            ms.stage = "rtl"
            self._rtl_stage = "climb"
            self._track = None
            self._event("item_start", str(it.seq))
            return
        if it.command == M.NAV_DELAY:
            target = start.copy()  # wait where the last item left the vehicle
        else:
            target = self.item_ned(it)
        if (
            ms.need_takeoff
            and ms.leg is None
            and it.command in (M.NAV_WAYPOINT, M.NAV_LOITER_TIME, M.NAV_DELAY)
        ):
            # lifted off into a mission without a takeoff item: climb vertically first (PX4's mission
            # takeoff) to the item's height, at least MIS_TAKEOFF_ALT
            top = start.copy()
            top[2] = min(target[2], self.home[2] - P["MIS_TAKEOFF_ALT"])
            track = self._new_track(start, top, 10.0, v_up=P["MPC_TKO_SPEED"])
            ms.leg = _Leg(seq=it.seq, track=track, yaw=yaw, acc_rad=0.5)
            ms.stage = "takeoff"
            self._event("mission_takeoff", str(it.seq))
            return
        if it.command == M.NAV_TAKEOFF:
            ms.need_takeoff = False
        hold, acc = 0.0, P["NAV_ACC_RAD"]
        speed, v_up = (
            ms.speed,
            min(ms.climb if ms.climb != 1.0 else P["MPC_Z_VEL_MAX_UP"], P["MPC_Z_VEL_MAX_UP"]),
        )
        if it.command == M.NAV_TAKEOFF:
            target[:2] = start[:2]
            v_up = P["MPC_TKO_SPEED"] if ms.climb == 1.0 else ms.climb
            acc = 0.5
        elif it.command == M.NAV_WAYPOINT:
            hold = max(0.0, it.params[0])
            acc = it.params[1] if it.params[1] > 0 else acc
        elif it.command in (M.NAV_LOITER_TIME, M.NAV_DELAY):
            hold = max(0.0, it.params[0])
        elif it.command == M.NAV_LAND:
            target[2] = start[2]
        d = target - start
        if it.command == M.NAV_WAYPOINT and math.isfinite(it.params[3]):
            yaw = math.radians(it.params[3])
        elif math.hypot(d[0], d[1]) > 2.0:
            yaw = math.atan2(d[1], d[0])
        track = self._new_track(start, target, speed, v_up=v_up)
        ms.leg = _Leg(seq=it.seq, track=track, yaw=yaw, hold=hold, acc_rad=acc)
        ms.stage = "nav"
        self._event("item_start", str(it.seq))
