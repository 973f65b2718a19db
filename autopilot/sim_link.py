"""The SITL link: a TCP client speaking MAVLink 2 (common dialect), PX4's simulator convention.

The SITL listens on 127.0.0.1:4560 + instance (or on a Unix-domain socket, ``--unix``: the same
byte stream, a cheaper hand-off between two processes on one machine); this side connects,
receives HEARTBEAT, HIL_GPS, HIL_STATE_QUATERNION and HIL_SENSOR, and answers each HIL_SENSOR with
one HIL_ACTUATOR_CONTROLS (docs/sim.md). Only bytes move here; what they mean is decided in
``autopilot.core``.
"""

from __future__ import annotations

import socket
import time
from collections.abc import Callable, Sequence

import numpy as np

from heli_sitl.mavlink import mavlink
from heli_sitl.mavlink.codecs import pack_hil_actuator_controls
from heli_sitl.mavlink.stream import StreamDecoder
from heli_sitl.sim.transport import kernel_timeout

LOCKSTEP_FLAG = 1  # HIL_ACTUATOR_CONTROLS_FLAGS_LOCKSTEP
ARMED_FLAG = mavlink.MAV_MODE_FLAG_SAFETY_ARMED
CUSTOM_FLAG = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
# decoded without pymavlink's byte parser: the frame's messages (heli_sitl.mavlink.stream.StreamDecoder)
FAST_IDS = (
    mavlink.MAVLINK_MSG_ID_HIL_SENSOR,
    mavlink.MAVLINK_MSG_ID_HIL_GPS,
    mavlink.MAVLINK_MSG_ID_HIL_STATE_QUATERNION,
)


def _connect(host: str, port: int, unix_path: str | None) -> socket.socket:
    if not unix_path:
        return socket.create_connection((host, port), timeout=2.0)
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    try:
        sock.settimeout(2.0)
        sock.connect(unix_path)
    except OSError:
        sock.close()
        raise
    return sock


class SimLinkError(ConnectionError):
    """The SITL cannot be reached or closed the link."""


class SimLink:
    """One stream connection to the SITL (TCP, or a Unix-domain socket at ``unix_path``) with a
    MAVLink 2 parser; sysid 1, compid 1 (the autopilot)."""

    def __init__(
        self,
        host: str = "127.0.0.1",
        port: int = 4560,
        connect_timeout: float = 30.0,
        unix_path: str | None = None,
        mixer: Callable[[Sequence[float], float], np.ndarray] | None = None,
    ) -> None:
        self.host, self.port = host, port
        where = f"unix:{unix_path}" if unix_path else f"{host}:{port}"
        deadline = time.monotonic() + connect_timeout
        while True:
            try:
                self.sock = _connect(host, port, unix_path)
                break
            except OSError as exc:  # the SITL may still be starting: retry until the deadline
                if time.monotonic() > deadline:
                    raise SimLinkError(f"cannot connect to the SITL at {where}: {exc}") from exc
                time.sleep(0.05)
        if self.sock.family == socket.AF_INET:
            self.sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self._timeout = 5.0
        kernel_timeout(self.sock, self._timeout)
        self.mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
        self.mav.robust_parsing = True
        self.decoder = StreamDecoder(self.mav, FAST_IDS)
        self._controls = [0.0] * 16
        self.mixer = mixer  # (deltas, run) -> the 16 outputs; None: the deltas and run themselves
        self.broken = False

    def receive(self, timeout: float = 5.0) -> list:
        """The messages in the next chunk of bytes (blocks up to ``timeout`` wall seconds)."""
        if self.broken:
            raise SimLinkError("the SITL link broke while sending")
        if timeout != self._timeout:
            self._timeout = timeout
            kernel_timeout(self.sock, timeout)
        try:
            data = self.sock.recv(65536)
        except (TimeoutError, BlockingIOError):
            return []
        except OSError as exc:  # reset by the SITL (e.g. another client replaced this one)
            raise SimLinkError(f"the SITL link broke: {exc}") from exc
        if not data:
            raise SimLinkError("the SITL closed the connection")
        return self.decoder.feed(data)

    def send_actuators(self, time_usec: int, controls, armed: bool, custom_mode: int) -> None:
        """HIL_ACTUATOR_CONTROLS answering the frame ``time_usec``: lockstep flag, armed flag in mode;
        ``controls`` the four deltas and the rotor run command, mixed if the link has a mixer."""
        c = self._controls
        if self.mixer is not None:
            c = self.mixer(controls[:4], float(controls[4]))
        else:
            for i in range(5):
                c[i] = float(controls[i])
        mode = CUSTOM_FLAG | (ARMED_FLAG if armed else 0)
        buf = pack_hil_actuator_controls(self.mav, time_usec, c, mode, LOCKSTEP_FLAG)
        try:
            self.sock.sendall(buf)
        except OSError:
            self.broken = True  # the next receive reports it; the main loop reconnects

    def set_message_interval(self, msg_id: int, interval_us: float) -> None:
        """Ask the SITL for a message at an interval (simulated time); used for ground truth."""
        msg = self.mav.command_long_encode(
            0, 0, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0, float(msg_id), float(interval_us), 0, 0, 0, 0, 0
        )
        self.sock.sendall(msg.pack(self.mav))

    def close(self) -> None:
        try:
            self.sock.close()
        except OSError:
            pass
