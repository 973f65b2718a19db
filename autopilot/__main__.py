"""``heli-autopilot``: the autopilot process. Connects to the SITL, answers every sensor frame.

heli-autopilot [--instance N] [--host H] [--port P] [--gcs-bind PORT] [--gcs-target HOST:PORT]
               [--no-gcs] [--log DIR] [--log-truth] [--vehicle FILE] [--mixer MAP [--px4-params FILE]]
"""

from __future__ import annotations

import os

from heli_sitl.sim.process_env import LOCKSTEP_ENV

# before numpy is imported: BLAS single-threaded (heli_sitl.sim.process_env); the user's values win
os.environ.update({k: v for k, v in LOCKSTEP_ENV.items() if k not in os.environ})

import argparse
import signal
import sys
import time

# numpy, the autopilot and pymavlink load in main(): Ctrl-C while they do stops cleanly too

MAG_BITS = 0x1C0  # HIL_SENSOR fields_updated bits 6-8
BARO_ALT_BIT = 0x800  # bit 11: pressure altitude


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    p = argparse.ArgumentParser(prog="heli-autopilot", description=__doc__.splitlines()[0])
    p.add_argument("--host", default="127.0.0.1", help="SITL address (default 127.0.0.1)")
    p.add_argument("--port", type=int, default=4560, help="SITL TCP port before the instance offset (4560)")
    p.add_argument("--unix", metavar="PATH", help="connect to the SITL's Unix-domain socket at PATH instead")
    p.add_argument("--instance", type=int, default=0, help="vehicle instance N: SITL port + N, GCS ports + N")
    p.add_argument("--gcs-bind", type=int, default=18570, help="local UDP port of the GCS link (+ instance)")
    p.add_argument(
        "--gcs-target", action="append", default=None, metavar="HOST:PORT",
        help="where to send telemetry (repeatable; default 127.0.0.1:14550 and :14540, + instance)",
    )  # fmt: skip
    p.add_argument("--no-gcs", action="store_true", help="no GCS link")
    p.add_argument(
        "--signing-key", metavar="HEX",
        help="MAVLink 2 signing key (64 hex digits): unsigned or wrongly signed GCS messages are ignored",
    )  # fmt: skip
    p.add_argument(
        "--gcs-sync", action="store_true",
        help="for scripts: each heartbeat waits for the GCS heartbeat (commands land at fixed sim times)",
    )  # fmt: skip
    p.add_argument("--vehicle", metavar="FILE", help="vehicle TOML the controller is derived from")
    p.add_argument("--log", metavar="DIR", help="write flight.csv and events.csv into DIR")
    p.add_argument(
        "--log-truth", action="store_true", help="ask the SITL for ground truth and log it (scoring)"
    )
    p.add_argument("--connect-timeout", type=float, default=30.0, help="wall seconds to wait for the SITL")
    p.add_argument(
        "--mixer", metavar="MAP",
        help="send outputs as a flight controller mixing for this input map would (the SITL's --inputs, "
        "e.g. px4-helicopter-servos) instead of the four deltas and the run command",
    )  # fmt: skip
    p.add_argument("--px4-params", metavar="FILE", help="the mixer's PX4 parameters (default: airframe)")
    return p.parse_args(argv)


def _check_ports(args: argparse.Namespace) -> None:
    """Every port the options name, with the instance offset, is a UDP/TCP port (0 to 65535)."""
    for name, port in (("--port", args.port), ("--gcs-bind", args.gcs_bind)):
        if not 0 <= port + args.instance <= 65535:
            raise ValueError(f"{name} {port} + --instance {args.instance} is not a port (0 to 65535)")


def _mixer(args: argparse.Namespace):
    """The ``--mixer`` as (deltas, run) -> 16 outputs, or None for the direct outputs."""
    if args.mixer is None:
        if args.px4_params is not None:
            raise ValueError("--px4-params needs --mixer")
        return None
    from heli_sitl import inputmap as im
    from heli_sitl import px4

    try:
        imap, channel_of = px4.live_map(args.mixer, args.px4_params)
        imap.outputs([0.0] * 4, 0.0, channel_of)  # every source placed, or one clear error now
    except (im.InputMapError, px4.Px4ParamsError) as exc:
        raise ValueError(f"--mixer {args.mixer}: {exc}") from None
    return lambda deltas, run: imap.outputs(deltas, run, channel_of)


def _targets(args: argparse.Namespace) -> tuple[tuple[str, int], ...]:
    if not args.gcs_target:
        return (("127.0.0.1", 14550 + args.instance), ("127.0.0.1", 14540 + args.instance))
    out = []
    for t in args.gcs_target:
        host, _, port = t.rpartition(":")
        if not host or not port.isdigit() or not 0 < int(port) <= 65535:
            raise ValueError(f"--gcs-target {t!r} is not HOST:PORT (a port 1 to 65535)")
        out.append((host, int(port)))
    return tuple(out)


def run(args: argparse.Namespace) -> int:
    import numpy as np

    from autopilot.core import Autopilot
    from autopilot.flightlog import FlightLog
    from autopilot.sim_link import SimLink, SimLinkError, mavlink
    from heli_sitl.model.frames import geodetic_to_ned, quat_to_euler
    from heli_sitl.model.params import load_vehicle
    from heli_sitl.model.trim import TrimError

    _check_ports(args)
    mixer = _mixer(args)
    from heli_sitl.sim import geomag

    geomag.preload()  # the declination is looked up at the first GPS fix, within the lockstep
    try:
        ap = Autopilot(load_vehicle(args.vehicle))
    except TrimError as exc:  # a vehicle that cannot hover cannot be flown
        raise ValueError(f"the vehicle has no hover trim: {exc}") from None
    gcs = None
    if not args.no_gcs:
        from autopilot.gcs import GcsLink

        bind_port = args.gcs_bind + args.instance if args.gcs_bind else 0
        key = None
        if args.signing_key is not None:
            try:
                key = bytes.fromhex(args.signing_key)
            except ValueError:
                raise ValueError("--signing-key must be 64 hex digits") from None
        gcs = GcsLink(
            ap, bind=("127.0.0.1", bind_port), targets=_targets(args), sync=args.gcs_sync, signing_key=key
        )
    log = FlightLog(args.log) if args.log else None
    where = f"unix:{args.unix}" if args.unix else f"{args.host}:{args.port + args.instance}"

    def connect() -> SimLink:
        return SimLink(
            args.host, args.port + args.instance, connect_timeout=args.connect_timeout, unix_path=args.unix,
            mixer=mixer,
        )  # fmt: skip

    link = connect()
    if args.log_truth:
        link.set_message_interval(mavlink.MAVLINK_MSG_ID_HIL_STATE_QUATERNION, 20000)
    print(f"heli-autopilot: connected to the SITL at {where}", flush=True)
    last_t = -1
    frames, cpu0 = 0, 0.0  # sensor frames answered; process CPU time at the first
    accel = np.zeros(3)
    gyro = np.zeros(3)
    mag = np.zeros(3)
    truth = None  # the last HIL_STATE_QUATERNION not yet in the log
    interrupted = False  # Ctrl-C (not SIGTERM): status 130 after the clean stop
    try:
        while True:
            try:
                msgs = link.receive()
            except SimLinkError:
                # the SITL went away: wait for it and resume
                link.close()
                ap.sim_link(lost=True)
                print("heli-autopilot: SITL link lost; reconnecting", flush=True)
                link = connect()
                ap.sim_link(lost=False)
                if args.log_truth:
                    link.set_message_interval(mavlink.MAVLINK_MSG_ID_HIL_STATE_QUATERNION, 20000)
                continue
            for m in msgs:
                mid = m.get_msgId()
                if mid == mavlink.MAVLINK_MSG_ID_HIL_SENSOR:
                    t_us = m.time_usec
                    if t_us == last_t:  # a re-sent frame: our answer was lost, send it again
                        link.send_actuators(t_us, ap.controls, ap.armed, int(ap.mode))
                        continue
                    last_t = t_us
                    frames += 1
                    if frames == 1:
                        cpu0 = time.process_time()
                    accel[0], accel[1], accel[2] = m.xacc, m.yacc, m.zacc
                    gyro[0], gyro[1], gyro[2] = m.xgyro, m.ygyro, m.zgyro
                    upd = m.fields_updated
                    mg = None
                    if upd & MAG_BITS:
                        mag[0], mag[1], mag[2] = m.xmag, m.ymag, m.zmag
                        mg = mag
                    baro = m.pressure_alt if upd & BARO_ALT_BIT else None
                    controls = ap.sensor_frame(t_us, accel, gyro, mg, baro)
                    if gcs is not None:
                        gcs.sensor = m  # for HIGHRES_IMU
                    link.send_actuators(t_us, controls, ap.armed, int(ap.mode))
                    if truth is not None:  # only logged: converted once the answer is out
                        v = truth
                        n, e, d = geodetic_to_ned(v.lat * 1e-7, v.lon * 1e-7, v.alt * 1e-3, *ap.est.origin)
                        phi, theta, psi = quat_to_euler(v.attitude_quaternion)
                        log.truth[:] = (n, e, d, v.vx * 0.01, v.vy * 0.01, v.vz * 0.01, phi, theta, psi)
                        truth = None
                    if log is not None:  # before the GCS hears of an event (a script may stop us then)
                        log.row(ap)
                    if gcs is not None:
                        gcs.poll()
                elif mid == mavlink.MAVLINK_MSG_ID_HIL_GPS:
                    if gcs is not None:
                        gcs.gps_raw = m
                    vel = np.array([m.vn, m.ve, m.vd], dtype=float) * 0.01
                    ap.gps(m.time_usec, m.lat * 1e-7, m.lon * 1e-7, m.alt * 1e-3, vel, m.fix_type)
                elif mid == mavlink.MAVLINK_MSG_ID_HIL_STATE_QUATERNION and log is not None:
                    if ap.est.origin is not None:  # kept for after the answer to the frame's HIL_SENSOR
                        truth = m
    except _Terminated:
        pass
    except KeyboardInterrupt:
        interrupted = True
    finally:
        if frames > 1:
            us = (time.process_time() - cpu0) / (frames - 1) * 1e6
            print(f"heli-autopilot: {frames} sensor frames answered, {us:.1f} us CPU per frame", flush=True)
        if gcs is not None:
            print(
                f"heli-autopilot: GCS link: {gcs.datagrams} datagrams, {gcs.received} messages handled, "
                f"{gcs.bad} bad, {gcs.rejected} rejected (unsigned, wrongly signed or replayed), "
                f"{gcs.unsendable} unsendable, {gcs.admitted} stations admitted, {gcs.evicted} evicted, "
                f"{gcs.expired} expired", flush=True,
            )  # fmt: skip
            beats = ", ".join(f"{s}/{c} type {k}: {n}" for (s, c, k), n in sorted(gcs.heartbeats.items()))
            print(f"heli-autopilot: heartbeats received (sysid/compid MAV_TYPE: count): {beats or 'none'}")
        if log is not None:
            log.events(ap)  # what happened after the last row
            log.close()
        link.close()
    if interrupted:
        raise KeyboardInterrupt
    return 0


class _Terminated(KeyboardInterrupt):
    """SIGTERM: a clean stop (logs flushed), exit status 0."""


def main(argv: list[str] | None = None) -> int:
    def _term(signum, frame):
        raise _Terminated

    signal.signal(signal.SIGTERM, _term)
    try:
        args = parse_args(argv)
        from heli_sitl import warmup

        warmup.PROG = "heli-autopilot"
        warmup.ensure(("autopilot",), warmup.PROG)  # on a cold cache: compiled first, and said so
        from autopilot.sim_link import SimLinkError

        try:
            return run(args)
        except (SimLinkError, OSError, ValueError) as exc:
            print(f"heli-autopilot: error: {exc}", file=sys.stderr)
            return 2
    except _Terminated:
        return 0
    except KeyboardInterrupt:  # Ctrl-C: one line on stderr (the frame counts went to stdout)
        print("heli-autopilot: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
