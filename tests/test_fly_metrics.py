"""The harness's metrics on flights whose answer is known by construction (heli_sitl.harness.metrics):
the autopilot's frame placed by its home, the estimate compared at the truth's instants, legs from
the plan timed by the mission's progress, speeds against the plan's, holds, touchdown, landing."""

from __future__ import annotations

import math

import numpy as np
import pytest

from autopilot.mission import DO_CHANGE_SPEED, NAV_LAND, NAV_LOITER_TIME, NAV_TAKEOFF, NAV_WAYPOINT, Item
from heli_sitl.harness import record
from heli_sitl.harness.metrics import flight_metrics, legs, speed_band_duration
from heli_sitl.harness.record import Flight, Home
from heli_sitl.model.frames import ned_to_geodetic

HOME = (1.2966, 103.7764, 25.0)
DT = 0.02


def _flight(pos: np.ndarray, vel: np.ndarray, t: np.ndarray, t_arm: float = 1.0) -> Flight:
    f = Flight(t=t, pos=pos, vel=vel, att=np.zeros((len(t), 3)), sitl_home=HOME)
    f.t_arm, f.t_disarm = t_arm, float(t[-1])
    return f


def _item(
    seq: int, cmd: int, n: float = 0.0, e: float = 0.0, alt: float = 0.0, params=(0.0, 0.0, 0.0, math.nan)
):
    lat, lon, _ = ned_to_geodetic(n, e, 0.0, *HOME)
    return Item(seq=seq, command=cmd, frame=3, params=params, lat=lat, lon=lon, alt=alt)


def test_the_sitl_default_home_is_the_scenarios():
    from heli_sitl.sim.scenario import HOME_DEFAULT

    assert record.SITL_HOME_DEFAULT == HOME_DEFAULT


def test_position_is_scored_in_the_autopilots_frame_and_the_gps_offset_apart():
    """An estimate that follows the true displacement exactly, in a frame its home places 3 m north
    of the truth (the GPS offset when it armed): 0 in its frame, 3 m against the geodetic truth."""
    t = np.arange(0.0, 30.0, DT)
    north = np.where(t > 2.0, 5.0 * np.sin(t - 2.0), 0.0)
    pos = np.column_stack([north, np.zeros_like(t), np.full_like(t, -0.3)])
    f = _flight(pos, np.zeros_like(pos), t)
    # its frame: origin 1 m south of where it stood; it believes it stood 3 m north of the truth
    home_local = np.array([1.0, 0.0, -0.3])
    lat, lon, alt = ned_to_geodetic(3.0, 0.0, -0.3, *HOME)
    f.home = Home(lat, lon, alt, home_local)
    # its estimate: sampled at 50 Hz but 8 ms off the truth's instants, in its own frame
    f.est_t = t + 0.008
    est_n = np.where(f.est_t > 2.0, 5.0 * np.sin(f.est_t - 2.0), 0.0) + 1.0
    f.est = np.column_stack([est_n, np.zeros_like(t), np.full_like(t, -0.3), np.zeros((len(t), 3))])
    m = flight_metrics(f, [])
    assert m["est_position_rms_m"] == pytest.approx(0.0, abs=2e-3)
    assert m["est_position_abs_rms_m"] == pytest.approx(3.0, abs=2e-3)
    assert m["est_position_rel_rms_m"] == pytest.approx(0.0, abs=2e-3)


def test_estimate_and_truth_are_compared_at_the_instant_of_the_truth():
    """A 30 deg/s roll, reported exactly at instants 16 ms after the truth's, scores 0 (not 0.48 deg)."""
    t = np.arange(0.0, 20.0, DT)
    rate = math.radians(30.0)
    f = _flight(np.zeros((len(t), 3)), np.zeros((len(t), 3)), t)
    f.att[:, 0] = rate * t
    f.est_att_t = t + 0.016
    f.est_att = np.column_stack([rate * f.est_att_t, np.zeros_like(t), np.zeros_like(t)])
    assert flight_metrics(f, [])["est_roll_pitch_rms_deg"] == pytest.approx(0.0, abs=1e-6)


def test_legs_sit_where_the_autopilots_frame_puts_the_waypoints():
    """The waypoint 20 m north of the planned home, flown by an autopilot that believes it stands 2 m
    east of where it does (the GPS offset when it armed): it truly flies to 2 m west of the waypoint,
    which is no cross-track error; the leg's window is set by MISSION_ITEM_REACHED."""
    t = np.arange(0.0, 40.0, DT)
    # truth: rises 5 m at 10-15 s, then at 4 m/s from 15 s to 20 s on the line to (20, -2)
    u = np.array([20.0, -2.0]) / math.hypot(20.0, -2.0)
    s = np.clip(t - 15.0, 0.0, 5.0) * 4.0
    pos = np.column_stack([s * u[0], s * u[1], -0.3 - np.clip(t - 10.0, 0.0, 5.0)])
    vel = np.gradient(pos, DT, axis=0)
    f = _flight(pos, vel, t)
    lat, lon, alt = ned_to_geodetic(0.0, 2.0, -0.3, *HOME)  # believes it stood 2 m east
    f.home = Home(lat, lon, alt, np.array([0.0, 0.0, -0.3]))
    f.reached = [(15.0, 0), (15.0, 1), (21.0, 2)]
    items = [
        _item(0, NAV_TAKEOFF, alt=5.0),
        Item(seq=1, command=DO_CHANGE_SPEED, frame=2, params=(1.0, 4.0, -1.0, 0.0)),
        _item(2, NAV_WAYPOINT, 20.0, 0.0, 5.0),
        _item(3, NAV_LAND, 20.0, 0.0),
    ]
    lg = legs(f, items)
    assert [leg.seq for leg in lg] == [0, 2, 3]
    np.testing.assert_allclose(lg[1].a, [0.0, 0.0, -5.3], atol=1e-6)
    np.testing.assert_allclose(lg[1].b, [20.0, -2.0, -5.3], atol=1e-3)
    assert (lg[1].t0, lg[1].t1) == (15.0, 21.0)
    assert lg[1].speed == pytest.approx(4.0)
    m = flight_metrics(f, items)
    leg2 = next(leg for leg in m["legs"] if leg["seq"] == 2)
    assert leg2["cross_track_max_m"] == pytest.approx(0.0, abs=1e-3)
    assert leg2["speed_err_rms_ms"] == pytest.approx(0.0, abs=1e-6)
    assert leg2["cruise_s"] == pytest.approx(5.0, abs=2 * DT)


def test_speed_error_and_bands_from_the_true_speed():
    t = np.arange(0.0, 30.0, DT)
    v = np.clip(t - 5.0, 0.0, 5.2)  # accelerates at 1 m/s^2 to 5.2 m/s, against 5 commanded
    pos = np.column_stack([np.cumsum(v) * DT, np.zeros_like(t), np.full_like(t, -5.0)])
    vel = np.column_stack([v, np.zeros_like(t), np.zeros_like(t)])
    f = _flight(pos, vel, t)
    f.home = Home(*HOME, np.array([0.0, 0.0, 0.0]))
    f.reached = [(2.0, 0), (29.0, 2)]
    items = [
        _item(0, NAV_TAKEOFF, alt=5.0),
        Item(seq=1, command=DO_CHANGE_SPEED, frame=2, params=(1.0, 5.0, -1.0, 0.0)),
        _item(2, NAV_WAYPOINT, 150.0, 0.0, 5.0),
    ]
    leg = next(leg for leg in flight_metrics(f, items)["legs"] if leg["seq"] == 2)
    # cruise from 0.95 x 5 m/s (t = 9.75 s) to the end: 0.25 m/s below for 0.2 s, 0.2 above after
    assert leg["cruise_s"] == pytest.approx(29.0 - 9.76, abs=2 * DT)
    assert leg["speed_overshoot_pct"] == pytest.approx(4.0, abs=1e-6)
    assert 0.19 < leg["speed_err_rms_ms"] < 0.2
    assert speed_band_duration(f, 5.1, 5.3) == pytest.approx(29.98 - 10.1, abs=2 * DT)


def test_holds_touchdown_and_landing_point():
    """A 25 s loiter 0.1 m east of the plan's point (an autopilot without GPS error: its home is the
    truth); it then descends at 0.4 m/s and lands 0.5 m west of the plan's landing point."""
    t = np.arange(0.0, 60.0, DT)
    pos = np.zeros((len(t), 3))
    pos[:, 1] = 0.1
    pos[:, 2] = -0.3
    pos[(t > 10.0) & (t < 40.0), 2] = -5.3
    desc = (t >= 40.0) & (t < 52.5)
    pos[desc, 2] = -5.3 + 0.4 * (t[desc] - 40.0)
    vel = np.gradient(pos, DT, axis=0)
    f = _flight(pos, vel, t)
    lat, lon, alt = ned_to_geodetic(0.0, 0.1, -0.3, *HOME)
    f.home = Home(lat, lon, alt, np.array([0.0, 0.0, -0.3]))
    f.reached = [(13.0, 0), (38.0, 1)]
    record._truth_events(f, f.events)
    items = [
        _item(0, NAV_TAKEOFF, alt=5.0),
        _item(1, NAV_LOITER_TIME, 0.0, 0.0, 5.0, params=(25.0, 0.0, 0.0, math.nan)),
        _item(2, NAV_LAND, 0.0, 0.6),
    ]
    m = flight_metrics(f, items)
    assert m["hold_s"] == pytest.approx(20.0, abs=2 * DT)
    assert m["hold_truth_error_horizontal_rms_m"] == pytest.approx(0.1, abs=1e-3)
    assert m["hold_truth_error_vertical_rms_m"] == pytest.approx(0.0, abs=1e-6)
    assert m["hold_truth_horizontal_rms_m"] == pytest.approx(0.0, abs=1e-9)
    assert "hold_horizontal_rms_m" not in m  # no estimate reported: no estimate metrics
    assert m["liftoff_delay_s"] == pytest.approx(9.02, abs=1e-6)
    assert m["airborne_s"] == pytest.approx(52.44 - 10.02, abs=1e-6)
    assert m["touchdown_speed_ms"] == pytest.approx(0.4, abs=1e-6)
    assert m["land_error_m"] == pytest.approx(0.5, abs=1e-3)
