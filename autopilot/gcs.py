"""The GCS link over UDP: heartbeat, commands, mission upload, position and attitude telemetry.

Binds to loopback (``127.0.0.1:18570 + instance`` by default, PX4's SITL GCS port), sends to
``127.0.0.1:14550`` and to whoever has talked to it. System id 1, component id 1 (the autopilot),
MAV_TYPE_HELICOPTER, MAV_AUTOPILOT_PX4. Telemetry rates are in simulated time: the link is polled
once per sensor frame with the simulated time; what it sends follows the flight at any simulation
speed (the wall clock bounds only the optional heartbeat synchronisation wait, ``sync``).
"""

from __future__ import annotations

import os

os.environ["MAVLINK20"] = "1"
os.environ.setdefault("MAVLINK_DIALECT", "common")

import math
import select
import socket
import time

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from autopilot import mission as M
from autopilot.core import ACCEPTED, DENIED, FAILED, FORCE_MAGIC, UNSUPPORTED, Autopilot
from autopilot.modes import Mode, decode, mode_from

SYSID, COMPID = 1, 1
# telemetry period [s of simulated time]
RATES = {"heartbeat": 1.0, "position": 0.1, "attitude": 0.1, "ext_state": 1.0, "mission_current": 1.0}
UPLOAD_TIMEOUT = 5.0  # s (simulated) without an item before an upload is abandoned


class GcsLink:
    """MAVLink over UDP between the autopilot and ground stations; ``poll`` once per sensor frame."""

    def __init__(
        self, ap: Autopilot, bind: tuple[str, int] = ("127.0.0.1", 18570),
        targets: tuple[tuple[str, int], ...] = (("127.0.0.1", 14550),), sync: bool = False,
        sync_timeout: float = 2.0,
    ) -> None:  # fmt: skip
        self.ap = ap
        self.sync = sync
        self.sync_timeout = sync_timeout
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(bind)
        self.sock.setblocking(False)
        self.targets: list[tuple[str, int]] = list(targets)
        self.mav = mavlink.MAVLink(None, srcSystem=SYSID, srcComponent=COMPID)
        self.mav.robust_parsing = True
        self._parsers: dict[tuple[str, int], mavlink.MAVLink] = {}
        self._due = dict.fromkeys(RATES, 0.0)
        self._upload: dict | None = None
        self._last_current = -1
        self.received = 0

    @property
    def port(self) -> int:
        return self.sock.getsockname()[1]

    # --- sending -----------------------------------------------------------------------------------
    def send(self, msg) -> None:
        buf = msg.pack(self.mav)
        for addr in self.targets:
            try:
                self.sock.sendto(buf, addr)
            except OSError:
                pass

    def _heartbeat(self) -> None:
        ap = self.ap
        base = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        if ap.armed:
            base |= mavlink.MAV_MODE_FLAG_SAFETY_ARMED
        if ap.mode in (Mode.MISSION, Mode.RTL, Mode.LAND, Mode.TAKEOFF, Mode.HOLD):
            base |= mavlink.MAV_MODE_FLAG_AUTO_ENABLED | mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED
        if ap.mode == Mode.OFFBOARD:
            base |= mavlink.MAV_MODE_FLAG_GUIDED_ENABLED | mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED
        if ap.armed:
            state = mavlink.MAV_STATE_ACTIVE
        elif ap.est.initialised:
            state = mavlink.MAV_STATE_STANDBY
        else:
            state = mavlink.MAV_STATE_BOOT
        self.send(
            self.mav.heartbeat_encode(
                mavlink.MAV_TYPE_HELICOPTER, mavlink.MAV_AUTOPILOT_PX4, base, int(ap.mode), state
            )
        )

    def _position(self) -> None:
        ap = self.ap
        if not ap.est.initialised:
            return
        t_ms = int(ap.t * 1000) & 0xFFFFFFFF
        p, v = ap.est.pos, ap.est.vel
        lat, lon, alt = ap.geodetic()
        _, _, psi = ap.est.euler()
        hdg = round(math.degrees(psi) % 360.0 * 100) % 36000
        self.send(
            self.mav.global_position_int_encode(
                t_ms, round(lat * 1e7), round(lon * 1e7), round(alt * 1000),
                round(ap.height() * 1000), round(v[0] * 100), round(v[1] * 100),
                round(v[2] * 100), hdg,
            )
        )  # fmt: skip
        self.send(self.mav.local_position_ned_encode(t_ms, *(float(x) for x in p), *(float(x) for x in v)))

    def _attitude(self) -> None:
        ap = self.ap
        if not ap.est.initialised:
            return
        phi, theta, psi = ap.est.euler()
        rates = ap._gyro - ap.est.gyro_bias if hasattr(ap, "_gyro") else np.zeros(3)
        self.send(
            self.mav.attitude_encode(
                int(ap.t * 1000) & 0xFFFFFFFF, phi, theta, psi, *(float(r) for r in rates)
            )
        )

    def _ext_state(self) -> None:
        self.send(
            self.mav.extended_sys_state_encode(mavlink.MAV_VTOL_STATE_UNDEFINED, int(self.ap.landed_state))
        )

    def _mission_current(self) -> None:
        ms = self.ap.mission
        total = len(ms.items)
        state = 0 if total == 0 else (5 if ms.stage == "done" else (2 if self.ap.mode == Mode.MISSION else 4))
        self.send(self.mav.mission_current_encode(min(ms.current, max(total - 1, 0)), total, state, 0))

    def _ack(self, command: int, result: int, addr=None) -> None:
        self.send(self.mav.command_ack_encode(command, result, 0, 0, 0, 0))

    # --- the per-frame poll ------------------------------------------------------------------------
    def _receive(self) -> int:
        """Handle every datagram waiting on the socket; returns the number of GCS heartbeats seen."""
        beats = 0
        while True:
            try:
                data, addr = self.sock.recvfrom(65536)
            except (BlockingIOError, InterruptedError, TimeoutError):
                break
            except OSError:
                break
            if addr not in self.targets:
                self.targets.append(addr)
            parser = self._parsers.get(addr)
            if parser is None:
                parser = mavlink.MAVLink(None, srcSystem=SYSID, srcComponent=COMPID)
                parser.robust_parsing = True
                self._parsers[addr] = parser
            try:
                msgs = parser.parse_buffer(data) or []
            except mavlink.MAVError:
                msgs = []
            for m in msgs:
                self.received += 1
                if m.get_type() == "HEARTBEAT" and m.type == mavlink.MAV_TYPE_GCS:
                    beats += 1
                try:
                    self._handle(m)
                except (ValueError, TypeError, OverflowError) as exc:
                    self._statustext(3, f"bad message {m.get_type()}: {exc}"[:50])
        return beats

    def _flush(self) -> None:
        """Send what the autopilot has queued: reached items, mission progress, status texts."""
        ap = self.ap
        while ap.reached:
            self.send(self.mav.mission_item_reached_encode(ap.reached.popleft()))
        if ap.mission.current != self._last_current:
            self._last_current = ap.mission.current
            self._mission_current()
        while ap.status:
            sev, text = ap.status.popleft()
            self._statustext(sev, text)

    def poll(self) -> None:
        """Read whatever arrived, act on it, send the telemetry now due (simulated time).

        With ``sync`` set, every heartbeat this side sends waits (up to ``sync_timeout`` wall seconds)
        for a ground-station heartbeat, handling whatever the station sends meanwhile: a script's
        commands then take effect at the same simulated time on every run.
        """
        self._receive()
        ap = self.ap
        t = ap.t
        beat = False
        for name, period in RATES.items():
            if t >= self._due[name]:
                self._due[name] = t + period
                getattr(self, "_" + name)()
                beat = beat or name == "heartbeat"
        self._flush()
        if beat and self.sync:
            self._wait_for_gcs()
        up = self._upload
        if up is not None:
            if t - up["t"] > UPLOAD_TIMEOUT:
                self._upload = None
            elif t - up["t_req"] > 0.5:  # the request or its item was lost: ask again
                up["t_req"] = t
                self.send(self.mav.mission_request_int_encode(*up["src"], len(up["items"]), 0))

    def _wait_for_gcs(self) -> None:
        end = time.monotonic() + self.sync_timeout
        while True:
            left = end - time.monotonic()
            if left <= 0:
                return
            r, _, _ = select.select([self.sock], [], [], left)
            if not r:
                return
            got = self._receive()
            self._flush()
            if got:
                return

    def _statustext(self, severity: int, text: str) -> None:
        self.send(self.mav.statustext_encode(severity, text.encode()[:50], 0, 0))

    # --- incoming ----------------------------------------------------------------------------------
    def _handle(self, m) -> None:
        kind = m.get_type()
        if kind in ("COMMAND_LONG", "COMMAND_INT"):
            if m.target_system not in (0, SYSID):
                return
            self._command(m, kind == "COMMAND_INT")
        elif kind == "MISSION_COUNT":
            self._mission_count(m)
        elif kind == "MISSION_ITEM_INT":
            self._mission_item(m)
        elif kind == "MISSION_REQUEST_LIST":
            self.send(self.mav.mission_count_encode(255, 0, len(self.ap.mission.items), 0))
        elif kind == "MISSION_CLEAR_ALL":
            self.ap.set_mission([])
            self.send(self.mav.mission_ack_encode(255, 0, mavlink.MAV_MISSION_ACCEPTED, 0))
        elif kind == "SET_POSITION_TARGET_LOCAL_NED":
            self._offboard(m)

    def _command(self, m, is_int: bool) -> None:
        ap = self.ap
        cmd = m.command
        p = [m.param1, m.param2, m.param3, m.param4]
        result, why = UNSUPPORTED, ""
        if cmd == mavlink.MAV_CMD_COMPONENT_ARM_DISARM:
            force = int(p[1]) == FORCE_MAGIC if math.isfinite(p[1]) else False
            if p[0] == 1.0:
                result, why = ap.arm(force)
            elif p[0] == 0.0:
                result, why = ap.disarm(force)
            else:
                result = DENIED
        elif cmd == mavlink.MAV_CMD_NAV_TAKEOFF:
            alt = m.z if is_int else m.param7
            rel = None
            if math.isfinite(alt) and ap.est.origin is not None:
                home = ap.home_geodetic()
                rel = alt - home[2] if home else None
            result, why = ap.takeoff(rel)
        elif cmd == mavlink.MAV_CMD_NAV_LAND:
            result, why = ap.land()
        elif cmd == mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            result, why = ap.rtl()
        elif cmd == mavlink.MAV_CMD_DO_SET_MODE:
            if not all(math.isfinite(v) for v in p[:3]):
                result = DENIED
            else:
                mode = mode_from(int(p[1]), int(p[2]))
                result, why = (UNSUPPORTED, "mode") if mode is None else ap.set_mode(mode)
        elif cmd == mavlink.MAV_CMD_MISSION_START:
            first = int(p[0]) if math.isfinite(p[0]) else 0
            result, why = ap.mission_start(first)
        if result not in (ACCEPTED, UNSUPPORTED) and why and cmd != mavlink.MAV_CMD_COMPONENT_ARM_DISARM:
            self._statustext(4, f"Command {cmd} denied: {why}")
        self._ack(cmd, result)

    def _mission_count(self, m) -> None:
        if getattr(m, "mission_type", 0) != 0:
            self.send(self.mav.mission_ack_encode(m.get_srcSystem(), m.get_srcComponent(), 3, m.mission_type))
            return
        # as in PX4 an upload is accepted in flight too; the new mission replaces the old at the ack
        if m.count == 0:
            self.ap.set_mission([])
            self.send(self.mav.mission_ack_encode(m.get_srcSystem(), m.get_srcComponent(), 0, 0))
            return
        self._upload = {
            "count": m.count,
            "items": [],
            "t": self.ap.t,
            "t_req": self.ap.t,
            "src": (m.get_srcSystem(), m.get_srcComponent()),
        }
        self.send(self.mav.mission_request_int_encode(*self._upload["src"], 0, 0))

    def _mission_item(self, m) -> None:
        up = self._upload
        if up is None or getattr(m, "mission_type", 0) != 0:
            return
        n = len(up["items"])
        if m.seq != n:
            self.send(self.mav.mission_request_int_encode(*up["src"], n, 0))  # ask again for the one we need
            return
        frame = m.frame
        lat, lon = m.x * 1e-7, m.y * 1e-7
        if frame == M.FRAME_MISSION:
            lat, lon = 0.0, 0.0
        item = M.Item(
            seq=m.seq, command=m.command, frame=frame, params=(m.param1, m.param2, m.param3, m.param4),
            lat=lat, lon=lon, alt=m.z, autocontinue=bool(m.autocontinue),
        )  # fmt: skip
        if item.frame in (M.FRAME_GLOBAL, M.FRAME_GLOBAL_REL):
            item.frame = M.FRAME_GLOBAL_INT if item.frame == M.FRAME_GLOBAL else M.FRAME_GLOBAL_REL_INT
        try:
            M.check_item(item)
        except M.MissionError as exc:
            self._upload = None
            self._statustext(4, f"Mission rejected: {exc}"[:50])
            self.send(self.mav.mission_ack_encode(*up["src"], exc.result, 0))
            return
        up["items"].append(item)
        up["t"] = up["t_req"] = self.ap.t
        if len(up["items"]) < up["count"]:
            self.send(self.mav.mission_request_int_encode(*up["src"], len(up["items"]), 0))
            return
        self._upload = None
        self.ap.set_mission(up["items"])
        self.send(self.mav.mission_ack_encode(*up["src"], mavlink.MAV_MISSION_ACCEPTED, 0))

    def _offboard(self, m) -> None:
        if m.coordinate_frame != mavlink.MAV_FRAME_LOCAL_NED:
            return
        tm = m.type_mask
        pos = None if tm & 0b111 == 0b111 else np.array([m.x, m.y, m.z])
        vel = None if tm & 0b111000 == 0b111000 else np.array([m.vx, m.vy, m.vz])
        yaw = None if tm & (1 << 10) else float(m.yaw)
        if pos is None and vel is None:
            return
        for a in (pos, vel):
            if a is not None and not np.all(np.isfinite(a)):
                return
        self.ap.offboard_setpoint(pos, vel, yaw if yaw is None or math.isfinite(yaw) else None)


__all__ = ["ACCEPTED", "DENIED", "FAILED", "GcsLink", "decode"]
