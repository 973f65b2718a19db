"""One SITL frame, compiled: actuators -> physics -> sensors -> messages -> recorders.

:func:`run_frame` is the whole per-frame work of the lockstep in one compiled call, in the order of
PX4's SIH: the answer is found in the received bytes (``mavlink.stream.scan``) and judged by the
lockstep rule (:mod:`lockstep`), the actuator rules update the held inputs (:mod:`actuators`), the
vehicle advances one period (:mod:`vehicle_sim`), the sensors sample it (:mod:`sensors`), the
messages that are due (:mod:`schedule`) are built into the frame to send (:mod:`messages`), and the
recorders take their rows (:mod:`recorders`). The pieces' own functions do the work; this module
only calls them in order on the memory of the pieces (the vehicle's, the sensors' and the frame's
records), so that a frame costs one call from Python.

Whatever needs Python stops the call with a code and is resumed after it (:class:`Frame`): a
``COMMAND_LONG`` (decoded by pymavlink, :mod:`commands`), the Dryden filters' discretization and
the sensors' noise refill (numpy and scipy), the physics of effect objects, the STATUSTEXT of an
event, the GPS report and the HIL_SENSOR readings while faults act (:mod:`faults`, in Python), a
full recorder buffer. A normal frame needs none of these.
"""

from __future__ import annotations

import math

import numpy as np

from heli_sitl.compiled import kernel
from heli_sitl.mavlink import codecs
from heli_sitl.mavlink import dialect as D
from heli_sitl.mavlink.stream import scan
from heli_sitl.model import state as S
from heli_sitl.sim import actuators, lockstep, messages, recorders, schedule, sensors
from heli_sitl.sim import vehicle_sim as VS
from heli_sitl.sim.layout import Record
from heli_sitl.sim.recorders import CSV_COLS, CSV_ROWS, TLOG_BYTES, Z_COLS, Z_ROWS
from heli_sitl.sim.schedule import SCHEDULE

RX_BYTES = 1 << 16  # received bytes waiting to be read (a frame cut at the end waits for its rest)
EXTRA_BYTES = 1 << 14  # messages for the next frame (STATUSTEXT of events and commands)
OUT_BYTES = EXTRA_BYTES + 4096  # the frame being sent: those, its messages, HIL_SENSOR last
TLOG_ROOM = 2 * OUT_BYTES + 512  # the telemetry log's buffer is written out before less is free

STAT_NAMES = (
    "frames_sent", "lockstep_steps", "freewheel_steps", "resends", "stale_answers", "clamped",
    "nonfinite", "bad_data", "ignored_messages", "commands", "connections", "disconnects",
    "send_failures", "touchdowns", "hard_landings", "gps_fix_losses", "diverged", "resends_withheld",
)  # fmt: skip
STATS = Record("Stats", np.int64, **dict.fromkeys(STAT_NAMES, 1))
ST = STATS.offsets

# the frame's numbers: the last controls received, a float32 scratch, the GPS report to send (time
# [us], fix, lat, lon [deg], alt [m], eph, epv [m], v_n, v_e, v_d [m/s], satellites), the main
# rotor's nominal speed [rad/s], the CSV chunk and the zenoh snapshot ring
FRAME_F = Record(
    "FrameF", controls=16, scratch=1, gps=11, omega_mr=1, csv=(CSV_ROWS, CSV_COLS), zenoh=(Z_ROWS, Z_COLS)
)
# its whole numbers: the stage to resume at, where reading stopped in the received bytes and where
# they end, the lengths of the frame built and of the messages for the next, where its HIL_SENSOR
# is, the sequence number and ids of the sender, whether lockstep has begun, whether the frame built
# awaits its send, whether GPS, magnetometer and barometer are due, the HIL_SENSOR flags, the flags
# of the frame, which parts need Python (HOOK_*), the GPS satellites, the vehicle's domain count
# before the period, the events of the period, the command frame to decode, the Dryden code, the
# scan's scratch; the records of the counters, the schedule and the recorders
FRAME_I = Record(
    "FrameI", np.int64, stage=1, rx_pos=1, rx_end=1, out_len=1, extra_len=1, pending=1, pending_len=1,
    seq=1, sysid=1, compid=1, lockstep=1, unsent=1, gps_due=1, mag=1, baro=1, sensor_flags=1, flags=1,
    hooks=1, satellites=1, diverged=1, event=1, cmd_off=1, cmd_len=1, wind_code=1, client_autopilot=1,
    found=2,
    stats=STATS.size, schedule=SCHEDULE.size,
    csv=recorders.CSV_STATE.size, tlog=recorders.TLOG_STATE.size, zenoh=recorders.ZENOH_STATE.size,
)  # fmt: skip
# its bytes: received, the frame being sent, the messages for the next frame, the telemetry log's
FRAME_B = Record("FrameB", np.uint8, rx=RX_BYTES, out=OUT_BYTES, extra=EXTRA_BYTES, tlog=TLOG_BYTES)
FF, FI, FB = FRAME_F.offsets, FRAME_I.offsets, FRAME_B.offsets

# where run_frame starts or resumes
RX, PHYSICS, AFTER_PHYSICS, MESSAGES, GPS_PACK, SENSOR_PACK, RESUME = range(7)
# what it returns: done (nothing to send), a frame built (to send), or what Python must do first
(
    DONE, STEPPED, COMMAND, PREP_WIND, REFILL, PHYSICS_HOOK, EVENTS, GPS_HOOK, SENSOR_HOOK, TLOG_FULL, CLIENT,
) = range(11)  # fmt: skip
GO_ON = -1  # between the stages: on to the next
# flags of STEPPED
FIRST_ANSWER, ZENOH_SIM, CSV_FULL, MORE = 1 << 8, 1 << 9, 1 << 10, 1 << 11
# events of a period
EV_DIVERGED, EV_TOUCHDOWN = 1, 2
# the parts done in Python: the readings through the faults, the GPS report, the physics of effects
HOOK_SENSORS, HOOK_GPS, HOOK_PHYSICS = 1, 2, 4

N_SCHED = SCHEDULE.size
N_CSV, N_TLOG, N_ZENOH = recorders.CSV_STATE.size, recorders.TLOG_STATE.size, recorders.ZENOH_STATE.size
_CRC = D.CRC_EXTRAS
_ACT, _CMD, _HEARTBEAT = D.MSG_HIL_ACTUATOR_CONTROLS, D.MSG_COMMAND_LONG, D.MSG_HEARTBEAT
_BASE_FLAGS = D.ACCEL_BITS | D.GYRO_BITS
_MAG_BITS, _BARO_BITS = D.MAG_BITS, D.BARO_BITS
_RPM = 30.0 / math.pi
V, VI, SN = VS.V, VS.VI, sensors.SN
SH = schedule


@kernel
def _commit(fint: np.ndarray) -> None:
    """The frame built last was sent: counted, and its telemetry-log entries kept."""
    if fint[FI.unsent]:
        fint[FI.stats + ST.frames_sent] += 1
        fint[FI.tlog + recorders.TV.commit] = fint[FI.tlog + recorders.TV.n]
        fint[FI.unsent] = 0


@kernel
def _compact(fbyte: np.ndarray, fint: np.ndarray, pos: int) -> None:
    """The received bytes from ``pos`` on (a frame cut at the end) moved to the front."""
    end = fint[FI.rx_end]
    for k in range(end - pos):
        fbyte[FB.rx + k] = fbyte[FB.rx + pos + k]
    fint[FI.rx_end] = end - pos
    fint[FI.rx_pos] = 0


@kernel
def _receive(
    vbuf: np.ndarray, vint: np.ndarray, cmd: np.ndarray, prog: np.ndarray, fnum: np.ndarray, fint: np.ndarray,
    fbyte: np.ndarray,
) -> int:  # fmt: skip
    """Read frames from the received bytes until an answer advances time (GO_ON), a command is
    found (COMMAND), the client's HEARTBEAT names another autopilot (CLIENT), the telemetry log
    needs room (TLOG_FULL) or no whole frame is left (DONE)."""
    rx = fbyte[FB.rx : FB.rx + RX_BYTES]
    tlog = fbyte[FB.tlog : FB.tlog + TLOG_BYTES]
    tst = fint[FI.tlog : FI.tlog + N_TLOG]
    found = fint[FI.found : FI.found + 2].reshape((1, 2))
    period = vint[VI.period_us]
    t_us = vint[VI.frame] * period
    while True:
        if tst[recorders.TV.on] and tst[recorders.TV.n] + TLOG_ROOM > TLOG_BYTES:
            return TLOG_FULL
        pos, end = fint[FI.rx_pos], fint[FI.rx_end]
        count, nxt, bad = scan(rx, pos, end, _CRC, found)
        fint[FI.stats + ST.bad_data] += bad
        if count == 0:
            _compact(fbyte, fint, nxt)
            return DONE
        s, n = found[0, 0], found[0, 1]
        fint[FI.rx_pos] = s + n
        v2 = rx[s] == 0xFD
        if v2:
            mid = np.int64(rx[s + 7]) | np.int64(rx[s + 8]) << 8 | np.int64(rx[s + 9]) << 16
        else:
            mid = np.int64(rx[s + 5])
        if mid == _ACT and v2:
            recorders.tlog_frames(tlog, tst, rx, s, s + n, t_us)
            tst[recorders.TV.commit] = tst[recorders.TV.n]
            controls = fnum[FF.controls : FF.controls + 16]
            scratch = fnum[FF.scratch : FF.scratch + 1].view(np.float32)
            t, _, mode = codecs.hil_actuator_controls_unpack(rx, s, controls, scratch)
            if lockstep.is_stale(t, t_us, period):
                fint[FI.stats + ST.stale_answers] += 1
                continue
            actuators.apply_controls(controls, mode, prog, vbuf[V.u : V.u + S.N_INPUTS], cmd)
            fint[FI.stats + ST.nonfinite] += cmd[0].nonfinite
            fint[FI.stats + ST.clamped] += cmd[0].clamped
            fint[FI.stats + ST.lockstep_steps] += 1
            return GO_ON
        if mid == _CMD:
            fint[FI.cmd_off], fint[FI.cmd_len] = s, n
            return COMMAND
        if mid == _HEARTBEAT:  # its MAV_AUTOPILOT decides the re-send rule (lockstep.resends_to)
            head = 10 if v2 else 6
            autopilot = np.int64(rx[s + head + 5]) if rx[s + 1] > 5 else 0  # MAVLink 2 trims zeros
            if autopilot != fint[FI.client_autopilot]:
                fint[FI.client_autopilot] = autopilot
                return CLIENT
            continue
        fint[FI.stats + ST.ignored_messages] += 1


@kernel
def _physics(vbuf: np.ndarray, vint: np.ndarray, cmd: np.ndarray, fnum: np.ndarray, fint: np.ndarray) -> int:
    """The period: the CSV row begun, the vehicle advanced (PREP_WIND first when the Dryden filters
    ask for it, PHYSICS_HOOK for Python's physics of effect objects)."""
    period = vint[VI.period_us]
    frame = vint[VI.frame]
    rows = fnum[FF.csv : FF.csv + CSV_ROWS * CSV_COLS].reshape((CSV_ROWS, CSV_COLS))
    cst = fint[FI.csv : FI.csv + N_CSV]
    recorders.csv_begin(
        rows, cst, frame, frame * period, vbuf[V.u : V.u + S.N_INPUTS], vbuf[V.z : V.z + S.N_STATES]
    )
    fint[FI.diverged] = vint[VI.diverged]
    if not fint[FI.hooks] & HOOK_PHYSICS:  # the vehicle's own compiled period (no effect objects)
        code = VS.advance_fast(vbuf, vint, actuators.rotor_setpoint(cmd))
        if code < 0:
            fint[FI.wind_code] = -code
            fint[FI.stage] = PHYSICS
            return PREP_WIND
        return GO_ON
    fint[FI.stage] = AFTER_PHYSICS
    return PHYSICS_HOOK


@kernel
def _after_physics(vbuf: np.ndarray, vint: np.ndarray, fnum: np.ndarray, fint: np.ndarray) -> int:
    """The CSV row completed; EVENTS when the period left the model's domain or touched down."""
    rows = fnum[FF.csv : FF.csv + CSV_ROWS * CSV_COLS].reshape((CSV_ROWS, CSV_COLS))
    cst = fint[FI.csv : FI.csv + N_CSV]
    frame = vint[VI.frame] - 1
    if cst[recorders.CV.on] and frame % cst[recorders.CV.every] == 0:
        if recorders.csv_end(rows, cst, vbuf[V.out_start : V.out_start + S.N_OUT]):
            fint[FI.flags] |= CSV_FULL
    ev = 0
    if vint[VI.diverged] != fint[FI.diverged]:
        ev |= EV_DIVERGED
    if vint[VI.touchdown]:
        ev |= EV_TOUCHDOWN
    fint[FI.event] = ev
    if ev:
        fint[FI.stage] = MESSAGES
        return EVENTS
    return GO_ON


@kernel
def _next_seq(fint: np.ndarray) -> int:
    s = fint[FI.seq]
    fint[FI.seq] = (s + 1) & 0xFF
    return s


@kernel
def _messages(
    vbuf: np.ndarray, vint: np.ndarray, sbuf: np.ndarray, sint: np.ndarray, cmd: np.ndarray,
    fnum: np.ndarray, fint: np.ndarray, fbyte: np.ndarray, stage: int,
) -> int:  # fmt: skip
    """The messages due in the frame now, into the frame to send (HIL_SENSOR last), then the
    recorders' snapshot; STEPPED, or a hook (REFILL, GPS_HOOK, SENSOR_HOOK) resumed at ``stage``."""
    t_us = vint[VI.frame] * vint[VI.period_us]
    out = fbyte[FB.out : FB.out + OUT_BYTES]
    sched = fint[FI.schedule : FI.schedule + N_SCHED]
    scratch = fnum[FF.scratch : FF.scratch + 1].view(np.float32)
    x = vbuf[V.z : V.z + S.N_STATES]
    v_ned = vbuf[V.v_ned : V.v_ned + 3]
    e = vbuf[V.e : V.e + S.N_EXT]
    y = vbuf[V.out : V.out + S.N_OUT]
    sysid, compid = fint[FI.sysid], fint[FI.compid]
    gps = fnum[FF.gps : FF.gps + 11]
    if stage == MESSAGES:
        if sensors.needs_refill(sint):
            fint[FI.stage] = MESSAGES
            return REFILL
        pos = fint[FI.extra_len]  # the messages left for this frame first
        for k in range(pos):
            out[k] = fbyte[FB.extra + k]
        fint[FI.extra_len] = 0
        gps_due = schedule.due(sched, SH.GPS, t_us)
        fint[FI.gps_due] = gps_due
        if gps_due:  # the truth recorded before the GPS reads its delay line (else with the IMU)
            sensors.record_truth(sbuf, sint, x, v_ned)
        if schedule.due(sched, SH.HEARTBEAT, t_us):
            pos += messages.heartbeat_frame(out, pos, _next_seq(fint), sysid, compid)
        fint[FI.out_len] = pos
        if gps_due:
            sensors.gps_sample(sbuf, sint, t_us)
            g = sbuf[SN.gps_out : SN.gps_out + 7]
            gps[0], gps[1] = g[0], 1.0
            gps[2], gps[3], gps[4] = g[1], g[2], g[3]
            gps[5], gps[6] = sbuf[SN.eph], sbuf[SN.epv]
            gps[7], gps[8], gps[9] = g[4], g[5], g[6]
            gps[10] = fint[FI.satellites]
            if fint[FI.hooks] & HOOK_GPS:
                fint[FI.stage] = GPS_PACK
                return GPS_HOOK
        stage = GPS_PACK
    if stage == GPS_PACK:
        pos = fint[FI.out_len]
        if fint[FI.gps_due]:
            pos += messages.hil_gps_frame(
                out, pos, int(gps[0]), gps[1] != 0.0, gps[2], gps[3], gps[4], gps[5], gps[6], gps[7], gps[8],
                gps[9], int(gps[10]), _next_seq(fint), sysid, compid,
            )  # fmt: skip
        if schedule.due(sched, SH.RPM, t_us):
            rpm = vbuf[V.omega] * fnum[FF.omega_mr] * _RPM
            pos += messages.raw_rpm_frame(out, pos, rpm, _next_seq(fint), sysid, compid, scratch)
        state_link = schedule.due(sched, SH.STATE, t_us)
        tst = fint[FI.tlog : FI.tlog + N_TLOG]
        state_log = tst[recorders.TV.on] != 0 and schedule.due(sched, SH.STATE_LOG, t_us)
        if state_link or state_log:
            n = messages.hil_state_quaternion_frame(
                out, pos, t_us, x, v_ned, e, y[S.O_A_X : S.O_A_Z + 1], sbuf[SN.geo : SN.geo + 5],
                _next_seq(fint), sysid, compid, scratch,
            )  # fmt: skip
            if state_link:
                pos += n
            else:  # in the log only: written now (the frame's messages are logged when sent)
                recorders.tlog_frames(fbyte[FB.tlog : FB.tlog + TLOG_BYTES], tst, out, pos, pos + n, t_us)
                tst[recorders.TV.commit] = tst[recorders.TV.n]
        flags = _BASE_FLAGS
        mag = schedule.due(sched, SH.MAG, t_us)
        if mag:
            flags |= _MAG_BITS
        baro = schedule.due(sched, SH.BARO, t_us)
        if baro:
            flags |= _BARO_BITS
        fint[FI.out_len] = pos
        bias = vbuf[V.bias : V.bias + VS.N_BIAS]
        if fint[FI.hooks] & HOOK_SENSORS:  # the readings go through the faults (Python) first
            sensors.sensor_frame(x, y, bias, v_ned, sbuf, sint, not fint[FI.gps_due], mag, baro)
            fint[FI.mag], fint[FI.baro] = mag, baro
            fint[FI.sensor_flags] = flags
            fint[FI.stage] = SENSOR_PACK
            return SENSOR_HOOK
        n = sensors.sensor_message(
            x, y, bias, v_ned, sbuf, sint, not fint[FI.gps_due], mag, baro, out, pos, t_us, flags,
            _next_seq(fint), sysid, compid, scratch,
        )  # fmt: skip
    else:  # SENSOR_PACK: the readings as the faulty units deliver them
        pos = fint[FI.out_len]
        values = sbuf[SN.values : SN.values + 13]
        flags = fint[FI.sensor_flags]
        n = messages.hil_sensor_frame(out, pos, t_us, values, flags, _next_seq(fint), sysid, compid, scratch)
    fint[FI.pending], fint[FI.pending_len] = pos, n
    pos += n
    fint[FI.out_len] = pos
    # the recorders: the zenoh snapshot, the frame's messages into the telemetry log (kept when sent)
    zst = fint[FI.zenoh : FI.zenoh + N_ZENOH]
    if zst[recorders.ZV.on] and schedule.due(sched, SH.ZENOH_STATE, t_us):
        recorders.zenoh_snapshot(
            fnum[FF.zenoh : FF.zenoh + Z_ROWS * Z_COLS].reshape((Z_ROWS, Z_COLS)), zst, t_us, x,
            vbuf[V.u : V.u + S.N_INPUTS], vbuf[V.omega], e, vint[VI.touching] > 0, y, v_ned,
            actuators.rotor_run(cmd), cmd[0].armed,
        )  # fmt: skip
    flags = fint[FI.flags]
    fint[FI.flags] = 0
    if zst[recorders.ZV.on] and schedule.due(sched, SH.ZENOH_SIM, t_us):
        flags |= ZENOH_SIM
    tst = fint[FI.tlog : FI.tlog + N_TLOG]
    recorders.tlog_frames(fbyte[FB.tlog : FB.tlog + TLOG_BYTES], tst, out, 0, pos, t_us)
    fint[FI.unsent] = 1
    return STEPPED | flags


@kernel
def run_frame(
    vbuf: np.ndarray, vint: np.ndarray, sbuf: np.ndarray, sint: np.ndarray, cmd: np.ndarray,
    prog: np.ndarray, fnum: np.ndarray, fint: np.ndarray, fbyte: np.ndarray, received: int, entry: int,
) -> int:  # fmt: skip
    """The frame's work from ``entry``: RX after ``received`` new bytes, PHYSICS for a step without
    an answer, MESSAGES for the frame of the time now, RESUME where the last call stopped.

    Returns STEPPED (with its flags) when a frame is built to send (its telemetry-log entries are
    kept at the next call unless Python takes them back: a failed send), DONE when the received
    bytes hold no whole frame more, else what Python must do before it resumes (:class:`Frame`).
    ``vbuf``, ``vint``: the vehicle's records; ``sbuf``, ``sint``: the sensors'; ``cmd``: the
    actuator rules' held state (``actuators.ACTUATOR_STATE``), ``prog`` the input map's program
    they read the controls through; ``fnum``, ``fint``, ``fbyte``: the
    frame's.
    """
    if entry == RESUME:
        stage = fint[FI.stage]
    else:
        stage = entry
        _commit(fint)
    if stage == RX:
        fint[FI.rx_end] += received
        code = _receive(vbuf, vint, cmd, prog, fnum, fint, fbyte)
        if code != GO_ON:
            fint[FI.stage] = RX
            return code
        if not fint[FI.lockstep]:
            fint[FI.lockstep] = 1
            fint[FI.flags] |= FIRST_ANSWER
        stage = PHYSICS
    if stage == PHYSICS:
        code = _physics(vbuf, vint, cmd, fnum, fint)
        if code != GO_ON:
            return code
        stage = AFTER_PHYSICS
    if stage == AFTER_PHYSICS:
        code = _after_physics(vbuf, vint, fnum, fint)
        if code != GO_ON:
            return code
        stage = MESSAGES
    code = _messages(vbuf, vint, sbuf, sint, cmd, fnum, fint, fbyte, stage)
    if code & 0xFF == STEPPED:
        fint[FI.stage] = RX
        if fint[FI.rx_pos] < fint[FI.rx_end]:
            code |= MORE
        else:
            fint[FI.rx_pos] = 0
            fint[FI.rx_end] = 0
    return code


class FrameSender:
    """The frame's sender for messages packed in Python (``framing.pack``): ids, and the sequence
    number kept in the frame's memory, shared with the compiled frame."""

    __slots__ = ("_fint", "srcComponent", "srcSystem")

    def __init__(self, fint: np.ndarray) -> None:
        self._fint = fint
        self.srcSystem = int(fint[FI.sysid])
        self.srcComponent = int(fint[FI.compid])

    @property
    def seq(self) -> int:
        return int(self._fint[FI.seq])

    @seq.setter
    def seq(self, value: int) -> None:
        self._fint[FI.seq] = value


class Frame:
    """The frame's memory (``fnum``, ``fint``, ``fbyte``: the ``FRAME_*`` records), the views the
    pieces own in it, and :meth:`run` (:func:`run_frame` on the vehicle's, the sensors' and this
    memory)."""

    def __init__(
        self, sim: VS.VehicleSim, sens: sensors.Sensors, sysid: int, compid: int, program: np.ndarray
    ) -> None:
        self.fnum = FRAME_F.flat(FRAME_F.new())
        self.fint = FRAME_I.flat(FRAME_I.new())
        self.fbyte = FRAME_B.flat(FRAME_B.new())
        fi = self.fint
        fi[FI.sysid], fi[FI.compid] = sysid, compid
        fi[FI.satellites] = sens.config.gps.satellites
        fi[FI.stage] = MESSAGES
        fi[FI.client_autopilot] = lockstep.CLIENT_UNKNOWN
        self.fnum[FF.omega_mr] = sim.vehicle["Omega_mr"]
        self.sender = FrameSender(fi)
        self.stats = fi[FI.stats : FI.stats + STATS.size].view(STATS.dtype)  # read and counted by name
        self.schedule = schedule.Schedule(fi[FI.schedule : FI.schedule + SCHEDULE.size])
        self.cmd = np.zeros(1, dtype=actuators.ACTUATOR_STATE)  # the actuator rules' held state
        self.program = program  # HIL_ACTUATOR_CONTROLS -> the deltas and the rotor setpoint (inputmap)
        self._args = (sim.buf, sim.ibuf, sens.buf, sens._st, self.cmd, program, self.fnum, fi, self.fbyte)
        self.gps = self.fnum[FF.gps : FF.gps + 11]
        b = memoryview(self.fbyte)
        self.rx = b[FB.rx : FB.rx + RX_BYTES]
        self.out = b[FB.out : FB.out + OUT_BYTES]
        # the recorders' parts (recorders.CsvRecorder, TlogRecorder, ZenohRecorder)
        self.csv_rows = self.fnum[FF.csv : FF.csv + CSV_ROWS * CSV_COLS].reshape(CSV_ROWS, CSV_COLS)
        self.csv_state = fi[FI.csv : FI.csv + recorders.CSV_STATE.size]
        self.tlog_ring = self.fbyte[FB.tlog : FB.tlog + TLOG_BYTES]
        self.tlog_state = fi[FI.tlog : FI.tlog + recorders.TLOG_STATE.size]
        self.zenoh_ring = self.fnum[FF.zenoh : FF.zenoh + Z_ROWS * Z_COLS].reshape(Z_ROWS, Z_COLS)
        self.zenoh_state = fi[FI.zenoh : FI.zenoh + recorders.ZENOH_STATE.size]

    def run(self, received: int, entry: int) -> int:
        """:func:`run_frame` from ``entry`` (``received``: new bytes at the end of ``rx``)."""
        return run_frame(*self._args, received, entry)

    def __getitem__(self, field: str) -> int:
        """One of the frame's whole numbers by name (``FRAME_I``)."""
        return int(self.fint[getattr(FI, field)])

    def __setitem__(self, field: str, value: int) -> None:
        self.fint[getattr(FI, field)] = value

    def receive_view(self) -> memoryview:
        """Where the next received bytes go (after a frame cut at the end of the last)."""
        end = int(self.fint[FI.rx_end])
        return self.rx[end:] if end else self.rx

    def sent_frame(self) -> memoryview:
        """The frame built last (its messages, HIL_SENSOR last)."""
        return self.out[: self.fint[FI.out_len]]

    def pending(self) -> memoryview:
        """The HIL_SENSOR of the frame built last."""
        p = int(self.fint[FI.pending])
        return self.out[p : p + int(self.fint[FI.pending_len])]

    def received(self, off: int, n: int) -> bytes:
        return self.fbyte[FB.rx + off : FB.rx + off + n].tobytes()

    def add_extra(self, frame: bytes) -> bool:
        """A message for the next frame (before its HEARTBEAT); False when there is no room."""
        k = int(self.fint[FI.extra_len])
        if k + len(frame) > EXTRA_BYTES:
            return False
        self.fbyte[FB.extra + k : FB.extra + k + len(frame)] = np.frombuffer(frame, dtype=np.uint8)
        self.fint[FI.extra_len] = k + len(frame)
        return True

    def drop_received(self) -> None:
        """Forget the received bytes not yet read (the client is gone)."""
        self.fint[FI.rx_pos] = 0
        self.fint[FI.rx_end] = 0

    def commit(self) -> None:
        """The frame built last was sent (:func:`_commit`; the next :meth:`run` does it too)."""
        _commit(self.fint)

    def unsend(self) -> None:
        """The frame built last was not sent after all: its telemetry-log entries taken back."""
        fi = self.fint
        fi[FI.unsent] = 0
        fi[FI.tlog + recorders.TV.n] = fi[FI.tlog + recorders.TV.commit]
