"""Flight metrics from the SITL's truth and the ground station's telemetry (:mod:`heli_sitl.harness.record`).

Pure functions of a :class:`~heli_sitl.harness.record.Flight` and the mission items flown.

- **Legs** come from the plan: each navigation item is a straight line from where the last one left
  the vehicle (its home for the first) to the item's point, placed in the autopilot's frame; a leg
  lasts from the previous item's MISSION_ITEM_REACHED to its own. Cross-track error and overshoot
  are the truth in that frame against the line (what the vehicle did, estimate drift included);
  speed errors compare the true speed with the speed the plan commands (DO_CHANGE_SPEED: horizontal,
  climb and descent speeds combined along the line as PX4 limits them), over the leg's cruise: from
  the first to the last moment the vehicle is within 5 % of it or faster. Without a commanded
  speed in the plan, a leg has no speed metrics.
- **Holds**: the items with a hold time (a waypoint's or a loiter's), its last ``hold - 5 s``
  (settled) before the item is reached: the truth against the hold point and about its own mean,
  the estimate against the hold point; the heading against the item's yaw, or, without one, the
  heading the autopilot held on average (its estimate's, else the truth's).
- **Estimator** errors compare the estimate the autopilot reports (LOCAL_POSITION_NED, ATTITUDE)
  with the truth at the truth's instants (the estimate interpolated to them), while armed; absent
  for an autopilot that reports none. ``est_position_abs_rms_m`` compares with the geodetic truth
  (the estimate placed by the autopilot's home), so it includes the GPS error that places the
  frame; ``est_position_rel_rms_m`` is that without its mean.
- **Phases**: armed and disarmed as the ground station sees them (the accepted arm command, the
  first heartbeat that says disarmed: heartbeats come once a simulated second), lift-off and
  touchdown from the true height.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from heli_sitl.harness.record import Flight

NAV_WAYPOINT, NAV_LOITER_TIME, NAV_RETURN_TO_LAUNCH, NAV_LAND, NAV_TAKEOFF = 16, 19, 20, 21, 22
NAV_DELAY, DO_CHANGE_SPEED = 93, 178
FRAMES_AMSL = (0, 5)  # MAV_FRAME_GLOBAL, GLOBAL_INT: altitude above mean sea level
TRACK_MIN_M = 5.0  # track errors of shorter legs (a few metres of GPS offset) mean nothing
CRUISE_FRACTION = 0.95
HOLD_SETTLE_S = 5.0
TOUCHDOWN_WINDOW_S = 0.6
CRASH_TILT_DEG = 60.0


@dataclass
class Leg:
    """One navigation item of the plan as the scoring sees it (local frame, NED [m])."""

    seq: int
    command: int
    a: np.ndarray
    b: np.ndarray
    speed: float = math.nan  # commanded speed along the line [m/s], NaN when the plan gives none
    hold_s: float = 0.0
    yaw: float = math.nan  # [rad]
    t0: float = math.nan
    t1: float = math.nan

    @property
    def length(self) -> float:
        return float(np.linalg.norm(self.b - self.a))


def _rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.square(x)))) if x.size else math.nan


def _wrap(a: np.ndarray) -> np.ndarray:
    return (a + np.pi) % (2 * np.pi) - np.pi


def _line_speed(unit: np.ndarray, h: float, up: float, down: float) -> float:
    """The speed along a line of direction ``unit`` that horizontal speed ``h`` and vertical speeds
    ``up``/``down`` allow (each NaN when the plan gives none): the least of the known limits."""
    sh, sz = math.hypot(unit[0], unit[1]), abs(unit[2])
    v = up if unit[2] < 0 else down
    limits = [h / sh] if sh > 1e-3 and math.isfinite(h) else []
    if sz > 1e-3 and math.isfinite(v):
        limits.append(v / sz)
    return min(limits) if limits else math.nan


def legs(f: Flight, items: list) -> list[Leg]:
    """The plan's navigation items as :class:`Leg` objects, timed by the mission's progress."""
    out: list[Leg] = []
    pos = f.home_local.copy()
    home_d = f.home_local[2]
    h_speed = up = down = math.nan
    for it in items:
        cmd = it.command
        if cmd == DO_CHANGE_SPEED:
            kind, v = int(it.params[0]), it.params[1]
            if math.isfinite(v) and v > 0:
                if kind in (0, 1):
                    h_speed = v
                elif kind == 2:
                    up = v
                elif kind == 3:
                    down = v
            continue
        if cmd not in (NAV_WAYPOINT, NAV_LOITER_TIME, NAV_LAND, NAV_TAKEOFF, NAV_DELAY, NAV_RETURN_TO_LAUNCH):
            continue
        if cmd == NAV_RETURN_TO_LAUNCH:
            b = f.home_local.copy()
        elif cmd == NAV_DELAY:
            b = pos.copy()
        else:
            amsl = it.alt if it.frame in FRAMES_AMSL else f.home_amsl + it.alt
            if cmd == NAV_TAKEOFF:
                b = np.array([pos[0], pos[1], home_d - (amsl - f.home_amsl)])
            else:
                p = f.to_local(it.lat, it.lon, amsl) if (it.lat or it.lon) else pos.copy()
                b = p.copy()
                if cmd == NAV_LAND:
                    b[2] = pos[2]  # the leg to above the landing point; the descent follows
        d = b - pos
        n = float(np.linalg.norm(d))
        unit = d / n if n > 1e-9 else np.zeros(3)
        hold = it.params[0] if cmd in (NAV_WAYPOINT, NAV_LOITER_TIME, NAV_DELAY) else 0.0
        yaw = math.radians(it.params[3]) if cmd == NAV_WAYPOINT and math.isfinite(it.params[3]) else math.nan
        out.append(
            Leg(it.seq, cmd, pos.copy(), b, _line_speed(unit, h_speed, up, down),
                max(0.0, hold) if math.isfinite(hold) else 0.0, yaw)
        )  # fmt: skip
        pos = b
    reached = dict((seq, t) for t, seq in f.reached)
    t_prev = f.t_arm
    for leg in out:
        leg.t0 = t_prev
        leg.t1 = reached.get(leg.seq, math.nan)
        if math.isfinite(leg.t1):
            t_prev = leg.t1
    return out


def _window(f: Flight, t0: float, t1: float) -> np.ndarray:
    return (f.t >= t0) & (f.t <= t1)


def leg_metrics(f: Flight, legs_: list[Leg]) -> list[dict]:
    """Per leg: length, duration and, on legs longer than 5 m, cross-track RMS and max, overshoot
    past the end, and the speed at cruise against the commanded speed (module docstring)."""
    out = []
    truth = f.truth_local
    for leg in legs_:
        if not (math.isfinite(leg.t0) and math.isfinite(leg.t1)):
            continue
        m = _window(f, leg.t0, leg.t1)
        d: dict = {"seq": leg.seq, "length_m": leg.length, "duration_s": leg.t1 - leg.t0}
        if leg.length > TRACK_MIN_M and m.sum() > 2 and leg.command != NAV_LAND:
            u = (leg.b - leg.a) / leg.length
            r = truth[m] - leg.a
            along = r @ u
            cross = np.linalg.norm(r - np.outer(along, u), axis=1)
            d["cross_track_rms_m"] = _rms(cross)
            d["cross_track_max_m"] = float(cross.max())
            d["overshoot_m"] = float(max(0.0, (along - leg.length).max()))
            if math.isfinite(leg.speed):
                v = np.linalg.norm(f.vel[m], axis=1)
                fast = np.where(v >= CRUISE_FRACTION * leg.speed)[0]
                if fast.size and fast[-1] - fast[0] >= 10:
                    cruise = v[fast[0] : fast[-1] + 1]
                    err = cruise - leg.speed
                    tt = f.t[m]
                    d["speed_cmd_ms"] = leg.speed
                    d["speed_err_rms_ms"] = _rms(err)
                    d["speed_err_max_ms"] = float(np.abs(err).max())
                    d["cruise_s"] = float(tt[fast[-1]] - tt[fast[0]])
                    d["speed_overshoot_pct"] = float(max(0.0, (v.max() - leg.speed) / leg.speed * 100))
        out.append(d)
    return out


def _interp(t: np.ndarray, ts: np.ndarray, y: np.ndarray, angles: bool = False) -> np.ndarray:
    yy = np.unwrap(y, axis=0) if angles else y
    return np.column_stack([np.interp(t, ts, yy[:, i]) for i in range(y.shape[1])])


def _has_estimate(f: Flight) -> bool:
    return f.est_t.size > 2


def _mean_heading(psi: np.ndarray) -> float:
    return float(math.atan2(np.mean(np.sin(psi)), np.mean(np.cos(psi))))


def hold_metrics(f: Flight, legs_: list[Leg], settle_s: float = HOLD_SETTLE_S) -> dict:
    """Position holds (module docstring): truth against the hold point and about its mean, the
    estimate against the hold point, the heading against the item's or the mean held heading."""
    keep = np.zeros_like(f.t, dtype=bool)
    ref = np.full((len(f.t), 3), np.nan)
    ref_psi = np.full(len(f.t), np.nan)
    for leg in legs_:
        if leg.hold_s - settle_s < 2.0 or not math.isfinite(leg.t1):
            continue
        m = _window(f, leg.t1 - leg.hold_s + settle_s, leg.t1)
        keep |= m
        ref[m] = leg.b
        if math.isfinite(leg.yaw):
            ref_psi[m] = leg.yaw
        elif _has_estimate(f) and f.est_att_t.size > 2:
            ref_psi[m] = _mean_heading(_interp(f.t[m], f.est_att_t, f.est_att, angles=True)[:, 2])
        else:
            ref_psi[m] = _mean_heading(f.att[m, 2])
    if keep.sum() < 10:
        return {}
    truth = f.truth_local[keep]
    r = ref[keep]
    dt = f.pos[keep] - f.pos[keep].mean(axis=0)
    et = truth - r
    out = {
        "hold_s": float(keep.sum() * np.median(np.diff(f.t))),
        "hold_truth_horizontal_rms_m": _rms(np.hypot(dt[:, 0], dt[:, 1])),
        "hold_truth_vertical_rms_m": _rms(dt[:, 2]),
        "hold_truth_error_horizontal_rms_m": _rms(np.hypot(et[:, 0], et[:, 1])),
        "hold_truth_error_vertical_rms_m": _rms(et[:, 2]),
        "hold_truth_error_heading_rms_deg": math.degrees(_rms(_wrap(f.att[keep, 2] - ref_psi[keep]))),
    }
    if _has_estimate(f):
        e = _interp(f.t[keep], f.est_t, f.est[:, :3]) - r
        out["hold_horizontal_rms_m"] = _rms(np.hypot(e[:, 0], e[:, 1]))
        out["hold_vertical_rms_m"] = _rms(e[:, 2])
        if f.est_att_t.size > 2:
            psi = _interp(f.t[keep], f.est_att_t, f.est_att, angles=True)[:, 2]
            out["hold_heading_rms_deg"] = math.degrees(_rms(_wrap(psi - ref_psi[keep])))
    return out


def estimator_metrics(f: Flight) -> dict:
    """The reported estimate against truth while armed, both at the truth's instants (module docstring)."""
    out: dict = {}
    if not math.isfinite(f.t_arm):
        return out
    t_end = f.t_disarm if math.isfinite(f.t_disarm) else f.t[-1]
    if f.est_att_t.size > 2:
        m = _window(f, max(f.t_arm, f.est_att_t[0]), min(t_end, f.est_att_t[-1]))
        if m.sum() >= 10:
            att = _wrap(_interp(f.t[m], f.est_att_t, f.est_att, angles=True) - f.att[m])
            out["est_roll_pitch_rms_deg"] = math.degrees(_rms(att[:, :2].ravel()) * math.sqrt(2))
            out["est_heading_rms_deg"] = math.degrees(_rms(att[:, 2]))
            out["est_attitude_rms_deg"] = math.degrees(math.sqrt(np.mean(np.sum(att**2, axis=1))))
    if _has_estimate(f):
        m = _window(f, max(f.t_arm, f.est_t[0]), min(t_end, f.est_t[-1]))
        if m.sum() >= 10:
            est = _interp(f.t[m], f.est_t, f.est)
            vel = est[:, 3:6] - f.vel[m]
            loc = est[:, :3] - f.truth_local[m]
            out["est_velocity_rms_ms"] = float(np.sqrt(np.mean(np.sum(vel**2, axis=1))))
            out["est_position_rms_m"] = float(np.sqrt(np.mean(np.sum(loc**2, axis=1))))
            out["est_position_horizontal_rms_m"] = _rms(np.hypot(loc[:, 0], loc[:, 1]))
            out["est_position_vertical_rms_m"] = _rms(loc[:, 2])
            if f.home is not None:
                from heli_sitl.model.frames import geodetic_to_ned

                h = f.home
                home_true_frame = np.array(geodetic_to_ned(h.lat, h.lon, h.alt, *f.sitl_home))
                pos = est[:, :3] - h.local + home_true_frame - f.pos[m]
                rel = pos - pos.mean(axis=0)
                out["est_position_abs_rms_m"] = float(np.sqrt(np.mean(np.sum(pos**2, axis=1))))
                out["est_position_rel_rms_m"] = float(np.sqrt(np.mean(np.sum(rel**2, axis=1))))
    return out


def touchdown_speed(f: Flight) -> float:
    """True descent speed [m/s] at ground contact: the largest down-speed in the 0.6 s before the
    true height returns to its resting value (the first contact after lift-off)."""
    if not math.isfinite(f.t_touchdown):
        return math.nan
    w = (f.t > f.t_touchdown - TOUCHDOWN_WINDOW_S) & (f.t <= f.t_touchdown)
    return float(np.max(f.vel[w, 2]))


def landing_point(f: Flight, legs_: list[Leg]) -> np.ndarray | None:
    """Where the plan lands the vehicle (its last landing item's point, or home for a return), local."""
    for leg in reversed(legs_):
        if leg.command == NAV_LAND:
            return leg.b
        if leg.command == NAV_RETURN_TO_LAUNCH:
            return f.home_local
    return None


def crash_reason(f: Flight) -> str:
    """Empty when the flight stayed upright; else what went wrong (from truth)."""
    tilt = np.abs(f.att[:, :2])
    if tilt.size and tilt.max() > math.radians(CRASH_TILT_DEG):
        return f"vehicle tipped over ({math.degrees(tilt.max()):.0f} deg)"
    return ""


def flight_metrics(f: Flight, items: list) -> dict:
    """All metrics of a flight, in one flat-ish dict (the ``--json`` report of ``heli-sitl fly``)."""
    lg = legs(f, items)
    out: dict = {
        "flight_time_s": f.t_disarm - f.t_arm,
        "airborne_s": f.t_touchdown - f.t_liftoff,
        "liftoff_delay_s": f.t_liftoff - f.t_arm,
        "touchdown_speed_ms": touchdown_speed(f),
        "legs": leg_metrics(f, lg),
    }
    land = landing_point(f, lg)
    if land is not None and math.isfinite(f.t_touchdown):
        p = f.truth_local[np.searchsorted(f.t, f.t_touchdown)]
        out["land_error_m"] = float(math.hypot(*(p - land)[:2]))
    out.update(hold_metrics(f, lg))
    out.update(estimator_metrics(f))
    tracked = [leg for leg in out["legs"] if "cross_track_max_m" in leg]
    if tracked:
        out["cross_track_max_m"] = max(leg["cross_track_max_m"] for leg in tracked)
        out["overshoot_max_m"] = max(leg["overshoot_m"] for leg in tracked)
        sp = [leg["speed_err_rms_ms"] for leg in tracked if "speed_err_rms_ms" in leg]
        if sp:
            out["speed_err_rms_max_ms"] = max(sp)
    out["events"] = [{"t": round(t, 3), "name": n, "detail": d} for t, n, d in f.events]
    return out


def speed_band_duration(f: Flight, lo: float, hi: float, vertical: bool = False) -> float:
    """Longest continuous time [s] the true speed (horizontal, or climb rate) stayed within [lo, hi]."""
    v = -f.vel[:, 2] if vertical else np.hypot(f.vel[:, 0], f.vel[:, 1])
    inside = (v >= lo) & (v <= hi)
    best, start = 0.0, None
    t = f.t
    for i in range(len(t)):
        if inside[i] and start is None:
            start = t[i]
        if (not inside[i] or i == len(t) - 1) and start is not None:
            best = max(best, t[i] - start)
            start = None
    return best
