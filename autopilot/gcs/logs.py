"""Log download: LOG_REQUEST_LIST -> LOG_ENTRY, LOG_REQUEST_DATA -> LOG_DATA, LOG_REQUEST_END.

One log is listed, the session's ULog from boot (``autopilot.ulog``), id 1, with its size so far; a
LOG_REQUEST_DATA is answered with LOG_DATA packets of 90 bytes, LOGS_PER_FRAME a frame, up to the
requested count or the end of the log (a shorter last packet, then count 0 at the end, as PX4 does).
"""

from __future__ import annotations

import time
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from autopilot.gcs.link import GcsLink

LOG_ID = 1
CHUNK = 90
PACKETS_PER_FRAME = 4


def request_list(link: GcsLink, m) -> None:
    size = len(link.log.data)
    link.send(link.mav.log_entry_encode(LOG_ID, 1, 1, int(time.time()), size))


def request_data(link: GcsLink, m) -> None:
    if m.id != LOG_ID:
        return
    data = link.log.data
    start = min(max(0, m.ofs), len(data))
    end = min(len(data), start + max(0, m.count))
    link.log_send = {"ofs": start, "end": end, "addr": link.reply_to}


def request_end(link: GcsLink, m) -> None:
    link.log_send = None


def stream(link: GcsLink) -> None:
    """Per frame while a download runs: the next packets to who asked."""
    job = link.log_send
    data = link.log.data
    link.reply_to = job["addr"]
    for _ in range(PACKETS_PER_FRAME):
        ofs = job["ofs"]
        n = min(CHUNK, job["end"] - ofs)
        chunk = bytes(data[ofs : ofs + n])
        link.send(link.mav.log_data_encode(LOG_ID, ofs, n, chunk.ljust(CHUNK, b"\0")))
        job["ofs"] = ofs + n
        if n < CHUNK or job["ofs"] >= job["end"]:
            link.log_send = None
            break
    link.reply_to = None


HANDLERS = {
    "LOG_REQUEST_LIST": request_list,
    "LOG_REQUEST_DATA": request_data,
    "LOG_REQUEST_END": request_end,
}
