"""The byte stream between the SITL and its client: TCP (PX4's convention) or a Unix-domain socket.

Both ends use the same stream and the same frames; only the socket family differs. Addresses are
``HOST:PORT`` or ``unix:PATH``.
"""

from __future__ import annotations

import socket
import struct
import time


def kernel_timeout(sock: socket.socket, seconds: float) -> None:
    """Blocking socket whose receive and send give up after ``seconds`` (the kernel's timers).

    A Python socket timeout polls before every call: two system calls per message instead of one.
    With this, a receive that times out raises ``BlockingIOError``.
    """
    sock.settimeout(None)
    sec = int(seconds)
    tv = struct.pack("ll", sec, round((seconds - sec) * 1e6))
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVTIMEO, tv)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_SNDTIMEO, tv)


def connect_once(host: str, port: int, unix_path: str | None, timeout: float = 2.0) -> socket.socket:
    """One connection attempt to the SITL (TCP with no Nagle delay, or the Unix-domain socket)."""
    if unix_path:
        sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        try:
            sock.settimeout(timeout)
            sock.connect(unix_path)
        except OSError:
            sock.close()
            raise
        return sock
    sock = socket.create_connection((host, port), timeout=timeout)
    sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
    return sock


def connect(host: str, port: int, unix_path: str | None = None, timeout: float = 10.0) -> socket.socket:
    """A connection to the SITL, retried until ``timeout`` wall seconds (it may still be starting)."""
    deadline = time.monotonic() + timeout
    while True:
        try:
            return connect_once(host, port, unix_path, min(2.0, max(0.1, timeout)))
        except OSError:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.05)
