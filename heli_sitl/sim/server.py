"""The lockstep I/O loop of ``heli-sitl sim``: TCP, MAVLink frames, pacing, recording.

The protocol is documented in docs/sim.md. This module only moves messages: the physics is in
:mod:`vehicle_sim`, the sensor models in :mod:`sensors`, the zenoh publication in :mod:`zenoh_pub`.
"""

from __future__ import annotations

import dataclasses
import math
import signal
import socket
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TextIO

import numpy as np

from heli_sitl.effects import EffectSet
from heli_sitl.mavlink import codecs
from heli_sitl.mavlink import dialect as D
from heli_sitl.mavlink.dialect import mavlink
from heli_sitl.mavlink.framing import pack
from heli_sitl.mavlink.stream import decode_frame, scan
from heli_sitl.mavlink.tlog import TlogWriter
from heli_sitl.model import state as S
from heli_sitl.model.frames import euler_to_quat, geodetic_to_ned, home_frame, ned_to_geodetic
from heli_sitl.model.params import Vehicle
from heli_sitl.recording import from_model, write_csv
from heli_sitl.sim import actuators, lockstep, messages
from heli_sitl.sim.faults import FaultSet
from heli_sitl.sim.scenario import Scenario
from heli_sitl.sim.sensors import GpsFix, Sensors
from heli_sitl.sim.transport import kernel_timeout
from heli_sitl.sim.vehicle_sim import Effect, VehicleSim

DEFAULT_STATE_INTERVAL_US = 20000  # HIL_STATE_QUATERNION when asked with interval 0: 50 Hz
LISTEN_BACKLOG = 64  # connections the kernel queues before the SITL accepts (a connect storm)


@dataclass
class ServerOptions:
    host: str = "127.0.0.1"
    port: int = 4560  # 0: any free port (printed)
    unix_path: Path | None = None  # listen on this Unix-domain socket instead of TCP (a local pair)
    sysid: int = 1
    compid: int = 51
    speed: float | None = None  # None: as fast as possible
    resend_s: float = 0.2  # wall-clock wait before the pending HIL_SENSOR is sent again
    inputs: np.ndarray | None = None  # the input map's program (inputmap.InputMap.program); None: direct
    inputs_name: str = "heli-sitl-direct"
    duration_s: float | None = None  # stop after this much simulated time
    tlog: Path | None = None
    tlog_truth_hz: float = 50.0  # HIL_STATE_QUATERNION written to the tlog at least this often
    csv: Path | None = None
    csv_every: int = 1  # one CSV row every N sensor frames
    vehicle_id: str = "helion"
    zenoh: bool = True
    zenoh_connect: list[str] = field(default_factory=list)
    zenoh_listen: list[str] = field(default_factory=list)  # default: zenoh_pub.default_endpoint(instance)
    zenoh_instance: int = 0
    zenoh_scout: bool = False  # multicast scouting (off: loopback peers named by endpoint only)
    state_rate_hz: float = 50.0  # zenoh state, simulated time
    report_s: float = 10.0  # progress line every this many wall seconds (0: none)
    announce: Any = None  # called with each event dict (listening, client, lockstep, disconnect)


STAT_NAMES = (
    "frames_sent", "lockstep_steps", "freewheel_steps", "resends", "stale_answers", "clamped",
    "nonfinite", "bad_data", "ignored_messages", "commands", "connections", "disconnects",
    "send_failures", "touchdowns", "hard_landings", "gps_fix_losses", "diverged", "resends_withheld",
)  # fmt: skip


_FAILURE_UNITS = {
    mavlink.FAILURE_UNIT_SENSOR_GYRO: "gyro",
    mavlink.FAILURE_UNIT_SENSOR_ACCEL: "accel",
    mavlink.FAILURE_UNIT_SENSOR_MAG: "mag",
    mavlink.FAILURE_UNIT_SENSOR_BARO: "baro",
    mavlink.FAILURE_UNIT_SENSOR_GPS: "gps",
}
_FAILURE_TYPES = {
    mavlink.FAILURE_TYPE_OK: None,
    mavlink.FAILURE_TYPE_OFF: "off",
    mavlink.FAILURE_TYPE_STUCK: "stuck",
    mavlink.FAILURE_TYPE_WRONG: "wrong",
}


class SitlServer:
    """One simulated vehicle served over TCP in lockstep with one autopilot client at a time."""

    def __init__(
        self,
        vehicle: Vehicle,
        scenario: Scenario,
        seed: int,
        options: ServerOptions,
        effects: list[Effect] | None = None,
        log: TextIO = sys.stderr,
        effect_set: EffectSet | None = None,
    ) -> None:
        self.options = options
        self.scenario = scenario
        self.seed = seed
        self.log = log
        rng = np.random.default_rng(seed)
        phys_rng, sens_rng = rng.spawn(2)
        self.sim = VehicleSim(vehicle, scenario.physics, phys_rng, effects or (), effect_set)
        self.period_us = scenario.physics.period_us
        self.sensors = Sensors(scenario.sensors, self.period_us, scenario.home, sens_rng)
        self.home = scenario.home
        self.faults = FaultSet(scenario.faults)
        self.mav = D.link(options.sysid, options.compid)
        self.stats: dict[str, int] = dict.fromkeys(STAT_NAMES, 0)
        sc = scenario.sensors
        self._mag_us = round(1e6 / sc.mag.rate_hz)
        self._baro_us = round(1e6 / sc.baro.rate_hz)
        self._gps_us: int | None = round(1e6 / sc.gps.rate_hz)
        self._state_us: int | None = None  # HIL_STATE_QUATERNION off until asked
        self._log_truth_us = round(1e6 / options.tlog_truth_hz) if options.tlog_truth_hz > 0 else None
        self._zenoh_state_us = round(1e6 / options.state_rate_hz) if options.state_rate_hz > 0 else None
        self._next: dict[str, int] = dict.fromkeys(
            ("mag", "baro", "gps", "hb", "rpm", "state", "log", "z"), 0
        )
        self._next_sim_us = 0
        # inputs as received (after clamping), rotor run after the armed gate
        self.u = self.sim.u  # the servo inputs the vehicle holds
        self.cmd = np.zeros(1, dtype=actuators.ACTUATOR_STATE)  # rotor setpoint and armed flag held
        # HIL_ACTUATOR_CONTROLS -> the deltas and the rotor setpoint (heli_sitl.inputmap)
        self._program = options.inputs if options.inputs is not None else actuators.DIRECT
        self.client_autopilot = lockstep.CLIENT_UNKNOWN  # MAV_AUTOPILOT of the client's HEARTBEAT
        self._controls = np.zeros(16)  # the last HIL_ACTUATOR_CONTROLS' controls
        self.lockstep = False  # becomes True at the first HIL_ACTUATOR_CONTROLS
        self.last_answered_us = -1
        self.pending: bytes = b""  # the last HIL_SENSOR sent
        self.sock: socket.socket | None = None
        self.listener: socket.socket | None = None
        self.port = options.port
        self._stop = False
        self.stopped_by: int | None = None  # the signal that ended run_server
        self._gps_was_lost = False
        self._last_gps_fix = True
        self._out = np.zeros(128, dtype=np.uint8)  # the HIL_SENSOR frame being built
        self._f32 = np.zeros(1, dtype=np.float32)  # scratch of the float32 packing
        self._frames = np.zeros((64, 2), dtype=np.int64)  # frames found in the received bytes
        self._rest = b""  # received bytes of a frame not yet complete
        self._geo = home_frame(*scenario.home)
        self._extra: list[bytes] = []  # event messages for the next frame
        self._frame_bufs: list[bytes] = []
        # lockstep real-time factor: simulated and wall time spent in lockstep
        self._rtf_sim_us = 0
        self._rtf_wall = 0.0
        self._pace_wall = 0.0
        self._pace_us = 0
        self._cpu_lockstep = -1.0  # process CPU time when lockstep began
        self._report_wall = 0.0
        # recording
        self.tlog = TlogWriter(options.tlog, int(time.time() * 1e6)) if options.tlog else None
        self._csv_rows: list[np.ndarray] = []
        if self.tlog is not None:  # the NED origin, for readers of the log (recording.read_tlog)
            lat, lon, alt = scenario.home
            origin = self.mav.gps_global_origin_encode(
                round(lat * 1e7), round(lon * 1e7), round(alt * 1000), 0
            )
            self.tlog.write(0, pack(self.mav, origin))
        self.zenoh = None
        if options.zenoh:
            from heli_sitl.sim.zenoh_pub import LOOPBACK_ANY, ZenohPublisher, default_endpoint

            listen = options.zenoh_listen or [default_endpoint(options.zenoh_instance)]
            fallback = None if options.zenoh_listen else [LOOPBACK_ANY]
            self.zenoh = ZenohPublisher(
                options.zenoh_connect, listen, log=log, scout=options.zenoh_scout, fallback_listen=fallback
            )
        _warm_up()  # the compiled frame code loaded before the first frame
        self._frame_now()  # the frame at t = 0, ready to send

    # --- public ----------------------------------------------------------------------------------
    def stop(self) -> None:
        """Ask the loop to end (safe from a signal handler or another thread)."""
        self._stop = True

    @property
    def rtf(self) -> float:
        """Achieved real-time factor while in lockstep (simulated / wall time)."""
        return self._rtf_sim_us * 1e-6 / self._rtf_wall if self._rtf_wall > 0 else 0.0

    def summary(self) -> dict[str, Any]:
        d: dict[str, Any] = {"sim_time_s": round(self.sim.t_us * 1e-6, 6), "rtf": round(self.rtf, 2)}
        d.update(self.stats)
        if self._cpu_lockstep >= 0 and self.stats["lockstep_steps"]:
            cpu = time.process_time() - self._cpu_lockstep
            d["cpu_us_per_step"] = round(cpu / self.stats["lockstep_steps"] * 1e6, 1)
        if self.zenoh is not None:
            d["zenoh_published"] = self.zenoh.published
            d["zenoh_dropped"] = self.zenoh.dropped
        return d

    def bind(self) -> int:
        """Open the listening socket; returns the port (0 on a Unix-domain socket)."""
        path = self.options.unix_path
        if path is not None:
            if path.is_socket():  # left by a run that was killed
                path.unlink()
            ls = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
            ls.bind(str(path))
            self.port = 0
        else:
            ls = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
            ls.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            ls.bind((self.options.host, self.options.port))
            self.port = ls.getsockname()[1]
        ls.listen(LISTEN_BACKLOG)
        self.listener = ls
        return self.port

    @property
    def address(self) -> str:
        """Where the SITL listens: ``HOST:PORT`` or ``unix:PATH``."""
        path = self.options.unix_path
        return f"unix:{path}" if path is not None else f"{self.options.host}:{self.port}"

    def serve(self) -> dict[str, Any]:
        """Run until stopped or the duration is flown; returns the summary."""
        if self.listener is None:
            self.bind()
        self._say(
            f"listening on {self.address} (vehicle id {self.options.vehicle_id}, "
            f"seed {self.seed}, speed {self.options.speed or 'max'})"
        )
        path = self.options.unix_path
        self._announce(
            "listening", address=self.address, port=self.port, unix_path=str(path) if path else None,
            vehicle_id=self.options.vehicle_id, seed=self.seed,
        )  # fmt: skip
        try:
            while not self._done():
                if self.sock is None:
                    self._wait_for_client()
                elif self.lockstep:
                    self._lockstep_loop()
                else:
                    self._freewheel_loop()
        finally:
            self._close()
        s = self.summary()
        self._say(f"simulated {s['sim_time_s']:.3f} s, real-time factor {s['rtf']:.1f}x in lockstep")
        return s

    # --- connection handling -----------------------------------------------------------------------
    def _say(self, text: str) -> None:
        print(f"heli-sitl sim: {text}", file=self.log, flush=True)

    def _announce(self, event: str, **fields: Any) -> None:
        if self.options.announce is not None:
            self.options.announce({"event": event, "t": self.sim.t_us * 1e-6, **fields})

    def _done(self) -> bool:
        d = self.options.duration_s
        return self._stop or (d is not None and self.sim.t_us >= round(d * 1e6))

    def _wait_for_client(self) -> None:
        assert self.listener is not None
        self.listener.settimeout(0.5)
        try:
            conn, addr = self.listener.accept()
        except TimeoutError:
            self._publish_sim()
            return
        except OSError:
            if self._stop:
                return
            raise
        self._attach(conn, addr)

    def _attach(self, conn: socket.socket, addr: Any) -> None:
        if self.sock is not None:
            self._say("a new client replaces the connected one")
            self._detach()
        if conn.family == socket.AF_INET:
            conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        conn.settimeout(self.options.resend_s)
        self.sock = conn
        self.stats["connections"] += 1
        self.mav.seq = 0
        self._rest = b""  # a fresh stream
        self.client_autopilot = lockstep.CLIENT_UNKNOWN
        self._say(f"client connected from {addr[0]}:{addr[1]}" if addr else "client connected")
        self._announce("client", connections=self.stats["connections"])
        self._pace_wall, self._pace_us = time.perf_counter(), self.sim.t_us
        self._send(self._frame_bufs)  # the pending frame at once (frozen time resumes here)

    def _detach(self) -> None:
        if self.sock is not None:
            try:
                self.sock.close()
            except OSError:
                pass
            self.sock = None

    def _check_new_client(self) -> None:
        """Accept a waiting connection without blocking (a restarted autopilot replaces the old)."""
        assert self.listener is not None
        self.listener.setblocking(False)
        try:
            conn, addr = self.listener.accept()
        except (BlockingIOError, InterruptedError):
            return
        finally:
            self.listener.setblocking(True)
        self._attach(conn, addr)

    def _close(self) -> None:
        self._detach()
        if self.listener is not None:
            self.listener.close()
            self.listener = None
            path = self.options.unix_path
            if path is not None and path.is_socket():
                path.unlink()
        if self.tlog is not None:
            self.tlog.close()
        if self.options.csv is not None:
            self._write_csv()
        if self.zenoh is not None:
            self._publish_sim()
            self.zenoh.close()

    # --- the loops ---------------------------------------------------------------------------------
    def _recv(self) -> bytes | None:
        """Bytes from the client; b"" on timeout, None when the client is gone."""
        assert self.sock is not None
        try:
            data = self.sock.recv(65536)
        except (TimeoutError, BlockingIOError):  # a Python or a kernel timeout
            return b""
        except OSError:
            data = b""
            self._lost_client()
            return None
        if not data:
            self._lost_client()
            return None
        return data

    def _lost_client(self) -> None:
        self.stats["disconnects"] += 1
        self._say(f"client disconnected at t = {self.sim.t_us * 1e-6:.3f} s; vehicle frozen")
        self._announce("disconnect", disconnects=self.stats["disconnects"])
        self._detach()
        self._publish_sim()

    def _lockstep_loop(self) -> None:
        """Advance one period per answer to the pending frame; re-send the frame on a silent client."""
        sock = self.sock
        assert sock is not None
        kernel_timeout(sock, self.options.resend_s)
        checks = 0
        t_wall = time.perf_counter()
        while self.sock is sock and not self._done():
            data = self._recv()
            now = time.perf_counter()
            if data is None:
                break
            if not data:
                self._rtf_wall += now - t_wall
                t_wall = now
                if lockstep.resends_to(self.client_autopilot):
                    self.stats["resends"] += 1
                    self._send([self.pending])
                else:
                    self.stats["resends_withheld"] += 1
                self._check_new_client()
                self._progress()
                continue
            self._handle(data)
            now = time.perf_counter()
            self._rtf_wall += now - t_wall
            t_wall = now
            checks += 1
            if checks >= 256:
                checks = 0
                self._check_new_client()
                self._progress()

    def _freewheel_loop(self) -> None:
        """Frames flow at the pace of the clock until the first actuator message arrives."""
        sock = self.sock
        assert sock is not None
        speed = self.options.speed or 1.0
        while self.sock is sock and not self.lockstep and not self._done():
            due = self._pace_wall + (self.sim.t_us + self.period_us - self._pace_us) * 1e-6 / speed
            wait = due - time.perf_counter()
            # behind the clock (a busy machine), the socket is still read before the next frame:
            # else a client's answers would never be seen and the SITL would freewheel for ever
            sock.settimeout(wait if wait > 0 else 0.0)
            data = self._recv()
            if data is None:
                return
            if data:
                self._handle(data)
                continue
            if self.lockstep:
                return
            self._advance()
            self.stats["freewheel_steps"] += 1
            sock.settimeout(self.options.resend_s)
            self._send(self._frame_bufs)
            self._progress()

    def _progress(self) -> None:
        r = self.options.report_s
        now = time.perf_counter()
        if r > 0 and now - self._report_wall >= r:
            if self._report_wall > 0:
                self._say(f"t = {self.sim.t_us * 1e-6:.1f} s, real-time factor {self.rtf:.1f}x")
            self._report_wall = now
        if self.zenoh is not None and self.sock is None:
            self._publish_sim()

    # --- incoming messages -------------------------------------------------------------------------
    def _handle(self, data: bytes) -> None:
        """The frames in the received bytes, in order (``mavlink.stream.scan``); a frame cut at the
        end waits for the rest."""
        buf = self._rest + data if self._rest else data
        arr = np.frombuffer(buf, dtype=np.uint8)
        frames = self._frames
        i = 0
        while True:
            count, i, bad = scan(arr, i, len(buf), D.CRC_EXTRAS, frames)
            self.stats["bad_data"] += bad
            for k in range(count):
                s, n = int(frames[k, 0]), int(frames[k, 1])
                mid = (arr[s + 7] | arr[s + 8] << 8 | arr[s + 9] << 16) if arr[s] == 0xFD else arr[s + 5]
                if mid == D.MSG_HIL_ACTUATOR_CONTROLS and arr[s] == 0xFD:
                    self._on_actuator(arr, s, buf[s : s + n])
                elif mid == D.MSG_HEARTBEAT:
                    self._on_heartbeat(arr, s)
                elif mid == D.MSG_COMMAND_LONG:
                    msg = decode_frame(self.mav, buf[s : s + n])
                    if msg is None:
                        self.stats["bad_data"] += 1
                    else:
                        self._on_command(msg)
                else:
                    self.stats["ignored_messages"] += 1
                if self.sock is None:
                    self._rest = b""
                    return
            if count < frames.shape[0]:
                break
        self._rest = buf[i:] if i < len(buf) else b""

    def _on_heartbeat(self, arr: np.ndarray, start: int) -> None:
        """The client's HEARTBEAT: its MAV_AUTOPILOT decides the re-send rule (PX4's simulator
        module sends one when it starts)."""
        head, length = (10, int(arr[start + 1])) if arr[start] == 0xFD else (6, int(arr[start + 1]))
        autopilot = int(arr[start + head + 5]) if length > 5 else 0  # MAVLink 2 trims trailing zeros
        if autopilot != self.client_autopilot:
            self.client_autopilot = autopilot
            if not lockstep.resends_to(autopilot):
                self._say("the client is PX4: a silent client is waited for, its frame not re-sent")
            self._announce("client_autopilot", autopilot=autopilot)

    def _on_actuator(self, arr: np.ndarray, start: int, frame: bytes) -> None:
        """A HIL_ACTUATOR_CONTROLS frame: the lockstep rule, then the actuator rules, then a step."""
        if self.tlog is not None:
            self.tlog.write(self.sim.t_us, frame)
        t, _, mode = codecs.hil_actuator_controls_unpack(arr, start, self._controls, self._f32)
        if lockstep.is_stale(t, self.sim.t_us, self.period_us):
            self.stats["stale_answers"] += 1
            return
        actuators.apply_controls(self._controls, mode, self._program, self.u, self.cmd)
        c = self.cmd[0]
        self.stats["nonfinite"] += int(c["nonfinite"])
        self.stats["clamped"] += int(c["clamped"])
        self._step()

    def _step(self) -> None:
        """Answered: advance one period and send the next frame (lockstep begins at the first)."""
        if not self.lockstep:
            self.lockstep = True
            self._cpu_lockstep = time.process_time()
            self._pace_wall, self._pace_us = time.perf_counter(), self.sim.t_us
            self._say(f"lockstep from t = {self.sim.t_us * 1e-6:.3f} s")
            self._announce("lockstep")
        self.last_answered_us = self.sim.t_us
        self.stats["lockstep_steps"] += 1
        self._pace()
        self._advance()
        self._send(self._frame_bufs)

    def _on_command(self, msg: Any) -> None:
        if self.tlog is not None:
            self.tlog.write(self.sim.t_us, msg.get_msgbuf())
        if msg.target_system not in (0, self.options.sysid):
            self.stats["ignored_messages"] += 1
            return
        self.stats["commands"] += 1
        cmd = msg.command
        result = mavlink.MAV_RESULT_UNSUPPORTED
        if cmd == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL:
            result = self._set_interval(msg.param1, msg.param2)
        elif cmd == mavlink.MAV_CMD_INJECT_FAILURE:
            result = self._inject_failure(msg.param1, msg.param2)
        ack = self.mav.command_ack_encode(cmd, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent())
        self._send([pack(self.mav, ack)])

    def _inject_failure(self, unit_id: float, type_id: float) -> int:
        """MAV_CMD_INJECT_FAILURE: OK, OFF, STUCK and WRONG of the five sensor units."""
        unit = _FAILURE_UNITS.get(int(unit_id)) if math.isfinite(unit_id) else None
        if unit is None or not math.isfinite(type_id) or int(type_id) not in _FAILURE_TYPES:
            return mavlink.MAV_RESULT_UNSUPPORTED
        kind = _FAILURE_TYPES[int(type_id)]
        if unit == "gps" and kind in (None, "off"):  # the receiver's own fix loss
            self.sensors.gps_failed = kind == "off"
            self.faults.command(unit, None, self.sim.t)
        else:
            self.faults.command(unit, kind, self.sim.t)
        text = f"fault injected: {unit} {kind}" if kind else f"fault cleared: {unit}"
        self._statustext(text, mavlink.MAV_SEVERITY_WARNING)
        return mavlink.MAV_RESULT_ACCEPTED

    def _set_interval(self, msg_id: float, interval_us: float) -> int:
        if not (math.isfinite(msg_id) and math.isfinite(interval_us)):
            return mavlink.MAV_RESULT_DENIED
        mid = int(msg_id)
        if interval_us < 0:
            value: int | None = None
        elif interval_us == 0:
            value = DEFAULT_STATE_INTERVAL_US if mid == D.MSG_HIL_STATE_QUATERNION else 200000
        else:
            value = max(1, round(interval_us / self.period_us)) * self.period_us
        if mid not in (D.MSG_HIL_STATE_QUATERNION, D.MSG_HIL_GPS):
            return mavlink.MAV_RESULT_DENIED
        # from the next frame on, on whole multiples of the interval
        first = self.sim.t_us + self.period_us
        if value is not None:
            first = -(-first // value) * value
        if mid == D.MSG_HIL_STATE_QUATERNION:
            self._state_us = value
            self._next["state"] = first
        else:
            self._gps_us = value
            self._next["gps"] = first
        return mavlink.MAV_RESULT_ACCEPTED

    # --- stepping ------------------------------------------------------------------------------------
    def _pace(self) -> None:
        """Hold simulated time to ``speed`` times the wall clock (no-op at --speed max)."""
        speed = self.options.speed
        if speed is None:
            return
        due = self._pace_wall + (self.sim.t_us + self.period_us - self._pace_us) * 1e-6 / speed
        now = time.perf_counter()
        if due > now:
            time.sleep(due - now)
        elif now - due > 0.02:  # behind (a slow client, a stall): re-anchor instead of racing to catch up
            self._pace_wall, self._pace_us = now, self.sim.t_us

    def _advance(self) -> None:
        sim = self.sim
        sim.run = float(actuators.rotor_setpoint(self.cmd))  # sim.u is self.u: inputs held as received
        recording = self.options.csv is not None and (sim.frame % self.options.csv_every) == 0
        if recording:
            x_prev, t_prev = sim.x.copy(), sim.t_us
        diverged = sim.diverged
        event = sim.advance()
        if sim.diverged != diverged:
            self.stats["diverged"] += 1
            self._statustext("model out of its domain: vehicle stopped", mavlink.MAV_SEVERITY_CRITICAL)
        if recording:
            self._csv_rows.append(
                np.concatenate([[t_prev * 1e-6], self.u, x_prev, sim.out_start[S.O_A_X : S.O_A_Z + 1]])
            )
        if event is not None:
            self.stats["touchdowns"] += 1
            hard = " (hard landing)" if event.hard else ""
            text = f"touchdown at {event.sink_rate:.2f} m/s{hard}"
            if event.hard:
                self.stats["hard_landings"] += 1
            self._statustext(text, mavlink.MAV_SEVERITY_WARNING if event.hard else mavlink.MAV_SEVERITY_INFO)
        self._rtf_sim_us += self.period_us if self.lockstep else 0
        self._frame_now()

    def _statustext(self, text: str, severity: int) -> None:
        self._say(f"t = {self.sim.t_us * 1e-6:.3f} s: {text}")
        self._extra.append(pack(self.mav, self.mav.statustext_encode(severity, text[:50].encode())))

    # --- the outgoing frame --------------------------------------------------------------------------
    def _frame_now(self) -> None:
        """Build the messages of the current frame into ``_frame_bufs`` (HIL_SENSOR last)."""
        sim, sens, mav = self.sim, self.sensors, self.mav
        t_us = sim.t_us
        x = sim.x
        nxt = self._next
        bufs = self._extra
        self._extra = []
        gps_due = self._gps_us is not None and t_us >= nxt["gps"]
        if gps_due:  # the truth recorded before the GPS reads its delay line (else in sens.frame)
            sens.record_truth(x[0:3], sim.v_ned_now)
        if t_us >= nxt["hb"]:
            nxt["hb"] += 1000000
            bufs.append(
                pack(
                    mav,
                    mav.heartbeat_encode(
                        mavlink.MAV_TYPE_HELICOPTER,
                        mavlink.MAV_AUTOPILOT_INVALID,
                        0,
                        0,
                        mavlink.MAV_STATE_ACTIVE,
                    ),
                )
            )
        if gps_due:
            nxt["gps"] = (
                t_us + self._gps_us if nxt["gps"] + self._gps_us <= t_us else nxt["gps"] + self._gps_us
            )
            bufs.append(self._gps_message(t_us))
        if t_us >= nxt["rpm"]:
            nxt["rpm"] += 100000
            rpm = sim.omega * sim.vehicle["Omega_mr"] * (30.0 / math.pi)
            n = messages.raw_rpm_frame(self._out, 0, rpm, mav.seq, mav.srcSystem, mav.srcComponent, self._f32)
            mav.seq = (mav.seq + 1) & 0xFF
            bufs.append(self._out[:n].tobytes())
        state_link = self._state_us is not None and t_us >= nxt["state"]
        state_log = self.tlog is not None and self._log_truth_us is not None and t_us >= nxt["log"]
        if state_link or state_log:
            buf = self._state_message(t_us)
            if state_link:
                nxt["state"] += self._state_us  # type: ignore[operator]
                if nxt["state"] <= t_us:
                    nxt["state"] = t_us + self._state_us  # type: ignore[operator]
                bufs.append(buf)
            elif self.tlog is not None:
                self.tlog.write(t_us, buf)
            if state_log:
                nxt["log"] += self._log_truth_us  # type: ignore[operator]
        flags = D.ACCEL_BITS | D.GYRO_BITS
        mag = t_us >= nxt["mag"]
        if mag:
            nxt["mag"] += self._mag_us
            flags |= D.MAG_BITS
        baro = t_us >= nxt["baro"]
        if baro:
            nxt["baro"] += self._baro_us
            flags |= D.BARO_BITS
        if self.faults.any:
            values = sens.frame(x, sim.out, sim.sensor_bias, sim.v_ned_now, not gps_due, mag, baro)
            self.pending = self._faulty_sensor(sim.t, t_us, tuple(values.tolist()), flags)
        else:
            n = sens.frame_message(
                x, sim.out, sim.sensor_bias, sim.v_ned_now, not gps_due, mag, baro, self._out, t_us, flags,
                mav.seq, mav.srcSystem, mav.srcComponent, self._f32,
            )  # fmt: skip
            mav.seq = (mav.seq + 1) & 0xFF
            self.pending = self._out[:n].tobytes()
        bufs.append(self.pending)
        self._frame_bufs = bufs
        if self.zenoh is not None:
            zn = self._zenoh_state_us
            if zn is not None and t_us >= nxt["z"]:
                nxt["z"] += zn
                self._publish_state(t_us, sim.v_ned())
            if t_us % 1000000 == 0:
                self._publish_sim()

    def _faulty_sensor(self, t: float, t_us: int, values: tuple, flags: int) -> bytes:
        """HIL_SENSOR of the readings ``values`` as the faulty units deliver them at ``t`` [s]."""
        values, flags = self._faulty(t, values, flags)
        return codecs.pack_hil_sensor(self.mav, t_us, values, flags)

    def _faulty(self, t: float, values: tuple, flags: int) -> tuple[tuple, int]:
        """The HIL_SENSOR values and flags as the faulty units deliver them at ``t``."""
        f = self.faults
        accel = f.apply("accel", t, values[0:3])
        gyro = f.apply("gyro", t, values[3:6])
        mag, baro = values[6:9], (values[9], values[11], values[12])
        if flags & D.MAG_BITS:
            mag = f.apply("mag", t, mag)
        if flags & D.BARO_BITS:
            baro = f.apply("baro", t, baro)
        for reading, bits in ((accel, D.ACCEL_BITS), (gyro, D.GYRO_BITS), (mag, D.MAG_BITS)):
            if reading is None:
                flags &= ~bits
        if baro is None:
            flags &= ~D.BARO_BITS
        a = accel or values[0:3]
        g = gyro or values[3:6]
        m = mag or values[6:9]
        b = baro or (values[9], values[11], values[12])
        return (*a, *g, *m, b[0], 0.0, b[1], b[2]), flags

    def _send(self, bufs: list[bytes]) -> None:
        sock = self.sock
        if sock is None:
            return
        data = b"".join(bufs)
        try:
            sock.sendall(data)
        except OSError:  # timeout (a client that does not read) or a broken connection
            self.stats["send_failures"] += 1
            self._lost_client()
            return
        self.stats["frames_sent"] += 1
        if self.tlog is not None:
            t = self.sim.t_us
            for b in bufs:
                self.tlog.write(t, b)

    def _gps_message(self, t_us: int) -> bytes:
        fix = self.sensors.sample_gps(t_us)
        if self.faults.any:
            fix = self._faulty_gps(t_us, fix)
        if fix.fix != self._last_gps_fix:
            self._last_gps_fix = fix.fix
            if not fix.fix:
                self.stats["gps_fix_losses"] += 1
            self._statustext(
                "GPS fix lost" if not fix.fix else "GPS fix regained", mavlink.MAV_SEVERITY_WARNING
            )
        vn, ve, vd = fix.vel_ned
        mav = self.mav
        n = messages.hil_gps_frame(
            self._out, 0, fix.time_usec, fix.fix, fix.lat_deg, fix.lon_deg, fix.alt_m, fix.eph_m,
            fix.epv_m, vn, ve, vd, fix.satellites, mav.seq, mav.srcSystem, mav.srcComponent,
        )  # fmt: skip
        mav.seq = (mav.seq + 1) & 0xFF
        return self._out[:n].tobytes()

    def _faulty_gps(self, t_us: int, fix: GpsFix) -> GpsFix:
        """The GPS report as a faulty receiver delivers it (position and velocity in NED)."""
        if not fix.fix:
            return fix
        n, e, d = geodetic_to_ned(fix.lat_deg, fix.lon_deg, fix.alt_m, *self.home)
        out = self.faults.apply("gps", t_us * 1e-6, (n, e, d, *fix.vel_ned))
        if out is None:  # off: no fix
            return dataclasses.replace(fix, fix=False, satellites=2)
        lat, lon, alt = ned_to_geodetic(out[0], out[1], out[2], *self.home)
        return dataclasses.replace(fix, lat_deg=lat, lon_deg=lon, alt_m=alt, vel_ned=tuple(out[3:6]))

    def _state_message(self, t_us: int) -> bytes:
        """HIL_STATE_QUATERNION of the true state now (position geodetic, velocity NED, body rates)."""
        sim, mav = self.sim, self.mav
        n = messages.hil_state_quaternion_frame(
            self._out, 0, t_us, sim.x, sim.v_ned_now, sim.e, sim.accel, self._geo, mav.seq,
            mav.srcSystem, mav.srcComponent, self._f32,
        )  # fmt: skip
        mav.seq = (mav.seq + 1) & 0xFF
        return self._out[:n].tobytes()

    # --- zenoh -----------------------------------------------------------------------------------------
    def _publish_state(self, t_us: int, v_ned: tuple[float, float, float]) -> None:
        assert self.zenoh is not None
        sim = self.sim
        snap = (
            t_us, sim.x.copy(), self.u.copy(), sim.omega, sim.e[S.WIND_N : S.WIND_D + 1].copy(),
            sim.on_ground, sim.accel.copy(), v_ned, bool(actuators.rotor_run(self.cmd)),
            bool(self.cmd[0]["armed"]),
        )  # fmt: skip
        home, omega_nom = self.home, float(sim.vehicle["Omega_mr"])
        self.zenoh.offer(
            f"heli_sitl/{self.options.vehicle_id}/state", lambda: state_json(snap, home, omega_nom)
        )

    def _publish_sim(self) -> None:
        if self.zenoh is None:
            return
        d = self.summary()
        d.update(
            time_usec=self.sim.t_us,
            connected=self.sock is not None,
            lockstep=self.lockstep,
            speed=self.options.speed or "max",
            seed=self.seed,
            sensors={
                "imu_rate_hz": 1e6 / self.period_us,
                "gps_fix": not self.sensors.fix_lost(self.sim.t),
                "gps_satellites": 0
                if self.sensors.fix_lost(self.sim.t)
                else self.scenario.sensors.gps.satellites,
                "gps_failed_by_command": self.sensors.gps_failed,
                "accel_bias": [float(v) for v in self.sensors.imu_bias[:3]],
                "gyro_bias": [float(v) for v in self.sensors.imu_bias[3:]],
                "baro_drift_hpa": self.sensors.baro_drift,
            },
            touchdowns=[
                {"t": e.t, "sink_rate": e.sink_rate, "hard": e.hard} for e in self.sim.touchdowns[-10:]
            ],
        )
        self.zenoh.offer(f"heli_sitl/{self.options.vehicle_id}/sim", lambda: d)

    # --- CSV -------------------------------------------------------------------------------------------
    def _write_csv(self) -> None:
        assert self.options.csv is not None
        rows = np.array(self._csv_rows) if self._csv_rows else np.zeros((0, 1 + 4 + S.N_STATES + 3))
        rec = from_model(rows[:, 0], rows[:, 1:5], rows[:, 5 : 5 + S.N_STATES], rows[:, 5 + S.N_STATES :])
        write_csv(rec, self.options.csv)
        self._say(f"wrote {len(rec)} rows of ground truth to {self.options.csv}")


def state_json(
    snap: tuple[Any, ...], home: tuple[float, float, float], omega_nominal: float
) -> dict[str, Any]:
    """The JSON of ``heli_sitl/<id>/state`` from a snapshot (built off the lockstep path)."""
    t_us, x, u, omega, wind, on_ground, accel, v_ned, run, armed = snap
    xs = x.tolist()
    lat, lon, alt = ned_to_geodetic(xs[S.X_N], xs[S.Y_N], xs[S.Z_N], *home)
    q = euler_to_quat(xs[S.PHI], xs[S.THETA], xs[S.PSI]).tolist()
    ui = u.tolist()
    return {
        "time_usec": int(t_us),
        "t": t_us * 1e-6,
        "ned": xs[S.X_N : S.Z_N + 1],
        "lat": lat,
        "lon": lon,
        "alt": alt,
        "height": -xs[S.Z_N],
        "vel_body": xs[S.U : S.W + 1],
        "vel_ned": list(v_ned),
        "quat": q,
        "euler": xs[S.PHI : S.PSI + 1],
        "rates": xs[S.P : S.R + 1],
        "flapping": xs[S.A_S : S.B_S + 1],
        "inputs": dict(zip(S.INPUT_NAMES, ui, strict=True)),
        "rotor_run": bool(run),
        "armed": bool(armed),
        "omega_ratio": float(omega),
        "omega_mr": float(omega) * omega_nominal,
        "wind_ned": wind.tolist(),
        "accel": accel.tolist(),
        "on_ground": bool(on_ground),
    }


def run_server(server: SitlServer) -> dict[str, Any]:
    """Serve with SIGTERM/SIGINT ending the run cleanly (recordings written)."""

    def _stop(signum: int, frame: Any) -> None:
        server.stopped_by = signum
        server.stop()

    old = {s: signal.signal(s, _stop) for s in (signal.SIGTERM, signal.SIGINT)}
    try:
        return server.serve()
    finally:
        for s, h in old.items():
            signal.signal(s, h)


def _warm_up() -> None:
    """Load the compiled code of the per-frame kernels now (from numba's cache, else compiling),
    so that the first frames of a run are not held up by it: a stall there lets a freewheeling
    server run ahead of its client's first answer."""
    buf, f32 = np.zeros(128, dtype=np.uint8), np.zeros(1, dtype=np.float32)
    cmd, c = np.zeros(1, dtype=actuators.ACTUATOR_STATE), np.zeros(16)
    received = np.frombuffer(bytes(128), dtype=np.uint8)  # received bytes: a read-only array
    scan(received, 0, 0, D.CRC_EXTRAS, np.zeros((1, 2), dtype=np.int64))
    codecs.hil_actuator_controls_unpack(received, 0, c, f32)
    lockstep.is_stale(0, 0, 4000)
    actuators.apply_controls(c, 0, actuators.DIRECT, np.zeros(4), cmd)
    actuators.rotor_run(cmd)
    actuators.rotor_setpoint(cmd)
    messages.hil_sensor_frame(buf, 0, 0, np.zeros(13), 0, 0, 1, 1, f32)
    z3 = np.zeros(3)
    messages.hil_state_quaternion_frame(
        buf, 0, 0, np.zeros(S.N_STATES), z3, np.zeros(S.N_EXT), z3, np.ones(5), 0, 1, 1, f32
    )
    messages.hil_gps_frame(buf, 0, 0, True, 0.0, 0.0, 0.0, 1.0, 1.0, 0.0, 0.0, 0.0, 10, 0, 1, 1)
    messages.raw_rpm_frame(buf, 0, 0.0, 0, 1, 1, f32)
