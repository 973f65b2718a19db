"""MAVSDK-Python's own examples, unchanged, against ``heli-sitl run`` in real time (run by hand).

    python bench/mavsdk_examples.py EXAMPLES_DIR --python PYTHON [--only NAME ...] [--json FILE]

``EXAMPLES_DIR`` is the ``examples/`` directory of a MAVSDK-Python release (3.15.3 is what the
project measures against), ``PYTHON`` an interpreter with that release of ``mavsdk`` installed (and
``anyio`` and ``tqdm``, which two of the examples import). Nothing of the examples is copied here:
each runs as its own process, from a fresh copy of the directory (the files an example writes land
there), started the moment the banner of
``heli-sitl run --scenario tests/data/px4_home.scenario.toml`` appears, as a user would start it.
Run it in a network namespace of its own when other SITLs may be running: the examples listen on
UDP 14540.

Each example is judged by what it asks the vehicle to do, read from the SITL's ground truth (zenoh),
the vehicle's telemetry on one more endpoint, the missions read back from the vehicle and the
example's own output: heights reached, circles flown, targets reached, a landing at the end, no hard
landing. An example that runs forever (the telemetry printers, ``goto``, ``manual_control``) is
stopped after its time limit and judged on what happened until then. The examples that need hardware
or a person are listed with the reason and not run. The result is a table (and ``--json``).
"""

from __future__ import annotations

import os

os.environ["MAVLINK20"] = "1"
os.environ.setdefault("MAVLINK_DIALECT", "common")

import argparse
import csv
import json
import math
import re
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import zenoh
from pymavlink.dialects.v20 import common as mavlink

from heli_sitl.model.frames import geodetic_to_ned
from heli_sitl.sim.zenoh_pub import zenoh_config

ROOT = Path(__file__).resolve().parents[1]
SCENARIO = ROOT / "tests" / "data" / "px4_home.scenario.toml"
SPOOLUP_S = 1.5  # COM_SPOOLUP_TIME for the scenario's 1 s governor run-up
HOME = (47.397742, 8.545594, 488.0)  # the scenario's home (PX4's default SITL home)
AUTOPILOT = ("127.0.0.1", 18570)  # the autopilot's GCS-link port in heli-sitl run (instance 0)
BANNER = "Ctrl-C stops both"

NOT_APPLICABLE = {
    "calibration.py": "accelerometer and magnetometer calibration need a person turning the vehicle",
    "camera.py": "no camera on the vehicle",
    "camera_params.py": "no camera; interactive",
    "ftp_download_file.py": "connects to a serial port (serial:///dev/ttyACM0)",
    "ftp_list_dir.py": "connects to a serial port (serial:///dev/ttyACM0)",
    "gimbal.py": "no gimbal",
    "gripper.py": "no gripper",
    "winch.py": "no winch",
    "px4_ev_automation.py": "external vision (motion capture) input",
    "px4_ev_automation_keyboard.py": "external vision input; keyboard",
    "rtcm.py": "RTK corrections need an RTK GNSS receiver",
    "rtk_base_ublox.py": "an RTK base station on a serial port",
    "shell.py": "interactive system shell",
    "show_debug_output.py": "connects to an invalid address on purpose (shows MAVSDK's own logging)",
    "transponder.py": "an ADS-B transponder",
}


# ------------------------------------------------------------------------------------------------------
# what the run saw
# ------------------------------------------------------------------------------------------------------
class Truth:
    """The SITL's state and sim summaries over a zenoh session listening on a loopback port."""

    def __init__(self, vehicle_id: str) -> None:
        with socket.socket() as s:
            s.bind(("127.0.0.1", 0))
            port = s.getsockname()[1]
        self.endpoint = f"tcp/127.0.0.1:{port}"
        zenoh.init_log_from_env_or("error")
        self.session = zenoh.open(zenoh_config("peer", listen=[self.endpoint]))
        self.lock = threading.Lock()
        self.states: list[dict] = []
        self.sim: dict = {}
        self._subs = [
            self.session.declare_subscriber(f"heli_sitl/{vehicle_id}/state", self._state),
            self.session.declare_subscriber(f"heli_sitl/{vehicle_id}/sim", self._sim),
        ]

    def _state(self, sample) -> None:
        d = json.loads(sample.payload.to_bytes())
        d["wall"] = time.monotonic()
        with self.lock:
            self.states.append(d)

    def _sim(self, sample) -> None:
        with self.lock:
            self.sim = json.loads(sample.payload.to_bytes())

    def since(self, wall: float = 0.0) -> list[dict]:
        with self.lock:
            return [d for d in self.states if d["wall"] >= wall]

    def close(self) -> None:
        for s in self._subs:
            s.undeclare()
        self.session.close()


class Telemetry:
    """One more ground-station endpoint: everything the autopilot sends, with wall times; also asks the
    vehicle for its mission, fence and rally points (the MAVLink mission protocol, download)."""

    def __init__(self) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 8 << 20)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.1)
        self.mav = mavlink.MAVLink(None, srcSystem=254, srcComponent=190)
        self.mav.robust_parsing = True
        self.cond = threading.Condition()
        self.msgs: list[tuple[float, object]] = []
        self.stop = False
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    @property
    def port(self) -> int:
        return self.sock.getsockname()[1]

    def _run(self) -> None:
        while not self.stop:
            try:
                data, _ = self.sock.recvfrom(65536)
            except (TimeoutError, OSError):
                continue
            now = time.monotonic()
            for m in self.mav.parse_buffer(data) or []:
                with self.cond:
                    self.msgs.append((now, m))
                    self.cond.notify_all()

    def of(self, kind: str, since: float = 0.0) -> list:
        with self.cond:
            return [m for t, m in self.msgs if t >= since and m.get_type() == kind]

    def texts(self, since: float = 0.0) -> list[str]:
        return [m.text for m in self.of("STATUSTEXT", since)]

    def _wait(self, pred: Callable[[object], bool], timeout: float):
        end = time.monotonic() + timeout
        with self.cond:
            seen = len(self.msgs)
            while True:
                for _, m in self.msgs[seen:]:
                    if pred(m):
                        return m
                seen = len(self.msgs)
                left = end - time.monotonic()
                if left <= 0:
                    return None
                self.cond.wait(left)

    def download(self, mission_type: int) -> list | None:
        """The vehicle's items of ``mission_type`` (0 mission, 1 fence, 2 rally), None without answer."""
        for _ in range(5):
            self.sock.sendto(
                self.mav.mission_request_list_encode(1, 1, mission_type).pack(self.mav), AUTOPILOT
            )
            m = self._wait(lambda m: m.get_type() in ("MISSION_COUNT", "MISSION_ACK"), 1.0)
            if m is not None:
                break
        else:
            return None
        if m.get_type() == "MISSION_ACK":
            return None
        items = []
        for seq in range(m.count):
            for _ in range(5):
                req = self.mav.mission_request_int_encode(1, 1, seq, mission_type)
                self.sock.sendto(req.pack(self.mav), AUTOPILOT)
                it = self._wait(lambda m, s=seq: m.get_type() == "MISSION_ITEM_INT" and m.seq == s, 1.0)
                if it is not None:
                    items.append(it)
                    break
            else:
                return None
        self.sock.sendto(self.mav.mission_ack_encode(1, 1, 0, mission_type).pack(self.mav), AUTOPILOT)
        return items

    def set_param(self, name: bytes, value: float) -> bool:
        """PARAM_SET with retries until the vehicle's PARAM_VALUE echoes it (as a ground station sets
        an airframe up before flying)."""
        for _ in range(10):
            msg = self.mav.param_set_encode(1, 1, name, value, mavlink.MAV_PARAM_TYPE_REAL32)
            self.sock.sendto(msg.pack(self.mav), AUTOPILOT)
            m = self._wait(lambda m: m.get_type() == "PARAM_VALUE" and m.param_id == name.decode(), 1.0)
            if m is not None:
                return abs(m.param_value - value) < 1e-6
        return False

    def close(self) -> None:
        self.stop = True
        self._thread.join(1.0)
        self.sock.close()


@dataclass
class Seen:
    """What one example did: its output (lines with wall times), exit status, truth, telemetry."""

    out: list[tuple[float, str]]
    rc: int | None  # None: stopped at its time limit
    truth: list[dict]
    sim: dict
    tel: Telemetry
    start: float
    cwd: Path = Path()

    @property
    def text(self) -> str:
        return "\n".join(line for _, line in self.out)

    def height(self) -> float:
        return max((d["height"] for d in self.truth), default=0.0)

    def ned(self, lat: float, lon: float) -> tuple[float, float]:
        n, e, _ = geodetic_to_ned(lat, lon, HOME[2], *HOME)
        return n, e

    def closest(self, n: float, e: float, d: float | None = None) -> float:
        """Closest approach [m] of the vehicle to a NED point (horizontal only when ``d`` is None)."""
        best = math.inf
        for s in self.truth:
            pn, pe, pd = s["ned"]
            r = math.hypot(pn - n, pe - e) if d is None else math.dist((pn, pe, pd), (n, e, d))
            best = min(best, r)
        return best

    def landed_at_end(self) -> bool:
        return bool(self.truth) and not self.truth[-1]["armed"] and self.truth[-1]["height"] < 0.5

    def hard_landings(self) -> int:
        return sum(1 for t in self.sim.get("touchdowns", []) if t.get("hard"))


# ------------------------------------------------------------------------------------------------------
# the examples and what each asks
# ------------------------------------------------------------------------------------------------------
Check = Callable[[Seen], tuple[bool, str]]


@dataclass
class Case:
    name: str  # path in the examples directory
    limit: float  # wall seconds before the example is stopped
    check: Check
    args: tuple[str, ...] = ()
    endless: bool = False  # runs until stopped: judged at the limit
    settle: float = 0.0  # after it ends, wait up to this long for the vehicle to land and disarm
    setup: Callable[[Path], None] | None = None  # prepares the example's copy of the directory
    notes: list[str] = field(default_factory=list)


def _all(*parts: tuple[bool, str]) -> tuple[bool, str]:
    ok = all(p[0] for p in parts)
    return ok, "; ".join(p[1] for p in parts if p[1])


def exited(s: Seen) -> tuple[bool, str]:
    return (s.rc == 0, "" if s.rc == 0 else f"exit {s.rc}")


def prints(pattern: str, n: int = 1) -> Check:
    def check(s: Seen) -> tuple[bool, str]:
        k = len(re.findall(pattern, s.text, re.M))
        return k >= n, f"{k} x {pattern!r}" if k < n else ""

    return check


def height(lo: float) -> Check:
    def check(s: Seen) -> tuple[bool, str]:
        h = s.height()
        return h >= lo, f"max height {h:.1f} m (asked >= {lo:g})"

    return check


def landed(s: Seen) -> tuple[bool, str]:
    ok = s.landed_at_end() and s.hard_landings() == 0
    return ok, "landed, disarmed" if ok else f"not landed and disarmed ({s.hard_landings()} hard landings)"


def no_hard_landing(s: Seen) -> tuple[bool, str]:
    n = s.hard_landings()
    return n == 0, "" if n == 0 else f"{n} hard landings"


def reached(n: float, e: float, d: float | None = None, tol: float = 2.0) -> Check:
    def check(s: Seen) -> tuple[bool, str]:
        r = s.closest(n, e, d)
        where = f"({n:.0f}, {e:.0f}" + (f", {d:.0f})" if d is not None else ")")
        return r <= tol, f"{where} within {r:.1f} m"

    return check


def swept(min_deg: float, centre: tuple[float, float] | None = None, radius: float = 0.0) -> Check:
    """Circles flown: the course (direction of the ground velocity, at >= 1 m/s) turned through at least
    ``min_deg`` in total; with ``centre`` the bearing from it, counted within +-30 % of ``radius``."""

    def check(s: Seen) -> tuple[bool, str]:
        total, last = 0.0, None
        for d in s.truth:
            if centre is None:
                vn, ve = d["vel_ned"][0], d["vel_ned"][1]
                if math.hypot(vn, ve) < 1.0:
                    last = None
                    continue
                a = math.atan2(ve, vn)
            else:
                dn, de = d["ned"][0] - centre[0], d["ned"][1] - centre[1]
                if abs(math.hypot(dn, de) - radius) > 0.3 * radius or d["height"] < 2.0:
                    last = None
                    continue
                a = math.atan2(de, dn)
            if last is not None:
                total += abs((a - last + math.pi) % (2 * math.pi) - math.pi)
            last = a
        deg = math.degrees(total)
        return deg >= min_deg, f"turned {deg:.0f} deg"

    return check


def rolled(deg: float) -> Check:
    def check(s: Seen) -> tuple[bool, str]:
        rolls = [math.degrees(d["euler"][0]) for d in s.truth if d["height"] > 0.3]
        lo, hi = min(rolls, default=0.0), max(rolls, default=0.0)
        return hi >= deg and lo <= -deg, f"roll {lo:.0f}..{hi:.0f} deg in the air"

    return check


def mission_items(mission_type: int, count: int | None = None) -> Check:
    names = {0: "mission", 1: "fence", 2: "rally"}

    def check(s: Seen) -> tuple[bool, str]:
        items = s.tel.download(mission_type)
        if items is None:
            return False, f"{names[mission_type]}: no download"
        ok = len(items) == count if count is not None else len(items) > 0
        return ok, f"{names[mission_type]}: {len(items)} items on the vehicle"

    return check


def waypoints_flown(tol: float = 3.0) -> Check:
    """Every NAV_WAYPOINT of the mission on the vehicle passed within ``tol`` (3-D, heights above home)."""

    def check(s: Seen) -> tuple[bool, str]:
        items = s.tel.download(0)
        if not items:
            return False, "no mission on the vehicle"
        worst = 0.0
        for it in items:
            if it.command != mavlink.MAV_CMD_NAV_WAYPOINT:
                continue
            n, e = s.ned(it.x * 1e-7, it.y * 1e-7)
            d = -it.z if it.frame in (3, 6) else -(it.z - HOME[2])
            worst = max(worst, s.closest(n, e, d))
        return worst <= tol, f"every waypoint within {worst:.1f} m"

    return check


def mode_seen(main: int, name: str) -> Check:
    def check(s: Seen) -> tuple[bool, str]:
        ok = any((h.custom_mode >> 16) & 0xFF == main for h in s.tel.of("HEARTBEAT"))
        return ok, "" if ok else f"never in {name}"

    return check


def moved(min_m: float, airborne: float = 1.0) -> Check:
    """The vehicle's horizontal excursion in the air (from where it first was above ``airborne``)."""

    def check(s: Seen) -> tuple[bool, str]:
        air = [d for d in s.truth if d["height"] > airborne]
        if not air:
            return False, "never in the air"
        n0, e0 = air[0]["ned"][0], air[0]["ned"][1]
        r = max(math.hypot(d["ned"][0] - n0, d["ned"][1] - e0) for d in air)
        return r >= min_m, f"moved {r:.0f} m in the air"

    return check


def text_seen(pattern: str) -> Check:
    def check(s: Seen) -> tuple[bool, str]:
        ok = any(re.search(pattern, t, re.I) for t in s.tel.texts())
        return ok, "" if ok else f"no STATUSTEXT {pattern!r}"

    return check


def imu_rate(min_hz: float) -> Check:
    def check(s: Seen) -> tuple[bool, str]:
        ts = [t for t, line in s.out if line.startswith("HIGHRES_IMU")]
        if len(ts) < 10:
            return False, f"{len(ts)} IMU samples"
        hz = (len(ts) - 1) / max(ts[-1] - ts[0], 1e-6)
        return hz >= min_hz, f"IMU at {hz:.0f} Hz"

    return check


def log_downloaded(s: Seen) -> tuple[bool, str]:
    files = [p for p in s.cwd.glob("log-*") if p.is_file()]  # written where the example runs
    if not files:
        return False, "no log file written"
    sizes = [p.stat().st_size for p in files]
    ulog = sum(p.read_bytes()[:7] == b"ULog\x01\x12\x35" for p in files)
    return min(sizes) > 0, f"{len(files)} logs, {sum(sizes)} bytes, {ulog} ULog"


def csv_track(path: str, mode: int, tol: float) -> Check:
    """The share of the trajectory file's points of ``mode`` that the vehicle passed within ``tol``."""

    def check(s: Seen) -> tuple[bool, str]:
        with open(s.cwd / path, newline="") as fh:
            pts = [(float(r["px"]), float(r["py"]), float(r["pz"])) for r in csv.DictReader(fh)
                   if int(float(r["mode"])) == mode]  # fmt: skip
        pts = pts[:: max(1, len(pts) // 60)]
        hit = sum(1 for p in pts if s.closest(*p) <= tol)
        share = hit / max(len(pts), 1)
        return share >= 0.8, f"{100 * share:.0f} % of the trajectory within {tol:g} m"

    return check


def params_file(d: Path) -> None:
    """A QGroundControl parameter file for upload_params (vehicle, component, name, value, type)."""
    (d / "heli.params").write_text(
        "# Onboard parameters for Vehicle 1\n"
        "1\t1\tMIS_TAKEOFF_ALT\t7.5\t9\n"
        "1\t1\tMPC_XY_CRUISE\t4.0\t9\n"
        "1\t1\tRTL_RETURN_ALT\t15.0\t9\n"
    )


def params_applied(s: Seen) -> tuple[bool, str]:
    got = {}
    for m in s.tel.of("PARAM_VALUE"):
        got[m.param_id] = m.param_value
    want = {"MIS_TAKEOFF_ALT": 7.5, "MPC_XY_CRUISE": 4.0, "RTL_RETURN_ALT": 15.0}
    ok = all(abs(got.get(k, math.nan) - v) < 1e-4 for k, v in want.items())
    return ok, "3 parameters set" if ok else f"parameters echoed: {got}"


def _orbit_centre() -> tuple[float, float]:
    n, e, _ = geodetic_to_ned(47.398036222362471, 8.5450146439425509, HOME[2], *HOME)
    return n, e


def _goto_target() -> tuple[float, float]:
    n, e, _ = geodetic_to_ned(47.397606, 8.543060, HOME[2], *HOME)
    return n, e


CASES: list[Case] = [
    Case("all_params.py", 60, lambda s: _all(exited(s), prints(r"^[A-Z][A-Z0-9_]+: ", 20)(s))),
    Case(
        "do_orbit.py",
        150,
        lambda s: _all(exited(s), height(8.0)(s), swept(360.0, _orbit_centre(), 10.0)(s), no_hard_landing(s)),
        settle=90,
    ),
    Case(
        "failure_injection.py",
        120,
        lambda s: _all(exited(s), height(15.0)(s), text_seen("gps")(s), no_hard_landing(s)),
        settle=90,
    ),
    Case("firmware_version.py", 60, lambda s: _all(exited(s), prints("flight_sw_major")(s))),
    Case(
        "follow_me_example.py",
        150,
        lambda s: _all(exited(s), height(5.0)(s), moved(15.0)(s), landed(s)),
        settle=60,
    ),
    Case("geofence.py", 60, lambda s: _all(exited(s), prints("Geofence uploaded")(s), mission_items(1)(s))),
    Case(
        "goto.py",
        120,
        lambda s: _all(reached(*_goto_target(), tol=3.0)(s), height(18.0)(s), no_hard_landing(s)),
        endless=True,
    ),
    Case(
        "highres_imu.py", 30, lambda s: _all(prints(r"^HIGHRES_IMU", 10)(s), imu_rate(100.0)(s)), endless=True
    ),
    Case(
        "logfile_download.py",
        120,
        lambda s: _all(exited(s), prints(r"Downloading: log")(s), log_downloaded(s)),
    ),
    Case(
        "manual_control.py",
        60,
        lambda s: _all(height(2.0)(s), mode_seen(3, "Position")(s), moved(3.0)(s), no_hard_landing(s)),
        endless=True,
    ),
    Case("mavlink_direct_receive.py", 30, prints(r"^ATTITUDE from 1/1", 5), endless=True),
    Case("mavlink_direct_send.py", 60, lambda s: _all(exited(s), prints("Sending airspeed 19")(s))),
    Case(
        "mission.py",
        300,
        lambda s: _all(exited(s), waypoints_flown()(s), reached(0.0, 0.0, tol=3.0)(s), landed(s)),
        settle=60,
    ),
    Case("mission_import.py", 60, lambda s: _all(exited(s), mission_items(0, 5)(s), mission_items(2, 2)(s))),
    Case("mission_raw.py", 60, lambda s: _all(exited(s), mission_items(0, 2)(s))),
    Case(
        "offboard_attitude.py",
        90,
        lambda s: _all(exited(s), height(1.0)(s), rolled(20.0)(s), landed(s)),
        settle=60,
    ),
    Case(
        "offboard_from_csv/offboard_from_csv.py",
        240,
        lambda s: _all(exited(s), height(12.0)(s), csv_track("active.csv", 70, 3.0)(s), landed(s)),
        settle=60,
    ),
    Case(
        "offboard_position_ned.py",
        120,
        lambda s: _all(
            exited(s),
            reached(0, 0, -5, 1.5)(s),
            reached(5, 0, -5, 1.5)(s),
            reached(5, 10, -5, 1.5)(s),
            no_hard_landing(s),
        ),
        settle=30,
    ),
    Case(
        "offboard_position_velocity_ned.py",
        120,
        lambda s: _all(exited(s), height(8.0)(s), reached(15.0, 0.0, tol=15.0)(s), landed(s)),
        settle=60,
    ),
    Case(
        "offboard_velocity_body.py",
        150,
        lambda s: _all(exited(s), height(2.0)(s), swept(360.0)(s), no_hard_landing(s)),
        settle=60,
    ),
    Case(
        "offboard_velocity_ned.py",
        120,
        lambda s: _all(exited(s), height(4.0)(s), moved(4.0)(s), no_hard_landing(s)),
        settle=60,
    ),
    Case("send_status_message.py", 60, exited),
    Case("takeoff_and_land.py", 120, lambda s: _all(exited(s), height(2.5)(s), landed(s)), settle=60),
    Case(
        "telemetry.py",
        30,
        lambda s: _all(
            prints(r"^Battery:")(s),
            prints(r"^GPS info:")(s),
            prints(r"^In air:")(s),
            prints(r"^Position")(s),
        ),
        endless=True,
    ),
    Case("telemetry_flight_mode.py", 30, prints(r"^FlightMode: "), endless=True),
    Case(
        "telemetry_is_armed_is_in_air.py",
        30,
        lambda s: _all(prints(r"^Is_armed: ")(s), prints(r"^Is_in_air: ")(s)),
        endless=True,
    ),
    Case("telemetry_status_text.py", 30, prints(r"^Statustext: "), endless=True),
    Case(
        "telemetry_takeoff_and_land.py", 150, lambda s: _all(exited(s), height(9.0)(s), landed(s)), settle=60
    ),
    Case("tune.py", 60, lambda s: _all(exited(s), prints("Tune played")(s))),
    Case(
        "upload_params.py",
        90,
        lambda s: _all(exited(s), prints("Params uploaded")(s), params_applied(s)),
        args=("udpin://0.0.0.0:14540", "heli.params"),
        setup=params_file,
    ),
]


# ------------------------------------------------------------------------------------------------------
# one example
# ------------------------------------------------------------------------------------------------------
def _reader(stream, out: list[tuple[float, str]]) -> None:
    for line in stream:
        out.append((time.monotonic(), line.rstrip("\n")))


def run_case(case: Case, examples: Path, python: str, k: int) -> dict:
    vid = f"examples-{os.getpid()}-{k}"
    truth = Truth(vid)
    tel = Telemetry()
    work = Path(tempfile.mkdtemp(prefix="mavsdk-examples-"))
    cwd = work / "examples"
    shutil.copytree(examples, cwd)
    if case.setup:
        case.setup(cwd)
    script = cwd / case.name
    run_cmd = [
        sys.executable, "-m", "heli_sitl", "run", "--scenario", str(SCENARIO), "--vehicle-id", vid,
        "--zenoh-connect", truth.endpoint, "--gcs-target", f"127.0.0.1:{tel.port}",
    ]  # fmt: skip
    run = subprocess.Popen(run_cmd, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True, cwd=ROOT)
    ex = None
    out: list[tuple[float, str]] = []
    rc: int | None = None
    try:
        end = time.monotonic() + 120
        for line in run.stdout:
            if BANNER in line or time.monotonic() > end:
                break
        threading.Thread(target=lambda: [None for _ in run.stdout], daemon=True).start()
        # the scenario's 1 s governor run-up: the autopilot's rotor run-up wait set to match
        if not tel.set_param(b"COM_SPOOLUP_TIME", SPOOLUP_S):
            raise RuntimeError("the vehicle did not take COM_SPOOLUP_TIME")
        start = time.monotonic()
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        ex = subprocess.Popen(
            [python, str(script), *case.args], cwd=script.parent, stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT, text=True, env=env, start_new_session=True,
        )  # fmt: skip
        rd = threading.Thread(target=_reader, args=(ex.stdout, out), daemon=True)
        rd.start()
        try:
            rc = ex.wait(timeout=case.limit)
        except subprocess.TimeoutExpired:
            os.killpg(ex.pid, signal.SIGINT)
            try:
                ex.wait(timeout=5)
            except subprocess.TimeoutExpired:
                os.killpg(ex.pid, signal.SIGKILL)
                ex.wait()
            rc = None
        rd.join(2.0)
        wall = time.monotonic() - start
        if case.settle and rc is not None:  # the vehicle finishes what the example left it doing
            end = time.monotonic() + case.settle
            while time.monotonic() < end:
                st = truth.since()
                if st and not st[-1]["armed"] and st[-1]["height"] < 0.5 and time.monotonic() - start > 5:
                    break
                time.sleep(0.5)
        seen = Seen(out, rc, truth.since(), dict(truth.sim), tel, start, script.parent)
        if case.endless and rc is None:
            seen.rc = 0
        try:
            ok, why = case.check(seen)
        except Exception as exc:  # a check that cannot be made is a failure, said as such
            ok, why = False, f"check failed: {type(exc).__name__}: {exc}"
        if not ok and rc not in (0, None):
            why += " | " + " / ".join(line for _, line in out[-3:])
        texts = tel.texts()
    finally:
        if ex is not None and ex.poll() is None:
            os.killpg(ex.pid, signal.SIGKILL)
        run.send_signal(signal.SIGINT)
        try:
            run.wait(timeout=30)
        except subprocess.TimeoutExpired:
            run.kill()
            run.wait()
        tel.close()
        truth.close()
        shutil.rmtree(work, ignore_errors=True)
    return {
        "example": case.name, "ok": ok, "why": why, "exit": rc, "wall_s": round(wall, 1),
        "max_height_m": round(max((d["height"] for d in seen.truth), default=0.0), 2),
        "statustext": texts[-40:],
    }  # fmt: skip


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("examples", type=Path, help="MAVSDK-Python's examples/ directory")
    p.add_argument("--python", default=sys.executable, help="interpreter with mavsdk installed")
    p.add_argument("--only", nargs="*", help="run only these examples (file names)")
    p.add_argument("--json", type=Path, help="write the results here")
    args = p.parse_args(argv)
    if not args.examples.is_dir():
        print(f"mavsdk_examples: {args.examples} is not a directory", file=sys.stderr)
        return 2
    present = {q.relative_to(args.examples).as_posix() for q in args.examples.rglob("*.py")}
    unknown = sorted(present - {c.name for c in CASES} - set(NOT_APPLICABLE))
    results = []
    for k, case in enumerate(CASES):
        if args.only and case.name not in args.only and Path(case.name).name not in args.only:
            continue
        if case.name not in present:
            results.append({"example": case.name, "ok": False, "why": "not in the directory"})
            continue
        r = run_case(case, args.examples, args.python, k)
        results.append(r)
        print(f"{'ok  ' if r['ok'] else 'FAIL'} {r['example']:42s} {r['why']}", flush=True)
        if args.json:
            args.json.write_text(json.dumps(results, indent=1))
    n_ok = sum(r["ok"] for r in results)
    print(f"\n{n_ok} of {len(results)} applicable examples succeeded")
    for name in sorted(NOT_APPLICABLE):
        if name in present:
            print(f"n/a  {name:42s} {NOT_APPLICABLE[name]}")
    for name in unknown:
        print(f"?    {name:42s} not classified by this driver")
    return 0


if __name__ == "__main__":
    sys.exit(main())
