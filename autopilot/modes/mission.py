"""Mission (PX4 AUTO.MISSION): the items in order, each a straight-line leg, a hold, a landing or a
return; a mission started on the ground without a takeoff item climbs first (PX4's mission takeoff)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import IntEnum

import numpy as np

from autopilot import mission as M
from autopilot.modes.base import MAIN_AUTO, SUB_MISSION, FlightMode, register
from autopilot.modes.land import descend
from autopilot.modes.rtl import ReturnPath


class MissionStage(IntEnum):
    IDLE = 0  # the current item not yet started
    NEXT = 1  # the last item reached: start the next
    TAKEOFF = 2  # the climb before the first item
    NAV = 3  # flying the leg to the item
    HOLD = 4  # at the item, holding its time
    LAND = 5
    RTL = 6
    DONE = 7


@dataclass
class Leg:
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
    leg: Leg | None = None
    stage: MissionStage = MissionStage.IDLE
    need_takeoff: bool = False  # lifted off in Mission: climb before the first item unless a takeoff
    speed: float = 5.0
    climb: float = 1.0
    descent: float = 1.0


@register
class Mission(FlightMode):
    name = "MISSION"
    main, sub = MAIN_AUTO, SUB_MISSION
    takes_off = True

    def __init__(self, ap) -> None:
        super().__init__(ap)
        self.ret = ReturnPath(ap)

    def allowed(self) -> str:
        return "" if self.ap.mission.items else "no mission"

    def enter(self, previous) -> None:
        ms = self.ap.mission
        if previous is not self and ms.stage in (MissionStage.TAKEOFF, MissionStage.NAV, MissionStage.HOLD):
            # resumed after another mode (a pause in Hold): the current item again, from here
            ms.leg = None
            ms.stage = MissionStage.IDLE

    def wants_flight(self) -> bool:
        return self.ap.mission.stage != MissionStage.DONE

    def landing(self) -> bool:
        st = self.ap.mission.stage
        return st == MissionStage.LAND or (st == MissionStage.RTL and self.ret.landing)

    def taking_off(self) -> bool:
        ms = self.ap.mission
        if ms.stage == MissionStage.TAKEOFF:
            return True
        return (
            ms.stage == MissionStage.NAV
            and ms.current < len(ms.items)
            and (ms.items[ms.current].command == M.NAV_TAKEOFF)
        )

    def holding(self) -> bool:
        return self.ap.mission.stage in (MissionStage.HOLD, MissionStage.DONE)

    def setpoint(self, dt: float) -> None:
        ap = self.ap
        ms = ap.mission
        P = ap.params
        while ms.stage in (MissionStage.IDLE, MissionStage.NEXT):
            if ms.current >= len(ms.items):
                ms.stage = MissionStage.DONE
                ap.event("mission_done")
                ap.say(6, "Mission finished: Hold")
                ap.switch("HOLD")
                ap.put(ap.hold_point, np.zeros(3), ap.hold_yaw)
                return
            it = ms.items[ms.current]
            if it.command in M.PAYLOAD:  # no camera, gimbal or servo on board: passed over
                self.reached(it.seq)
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
                self.reached(it.seq)
                continue
            self.start(it)
        if ms.stage == MissionStage.LAND:
            descend(ap)
            return
        if ms.stage == MissionStage.RTL:
            self.ret.setpoint(dt)
            return
        if ms.stage == MissionStage.DONE:
            ap.put(ap.hold_point, np.zeros(3), ap.hold_yaw)
            return
        leg = ms.leg
        it = ms.items[ms.current]
        pos, vel = leg.track.step(dt)
        ap.put(pos, vel, leg.yaw, acc=leg.track.accel_ned(), track=leg.track)
        if ms.stage in (MissionStage.NAV, MissionStage.TAKEOFF):
            e = ap.est.pos - leg.track.b
            if leg.track.done and math.hypot(e[0], e[1]) < leg.acc_rad and abs(e[2]) < max(leg.acc_rad, 0.7):
                if ms.stage == MissionStage.TAKEOFF:  # the mission takeoff is done: now the item itself
                    ms.need_takeoff = False
                    ms.stage = MissionStage.IDLE
                    return
                if it.command == M.NAV_LAND:
                    ms.stage = MissionStage.LAND
                    ap.hold_point = leg.track.b.copy()
                    ap.hold_yaw = leg.yaw
                    return
                ms.stage = MissionStage.HOLD
                leg.reached_t = ap.t
        if ms.stage == MissionStage.HOLD and ap.t - leg.reached_t >= leg.hold:
            self.reached(it.seq)

    def reached(self, seq: int) -> None:
        ap = self.ap
        ap.reached.append(seq)
        ap.event("item_reached", str(seq))
        ap.mission.current += 1
        ap.mission.stage = MissionStage.NEXT

    def start(self, it: M.Item) -> None:
        ap = self.ap
        ms = ap.mission
        P = ap.params
        if ms.leg is not None:  # legs join: the next starts where the last one ended
            start = ms.leg.track.b.copy()
        else:  # the first leg starts over the hold point, at the present height
            start = ap.hold_point.copy()
            start[2] = ap.est.pos[2]
        yaw = ms.leg.yaw if ms.leg is not None else ap.hold_yaw
        if it.command == M.NAV_RETURN_TO_LAUNCH:
            ms.stage = MissionStage.RTL
            self.ret.start()
            ap.event("item_start", str(it.seq))
            return
        if it.command == M.NAV_DELAY:
            target = start.copy()  # wait where the last item left the vehicle
        else:
            target = ap.item_ned(it)
        if (
            ms.need_takeoff
            and ms.leg is None
            and it.command in (M.NAV_WAYPOINT, M.NAV_LOITER_TIME, M.NAV_DELAY)
        ):
            # lifted off into a mission without a takeoff item: climb vertically first (PX4's mission
            # takeoff) to the item's height, at least MIS_TAKEOFF_ALT
            top = start.copy()
            top[2] = min(target[2], ap.home[2] - P["MIS_TAKEOFF_ALT"])
            track = ap.new_track(start, top, 10.0, v_up=P["MPC_TKO_SPEED"])
            ms.leg = Leg(seq=it.seq, track=track, yaw=yaw, acc_rad=0.5)
            ms.stage = MissionStage.TAKEOFF
            ap.event("mission_takeoff", str(it.seq))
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
        track = ap.new_track(start, target, speed, v_up=v_up)
        ms.leg = Leg(seq=it.seq, track=track, yaw=yaw, hold=hold, acc_rad=acc)
        ms.stage = MissionStage.NAV
        ap.event("item_start", str(it.seq))
