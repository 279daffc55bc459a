"""A checked reader of LCM log files (the format lcm-logger writes): every event header is
validated against the file before a byte of it is used, so a corrupt log gives an error with the
byte offset instead of a crash inside LCM's reader, and skipped bytes are counted instead of
silently dropping the rest of the log.

Event layout (big-endian): sync word 0xEDA1DA01 (4 bytes), event number (8), timestamp in us (8),
channel length (4), data length (4), the channel (ASCII), the data.
"""
from __future__ import annotations

import struct
from dataclasses import dataclass
from pathlib import Path

from ..errors import MeasuredDataError

SYNC = 0xEDA1DA01
SYNC_BYTES = struct.pack(">I", SYNC)
HEADER = struct.Struct(">IqqII")
MAX_CHANNEL = 256  # LCM's own limit on channel names
MAX_SKIPPED_FRACTION = 0.001  # refuse a log that had to skip more than this share of its bytes
# the longest run of scdd hil (about 2^20 ticks, a state and a command each, 300 to 600 bytes a tick
# for the reference robots) logs well under 1 GB; a file beyond this is not a loop's log
MAX_LOG_BYTES = 2 << 30


def _regular(path, f):
    """MeasuredDataError unless the open file ``f`` is a regular file of at most MAX_LOG_BYTES: a
    pipe would wait for a writer forever, a device (/dev/zero) or a huge file would fill the memory."""
    import os
    import stat

    st = os.fstat(f.fileno())
    if not stat.S_ISREG(st.st_mode):
        raise MeasuredDataError(f"{path}: not a regular file (a pipe, a device or a folder): not an LCM log")
    if st.st_size > MAX_LOG_BYTES:
        raise MeasuredDataError(f"{path}: {st.st_size} bytes, more than the {MAX_LOG_BYTES} read of an LCM log "
                                f"(the longest scdd hil run logs well under 1 GB)")


def _open(path):
    """``path`` opened for reading without waiting on a pipe (O_NONBLOCK, checked by _regular)."""
    import os

    fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK)
    f = os.fdopen(fd, "rb")
    try:
        _regular(path, f)
    except BaseException:
        f.close()
        raise
    return f


@dataclass
class Event:
    eventnum: int
    timestamp: int
    channel: str
    data: bytes
    offset: int  # byte offset of the event's header in the file


@dataclass
class Report:
    events: int = 0
    skipped_bytes: int = 0
    skipped_regions: int = 0
    first_bad_offset: int | None = None
    truncated_tail: int = 0  # bytes of an incomplete last event (a logger stopped mid-write)


def check_is_log(path):
    """MeasuredDataError unless the file starts with the LCM sync word (every log lcm-logger writes
    does): a CSV or another file given where a log belongs is refused by name, before any decoding."""
    path = Path(path)
    try:
        with _open(path) as f:
            head = f.read(4)
    except OSError as e:
        raise MeasuredDataError(f"{path}: cannot read the log: {e.strerror}") from None
    if head != SYNC_BYTES:
        what = ""
        if head and all(32 <= b < 127 or b in (9, 10, 13) for b in head):
            what = f" (it starts with the text {head.decode('ascii')!r}"
            what += ": a CSV is measured data already, for scdd diagnose)" if path.suffix.lower() == ".csv" else ")"
        raise MeasuredDataError(f"{path}: not an LCM log: it does not start with the LCM sync word 0x{SYNC:08X}"
                                f"{what}")


def read(path, max_skipped_fraction=MAX_SKIPPED_FRACTION):
    """(events, report) of an LCM log. A header whose channel or data length runs past the end of
    the file, or whose sync word is wrong, is skipped up to the next sync word and counted; more
    than ``max_skipped_fraction`` of the file skipped (or a log with no event) is a
    MeasuredDataError naming the first bad byte offset. An incomplete last event (the logger stopped
    while writing) is dropped and counted, not an error."""
    path = Path(path)
    try:
        with _open(path) as f:
            buf = f.read()
    except OSError as e:
        raise MeasuredDataError(f"{path}: cannot read the log: {e.strerror}") from None
    except MemoryError:
        raise MeasuredDataError(f"{path}: not enough memory to read the log") from None
    n = len(buf)
    events, rep = [], Report()
    pos = 0
    while pos < n:
        if n - pos < HEADER.size:
            rep.truncated_tail = n - pos
            break
        sync, num, utime, clen, dlen = HEADER.unpack_from(buf, pos)
        end = pos + HEADER.size + clen + dlen
        ok = sync == SYNC and 0 < clen <= MAX_CHANNEL
        if ok and end > n:
            # a complete header whose event runs past the end: the last, cut event, or a corrupt
            # length; the next sync word (if any) tells which
            nxt = buf.find(SYNC_BYTES, pos + 4)
            if nxt < 0:
                rep.truncated_tail = n - pos
                break
            ok = False
        if ok:
            try:
                channel = buf[pos + HEADER.size:pos + HEADER.size + clen].decode("ascii")
            except UnicodeDecodeError:
                ok = False
        if not ok:
            nxt = buf.find(SYNC_BYTES, pos + 1)
            nxt = n if nxt < 0 else nxt
            if rep.first_bad_offset is None:
                rep.first_bad_offset = pos
            rep.skipped_bytes += nxt - pos
            rep.skipped_regions += 1
            pos = nxt
            continue
        events.append(Event(num, utime, channel, bytes(buf[pos + HEADER.size + clen:end]), pos))
        rep.events += 1
        pos = end
    if not events:
        raise MeasuredDataError(f"{path}: no valid LCM event in {n} bytes"
                                + (f" (first bad header at byte {rep.first_bad_offset})"
                                   if rep.first_bad_offset is not None else ""))
    if rep.skipped_bytes > max_skipped_fraction * n:
        raise MeasuredDataError(
            f"{path}: corrupt LCM log: {rep.skipped_bytes} bytes in {rep.skipped_regions} region(s) skipped "
            f"({100.0 * rep.skipped_bytes / n:.2f}% of {n} bytes; first bad header at byte {rep.first_bad_offset}), "
            f"{rep.events} events readable: more than the {100 * max_skipped_fraction:g}% allowed")
    return events, rep
