"""The .tlog format: each raw MAVLink frame preceded by its receive/send time as 8 bytes of
big-endian microseconds since the Unix epoch (what MAVProxy and QGroundControl write, and what
pymavlink's ``mavlogdump.py`` reads).

:class:`TlogWriter` writes and flushes every frame as it happens, so a killed process loses at
most what the OS had not yet written. :func:`read_tlog` feeds a file back through the same
decoder as a live link (:func:`mavlink_bridge.dialect.new_codec`) and stops cleanly at a
truncated last record.
"""

from __future__ import annotations

import os
import struct
from dataclasses import dataclass
from pathlib import Path
from typing import Any, BinaryIO, Iterator

from .dialect import new_codec

_STAMP = struct.Struct(">Q")


class TlogWriter:
    """Append frames to a .tlog; every write is flushed to the OS at once."""

    def __init__(self, path: str | os.PathLike[str]) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._fh: BinaryIO | None = self.path.open("ab")
        self.frames = 0

    def write(self, frame: bytes, t: float) -> None:
        """One frame received or sent at ``t`` (seconds since the epoch)."""
        if self._fh is None:
            return
        self._fh.write(_STAMP.pack(int(round(t * 1e6))) + bytes(frame))
        self._fh.flush()
        self.frames += 1

    def close(self) -> None:
        if self._fh is not None:
            self._fh.close()
            self._fh = None

    def __enter__(self) -> "TlogWriter":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()


@dataclass
class TlogStats:
    """What :func:`read_tlog` met: frames decoded, bytes it could not decode, a cut at the end."""

    messages: int = 0
    bad_frames: int = 0
    truncated: bool = False


def read_tlog(path: str | os.PathLike[str], stats: TlogStats | None = None) -> Iterator[tuple[float, Any]]:
    """Yield ``(t, message)`` for every MAVLink frame of a .tlog, ``t`` in seconds since the
    epoch, each message decoded by the live links' codec (``msg.get_srcSystem()`` etc.).

    A record cut short at the end of the file (a killed writer) ends the iteration; undecodable
    frames are counted in ``stats.bad_frames`` and skipped.
    """
    stats = stats if stats is not None else TlogStats()
    codec = new_codec(255, 0)
    data = Path(path).read_bytes()
    pos, n = 0, len(data)
    while pos < n:
        if pos + _STAMP.size > n:
            stats.truncated = True
            return
        (usec,) = _STAMP.unpack_from(data, pos)
        pos += _STAMP.size
        # A MAVLink frame's length follows from its header: v2 (0xFD) and v1 (0xFE).
        if pos >= n:
            stats.truncated = True
            return
        magic = data[pos]
        if magic == 0xFD and pos + 10 <= n:
            length = 12 + data[pos + 1] + (13 if data[pos + 2] & 0x01 else 0)
        elif magic == 0xFE and pos + 6 <= n:
            length = 8 + data[pos + 1]
        else:
            if magic not in (0xFD, 0xFE):
                stats.bad_frames += 1
                # Resynchronise: look for the next plausible frame start.
                pos = _resync(data, pos)
                continue
            stats.truncated = True
            return
        if pos + length > n:
            stats.truncated = True
            return
        frame = data[pos:pos + length]
        pos += length
        msgs = codec.parse_buffer(frame) or []
        for m in msgs:
            if m.get_type() == "BAD_DATA":
                stats.bad_frames += 1
                continue
            stats.messages += 1
            m._timestamp = usec * 1e-6
            yield usec * 1e-6, m


def _resync(data: bytes, pos: int) -> int:
    """Index of the next byte after ``pos`` that starts a frame behind a timestamp, or the end."""
    for q in range(pos + 1, len(data)):
        if data[q] in (0xFD, 0xFE) and q >= _STAMP.size:
            return q - _STAMP.size
    return len(data)
