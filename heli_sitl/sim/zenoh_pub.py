"""zenoh publication of the simulated state, off the lockstep path.

The lockstep loop hands dicts to :meth:`ZenohPublisher.offer`, which never blocks: a bounded queue
feeds a background thread that formats the JSON and publishes it (a full queue drops it, counted);
the thread also asks ``poll`` for more every ``poll_s`` (the SITL's snapshot ring,
:class:`heli_sitl.sim.recorders.ZenohRecorder`). If zenoh cannot be opened or a publication fails,
the publisher says so once and the simulation keeps flying.
"""

from __future__ import annotations

import json
import queue
import sys
import threading
from collections.abc import Callable
from typing import Any, TextIO

ZENOH_PORT = 7447  # zenoh's own default port; the SITL of instance N listens on 127.0.0.1:7447 + N
LOOPBACK_ANY = "tcp/127.0.0.1:0"


def default_endpoint(instance: int = 0) -> str:
    """Where the SITL of ``instance`` listens by default and the monitor connects: loopback only."""
    return f"tcp/127.0.0.1:{ZENOH_PORT + instance}"


def zenoh_config(
    mode: str = "peer",
    connect: list[str] | None = None,
    listen: list[str] | None = None,
    scout: bool = False,
) -> Any:
    """A zenoh configuration: peer mode by default, the endpoints to connect to and listen on, and
    multicast scouting off unless ``scout`` (without it the session finds only the peers it is told
    of). With no ``listen`` endpoint it listens on an ephemeral loopback port, never on every
    interface (zenoh's own default)."""
    import zenoh

    cfg = zenoh.Config()
    cfg.insert_json5("mode", json.dumps(mode))
    cfg.insert_json5("connect/endpoints", json.dumps(list(connect or [])))
    cfg.insert_json5("listen/endpoints", json.dumps(list(listen or [LOOPBACK_ANY])))
    cfg.insert_json5("scouting/multicast/enabled", json.dumps(bool(scout)))
    return cfg


class ZenohPublisher:
    """Publishes dicts built from snapshots on zenoh key expressions, from a background thread."""

    def __init__(
        self,
        connect: list[str] | None = None,
        listen: list[str] | None = None,
        maxsize: int = 256,
        log: TextIO = sys.stderr,
        scout: bool = False,
        fallback_listen: list[str] | None = None,
        poll: Callable[[], list[tuple[str, Callable[[], dict[str, Any]]]]] | None = None,
        poll_s: float = 0.01,
    ) -> None:
        self._q: queue.Queue[tuple[str, Callable[[], dict[str, Any]]] | None] = queue.Queue(maxsize=maxsize)
        self._connect = connect
        self._listen = listen
        self._fallback = fallback_listen
        self._scout = scout
        self._log = log
        self._poll = poll
        self._poll_s = poll_s
        self.listening: list[str] = []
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
            try:
                session = zenoh.open(zenoh_config("peer", self._connect, self._listen, self._scout))
                self.listening = list(self._listen or [LOOPBACK_ANY])
            except Exception:
                if not self._fallback:
                    raise
                # the default endpoint is taken (another SITL of this instance): any loopback port
                session = zenoh.open(zenoh_config("peer", self._connect, self._fallback, self._scout))
                self.listening = list(self._fallback)
        except Exception as exc:  # any failure of the optional transport
            self._say_once(f"{type(exc).__name__}: {exc}")
        self._ready.set()
        done = False
        while not done:
            try:
                item = self._q.get(timeout=self._poll_s) if self._poll is not None else self._q.get()
            except queue.Empty:
                item = ()
            done = item is None
            items = [item] if item else []
            if self._poll is not None:
                items += self._poll()
            if session is None:
                continue
            for key, build in items:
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
