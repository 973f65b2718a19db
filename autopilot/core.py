"""The autopilot without its links: sensors in, servo commands out, one call per sensor frame.

:class:`Autopilot` owns the estimator, the controller, the vehicle phase (PX4's takeoff state machine
for a helicopter: rotor run-up, lift-off, flight, touchdown), the failsafes and the command entry
points; each flight mode is an object of ``autopilot.modes`` that the autopilot enters, asks for a
setpoint every frame in flight and exits. Its clock is the ``time_usec`` of the sensor frames it is
given; it never reads the wall clock. The GCS and SITL links (``autopilot.gcs``, ``sim_link.py``) call
the command methods and :meth:`Autopilot.sensor_frame`; they hold no flight logic.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from enum import Enum

import numpy as np

from autopilot import control as C
from autopilot import geofence as F
from autopilot import mission as M
from autopilot.estimator import Estimator, EstimatorConfig
from autopilot.modes import ON_GROUND, REGISTRY, FlightMode, Landed, Mode, Phase
from autopilot.modes.mission import MissionStage, MissionState
from autopilot.modes.offboard import Setpoint
from autopilot.params import ParamTable
from heli_sitl.model.frames import geodetic_to_ned, ned_to_geodetic
from heli_sitl.model.params import Vehicle, load_vehicle
from heli_sitl.sim.geomag import FLIGHT_DATE, wmm_field

# MAV_RESULT
ACCEPTED, TEMPORARILY_REJECTED, DENIED, UNSUPPORTED, FAILED = 0, 1, 2, 3, 4
FORCE_MAGIC = 21196  # MAV_CMD_COMPONENT_ARM_DISARM param2: force
ALONG_CRUISE = 0.2  # weight of the along-track position error at cruise speed
FENCE_CHECK_FRAMES = 25  # the geofence is checked every 25 frames (0.1 s at 250 Hz)
DIVERGENCE_CHECK_FRAMES = 5  # the estimate's divergence every 5 frames (20 ms; it builds up over seconds)
GPOS_HYSTERESIS_S = 1.0  # [s] a valid global position stays valid through a shorter lapse
GROUND_WAIT_S = 10.0  # armed with the rotor at speed and nothing to fly: disarm (PX4 COM_DISARM_PRFLT)
# where a commanded or planned position may be (LAND excepted): height above home [m] within
# TARGET_HEIGHT_MIN..TARGET_HEIGHT_MAX, horizontally within TARGET_DIST_MAX [m] of home (mission items)
# or of the vehicle (DO_REPOSITION, DO_ORBIT); an uploaded geofence and GF_MAX_* bound them further
TARGET_HEIGHT_MIN = 1.0
TARGET_HEIGHT_MAX = 500.0
TARGET_DIST_MAX = 2000.0

Offboard = Setpoint  # the name the links used before the modes had their own modules


class Failsafe(Enum):
    NONE = ""
    GCS = "gcs"  # the GCS link lost: Hold, then RTL
    GPS = "gps"  # no fix: level, descend
    EKF = "ekf"  # the estimate diverged: Land without horizontal position control


@dataclass
class Event:
    t: float
    name: str
    detail: str = ""


@dataclass
class Target:
    """The last FOLLOW_TARGET position and velocity (NED about the estimator's origin)."""

    pos: np.ndarray
    vel: np.ndarray
    t: float


class Autopilot:
    """One helicopter's flight software, stepped by sensor frames in simulated time."""

    def __init__(self, vehicle: Vehicle | None = None, est_config: EstimatorConfig | None = None) -> None:
        self.vehicle = vehicle or load_vehicle()
        # the gains of the attitude cascade can be set only to values that keep it stable on the model
        Ar, Br = C.hover_attitude_block(self.vehicle)
        self.params = ParamTable(
            C.derive_gains(self.vehicle), check=lambda v: C.attitude_loop_unstable(Ar, Br, v),
            checked=C.ATTITUDE_GAINS,
        )  # fmt: skip
        self.ctl = C.Controller(self.vehicle, self.params)
        cfg = est_config or EstimatorConfig(g=self.vehicle["g"])
        self.est = Estimator(cfg)
        self.col_hover = float(self.ctl.trim.tab_u[0, 4])
        self.zero3 = np.zeros(3)  # a zero vector the setpoints share (never written)
        self.modes: dict[Mode, FlightMode] = {Mode(word): cls(self) for word, cls in REGISTRY.items()}
        self.mode = Mode.HOLD
        self.flight = self.modes[Mode.HOLD]
        self.phase = Phase.DISARMED
        self.armed = False
        self.t = 0.0
        self.t_us = 0
        self.t_phase = 0.0
        self.home: np.ndarray | None = None  # NED of home: the first valid global position, then arming
        # queues the links drain; bounded, so a run without a GCS link or a log cannot grow them
        self.events: deque[Event] = deque(maxlen=10000)
        self.status: deque[tuple[int, str]] = deque(maxlen=100)  # (MAV_SEVERITY, text) for STATUSTEXT
        self.reached: deque[int] = deque(maxlen=1000)
        self.mission = MissionState()
        self.fence = F.Fence()
        self.rally: list[M.Item] = []
        self.offboard = Setpoint()
        self.sticks: tuple[float, float, float, float, float] | None = None  # x, y, z, r, t (MANUAL_CONTROL)
        self.target: Target | None = None  # follow target
        self.failed: set[str] = set()  # injected sensor failures: "gps", "mag", "baro"
        self.controls = np.zeros(5)
        self.hold_point = np.zeros(3)
        self.hold_yaw = 0.0
        self._land_timer = 0.0
        self._liftoff_vd = 0.0
        self.ref_pos = np.zeros(3)
        self.ref_vel = np.zeros(3)
        self.gyro = np.zeros(3)  # the last raw gyro sample [rad/s]
        self.accel = np.zeros(3)  # the last raw specific force [m/s^2]
        self.frames = 0
        # simulated time [s] of the last sample of each sensor (GPS: of the last 3D fix), for health
        self.sensor_t = {"imu": -1e9, "mag": -1e9, "baro": -1e9, "gps": -1e9}
        self.failsafe = Failsafe.NONE
        self._failsafe_t = 0.0
        self._fence_out = False
        self._gpos_valid = False
        self._gpos_bad_t: float | None = None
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
        if fix < 3 or "gps" in self.failed:
            return
        self.sensor_t["gps"] = self.t
        if self.est.origin is None:
            self.est.origin = (lat, lon, alt)
            # as PX4's EKF2 looks it up: the World Magnetic Model's declination at the first fix
            decl = wmm_field(lat, lon, alt, FLIGHT_DATE).declination_deg
            self.est.cfg.declination = math.radians(decl)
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
        t = self.t = t_us * 1e-6
        self.frames += 1
        est = self.est
        est.imu(t, gyro, accel)
        st = self.sensor_t
        st["imu"] = t
        if baro_alt is not None and "baro" not in self.failed:
            est.baro(baro_alt)
            st["baro"] = t
        if mag is not None and "mag" not in self.failed:
            est.mag(mag)
            st["mag"] = t
        self.gyro = gyro
        self.accel = accel
        if self.home is None and self.frames % 25 == 0 and self.global_position_valid():
            self.home = est.pos.copy()  # as PX4: home where the global position first became valid
            self.event("home_set")
            if not self.prearm():
                self.say(6, "Ready for takeoff!")  # as PX4 says it when the checks first pass
        self._decide(dt)
        return self.controls

    # ------------------------------------------------------------------------------------------------
    # state reported to the GCS
    # ------------------------------------------------------------------------------------------------
    @property
    def flying(self) -> bool:
        return self.armed and self.phase == Phase.FLYING

    @property
    def landed_state(self) -> Landed:
        """MAV_LANDED_STATE as PX4 reports it: on the ground until lift-off; TAKEOFF while climbing out
        (lift-off, a takeoff mode or a mission's takeoff), LANDING while descending to land."""
        if self.phase in ON_GROUND or self.phase == Phase.TOUCHDOWN:
            return Landed.ON_GROUND
        if self.phase == Phase.LIFTOFF or self.flight.taking_off():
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
        return 2 if self.flight.holding() else 1

    def height(self) -> float:
        """Height above the take-off point [m] (estimated)."""
        if self.home is None:  # before home is set, home is where the vehicle stands
            return 0.0
        return float(self.home[2] - self.est.pos[2])

    def geodetic(self) -> tuple[float, float, float]:
        """Estimated (lat, lon [deg], alt [m MSL])."""
        if self.est.origin is None:
            return 0.0, 0.0, 0.0
        p = self.est.pos
        return ned_to_geodetic(float(p[0]), float(p[1]), float(p[2]), *self.est.origin)

    def home_geodetic(self) -> tuple[float, float, float] | None:
        """Home (lat, lon, alt MSL), None until it is set (the first valid global position)."""
        if self.est.origin is None or self.home is None:
            return None
        h = self.home
        return ned_to_geodetic(float(h[0]), float(h[1]), float(h[2]), *self.est.origin)

    def to_ned(self, lat: float, lon: float, alt: float | None = None) -> np.ndarray:
        """NED about the estimator's origin of a geodetic position (alt None: the origin's)."""
        lat0, lon0, alt0 = self.est.origin
        return np.array(geodetic_to_ned(lat, lon, alt0 if alt is None else alt, lat0, lon0, alt0))

    # ------------------------------------------------------------------------------------------------
    # health: one story for the SYS_STATUS bits, is_armable and arming
    # ------------------------------------------------------------------------------------------------
    def global_position_ok(self) -> str:
        """Empty while the estimator's global position is valid (as PX4: position known, settled, with
        GPS, within COM_ARM_EKF_POS, not diverged), else why not: the GPS health bit, home and pre-arm
        read it. Once valid it stays valid through a lapse shorter than GPOS_HYSTERESIS_S (one
        rejected fix), so the bits do not flicker."""
        why = self._global_position_check()
        if why.startswith("estimate diverged"):  # no grace for a diverged estimate
            self._gpos_valid = False
            return why
        if not why:
            self._gpos_valid, self._gpos_bad_t = True, None
            return ""
        if self._gpos_valid:
            if self._gpos_bad_t is None:
                self._gpos_bad_t = self.t
            if self.t - self._gpos_bad_t < GPOS_HYSTERESIS_S:
                return ""
            self._gpos_valid = False
        return why

    def _global_position_check(self) -> str:
        ok, why = self.est.converged()
        if not ok:
            return why
        if self.est.std()[6] > self.params["COM_ARM_EKF_POS"]:
            return "position estimate too uncertain"
        why = self.divergence()
        return f"estimate diverged ({why})" if why else ""

    def global_position_valid(self) -> bool:
        return self.global_position_ok() == ""

    def prearm(self) -> str:
        """Empty when arming is allowed, else the first failing check."""
        why = self.global_position_ok()
        if why:
            return why
        phi, theta, _ = self.est.euler()
        if max(abs(phi), abs(theta)) > math.radians(15):
            return "vehicle not level"
        return ""

    # ------------------------------------------------------------------------------------------------
    # commands (COMMAND_LONG / COMMAND_INT handlers call these); each returns (MAV_RESULT, reason)
    # ------------------------------------------------------------------------------------------------
    def arm(self, force: bool = False) -> tuple[int, str]:
        if self.armed:
            return ACCEPTED, ""
        why = "" if force else self.prearm()
        if why:
            self.say(4, f"Arming denied: {why}")
            return DENIED, why
        self.armed = True
        self.home = self.est.pos.copy()
        self.hold_point = self.est.pos.copy()
        self.hold_yaw = self.est.euler()[2]
        self._set_phase(Phase.SPOOLUP)
        self.event("armed")
        self.say(6, "Armed: rotor run-up")
        return ACCEPTED, ""

    def disarm(self, force: bool = False) -> tuple[int, str]:
        if not self.armed:
            return ACCEPTED, ""
        if self.phase in (Phase.LIFTOFF, Phase.FLYING) and not force:
            self.say(4, "Disarming denied: not landed")
            return DENIED, "not landed"
        self._disarm("by command")
        return ACCEPTED, ""

    def _no_position(self) -> tuple[int, str] | None:
        """A refusal while the estimate has diverged: only the failsafe landing flies then."""
        if self.failsafe != Failsafe.EKF:
            return None
        self.say(4, "Denied: navigation estimate diverged")
        return DENIED, "navigation estimate diverged"

    def set_mode(self, mode: Mode) -> tuple[int, str]:
        """Select a mode (on the ground only selected, as in PX4: the flight starts after arming)."""
        m = self.modes[Mode(mode)]
        if m.needs_position and (refusal := self._no_position()):
            return refusal
        why = m.allowed()
        if why:
            self.say(4, f"{m.name.capitalize()} mode denied: {why}")
            return DENIED, why
        self.switch(mode)
        return ACCEPTED, ""

    def takeoff(self, alt_rel: float | None = None) -> tuple[int, str]:
        if refusal := self._no_position():
            return refusal
        tk = self.modes[Mode.TAKEOFF]
        if alt_rel is not None and math.isfinite(alt_rel) and alt_rel > 0:
            tk.alt = float(alt_rel)
        else:
            tk.alt = self.params["MIS_TAKEOFF_ALT"]
        if not self.armed:
            res = self.arm()
            if res[0] != ACCEPTED:
                return res
        self.switch(Mode.TAKEOFF)
        return ACCEPTED, ""

    def land(self) -> tuple[int, str]:
        if not self.armed:
            return DENIED, "not armed"
        self.switch(Mode.LAND)
        return ACCEPTED, ""

    def rtl(self) -> tuple[int, str]:
        if not self.armed or self.home is None:
            return DENIED, "not armed"
        if refusal := self._no_position():
            return refusal
        self.switch(Mode.RTL)
        return ACCEPTED, ""

    def mission_start(self, first: int = 0) -> tuple[int, str]:
        if not self.mission.items:
            return DENIED, "no mission"
        if not 0 <= first < len(self.mission.items):
            return DENIED, "first item out of range"
        if refusal := self._no_position():
            return refusal
        if (why := self.mission_infeasible(self.mission.items)[1] or self._mission_outside_fence()) != "":
            self.say(4, f"Mission denied: {why}")
            return DENIED, why
        self.mission.current = first
        self.mission.stage = MissionStage.IDLE
        self.mission.leg = None
        if not self.armed:
            res = self.arm()
            if res[0] != ACCEPTED:
                return res
        self.switch(Mode.MISSION)
        return ACCEPTED, ""

    def mission_set_current(self, seq: int) -> tuple[int, str]:
        """Make item ``seq`` the next to fly (MISSION_SET_CURRENT, DO_SET_MISSION_CURRENT)."""
        if not 0 <= seq < len(self.mission.items):
            return DENIED, "item out of range"
        self.mission.current = seq
        self.mission.leg = None
        self.mission.stage = MissionStage.IDLE
        return ACCEPTED, ""

    def change_speed(self, speed: float) -> tuple[int, str]:
        """DO_CHANGE_SPEED: the horizontal speed of missions, repositions and returns [m/s]."""
        if not math.isfinite(speed) or speed < 0:
            return ACCEPTED, ""  # -1 or NaN: unchanged
        if speed == 0 or speed > self.params["MPC_XY_VEL_MAX"]:
            return DENIED, f"speed {speed:g} m/s out of range"
        self.mission.speed = float(speed)
        return ACCEPTED, ""

    def _target_ok(self, ned: np.ndarray) -> str:
        """Why a commanded position cannot be flown to ("" when it can): TARGET_HEIGHT_MIN to
        TARGET_HEIGHT_MAX above home, within TARGET_DIST_MAX of the vehicle, inside the geofence."""
        home = self.home if self.home is not None else self.est.pos
        height = float(home[2] - ned[2])
        if not (np.all(np.isfinite(ned)) and TARGET_HEIGHT_MIN <= height <= TARGET_HEIGHT_MAX):
            return "position out of range"
        if not float(np.hypot(*(ned[:2] - self.est.pos[:2]))) <= TARGET_DIST_MAX:
            return "position too far"
        if not self.fence_ok(ned):
            return "position outside the geofence"
        return ""

    def mission_infeasible(self, items: list[M.Item]) -> tuple[int, str]:
        """(MAV_MISSION_RESULT, why) of the first item that cannot be flown from home, (0, "") when
        all can (as PX4's mission feasibility checks): every waypoint, loiter and takeoff height
        TARGET_HEIGHT_MIN to TARGET_HEIGHT_MAX above home, every positioned item within
        TARGET_DIST_MAX of home. Without a position yet nothing can be placed: (0, "") (the mission
        start checks again)."""
        if self.est.origin is None:
            return 0, ""
        home = self.home if self.home is not None else self.est.pos
        for it in items:
            if it.command not in (M.NAV_WAYPOINT, M.NAV_LOITER_TIME, M.NAV_TAKEOFF, M.NAV_LAND):
                continue
            ned = self.item_ned(it)
            if it.command != M.NAV_LAND:
                h = float(home[2] - ned[2])
                if not TARGET_HEIGHT_MIN <= h <= TARGET_HEIGHT_MAX:
                    return M.INVALID_PARAM7, (
                        f"item {it.seq}: {h:.4g} m above home, not {TARGET_HEIGHT_MIN:g} to "
                        f"{TARGET_HEIGHT_MAX:g} m"
                    )
            if it.lat != 0.0 or it.lon != 0.0:
                d = float(np.hypot(*(ned[:2] - home[:2])))
                if not d <= TARGET_DIST_MAX:
                    return (
                        M.INVALID_PARAM5_X,
                        f"item {it.seq}: {d:.4g} m from home, over {TARGET_DIST_MAX:g} m",
                    )
        return 0, ""

    def _when_flying(self, action: Callable[[], None]) -> None:
        """Fly ``action`` now in flight; from the top of the takeoff while on the ground, lifting off or
        climbing out (a takeoff is started when none is under way): PX4 accepts these during spool-up."""
        if self.phase == Phase.FLYING and self.mode != Mode.TAKEOFF:
            action()
            return
        if self.mode != Mode.TAKEOFF:
            self.modes[Mode.TAKEOFF].alt = self.params["MIS_TAKEOFF_ALT"]
            self.switch(Mode.TAKEOFF)
        self.modes[Mode.TAKEOFF].then = action

    def reposition(self, ned: np.ndarray, yaw: float | None) -> tuple[int, str]:
        """DO_REPOSITION: fly to ``ned`` (NED of the origin) [m] and hold there, heading ``yaw`` [rad]."""
        if not self.armed:
            return DENIED, "not armed"
        if refusal := self._no_position():
            return refusal
        if why := self._target_ok(ned):
            return DENIED, why
        ned = np.asarray(ned, dtype=float).copy()

        def go() -> None:
            self.switch(Mode.HOLD)
            self.modes[Mode.HOLD].goto(ned, yaw)

        self._when_flying(go)
        return ACCEPTED, ""

    def orbit(
        self, centre: np.ndarray, radius: float, speed: float, yaw_mode: int, turns: float
    ) -> tuple[int, str]:
        """MAV_CMD_DO_ORBIT about ``centre`` (NED) [m]; radius [m] (< 0 counter-clockwise), speed [m/s]."""
        if not self.armed:
            return DENIED, "not armed"
        if refusal := self._no_position():
            return refusal
        if not (math.isfinite(radius) and 1.0 <= abs(radius) <= 1000.0):
            return DENIED, "radius out of range"
        if not (math.isfinite(speed) and 0.0 < speed <= self.params["MPC_XY_VEL_MAX"]):
            return DENIED, "speed out of range"
        if why := self._target_ok(centre):
            return DENIED, why
        centre = np.asarray(centre, dtype=float).copy()

        def go() -> None:
            self.switch(Mode.ORBIT)
            self.modes[Mode.ORBIT].set(centre, radius, speed, yaw_mode, turns)

        self._when_flying(go)
        return ACCEPTED, ""

    def follow_target(self, pos: np.ndarray, vel: np.ndarray) -> None:
        """A FOLLOW_TARGET position and velocity (NED)."""
        self.target = Target(np.asarray(pos, dtype=float), np.asarray(vel, dtype=float), self.t)

    def manual_control(self, x: float, y: float, z: float, r: float) -> None:
        """MANUAL_CONTROL sticks: x forward, y right, r yaw (-1..1), z throttle (0..1); flown in the
        stick modes once the rotor is at speed, kept during the run-up."""
        self.sticks = (x, y, z, r, self.t)
        if self.mode in (Mode.POSCTL, Mode.ALTCTL):
            self.flight.new_sticks()

    def inject_failure(self, unit: str, off: bool) -> tuple[int, str]:
        """SYS_FAILURE_EN failure injection: ``unit`` ("gps", "mag", "baro") off, or back (off False)."""
        if int(self.params["SYS_FAILURE_EN"]) != 1:
            return DENIED, "failure injection disabled (SYS_FAILURE_EN)"
        if off:
            self.failed.add(unit)
            self.say(4, f"Failure injected: {unit} off")
        else:
            self.failed.discard(unit)
            self.say(6, f"Failure removed: {unit}")
        return ACCEPTED, ""

    def sim_link(self, lost: bool) -> None:
        """The SITL link closed (``lost``) or is back: the vehicle is frozen meanwhile, so the
        autopilot only waits and resumes where it was (its clock is the SITL's)."""
        self.say(4, "SITL link lost: waiting" if lost else "SITL link back: resuming")
        self.event("sim_link", "lost" if lost else "back")

    def gcs_link(self, lost: bool) -> None:
        """The GCS link says the ground stations stopped (``lost``) or resumed sending heartbeats."""
        if lost == self.gcs_lost:
            return
        self.gcs_lost = lost
        if not lost:
            self.say(6, "GCS link regained")
            if self.failsafe == Failsafe.GCS:
                self.failsafe = Failsafe.NONE
            return
        if self.armed and self.phase == Phase.FLYING and self.mode not in (Mode.RTL, Mode.LAND):
            self.failsafe = Failsafe.GCS
            self._failsafe_t = self.t
            self.say(3, "Failsafe: GCS link lost, Hold")
            self.event("failsafe", "gcs")
            self.switch(Mode.HOLD)
        else:
            self.say(4, "GCS link lost")

    def _check_failsafes(self) -> None:
        """Per frame in flight: the GCS link-loss RTL timer, the GPS-loss descent, the landing on a
        diverged estimate, and every FENCE_CHECK_FRAMES the geofence."""
        P = self.params
        fs = self.failsafe
        if fs == Failsafe.GCS and self.t - self._failsafe_t >= P["HELI_DLL_RTL_T"]:
            self.failsafe = fs = Failsafe.NONE
            self.say(3, "Failsafe: GCS link still lost, RTL")
            self.switch(Mode.RTL)
        gps_lost = self.t - self.sensor_t["gps"] > P["COM_POS_FS_DELAY"]
        no_position = fs in (Failsafe.GPS, Failsafe.EKF)
        if gps_lost and not no_position and self.phase == Phase.FLYING:
            self.failsafe = Failsafe.GPS
            self._failsafe_t = self.t
            self.hold_yaw = self.est.euler()[2]
            self.say(2, "Failsafe: GPS lost, level and descend")
            self.event("failsafe", "gps")
        elif fs == Failsafe.GPS and not gps_lost:
            self.failsafe = Failsafe.NONE
            self.say(4, "GPS regained: Hold")
            self.switch(Mode.HOLD)
            if self.mode == Mode.HOLD:  # already in Hold: hold where the fix is now
                self.hold_point = self.est.pos.copy()
        if self.frames % DIVERGENCE_CHECK_FRAMES == 0 and self.failsafe not in (Failsafe.GPS, Failsafe.EKF):
            why = self.divergence()
            if why:
                self.failsafe = Failsafe.EKF
                self._failsafe_t = self.t
                self.say(2, f"Failsafe: EKF diverged, land ({why})")
                self.event("failsafe", "ekf")
                self.switch(Mode.LAND)
                self.hold_yaw = self.est.euler()[2]
        if self.frames % FENCE_CHECK_FRAMES == 0 and self.failsafe == Failsafe.NONE:
            self._check_fence()

    # ------------------------------------------------------------------------------------------------
    # geofence and rally points
    # ------------------------------------------------------------------------------------------------
    def fence_ok(self, ned: np.ndarray) -> bool:
        """A position inside the uploaded fence and the GF_MAX_HOR_DIST / GF_MAX_VER_DIST bounds."""
        P = self.params
        home = self.home if self.home is not None else self.est.pos
        h_max, v_max = P["GF_MAX_HOR_DIST"], P["GF_MAX_VER_DIST"]
        if h_max > 0 and math.hypot(ned[0] - home[0], ned[1] - home[1]) > h_max:
            return False
        if v_max > 0 and home[2] - ned[2] > v_max:
            return False
        return self.fence.empty or self.fence.inside(float(ned[0]), float(ned[1]))

    def _mission_outside_fence(self) -> str:
        if self.fence.empty and self.params["GF_MAX_HOR_DIST"] <= 0 and self.params["GF_MAX_VER_DIST"] <= 0:
            return ""
        for it in self.mission.items:
            if it.command in (M.NAV_WAYPOINT, M.NAV_LOITER_TIME, M.NAV_LAND, M.NAV_TAKEOFF) and (
                it.lat != 0.0 or it.lon != 0.0
            ):
                if not self.fence_ok(self.item_ned(it)):
                    return f"item {it.seq} outside the geofence"
        return ""

    def _check_fence(self) -> None:
        inside = self.fence_ok(self.est.pos)
        if inside or self._fence_out:
            self._fence_out = not inside
            return
        self._fence_out = True
        action = int(self.params["GF_ACTION"])
        self.event("geofence", str(action))
        if action == 0:
            return
        if action == 1 or self.mode in (Mode.RTL, Mode.LAND):
            self.say(4, "Geofence exceeded")
        elif action == 3:
            self.say(3, "Geofence exceeded: RTL")
            self.switch(Mode.RTL)
        elif action == 5:
            self.say(3, "Geofence exceeded: Land")
            self.switch(Mode.LAND)
        else:
            self.say(3, "Geofence exceeded: Hold")
            self.switch(Mode.HOLD)

    def set_fence(self, items: list[M.Item]) -> None:
        F.check_fence_items(items)
        if items and self.est.origin is None:
            raise F.FenceError("no position yet: the fence cannot be placed", 1)
        self.fence = F.build_fence(items, lambda lat, lon: tuple(self.to_ned(lat, lon)[:2]))

    def set_rally(self, items: list[M.Item]) -> None:
        F.check_rally_items(items)
        self.rally = list(items)

    def return_point(self) -> np.ndarray:
        """Where a return goes: home, or a rally point closer than home (PX4 RTL_TYPE 0)."""
        best = self.home
        if self.rally and self.est.origin is not None:
            p = self.est.pos
            d_best = math.hypot(p[0] - best[0], p[1] - best[1])
            for it in self.rally:
                r = self.to_ned(it.lat, it.lon)
                d = math.hypot(p[0] - r[0], p[1] - r[1])
                if d < d_best:
                    best, d_best = np.array([r[0], r[1], self.home[2]]), d
        return best

    def set_mission(self, items: list[M.Item]) -> None:
        """Replace the mission (each item checked, then the whole from home: MissionError)."""
        for it in items:
            M.check_item(it)
        result, why = self.mission_infeasible(items)
        if result:
            raise M.MissionError(why, result)
        self.mission = MissionState(items=list(items), speed=self.params["MPC_XY_CRUISE"])
        if self.mode == Mode.MISSION:
            self.switch(Mode.HOLD)

    def offboard_setpoint(
        self, pos: np.ndarray | None, vel: np.ndarray | None, yaw: float | None, yaw_rate: float | None = None
    ) -> None:
        """An offboard setpoint (NED); ``yaw`` and ``yaw_rate`` None keep the heading (the last one set,
        else the present); a yaw rate [rad/s] turns the heading at that rate."""
        if yaw is None and yaw_rate is None:
            yaw = self.offboard.yaw if self.offboard.yaw is not None else self.est.euler()[2]
        self.offboard = Setpoint(pos=pos, vel=vel, yaw=yaw, yaw_rate=yaw_rate, t=self.t)
        if self.mode == Mode.OFFBOARD:
            self.flight.new_setpoint(self.offboard)

    def offboard_attitude(
        self, roll: float, pitch: float, yaw: float, thrust: float, yaw_rate: float | None
    ) -> None:
        """An offboard attitude [rad] and thrust (0..1, MPC_THR_HOVER hovers) setpoint."""
        self.offboard = Setpoint(attitude=(roll, pitch, yaw), thrust=thrust, yaw_rate=yaw_rate, t=self.t)
        if self.mode == Mode.OFFBOARD:
            self.flight.new_setpoint(self.offboard)

    def thrust_collective(self, thrust: float) -> float:
        """The collective for a thrust fraction: MPC_THR_HOVER gives the hover collective, 0 none."""
        col0 = self.ctl.col0
        f = max(0.0, min(1.0, thrust)) / self.params["MPC_THR_HOVER"]
        return max(-1.0, min(1.0, col0 + (self.col_hover - col0) * f))

    # ------------------------------------------------------------------------------------------------
    # what the modes use
    # ------------------------------------------------------------------------------------------------
    def say(self, severity: int, text: str) -> None:
        self.status.append((severity, text[:50]))

    def event(self, name: str, detail: str = "") -> None:
        self.events.append(Event(self.t, name, detail))

    def switch(self, mode: Mode | str) -> None:
        """Make ``mode`` the flight mode: the old one exits, the new one enters."""
        mode = Mode[mode] if isinstance(mode, str) else Mode(mode)
        if mode == self.mode and mode != Mode.MISSION:
            return
        previous, new = self.flight, self.modes[mode]
        if new is not previous:
            previous.exit()
        self.mode, self.flight = mode, new
        new.enter(previous)
        self.event("mode", mode.name)
        self.say(6, f"Mode {mode.name}")

    def brake_point(self, keep_height: bool = False) -> None:
        """Hold where a braking vehicle comes to rest (on the ground: where it stands), its heading."""
        p = self.est.pos.copy()
        v = self.est.vel
        z = self.hold_point[2]
        a = self.params["MPC_ACC_HOR"]
        self.hold_point = p.copy()
        self.hold_point[:2] += v[:2] * np.hypot(v[0], v[1]) / (2 * a)
        if self.phase in ON_GROUND:
            self.hold_point = p.copy()
        if keep_height:
            self.hold_point[2] = z
        self.hold_yaw = self.est.euler()[2]

    def put(
        self, pos: np.ndarray, vel: np.ndarray, yaw: float, pos_xy: bool = True, pos_z: bool = True,
        acc: np.ndarray | None = None, track: M.Track | None = None, yaw_rate: float = 0.0,
        attitude: tuple[float, float, float] | None = None,
    ) -> None:  # fmt: skip
        """The cascade's setpoint: position and velocity (NED), heading [rad], which position loops
        run, the reference acceleration, the track being followed, a yaw rate, or an attitude."""
        sp = self.ctl.sp
        sp[C.SP_ALONG] = 1.0
        if track is not None and track.cruising:
            sp[C.SP_UN], sp[C.SP_UE] = track.unit[0], track.unit[1]
            sp[C.SP_ALONG] = ALONG_CRUISE
        if acc is None:
            sp[C.SP_AN] = sp[C.SP_AE] = 0.0
        else:
            sp[C.SP_AN], sp[C.SP_AE] = acc[0], acc[1]
        sp[C.SP_PN : C.SP_PD + 1] = pos
        sp[C.SP_VN : C.SP_VD + 1] = vel
        sp[C.SP_PSI] = yaw
        sp[C.SP_POS_XY] = 1.0 if pos_xy else 0.0
        sp[C.SP_POS_Z] = 1.0 if pos_z else 0.0
        sp[C.SP_YAWRATE] = yaw_rate
        if attitude is None:
            sp[C.SP_ATT] = 0.0
        else:
            sp[C.SP_ATT] = 1.0
            sp[C.SP_PHI], sp[C.SP_THETA], sp[C.SP_COL] = attitude
        self.ref_pos[:] = pos
        self.ref_vel[:] = vel

    def new_track(self, a: np.ndarray, b: np.ndarray, speed: float, v_up: float | None = None) -> M.Track:
        P = self.params
        return M.Track(
            a=a.copy(), b=b.copy(), speed=speed, accel=P["MPC_ACC_HOR"],
            v_up=v_up if v_up is not None else P["MPC_Z_VEL_MAX_UP"], v_dn=P["MPC_Z_VEL_MAX_DN"],
        )  # fmt: skip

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

    # ------------------------------------------------------------------------------------------------
    # the phases
    # ------------------------------------------------------------------------------------------------
    def _set_phase(self, phase: Phase) -> None:
        self.phase = phase
        self.t_phase = self.t

    def _disarm(self, why: str) -> None:
        self.armed = False
        self.failsafe = Failsafe.NONE
        self._set_phase(Phase.DISARMED)
        self.ctl.reset()
        self.event("disarmed", why)
        self.say(6, f"Disarmed ({why})")

    def _landing(self) -> bool:
        return self.failsafe in (Failsafe.GPS, Failsafe.EKF) or self.flight.landing()

    def _decide(self, dt: float) -> None:
        est = self.est
        c = self.controls
        phase = self.phase
        if phase == Phase.DISARMED:
            c[:] = (0.0, 0.0, self.ctl.col0, 0.0, 0.0)
            return
        t_in = self.t - self.t_phase
        if phase == Phase.SPOOLUP:
            c[:] = (0.0, 0.0, self.ctl.col0, 0.0, 1.0)
            if t_in >= self.params["COM_SPOOLUP_TIME"]:
                self._set_phase(Phase.GROUND)
                self.event("rotor_ready")
            return
        if phase == Phase.GROUND:
            c[:] = (0.0, 0.0, self.ctl.col0, 0.0, 1.0)
            if self.flight.wants_flight():
                self.ctl.reset()
                self.hold_point = est.pos.copy()
                self.hold_yaw = est.euler()[2]
                self._set_phase(Phase.LIFTOFF)
                self._liftoff_vd = 0.0
                self.event("liftoff_start")
                if self.mode == Mode.MISSION:
                    self.mission.need_takeoff = True
            elif self.mode == Mode.LAND and t_in >= self.params["COM_DISARM_LAND"]:
                self._disarm("landed")
            elif t_in > GROUND_WAIT_S:
                self._disarm("no takeoff")
            return
        if phase == Phase.TOUCHDOWN:
            # lower the collective to zero thrust, then disarm
            f = min(1.0, t_in / 1.0)
            c[0] = c[1] = c[3] = 0.0
            c[2] = c[2] + (self.ctl.col0 - c[2]) * f
            c[4] = 1.0
            if t_in >= self.params["COM_DISARM_LAND"]:
                self._disarm("landed")
                if self.mode == Mode.MISSION:
                    self.mission.stage = MissionStage.DONE
            return
        # LIFTOFF and FLYING: the cascade runs
        sp = self.ctl.sp
        flying = phase == Phase.FLYING
        sp[C.SP_INTEGRATE] = 2.0 if flying else 1.0
        if flying:
            self._check_failsafes()
        self._setpoint(dt)
        if phase == Phase.LIFTOFF and self.height() > 0.4:
            self._set_phase(Phase.FLYING)
            self.event("takeoff")
        self.ctl.step_from_state(est.x, self.gyro, dt, c)
        if flying and self._landing():
            self._detect_touchdown(dt)

    def _detect_touchdown(self, dt: float) -> None:
        """Ground contact: descent commanded, no descent measured, thrust well below hover for 0.5 s."""
        vd = float(self.est.vel[2])
        col0 = self.ctl.col0
        thrust_frac = (col0 - self.controls[2]) / (col0 - self.col_hover)
        if self.ctl.diag[C.DIAG_VD_SP] > 0.2 and abs(vd) < 0.15 and thrust_frac < 0.8:
            self._land_timer += dt
        else:
            self._land_timer = 0.0
        if self._land_timer > 0.5:
            self._land_timer = 0.0
            self._set_phase(Phase.TOUCHDOWN)
            self.event("touchdown")
            self.say(6, "Landing detected")

    def _setpoint(self, dt: float) -> None:
        if self.failsafe in (Failsafe.GPS, Failsafe.EKF) and self.phase == Phase.FLYING:
            # no trusted horizontal position: no position control; zero horizontal velocity on the
            # estimate's velocity (level attitude; GPS velocity is gated apart from the position, and
            # without a fix it is inertial), descent on the vertical estimate (barometer-aided),
            # whatever the mode; touchdown then disarms. GPS loss descends slowly all the way, a
            # diverged estimate as Land does (MPC_Z_VEL_MAX_DN above MPC_LAND_ALT1)
            P = self.params
            fast = self.failsafe == Failsafe.EKF and self.height() > P["MPC_LAND_ALT1"]
            v = np.array([0.0, 0.0, P["MPC_Z_VEL_MAX_DN"] if fast else P["MPC_LAND_SPEED"]])
            self.put(self.est.pos, v, self.hold_yaw, pos_xy=False, pos_z=False)
            return
        if self.phase == Phase.LIFTOFF:
            # climb-rate ramp in ground contact: the vertical loop lifts the vehicle off
            a_up = self.params["MPC_ACC_UP_MAX"]
            self._liftoff_vd = max(-self.params["MPC_TKO_SPEED"], self._liftoff_vd - a_up * dt)
            self.put(self.hold_point, np.array([0.0, 0.0, self._liftoff_vd]), self.hold_yaw, pos_z=False)
            return
        self.flight.setpoint(dt)
