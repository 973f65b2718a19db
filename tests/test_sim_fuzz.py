"""Fuzzing the real SITL process: 100,000+ random, mutated and wrong frames are survived and counted."""

from __future__ import annotations

import socket
import struct
import threading

import numpy as np

from heli_sitl.harness.client import SimClient
from heli_sitl.harness.launch import start_sitl
from heli_sitl.mavlink.dialect import link, mavlink

N_FRAMES = 120_000


def _frames(rng: np.random.Generator, n: int) -> list[bytes]:
    """Valid actuator frames with hostile values, mutated frames, random frames, wrong messages, noise."""
    mav = link(255, 1)
    specials = np.array([np.nan, np.inf, -np.inf, 1e30, -1e30, 2.0, -7.5, 1.0000001, 0.0, 0.3])
    out: list[bytes] = []
    kinds = rng.choice(6, size=n, p=[0.25, 0.25, 0.15, 0.1, 0.15, 0.1])
    for k in kinds:
        if k == 0 or k == 1:  # actuator controls, hostile values; k == 1: then mutated
            c = rng.uniform(-1.5, 1.5, 16)
            hit = rng.random(16) < 0.2
            c[hit] = rng.choice(specials, int(hit.sum()))
            with np.errstate(over="ignore"):
                c32 = c.astype(np.float32)
            msg = mav.hil_actuator_controls_encode(0, [float(v) for v in c32], int(rng.integers(0, 256)), 0)
            buf = bytearray(msg.pack(mav))
            if k == 1:
                op = rng.integers(0, 4)
                if op == 0:  # bit flips
                    for _ in range(int(rng.integers(1, 4))):
                        i = int(rng.integers(0, len(buf)))
                        buf[i] ^= 1 << int(rng.integers(0, 8))
                elif op == 1:  # truncated
                    buf = buf[: int(rng.integers(1, len(buf)))]
                elif op == 2:  # a wrong length byte
                    buf[1] = int(rng.integers(0, 256))
                else:  # bytes inserted
                    i = int(rng.integers(0, len(buf)))
                    buf[i:i] = rng.bytes(int(rng.integers(1, 8)))
            out.append(bytes(buf))
        elif k == 2:  # random MAVLink 2 / 1 frames: plausible header, random id and payload, random CRC
            ln = int(rng.integers(0, 256))
            if rng.random() < 0.8:
                hdr = (
                    bytes([0xFD, ln, 0, 0, int(rng.integers(0, 256)), 1, 1])
                    + struct.pack("<I", int(rng.integers(0, 1 << 24)))[:3]
                )
            else:
                hdr = bytes([0xFE, ln, int(rng.integers(0, 256)), 1, 1, int(rng.integers(0, 256))])
            out.append(hdr + rng.bytes(ln + 2))
        elif k == 3:  # noise
            out.append(rng.bytes(int(rng.integers(1, 64))))
        elif k == 4:  # wrong but well-formed messages
            j = int(rng.integers(0, 4))
            if j == 0:
                m = mav.heartbeat_encode(6, 8, 0, 0, 4)
            elif j == 1:
                m = mav.hil_sensor_encode(int(rng.integers(0, 1 << 40)), *rng.normal(size=13), 0xFFFF, 0)
            elif j == 2:
                params = rng.choice(specials, 7)
                cmd = int(
                    rng.choice(
                        [mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink.MAV_CMD_INJECT_FAILURE, 400, 31000]
                    )
                )
                m = mav.command_long_encode(
                    int(rng.choice([0, 1, 7])), 0, cmd, 0, *[float(v) for v in params]
                )
            else:
                m = mav.attitude_encode(0, *rng.normal(size=6))
            out.append(m.pack(mav))
        else:  # well-formed actuator frames with arbitrary times and modes
            t = int(rng.integers(0, 1 << 63))
            out.append(
                mav.hil_actuator_controls_encode(t, [0.0] * 16, int(rng.integers(0, 256)), 0).pack(mav)
            )
    return out


def test_fuzzed_link_is_survived_and_counted():
    frames = _frames(np.random.default_rng(2024), N_FRAMES)
    assert len(frames) >= 100_000
    p = start_sitl("--speed", "max", "--no-zenoh", "--resend", "0.05")
    try:
        sock = socket.create_connection(("127.0.0.1", p.port), timeout=30)
        received = [0]

        def drain() -> None:
            try:
                while data := sock.recv(1 << 20):
                    received[0] += len(data)
            except OSError:
                pass

        reader = threading.Thread(target=drain, daemon=True)
        reader.start()
        blob = b"".join(frames)
        for i in range(0, len(blob), 1 << 16):
            sock.sendall(blob[i : i + (1 << 16)])
        sock.shutdown(socket.SHUT_WR)
        p.wait_event("disconnect", 120)
        sock.close()
        reader.join(10)
        assert received[0] > 0
        # the server still flies a clean client in exact lockstep
        c = SimClient(port=p.port)
        _, hs = c.frame()
        t0 = hs.time_usec
        for k in range(1, 21):
            c.send_controls(hs.time_usec, (0, 0, 0.45, 0), False)
            _, hs = c.frame(hs.time_usec)
            assert hs.time_usec == t0 + 4000 * k
        c.close()
        s = p.stop()
    finally:
        p.kill()
    assert p.proc.returncode == 0
    assert s["bad_data"] > 1000 and s["ignored_messages"] > 1000 and s["commands"] > 100
    assert s["nonfinite"] > 1000 and s["clamped"] > 1000
    assert s["lockstep_steps"] > 20_000
