"""The byte stream between the SITL and its client: TCP (PX4's convention) or a Unix-domain socket.

Both ends use the same stream and the same frames; only the socket family differs. Addresses are
``HOST:PORT`` or ``unix:PATH``. The SITL's side is a :class:`Listener` that hands out one
:class:`Stream` per client; a stream moves bytes and never looks inside a frame. A client connects
with :func:`connect`.
"""

from __future__ import annotations

import select
import socket
import struct
import time
from pathlib import Path

LISTEN_BACKLOG = 64  # connections the kernel queues before the SITL accepts (a connect storm)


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


class Stream:
    """One connected client: one receive and one send a frame, each bounded by the kernel's timers."""

    def __init__(self, sock: socket.socket, peer: str = "") -> None:
        self.sock = sock
        self.peer = peer
        if sock.family == socket.AF_INET:
            sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self._recv_into = sock.recv_into
        self._sendall = sock.sendall

    def set_timeout(self, seconds: float) -> None:
        """Receives and sends give up after ``seconds``."""
        kernel_timeout(self.sock, seconds)

    def recv_into(self, buf: memoryview) -> int:
        """Bytes received into ``buf``: their count, 0 when nothing came in time, -1 when the client
        is gone."""
        try:
            n = self._recv_into(buf)
        except (TimeoutError, BlockingIOError, InterruptedError):
            return 0
        except OSError:
            return -1
        return n if n else -1

    def recv_ready(self, buf: memoryview, wait: float) -> int:
        """:meth:`recv_into` of what arrives within ``wait`` seconds (0: only what is there)."""
        try:
            if wait > 0 and not select.select([self.sock], [], [], wait)[0]:
                return 0
            n = self.sock.recv_into(buf, 0, socket.MSG_DONTWAIT)
        except (TimeoutError, BlockingIOError, InterruptedError):
            return 0
        except OSError:
            return -1
        return n if n else -1

    def send(self, data: memoryview | bytes) -> bool:
        """Send all of ``data``; False when the client does not take it in time or is gone."""
        try:
            self._sendall(data)
        except OSError:
            return False
        return True

    def close(self) -> None:
        try:
            self.sock.close()
        except OSError:
            pass


class Listener:
    """Where the SITL listens: TCP ``host:port`` (0: any free port), or a Unix-domain socket."""

    def __init__(self, host: str = "127.0.0.1", port: int = 4560, unix_path: Path | None = None) -> None:
        self.host = host
        self.port = port
        self.unix_path = unix_path
        self.sock: socket.socket | None = None

    @property
    def address(self) -> str:
        """``HOST:PORT`` or ``unix:PATH``."""
        return f"unix:{self.unix_path}" if self.unix_path is not None else f"{self.host}:{self.port}"

    def bind(self) -> int:
        """Open the listening socket; returns the port (0 on a Unix-domain socket)."""
        path = self.unix_path
        if path is not None:
            if path.is_socket():  # left by a run that was killed
                path.unlink()
            ls = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
            ls.bind(str(path))
            self.port = 0
        else:
            ls = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
            ls.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            ls.bind((self.host, self.port))
            self.port = ls.getsockname()[1]
        ls.listen(LISTEN_BACKLOG)
        ls.setblocking(False)
        self.sock = ls
        return self.port

    def accept(self, wait: float = 0.0) -> Stream | None:
        """A waiting client's stream (within ``wait`` seconds), else None."""
        ls = self.sock
        if ls is None:
            return None
        try:
            if wait > 0 and not select.select([ls], [], [], wait)[0]:
                return None
            conn, addr = ls.accept()
        except (BlockingIOError, InterruptedError):
            return None
        peer = f"{addr[0]}:{addr[1]}" if isinstance(addr, tuple) else ""
        return Stream(conn, peer)

    def close(self) -> None:
        if self.sock is not None:
            self.sock.close()
            self.sock = None
            path = self.unix_path
            if path is not None and path.is_socket():
                path.unlink()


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


class MemoryLink:
    """A client in the same process: what it sends is handed in with :meth:`put`, what the SITL
    sends collects in ``sent`` (tests, benchmarks, an in-process pair)."""

    peer = ""

    def __init__(self) -> None:
        self.incoming = bytearray()
        self.sent: list[bytes] = []

    def put(self, data: bytes) -> None:
        self.incoming += data

    def set_timeout(self, seconds: float) -> None:
        pass

    def recv_into(self, buf: memoryview) -> int:
        n = min(len(buf), len(self.incoming))
        buf[:n] = self.incoming[:n]
        del self.incoming[:n]
        return n

    def recv_ready(self, buf: memoryview, wait: float) -> int:
        return self.recv_into(buf)

    def send(self, data: memoryview | bytes) -> bool:
        self.sent.append(bytes(data))
        return True

    def close(self) -> None:
        pass
