"""The GCS link over UDP: telemetry streams, commands, missions, parameters (docs/gcs.md).

Binds to loopback (``127.0.0.1:18570 + instance`` by default, PX4's SITL GCS port), sends to
``127.0.0.1:14550`` (ground stations) and ``127.0.0.1:14540`` (APIs) and to whoever has talked to it,
so several ground stations are served at once. System id 1, component id 1 (the autopilot),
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
from autopilot.estimator import P0, V0
from autopilot.mavframe import Framer
from autopilot.modes import Mode, decode, mode_from
from autopilot.params import BY_NAME, TABLE, ParamError

SYSID, COMPID = 1, 1
# telemetry streams: name -> (MAVLink message id, default period [s of simulated time]; 0 = on request)
STREAMS: dict[str, tuple[int, float]] = {
    "heartbeat": (0, 1.0),
    "sys_status": (1, 1.0),
    "gps_raw": (24, 0.2),
    "attitude": (30, 0.1),
    "attitude_quaternion": (31, 0.1),
    "local_position": (32, 0.1),
    "global_position": (33, 0.1),
    "mission_current": (42, 1.0),
    "vfr_hud": (74, 0.25),
    "battery": (147, 1.0),
    "autopilot_version": (148, 0.0),
    "home": (242, 1.0),
    "ext_state": (245, 1.0),
}
BY_ID = {mid: name for name, (mid, _) in STREAMS.items()}
# an upload is abandoned after UPLOAD_TIMEOUT s of simulated time AND UPLOAD_TIMEOUT_WALL_S wall seconds
# without an item; a request is repeated after 0.5 s simulated AND 0.25 s wall: ground stations answer in
# wall time, which is far apart in simulated time at --speed max
UPLOAD_TIMEOUT = 5.0
UPLOAD_TIMEOUT_WALL_S = 2.5
# a GCS link is lost after COM_DL_LOSS_T of simulated time AND this many wall seconds without a GCS
# heartbeat: ground stations beat at 1 Hz of wall time, which is far apart in simulated time at --speed max
LINK_LOSS_WALL_S = 3.0
# work per sensor frame, so that a flood from ground stations cannot stall the lockstep loop: at most
# DATAGRAM_BUDGET datagrams read per frame (the rest wait in the socket buffer; beyond it the kernel drops
# them), and a requested parameter list streamed PARAMS_PER_FRAME values a frame, requests arriving
# while it streams coalesced into one more pass
DATAGRAM_BUDGET = 16
PARAMS_PER_FRAME = 1
SENSOR_TIMEOUT = 1.0  # s (simulated) without a sample before a sensor is reported unhealthy
# SYS_STATUS sensor bits this vehicle has: gyro, accel, mag, baro, GPS; and the pre-arm bit
S_GYRO, S_ACCEL, S_MAG, S_BARO, S_GPS = 1, 2, 4, 8, 32
S_PREARM = 0x10000000
SENSORS = {"imu": S_GYRO | S_ACCEL, "mag": S_MAG, "baro": S_BARO, "gps": S_GPS}
CAPABILITIES = (
    mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_INT
    | mavlink.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
    | mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
    | mavlink.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
    | mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2
)  # fmt: skip
PARAM_REAL32 = mavlink.MAV_PARAM_TYPE_REAL32
OFFBOARD_FRAMES = (
    mavlink.MAV_FRAME_LOCAL_NED, mavlink.MAV_FRAME_LOCAL_OFFSET_NED, mavlink.MAV_FRAME_BODY_NED,
    mavlink.MAV_FRAME_BODY_OFFSET_NED,
)  # fmt: skip
NAMES = [p.name for p in TABLE]
# the streams sent several times a second, framed without pymavlink's message objects
ATTITUDE = Framer(mavlink.MAVLink_attitude_message)
ATTITUDE_QUATERNION = Framer(mavlink.MAVLink_attitude_quaternion_message)
LOCAL_POSITION_NED = Framer(mavlink.MAVLink_local_position_ned_message)
GLOBAL_POSITION_INT = Framer(mavlink.MAVLink_global_position_int_message)
GPS_RAW_INT = Framer(mavlink.MAVLink_gps_raw_int_message)
VFR_HUD = Framer(mavlink.MAVLink_vfr_hud_message)


class GcsLink:
    """MAVLink over UDP between the autopilot and ground stations; ``poll`` once per sensor frame."""

    def __init__(
        self, ap: Autopilot, bind: tuple[str, int] = ("127.0.0.1", 18570),
        targets: tuple[tuple[str, int], ...] = (("127.0.0.1", 14550),), sync: bool = False,
        sync_timeout: float = 2.0, signing_key: bytes | None = None,
    ) -> None:  # fmt: skip
        self.ap = ap
        self.sync = sync
        self.sync_timeout = sync_timeout
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(bind)
        self.sock.setblocking(False)
        # asked every sensor frame whether a datagram waits: a poll answers without raising, where an
        # empty non-blocking recvfrom raises BlockingIOError (twice the cost)
        self._poller = select.poll()
        self._poller.register(self.sock, select.POLLIN)
        self.targets: list[tuple[str, int]] = list(targets)
        self.mav = mavlink.MAVLink(None, srcSystem=SYSID, srcComponent=COMPID)
        self.mav.robust_parsing = True
        self.key = signing_key
        self.rejected = 0  # GCS messages ignored: unsigned or wrongly signed (with a key configured)
        self.datagrams = 0
        self.bad = 0  # malformed bytes and bad CRCs, as the parser reports them
        if signing_key is not None:
            if len(signing_key) != 32:
                raise ValueError("the MAVLink 2 signing key must be 32 bytes (64 hex digits)")
            self.mav.signing.secret_key = signing_key
            self.mav.signing.sign_outgoing = True
            # MAVLink 2 signing timestamps: 10 us units since 2015-01-01 (a wall-clock reading, as the
            # protocol asks, so a restarted autopilot never repeats one)
            self.mav.signing.timestamp = int((time.time() - 1420070400) * 1e5)
        self._parsers: dict[tuple[str, int], mavlink.MAVLink] = {}
        self.period = {name: per for name, (_, per) in STREAMS.items()}
        self._due = dict.fromkeys(STREAMS, 0.0)
        self._next_due = 0.0  # the earliest of the due times (simulated s)
        self._after_ack: list[str] = []
        self._gcs_beat: tuple[float, float] | None = None  # (simulated, wall) time of the last GCS beat
        self.gps_raw = None  # the last HIL_GPS (fix, accuracy, satellites) for GPS_RAW_INT
        self._upload: dict | None = None
        self._last_current = -1
        self.received = 0
        # where answers go: the sender of the message being handled (None: every station)
        self._reply_to: tuple[str, int] | None = None
        self._param_next: int | None = None  # the next index of the parameter list being streamed
        self._param_to: set[tuple[str, int]] = set()  # the stations it streams to
        self._param_then: set[tuple[str, int]] = set()  # stations that asked meanwhile: one more pass
        self.deferred = 0  # polls that left datagrams waiting (the budget was used up)

    @property
    def port(self) -> int:
        return self.sock.getsockname()[1]

    # --- sending -----------------------------------------------------------------------------------
    def send(self, msg) -> None:
        """To every ground station; while a message is handled, to its sender only (the answer)."""
        self._send_bytes(msg.pack(self.mav))

    def _send_fields(self, framer: Framer, *fields) -> None:
        """:meth:`send` of a message given by its fields: framed directly (the same bytes as pymavlink's)
        on an unsigned link, packed by pymavlink when signing."""
        if self.mav.signing.sign_outgoing:
            self.send(framer.message(*fields))
        else:
            self._send_bytes(framer.pack(self.mav, *fields))

    def _send_bytes(self, buf: bytes) -> None:
        """One framed message out; the link's sequence number then counts on (packing only reads it,
        and ground stations count the gaps as lost packets)."""
        mav = self.mav
        mav.seq = (mav.seq + 1) % 256
        for addr in (self._reply_to,) if self._reply_to is not None else self.targets:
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

    def _t_ms(self) -> int:
        return int(self.ap.t * 1000) & 0xFFFFFFFF

    def _global_position(self) -> None:
        ap = self.ap
        if not ap.est.initialised or ap.est.origin is None:
            return
        v = ap.est.vel
        lat, lon, alt = ap.geodetic()
        _, _, psi = ap.est.euler()
        hdg = round(math.degrees(psi) % 360.0 * 100) % 36000
        self._send_fields(
            GLOBAL_POSITION_INT, self._t_ms(), round(lat * 1e7), round(lon * 1e7), round(alt * 1000),
            round(ap.height() * 1000), round(v[0] * 100), round(v[1] * 100), round(v[2] * 100), hdg,
        )  # fmt: skip

    def _local_position(self) -> None:
        ap = self.ap
        if not ap.est.initialised:
            return
        x = ap.est.x.tolist()
        self._send_fields(LOCAL_POSITION_NED, self._t_ms(), *x[P0 : P0 + 3], *x[V0 : V0 + 3])

    def _attitude_quaternion(self) -> None:
        ap = self.ap
        if not ap.est.initialised:
            return
        rates = ap._gyro - ap.est.gyro_bias if hasattr(ap, "_gyro") else np.zeros(3)
        q = ap.est.q.tolist()  # w, x, y, z: body to NED
        self._send_fields(ATTITUDE_QUATERNION, self._t_ms(), *q, *rates.tolist())

    def sensor_bits(self) -> tuple[int, int, int]:
        """SYS_STATUS (present, enabled, health): a sensor is healthy while its samples arrive."""
        ap = self.ap
        present = S_GYRO | S_ACCEL | S_MAG | S_BARO | S_GPS
        health = 0
        for name, bits in SENSORS.items():
            if ap.t - ap.sensor_t[name] <= SENSOR_TIMEOUT:
                health |= bits
        if not ap.prearm():
            health |= S_PREARM
        return present | S_PREARM, present | S_PREARM, health

    def _sys_status(self) -> None:
        present, enabled, health = self.sensor_bits()
        # no battery is modelled: voltage, current and remaining are "unknown" as MAVLink spells it
        self.send(self.mav.sys_status_encode(present, enabled, health, 0, 0xFFFF, -1, -1, 0, 0, 0, 0, 0, 0))

    def _gps_raw(self) -> None:
        g = self.gps_raw
        if g is None:
            return
        self._send_fields(
            GPS_RAW_INT, g.time_usec, g.fix_type, g.lat, g.lon, g.alt, g.eph, g.epv, g.vel, g.cog,
            g.satellites_visible,
        )  # fmt: skip

    def _vfr_hud(self) -> None:
        ap = self.ap
        if not ap.est.initialised:
            return
        v = ap.est.vel
        _, _, psi = ap.est.euler()
        gs = float(math.hypot(v[0], v[1]))
        # no airspeed sensor: airspeed 0; throttle: main-rotor thrust from the collective, 50 % = hover
        col0 = ap.ctl.col0
        thrust = (col0 - float(ap.controls[2])) / (col0 - ap.col_hover) if ap.armed else 0.0
        throttle = round(50.0 * thrust)
        alt = ap.geodetic()[2]
        hdg = round(math.degrees(psi)) % 360
        self._send_fields(VFR_HUD, 0.0, gs, hdg, max(0, min(100, throttle)), alt, -float(v[2]))

    def _battery(self) -> None:
        # an engine-driven helicopter: the avionics battery is not modelled, so every value is unknown
        self.send(
            self.mav.battery_status_encode(
                0, mavlink.MAV_BATTERY_FUNCTION_AVIONICS, mavlink.MAV_BATTERY_TYPE_UNKNOWN, 0x7FFF,
                [0xFFFF] * 10, -1, -1, -1, -1,
            )
        )  # fmt: skip

    def _home(self) -> None:
        ap = self.ap
        h = ap.home_geodetic()
        if h is None:
            return
        hn = ap.home if ap.home is not None else ap.est.pos
        self.send(
            self.mav.home_position_encode(
                round(h[0] * 1e7), round(h[1] * 1e7), round(h[2] * 1000), *(float(x) for x in hn),
                [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0,
            )
        )  # fmt: skip

    def _autopilot_version(self) -> None:
        self.send(
            self.mav.autopilot_version_encode(
                CAPABILITIES, 0x01000000, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0, 1, [0] * 18,
            )
        )  # fmt: skip

    def _attitude(self) -> None:
        ap = self.ap
        if not ap.est.initialised:
            return
        phi, theta, psi = ap.est.euler()
        rates = ap._gyro - ap.est.gyro_bias if hasattr(ap, "_gyro") else np.zeros(3)
        self._send_fields(ATTITUDE, int(ap.t * 1000) & 0xFFFFFFFF, phi, theta, psi, *rates.tolist())

    def _ext_state(self) -> None:
        self.send(
            self.mav.extended_sys_state_encode(mavlink.MAV_VTOL_STATE_UNDEFINED, int(self.ap.landed_state))
        )

    def _mission_current(self) -> None:
        ms = self.ap.mission
        total = len(ms.items)
        state = 0 if total == 0 else (5 if ms.stage == "done" else (2 if self.ap.mode == Mode.MISSION else 4))
        self.send(self.mav.mission_current_encode(min(ms.current, max(total - 1, 0)), total, state, 0))

    def _ack(self, command: int, result: int, src: tuple[int, int] = (0, 0)) -> None:
        self.send(self.mav.command_ack_encode(command, result, 0, 0, *src))

    # --- the per-frame poll ------------------------------------------------------------------------
    def _receive(self) -> int:
        """Handle the datagrams waiting on the socket, at most DATAGRAM_BUDGET; returns the number of
        GCS heartbeats seen."""
        beats = 0
        if not self._poller.poll(0):
            return beats
        for n in range(DATAGRAM_BUDGET + 1):
            if n == DATAGRAM_BUDGET:
                self.deferred += 1
                break
            try:
                data, addr = self.sock.recvfrom(65536)
            except (BlockingIOError, InterruptedError, TimeoutError):
                break
            except OSError:
                break
            self.datagrams += 1
            if addr not in self.targets:
                self.targets.append(addr)
            parser = self._parsers.get(addr)
            if parser is None:
                parser = mavlink.MAVLink(None, srcSystem=SYSID, srcComponent=COMPID)
                parser.robust_parsing = True
                if self.key is not None:
                    parser.signing.secret_key = self.key
                    parser.signing.allow_unsigned_callback = lambda mav, msg_id: False
                self._parsers[addr] = parser
            try:
                msgs = parser.parse_buffer(data) or []
            except mavlink.MAVError:
                msgs = []
            for m in msgs:
                if m.get_type() == "BAD_DATA":
                    if self.key is not None and "signature" in str(getattr(m, "reason", "")):
                        self.rejected += 1
                    else:
                        self.bad += 1
                    continue
                self.received += 1
                if m.get_type() == "HEARTBEAT" and m.type == mavlink.MAV_TYPE_GCS:
                    beats += 1
                    self._gcs_beat = (self.ap.t, time.monotonic())
                    self.ap.gcs_link(lost=False)
                self._reply_to = addr
                try:
                    self._handle(m)
                except Exception as exc:  # a bad GCS message must never stop the flight
                    self.bad += 1
                    self._statustext(3, f"bad message {m.get_type()}: {exc}"[:50])
                finally:
                    self._reply_to = None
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
        if t >= self._next_due:
            nxt = math.inf
            for name, period in self.period.items():
                if period <= 0:
                    continue
                if t >= self._due[name]:
                    self._due[name] = t + period
                    getattr(self, "_" + name)()
                    beat = beat or name == "heartbeat"
                nxt = min(nxt, self._due[name])
            self._next_due = nxt
        hb = self._gcs_beat
        if hb is not None and not ap.gcs_lost and t - hb[0] > ap.params["COM_DL_LOSS_T"]:
            if time.monotonic() - hb[1] > LINK_LOSS_WALL_S:
                ap.gcs_link(lost=True)
        if self._param_next is not None:
            self._stream_params()
        if ap.reached or ap.status or ap.mission.current != self._last_current:  # (most frames: nothing)
            self._flush()
        if beat and self.sync:
            self._wait_for_gcs()
        up = self._upload
        if up is not None:
            wall = time.monotonic()
            if t - up["t"] > UPLOAD_TIMEOUT and wall - up["wall"] > UPLOAD_TIMEOUT_WALL_S:
                self._upload = None
            elif t - up["t_req"] > 0.5 and wall - up["wall_req"] > 0.25:  # request or item lost: again
                up["t_req"], up["wall_req"] = t, wall
                self._reply_to = up["addr"]
                self.send(self.mav.mission_request_int_encode(*up["src"], len(up["items"]), 0))
                self._reply_to = None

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
    def _for_us(self, m) -> bool:
        ts = getattr(m, "target_system", 0)
        tc = getattr(m, "target_component", 0)
        return ts in (0, SYSID) and tc in (0, COMPID)

    def _handle(self, m) -> None:
        kind = m.get_type()
        if kind == "TIMESYNC":
            if m.tc1 == 0:  # a request: answer with our clock (simulated time) [ns]
                self.send(self.mav.timesync_encode(int(self.ap.t * 1e9), m.ts1))
            return
        if kind == "HEARTBEAT" or not self._for_us(m):
            return
        src = (m.get_srcSystem(), m.get_srcComponent())
        if kind in ("COMMAND_LONG", "COMMAND_INT"):
            self._command(m, kind == "COMMAND_INT")
        elif kind == "MISSION_COUNT":
            self._mission_count(m)
        elif kind == "MISSION_ITEM_INT":
            self._mission_item(m)
        elif kind == "MISSION_REQUEST_LIST":
            n = len(self.ap.mission.items) if m.mission_type == 0 else 0  # no fence, no rally points
            self.send(self.mav.mission_count_encode(*src, n, m.mission_type))
        elif kind in ("MISSION_REQUEST_INT", "MISSION_REQUEST"):
            self._mission_send_item(m, src)
        elif kind == "MISSION_CLEAR_ALL":
            if m.mission_type == 0:
                self.ap.set_mission([])
            self.send(self.mav.mission_ack_encode(*src, mavlink.MAV_MISSION_ACCEPTED, m.mission_type))
        elif kind == "MISSION_SET_CURRENT":
            result, why = self.ap.mission_set_current(m.seq)
            if result != ACCEPTED:
                self._statustext(4, f"Set current denied: {why}")
            self._mission_current()
        elif kind == "SET_POSITION_TARGET_LOCAL_NED":
            self._offboard(m)
        elif kind == "PARAM_REQUEST_LIST":
            if self._param_next is None:
                self._param_next, self._param_to = 0, {self._reply_to}
            else:
                self._param_then.add(self._reply_to)
        elif kind == "PARAM_REQUEST_READ":
            self._param_read(m)
        elif kind == "PARAM_SET":
            self._param_set(m)

    # --- parameters --------------------------------------------------------------------------------
    def _stream_params(self) -> None:
        """Send the next PARAMS_PER_FRAME values of a requested parameter list to who asked for it."""
        if self._param_next is None:
            return
        end = min(self._param_next + PARAMS_PER_FRAME, len(NAMES))
        for addr in self._param_to:
            self._reply_to = addr
            for i in range(self._param_next, end):
                self._param_value(i)
        self._reply_to = None
        self._param_next = end
        if end == len(NAMES):
            self._param_next = 0 if self._param_then else None
            self._param_to, self._param_then = self._param_then, set()

    def _param_value(self, i: int) -> None:
        name = NAMES[i]
        self.send(
            self.mav.param_value_encode(name.encode(), self.ap.params[name], PARAM_REAL32, len(NAMES), i)
        )

    @staticmethod
    def _param_name(raw) -> str:
        if isinstance(raw, bytes):
            raw = raw.decode("ascii", "replace")
        return raw.split("\x00", 1)[0]

    def _param_read(self, m) -> None:
        name = self._param_name(m.param_id)
        if m.param_index >= 0:
            if m.param_index < len(NAMES):
                self._param_value(m.param_index)
            return
        if name in NAMES:
            self._param_value(NAMES.index(name))
        else:
            self._statustext(4, f"Unknown parameter {name}"[:50])

    def _param_set(self, m) -> None:
        """PARAM_SET: range-checked; the PARAM_VALUE echo carries the value in force (old one if refused)."""
        name = self._param_name(m.param_id)
        if name not in NAMES:
            self._statustext(4, f"Unknown parameter {name}"[:50])
            return
        try:
            self.ap.params.set(name, float(m.param_value))
        except ParamError as exc:
            self._statustext(4, f"Param refused: {exc}"[:50])
        sender, self._reply_to = self._reply_to, None  # the echo to every station: all see the change
        self._param_value(NAMES.index(name))
        self._reply_to = sender

    # --- mission download --------------------------------------------------------------------------
    def _mission_send_item(self, m, src) -> None:
        if m.mission_type != 0:
            self.send(self.mav.mission_ack_encode(*src, mavlink.MAV_MISSION_UNSUPPORTED, m.mission_type))
            return
        items = self.ap.mission.items
        if not 0 <= m.seq < len(items):
            self.send(self.mav.mission_ack_encode(*src, mavlink.MAV_MISSION_INVALID_SEQUENCE, 0))
            return
        it = items[m.seq]
        self.send(
            self.mav.mission_item_int_encode(
                *src, it.seq, it.frame, it.command, int(m.seq == self.ap.mission.current),
                int(it.autocontinue), *it.params, round(it.lat * 1e7), round(it.lon * 1e7), it.alt, 0,
            )
        )  # fmt: skip

    def _command(self, m, is_int: bool) -> None:
        """One COMMAND_LONG or COMMAND_INT: always answered with a COMMAND_ACK (NaN: unchanged)."""
        cmd = m.command
        try:
            result, why = self._run_command(m, is_int)
        except (ValueError, OverflowError) as exc:  # absurd parameters (e.g. inf where an int goes)
            result, why = DENIED, str(exc)
        if result not in (ACCEPTED, UNSUPPORTED) and why and cmd != mavlink.MAV_CMD_COMPONENT_ARM_DISARM:
            self._statustext(4, f"Command {cmd} denied: {why}")
        self._ack(cmd, result, (m.get_srcSystem(), m.get_srcComponent()))
        while self._after_ack:
            getattr(self, "_" + self._after_ack.pop(0))()

    def _position_param(self, m, is_int: bool) -> tuple[float, float, float]:
        """(lat, lon [deg], alt [m]) of params 5-7: degE7 integers in COMMAND_INT."""
        if is_int:
            return m.x * 1e-7, m.y * 1e-7, m.z
        return m.param5, m.param6, m.param7

    def _run_command(self, m, is_int: bool) -> tuple[int, str]:
        ap = self.ap
        cmd = m.command
        p = [m.param1, m.param2, m.param3, m.param4]
        if cmd == mavlink.MAV_CMD_COMPONENT_ARM_DISARM:
            force = int(p[1]) == FORCE_MAGIC if math.isfinite(p[1]) else False
            if p[0] == 1.0:
                return ap.arm(force)
            if p[0] == 0.0:
                return ap.disarm(force)
            return DENIED, "param1 must be 0 or 1"
        if cmd == mavlink.MAV_CMD_NAV_TAKEOFF:
            alt = m.z if is_int else m.param7
            rel = None
            if math.isfinite(alt) and ap.est.origin is not None:
                home = ap.home_geodetic()
                rel = alt - home[2] if home else None
            if rel is not None and rel > BY_NAME["MIS_TAKEOFF_ALT"].hi:
                return DENIED, f"takeoff altitude {rel:.0f} m above home out of range"
            return ap.takeoff(rel)
        if cmd == mavlink.MAV_CMD_NAV_LAND:
            return ap.land()
        if cmd == mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            return ap.rtl()
        if cmd == mavlink.MAV_CMD_DO_SET_MODE:
            if not math.isfinite(p[1]):  # main mode NaN: unchanged
                return ACCEPTED, ""
            sub = int(p[2]) if math.isfinite(p[2]) else decode(int(ap.mode))[1]
            mode = mode_from(int(p[1]), sub)
            return (UNSUPPORTED, "mode") if mode is None else ap.set_mode(mode)
        if cmd == mavlink.MAV_CMD_MISSION_START:
            first = int(p[0]) if math.isfinite(p[0]) else 0
            return ap.mission_start(first)
        if cmd == mavlink.MAV_CMD_DO_SET_MISSION_CURRENT:
            return ap.mission_set_current(int(p[0])) if math.isfinite(p[0]) else (ACCEPTED, "")
        if cmd == mavlink.MAV_CMD_DO_CHANGE_SPEED:
            return ap.change_speed(p[1])
        if cmd == mavlink.MAV_CMD_DO_REPOSITION:
            return self._reposition(m, is_int)
        if cmd == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL:
            return self._set_interval(p[0], p[1])
        if cmd == mavlink.MAV_CMD_REQUEST_MESSAGE:
            return self._request(p[0])
        if cmd == mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            self._after_ack.append("autopilot_version")
            return ACCEPTED, ""
        return UNSUPPORTED, ""

    def _reposition(self, m, is_int: bool) -> tuple[int, str]:
        ap = self.ap
        if ap.est.origin is None:
            return DENIED, "no position"
        lat, lon, alt = self._position_param(m, is_int)
        cur = ap.geodetic()
        lat = lat if math.isfinite(lat) and not (is_int and m.x == 0) else cur[0]
        lon = lon if math.isfinite(lon) and not (is_int and m.y == 0) else cur[1]
        alt = alt if math.isfinite(alt) else cur[2]
        if not (-90.0 <= lat <= 90.0 and -180.0 <= lon <= 180.0):
            return DENIED, "latitude/longitude out of range"
        from heli_sitl.model.frames import geodetic_to_ned

        ned = np.array(geodetic_to_ned(lat, lon, alt, *ap.est.origin))
        yaw = math.radians(m.param4) if math.isfinite(m.param4) else None
        if math.isfinite(m.param1) and m.param1 > 0:
            res = ap.change_speed(m.param1)
            if res[0] != ACCEPTED:
                return res
        return ap.reposition(ned, yaw)

    def _set_interval(self, msg_id: float, interval_us: float) -> tuple[int, str]:
        """MAV_CMD_SET_MESSAGE_INTERVAL: -1 off, 0 default, else the period [us of simulated time]."""
        if not (math.isfinite(msg_id) and math.isfinite(interval_us)):
            return DENIED, "NaN message id or interval"
        name = BY_ID.get(int(msg_id))
        if name is None:
            return DENIED, f"message {int(msg_id)} not streamed"
        if interval_us == -1:
            self.period[name] = 0.0
        elif interval_us == 0:
            self.period[name] = STREAMS[name][1]
        elif interval_us < 1000 or interval_us > 60e6:  # 1 kHz .. once a minute
            return DENIED, "interval out of range"
        else:
            self.period[name] = interval_us * 1e-6
        self._due[name] = self.ap.t
        self._next_due = min(self._next_due, self.ap.t)
        return ACCEPTED, ""

    def _request(self, msg_id: float) -> tuple[int, str]:
        """MAV_CMD_REQUEST_MESSAGE: one message now."""
        if not math.isfinite(msg_id):
            return DENIED, "NaN message id"
        name = BY_ID.get(int(msg_id))
        if name is None:
            return DENIED, f"message {int(msg_id)} not available"
        self._after_ack.append(name)  # sent after the COMMAND_ACK, as the protocol orders them
        return ACCEPTED, ""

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
            "wall": time.monotonic(),
            "wall_req": time.monotonic(),
            "src": (m.get_srcSystem(), m.get_srcComponent()),
            "addr": self._reply_to,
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
        up["wall"] = up["wall_req"] = time.monotonic()
        if len(up["items"]) < up["count"]:
            self.send(self.mav.mission_request_int_encode(*up["src"], len(up["items"]), 0))
            return
        self._upload = None
        self.ap.set_mission(up["items"])
        self.send(self.mav.mission_ack_encode(*up["src"], mavlink.MAV_MISSION_ACCEPTED, 0))

    def _offboard(self, m) -> None:
        """SET_POSITION_TARGET_LOCAL_NED by its type_mask, in the local or the body (heading) frames.

        MAV_FRAME_LOCAL_NED: NED about the origin. MAV_FRAME_BODY_NED: positions as in LOCAL_NED,
        velocities along the vehicle's heading (x forward, y right, z down). The OFFSET frames:
        positions relative to the vehicle (LOCAL_OFFSET_NED in NED, BODY_OFFSET_NED along the heading).
        """
        frame = m.coordinate_frame
        if frame not in OFFBOARD_FRAMES:
            return
        tm = m.type_mask
        pos = None if tm & 0b111 == 0b111 else np.array([m.x, m.y, m.z], dtype=float)
        vel = None if tm & 0b111000 == 0b111000 else np.array([m.vx, m.vy, m.vz], dtype=float)
        yaw = None if tm & (1 << 10) else float(m.yaw)
        if pos is None and vel is None:
            return
        for a in (pos, vel):
            if a is not None and not np.all(np.isfinite(a)):
                return
        psi = self.ap.est.euler()[2]
        c, s_ = math.cos(psi), math.sin(psi)
        heading = np.array([[c, -s_, 0.0], [s_, c, 0.0], [0.0, 0.0, 1.0]])  # heading frame -> NED
        body = frame in (mavlink.MAV_FRAME_BODY_NED, mavlink.MAV_FRAME_BODY_OFFSET_NED)
        if vel is not None and body:
            vel = heading @ vel
        if pos is not None and frame == mavlink.MAV_FRAME_BODY_OFFSET_NED:
            pos = self.ap.est.pos + heading @ pos
        elif pos is not None and frame == mavlink.MAV_FRAME_LOCAL_OFFSET_NED:
            pos = self.ap.est.pos + pos
        self.ap.offboard_setpoint(pos, vel, yaw if yaw is None or math.isfinite(yaw) else None)


__all__ = ["ACCEPTED", "DENIED", "FAILED", "GcsLink", "decode"]
