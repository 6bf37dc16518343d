"""A lossy link: a UDP relay between a ground station and its vehicles that drops, delays,
duplicates and reorders datagrams, each direction with its own settings, from a seed.

::

    vehicles ──> relay.address ──(down: vehicles → station)──> ground station
    vehicles <── relay.address <──(up: station → vehicles)──── ground station

Vehicles send to the relay's address as they would to the ground station. For every vehicle
address the relay opens a socket of its own towards the station, so the station sees each
vehicle at an address of its own (and routes by it, as :class:`~mavlink_bridge.link.Link`
does); what the station sends to that socket goes back to that vehicle. The bytes of a
datagram are never changed, nor parsed: the relay knows nothing of MAVLink.

What happens to each datagram (:class:`Impairment`, per direction):

* **loss**: dropped with this probability;
* **delay**, **jitter**: otherwise it leaves ``delay + U(0, jitter)`` seconds after it came;
* **duplicate**: with this probability a second copy leaves too, with a delay of its own;
* **reorder**: with this probability it is held back until the next datagram of its direction
  has left, and leaves right after it (at most :data:`REORDER_HOLD` seconds late).

Jitter reorders too, whenever datagrams come closer together than the jitter. Every decision
is drawn from a generator seeded by ``(seed, direction)``, the same number of draws per
datagram, so the same datagrams in the same order meet the same fate. Times are in the run's
seconds: ``time_scale`` K (the simulators' speed-up) makes 100 ms of delay 100/K ms of wall time.
:attr:`Relay.stats` counts what was done. Only loopback addresses (127.x.x.x) are accepted.

``python -m mavlink_bridge.relay --gcs 127.0.0.1:14550 --loss 0.2 --jitter 0.1`` runs one
(prints ``relay 127.0.0.1:PORT -> 127.0.0.1:14550`` and ``ready``; on SIGTERM or SIGINT it
writes ``--stats FILE`` and exits 0).
"""

from __future__ import annotations

import argparse
import heapq
import ipaddress
import json
import math
import select
import signal
import socket
import sys
import threading
import time
from dataclasses import asdict, dataclass, field, fields, replace
from pathlib import Path
from typing import Any, Callable

import numpy as np

from .tlog import TlogWriter

Address = tuple[str, int]
DIRECTIONS = ("up", "down")
"""``up``: ground station → vehicles; ``down``: vehicles → ground station."""
REORDER_HOLD = 1.0
"""Run seconds a datagram held back for reordering waits at most for the next one."""
BUFFER_BYTES = 4 << 20


@dataclass(frozen=True)
class Impairment:
    """What one direction does to its datagrams (probabilities in [0, 1], seconds >= 0)."""

    loss: float = 0.0
    delay: float = 0.0
    jitter: float = 0.0
    duplicate: float = 0.0
    reorder: float = 0.0

    def __post_init__(self) -> None:
        for name in ("loss", "duplicate", "reorder"):
            p = getattr(self, name)
            if not (isinstance(p, (int, float)) and 0.0 <= p <= 1.0):
                raise ValueError(f"{name} must be a probability in [0, 1], got {p!r}")
        for name in ("delay", "jitter"):
            s = getattr(self, name)
            if not (isinstance(s, (int, float)) and math.isfinite(s) and s >= 0.0):
                raise ValueError(f"{name} must be a non-negative number of seconds, got {s!r}")

    @property
    def clean(self) -> bool:
        return self == Impairment()

    def describe(self) -> str:
        parts = [f"{100 * self.loss:g} % loss"] if self.loss else []
        if self.delay or self.jitter:
            parts.append(f"{1e3 * self.delay:g}+U(0, {1e3 * self.jitter:g}) ms")
        if self.duplicate:
            parts.append(f"{100 * self.duplicate:g} % duplicated")
        if self.reorder:
            parts.append(f"{100 * self.reorder:g} % reordered")
        return ", ".join(parts) or "clean"


def parse_impairment(text: str, base: Impairment | None = None) -> Impairment:
    """``"loss=0.2,jitter=0.1"`` (keys of :class:`Impairment`) on top of ``base``; ValueError
    names what is wrong."""
    out = base or Impairment()
    names = [f.name for f in fields(Impairment)]
    for item in filter(None, (p.strip() for p in str(text).split(","))):
        key, sep, value = item.partition("=")
        key = key.strip()
        if not sep or key not in names:
            raise ValueError(f"link setting {item!r}: expected KEY=VALUE with KEY one of {', '.join(names)}")
        try:
            number = float(value)
        except ValueError:
            raise ValueError(f"link setting {item!r}: {value.strip()!r} is not a number") from None
        out = replace(out, **{key: number})
    return out


@dataclass
class DirectionStats:
    """What one direction did (delays in run seconds, measured from arrival to departure)."""

    received: int = 0
    dropped: int = 0
    delivered: int = 0
    """Datagrams sent on, copies included."""
    duplicated: int = 0
    reordered: int = 0
    """Held back and sent right after a later datagram."""
    out_of_order: int = 0
    """First copies that left after a datagram which came later (by reordering or jitter)."""
    pending: int = 0
    """Still queued when the relay stopped."""
    send_errors: int = 0
    bytes_in: int = 0
    bytes_out: int = 0
    delay_min: float | None = None
    delay_max: float | None = None
    delay_sum: float = 0.0

    @property
    def loss_rate(self) -> float:
        return self.dropped / self.received if self.received else 0.0

    @property
    def delay_mean(self) -> float | None:
        return self.delay_sum / self.delivered if self.delivered else None

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d.pop("delay_sum")
        d.update(loss_rate=self.loss_rate, delay_mean=self.delay_mean)
        return d


@dataclass
class _Direction:
    settings: Impairment
    rng: np.random.Generator
    stats: DirectionStats = field(default_factory=DirectionStats)
    arrivals: int = 0
    latest_delivered: int = -1
    held: list[Any] | None = None
    """[index, data, sock, dest, arrived, own_due] of a datagram held back for reordering."""


def _loopback(address: Address, what: str) -> Address:
    host, port = str(address[0]), int(address[1])
    try:
        ok = ipaddress.ip_address(host).is_loopback and ipaddress.ip_address(host).version == 4
    except ValueError:
        ok = False
    if not ok:
        raise ValueError(f"{what} {host}:{port}: the relay works on loopback (127.x.x.x) only")
    if not 0 <= port <= 65535:
        raise ValueError(f"{what} {host}:{port}: port out of range")
    return host, port


def _udp_socket(bind: Address) -> socket.socket:
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    for opt in (socket.SO_RCVBUF, socket.SO_SNDBUF):
        try:
            sock.setsockopt(socket.SOL_SOCKET, opt, BUFFER_BYTES)
        except OSError:
            pass
    sock.bind(bind)
    sock.setblocking(False)
    return sock


class Relay:
    """The fault injector between ``gcs`` (the ground station's UDP address) and vehicles that
    send to :attr:`address`; runs on its own thread between :meth:`start` and :meth:`stop`.

    ``tlog``: every datagram as the relay received it, before any fault (what the vehicles and
    the station really said), stamped by ``clock``."""

    def __init__(self, gcs: Address, *, listen: Address = ("127.0.0.1", 0), up: Impairment | None = None,
                 down: Impairment | None = None, seed: int = 0, time_scale: float = 1.0,
                 tlog: TlogWriter | None = None, clock: Callable[[], float] | None = None) -> None:
        if not (math.isfinite(time_scale) and time_scale > 0):
            raise ValueError(f"time_scale must be a positive number, got {time_scale!r}")
        self.gcs = _loopback(gcs, "ground station")
        self.seed = int(seed)
        self.time_scale = float(time_scale)
        self.directions = {
            name: _Direction(settings or Impairment(), np.random.default_rng([self.seed, k]))
            for k, (name, settings) in enumerate((("up", up), ("down", down)))
        }
        self.tlog = tlog
        self.clock = clock or time.time
        self._vehicle_sock = _udp_socket(_loopback(listen, "listen address"))
        self._address: Address = self._vehicle_sock.getsockname()[:2]
        self._to_vehicle: dict[socket.socket, Address] = {}
        self._to_station: dict[Address, socket.socket] = {}
        self._queue: list[tuple[float, int, str, Any]] = []
        self._counter = 0
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._wake_r, self._wake_w = socket.socketpair()
        self._wake_r.setblocking(False)

    # ------------------------------------------------------------------ public
    @property
    def address(self) -> Address:
        """Where the vehicles send (the relay's vehicle-side socket)."""
        return self._address

    @property
    def vehicles(self) -> list[Address]:
        """Vehicle addresses heard, in the order they were first heard."""
        with self._lock:
            return list(self._to_station)

    def station_side(self, vehicle: Address) -> Address | None:
        """The relay's address the station hears ``vehicle`` from."""
        with self._lock:
            sock = self._to_station.get(tuple(vehicle))
            return sock.getsockname()[:2] if sock is not None else None

    @property
    def stats(self) -> dict[str, Any]:
        """Settings and counts of both directions, as plain JSON data."""
        with self._lock:
            return {
                "seed": self.seed,
                "time_scale": self.time_scale,
                "address": list(self.address),
                "gcs": list(self.gcs),
                "vehicles": len(self._to_station),
                "settings": {n: asdict(d.settings) for n, d in self.directions.items()},
                **{n: d.stats.to_dict() for n, d in self.directions.items()},
            }

    def start(self) -> "Relay":
        if self._thread is None:
            self._thread = threading.Thread(target=self._run, name="lossy-relay", daemon=True)
            self._thread.start()
        return self

    def stop(self) -> None:
        """Stop the thread, count what is still queued, close every socket."""
        self._stop.set()
        try:
            self._wake_w.send(b"x")
        except OSError:
            pass
        if self._thread is not None:
            self._thread.join(5.0)
        with self._lock:
            for d in self.directions.values():
                d.stats.pending = sum(1 for _, _, kind, p in self._queue if kind == "send" and p[0] is d) + (
                    1 if d.held is not None else 0)
            socks = [self._vehicle_sock, *self._to_station.values(), self._wake_r, self._wake_w]
        for s in socks:
            try:
                s.close()
            except OSError:
                pass

    def __enter__(self) -> "Relay":
        return self.start()

    def __exit__(self, *exc: Any) -> None:
        self.stop()

    # ------------------------------------------------------------------ the loop
    def _run(self) -> None:
        while not self._stop.is_set():
            with self._lock:
                socks = [self._vehicle_sock, *self._to_vehicle, self._wake_r]
                due = self._queue[0][0] if self._queue else None
            timeout = 0.2 if due is None else min(0.2, max(0.0, due - time.monotonic()))
            try:
                ready, _, _ = select.select(socks, [], [], timeout)
            except (OSError, ValueError):  # a socket closed under us: stopping
                break
            for sock in ready:
                if sock is self._wake_r:
                    try:
                        self._wake_r.recv(64)
                    except OSError:
                        pass
                    continue
                self._drain(sock)
            self._send_due()

    def _drain(self, sock: socket.socket) -> None:
        while True:
            try:
                data, addr = sock.recvfrom(65536)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:  # ICMP port unreachable from the other end, or closing
                return
            arrived = time.monotonic()
            with self._lock:
                if sock is self._vehicle_sock:
                    out = self._to_station.get(addr)
                    if out is None:
                        out = _udp_socket(("127.0.0.1", 0))
                        self._to_station[addr] = out
                        self._to_vehicle[out] = addr
                    self._arrive("down", data, out, self.gcs, arrived)
                else:
                    self._arrive("up", data, self._vehicle_sock, self._to_vehicle[sock], arrived)

    def _arrive(self, name: str, data: bytes, sock: socket.socket, dest: Address, arrived: float) -> None:
        """One datagram came (lock held): decide its fate and queue what leaves."""
        d = self.directions[name]
        s, st = d.settings, d.stats
        if self.tlog is not None:
            try:
                self.tlog.write(data, self.clock())
            except ValueError:
                pass
        u_loss, u_dup, u_reorder, u_delay, u_copy = d.rng.random(5)  # always five draws
        index = d.arrivals
        d.arrivals += 1
        st.received += 1
        st.bytes_in += len(data)
        if u_loss < s.loss:
            st.dropped += 1
            return
        due = arrived + (s.delay + u_delay * s.jitter) / self.time_scale
        if u_dup < s.duplicate:
            st.duplicated += 1
            self._push(arrived + (s.delay + u_copy * s.jitter) / self.time_scale, "send",
                       (d, index, data, sock, dest, arrived, True))
        if d.held is None and u_reorder < s.reorder:
            d.held = [index, data, sock, dest, arrived, due]
            self._push(arrived + REORDER_HOLD / self.time_scale, "release", (d, index))
            return
        self._push(due, "send", (d, index, data, sock, dest, arrived, False))
        if d.held is not None:  # the held one leaves right after this one
            h, d.held = d.held, None
            st.reordered += 1
            self._push(max(h[5], due) + 1e-6, "send", (d, h[0], h[1], h[2], h[3], h[4], False))

    def _push(self, due: float, kind: str, payload: Any) -> None:
        self._counter += 1
        heapq.heappush(self._queue, (due, self._counter, kind, payload))

    def _send_due(self) -> None:
        while True:
            with self._lock:
                if not self._queue or self._queue[0][0] > time.monotonic():
                    return
                _, _, kind, payload = heapq.heappop(self._queue)
                if kind == "release":
                    d, index = payload
                    if d.held is not None and d.held[0] == index:  # no later datagram came in time
                        h, d.held = d.held, None
                        self._push(max(h[5], time.monotonic()), "send", (d, h[0], h[1], h[2], h[3], h[4], False))
                    continue
                d, index, data, sock, dest, arrived, copy = payload
                try:
                    sock.sendto(data, dest)
                except OSError:
                    d.stats.send_errors += 1
                    continue
                st = d.stats
                st.delivered += 1
                st.bytes_out += len(data)
                late = (time.monotonic() - arrived) * self.time_scale
                st.delay_sum += late
                st.delay_min = late if st.delay_min is None else min(st.delay_min, late)
                st.delay_max = late if st.delay_max is None else max(st.delay_max, late)
                if not copy:
                    if index < d.latest_delivered:
                        st.out_of_order += 1
                    d.latest_delivered = max(d.latest_delivered, index)


# ---------------------------------------------------------------------- command line
def _address(text: str, what: str) -> Address:
    host, sep, port = text.rpartition(":")
    if not sep or not host:
        raise ValueError(f"{what} must be HOST:PORT, got {text!r}")
    try:
        return _loopback((host, int(port)), what)
    except ValueError as exc:
        if not port.isdigit():
            raise ValueError(f"{what} port must be a number, got {port!r}") from None
        raise exc


def settings_from_options(both: Impairment, up: str | None, down: str | None) -> dict[str, Impairment]:
    """Both directions' settings: ``both`` with each direction's ``KEY=VALUE`` overrides."""
    return {"up": parse_impairment(up or "", both), "down": parse_impairment(down or "", both)}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m mavlink_bridge.relay", description=__doc__.split("\n\n")[0])
    parser.add_argument("--gcs", required=True, help="The ground station's HOST:PORT (loopback).")
    parser.add_argument("--listen", default="127.0.0.1:0", help="Where the vehicles send (port 0: any free port).")
    for name, help_text in (("loss", "probability a datagram is dropped"), ("delay", "seconds added to each"),
                            ("jitter", "up to this many more seconds, uniform"),
                            ("duplicate", "probability it is sent twice"),
                            ("reorder", "probability it swaps places with the next")):
        parser.add_argument(f"--{name}", type=float, default=0.0, help=f"Both directions: {help_text}.")
    parser.add_argument("--up", default=None, help="Station → vehicles overrides, e.g. loss=0.3,jitter=0.05.")
    parser.add_argument("--down", default=None, help="Vehicles → station overrides.")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--time-scale", type=float, default=1.0, help="Run seconds per wall second (the speed-up).")
    parser.add_argument("--stats", type=Path, default=None, help="Write the counts here (JSON) on exit.")
    parser.add_argument("--tlog", type=Path, default=None, help="Log every datagram received, before any fault.")
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:
        return int(exc.code or 0)
    try:
        both = Impairment(args.loss, args.delay, args.jitter, args.duplicate, args.reorder)
        settings = settings_from_options(both, args.up, args.down)
        gcs = _address(args.gcs, "--gcs")
        listen = _address(args.listen, "--listen")
        tlog = TlogWriter(args.tlog, append=False) if args.tlog else None
        wall0, mono0 = time.time(), time.monotonic()
        clock = lambda: wall0 + (time.monotonic() - mono0) * args.time_scale  # noqa: E731
        relay = Relay(gcs, listen=listen, up=settings["up"], down=settings["down"], seed=args.seed,
                      time_scale=args.time_scale, tlog=tlog, clock=clock)
    except (ValueError, OSError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    done = threading.Event()
    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, lambda *_: done.set())
    relay.start()
    host, port = relay.address
    print(f"relay {host}:{port} -> {gcs[0]}:{gcs[1]} up {settings['up'].describe()}; "
          f"down {settings['down'].describe()}; seed {args.seed}", flush=True)
    print("ready", flush=True)
    while not done.wait(0.5):
        pass
    relay.stop()
    if tlog is not None:
        tlog.close()
    if args.stats:
        args.stats.write_text(json.dumps(relay.stats, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
