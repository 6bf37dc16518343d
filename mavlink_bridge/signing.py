"""MAVLink 2 message signing: one shared secret for the ground station and the vehicles.

The secret is 32 bytes. It is read from a file (``--signing-key-file F``) or from the
environment variable :data:`SIGNING_KEY_ENV`, never from a command line, and holds either 64 hex
digits (the secret itself) or a passphrase, hashed as MAVProxy's ``signing setup PASSPHRASE`` /
``signing key PASSPHRASE`` hash it (``sha256(passphrase)``), so MAVProxy and these programs
agree on the key. A key file must be readable by its owner only (``chmod 600``), as ssh demands
of a private key. :class:`SigningConfig` never shows the secret in its ``repr``, and no error
message here quotes it.

:meth:`SigningConfig.apply` turns a link's pymavlink codec into a signing one: every frame it
sends is signed (link id, a 48-bit timestamp in 10 µs since 2015-01-01, the first 6 bytes of
``sha256(secret + frame)``), and what it receives is checked as ArduPilot's
``mavlink_signature_check`` checks it:

* the signature first: a frame whose signature does not match is refused (``bad_signature``)
  and changes nothing. pymavlink 2.4 records a frame's timestamp *before* it checks the
  signature, so one forged frame with a huge timestamp would make every later genuine frame of
  that stream look like a replay; this module checks in ArduPilot's order;
* then the timestamp, per stream (link id, system id, component id): a frame no newer than the
  last one of its stream is a replay (``replay``); the first frame of a new stream is refused if
  it is more than a minute older than our own timestamp (``stale``);
* unsigned frames (and MAVLink 1 frames, which cannot be signed) are refused (``unsigned``)
  except those ArduPilot lets through unsigned on every link but its first (USB) one,
  ``accept_unsigned_callback`` in GCS_Signing.cpp: RADIO_STATUS and RADIO, which a telemetry
  radio injects and cannot sign (``unsigned_allowed``). HEARTBEAT is *not* among them;
* frames of message ids the dialect does not know are checked too (pymavlink hands them out
  before any signature check).

With ``require=False`` a link signs what it sends and checks signed frames, but accepts
unsigned ones (MAVProxy's ``signing allow_unsigned`` / ArduPilot's USB port).

Our own timestamp is the larger of the wall clock and the newest accepted timestamp, plus one
per frame sent (ArduPilot raises its timestamp from GPS time the same way), so it never goes
backwards. A restarted receiver has forgotten its streams: it would accept a recorded frame
that is less than a minute old (ArduPilot stores its timestamp every 30 s against this; here a
vehicle's memory lasts as long as its process).

:func:`signing_counts` gives a codec's refusals by reason; :func:`disable` turns signing off.
"""

from __future__ import annotations

import hashlib
import hmac
import os
import re
import stat
import struct
import time
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

from .dialect import MAV

SIGNING_KEY_ENV = "FORMATION_SIGNING_KEY"
"""Environment variable holding the passphrase or the 64-hex-digit secret."""
EPOCH_2015 = 1420070400
"""Unix time of 2015-01-01, the signing timestamp's origin."""
NEW_STREAM_WINDOW = 6000 * 1000
"""A new stream's first timestamp may lag ours by one minute (10 µs units), as in MAVLink's C library."""
ACCEPT_UNSIGNED = (MAV.MAVLINK_MSG_ID_RADIO_STATUS, MAV.MAVLINK_MSG_ID_RADIO)
"""Message ids ArduPilot accepts unsigned on a signed link (GCS_Signing.cpp accept_list)."""
MAX_KEY_FILE_BYTES = 4096
_HEX_KEY = re.compile(r"[0-9a-fA-F]{64}")


def signing_timestamp(unix_time: float | None = None) -> int:
    """``unix_time`` (default now) as a signing timestamp: 10 µs units since 2015-01-01."""
    t = time.time() if unix_time is None else unix_time
    return max(0, int((t - EPOCH_2015) * 100_000))


def secret_from_text(text: str) -> bytes:
    """The 32-byte secret a key text stands for: 64 hex digits are the secret itself; anything
    else is a passphrase, hashed as MAVProxy hashes it (sha256 of its UTF-8 bytes)."""
    text = text.strip()
    if not text:
        raise ValueError("the signing key is empty")
    if _HEX_KEY.fullmatch(text):
        return bytes.fromhex(text)
    return hashlib.sha256(text.encode("utf-8")).digest()


def read_key_file(path: str | os.PathLike[str]) -> bytes:
    """The secret in a key file, which only its owner may read or write (ValueError otherwise)."""
    p = Path(path)
    try:
        with open(p, "rb") as fh:
            info = os.fstat(fh.fileno())
            if stat.S_ISREG(info.st_mode) and info.st_mode & 0o077:
                raise ValueError(f"signing key file {p} can be read or written by other users "
                                 f"(mode {stat.S_IMODE(info.st_mode):o}); chmod 600 {p}")
            raw = fh.read(MAX_KEY_FILE_BYTES + 1)
    except OSError as exc:
        raise ValueError(f"cannot read signing key file {p}: {exc.strerror or exc}") from None
    if len(raw) > MAX_KEY_FILE_BYTES:
        raise ValueError(f"signing key file {p} is longer than {MAX_KEY_FILE_BYTES} bytes; "
                         "it should hold one passphrase or 64 hex digits")
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError:
        raise ValueError(f"signing key file {p} is not UTF-8 text") from None
    if not text.strip():
        raise ValueError(f"signing key file {p} is empty")
    return secret_from_text(text)


def load_secret(key_file: str | os.PathLike[str] | None = None,
                environ: Mapping[str, str] | None = None) -> bytes | None:
    """The shared secret from ``key_file`` if given, else from :data:`SIGNING_KEY_ENV`; None
    when neither is set. ValueError (never quoting the key) when the one given is unusable."""
    if key_file is not None:
        return read_key_file(key_file)
    env = os.environ if environ is None else environ
    text = env.get(SIGNING_KEY_ENV)
    if text is None:
        return None
    if not text.strip():
        raise ValueError(f"{SIGNING_KEY_ENV} is set but empty")
    return secret_from_text(text)


@dataclass(frozen=True, repr=False)
class SigningConfig:
    """How a link signs: the shared ``secret``, whether unsigned input is refused (``require``)
    and the ``link_id`` stamped on what it sends (0..255)."""

    secret: bytes = field(repr=False)
    require: bool = True
    link_id: int = 0

    def __post_init__(self) -> None:
        if not isinstance(self.secret, (bytes, bytearray)) or len(self.secret) != 32:
            raise ValueError("a MAVLink signing secret is 32 bytes")
        if not 0 <= int(self.link_id) <= 255:
            raise ValueError(f"signing link id must be 0..255, got {self.link_id}")

    def __repr__(self) -> str:
        return f"SigningConfig(secret=<hidden>, require={self.require}, link_id={self.link_id})"

    def secret_hex(self) -> str:
        """The secret as 64 hex digits, to hand to a child process through a pipe or a private file."""
        return bytes(self.secret).hex()

    def apply(self, codec: Any, timestamp: int = 0) -> None:
        """Make ``codec`` (from :func:`mavlink_bridge.dialect.new_codec`) sign what it sends and
        check what it receives, its timestamp starting at ``timestamp`` or now, whichever is later."""
        if not isinstance(codec, MAV.MAVLink):
            raise TypeError("apply() needs a pymavlink MAVLink codec")
        codec.__class__ = _SigningCodec
        state = _SigningState()
        state.secret_key = bytes(self.secret)
        state.link_id = int(self.link_id)
        state.sign_outgoing = True
        state.timestamp = max(int(timestamp), signing_timestamp())
        state.require = bool(self.require)
        state.allow_unsigned_callback = _allow_unsigned
        state.counts = _counts(codec)  # kept across a change of key
        codec.signing = state


def disable(codec: Any) -> None:
    """Stop signing on ``codec``: it sends unsigned frames and accepts any (SETUP_SIGNING with an
    all-zero key and timestamp does this on ArduPilot)."""
    codec.__class__ = MAV.MAVLink
    codec.signing = MAV.MAVLinkSigning()


def signing_counts(codec: Any) -> Counter[str]:
    """Frames a codec refused or let through unsigned while it signed, by reason
    (``bad_signature``, ``replay``, ``stale``, ``unsigned``, ``unsigned_allowed``), and ``good``
    ones; empty for a codec that never signed."""
    return Counter(getattr(codec, "_signing_counts", None) or {})


def _counts(codec: Any) -> Counter[str]:
    counts = getattr(codec, "_signing_counts", None)
    if counts is None:
        counts = codec._signing_counts = Counter()
    return counts


class _SigningState(MAV.MAVLinkSigning):
    """pymavlink's signing state with a timestamp that never lags the wall clock, refusal
    counts by reason and the ``require`` switch."""

    def __init__(self) -> None:
        self._timestamp = 0
        super().__init__()
        self.counts: Counter[str] = Counter()
        self.require = True
        self.frame_signed = False

    @property
    def timestamp(self) -> int:  # read by pymavlink's sign_packet, which then adds one
        return max(self._timestamp, signing_timestamp())

    @timestamp.setter
    def timestamp(self, value: int) -> None:
        self._timestamp = int(value)


def _allow_unsigned(codec: Any, msg_id: int) -> bool:
    """pymavlink asks this of an unsigned frame, and of a signed one that failed the check."""
    state: _SigningState = codec.signing
    if state.frame_signed:
        return False  # refused for its signature or timestamp, counted by check_signature
    if not state.require or msg_id in ACCEPT_UNSIGNED:
        state.counts["unsigned_allowed"] += 1
        return True
    state.counts["unsigned"] += 1
    return False


class _SigningCodec(MAV.MAVLink):
    """A codec whose signature check runs in ArduPilot's order and covers unknown message ids."""

    def check_signature(self, msgbuf: bytearray, srcSystem: int, srcComponent: int) -> bool:  # noqa: N803
        state: _SigningState = self.signing
        expected = hashlib.sha256(state.secret_key + bytes(msgbuf[:-6])).digest()[:6]
        if not hmac.compare_digest(expected, bytes(msgbuf[-6:])):
            state.counts["bad_signature"] += 1
            return False
        link_id = msgbuf[-13]
        low, high = struct.unpack("<IH", bytes(msgbuf[-12:-6]))
        stamp = low | (high << 32)
        key = (link_id, srcSystem, srcComponent)
        last = state.stream_timestamps.get(key)
        if last is not None:
            if stamp <= last:
                state.counts["replay"] += 1
                return False
        elif stamp + NEW_STREAM_WINDOW < state.timestamp:
            state.counts["stale"] += 1
            return False
        state.stream_timestamps[key] = stamp
        if stamp > state._timestamp:
            state.timestamp = stamp
        state.counts["good"] += 1
        return True

    def decode(self, msgbuf: bytearray) -> Any:
        state: _SigningState = self.signing
        state.frame_signed = len(msgbuf) > 2 and msgbuf[0] == MAV.PROTOCOL_MARKER_V2 and bool(
            msgbuf[2] & MAV.MAVLINK_IFLAG_SIGNED)
        msg = super().decode(msgbuf)
        if msg.get_msgId() == MAV.MAVLINK_MSG_ID_UNKNOWN:
            self._check_unknown(msgbuf)
        return msg

    def _check_unknown(self, msgbuf: bytearray) -> None:
        """pymavlink returns frames of unknown ids before checking signatures: check them here."""
        state: _SigningState = self.signing
        if state.frame_signed:
            if len(msgbuf) < 10 + 2 + MAV.MAVLINK_SIGNATURE_BLOCK_LEN:
                raise MAV.MAVError("Invalid signature")
            ok = self.check_signature(msgbuf, msgbuf[5], msgbuf[6])
        else:
            msg_id = msgbuf[7] | msgbuf[8] << 8 | msgbuf[9] << 16 if msgbuf[0] == MAV.PROTOCOL_MARKER_V2 \
                else msgbuf[5]
            ok = _allow_unsigned(self, msg_id)
        if not ok:
            raise MAV.MAVError("Invalid signature")
