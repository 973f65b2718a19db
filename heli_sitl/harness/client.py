"""A minimal autopilot-side client of the SITL link: frames in, actuator messages out.

Used by tests, benchmarks and tools. It decodes what it receives with pymavlink's own parser (an
independent reading of the SITL's frames) and answers with the MAVLink layer's codecs; an
autopilot has its own link code (``autopilot.sim_link``).
"""

from __future__ import annotations

from heli_sitl.mavlink import dialect as D
from heli_sitl.mavlink.codecs import pack_hil_actuator_controls
from heli_sitl.mavlink.framing import pack
from heli_sitl.sim.transport import connect


class SimClient:
    """One connection to the SITL (TCP ``host:port``, or its Unix-domain socket ``unix_path``)."""

    def __init__(
        self,
        host: str = "127.0.0.1",
        port: int = 4560,
        timeout: float = 10.0,
        sysid: int = 255,
        compid: int = 1,
        unix_path: str | None = None,
    ) -> None:
        self.sock = connect(host, port, unix_path, timeout)
        self.sock.settimeout(timeout)
        self.timeout = timeout
        self.mav = D.link(sysid, compid)
        self._queue: list = []
        self.closed = False
        self.last_sensor = None  # the last HIL_SENSOR received

    def recv(self) -> list:
        """The messages of the next chunk received (waits up to the timeout); [] when closed."""
        if self._queue:
            out, self._queue = self._queue, []
            return out
        data = self.sock.recv(65536)
        if not data:
            self.closed = True
            return []
        return [m for m in (self.mav.parse_buffer(data) or []) if m.get_msgId() >= 0]

    def frame(self, after_us: int = -1) -> tuple[list, object]:
        """Messages up to and including the next HIL_SENSOR stamped after ``after_us``: (others,
        hil_sensor). Pass the frame just answered: a copy of it that the SITL re-sent while this
        client was descheduled past the re-send wait is passed over (answering it would be stale)."""
        others: list = []
        while True:
            msgs = self.recv()
            if not msgs and self.closed:
                raise ConnectionError("the SITL closed the connection")
            for i, m in enumerate(msgs):
                if m.get_msgId() == D.MSG_HIL_SENSOR and m.time_usec > after_us:
                    self._queue = msgs[i + 1 :] + self._queue
                    self.last_sensor = m
                    return others, m
                if m.get_msgId() != D.MSG_HIL_SENSOR:
                    others.append(m)

    def controls_message(
        self,
        time_usec: int,
        u: tuple[float, float, float, float] | list[float],
        run: bool,
        armed: bool = True,
    ) -> bytes:
        c = [float(v) for v in u] + [1.0 if run else 0.0] + [0.0] * 11
        return pack_hil_actuator_controls(self.mav, time_usec, c, D.ARMED if armed else 0)

    def send_controls(
        self,
        time_usec: int,
        u: tuple[float, float, float, float] | list[float],
        run: bool,
        armed: bool = True,
    ) -> None:
        self.sock.sendall(self.controls_message(time_usec, u, run, armed))

    def command_long(self, command: int, *params: float, target: int = 1) -> None:
        p = [float(v) for v in params] + [0.0] * (7 - len(params))
        self.sock.sendall(pack(self.mav, self.mav.command_long_encode(target, 0, command, 0, *p)))

    def close(self) -> None:
        self.sock.close()
