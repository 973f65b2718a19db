"""zenoh publication of the simulated state, off the lockstep path.

The lockstep loop hands snapshots to :meth:`ZenohPublisher.offer`, which never blocks: a bounded
queue feeds a background thread that formats the JSON and publishes it. A full queue drops the
snapshot (counted). If zenoh cannot be opened or a publication fails, the publisher says so once
and the simulation keeps flying.
"""

from __future__ import annotations

import json
import queue
import sys
import threading
from collections.abc import Callable
from typing import Any, TextIO


def zenoh_config(
    mode: str = "peer", connect: list[str] | None = None, listen: list[str] | None = None
) -> Any:
    """A zenoh configuration: peer mode by default, optional endpoints to connect to and listen on."""
    import zenoh

    cfg = zenoh.Config()
    cfg.insert_json5("mode", json.dumps(mode))
    if connect:
        cfg.insert_json5("connect/endpoints", json.dumps(list(connect)))
    if listen:
        cfg.insert_json5("listen/endpoints", json.dumps(list(listen)))
    return cfg


class ZenohPublisher:
    """Publishes dicts built from snapshots on zenoh key expressions, from a background thread."""

    def __init__(
        self,
        connect: list[str] | None = None,
        listen: list[str] | None = None,
        maxsize: int = 256,
        log: TextIO = sys.stderr,
    ) -> None:
        self._q: queue.Queue[tuple[str, Callable[[], dict[str, Any]]] | None] = queue.Queue(maxsize=maxsize)
        self._connect = connect
        self._listen = listen
        self._log = log
        self.dropped = 0
        self.published = 0
        self.failed: str | None = None
        self._ready = threading.Event()
        self._thread = threading.Thread(target=self._run, name="zenoh-publisher", daemon=True)
        self._thread.start()

    def offer(self, key: str, build: Callable[[], dict[str, Any]]) -> None:
        """Queue a publication; ``build`` makes the JSON-able dict in the publisher thread."""
        try:
            self._q.put_nowait((key, build))
        except queue.Full:
            self.dropped += 1

    def wait_ready(self, timeout: float) -> bool:
        """Wait until the session is open (or failed); True when it is open."""
        self._ready.wait(timeout)
        return self._ready.is_set() and self.failed is None

    def close(self, timeout: float = 2.0) -> None:
        """Publish what is queued, then close the session."""
        try:
            self._q.put(None, timeout=timeout)
        except queue.Full:
            pass
        self._thread.join(timeout)

    def _say_once(self, what: str) -> None:
        if self.failed is None:
            self.failed = what
            print(
                f"heli-sitl sim: zenoh unavailable ({what}); flying on without it", file=self._log, flush=True
            )

    def _run(self) -> None:
        session = None
        publishers: dict[str, Any] = {}
        try:
            import zenoh

            zenoh.init_log_from_env_or("error")
            session = zenoh.open(zenoh_config("peer", self._connect, self._listen))
        except Exception as exc:  # any failure of the optional transport
            self._say_once(f"{type(exc).__name__}: {exc}")
        self._ready.set()
        while True:
            item = self._q.get()
            if item is None:
                break
            if session is None:
                continue
            key, build = item
            try:
                pub = publishers.get(key)
                if pub is None:
                    pub = publishers[key] = session.declare_publisher(key)
                pub.put(json.dumps(build(), separators=(",", ":")).encode())
                self.published += 1
            except Exception as exc:
                self._say_once(f"{type(exc).__name__}: {exc}")
        if session is not None:
            try:
                for pub in publishers.values():
                    pub.undeclare()
                session.close()
            except Exception:
                pass
