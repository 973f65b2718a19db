"""The GCS link over UDP: the socket, the per-frame poll, the dispatch of what ground stations send.

Binds to loopback (``127.0.0.1:18570 + instance`` by default, PX4's SITL GCS port), sends to
``127.0.0.1:14550`` (ground stations) and ``127.0.0.1:14540`` (APIs) and to whoever has talked to it,
so several ground stations are served at once. System id 1, component id 1 (the autopilot),
MAV_TYPE_HELICOPTER, MAV_AUTOPILOT_PX4. Telemetry rates are in simulated time: the link is polled
once per sensor frame with the simulated time; what it sends follows the flight at any simulation
speed (the wall clock bounds only the optional heartbeat synchronisation wait, ``sync``).

Who is served: the configured targets always; besides them, every address a message was accepted
from (with signing on: a message signed with the key, in its stream's order), at most PEERS_MAX of
them, each dropped PEER_EXPIRY_S wall seconds after the last message accepted from it. Garbage,
unsigned or replayed frames make no address a peer, so they get nothing back.

The data link counts as PX4's does (``mavlink_receiver``, ``handle_message_heartbeat``; commander's
data-link check against ``COM_DL_LOSS_T``): a HEARTBEAT whose type is MAV_TYPE_GCS, from any system,
keeps the GCS link alive; heartbeats of other types (a companion computer, a camera) do not.
"""

from __future__ import annotations

import math
import select
import socket
import time
from collections import Counter

import numpy as np

from autopilot.core import Autopilot
from autopilot.gcs import commands, logs, missions, params, setpoints, streams
from autopilot.ulog import ULogBuffer
from heli_sitl.mavlink import mavlink
from heli_sitl.mavlink.framing import FieldError, Framer, frame_message
from heli_sitl.mavlink.signing import Signing
from heli_sitl.mavlink.stream import decode_frame, split

SYSID, COMPID = 1, 1
# a GCS link is lost after COM_DL_LOSS_T of simulated time AND this many wall seconds without a GCS
# heartbeat: ground stations beat at 1 Hz of wall time, which is far apart in simulated time at --speed max
LINK_LOSS_WALL_S = 3.0
# work per sensor frame, so that a flood from ground stations cannot stall the lockstep loop: at most
# DATAGRAM_BUDGET datagrams read per frame (the rest wait in the socket buffer; beyond it the kernel drops
# them), a requested parameter list streamed a value a frame (``params``)
DATAGRAM_BUDGET = 16
FAST_PERIOD = 0.05  # [s] streams faster than this keep their rate against the frame period
# stations served beside the configured targets: the addresses messages were accepted from, at most
# PEERS_MAX (the one heard from longest ago makes room), each until PEER_EXPIRY_S wall seconds of silence
# (ground stations send a heartbeat a wall second)
PEERS_MAX = 8
PEER_EXPIRY_S = 10.0
HEARTBEAT_KINDS_MAX = 64  # (system, component, type) heartbeat counters kept for the exit summary
# what each received message type is handed to (HEARTBEAT and TIMESYNC are handled here)
HANDLERS = {
    **commands.HANDLERS_BY_TYPE,
    **missions.HANDLERS,
    **params.HANDLERS,
    **setpoints.HANDLERS,
    **logs.HANDLERS,
}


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
        self.targets: tuple[tuple[str, int], ...] = tuple(targets)
        # accepted senders beyond the targets -> wall time last heard (oldest first)
        self.peers: dict[tuple[str, int], float] = {}
        self._dests: tuple[tuple[str, int], ...] = self.targets  # where telemetry goes
        self.mav = mavlink.MAVLink(None, srcSystem=SYSID, srcComponent=COMPID)  # ids, sequence, encoders
        self._decoder = mavlink.MAVLink(None, srcSystem=SYSID, srcComponent=COMPID)
        self._decoder.robust_parsing = True
        self._frames = np.zeros((64, 2), dtype=np.int64)
        self.signing = Signing(signing_key) if signing_key is not None else None
        self.rejected = 0  # GCS frames ignored: unsigned, wrongly signed or replayed (with a key configured)
        self.datagrams = 0
        self.bad = 0  # bytes of garbage, bad CRCs and truncated frames, and frames the decoder refused
        self.received = 0
        self.deferred = 0  # polls that left datagrams waiting (the budget was used up)
        self.unsendable = 0  # messages refused by the MAVLink layer's range guard (e.g. a NaN estimate)
        self.admitted = 0  # addresses that became peers (served until evicted or expired)
        self.evicted = 0  # peers dropped to make room for a new one
        self.expired = 0  # peers dropped after PEER_EXPIRY_S of silence
        self.heartbeats: Counter[tuple[int, int, int]] = Counter()  # (sysid, compid, MAV_TYPE) seen
        self.period = {name: per for name, (_, per, _) in streams.STREAMS.items()}
        self._send_stream = {name: fn for name, (_, _, fn) in streams.STREAMS.items()}
        self._due = dict.fromkeys(streams.STREAMS, 0.0)
        self._next_due = 0.0  # the earliest of the due times (simulated s)
        self.after_ack: list[str] = []
        self._gcs_beat: tuple[float, float] | None = None  # (simulated, wall) time of the last GCS beat
        self.gps_raw = None  # the last HIL_GPS (fix, accuracy, satellites) for GPS_RAW_INT
        self.sensor = None  # the last HIL_SENSOR, for HIGHRES_IMU
        self.upload: dict | None = None
        self.log = ULogBuffer()
        self.log_send: dict | None = None
        self._last_current = -1
        # where answers go: the sender of the message being handled (None: every station)
        self.reply_to: tuple[str, int] | None = None
        self.param_next: int | None = None  # the next index of the parameter list being streamed
        self.param_to: set[tuple[str, int]] = set()  # the stations it streams to
        self.param_then: set[tuple[str, int]] = set()  # stations that asked meanwhile: one more pass

    @property
    def port(self) -> int:
        return self.sock.getsockname()[1]

    @property
    def stations_max(self) -> int:
        """The most stations served at once: the targets and PEERS_MAX peers."""
        return len(self.targets) + PEERS_MAX

    # --- sending -----------------------------------------------------------------------------------
    def send(self, msg) -> None:
        """To every ground station; while a message is handled, to its sender only (the answer)."""
        try:
            buf = frame_message(self.mav, msg)
        except FieldError:
            self.unsendable += 1
            return
        self._send_bytes(buf)

    def send_fields(self, framer: Framer, *fields) -> None:
        """:meth:`send` of a message given by its fields (framed without a message object)."""
        try:
            buf = framer.pack(self.mav, *fields)
        except FieldError:
            self.unsendable += 1
            return
        self._send_bytes(buf)

    def _send_bytes(self, buf: bytes) -> None:
        """One framed message out (signed when signing is on); the link's sequence number then counts
        on (packing only reads it, and ground stations count the gaps as lost packets)."""
        if self.signing is not None:
            buf = self.signing.sign(buf)
        mav = self.mav
        mav.seq = (mav.seq + 1) % 256
        for addr in (self.reply_to,) if self.reply_to is not None else self._dests:
            try:
                self.sock.sendto(buf, addr)
            except OSError:
                pass

    # --- who is served -----------------------------------------------------------------------------
    def _heard(self, addr: tuple[str, int]) -> None:
        """A message was accepted from ``addr``: it is (again) the newest peer."""
        if addr in self.targets:
            return
        peers = self.peers
        if addr in peers:
            del peers[addr]
        else:
            self.admitted += 1
            if len(peers) >= PEERS_MAX:
                del peers[next(iter(peers))]
                self.evicted += 1
            self._dests = (*self.targets, *peers, addr)
        peers[addr] = time.monotonic()

    def _expire_peers(self) -> None:
        """Drop the peers silent for PEER_EXPIRY_S wall seconds (the oldest come first)."""
        peers = self.peers
        limit = time.monotonic() - PEER_EXPIRY_S
        dropped = False
        while peers and peers[next(iter(peers))] < limit:
            del peers[next(iter(peers))]
            self.expired += 1
            dropped = True
        if dropped:
            self._dests = (*self.targets, *peers)

    def statustext(self, severity: int, text: str) -> None:
        self.send(self.mav.statustext_encode(severity, text.encode()[:50], 0, 0))

    def stream_now(self, name: str) -> None:
        """Send one message of a stream now (a request, or a change that should not wait)."""
        self._send_stream[name](self)

    def set_period(self, name: str, period: float) -> None:
        """A stream's period [s of simulated time] (0: off); the first message goes out now."""
        self.period[name] = period
        self._due[name] = self.ap.t
        self._next_due = min(self._next_due, self.ap.t)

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
            beats += self._datagram(data, addr)
        return beats

    def _datagram(self, data: bytes, addr: tuple[str, int]) -> int:
        """The checked frames of one datagram (``mavlink.stream.scan``), each verified when signing is
        on, decoded and handled; returns the number of GCS heartbeats among them."""
        beats = 0
        frames, end, skipped = split(data, self._frames)
        self.bad += skipped + len(data) - end  # garbage, and a frame cut short at the datagram's end
        heard = False
        for frame in frames:
            if self.signing is not None and self.signing.check(frame):
                self.rejected += 1
                continue
            m = decode_frame(self._decoder, frame)
            if m is None:
                self.bad += 1
                continue
            if not heard:
                heard = True
                self._heard(addr)
            beats += self._message(m, addr)
        return beats

    def _message(self, m, addr: tuple[str, int]) -> int:
        """One accepted message; returns 1 for a GCS heartbeat."""
        self.received += 1
        kind = m.get_type()
        if kind == "HEARTBEAT":
            key = (m.get_srcSystem(), m.get_srcComponent(), m.type)
            if key in self.heartbeats or len(self.heartbeats) < HEARTBEAT_KINDS_MAX:
                self.heartbeats[key] += 1
            if m.type == mavlink.MAV_TYPE_GCS:  # the heartbeats PX4 counts for the data link
                self._gcs_beat = (self.ap.t, time.monotonic())
                self.ap.gcs_link(lost=False)
                return 1
            return 0
        self.reply_to = addr
        try:
            self._handle(kind, m)
        except Exception as exc:  # a bad GCS message must never stop the flight
            self.bad += 1
            self.statustext(3, f"bad message {kind}: {exc}"[:50])
        finally:
            self.reply_to = None
        return 0

    def _handle(self, kind: str, m) -> None:
        if kind == "TIMESYNC":
            if m.tc1 == 0:  # a request: answer with our clock (simulated time) [ns]
                self.send(self.mav.timesync_encode(int(self.ap.t * 1e9), m.ts1))
            return
        handler = HANDLERS.get(kind)
        if handler is None:
            return
        ts = getattr(m, "target_system", 0)
        tc = getattr(m, "target_component", 0)
        if ts in (0, SYSID) and tc in (0, COMPID):
            handler(self, m)

    def _flush(self) -> None:
        """Send what the autopilot has queued: reached items, mission progress, status texts."""
        ap = self.ap
        while ap.reached:
            self.send(self.mav.mission_item_reached_encode(ap.reached.popleft()))
        if ap.mission.current != self._last_current:
            self._last_current = ap.mission.current
            streams.mission_current(self)
        while ap.status:
            sev, text = ap.status.popleft()
            self.statustext(sev, text)

    def poll(self) -> None:
        """Read whatever arrived, act on it, send the telemetry now due (simulated time).

        With ``sync`` set, every heartbeat this side sends waits (up to ``sync_timeout`` wall seconds)
        for a ground-station heartbeat, handling whatever the station sends meanwhile: a script's
        commands then take effect at the same simulated time on every run.
        """
        self._receive()
        if self.peers:
            self._expire_peers()
        ap = self.ap
        t = ap.t
        beat = False
        if t >= self._next_due:
            nxt = math.inf
            due = self._due
            for name, period in self.period.items():
                if period <= 0:
                    continue
                if t >= due[name]:
                    # the next one a period on; a fast stream (a period near the frame's) from its due
                    # time, so that its rate holds between the frames
                    due[name] = t + period if period >= FAST_PERIOD else max(due[name] + period, t)
                    self._send_stream[name](self)
                    beat = beat or name == "heartbeat"
                nxt = min(nxt, due[name])
            self._next_due = nxt
            self.log.record(ap)
        hb = self._gcs_beat
        if hb is not None and not ap.gcs_lost and t - hb[0] > ap.params["COM_DL_LOSS_T"]:
            if time.monotonic() - hb[1] > LINK_LOSS_WALL_S:
                ap.gcs_link(lost=True)
        if self.param_next is not None:
            params.stream(self)
        if self.log_send is not None:
            logs.stream(self)
        if ap.reached or ap.status or ap.mission.current != self._last_current:  # (most frames: nothing)
            self._flush()
        if beat and self.sync:
            self._wait_for_gcs()
        if self.upload is not None:
            missions.watch_upload(self)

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
