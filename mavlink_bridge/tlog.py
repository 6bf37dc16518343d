"""The .tlog format: each raw MAVLink frame preceded by its receive/send time as 8 bytes of
big-endian microseconds since the Unix epoch (what MAVProxy and QGroundControl write, and what
pymavlink's ``mavutil.mavlink_connection("x.tlog")`` and ``mavlogdump.py`` read).

:class:`TlogWriter` writes and flushes every frame as it happens, so a killed process loses at
most the frame it was writing. :func:`read_tlog` (a file) and :func:`decode_tlog` (bytes) feed
a log back through the same decoder as a live link (:func:`mavlink_bridge.dialect.new_codec`):

* a record is accepted only if its frame decodes to a message of the dialect with a good CRC
  (a frame of a message id the dialect does not know is skipped and counted in
  ``stats.unknown`` when the next good record starts right where it ends);
* anything else (random bytes, a corrupted frame, a broken timestamp) is counted in
  ``stats.bad_frames`` / ``stats.bad_bytes`` and skipped: the reader moves one byte on and
  looks for the next good record, so it always ends, in time linear in the file's size;
* a timestamp more than :data:`CLOCK_WINDOW` from the previous good one is believed only when
  the next good record agrees with it (a log appended to later); otherwise that record is
  counted bad (pymavlink, after bad data, skips to a timestamp within three days);
* a file that ends inside a record (a killed writer) yields everything before the cut and sets
  ``stats.truncated``.
"""

from __future__ import annotations

import math
import mmap
import os
import struct
import threading
from dataclasses import dataclass
from pathlib import Path
from typing import Any, BinaryIO, Iterator

from .dialect import MAV, new_codec

_STAMP = struct.Struct(">Q")
STAMP_SIZE = _STAMP.size
MAGIC_V1, MAGIC_V2 = 0xFE, 0xFD

CLOCK_WINDOW = 3600.0
"""Seconds a timestamp may jump from the previous good one before it needs a second opinion
(a corrupted high byte of a timestamp jumps by hours to centuries)."""


def frame_length(buf: bytes | bytearray | memoryview | mmap.mmap, p: int) -> int | None:
    """Length of the MAVLink frame whose magic byte is at ``buf[p]`` (v2 0xFD, v1 0xFE),
    or None when ``buf`` ends before the header says (or ``buf[p]`` is no magic byte)."""
    n = len(buf)
    if p >= n:
        return None
    magic = buf[p]
    if magic == MAGIC_V2:
        if p + 3 > n:
            return None
        return 12 + buf[p + 1] + (MAV.MAVLINK_SIGNATURE_BLOCK_LEN if buf[p + 2] & MAV.MAVLINK_IFLAG_SIGNED else 0)
    if magic == MAGIC_V1:
        if p + 2 > n:
            return None
        return 8 + buf[p + 1]
    return None


class TlogWriter:
    """Append timestamped frames to a .tlog; every write reaches the OS at once.

    Thread-safe (a link's receive and send may run on different threads). ``append=False``
    starts a new file instead of appending to an existing one.
    """

    def __init__(self, path: str | os.PathLike[str], *, append: bool = True) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._fh: BinaryIO | None = self.path.open("ab" if append else "wb")
        self._lock = threading.Lock()
        self.frames = 0
        self.bytes = 0

    @property
    def closed(self) -> bool:
        return self._fh is None

    def write(self, frame: bytes | bytearray, t: float) -> None:
        """One frame received or sent at ``t`` (seconds since the epoch), flushed at once.

        ValueError for a time that is not a finite non-negative number, an empty frame, or a
        closed writer."""
        t = float(t)
        if not (math.isfinite(t) and 0.0 <= t < 2.0**64 * 1e-6):
            raise ValueError(f"tlog time must be finite seconds since the epoch, got {t!r}")
        if not frame:
            raise ValueError("tlog frame is empty")
        record = _STAMP.pack(int(round(t * 1e6))) + bytes(frame)
        with self._lock:
            if self._fh is None:
                raise ValueError(f"write to a closed tlog ({self.path})")
            self._fh.write(record)
            self._fh.flush()
            self.frames += 1
            self.bytes += len(record)

    def close(self) -> None:
        with self._lock:
            if self._fh is not None:
                self._fh.close()
                self._fh = None

    def __enter__(self) -> "TlogWriter":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()


@dataclass
class TlogStats:
    """What a read met: messages decoded, garbage skipped, unknown frames, a cut at the end."""

    messages: int = 0
    bad_frames: int = 0
    """Stretches of garbage skipped: undecodable frames, random bytes, records whose timestamp
    nothing else agreed with."""
    bad_bytes: int = 0
    """Bytes in those stretches."""
    unknown: int = 0
    """Well-framed records of message ids the dialect does not know (skipped)."""
    truncated: bool = False
    """The file ends inside a record (what a killed writer leaves)."""
    truncated_bytes: int = 0
    """Bytes of that cut last record."""


# What a position of the buffer holds: a good record, an unknown message's record, a record that
# would end beyond the buffer, or garbage.
_GOOD, _UNKNOWN, _SHORT, _BAD = range(4)


class _Scanner:
    """Decodes records at given offsets with one codec (the live links' decoder)."""

    def __init__(self, data: bytes | mmap.mmap) -> None:
        self.data = data
        self.n = len(data)
        self.codec = new_codec(255, 0)
        self._next_good: tuple[int, int | None] = (self.n + 1, None)

    def record(self, p: int) -> tuple[int, int, Any, int]:
        """``(kind, usec, message, end)`` of the record starting at ``p``."""
        data, n = self.data, self.n
        q = p + STAMP_SIZE
        if q >= n:
            return _SHORT, 0, None, n
        if data[q] not in (MAGIC_V1, MAGIC_V2):
            return _BAD, 0, None, p + 1
        length = frame_length(data, q)
        if length is None or q + length > n:
            return _SHORT, 0, None, n
        (usec,) = _STAMP.unpack_from(data, p)
        frame = data[q:q + length]
        msg = self._decode(frame)
        if msg is None:
            return _BAD, usec, None, p + 1
        if msg.get_type().startswith("UNKNOWN_"):
            return _UNKNOWN, usec, msg, q + length
        return _GOOD, usec, msg, q + length

    def _decode(self, frame: bytes) -> Any:
        try:
            msgs = self.codec.parse_buffer(frame) or []
        except Exception:  # pymavlink raises on some malformed input even when robust
            msgs = []
        if self.codec.buf_len():  # never carry half a frame into the next record
            self.codec = new_codec(255, 0)
        if len(msgs) != 1 or msgs[0].get_type() == "BAD_DATA":
            return None
        return msgs[0]

    def next_good(self, start: int) -> int | None:
        """First offset ``>= start`` where a good record begins, or None (the last answer is
        remembered, so scanning a file forward stays linear)."""
        last_start, last = self._next_good
        if last_start <= start and (last is None or start <= last):
            return last
        found = None
        for q in _magic_positions(self.data, start + STAMP_SIZE):
            if self.record(q - STAMP_SIZE)[0] == _GOOD:
                found = q - STAMP_SIZE
                break
        self._next_good = (start, found)
        return found

    def first_short(self, start: int) -> int | None:
        """First offset ``>= start`` that starts a record cut by the end of the buffer: a
        magic byte whose frame would end beyond it, else the last ``STAMP_SIZE`` bytes (a cut
        timestamp); None if ``start`` is the end."""
        data, n = self.data, self.n
        if start >= n:
            return None
        for q in _magic_positions(data, start + STAMP_SIZE):
            length = frame_length(data, q)
            if length is None or q + length > n:
                return q - STAMP_SIZE
        return max(start, n - STAMP_SIZE)


def _magic_positions(data: bytes | mmap.mmap, start: int) -> Iterator[int]:
    """Offsets ``>= start`` of every 0xFD or 0xFE byte, in order."""
    n = len(data)
    nxt = {m: data.find(bytes([m]), start) for m in (MAGIC_V1, MAGIC_V2)}
    while True:
        live = [v for v in nxt.values() if v >= 0]
        if not live:
            return
        q = min(live)
        yield q
        magic = data[q]
        nxt[magic] = data.find(bytes([magic]), q + 1) if q + 1 < n else -1


def _records(data: bytes | mmap.mmap, stats: TlogStats) -> Iterator[tuple[int, Any]]:
    """``(usec, message)`` of every good record, in file order, whatever the timestamps say."""
    scan = _Scanner(data)
    pos, n = 0, scan.n
    while pos < n:
        kind, usec, msg, end = scan.record(pos)
        if kind == _GOOD:
            yield usec, msg
            pos = end
            continue
        q = scan.next_good(pos + 1)
        if kind == _UNKNOWN and (q is None or q == end):
            # An unknown message id has no CRC to check: believe its frame only if it hides
            # no good record (the next one starts where it ends, or there is none).
            stats.unknown += 1
            pos = end
            continue
        if q is not None:
            stats.bad_frames += 1
            stats.bad_bytes += q - pos
            pos = q
            continue
        # No good record after pos: the rest is garbage, maybe ending in a cut record.
        cut = pos if kind == _SHORT else scan.first_short(pos + 1)
        if cut is None:
            cut = n
        if cut > pos:
            stats.bad_frames += 1
            stats.bad_bytes += cut - pos
        if cut < n:
            stats.truncated = True
            stats.truncated_bytes = n - cut
        return


def decode_tlog(data: bytes | bytearray | mmap.mmap, stats: TlogStats | None = None) -> Iterator[tuple[float, Any]]:
    """Yield ``(t, message)`` for every good record of .tlog bytes (``t`` in seconds since the
    epoch, also set as ``message._timestamp`` as pymavlink does); see the module docstring for
    what is skipped. ``stats`` (optional) is filled in as the iteration goes."""
    stats = stats if stats is not None else TlogStats()
    window = CLOCK_WINDOW * 1e6
    ref: int | None = None  # last believed timestamp (usec)
    pending: tuple[int, Any] | None = None  # a record whose timestamp awaits a second opinion

    def emit(usec: int, msg: Any) -> tuple[float, Any]:
        t = usec * 1e-6
        msg._timestamp = t
        stats.messages += 1
        return t, msg

    def reject(record: tuple[int, Any]) -> None:
        stats.bad_frames += 1
        stats.bad_bytes += STAMP_SIZE + len(record[1].get_msgbuf())

    for usec, msg in _records(data, stats):
        if ref is not None and abs(usec - ref) <= window:
            if pending is not None:
                reject(pending)
                pending = None
            ref = usec
            yield emit(usec, msg)
        elif pending is not None and abs(usec - pending[0]) <= window:
            yield emit(*pending)
            pending = None
            ref = usec
            yield emit(usec, msg)
        else:
            if pending is not None:
                reject(pending)
            pending = (usec, msg)
    if pending is not None:
        if ref is None:  # the only record: nothing to disagree with
            yield emit(*pending)
        else:
            reject(pending)


def read_tlog(path: str | os.PathLike[str], stats: TlogStats | None = None) -> Iterator[tuple[float, Any]]:
    """Yield ``(t, message)`` for every good record of the .tlog at ``path`` (see
    :func:`decode_tlog`). OSError if the file cannot be read."""
    with open(path, "rb") as fh:
        size = os.fstat(fh.fileno()).st_size
        if size == 0:
            return
        with mmap.mmap(fh.fileno(), 0, access=mmap.ACCESS_READ) as data:
            yield from decode_tlog(data, stats)
