"""The harness's ground station: one MAVLink UDP endpoint that uploads, arms, starts and watches.

It speaks to the autopilot as QGroundControl or MAVSDK would (the PX4 ground-station protocol: the
mission protocol, COMMAND_LONG with COMMAND_ACK, MAV_CMD_SET_MESSAGE_INTERVAL) and knows nothing of
the autopilot's internals. Everything it receives is written to a telemetry log (pymavlink's
``.tlog``: each frame after a big-endian uint64 time stamp), stamped with the simulated time of its
arrival: the latest ``time_boot_ms`` the autopilot has sent (the PX4 lockstep convention: an
autopilot's boot clock is the simulated clock of the sensor frames it has consumed). Messages that
carry no time of their own (MISSION_ITEM_REACHED, HEARTBEAT, COMMAND_ACK, ...) are thereby placed
in simulated time to within a stream period; the scoring reads them from that log.
"""

from __future__ import annotations

import socket
import time
from pathlib import Path

from heli_sitl.mavlink import mavlink
from heli_sitl.mavlink.tlog import TlogWriter

# the streams the scoring needs, at their rate [us of simulated time] (MAV_CMD_SET_MESSAGE_INTERVAL):
# the estimate at 50 Hz for the estimator metrics, the landed state at 10 Hz for the phases; the
# others at the autopilot's own rates (HEARTBEAT 1 Hz, HOME_POSITION, MISSION_CURRENT)
STREAM_INTERVALS_US = {
    mavlink.MAVLINK_MSG_ID_ATTITUDE: 20000,
    mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 20000,
    mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 100000,
}
# MAV_LANDED_STATE values that mean the vehicle has left the ground
AIRBORNE_STATES = (
    mavlink.MAV_LANDED_STATE_IN_AIR,
    mavlink.MAV_LANDED_STATE_TAKEOFF,
    mavlink.MAV_LANDED_STATE_LANDING,
)
MISSION_STATE_COMPLETE = 5  # MISSION_CURRENT.mission_state (MAVLink MISSION_STATE_COMPLETE)
# messages whose time_boot_ms is the autopilot's clock (the others carry none, or another clock)
_CLOCKED = frozenset(
    {"ATTITUDE", "ATTITUDE_QUATERNION", "LOCAL_POSITION_NED", "GLOBAL_POSITION_INT", "SYSTEM_TIME"}
)


class GroundStation:
    """A ground station on a UDP socket bound to ``127.0.0.1:port`` (0: a free port).

    The autopilot sends its telemetry here; the station answers to whoever sent it the last datagram.
    With ``tlog`` every datagram received is kept in that telemetry log.
    """

    def __init__(self, port: int = 0, tlog: Path | None = None) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        # telemetry comes fast at --speed max: a large buffer, so nothing is dropped while we work
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 8 << 20)
        self.sock.bind(("127.0.0.1", port))
        self.sock.settimeout(0.05)
        self.mav = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
        self.mav.robust_parsing = True
        self.log = TlogWriter(tlog, int(time.time() * 1e6)) if tlog is not None else None
        self.peer: tuple[str, int] | None = None
        self.target = (1, 1)  # the autopilot's system and component ids, from its heartbeat
        self.sim_ms = 0  # the autopilot's clock: the latest time_boot_ms received
        self.beats = 0
        self.armed = False
        self.custom_mode = 0
        self.landed = mavlink.MAV_LANDED_STATE_UNDEFINED
        self.relative_alt_m = 0.0
        self.status: list[str] = []
        self.acks: list = []
        self.mission_msgs: list = []
        self.mission_complete = False
        # every message received, with its simulated time [s] as the telemetry log places it
        # (heli_sitl.harness.record.read_gcs): what the scoring reads without parsing the log again
        self.messages: list[tuple[float, object]] = []

    @property
    def port(self) -> int:
        return self.sock.getsockname()[1]

    def close(self) -> None:
        self.sock.close()
        if self.log is not None:
            self.log.close()

    def send(self, msg) -> None:
        if self.peer is not None:
            self.sock.sendto(msg.pack(self.mav), self.peer)

    def pump(self, wall: float = 0.05, until_beat: bool = False, until=None) -> int:
        """Handle what arrives for up to ``wall`` seconds, or until a heartbeat (``until_beat``) or
        until ``until()`` is true; returns the autopilot heartbeats seen."""
        end = time.monotonic() + wall
        beats = 0
        while True:
            try:
                data, addr = self.sock.recvfrom(65536)
            except TimeoutError:
                return beats
            self.peer = addr
            msgs = self.mav.parse_buffer(data) or []
            for m in msgs:
                k = m.get_type()
                if k == "BAD_DATA":
                    continue
                if k in _CLOCKED:
                    self.sim_ms = max(self.sim_ms, m.time_boot_ms)
                self.messages.append((self.sim_ms / 1000.0, m))
                if k == "HEARTBEAT":
                    if m.type == mavlink.MAV_TYPE_GCS:
                        continue  # another ground station's beat, relayed
                    beats += 1
                    self.beats += 1
                    self.target = (m.get_srcSystem(), m.get_srcComponent())
                    self.armed = bool(m.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
                    self.custom_mode = m.custom_mode
                elif k == "GLOBAL_POSITION_INT":
                    self.relative_alt_m = m.relative_alt / 1000.0
                elif k == "EXTENDED_SYS_STATE":
                    self.landed = m.landed_state
                elif k == "STATUSTEXT":
                    self.status.append(m.text)
                elif k == "COMMAND_ACK":
                    self.acks.append(m)
                elif k in ("MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK"):
                    self.mission_msgs.append(m)
                elif k == "MISSION_CURRENT" and getattr(m, "mission_state", 0) == MISSION_STATE_COMPLETE:
                    self.mission_complete = True
            if self.log is not None:
                self.log.write(self.sim_ms * 1000, data)
            if time.monotonic() > end or (until_beat and beats) or (until is not None and until()):
                return beats

    @property
    def airborne(self) -> bool:
        """The vehicle has left the ground, as its landed state (or, without one, its height) says."""
        if self.landed != mavlink.MAV_LANDED_STATE_UNDEFINED:
            return self.landed in AIRBORNE_STATES
        return self.relative_alt_m > 0.5

    def heartbeat(self) -> None:
        self.send(self.mav.heartbeat_encode(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0))

    def next_beat(self, timeout: float = 10.0) -> bool:
        """Wait up to ``timeout`` wall seconds for the autopilot's next heartbeat (an autopilot run
        with heartbeat synchronisation waits for ours in turn)."""
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if self.pump(0.05, until_beat=True):
                return True
        return False

    def command(self, cmd: int, *params: float, retries: int = 5) -> int | None:
        """COMMAND_LONG, re-sent with the confirmation counting up until acknowledged; the result,
        or None without an answer."""
        p = [*params, *([0.0] * (7 - len(params)))]
        for confirmation in range(retries):
            self.acks.clear()
            self.send(self.mav.command_long_encode(*self.target, cmd, confirmation, *p))
            end = time.monotonic() + 1.0
            while time.monotonic() < end:
                self.pump(0.05, until=lambda: bool(self.acks))
                for a in self.acks:
                    if a.command == cmd:
                        return a.result
        return None

    def request_streams(self, intervals_us: dict[int, int] = STREAM_INTERVALS_US) -> dict[int, int | None]:
        """MAV_CMD_SET_MESSAGE_INTERVAL for each stream; the result of each (None: no answer)."""
        return {
            mid: self.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, float(mid), float(us), retries=2)
            for mid, us in intervals_us.items()
        }

    def upload(self, items, timeout: float = 10.0) -> tuple[bool, str]:
        """The mission protocol (MISSION_COUNT, MISSION_REQUEST_INT, MISSION_ITEM_INT, MISSION_ACK);
        (accepted, why not)."""
        self.mission_msgs.clear()
        self.send(self.mav.mission_count_encode(*self.target, len(items), 0))
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            self.pump(0.05, until=lambda: bool(self.mission_msgs))
            while self.mission_msgs:
                m = self.mission_msgs.pop(0)
                if m.get_type() == "MISSION_ACK":
                    if m.type == mavlink.MAV_MISSION_ACCEPTED:
                        return True, ""
                    name = mavlink.enums["MAV_MISSION_RESULT"][m.type].name
                    return False, f"mission refused: {name} ({'; '.join(self.status[-2:])})"
                if not 0 <= m.seq < len(items):
                    continue
                it = items[m.seq]
                self.send(
                    self.mav.mission_item_int_encode(
                        *self.target, it.seq, it.frame, it.command, 1 if it.seq == 0 else 0,
                        int(it.autocontinue), *it.params, round(it.lat * 1e7), round(it.lon * 1e7), it.alt, 0,
                    )
                )  # fmt: skip
        return False, "mission upload timed out"
