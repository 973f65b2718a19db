"""A flown mission as the scoring sees it: the SITL's ground truth and the ground station's telemetry.

Two files of a flight's log directory (:mod:`heli_sitl.harness.fly`), nothing from the autopilot's
internals:

- ``truth.csv``, the SITL's ground-truth recording (``heli-sitl sim --csv``, the project's
  recording format, :func:`heli_sitl.logs.csv.read_csv`): the true position (NED about the SITL's
  home, metres; down 0 at ground level), velocity and attitude at 50 Hz of simulated time;
- ``gcs.tlog``, every message the ground station received: the autopilot's estimate
  (LOCAL_POSITION_NED, ATTITUDE) where it sends one, its home (HOME_POSITION), armed state and mode
  (HEARTBEAT), landed state (EXTENDED_SYS_STATE), mission progress (MISSION_ITEM_REACHED,
  MISSION_CURRENT), command answers and status texts. Each message is placed at the latest
  ``time_boot_ms`` received before it (the autopilot's boot clock is the simulated clock, the PX4
  lockstep convention), so a message without a time of its own is placed within a stream period.

**Frames.** An autopilot flies its estimate, whose frame the GPS error at its start places (the
constant part of the simulated receiver's error, docs/sim.md): a plan's waypoint sits where that
estimate puts it, not at its true coordinates. The scoring therefore works in the autopilot's own
local frame, set by its HOME_POSITION (the home it armed at, geodetic and local): the truth in that
frame is the true displacement since arming added to the home (``truth_local = truth - truth(arm)
+ home_local``), and the plan's waypoints are placed by the home's coordinates. Errors against
them measure what the autopilot does in flight (its control and the drift of its estimate after
arming), not the receiver's luck at arming. An autopilot that sends no HOME_POSITION is scored in
the truth frame against the waypoints' true coordinates.
"""

from __future__ import annotations

import math
import os
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

# PX4's custom_mode: main mode in bits 16-23, sub mode (of AUTO) in bits 24-31 (px4_custom_mode.h)
PX4_MAIN_MODES = {
    1: "MANUAL", 2: "ALTCTL", 3: "POSCTL", 4: "AUTO", 5: "ACRO", 6: "OFFBOARD", 7: "STABILIZED",
    8: "RATTITUDE",
}  # fmt: skip
PX4_AUTO_MODES = {
    1: "READY", 2: "TAKEOFF", 3: "LOITER", 4: "MISSION", 5: "RTL", 6: "LAND", 7: "RTGS",
    8: "FOLLOW_TARGET", 9: "PRECLAND",
}  # fmt: skip
LANDED_STATES = {0: "UNDEFINED", 1: "ON_GROUND", 2: "IN_AIR", 3: "TAKEOFF", 4: "LANDING"}
# lift-off: the true height this far above its resting value; touchdown: back within TOUCH_M of it
LIFTOFF_M = 0.4
TOUCH_M = 0.03
_CLOCKED = ("ATTITUDE", "ATTITUDE_QUATERNION", "LOCAL_POSITION_NED", "GLOBAL_POSITION_INT", "SYSTEM_TIME")
# the SITL's default home (heli_sitl.sim.scenario.HOME_DEFAULT, whose import loads the SITL's compiled
# sensors: a test keeps the two equal)
SITL_HOME_DEFAULT = (1.2966, 103.7764, 25.0)
MAV_CMD_COMPONENT_ARM_DISARM = 400
MAV_RESULT_ACCEPTED = 0


class RecordError(ValueError):
    """A flight record that cannot be scored; the message names the file."""


def mode_name(custom_mode: int) -> str:
    """PX4's name of a custom_mode word (``AUTO.MISSION``), or its number when unknown."""
    main, sub = (custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF
    name = PX4_MAIN_MODES.get(main)
    if name is None:
        return str(custom_mode)
    if main == 4:
        return f"AUTO.{PX4_AUTO_MODES.get(sub, str(sub))}"
    return name


@dataclass
class Home:
    """The autopilot's home: geodetic (lat, lon [deg], alt [m] MSL) and in its local frame (NED [m])."""

    lat: float
    lon: float
    alt: float
    local: np.ndarray


@dataclass
class Flight:
    """The arrays of one flight, simulated time [s] throughout."""

    t: np.ndarray  # truth times (n,)
    pos: np.ndarray  # true position NED about the SITL's home (n, 3)
    vel: np.ndarray  # true velocity NED (n, 3)
    att: np.ndarray  # true roll, pitch, yaw (n, 3) [rad]
    sitl_home: tuple[float, float, float]
    est_t: np.ndarray = field(default_factory=lambda: np.zeros(0))  # LOCAL_POSITION_NED times
    est: np.ndarray = field(default_factory=lambda: np.zeros((0, 6)))  # x y z vx vy vz
    est_att_t: np.ndarray = field(default_factory=lambda: np.zeros(0))  # ATTITUDE times
    est_att: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))  # roll pitch yaw
    home: Home | None = None
    t_arm: float = math.nan
    t_disarm: float = math.nan
    t_liftoff: float = math.nan
    t_touchdown: float = math.nan
    rest_z: float = math.nan
    reached: list[tuple[float, int]] = field(default_factory=list)  # (t, seq) MISSION_ITEM_REACHED
    events: list[tuple[float, str, str]] = field(default_factory=list)
    statustext: list[tuple[float, str]] = field(default_factory=list)

    @property
    def local_offset(self) -> np.ndarray:
        """What turns a true position into the truth in the autopilot's frame (module docstring)."""
        if self.home is None or not math.isfinite(self.t_arm):
            return np.zeros(3)
        return self.home.local - self.truth_at(self.t_arm)

    def truth_at(self, t: float) -> np.ndarray:
        return np.array([np.interp(t, self.t, self.pos[:, i]) for i in range(3)])

    @property
    def truth_local(self) -> np.ndarray:
        return self.pos + self.local_offset

    def to_local(self, lat: float, lon: float, alt_amsl: float) -> np.ndarray:
        """A geodetic point in the autopilot's local frame (the truth frame without a home)."""
        from heli_sitl.model.frames import geodetic_to_ned

        if self.home is None:
            return np.array(geodetic_to_ned(lat, lon, alt_amsl, *self.sitl_home))
        h = self.home
        return np.array(geodetic_to_ned(lat, lon, alt_amsl, h.lat, h.lon, h.alt)) + h.local

    @property
    def home_local(self) -> np.ndarray:
        """Home in the frame of :attr:`truth_local` (where the vehicle stood when it armed)."""
        if self.home is not None:
            return self.home.local
        return self.truth_at(self.t_arm) if math.isfinite(self.t_arm) else np.zeros(3)

    @property
    def home_amsl(self) -> float:
        """The home's altitude [m MSL], for items with altitudes above home."""
        if self.home is not None:
            return self.home.alt
        z = self.truth_at(self.t_arm)[2] if math.isfinite(self.t_arm) else 0.0
        return self.sitl_home[2] - z


def scenario_home(path: Path | None) -> tuple[float, float, float]:
    """The SITL's home (lat, lon [deg], alt [m]) of a scenario file: its [home], else the default.

    The SITL has validated the file by the time a flight is scored; only these three numbers are read.
    """
    if path is None:
        return SITL_HOME_DEFAULT
    h = tomllib.loads(Path(path).read_text()).get("home", {})
    return (
        float(h.get("lat_deg", SITL_HOME_DEFAULT[0])),
        float(h.get("lon_deg", SITL_HOME_DEFAULT[1])),
        float(h.get("alt_m", SITL_HOME_DEFAULT[2])),
    )


def read_truth(path: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(t, position NED, velocity NED, roll pitch yaw) of the SITL's ground-truth recording."""
    from heli_sitl.logs.csv import read_csv
    from heli_sitl.model.frames import body_to_ned
    from heli_sitl.recording import RecordingError

    try:
        rec = read_csv(path)
    except RecordingError as exc:
        raise RecordError(str(exc)) from None
    col = rec.column
    att = np.column_stack([col("phi"), col("theta"), col("psi")])
    vb = np.column_stack([col("u"), col("v"), col("w")])
    vel = np.array([body_to_ned(*vb[i], *att[i]) for i in range(len(rec))]).reshape(-1, 3)
    pos = np.column_stack([col("x_n"), col("y_n"), col("z_n")])
    return rec.time, pos, vel, att


def read_gcs(path: Path) -> list[tuple[float, object]]:
    """The messages of the ground station's log, each with its simulated time [s] (module docstring)."""
    os.environ["MAVLINK20"] = "1"
    from pymavlink import mavutil

    try:
        log = mavutil.mavlink_connection(str(path), dialect="common", robust_parsing=True)
    except Exception as exc:
        raise RecordError(f"{path}: cannot open as a MAVLink log ({exc})") from None
    out: list[tuple[float, object]] = []
    t_ms = 0
    while True:
        try:
            m = log.recv_msg()
        except Exception as exc:
            raise RecordError(f"{path}: unreadable MAVLink log ({exc})") from None
        if m is None:
            break
        kind = m.get_type()
        if kind == "BAD_DATA":
            continue
        if kind in _CLOCKED:
            t_ms = max(t_ms, m.time_boot_ms)
        out.append((t_ms / 1000.0, m))
    return out


def load(
    log_dir: Path, sitl_home: tuple[float, float, float], messages: list[tuple[float, object]] | None = None
) -> Flight:
    """The flight recorded in ``log_dir`` (``truth.csv`` and ``gcs.tlog``).

    ``messages``: the ground station's messages as it received them (its ``messages``, the same
    times as :func:`read_gcs` gives), instead of reading ``gcs.tlog`` again.
    """
    from heli_sitl.harness.fly import GCS_FILE, TRUTH_FILE

    t, pos, vel, att = read_truth(log_dir / TRUTH_FILE)
    f = Flight(t=t, pos=pos, vel=vel, att=att, sitl_home=sitl_home)
    if messages is not None:
        gcs = messages
    else:
        gcs = read_gcs(log_dir / GCS_FILE) if (log_dir / GCS_FILE).is_file() else []
    est_t, est, att_t, est_att = [], [], [], []
    events: list[tuple[float, str, str]] = []
    armed = False
    mode = None
    landed = None
    done = False
    t_ack = math.nan
    homes: list[tuple[float, bool, Home]] = []
    for ts, m in gcs:
        kind = m.get_type()
        if kind == "LOCAL_POSITION_NED":
            est_t.append(m.time_boot_ms / 1000.0)
            est.append((m.x, m.y, m.z, m.vx, m.vy, m.vz))
        elif kind == "ATTITUDE":
            att_t.append(m.time_boot_ms / 1000.0)
            est_att.append((m.roll, m.pitch, m.yaw))
        elif kind == "HEARTBEAT":
            if m.type == 6:  # MAV_TYPE_GCS: another ground station
                continue
            a = bool(m.base_mode & 128)
            if a and not armed:
                events.append((t_ack if math.isfinite(t_ack) else ts, "armed", ""))
                f.t_arm = t_ack if math.isfinite(t_ack) else ts
            elif armed and not a:
                events.append((ts, "disarmed", ""))
                f.t_disarm = ts
            armed = a
            if m.custom_mode != mode:
                mode = m.custom_mode
                events.append((ts, "mode", mode_name(mode)))
        elif kind == "COMMAND_ACK":
            if m.command == MAV_CMD_COMPONENT_ARM_DISARM and m.result == MAV_RESULT_ACCEPTED and not armed:
                t_ack = ts
        elif kind == "EXTENDED_SYS_STATE":
            if m.landed_state != landed:
                landed = m.landed_state
                events.append((ts, "landed_state", LANDED_STATES.get(landed, str(landed))))
        elif kind == "MISSION_ITEM_REACHED":
            if all(seq != m.seq for _, seq in f.reached):
                f.reached.append((ts, m.seq))
                events.append((ts, "item_reached", str(m.seq)))
        elif kind == "MISSION_CURRENT":
            if getattr(m, "mission_state", 0) == 5 and not done:
                done = True
                events.append((ts, "mission_done", ""))
        elif kind == "HOME_POSITION":
            local = np.array([m.x, m.y, m.z], dtype=float)
            homes.append((ts, armed, Home(m.latitude * 1e-7, m.longitude * 1e-7, m.altitude * 1e-3, local)))
        elif kind == "STATUSTEXT":
            f.statustext.append((ts, m.text))
    if est_t:
        f.est_t, f.est = np.array(est_t), np.array(est)
    if att_t:
        f.est_att_t, f.est_att = np.array(att_t), np.array(est_att)
    # the home of the flight: the last one reported while armed (set at arming), else the last one
    armed_homes = [h for _, a, h in homes if a]
    f.home = armed_homes[-1] if armed_homes else (homes[-1][2] if homes else None)
    _truth_events(f, events)
    f.events = sorted(events, key=lambda e: e[0])
    return f


def _truth_events(f: Flight, events: list[tuple[float, str, str]]) -> None:
    """Lift-off and touchdown from the true height (the SITL's truth, not the autopilot's word)."""
    z = f.pos[:, 2]
    t = f.t
    before = t < f.t_arm if math.isfinite(f.t_arm) else t < t[0] + 1.0
    if not before.any():
        before = np.zeros_like(t, dtype=bool)
        before[0] = True
    f.rest_z = float(np.median(z[before]))
    after = t >= (f.t_arm if math.isfinite(f.t_arm) else t[0])
    up = np.where(after & (z < f.rest_z - LIFTOFF_M))[0]
    if up.size == 0:
        return
    f.t_liftoff = float(t[up[0]])
    events.append((f.t_liftoff, "takeoff", ""))
    down = np.where((t > f.t_liftoff + 1.0) & (z > f.rest_z - TOUCH_M))[0]
    if down.size:
        f.t_touchdown = float(t[down[0]])
        events.append((f.t_touchdown, "touchdown", ""))
