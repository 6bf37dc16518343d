"""A fleet of simulated ArduPilot Copters in one process: sockets, the real-time loop, the clock.

Each vehicle is its own MAVLink system (component 1) on its own UDP socket, sending to a ground
station's address the way SITL's ``--out`` / ``udpclient`` does and answering whoever talks to
it (:class:`mavlink_bridge.link.Link` ``udpout``). One background thread runs every vehicle:
the physics and onboard controllers at ``physics_rate`` Hz (one numpy step for the fleet), the
autopilot logic at 50 Hz, telemetry when due, and incoming datagrams as they arrive, all on the
simulated clock (``speedup`` simulated seconds per wall second).

With ``signing`` every vehicle signs what it sends and, if the config requires it, refuses
unsigned and wrongly signed input (:mod:`mavlink_bridge.signing`). Nothing a socket receives can
stop the loop: a message whose handling raises is dropped and counted (``handler_error``), and
one receive reads a bounded number of datagrams, so a flood delays neither the physics nor the
heartbeats. :meth:`SimulatedFleet.input_counts` tells, per vehicle, what was received and what
was refused or ignored, by reason.

    with SimulatedFleet(homes_on_line(3), out=("127.0.0.1", 14550), speedup=5) as fleet:
        fleet.vehicles[0].sysid, fleet.vehicles[0].local_port
        fleet.positions   # (N, 3) true NED metres from each vehicle's own origin (its home)
"""

from __future__ import annotations

import math
import select
import socket
import threading
import time
from collections import Counter
from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np

from mavlink_bridge.link import Link
from mavlink_bridge.signing import SigningConfig, disable, signing_counts

from .autopilot import Autopilot
from .clock import SimClock
from .control import FleetControl
from .homes import Home, as_home
from .params import GCS_FAILSAFE_ACTIONS, ParamStore
from .physics import FleetPhysics

DEFAULT_ARM_DELAY = 8.0
"""Simulated seconds before a vehicle can arm (SITL's EKF takes about 40; 8 keeps a user waiting less)."""
AUTOPILOT_RATE = 50.0
MAX_LAG = 1.0  # simulated seconds the loop may fall behind before it stops trying to catch up
RECEIVE_BATCH = 16  # datagrams read from one vehicle's socket at a time, vehicles taken in turn
RECEIVE_BUDGET = 0.002
"""Wall seconds one receive may spend reading and handling (ArduPilot's update_receive has a
time budget too): under a flood the loop keeps its physics, autopilot and telemetry schedule and
the kernel drops what the sockets cannot hold."""
VEHICLE_RECEIVE_BUFFER = 256 * 1024
"""Bytes of receive buffer per vehicle socket (a few hundred datagrams; Linux's default size): a
ground station sends a vehicle tens of datagrams a second, and a flood queued behind a bigger
buffer would delay its commands by seconds (a serial port's buffer is smaller still)."""
LINK_COUNTS = ("bad", "truncated", "unknown")
SIGNING_REFUSALS = ("unsigned", "bad_signature", "replay", "stale")


@dataclass(frozen=True)
class VehicleInfo:
    """A running vehicle: its system id, its socket and where it sends."""

    sysid: int
    local_host: str
    local_port: int
    out_host: str
    out_port: int
    home: Home


class SimulatedFleet:
    """``len(homes)`` simulated quadrotors (system ids ``sysid_base``...), run by :meth:`start`.

    ``homes``: each vehicle's boot point and EKF origin, as :class:`~vehicle_sim.homes.Home`, homes-file
    mappings or ``(lat, lon, alt[, heading])``. Vehicle ``k`` sends to ``out`` port + ``k * out_port_step``.
    ``params`` overrides ArduPilot parameters of every vehicle (e.g. ``{"DISARM_DELAY": 0}``).
    ``signing``: a :class:`~mavlink_bridge.signing.SigningConfig` every vehicle's link signs with.
    """

    def __init__(self, homes: Sequence[Home], *, sysid_base: int = 1, out: tuple[str, int] = ("127.0.0.1", 14550),
                 out_port_step: int = 0, speedup: float = 1.0, arm_delay: float = DEFAULT_ARM_DELAY, seed: int = 0,
                 wind: Sequence[float] = (0.0, 0.0, 0.0), noise: float = 0.0, gcs_failsafe: str = "continue",
                 physics_rate: float = 100.0, params: dict[str, float] | None = None,
                 signing: SigningConfig | None = None) -> None:
        homes = [as_home(h) for h in homes]
        n = len(homes)
        if not 1 <= n <= 250:
            raise ValueError(f"a fleet has 1 to 250 vehicles, got {n}")
        if not 1 <= sysid_base or sysid_base + n - 1 > 254:
            raise ValueError(f"system ids {sysid_base}..{sysid_base + n - 1} must lie within 1..254")
        host, port = out[0], int(out[1])
        last_port = port + (n - 1) * int(out_port_step)
        if not (1 <= port <= 65535 and 1 <= last_port <= 65535):
            raise ValueError(f"ports {port}..{last_port} (--out-port-step {out_port_step}) must lie within 1..65535")
        if not math.isfinite(arm_delay) or arm_delay < 0:
            raise ValueError(f"arm delay must be >= 0 seconds, got {arm_delay}")
        if gcs_failsafe not in GCS_FAILSAFE_ACTIONS:
            raise ValueError(f"gcs failsafe must be one of {', '.join(GCS_FAILSAFE_ACTIONS)}, got {gcs_failsafe!r}")
        if not physics_rate >= 100.0:
            raise ValueError(f"physics rate must be at least 100 Hz, got {physics_rate}")
        wind = tuple(float(w) for w in wind)
        if len(wind) != 3 or not all(math.isfinite(w) for w in wind):
            raise ValueError(f"wind must be three finite numbers (north, east, down m/s), got {wind}")
        self.homes = homes
        self.sysid_base = int(sysid_base)
        self.out = (host, port)
        self.out_port_step = int(out_port_step)
        self.clock = SimClock(speedup)
        self.arm_delay = float(arm_delay)
        self.dt = 1.0 / float(physics_rate)
        self.phys = FleetPhysics(n, wind_ned=wind, noise=noise, seed=seed,
                                 yaw0=np.radians([h.heading for h in homes]))
        self.ctl = FleetControl(self.phys)
        self._overrides = {"FS_GCS_ENABLE": GCS_FAILSAFE_ACTIONS[gcs_failsafe], "SIM_SPEEDUP": float(speedup),
                           **_wind_params(wind), **(params or {})}
        ParamStore(self._overrides)  # an unknown parameter is a ValueError now, not when the fleet starts
        self.signing = signing
        self.links: list[Link] = []
        self.autopilots: list[Autopilot] = []
        self.vehicles: list[VehicleInfo] = []
        self.t = 0.0
        self.steps = 0
        self.lag_resets = 0
        self._lock = threading.RLock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._error: BaseException | None = None
        self.handler_errors: list[str] = []
        """The first few exceptions a received message raised (each also counted as ``handler_error``)."""

    # ------------------------------------------------------------------ lifecycle
    def start(self) -> "SimulatedFleet":
        """Open the sockets and run the fleet in a background thread (simulated time 0 is now)."""
        if self._thread is not None:
            raise RuntimeError("fleet already started")
        host, port = self.out
        unix0 = time.time()
        try:
            for k, home in enumerate(self.homes):
                sysid = self.sysid_base + k
                out_port = port + k * self.out_port_step
                link = Link(f"udpout:{host}:{out_port}", system=sysid, component=1, signing=self.signing)
                link.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, VEHICLE_RECEIVE_BUFFER)
                self.links.append(link)
                lhost, lport = link.local_address
                self.vehicles.append(VehicleInfo(sysid, lhost, lport, host, out_port, home))
                self.autopilots.append(Autopilot(k, sysid, home, self.ctl, arm_delay=self.arm_delay,
                                                 send=self._sender(link), params=self._overrides, unix_time0=unix0,
                                                 setup_signing=self._signing_setter(link)))
        except BaseException:
            self._close_links()
            raise
        self.clock.start()
        self._thread = threading.Thread(target=self._run, name="vehicle-sim", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        """Stop the loop and close every socket (idempotent)."""
        self._stop.set()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout=5.0)
        self._close_links()

    def __enter__(self) -> "SimulatedFleet":
        return self.start() if self._thread is None else self

    def __exit__(self, *exc: Any) -> None:
        self.stop()

    @property
    def running(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    @property
    def error(self) -> BaseException | None:
        """The exception that ended the loop, if one did."""
        return self._error

    def _close_links(self) -> None:
        for link in self.links:
            link.close()

    @staticmethod
    def _signing_setter(link: Link):
        """SETUP_SIGNING for one vehicle: a new key, required from then on (ArduPilot refuses
        unsigned input on every link but USB once it has a key); all zeros and timestamp 0: off."""
        def setup(secret: bytes, timestamp: int) -> None:
            if timestamp == 0 and not any(secret):
                disable(link.codec)
            else:
                SigningConfig(secret, require=True).apply(link.codec, timestamp)
        return setup

    @staticmethod
    def _sender(link: Link):
        def send(msg: Any, target: int | None = None) -> None:
            link.send(msg, target)
        return send

    # ------------------------------------------------------------------ state for tests and tools
    def sim_time(self) -> float:
        """Simulated seconds the fleet has run (its vehicles' boot time)."""
        return self.t

    @property
    def positions(self) -> np.ndarray:
        """True positions (N, 3), NED metres from each vehicle's own origin (its boot point, its home)."""
        with self._lock:
            return self.phys.pos.copy()

    @property
    def velocities(self) -> np.ndarray:
        """True velocities (N, 3), NED m/s."""
        with self._lock:
            return self.phys.vel.copy()

    @property
    def attitudes(self) -> np.ndarray:
        """True roll, pitch, yaw (N, 3), radians."""
        with self._lock:
            return self.phys.att.copy()

    def input_counts(self) -> list[dict[str, int]]:
        """Per vehicle (system-id order): datagrams and messages received, and what was refused or
        ignored, by reason: at its socket (``bad``: not MAVLink, a bad CRC or length, or refused
        for its signature; ``truncated``; ``unknown`` message ids), by signing (``unsigned``,
        ``bad_signature``, ``replay``, ``stale``) and by its autopilot (:attr:`Autopilot.counts`)."""
        out = []
        with self._lock:
            for link, ap in zip(self.links, self.autopilots):
                counts: Counter[str] = Counter(datagrams=link.stats["datagrams_in"], messages=link.stats["messages_in"])
                counts.update({k: link.stats[k] for k in LINK_COUNTS if link.stats[k]})
                sig = signing_counts(link.codec)
                counts.update({k: sig[k] for k in SIGNING_REFUSALS if sig[k]})
                counts.update(ap.counts)
                out.append(dict(counts))
        return out

    def vehicle_state(self, k: int) -> dict[str, Any]:
        """Vehicle ``k``'s autopilot state, taken together: mode, armed, landed, guided sub-mode and
        targets, the controller's kind, modes and targets, yaw behaviour, parameters and message
        intervals (what bad input must never change)."""
        with self._lock:
            ap, c = self.autopilots[k], self.ctl
            return {"mode": ap.mode, "armed": ap.armed, "land_complete": ap.land_complete, "guided": ap.g_sub,
                    "g_pos": ap.g_pos.copy(), "g_vel": ap.g_vel.copy(), "g_acc": ap.g_acc.copy(),
                    "kind": int(c.kind[k]), "h_mode": int(c.h_mode[k]), "v_mode": int(c.v_mode[k]),
                    "t_pos": c.t_pos[k].copy(), "t_vel": c.t_vel[k].copy(), "t_acc": c.t_acc[k].copy(),
                    "yaw_mode": int(c.yaw_mode[k]), "yaw_goal": float(c.yaw_goal[k]),
                    "params": {n: ap.params[n] for n in ap.params.names},
                    "intervals": dict(ap.telemetry.interval), "internal_errors": ap.internal_errors}

    def snapshot(self) -> dict[str, np.ndarray | float]:
        """Simulated time, true positions, velocities and attitudes, taken together."""
        with self._lock:
            return {"t": self.t, "pos": self.phys.pos.copy(), "vel": self.phys.vel.copy(), "att": self.phys.att.copy()}

    def wait_until(self, sim_time: float, timeout: float | None = None) -> bool:
        """Block until the simulation reaches ``sim_time`` (False on a wall-clock ``timeout``)."""
        end = None if timeout is None else time.monotonic() + timeout
        while self.t < sim_time:
            if not self.running or (end is not None and time.monotonic() > end):
                return self.t >= sim_time
            time.sleep(min(0.005, self.clock.wall_delay(sim_time - self.t) + 0.001))
        return True

    # ------------------------------------------------------------------ the loop
    def _run(self) -> None:
        try:
            self._loop()
        except BaseException as exc:  # surfaced through .error; the thread must not die silently
            self._error = exc
            raise

    def _loop(self) -> None:
        dt = self.dt
        ap_every = max(1, int(round(1.0 / (dt * AUTOPILOT_RATE))))
        socks = [link.sock for link in self.links]
        by_fd = {link.sock.fileno(): k for k, link in enumerate(self.links)}
        while not self._stop.is_set():
            target = self.clock.now()
            if target - self.t > MAX_LAG:
                # overloaded: let simulated time slip rather than run a burst of catch-up steps
                self.clock.rebase(self.t)
                self.lag_resets += 1
                target = self.clock.now()
            n_steps = 0
            while self.t + dt <= target and n_steps < 50:
                with self._lock:
                    self.ctl.step(dt)
                    self.t += dt
                    self.steps += 1
                    if self.steps % ap_every == 0:
                        for ap in self.autopilots:
                            ap.tick(self.t)
                    for ap, link in zip(self.autopilots, self.links):
                        ap.now = self.t
                        for msg in ap.telemetry.due(self.t):
                            link.send(msg)
                n_steps += 1
                if n_steps % 5 == 0:
                    self._receive(socks, by_fd, 0.0)
            wait = self.clock.wall_delay(self.t + dt - self.clock.now())
            self._receive(socks, by_fd, min(wait, 0.02))

    def _receive(self, socks: list, by_fd: dict[int, int], timeout: float) -> None:
        """Read and handle what has arrived, a few datagrams per vehicle in turn, for at most
        :data:`RECEIVE_BUDGET` wall seconds (waiting up to ``timeout`` for the first)."""
        try:
            ready, _, _ = select.select(socks, [], [], max(timeout, 0.0))
        except (OSError, ValueError):
            return
        deadline = time.perf_counter() + RECEIVE_BUDGET
        while ready:
            busy = []
            for sock in ready:
                k = by_fd[sock.fileno()]
                link = self.links[k]
                before = link.stats["datagrams_in"]
                msgs = link.recv(0.0, RECEIVE_BATCH)
                if link.stats["datagrams_in"] - before >= RECEIVE_BATCH:
                    busy.append(sock)  # more may be waiting
                if msgs:
                    with self._lock:
                        self._handle(self.autopilots[k], msgs)
                if time.perf_counter() > deadline:
                    return
            ready = busy

    def _handle(self, ap: Autopilot, msgs: list) -> None:
        for msg in msgs:
            try:
                ap.handle(msg, self.t)
            except Exception as exc:  # one bad message must not stop the fleet
                ap.counts["handler_error"] += 1
                if len(self.handler_errors) < 10:
                    self.handler_errors.append(f"vehicle {ap.sysid} {msg.get_type()}: {exc!r}")


def _wind_params(wind: tuple[float, float, float]) -> dict[str, float]:
    """SIM_WIND_SPD / SIM_WIND_DIR (the direction the wind comes from, deg) / SIM_WIND_DIR_Z for a NED wind."""
    n, e, d = wind
    speed = math.sqrt(n * n + e * e + d * d)
    if speed == 0:
        return {"SIM_WIND_SPD": 0.0}
    return {"SIM_WIND_SPD": speed, "SIM_WIND_DIR": math.degrees(math.atan2(-e, -n)) % 360.0,
            "SIM_WIND_DIR_Z": math.degrees(math.asin(-d / speed))}
