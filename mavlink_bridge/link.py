"""A MAVLink 2 link over UDP (or TCP) that routes by system id.

URLs, as pymavlink and MAVProxy spell them:

* ``udpin:HOST:PORT``: bind there and answer whoever sends (a ground station's usual end;
  ArduPilot SITL ``--serial0 udpclient:HOST:PORT`` sends to it). Port 0 takes a free port,
  which :attr:`Link.url` then names. A port in use raises OSError (EADDRINUSE), the socket closed.
* ``udpout:HOST:PORT``: send to that address from an ephemeral port, and answer whoever else
  talks to us too (a vehicle's end, like SITL's udpclient).
* ``tcp:HOST:PORT``: connect as a client (SITL's default ``tcp:127.0.0.1:5760``).

Many vehicles may share one ground-station socket, each from its own address. A plain pymavlink
``udpin`` replies only to the last sender; :class:`Link` remembers the address every system id
was last heard from and sends each message to its target system's address (a message for
system 0, or for no system, goes to every known peer).

``forward="udpout:HOST:PORT"`` copies every datagram in and out to a watcher, so that
QGroundControl or MAVProxy can follow the same flight.

Every frame in and out can be written to a :class:`~mavlink_bridge.tlog.TlogWriter` as it
happens, stamped by the link's ``clock`` (wall time by default; a simulation that runs faster
than real time passes its own clock).

Hostile or broken input is counted in :attr:`Link.stats`, never raised, and never changes the
routing: ``bad`` (stretches of bytes that are no frame of the dialect: not MAVLink, a bad CRC, a
bad length), ``truncated`` (a UDP datagram that ends inside a frame; the partial frame is
dropped with the datagram, so it cannot swallow the next datagram's frames), ``unknown`` (well
framed messages of ids the dialect does not know; by id in :attr:`Link.unknown_ids`; they carry
no CRC this codec can check, so they neither count as heard nor route). Every good message is
counted by its sender in :attr:`Link.sources`, which is where systems that are not expected
show up. One :meth:`Link.recv` reads at most ``max_datagrams`` datagrams, so a flood cannot keep
the caller from its own schedule (the kernel drops what the socket's buffer cannot hold).
"""

from __future__ import annotations

import select
import socket
import time
from collections import Counter
from dataclasses import dataclass
from typing import Any, Callable, Iterable

from .dialect import GCS_COMPONENT_ID, GCS_SYSTEM_ID, MAV, new_codec
from .signing import SigningConfig
from .tlog import TlogWriter

Address = tuple[str, int]
KINDS = ("udpin", "udpout", "tcp")
MAX_DATAGRAMS = 256
"""Datagrams one :meth:`Link.recv` reads at most (about 5 ms of decoding)."""
RECEIVE_BUFFER = 4 * 1024 * 1024
"""Bytes of socket receive buffer asked for (the OS may cap it: net.core.rmem_max)."""


@dataclass(frozen=True)
class LinkURL:
    kind: str
    host: str
    port: int

    def __str__(self) -> str:
        return f"{self.kind}:{self.host}:{self.port}"


def parse_url(url: str) -> LinkURL:
    """``udpin:HOST:PORT``, ``udpout:HOST:PORT`` or ``tcp:HOST:PORT``; ValueError names what is wrong."""
    parts = str(url).split(":")
    if len(parts) != 3 or parts[0] not in KINDS:
        raise ValueError(f"link {url!r}: expected udpin:HOST:PORT, udpout:HOST:PORT or tcp:HOST:PORT")
    kind, host, port_text = parts
    try:
        port = int(port_text)
    except ValueError:
        raise ValueError(f"link {url!r}: port {port_text!r} is not a number") from None
    if not 0 <= port <= 65535 or (port == 0 and kind != "udpin"):
        raise ValueError(f"link {url!r}: port {port} is out of range")
    if not host:
        raise ValueError(f"link {url!r}: no host")
    return LinkURL(kind, host, port)


class Link:
    """One socket, one MAVLink 2 codec for ``(system, component)``, routing by system id."""

    def __init__(
        self,
        url: str | LinkURL,
        *,
        system: int = GCS_SYSTEM_ID,
        component: int = GCS_COMPONENT_ID,
        tlog: TlogWriter | None = None,
        clock: Callable[[], float] = time.time,
        forward: str | None = None,
        signing: SigningConfig | None = None,
    ) -> None:
        self.url = url if isinstance(url, LinkURL) else parse_url(url)
        self.codec = new_codec(system, component)
        if signing is not None:  # sign what is sent, refuse what is not signed (mavlink_bridge.signing)
            signing.apply(self.codec)
        self.tlog = tlog
        self.clock = clock
        self.peers: dict[int, Address] = {}
        """system id -> address it was last heard from."""
        self.stats: Counter[str] = Counter()
        self.sources: Counter[int] = Counter()
        """Good messages received, by sender's system id."""
        self.unknown_ids: Counter[int] = Counter()
        """Frames of message ids the dialect does not know, by id."""
        self.remote: Address | None = None
        if self.url.kind == "tcp":
            self.sock = socket.create_connection((self.url.host, self.url.port), timeout=5.0)
            self.sock.setblocking(False)
            self.remote = self.sock.getpeername()[:2]
        else:
            self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            try:
                if self.url.kind == "udpin":
                    self.sock.bind((self.url.host, self.url.port))  # EADDRINUSE: another ground station has it
                else:
                    self.sock.bind((self.url.host if self.url.host.startswith("127.") else "", 0))
                    self.remote = (self.url.host, self.url.port)
            except OSError:
                self.sock.close()  # the caller gets the error, not a socket left open
                raise
            if self.url.kind == "udpin" and self.url.port == 0:  # the port the OS gave: where to send
                self.url = LinkURL("udpin", self.url.host, self.sock.getsockname()[1])
            self.sock.setblocking(False)
            # A whole fleet's streams arrive here: the default buffer (~200 kB) holds only a few
            # hundred datagrams, which a planning pause of the ground station can overflow.
            self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, RECEIVE_BUFFER)
        self._extra: set[Address] = set()
        self._forward: tuple[socket.socket, Address] | None = None
        if forward:
            f = parse_url(forward)
            if f.kind != "udpout":
                raise ValueError(f"forward {forward!r}: only udpout:HOST:PORT can be a forwarding target")
            fsock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            fsock.setblocking(False)
            self._forward = (fsock, (f.host, f.port))

    # ----------------------------------------------------------------- properties
    @property
    def mav(self) -> Any:
        """The pymavlink codec: ``link.mav.heartbeat_encode(...)`` builds a message to :meth:`send`."""
        return self.codec

    @property
    def local_address(self) -> Address:
        return self.sock.getsockname()[:2]

    def fileno(self) -> int:
        return self.sock.fileno()

    # ----------------------------------------------------------------- receive
    def recv(self, timeout: float = 0.0, max_datagrams: int = MAX_DATAGRAMS) -> list[Any]:
        """The messages that arrive within ``timeout`` seconds (at least one poll), in order,
        from at most ``max_datagrams`` datagrams (the rest wait for the next call).

        Bad bytes are counted (``stats['bad']``), never raised; each good message records the
        address its system was heard from. Frames of unknown message ids are returned as
        pymavlink's ``UNKNOWN_<id>`` but neither route nor count in ``messages_in``.
        """
        out: list[Any] = []
        if timeout > 0:
            ready, _, _ = select.select([self.sock], [], [], timeout)
            if not ready:
                return out
        for _ in range(max(1, int(max_datagrams))):
            try:
                if self.url.kind == "tcp":
                    data, addr = self.sock.recv(65536), self.remote
                    if not data:
                        self.stats["closed"] += 1
                        break
                else:
                    data, addr = self.sock.recvfrom(65536)
            except (BlockingIOError, InterruptedError):
                break
            except ConnectionError:
                self.stats["refused"] += 1
                break
            self.stats["datagrams_in"] += 1
            self._copy(data)
            out.extend(self._decode(data, addr))
        return out

    def _decode(self, data: bytes, addr: Address) -> Iterable[Any]:
        try:
            msgs = self.codec.parse_buffer(data) or []
        except Exception:  # pymavlink raises on some malformed input even when robust
            self.stats["bad"] += 1
            self._drop_partial()
            return []
        if self.url.kind != "tcp" and self.codec.buf_len():
            self.stats["truncated"] += 1  # a datagram is whole: its cut frame never continues
            self._drop_partial()
        good = []
        now = self.clock()
        for m in msgs:
            if m.get_type() == "BAD_DATA":
                self.stats["bad"] += 1
                continue
            if m.get_msgId() == MAV.MAVLINK_MSG_ID_UNKNOWN:
                self.stats["unknown"] += 1
                self.unknown_ids[_frame_msgid(m.get_msgbuf())] += 1
                if self.tlog is not None:
                    self.tlog.write(m.get_msgbuf(), now)
                good.append(m)
                continue
            self.stats["messages_in"] += 1
            src = m.get_srcSystem()
            self.sources[src] += 1
            if self.url.kind != "tcp":
                if self.remote is None or addr != self.remote:
                    self._extra.add(addr)
                self.peers[src] = addr
            m._timestamp = now
            if self.tlog is not None:
                self.tlog.write(m.get_msgbuf(), now)
            good.append(m)
        return good

    def _drop_partial(self) -> None:
        """Forget the bytes of a frame the codec is still waiting for (pymavlink keeps them)."""
        codec = self.codec
        codec.buf, codec.buf_index = bytearray(), 0
        codec.expected_length = MAV.HEADER_LEN_V1 + 2

    # ----------------------------------------------------------------- send
    def send(self, msg: Any, target_system: int | None = None) -> int:
        """Encode ``msg`` (from ``link.mav.*_encode``) and send it where ``target_system`` was
        last heard from; system 0 or None: to every known peer (and the fixed remote, if any).
        Returns the number of datagrams sent (0 when the target has not been heard yet)."""
        buf = msg.pack(self.codec)
        self.codec.seq = (self.codec.seq + 1) % 256
        now = self.clock()
        if self.tlog is not None:
            self.tlog.write(buf, now)
        self.stats["messages_out"] += 1
        self._copy(buf)
        if self.url.kind == "tcp":
            return self._sendto(buf, None)
        if target_system:
            addr = self.peers.get(int(target_system)) or self.remote
            targets = [addr] if addr is not None else []
        else:
            targets = set(self.peers.values()) | self._extra | ({self.remote} if self.remote else set())
        sent = 0
        for addr in targets:
            sent += self._sendto(buf, addr)
        if not targets:
            self.stats["unroutable"] += 1
        return sent

    def send_raw(self, buf: bytes, addr: Address) -> None:
        """Bytes as they are to ``addr`` (a relay or a test; not logged)."""
        self._sendto(buf, addr)

    def _sendto(self, buf: bytes, addr: Address | None) -> int:
        try:
            if addr is None:
                self.sock.sendall(buf)
            else:
                self.sock.sendto(buf, addr)
        except (BlockingIOError, ConnectionError, OSError):
            self.stats["send_errors"] += 1
            return 0
        self.stats["datagrams_out"] += 1
        return 1

    def _copy(self, data: bytes) -> None:
        """Forward a copy of every datagram in and out to the watcher (QGroundControl, MAVProxy)."""
        if self._forward is not None:
            try:
                self._forward[0].sendto(data, self._forward[1])
            except OSError:
                self.stats["forward_errors"] += 1

    def close(self) -> None:
        for sock in (self.sock, self._forward[0] if self._forward else None):
            try:
                if sock is not None:
                    sock.close()
            except OSError:
                pass

    def __enter__(self) -> "Link":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()


def _frame_msgid(buf: bytes | bytearray) -> int:
    """Message id in a MAVLink 2 (0xFD) or 1 (0xFE) frame's header."""
    if len(buf) >= 10 and buf[0] == 0xFD:
        return buf[7] | buf[8] << 8 | buf[9] << 16
    return buf[5] if len(buf) >= 6 else -1


class LinkGroup:
    """Several links as one (a ground station with vehicles on different ports or TCP
    connections): :meth:`recv` merges them, :meth:`send` goes out on the link its target system
    was heard on (system 0 or None: on every link). Same interface as :class:`Link`."""

    def __init__(self, urls: list[str], **kwargs: Any) -> None:
        if not urls:
            raise ValueError("give at least one link URL")
        self.links: list[Link] = []
        try:
            for url in urls:
                self.links.append(Link(url, **kwargs))
        except BaseException:
            self.close()
            raise
        self.url = ", ".join(str(link.url) for link in self.links)
        self._route: dict[int, Link] = {}

    @property
    def mav(self) -> Any:
        return self.links[0].mav

    @property
    def stats(self) -> Counter[str]:
        total: Counter[str] = Counter()
        for link in self.links:
            total.update(link.stats)
        return total

    @property
    def sources(self) -> Counter[int]:
        total: Counter[int] = Counter()
        for link in self.links:
            total.update(link.sources)
        return total

    @property
    def unknown_ids(self) -> Counter[int]:
        total: Counter[int] = Counter()
        for link in self.links:
            total.update(link.unknown_ids)
        return total

    def recv(self, timeout: float = 0.0, max_datagrams: int = MAX_DATAGRAMS) -> list[Any]:
        if timeout > 0:
            select.select(self.links, [], [], timeout)
        out: list[Any] = []
        for link in self.links:
            for m in link.recv(0.0, max_datagrams):
                if m.get_msgId() != MAV.MAVLINK_MSG_ID_UNKNOWN:
                    self._route[m.get_srcSystem()] = link
                out.append(m)
        return out

    def send(self, msg: Any, target_system: int | None = None) -> int:
        link = self._route.get(int(target_system)) if target_system else None
        if link is not None:
            return link.send(msg, target_system)
        return sum(link.send(msg, target_system) for link in self.links)

    def close(self) -> None:
        for link in self.links:
            link.close()


def open_link(urls: str | list[str], **kwargs: Any) -> "Link | LinkGroup":
    """A :class:`Link` for one URL, a :class:`LinkGroup` for several."""
    if isinstance(urls, str):
        return Link(urls, **kwargs)
    return Link(urls[0], **kwargs) if len(urls) == 1 else LinkGroup(list(urls), **kwargs)
