"""A minimal ground station for poking simulated (or real) vehicles: tests and debugging.

It listens on a UDP port (``udpin``, as MAVProxy does), remembers every message with the
wall time it arrived and, when given a :class:`~vehicle_sim.fleet.SimulatedFleet`, the fleet's
simulated time too, heartbeats as system 255 to the vehicles it is told to, and sends commands
waiting for their COMMAND_ACK.
"""

from __future__ import annotations

import socket
import time
from dataclasses import dataclass
from typing import Any, Callable

from mavlink_bridge.dialect import MAV
from mavlink_bridge.link import Link


@dataclass
class Received:
    wall: float
    sim: float | None
    msg: Any


class Probe:
    """A ground station on ``127.0.0.1:port`` (0: any free port) that records what it hears;
    ``signing`` (a :class:`~mavlink_bridge.signing.SigningConfig`) signs what it sends, ``tlog``
    (a :class:`~mavlink_bridge.tlog.TlogWriter`) records every frame."""

    def __init__(self, port: int = 0, fleet: Any = None, signing: Any = None, tlog: Any = None) -> None:
        self.link = Link(f"udpin:127.0.0.1:{port}", signing=signing, tlog=tlog)
        try:  # a fleet at a high speed-up sends thousands of datagrams a second: room for bursts
            self.link.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 << 20)
        except OSError:
            pass
        self.fleet = fleet
        self.log: list[Received] = []
        self.heartbeat_to: set[int] = set()
        """System ids this probe heartbeats (at 1 Hz of wall time, and of simulated time with a fleet)."""
        self._hb_sent = -1e9
        self.last_heartbeat_sent: dict[int, float] = {}
        """System id -> clock time (simulated with a fleet) this probe last heartbeated it."""

    @property
    def port(self) -> int:
        return self.link.local_address[1]

    def close(self) -> None:
        self.link.close()

    def __enter__(self) -> "Probe":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    def _clock(self) -> float:
        return self.fleet.sim_time() if self.fleet is not None else time.monotonic()

    # ------------------------------------------------------------------ receiving
    def pump(self, seconds: float = 0.0) -> None:
        """Receive for ``seconds`` of wall time (at least one pass), heartbeating as configured."""
        end = time.monotonic() + seconds
        while True:
            now = self._clock()
            if self.heartbeat_to and now - self._hb_sent >= 1.0:
                self._hb_sent = now
                for sysid in self.heartbeat_to:
                    self.send(self.link.mav.heartbeat_encode(MAV.MAV_TYPE_GCS, MAV.MAV_AUTOPILOT_INVALID, 0, 0, 0), sysid)
                    self.last_heartbeat_sent[sysid] = self._clock()
            left = end - time.monotonic()
            for m in self.link.recv(min(max(left, 0.0), 0.01) if left > 0 else 0.0):
                sim = self.fleet.sim_time() if self.fleet is not None else None
                self.log.append(Received(time.monotonic(), sim, m))
            if time.monotonic() >= end:
                return

    def run_until(self, sim_time: float, timeout: float = 60.0) -> bool:
        """Pump until the fleet's simulated time reaches ``sim_time`` (needs a fleet)."""
        end = time.monotonic() + timeout
        while self.fleet.sim_time() < sim_time:
            if time.monotonic() > end or not self.fleet.running:
                return False
            self.pump(0.005)
        self.pump(0.0)
        return True

    def run_for(self, sim_seconds: float, timeout: float = 60.0) -> bool:
        """Pump for ``sim_seconds`` of the fleet's simulated time."""
        return self.run_until(self.fleet.sim_time() + sim_seconds, timeout)

    def wait_for(self, predicate: Callable[[Received], bool], timeout: float = 10.0, since: int = 0) -> Received | None:
        """The first logged message (from index ``since``) matching ``predicate``, pumping up to ``timeout`` wall seconds."""
        end = time.monotonic() + timeout
        k = since
        while True:
            while k < len(self.log):
                if predicate(self.log[k]):
                    return self.log[k]
                k += 1
            if time.monotonic() >= end:
                return None
            self.pump(0.01)

    def wait_msg(self, sysid: int, kind: str, timeout: float = 10.0, since: int = 0,
                 where: Callable[[Any], bool] = lambda m: True) -> Any:
        """The first message of type ``kind`` from ``sysid`` (and ``where``), or None."""
        r = self.wait_for(lambda r: r.msg.get_srcSystem() == sysid and r.msg.get_type() == kind and where(r.msg),
                          timeout, since)
        return None if r is None else r.msg

    def messages(self, sysid: int, kind: str, since: int = 0) -> list[Received]:
        return [r for r in self.log[since:] if r.msg.get_srcSystem() == sysid and r.msg.get_type() == kind]

    def last(self, sysid: int, kind: str) -> Any:
        for r in reversed(self.log):
            if r.msg.get_srcSystem() == sysid and r.msg.get_type() == kind:
                return r.msg
        return None

    def mark(self) -> int:
        """An index into the log: what arrives from now on."""
        return len(self.log)

    # ------------------------------------------------------------------ sending
    def send(self, msg: Any, sysid: int) -> None:
        self.link.send(msg, sysid)

    def command(self, sysid: int, cmd: int, *params: float, timeout: float = 5.0, target: int | None = None) -> int | None:
        """COMMAND_LONG ``cmd`` to ``sysid`` (addressed to ``target``, default ``sysid``); the ACK's result or None."""
        p = [float(v) for v in params] + [0.0] * (7 - len(params))
        since = self.mark()
        self.send(self.link.mav.command_long_encode(sysid if target is None else target, 1, cmd, 0, *p), sysid)
        ack = self.wait_msg(sysid, "COMMAND_ACK", timeout, since, where=lambda m: m.command == cmd)
        return None if ack is None else ack.result

    def command_int(self, sysid: int, cmd: int, frame: int, params: list[float], x: int, y: int, z: float,
                    timeout: float = 5.0) -> int | None:
        p = [float(v) for v in params] + [0.0] * (4 - len(params))
        since = self.mark()
        self.send(self.link.mav.command_int_encode(sysid, 1, frame, cmd, 0, 0, *p, x, y, z), sysid)
        ack = self.wait_msg(sysid, "COMMAND_ACK", timeout, since, where=lambda m: m.command == cmd)
        return None if ack is None else ack.result


def consecutive_udp_sockets(count: int, host: str = "127.0.0.1") -> list[socket.socket]:
    """``count`` UDP sockets bound to consecutive free ports of ``host`` (for a fleet run with
    ``--out-port-step 1``); close them, or use them to listen."""
    for _ in range(100):
        first = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        first.bind((host, 0))
        socks, port = [first], first.getsockname()[1]
        try:
            for k in range(1, count):
                sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                socks.append(sock)
                sock.bind((host, port + k))
            return socks
        except OSError:
            for sock in socks:
                sock.close()
    raise OSError(f"no {count} consecutive free UDP ports on {host}")
