"""``heli-sitl sim``: one simulated vehicle served in lockstep to one client at a time.

The server composes the pieces (docs/sim.md, "Layout"): a :class:`transport.Listener` hands it a
client's stream; the frame's work is one compiled call (:mod:`frame`: actuators -> physics ->
sensors -> messages -> recorders); the loops here only move the frame's bytes, keep the clock
(:mod:`lockstep`), and do what needs Python when the frame asks for it: commands (:mod:`commands`),
the STATUSTEXT of events, faults (:mod:`faults`), the recorders' files (:mod:`recorders`). It holds
no rule and no model of its own.
"""

from __future__ import annotations

import dataclasses
import signal
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol, TextIO

import numpy as np

from heli_sitl.effects import EffectSet
from heli_sitl.mavlink import dialect as D
from heli_sitl.mavlink.dialect import mavlink
from heli_sitl.mavlink.framing import pack
from heli_sitl.mavlink.stream import decode_frame
from heli_sitl.model.frames import geodetic_to_ned, ned_to_geodetic
from heli_sitl.model.params import Vehicle
from heli_sitl.sim import actuators, lockstep
from heli_sitl.sim import frame as FR
from heli_sitl.sim.commands import Commands
from heli_sitl.sim.faults import FaultSet
from heli_sitl.sim.lockstep import Pacer
from heli_sitl.sim.recorders import CsvRecorder, TlogRecorder, ZenohRecorder, hz_interval
from heli_sitl.sim.scenario import Scenario
from heli_sitl.sim.sensors import GpsFix, Sensors
from heli_sitl.sim.transport import Listener
from heli_sitl.sim.vehicle_sim import VI, Effect, VehicleSim

STAT_NAMES = FR.STAT_NAMES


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
    wait_first_answer: bool = False  # no freewheeling: time waits for the client's first answer too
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


class Link(Protocol):
    """A client's byte stream as the loops use it (:class:`transport.Stream`)."""

    peer: str

    def set_timeout(self, seconds: float) -> None: ...
    def recv_into(self, buf: memoryview) -> int: ...
    def recv_ready(self, buf: memoryview, wait: float) -> int: ...
    def send(self, data: memoryview | bytes) -> bool: ...
    def close(self) -> None: ...


class SitlServer:
    """One simulated vehicle served in lockstep with one client at a time."""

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
        program = options.inputs if options.inputs is not None else actuators.DIRECT
        self.frame = FR.Frame(self.sim, self.sensors, options.sysid, options.compid, program)
        self.mav = D.link(options.sysid, options.compid)  # the decoder of commands, message constructors
        self.sender = self.frame.sender  # packs with the frame's sequence number
        self.stats = self.frame.stats  # counters by name (a record of STAT_NAMES)
        self.refused_clients = 0  # connections refused while a client was connected
        self._vint = self.sim.ibuf
        self.listener = Listener(options.host, options.port, options.unix_path)
        self.link: Link | None = None
        self.lockstep = False  # becomes True at the first answer
        self.pacer = Pacer(options.speed, self.period_us)
        self._stop = False
        self.stopped_by: int | None = None  # the signal that ended run_server
        self._end_frame = (
            round(options.duration_s * 1e6) // self.period_us if options.duration_s is not None else None
        )
        self._last_gps_fix = True
        self._touchdown: Any = None  # the touchdown of Python's physics (effects), for its event
        self._cpu_lockstep = -1.0  # process CPU time when lockstep began
        self._cpu_end = -1.0  # and when the loops ended
        self._report_wall = 0.0
        # the message rates (the scheduler)
        sc = scenario.sensors
        sched = self.frame.schedule
        sched.start("heartbeat", 1_000_000)
        sched.start("gps", round(1e6 / sc.gps.rate_hz))
        sched.start("rpm", 100_000)
        sched.start("state", None)  # HIL_STATE_QUATERNION off until asked
        sched.start("state_log", hz_interval(options.tlog_truth_hz) if options.tlog else None)
        sched.start("mag", round(1e6 / sc.mag.rate_hz))
        sched.start("baro", round(1e6 / sc.baro.rate_hz))
        sched.start("zenoh_state", hz_interval(options.state_rate_hz) if options.zenoh else None)
        sched.start("zenoh_sim", 1_000_000 if options.zenoh else None)
        self.commands = Commands(
            options.sysid, self.period_us, sched, self.faults, self.sensors,
            lambda text: self._statustext(text, mavlink.MAV_SEVERITY_WARNING),
        )  # fmt: skip
        # the recorders
        f = self.frame
        self.tlog = (
            TlogRecorder(options.tlog, int(time.time() * 1e6), f.tlog_ring, f.tlog_state)
            if options.tlog
            else None
        )
        if self.tlog is not None:  # the NED origin, for readers of the log (recording.read_tlog)
            lat, lon, alt = scenario.home
            origin = self.mav.gps_global_origin_encode(
                round(lat * 1e7), round(lon * 1e7), round(alt * 1000), 0
            )
            self.tlog.write(0, pack(self.sender, origin))
        self.csv = (
            CsvRecorder(options.csv, options.csv_every, f.csv_rows, f.csv_state) if options.csv else None
        )
        self.zenoh = None
        if options.zenoh:
            self.zenoh = ZenohRecorder(
                options.vehicle_id, self.home, float(vehicle["Omega_mr"]), f.zenoh_ring, f.zenoh_state,
                options.zenoh_connect, options.zenoh_listen, options.zenoh_instance, options.zenoh_scout, log,
            )  # fmt: skip
        self._set_hooks()
        self._run(0, FR.MESSAGES)  # the frame at t = 0, ready to send
        self.frame.unsend()  # (sent when a client connects)

    # --- public ----------------------------------------------------------------------------------
    def stop(self) -> None:
        """Ask the loop to end (safe from a signal handler or another thread)."""
        self._stop = True

    @property
    def port(self) -> int:
        return self.listener.port

    @property
    def address(self) -> str:
        """Where the SITL listens: ``HOST:PORT`` or ``unix:PATH``."""
        return self.listener.address

    @property
    def rtf(self) -> float:
        """Achieved real-time factor while in lockstep (simulated / wall time)."""
        wall = self.pacer.lockstep_wall
        return self.stat("lockstep_steps") * self.period_us * 1e-6 / wall if wall > 0 else 0.0

    @property
    def client_autopilot(self) -> int:
        """The MAV_AUTOPILOT of the client's HEARTBEAT (``lockstep.CLIENT_UNKNOWN``: none yet)."""
        return self.frame["client_autopilot"]

    def stat(self, name: str) -> int:
        return int(self.stats[name][0])

    def count(self, name: str, n: int = 1) -> None:
        self.stats[name] += n

    def summary(self) -> dict[str, Any]:
        d: dict[str, Any] = {"sim_time_s": round(self.sim.t_us * 1e-6, 6), "rtf": round(self.rtf, 2)}
        d.update({k: self.stat(k) for k in STAT_NAMES})
        d["refused_clients"] = self.refused_clients
        steps = self.stat("lockstep_steps")
        if self._cpu_lockstep >= 0 and steps:
            end = self._cpu_end if self._cpu_end >= 0 else time.process_time()
            d["cpu_us_per_step"] = round((end - self._cpu_lockstep) / steps * 1e6, 1)
        if self.zenoh is not None:
            d["zenoh_published"] = self.zenoh.published
            d["zenoh_dropped"] = self.zenoh.dropped
        return d

    def bind(self) -> int:
        """Open the listening socket; returns the port (0 on a Unix-domain socket)."""
        return self.listener.bind()

    def serve(self) -> dict[str, Any]:
        """Run until stopped or the duration is flown; returns the summary."""
        if self.listener.sock is None:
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
                if self.link is None:
                    self._wait_for_client()
                elif self.lockstep or self.options.wait_first_answer:
                    self._lockstep_loop()
                else:
                    self._freewheel_loop()
        finally:
            self._cpu_end = time.process_time()
            self._close()
        s = self.summary()
        self._say(f"simulated {s['sim_time_s']:.3f} s, real-time factor {s['rtf']:.1f}x in lockstep")
        return s

    def attach(self, link: Link) -> None:
        """Serve the client on ``link``; the pending frame is sent to it at once (frozen time resumes
        here). One lockstep client at a time: while one is connected, a new one is closed at once,
        counted and announced (no other local process can answer frames in its place)."""
        if self.link is not None:
            link.close()
            self.refused_clients += 1
            where = f" from {link.peer}" if link.peer else ""
            self._say(f"a second client{where} refused: one lockstep client at a time")
            self._announce("refused", refused_clients=self.refused_clients)
            return
        link.set_timeout(self.options.resend_s)
        self.link = link
        self.count("connections")
        self.sender.seq = 0
        self.frame.drop_received()  # a fresh stream
        self.frame["client_autopilot"] = lockstep.CLIENT_UNKNOWN
        self._say(f"client connected from {link.peer}" if link.peer else "client connected")
        self._announce("client", connections=self.stat("connections"))
        self.pacer.anchor(self.sim.t_us)
        self._send_logged(self.frame.sent_frame())

    def feed(self) -> None:
        """Read what the attached client sent (all of it; an in-process client, :class:`MemoryLink`)
        and answer it as the lockstep loop does."""
        link = self.link
        while link is not None and self.link is link:
            n = link.recv_into(self.frame.receive_view())
            if n <= 0:
                return
            self._received(self.frame.run(n, FR.RX))

    # --- connection handling -----------------------------------------------------------------------
    def _say(self, text: str) -> None:
        print(f"heli-sitl sim: {text}", file=self.log, flush=True)

    def _announce(self, event: str, **fields: Any) -> None:
        if self.options.announce is not None:
            self.options.announce({"event": event, "t": self.sim.t_us * 1e-6, **fields})

    def _done(self) -> bool:
        return self._stop or (self._end_frame is not None and self._vint[VI.frame] >= self._end_frame)

    def _wait_for_client(self) -> None:
        link = self.listener.accept(wait=0.5)
        if link is None:
            self._publish_sim()
            return
        self.attach(link)

    def _detach(self) -> None:
        if self.link is not None:
            self.link.close()
            self.link = None

    def _check_new_client(self) -> None:
        """Accept a waiting connection without blocking: refused while a client is connected (a
        restarted autopilot connects once the old connection has ended)."""
        link = self.listener.accept()
        if link is not None:
            self.attach(link)

    def _lost_client(self) -> None:
        self.count("disconnects")
        self._say(f"client disconnected at t = {self.sim.t_us * 1e-6:.3f} s; vehicle frozen")
        self._announce("disconnect", disconnects=self.stat("disconnects"))
        self._detach()
        self.frame.drop_received()
        self._publish_sim()

    def _close(self) -> None:
        self.frame.commit()
        self._detach()
        self.listener.close()
        if self.tlog is not None:
            self.tlog.close()
        if self.csv is not None:
            n = self.csv.close()
            self._say(f"wrote {n} rows of ground truth to {self.csv.path}")
        if self.zenoh is not None:
            self._publish_sim()
            self.zenoh.close()

    # --- the loops ---------------------------------------------------------------------------------
    def _lockstep_loop(self) -> None:
        """Advance one period per answer to the pending frame; re-send the frame on a silent client."""
        link = self.link
        assert link is not None
        frame, pacer = self.frame, self.pacer
        recv, run = link.recv_into, frame.run
        checks = 0
        t_wall = time.perf_counter()
        while self.link is link and not self._done():
            n = recv(frame.receive_view())
            if n < 0:
                self._lost_client()
                break
            if n == 0:  # nothing within the re-send wait: the pending frame again
                now = time.perf_counter()
                pacer.lockstep_wall += now - t_wall
                t_wall = now
                if lockstep.resends_to(self.client_autopilot):
                    self.count("resends")
                    self._send_logged(frame.pending())
                else:
                    self.count("resends_withheld")
                self._check_new_client()
                self._progress()
                continue
            code = run(n, FR.RX)
            if code != FR.DONE:
                self._received(code)
            now = time.perf_counter()
            pacer.lockstep_wall += now - t_wall
            t_wall = now
            checks += 1
            if checks >= 256:
                checks = 0
                self._check_new_client()
                self._progress()

    def _freewheel_loop(self) -> None:
        """Frames flow at the pace of the clock until the first actuator message arrives."""
        link = self.link
        assert link is not None
        frame, pacer = self.frame, self.pacer
        while self.link is link and not self.lockstep and not self._done():
            wait = pacer.due(self.sim.t_us + self.period_us) - time.perf_counter()
            # behind the clock (a busy machine), the link is still read before the next frame:
            # else a client's answers would never be seen and the SITL would freewheel for ever
            n = link.recv_ready(frame.receive_view(), wait)
            if n < 0:
                self._lost_client()
                return
            if n > 0:
                self._received(frame.run(n, FR.RX))
                continue
            self._received(self._run(0, FR.PHYSICS))
            self.count("freewheel_steps")
            self._progress()

    def _received(self, code: int) -> None:
        """Finish what :meth:`Frame.run` began: send each frame built, until the received bytes are
        read (or the client is gone)."""
        while code != FR.DONE:
            if code & 0xFF == FR.STEPPED:
                if not self._stepped(code) or not code & FR.MORE:
                    return
                code = self.frame.run(0, FR.RX)
            else:
                code = self._hook(code)
                if self.link is None:  # a send failed: the rest of what it sent is dropped
                    return

    def _run(self, received: int, entry: int) -> int:
        """:meth:`Frame.run` and its hooks until it is done or a frame is built."""
        code = self.frame.run(received, entry)
        while code & 0xFF not in (FR.DONE, FR.STEPPED):
            code = self._hook(code)
        return code

    def _stepped(self, code: int) -> bool:
        """A frame was built: paced, sent; False when the client is gone."""
        t_us = self.sim.t_us
        if code & FR.FIRST_ANSWER:
            self._begin_lockstep(t_us - self.period_us)
        if self.lockstep:  # (freewheeling is paced by its loop)
            self.pacer.wait(t_us)
        if code & FR.CSV_FULL and self.csv is not None:
            self.csv.take_chunk()
        if code & FR.ZENOH_SIM:
            self._publish_sim()
        link = self.link
        if link is None:  # a frame built while no client (the start): sent when one connects
            self.frame.unsend()
            return False
        if not link.send(self.frame.sent_frame()):  # a client that does not read, or is gone
            self.frame.unsend()
            self.count("send_failures")
            self._lost_client()
            return False
        return True

    def _begin_lockstep(self, t_us: int) -> None:
        self.lockstep = True
        self._cpu_lockstep = time.process_time()
        self.pacer.anchor(t_us)
        self._say(f"lockstep from t = {t_us * 1e-6:.3f} s")
        if self.options.announce is not None:
            self.options.announce({"event": "lockstep", "t": t_us * 1e-6})

    def _progress(self) -> None:
        r = self.options.report_s
        now = time.perf_counter()
        if r > 0 and now - self._report_wall >= r:
            if self._report_wall > 0:
                self._say(f"t = {self.sim.t_us * 1e-6:.1f} s, real-time factor {self.rtf:.1f}x")
            self._report_wall = now
        if self.zenoh is not None and self.link is None:
            self._publish_sim()

    def _send_logged(self, data: memoryview | bytes) -> bool:
        """Send ``data`` (whole frames) outside the frame's path, logged and counted."""
        link = self.link
        if link is None:
            return False
        if not link.send(data):
            self.count("send_failures")
            self._lost_client()
            return False
        self.count("frames_sent")
        if self.tlog is not None:
            self.tlog.write(self.sim.t_us, bytes(data))
        return True

    # --- what the frame asks of Python ---------------------------------------------------------------
    def _hook(self, code: int) -> int:
        """Do the Python part the frame stopped for; returns the code of its resumption."""
        f, sim = self.frame, self.sim
        if code == FR.COMMAND:
            msg = decode_frame(self.mav, f.received(f["cmd_off"], f["cmd_len"]))
            if msg is None:
                self.count("bad_data")
            else:
                self._on_command(msg)
                if self.link is None:  # its acknowledgement could not be sent: the client is gone
                    return FR.DONE
        elif code == FR.PREP_WIND:
            sim.prepare_wind(f["wind_code"])
        elif code == FR.REFILL:
            self.sensors.refill_if_low()
        elif code == FR.PHYSICS_HOOK:
            sim.run = float(actuators.rotor_setpoint(f.cmd))
            self._touchdown = sim.advance()
        elif code == FR.EVENTS:
            self._events(f["event"])
        elif code == FR.GPS_HOOK:
            self._gps_report()
        elif code == FR.SENSOR_HOOK:
            self._faulty_readings()
        elif code == FR.CLIENT:
            autopilot = self.client_autopilot
            if not lockstep.resends_to(autopilot):
                self._say("the client is PX4: a silent client is waited for, its frame not re-sent")
            self._announce("client_autopilot", autopilot=autopilot)
        elif code == FR.TLOG_FULL:
            assert self.tlog is not None
            self.tlog.flush()
        else:  # pragma: no cover - run_frame and this module are edited together
            raise RuntimeError(f"frame code {code}")
        return f.run(0, FR.RESUME)

    def _events(self, ev: int) -> None:
        """The period's events as STATUSTEXT (this frame's, before its HEARTBEAT)."""
        if ev & FR.EV_DIVERGED:
            self.count("diverged")
            self._statustext("model out of its domain: vehicle stopped", mavlink.MAV_SEVERITY_CRITICAL)
        if ev & FR.EV_TOUCHDOWN:
            event = self._touchdown if self._touchdown is not None else self.sim.touchdown()
            self._touchdown = None
            if event is not None:
                self.count("touchdowns")
                hard = " (hard landing)" if event.hard else ""
                if event.hard:
                    self.count("hard_landings")
                severity = mavlink.MAV_SEVERITY_WARNING if event.hard else mavlink.MAV_SEVERITY_INFO
                self._statustext(f"touchdown at {event.sink_rate:.2f} m/s{hard}", severity)

    def _statustext(self, text: str, severity: int) -> None:
        """A STATUSTEXT in the next frame built (and a console line)."""
        self._say(f"t = {self.sim.t_us * 1e-6:.3f} s: {text}")
        self.frame.add_extra(pack(self.sender, self.mav.statustext_encode(severity, text[:50].encode())))

    def _set_hooks(self) -> None:
        """Which parts of the frame need Python now: the readings and the GPS while faults act, the
        GPS during outages or a fix loss, the physics of effect objects."""
        s = self.sensors
        hooks = FR.HOOK_SENSORS if self.faults.any else 0
        if self.faults.any or s.outages or s.gps_failed or not self._last_gps_fix:
            hooks |= FR.HOOK_GPS
        if not self.sim.fast:
            hooks |= FR.HOOK_PHYSICS
        self.frame["hooks"] = hooks

    def _on_command(self, msg: Any) -> None:
        t_us = self.sim.t_us
        if self.tlog is not None:
            self.tlog.write(t_us, msg.get_msgbuf())
        if not self.commands.for_us(msg):
            self.count("ignored_messages")
            return
        self.count("commands")
        result = self.commands.handle(msg, t_us)
        self._set_hooks()
        ack = self.mav.command_ack_encode(
            msg.command, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent()
        )
        self._send_logged(pack(self.sender, ack))

    def _gps_report(self) -> None:
        """The GPS report of this frame (sampled by the frame) as the receiver delivers it: its fix
        (outages, a commanded loss) and faults; a fix lost or regained is said in the next frame."""
        t_us = self.sim.t_us
        fix = self.sensors.last_fix(t_us)
        if self.faults.any:
            fix = self._faulty_gps(t_us, fix)
        if fix.fix != self._last_gps_fix:
            self._last_gps_fix = fix.fix
            if not fix.fix:
                self.count("gps_fix_losses")
            self._statustext(
                "GPS fix lost" if not fix.fix else "GPS fix regained", mavlink.MAV_SEVERITY_WARNING
            )
            self._set_hooks()
        g = self.frame.gps
        vn, ve, vd = fix.vel_ned
        g[:] = (
            fix.time_usec, float(fix.fix), fix.lat_deg, fix.lon_deg, fix.alt_m, fix.eph_m, fix.epv_m,
            vn, ve, vd, fix.satellites,
        )  # fmt: skip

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

    def _faulty_readings(self) -> None:
        """The HIL_SENSOR readings of this frame as the faulty units deliver them."""
        f = self.frame
        values = self.sensors.values
        out, flags = self._faulty(self.sim.t, tuple(values.tolist()), f["sensor_flags"])
        values[:] = out
        f["sensor_flags"] = flags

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

    # --- zenoh ---------------------------------------------------------------------------------------
    def _publish_sim(self) -> None:
        if self.zenoh is None:
            return
        d = self.summary()
        s = self.sensors
        lost = s.fix_lost(self.sim.t)
        d.update(
            time_usec=self.sim.t_us,
            connected=self.link is not None,
            lockstep=self.lockstep,
            speed=self.options.speed or "max",
            seed=self.seed,
            sensors={
                "imu_rate_hz": 1e6 / self.period_us,
                "gps_fix": not lost,
                "gps_satellites": 0 if lost else self.scenario.sensors.gps.satellites,
                "gps_failed_by_command": s.gps_failed,
                "accel_bias": [float(v) for v in s.imu_bias[:3]],
                "gyro_bias": [float(v) for v in s.imu_bias[3:]],
                "baro_drift_hpa": s.baro_drift,
            },
            touchdowns=[
                {"t": e.t, "sink_rate": e.sink_rate, "hard": e.hard} for e in self.sim.touchdowns[-10:]
            ],
        )
        self.zenoh.publish_sim(d)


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
