"""Start ``heli-sitl sim`` as a separate process and talk to its console (tests, benchmarks, tools)."""

from __future__ import annotations

import json
import re
import signal
import subprocess
import sys
import threading
import time
from typing import Any

# the SITL's console line once it listens: the TCP port (group 1), or none on a Unix-domain socket
LISTENING = r"listening on (?:[\d.]+:(\d+)|unix:)"


class SimProcess:
    """A ``heli-sitl sim`` process on a free port: ``.port`` once it listens, ``.stop()`` -> summary.

    With ``--unix PATH`` among ``args`` it listens on that Unix-domain socket instead (``.port`` 0).
    """

    def __init__(self, *args: str, timeout: float = 60.0, cpu: int | None = None) -> None:
        cmd = [sys.executable, "-m", "heli_sitl", "sim", "--port", "0", "--quiet", *args]
        if cpu is not None:
            cmd += ["--cpu", str(cpu)]
        self.proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        self.lines: list[str] = []
        self._cond = threading.Condition()
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()
        m = re.search(LISTENING, self.wait_for(LISTENING, timeout))
        assert m is not None
        self.port = int(m.group(1) or 0)

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            with self._cond:
                self.lines.append(line.rstrip("\n"))
                self._cond.notify_all()
        with self._cond:
            self._cond.notify_all()

    def wait_for(self, pattern: str, timeout: float, count: int = 1) -> str:
        """The ``count``-th console line matching ``pattern`` (waits up to ``timeout`` seconds)."""
        rx = re.compile(pattern)
        deadline = time.monotonic() + timeout
        seen = 0
        found = 0
        with self._cond:
            while True:
                for line in self.lines[seen:]:
                    if rx.search(line):
                        found += 1
                        if found == count:
                            return line
                seen = len(self.lines)
                left = deadline - time.monotonic()
                if left <= 0 or (self.proc.poll() is not None and not self._reader.is_alive()):
                    raise RuntimeError(f"no line matching {pattern!r}; console: {self.lines[-20:]}")
                self._cond.wait(min(left, 0.5))

    def stop(self, timeout: float = 20.0) -> dict[str, Any]:
        """End the run (SIGTERM: recordings are written) and return the summary it prints."""
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
        return self.summary(timeout)

    def summary(self, timeout: float = 20.0) -> dict[str, Any]:
        """Wait for the process to end and return its summary."""
        self.proc.wait(timeout)
        self._reader.join(timeout)
        for line in reversed(self.lines):
            if "summary " in line:
                return json.loads(line.split("summary ", 1)[1])
        raise RuntimeError(f"no summary; console: {self.lines[-20:]}")

    def kill(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait(10)
