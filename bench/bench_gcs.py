"""Lockstep rate under ground-station load (run by hand: python bench/bench_gcs.py [--window S]).

The SITL (``--speed max``) and the autopilot run as two processes; a scripted station takes off to
Hold at 5 m. Then, in one run, the lockstep rate (sensor frames per wall second and the real-time
factor, from the simulated time of the autopilot's ATTITUDE over a window of wall time) is measured
while hovering, the four phases in turn, ``--cycles`` times (the machine's other load varies):

1. no ground station sending (telemetry is only listened to);
2. one ground station: a heartbeat and a TIMESYNC each wall second;
3. that station and a flood sent to a closed port: the senders' own CPU load, handled by nobody;
4. that station and the flood from several stations at once (each its own UDP socket, in a
   separate process): PARAM_REQUEST_LIST, MISSION_REQUEST_LIST, REQUEST_MESSAGE
   (AUTOPILOT_VERSION), seeded garbage bytes, and their heartbeats, at a fixed total datagram rate.

Figures are printed as rates and as ratios to phase 1; the autopilot's exit line gives the datagrams
it read and handled. Nothing is asserted.
"""

from __future__ import annotations

import os

os.environ["MAVLINK20"] = "1"
os.environ.setdefault("MAVLINK_DIALECT", "common")

import argparse
import math
import multiprocessing as mp
import random
import re
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

from pymavlink.dialects.v20 import common as mavlink

from heli_sitl.harness.launch import start_sitl

FRAME_HZ = 250.0  # sensor frames per simulated second (docs/sim.md)
# the messages the controlling station reads; the others are skipped by their MAVLink 2 header (one
# message a datagram, as the autopilot sends them), so the measuring station costs little CPU
WANTED = {
    mavlink.MAVLINK_MSG_ID_ATTITUDE,
    mavlink.MAVLINK_MSG_ID_STATUSTEXT,
    mavlink.MAVLINK_MSG_ID_COMMAND_ACK,
}


class Station:
    """The controlling ground station: a UDP socket, a receive thread keeping the latest sim time."""

    def __init__(self) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 8 << 20)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.1)
        self.mav = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
        self.mav.robust_parsing = True
        self.peer: tuple[str, int] | None = None
        self.sim_t = -1.0  # simulated time [s] of the last ATTITUDE
        self.texts: list[str] = []
        self.acks: dict[int, int] = {}
        self.params: dict[str, float] = {}
        self.want_params = True  # read PARAM_VALUE (only while setting parameters: it costs CPU)
        self._lock = threading.Lock()
        self._run = True
        self._thread = threading.Thread(target=self._read, daemon=True)
        self._thread.start()

    @property
    def port(self) -> int:
        return self.sock.getsockname()[1]

    def _read(self) -> None:
        while self._run:
            try:
                data, self.peer = self.sock.recvfrom(65536)
            except (TimeoutError, OSError):
                continue
            if len(data) < 10 or data[0] != 0xFD:
                continue
            mid = int.from_bytes(data[7:10], "little")
            if mid not in WANTED and not (self.want_params and mid == mavlink.MAVLINK_MSG_ID_PARAM_VALUE):
                continue
            for m in self.mav.parse_buffer(data) or []:
                kind = m.get_type()
                with self._lock:
                    if kind == "ATTITUDE":
                        self.sim_t = m.time_boot_ms * 1e-3
                    elif kind == "STATUSTEXT":
                        self.texts.append(m.text)
                    elif kind == "COMMAND_ACK":
                        self.acks[m.command] = m.result
                    elif kind == "PARAM_VALUE":
                        self.params[m.param_id] = m.param_value

    def send(self, msg) -> None:
        if self.peer is not None:
            self.sock.sendto(msg.pack(self.mav), self.peer)

    def wait(self, cond, timeout: float, what: str) -> None:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            with self._lock:
                if cond(self):
                    return
            time.sleep(0.01)
        raise RuntimeError(f"timed out waiting for {what}")

    def command(self, cmd: int, *p: float) -> int:
        p = (*p, *([0.0] * (7 - len(p))))
        for _ in range(20):
            self.acks.pop(cmd, None)
            self.send(self.mav.command_long_encode(1, 1, cmd, 0, *p))
            try:
                self.wait(lambda s: cmd in s.acks, 0.5, "ack")
                return self.acks[cmd]
            except RuntimeError:
                continue
        raise RuntimeError(f"no COMMAND_ACK for {cmd}")

    def close(self) -> None:
        self._run = False
        self._thread.join(1.0)
        self.sock.close()


def _flood(addr: tuple[str, int], stations: int, rate: float, stop, sent, seed: int) -> None:
    """Send the flood mix from ``stations`` sockets at ``rate`` datagrams per wall second in total."""
    rng = random.Random(seed)
    socks, mavs = [], []
    for k in range(stations):
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.bind(("127.0.0.1", 0))
        s.setblocking(False)
        socks.append(s)
        mavs.append(mavlink.MAVLink(None, srcSystem=200 + k, srcComponent=190))
    mix = [
        lambda m: m.param_request_list_encode(1, 1),
        lambda m: m.mission_request_list_encode(1, 1, 0),
        lambda m: m.command_long_encode(1, 1, mavlink.MAV_CMD_REQUEST_MESSAGE, 0, 148, 0, 0, 0, 0, 0, 0),
        None,  # garbage
    ]
    n = 0
    t0 = time.monotonic()
    next_beat = t0
    while not stop.is_set():
        now = time.monotonic()
        if now >= next_beat:  # each station's heartbeat, once a wall second
            for s, m in zip(socks, mavs, strict=True):
                hb = m.heartbeat_encode(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
                s.sendto(hb.pack(m), addr)
            next_beat += 1.0
        due = int((now - t0) * rate)
        while n < due:
            k = n % stations
            make = mix[(n // stations) % len(mix)]
            if make is None:
                data = bytes(rng.getrandbits(8) for _ in range(rng.randint(1, 280)))
            else:
                data = make(mavs[k]).pack(mavs[k])
            try:
                socks[k].sendto(data, addr)
            except BlockingIOError:
                pass
            n += 1
        time.sleep(0.001)
    sent.value = n


def _rate(st: Station, window: float) -> tuple[float, float]:
    """(frames per wall second, real-time factor) over ``window`` wall seconds."""
    t_a, w_a = st.sim_t, time.monotonic()
    time.sleep(window)
    t_b, w_b = st.sim_t, time.monotonic()
    rtf = (t_b - t_a) / (w_b - w_a)
    return rtf * FRAME_HZ, rtf


def _set_param(st: Station, name: str, value: float) -> None:
    for _ in range(20):
        st.send(st.mav.param_set_encode(1, 1, name.encode(), value, mavlink.MAV_PARAM_TYPE_REAL32))
        try:
            st.wait(lambda s: s.params.get(name) == value, 0.5, name)
            return
        except RuntimeError:
            continue
    raise RuntimeError(f"{name} not set")


def main() -> None:
    ap_ = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap_.add_argument("--window", type=float, default=6.0, help="wall seconds per phase (default 6)")
    ap_.add_argument("--cycles", type=int, default=2, help="times each phase is measured, in turn (2)")
    ap_.add_argument("--stations", type=int, default=4, help="flooding stations (default 4)")
    ap_.add_argument("--rate", type=float, default=4000.0, help="flood datagrams per wall second (4000)")
    args = ap_.parse_args()

    labels = (
        "1. hover, no ground station sending",
        "2. one ground station (heartbeat + TIMESYNC at 1 Hz)",
        f"3. + the flood to a closed port ({args.stations} senders)",
        f"4. + the flood from {args.stations} stations to the autopilot",
    )
    rates: dict[str, list[float]] = {label: [] for label in labels}
    sent_rate: dict[str, list[float]] = {label: [] for label in labels}
    st = Station()
    sitl = start_sitl("--speed", "max", "--no-zenoh", "--seed", "4")
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "autopilot.out"
        cmd = [sys.executable, "-m", "autopilot", "--port", str(sitl.port), "--gcs-bind", "0"]
        cmd += ["--gcs-target", f"127.0.0.1:{st.port}"]
        ap = subprocess.Popen(cmd, stdout=open(out, "w"), stderr=subprocess.STDOUT)
        try:
            st.wait(lambda s: s.peer is not None and s.sim_t > 0, 60.0, "telemetry")
            # the station falls silent in phase 1 of each cycle: no link-loss failsafe meanwhile
            _set_param(st, "COM_DL_LOSS_T", 300.0)
            _set_param(st, "HELI_DLL_RTL_T", 300.0)
            st.want_params = False
            while st.command(mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, math.nan):
                time.sleep(0.2)
            st.wait(lambda s: "Mode HOLD" in s.texts, 120.0, "Hold at the takeoff height")
            gcs_addr = st.peer
            with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as dead:
                dead.bind(("127.0.0.1", 0))
                dead_addr = dead.getsockname()
            beating = threading.Event()
            quit_ = threading.Event()

            def one_gcs() -> None:
                while not quit_.wait(1.0):
                    if beating.is_set():
                        hb = st.mav.heartbeat_encode(
                            mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0
                        )
                        st.send(hb)
                        st.send(st.mav.timesync_encode(0, time.monotonic_ns()))

            beat = threading.Thread(target=one_gcs, daemon=True)
            beat.start()
            for _ in range(args.cycles):
                beating.clear()
                time.sleep(1.0)
                rates[labels[0]].append(_rate(st, args.window)[0])
                sent_rate[labels[0]].append(0.0)
                beating.set()
                time.sleep(1.0)
                rates[labels[1]].append(_rate(st, args.window)[0])
                sent_rate[labels[1]].append(2.0)
                for label, addr in ((labels[2], dead_addr), (labels[3], gcs_addr)):
                    ev, sent = mp.Event(), mp.Value("q", 0)
                    proc = mp.Process(target=_flood, args=(addr, args.stations, args.rate, ev, sent, 7))
                    proc.start()
                    time.sleep(1.0)  # the flood under way
                    rates[label].append(_rate(st, args.window)[0])
                    ev.set()
                    proc.join(10.0)
                    sent_rate[label].append(sent.value / (args.window + 1.0))
            quit_.set()
            beat.join(2.0)
            airborne = "Landing detected" not in st.texts and not any("Failsafe" in t for t in st.texts)
        finally:
            ap.terminate()
            ap.wait(10)
            summary = sitl.stop()
            st.close()
        ap_line = next((ln for ln in out.read_text().splitlines() if "GCS link:" in ln), "")

    base = sum(rates[labels[0]]) / len(rates[labels[0]])
    print(
        f"lockstep rate while hovering (SITL --speed max; {args.cycles} cycles of the 4 phases, "
        f"{args.window:g} s of wall time each)"
    )
    print(f"{'phase':60s} {'frames/s':>9s} {'RTF':>6s} {'ratio':>6s} {'each cycle':>14s} {'sent/s':>7s}")
    for label in labels:
        r = rates[label]
        mean = sum(r) / len(r)
        each = " ".join(f"{x:.0f}" for x in r)
        sr = sum(sent_rate[label]) / len(r)
        print(f"{label:60s} {mean:9.0f} {mean / FRAME_HZ:6.2f} {mean / base:6.2f} {each:>14s} {sr:7.0f}")
    print(f"still hovering, no failsafe: {airborne}")
    m = re.search(r"GCS link: .*", ap_line)
    print(f"autopilot: {m.group(0) if m else 'no exit line'}")
    print(f"SITL: stale answers {summary.get('stale_answers')}, resends {summary.get('resends')}")


if __name__ == "__main__":
    main()
