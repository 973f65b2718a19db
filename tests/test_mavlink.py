"""The MAVLink layer (heli_sitl.mavlink) byte for byte against pymavlink: framing, hot codecs, the
checked stream decoder."""

from __future__ import annotations

import math

import numpy as np
from _mavlink_ref import link, mavlink, ref_pack
from pymavlink.dialects.v10 import common as mavlink1

from heli_sitl.mavlink import codecs, framing
from heli_sitl.mavlink import dialect as D
from heli_sitl.mavlink.stream import FastMessage, StreamDecoder


def f32(rng, n):
    return [float(np.float32(x)) for x in rng.normal(size=n)]


def test_crc_is_crc16_mcrf4xx():
    """The catalogued check value of CRC-16/MCRF4XX over "123456789" is 0x6F91 (the extra byte is
    the tenth byte of the data it covers)."""
    data = np.frombuffer(b"123456789", dtype=np.uint8)
    assert framing.crc_x25(data[:8], 0, 8, ord("9")) == 0x6F91


def test_pack_frames_any_message_as_pymavlink():
    a, b = framing.Sender(1, 51), link(1, 51)
    rng = np.random.default_rng(1)
    for k in range(300):
        msgs = [
            b.heartbeat_encode(int(rng.integers(0, 40)), 8, int(rng.integers(0, 256)), k, 4),
            b.statustext_encode(int(rng.integers(0, 8)), f"touchdown at {k * 0.01:.2f} m/s".encode()[:50]),
            b.command_long_encode(1, 0, 511, 0, *f32(rng, 7)),
            b.command_ack_encode(511, int(rng.integers(0, 5)), 0, 0, 255, 1),
            b.gps_global_origin_encode(12966000 + k, 1037764000, 25000, 0),
            b.hil_gps_encode(k, 3, 1, 2, 3, 4, 5, 6, -7, 8, -9, 10, 12, 0, 0),
            b.param_set_encode(1, 1, b"RTL_RETURN_ALT", 15.0, 9),
        ]
        for m in msgs:
            assert framing.pack(a, m) == ref_pack(b, m)
    assert a.seq == b.seq == (300 * 7) % 256


def test_hot_codecs_are_byte_identical_to_pymavlink():
    rng = np.random.default_rng(2)
    ref = link(1, 51)
    buf, s = np.zeros(128, dtype=np.uint8), np.zeros(1, dtype=np.float32)
    for k in range(600):
        t = int(rng.integers(0, 1 << 63))
        # HIL_SENSOR over values of every magnitude, zeros, NaN and infinities, any flags
        v = rng.normal(size=13) * 10.0 ** rng.integers(-3, 4, size=13)
        if k % 9 == 0:
            v[:] = 0.0
        if k % 11 == 0:
            v[int(rng.integers(0, 13))] = [np.nan, np.inf, -np.inf, 1e-40][k % 4]
        f = 0 if k % 13 == 0 else int(rng.integers(0, 1 << 32))
        n = codecs.hil_sensor_pack(buf, 0, t, v, f, k % 3, ref.seq, 1, 51, s)
        assert buf[:n].tobytes() == ref_pack(ref, ref.hil_sensor_encode(t, *map(float, v), f, k % 3))
        # HIL_STATE_QUATERNION of any field values
        q, rates = f32(rng, 4), f32(rng, 3)
        ll = [int(x) for x in rng.integers(-(2**31), 2**31, size=3)]
        ints = [*ll, *(int(x) for x in rng.integers(-32768, 32768, size=3))]
        ints += [int(x) for x in rng.integers(0, 65536, size=2)] + [
            int(x) for x in rng.integers(-32768, 32768, 3)
        ]
        n = codecs.hil_state_quaternion_pack(
            buf, 0, t, np.array(q + rates), np.array(ints, dtype=np.int64), ref.seq, 1, 51, s
        )
        assert buf[:n].tobytes() == ref_pack(ref, ref.hil_state_quaternion_encode(t, q, *rates, *ints))
        # HIL_GPS
        g = [int(x) for x in rng.integers(-(2**31), 2**31, size=3)]
        u16 = [int(x) for x in rng.integers(0, 65536, size=3)]
        i16 = [int(x) for x in rng.integers(-32768, 32768, size=3)]
        cog, fix, sats, gid, yaw = (
            int(rng.integers(0, 65536)),
            k % 4,
            k % 30,
            k % 2,
            int(rng.integers(0, 36000)),
        )
        n = codecs.hil_gps_pack(buf, 0, t, fix, *g, *u16, *i16, cog, sats, gid, yaw, ref.seq, 1, 51)
        want = ref.hil_gps_encode(t, fix, *g, *u16, *i16, cog, sats, gid, yaw)
        assert buf[:n].tobytes() == ref_pack(ref, want)
        # RAW_RPM, HEARTBEAT
        rpm = float(rng.choice([0.0, float(rng.uniform(0, 3000)), 1e-45]))
        n = codecs.raw_rpm_pack(buf, 0, k % 4, rpm, ref.seq, 1, 51, s)
        assert buf[:n].tobytes() == ref_pack(ref, ref.raw_rpm_encode(k % 4, rpm))
        n = codecs.heartbeat_pack(buf, 0, 4, 8, k % 256, k * 7, 4, ref.seq, 1, 51)
        assert buf[:n].tobytes() == ref_pack(ref, ref.heartbeat_encode(4, 8, k % 256, k * 7, 4))
    # a finite HIL_SENSOR value beyond float32 (pymavlink refuses it): every value clipped to +-3e38
    v = np.array([1e39, -1e300, np.inf, 2.0] + [0.5] * 9)
    n = codecs.hil_sensor_pack(buf, 0, 7, v, 3, 0, ref.seq, 1, 51, s)
    clipped = [3e38, -3e38, 3e38, 2.0] + [0.5] * 9
    assert buf[:n].tobytes() == ref_pack(ref, ref.hil_sensor_encode(7, *clipped, 3, 0))


def test_actuator_controls_round_trip_with_pymavlink():
    rng = np.random.default_rng(3)
    tx, ref = framing.Sender(255, 1), link(255, 1)
    s, c = np.zeros(1, dtype=np.float32), np.zeros(16)
    for k in range(500):
        controls = f32(rng, 16) if k % 7 else [0.0] * 16
        if k % 11 == 0:
            controls[k % 5] = [math.nan, math.inf, -math.inf][k % 3]
        t, mode, flags = (
            int(rng.integers(0, 1 << 60)),
            int(rng.integers(0, 256)),
            int(rng.integers(0, 1 << 62)),
        )
        buf = codecs.pack_hil_actuator_controls(tx, t, controls, mode, flags)
        assert buf == ref_pack(ref, ref.hil_actuator_controls_encode(t, controls, mode, flags))
        m = link(1, 51).parse_buffer(buf)[0]
        got = codecs.hil_actuator_controls_unpack(np.frombuffer(buf, dtype=np.uint8), 0, c, s)
        assert got == (m.time_usec, m.flags, m.mode)
        assert np.array_equal(c, np.array(m.controls), equal_nan=True)
    sensor = codecs.pack_hil_sensor(tx, 5, [0.25] * 13, 7)
    assert sensor == ref_pack(ref, ref.hil_sensor_encode(5, *[0.25] * 13, 7, 0))


def test_stream_decoder_matches_pymavlink_on_split_and_dirty_streams():
    """The checked decoder gives pymavlink's messages and fields, whatever the chunking and garbage."""
    fast = (D.MSG_HIL_SENSOR, D.MSG_HIL_GPS, D.MSG_HIL_STATE_QUATERNION)
    tx = link(1, 51)
    v1 = mavlink1.MAVLink(None, srcSystem=1, srcComponent=51)
    rng = np.random.default_rng(4)
    chunks: list[bytes] = []
    good: list[bytes] = []  # the valid frames, in order

    def valid(msg) -> None:
        chunks.append(ref_pack(tx, msg))
        good.append(chunks[-1])

    for k in range(300):
        v = f32(rng, 13)
        t = int(rng.integers(0, 1 << 60))
        valid(tx.hil_sensor_encode(t, *v, int(rng.integers(0, 1 << 31)), 0))
        if k % 10 == 0:
            valid(tx.hil_gps_encode(t, 3, 12966000 + k, 1037764000 - k, 25000, 120, 180, 50, -3, 4, k % 7,
                                    65535, 12, 0, 0))  # fmt: skip
            valid(tx.hil_state_quaternion_encode(t, f32(rng, 4), *v[:3], 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, -11))
            valid(tx.statustext_encode(4, b"touchdown at 0.30 m/s"))
        if k % 37 == 0:  # garbage that starts like a frame
            chunks.append(
                b"\xfd" + bytes(rng.integers(0, 256, size=int(rng.integers(1, 40)), dtype=np.uint8))
            )
        if k % 53 == 0:  # a HIL_SENSOR with a corrupted payload
            bad = bytearray(good[-1])
            bad[14] ^= 0x40
            chunks.append(bytes(bad))
        if k % 71 == 0:  # a frame of an id this dialect does not know, and a MAVLink 1 heartbeat
            chunks.append(framing.frame_v2(0, 1, 51, 60001, 0, bytes(8)))
            chunks.append(v1.heartbeat_encode(2, 3, 0, 0, 4).pack(v1))
            good.append(chunks[-1])
    stream = b"".join(chunks)
    want = [link(255, 1).parse_buffer(f)[0] for f in good]
    dec = StreamDecoder(link(255, 1), fast)
    got: list = []
    i = 0
    while i < len(stream):  # fed in random chunks, including single bytes and chunks that split headers
        n = int(rng.choice([1, 2, 7, 11, 64, 500, 3000]))
        got += dec.feed(stream[i : i + n])
        i += n
    assert len(got) == len(want) == 395
    for g, w in zip(got, want, strict=True):
        assert g.get_msgId() == w.get_msgId()
        assert bytes(g.get_msgbuf()) == bytes(w.get_msgbuf())
        for name in w.ordered_fieldnames:
            assert getattr(g, name) == getattr(w, name), (w.get_type(), name)
    assert isinstance(got[0], FastMessage)
    assert dec.bad > 0
    # more than its table of frames in one chunk: all of them, in order
    many = b"".join(ref_pack(tx, tx.heartbeat_encode(2, 3, 0, k, 4)) for k in range(200))
    assert [m.custom_mode for m in StreamDecoder(link(255, 1), ()).feed(many)] == list(range(200))


def test_dialect_is_mavlink2_common():
    assert mavlink.WIRE_PROTOCOL_VERSION == "2.0"
    assert D.CRC_EXTRAS[D.MSG_HIL_SENSOR] == mavlink.MAVLink_hil_sensor_message.crc_extra
    assert D.ARMED == 128 and D.MAG_BITS == 0x1C0
