"""MAVLink 2 signing on the GCS link: with a key configured, only messages signed with it are obeyed;
unsigned and wrongly signed ones are ignored and counted."""

from __future__ import annotations

import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
from _gcs_client import Client, Vehicle, mavlink

KEY = bytes(range(32))


def _sign(c: Client, key: bytes) -> None:
    c.mav.signing.secret_key = key
    c.mav.signing.sign_outgoing = True
    c.mav.signing.timestamp = int((time.time() - 1420070400) * 1e5)


def _unanswered(c: Client, tries: int = 3) -> bool:
    """True when a command sent ``tries`` times gets no COMMAND_ACK within 1 s each time (the signed
    client never sends this command, so no ack to it can be meant for that one)."""
    cmd = mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES
    for _ in range(tries):
        c.send(c.mav.command_long_encode(1, 1, cmd, 0, 1, 0, 0, 0, 0, 0, 0))
        try:
            c.pump(lambda m: m.get_type() == "COMMAND_ACK" and m.command == cmd, 1.0)
            return False
        except AssertionError:
            continue
    return True


def test_signed_link_obeys_only_signed_messages(tmp_path):
    good, unsigned, wrong = Client(), Client(sysid=254), Client(sysid=253)
    _sign(good, KEY)
    _sign(wrong, bytes(32))
    wrong.mav.signing.allow_unsigned_callback = lambda mav, msg_id: True  # it reads our telemetry anyway
    log = tmp_path / "ap.out"
    v = Vehicle(
        log, [good.port, unsigned.port, wrong.port], "--no-zenoh", ap_args=("--signing-key", KEY.hex())
    )
    try:
        for c in (unsigned, wrong):
            c.pump(lambda m: m.get_type() == "HEARTBEAT")
        hb = good.pump(lambda m: m.get_type() == "HEARTBEAT")
        assert hb.get_signed()  # the autopilot signs what it sends, with the key
        assert good.command(mavlink.MAV_CMD_REQUEST_MESSAGE, 148.0) == mavlink.MAV_RESULT_ACCEPTED
        assert _unanswered(unsigned)
        assert _unanswered(wrong)
        assert good.command(mavlink.MAV_CMD_DO_SET_ROI_LOCATION) == mavlink.MAV_RESULT_UNSUPPORTED
    finally:
        v.stop()
    line = [x for x in log.read_text().splitlines() if "rejected" in x][-1]
    assert int(line.split(" rejected")[0].rsplit(" ", 1)[1]) >= 6  # 3 unsigned + 3 wrongly signed
