"""The ground station's mission: discover, ready, take off, stage, reconfigure, hold or land.

:class:`GroundStation` owns one :class:`~mavlink_bridge.link.Link` (every vehicle on it), the
:class:`~gcs.station.fleet_state.FleetState` built from telemetry, and the phases as plain
methods run in order by :meth:`GroundStation.fly`. One loop (:meth:`GroundStation.pump`) does
the I/O of every phase: it receives and decodes telemetry, heartbeats at 1 Hz, resends
unacknowledged commands and streams each vehicle's current setpoint at ``setpoint_rate``.

The closed loop (:meth:`GroundStation.fly_rhc`): every horizon T it takes the positions actually
received, dead-reckons them over the time the plan will take (measured, smoothed), plans with
the AHPSODE-RHC (:class:`gcs.rhc.RecedingHorizonController`), checks the planned segments
against the copters' real dynamics with the one safety gate (:class:`gcs.safety.SafetyGate`) and
sends what the gate lets through. Every setpoint streamed (10 Hz) passes the gate again on the
latest telemetry (its fast layer): a pair whose predicted paths would come under D_safe is
slowed or braked before it happens. The flown separation is watched in the
telemetry as it arrives; each breach episode is reported once and fails the run.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, replace
from typing import Any, Callable

import numpy as np
from threadpoolctl import threadpool_limits

from gcs.assignment import assign_targets
from gcs.rhc import Obstacle, RecedingHorizonController, RHCConfig
from gcs.safety import FleetSnapshot, GateDecision, SafetyGate
from gcs.safety.gate import BRAKE, planning_room
from gcs.scenario import Scenario
from mavlink_bridge import commands
from mavlink_bridge.dialect import GUIDED, LAND, MAV
from mavlink_bridge.frames import enu_to_ned
from mavlink_bridge.link import Link
from mavlink_bridge.setpoints import attitude_setpoint, velocity_setpoint
from mavlink_bridge.telemetry import CommandAck, StatusText, decode

from .attitude_loop import AttitudeLoop
from .clock import Clock
from .fleet_state import FleetState
from .membership import Formation, LostVehicle
from .vehicle_limits import PARAMETERS, VehicleLimits


STREAM_GAP_DECAY = 0.99
"""Per streamed set, the factor by which the remembered longest gap fades (about 30 s at 10 Hz
to a third): a plan's pause in the stream is remembered from one horizon to the next."""


class MissionError(RuntimeError):
    """The mission cannot go on (a vehicle not found, not ready, lost, or a safety breach);
    ``str()`` is one line that says which vehicle and why."""


@dataclass
class StationOptions:
    """How the ground station flies (durations in the clock's seconds)."""

    setpoint_rate: float = 10.0
    """Hz at which each vehicle's setpoint is streamed (>= 10, ArduPilot's guided timeout is 3 s)."""
    telemetry_rate: float = 10.0
    """Hz of GLOBAL_POSITION_INT asked from each vehicle."""
    discover_timeout: float = 30.0
    ready_timeout: float = 120.0
    """How long to keep retrying a refused arm (real SITL needs ~40 s for its EKF)."""
    takeoff_altitude: float | None = None
    """Metres above home; None: the site's z0_height."""
    stage_tolerance: float = 0.5
    """RMS metres at which the vehicles count as at their starts."""
    tolerance: float | None = None
    """RMS metres of the formation; None: the scenario's ``error_tolerance``."""
    hold: float = 2.0
    """Seconds the formation must stay within tolerance before the run counts it reached."""
    max_horizons: int | None = None
    """None: the scenario's controller.max_horizons, at least 30 (a real vehicle lags its plan)."""
    encoder: str = "velocity"
    """``velocity``: SET_POSITION_TARGET_LOCAL_NED velocity (+ yaw rate 0); ``attitude``:
    SET_ATTITUDE_TARGET from an inner velocity loop in the ground station."""
    land: bool = False
    """Land every vehicle at the end (otherwise they hover where the formation left them)."""
    stage: bool = True
    """Fly to the scenario's starts before the reconfiguration."""
    max_fix_age: float = 1.0
    """Seconds after which a vehicle's position is too old to plan from."""
    lost_after: float = 3.0
    """Seconds of silence after which a vehicle is declared lost."""
    separation_margin: float | None = None
    """Metres added to D_safe in what the planner plans for (None: D_safe/2), so that its plans
    leave the gate room; the gate itself checks D_safe on the predicted paths with margins from
    the dynamics and the latency, and the flight is judged against D_safe."""
    missed_setpoints: int = 2
    """Consecutive setpoints the link may drop: the gate checks each set held for one period and
    for this many more, then braked."""
    gate: bool = True
    """False only in tests that must see what an unguarded station does (a breach)."""
    deadlock_after: float = 8.0
    """Seconds without progress, with the gate holding vehicles back, that make a deadlock."""
    min_vehicles: int | None = None
    """Start with this many of the scenario's vehicles if the others are not heard within
    ``discover_timeout``; they join when they appear. None: wait for all of them."""


@dataclass
class HorizonRow:
    phase: str
    index: int
    time: float
    """Seconds since the phase began."""
    error_rms: float
    error_max: float
    least_separation: float
    """Least separation seen in telemetry during this horizon (m)."""
    planned_min_distance: float
    """Least distance of the plan's segments (exact, m)."""
    solve_time: float
    """Wall seconds the plan took."""
    compensation: float
    """Seconds the positions were dead-reckoned to cover the plan's time."""
    heard: int
    fix_age_max: float
    plan_sent: bool


@dataclass
class FlightOutcome:
    reached: bool = False
    time_to_formation: float | None = None
    """Seconds from the start of the reconfiguration to the formation being reached."""
    least_separation: float = math.inf
    least_pair: tuple[int, int] | None = None
    breaches: list[str] = field(default_factory=list)
    failure: str | None = None
    assignment: np.ndarray | None = None
    targets: np.ndarray | None = None
    rows: list[HorizonRow] = field(default_factory=list)
    events: list[tuple[float, str]] = field(default_factory=list)
    setpoints_sent: dict[int, int] = field(default_factory=dict)
    reconfigure_started: float | None = None
    reconfigure_ended: float | None = None
    plans_refused: int = 0
    gate_interventions: int = 0
    """Setpoint sets (horizon plans and 10 Hz streams) the gate changed before they were sent."""
    gate_unsafe: int = 0
    """Sets predicted under D_safe even at the gate's best (the pairs involved braked)."""
    deadlocks: list[str] = field(default_factory=list)
    """What the station did about each deadlock it detected."""
    breach_episodes: list[dict] = field(default_factory=list)
    """Each breach seen live, once: pair, from, to, least distance."""
    losses: list[tuple[float, int]] = field(default_factory=list)
    """(time, system) of every vehicle declared lost."""
    joins: list[tuple[float, int]] = field(default_factory=list)
    """(time, system) of every vehicle that joined the formation after the start."""
    final_members: list[int] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return self.reached and not self.breaches and self.failure is None


class GroundStation:
    """Flies one scenario's vehicles (system ids ``systems``, vehicle i = ``systems[i]``)."""

    def __init__(
        self,
        link: Link,
        scenario: Scenario,
        systems: list[int],
        *,
        clock: Clock | None = None,
        options: StationOptions | None = None,
        on_event: Callable[[float, str], None] | None = None,
        on_horizon: Callable[[HorizonRow], None] | None = None,
    ) -> None:
        if len(systems) != scenario.n_vehicles:
            raise ValueError(f"scenario {scenario.name} has {scenario.n_vehicles} vehicles, got {len(systems)} system ids")
        self.link = link
        self.scenario = scenario
        self.systems = [int(s) for s in systems]
        self.clock = clock or Clock()
        self.options = options or StationOptions()
        if self.options.encoder not in ("velocity", "attitude"):
            raise ValueError(f"encoder must be velocity or attitude, got {self.options.encoder!r}")
        self.fleet = FleetState(self.systems, scenario.site, lost_after=self.options.lost_after)
        self.tracker = commands.CommandTracker(self.link.send, self.link.mav)
        self.outcome = FlightOutcome(setpoints_sent={s: 0 for s in self.systems})
        self._on_event = on_event
        self._on_horizon = on_horizon
        self._velocity: dict[int, np.ndarray] = {}
        """Desired velocity of each system (scenario frame); streamed through the gate by :meth:`pump`."""
        self._sent: dict[int, np.ndarray] = {}
        """The last velocity each system was sent (after the gate): what it is flying now."""
        self.gate = SafetyGate(scenario.controller.d_safe, VehicleLimits())
        """The one safety gate; its copter model gets the vehicles' limits once they are read."""
        self._open_breaches: dict[tuple[int, int], dict] = {}
        self._unsafe_said = -math.inf
        self._accel: dict[int, tuple[float, np.ndarray, np.ndarray]] = {}
        """Per system: (fix time, velocity, acceleration) of the last fix the gate saw."""
        self._held: set[int] = set()
        """Vehicles the gate braked since the fleet last made progress (a deadlock's suspects)."""
        self._last_stream: float | None = None
        self._stream_gap = 0.0
        """The longest recent gap between two streamed sets (s): the gate checks each set held that long."""
        self.priority: list[int] = list(self.systems)
        """Right of way in the gate, first = keeps going (the leader first while reconfiguring)."""
        self._next_heartbeat = -math.inf
        self._next_setpoints = -math.inf
        self._attitude = AttitudeLoop()
        self._window_min = math.inf
        self.limits = VehicleLimits()
        """What the vehicles can fly (their WPNAV_* parameters once read); plans are shaped to it."""
        self.present: list[int] = list(self.systems)
        """The scenario's vehicles found at the start (all of them unless ``min_vehicles``)."""
        self.formation: Formation | None = None
        self.joining: dict[int, _TakeoffState] = {}
        """Vehicles heard after the start, on their way up to join."""
        self.taken_as_they_are = False
        self.targets_by_system: dict[int, np.ndarray] = {}
        self.t0 = self.clock.now()

    # ------------------------------------------------------------------ plumbing
    def event(self, text: str) -> None:
        t = self.clock.now() - self.t0
        self.outcome.events.append((t, text))
        if self._on_event:
            self._on_event(t, text)

    def pump(self, duration: float = 0.0) -> None:
        """Do the station's I/O for ``duration`` seconds (at least one pass): heartbeat at 1 Hz,
        setpoints on a fixed ``setpoint_rate`` schedule, telemetry as it arrives."""
        end = self.clock.now() + duration
        period = 1.0 / self.options.setpoint_rate
        while True:
            now = self.clock.now()
            if now >= self._next_heartbeat:
                self.link.send(self.link.mav.heartbeat_encode(MAV.MAV_TYPE_GCS, MAV.MAV_AUTOPILOT_INVALID, 0, 0, MAV.MAV_STATE_ACTIVE))
                self._next_heartbeat = max(self._next_heartbeat + 1.0, now)
            if self._velocity and now >= self._next_setpoints:
                self._stream_setpoints()
                self._next_setpoints = max(self._next_setpoints + period, now - period)
            for given_up in self.tracker.poll(now):
                self.event(given_up.describe())
            deadline = min(end, self._next_heartbeat, self._next_setpoints if self._velocity else end)
            self._receive(self.link.recv(self.clock.wall(max(0.0, deadline - now))))  # sleeps in the socket
            self._watch_separation(self.clock.now())
            while self.fleet.flags:
                _, system, what = self.fleet.flags.pop(0)
                self.event(f"vehicle {system}: {what}")
            if self.clock.now() >= end:
                return

    def _receive(self, messages: list[Any]) -> None:
        now = self.clock.now()
        for msg in messages:
            record = decode(msg)
            if record is None:
                continue
            if isinstance(record, CommandAck):
                self.tracker.on_ack(record, now)
            v = self.fleet.update(record, now)
            if v is not None and isinstance(record, StatusText):
                self.event(f"vehicle {v.system}: {record.text}")

    def _stream_setpoints(self) -> None:
        """Send every desired setpoint through the gate's fast layer (held one period, or the
        periods a lossy link may drop, then braked), then to the wire."""
        if not self._velocity:
            return
        systems = list(self._velocity)
        period = 1.0 / self.options.setpoint_rate
        now = self.clock.now()
        if self._last_stream is not None:  # the station's own gaps (a plan is made in this loop)
            self._stream_gap = max(now - self._last_stream, STREAM_GAP_DECAY * self._stream_gap)
        self._last_stream = now
        holds = (period, max(period, self._stream_gap) + period * self.options.missed_setpoints)
        vs = self.fleet.vehicles
        known = [s for s in systems if vs[s].fix_time is not None and vs[s].velocity is not None]
        sent = dict(zip(known, self.guard(known, np.stack([self._velocity[s] for s in known]), holds).velocities)) if known else {}
        for s in systems:  # a vehicle not yet placed by any fix can only be told to stop
            v = sent.get(s, np.zeros(3))
            if self.options.encoder == "attitude":
                state = self.fleet.vehicles[s]
                if state.yaw is None:  # a tilt at a guessed heading could go anywhere: send nothing
                    continue
                roll, pitch, yaw, climb = self._attitude.command(v, state.velocity, state.yaw)
                msg = attitude_setpoint(self.link.mav, s, roll, pitch, yaw, climb)
            else:
                msg = velocity_setpoint(self.link.mav, s, enu_to_ned(v))
            if self.link.send(msg, s):
                self.outcome.setpoints_sent[s] += 1
                self._sent[s] = v.copy()

    def snapshot(self, systems: list[int], now: float) -> FleetSnapshot:
        """What the gate knows of ``systems`` now: dead-reckoned positions, velocities, what each was sent."""
        vs = self.fleet.vehicles
        ages = np.array([now - (vs[s].fix_time if vs[s].fix_time is not None else -math.inf) for s in systems])
        return FleetSnapshot(
            positions=self._positions(systems, now),
            velocities=np.stack([vs[s].velocity for s in systems]),
            commands=np.stack([self._sent.get(s, np.zeros(3)) for s in systems]),
            fix_ages=np.minimum(ages, 10.0),
            accelerations=np.stack([self._acceleration(s) for s in systems]),
        )

    def _acceleration(self, system: int) -> np.ndarray:
        """A vehicle's acceleration from its last two fixes (the telemetry has none), within its
        limits; zero until two fixes 0.05-0.5 s apart have come."""
        v = self.fleet.vehicles[system]
        seen = self._accel.get(system)
        if v.fix_time is None or v.velocity is None:
            return np.zeros(3)
        if seen is None or seen[0] != v.fix_time:
            a = seen[2] if seen is not None else np.zeros(3)
            if seen is not None and 0.05 <= v.fix_time - seen[0] <= 0.5:
                a = (v.velocity - seen[1]) / (v.fix_time - seen[0])
                a[:2] *= min(1.0, self.limits.accel_xy / max(float(np.hypot(a[0], a[1])), 1e-12))
                a[2] = float(np.clip(a[2], -self.limits.accel_z, self.limits.accel_z))
            seen = self._accel[system] = (v.fix_time, v.velocity.copy(), a)
        return seen[2]

    def guard(self, systems: list[int], proposal: np.ndarray, holds: tuple[float, ...]) -> GateDecision:
        """The one gate on ``proposal`` (N, 3) for ``systems``; lost and joining vehicles and the
        scenario's obstacles kept clear of. Counts what it changed; says when it cannot make a set safe."""
        now = self.clock.now()
        gate = self.gate
        gate.obstacles = tuple(self.scenario.obstacles) + self._extra_obstacles(now)
        rank = {s: k for k, s in enumerate(self.priority)}
        gate.priority = sorted(range(len(systems)), key=lambda i: (rank.get(systems[i], len(rank)), i))
        if not self.options.gate:  # test-only: what an unguarded station would send
            return GateDecision(proposal, True, math.inf, None, np.zeros(len(systems), int), gate.d_safe, True)
        decision = gate.filter(self.snapshot(systems, now), proposal, holds)
        if decision.intervened:
            self.outcome.gate_interventions += 1
            self._held.update(systems[i] for i in np.flatnonzero(decision.levels >= BRAKE))
        if not decision.ok:
            self.outcome.gate_unsafe += 1
            if now - self._unsafe_said >= 1.0:
                self._unsafe_said = now
                self.event(f"safety gate: no safe setpoints for every vehicle; {decision.describe(systems)}")
        return decision

    def _watch_separation(self, now: float) -> None:
        """The least distance between any two vehicles in the air (not the lost), as reported;
        each breach episode (a pair under D_safe) is said once when it starts and kept, with
        its end and least distance, in ``outcome.breach_episodes``."""
        vs = self.fleet.vehicles
        watched = [s for s in dict.fromkeys([*self._flying_now(), *self.joining])
                   if vs[s].position is not None and vs[s].armed]
        if len(watched) < 2:
            self.close_breaches(now)
            return
        x = self._positions(watched, now)  # every fix dead-reckoned to one time
        d = np.linalg.norm(x[:, None, :] - x[None, :, :], axis=2)
        d[np.diag_indices(len(x))] = np.inf
        i, j = divmod(int(np.argmin(d)), len(x))
        dmin = float(d[i, j])
        self._window_min = min(self._window_min, dmin)
        if dmin < self.outcome.least_separation:
            self.outcome.least_separation = dmin
            self.outcome.least_pair = (watched[i], watched[j])
        d_safe = self.scenario.controller.d_safe
        if not d_safe > 0:  # only d_safe = 0 turns it off
            return
        below = {}
        for a, b in zip(*np.nonzero(np.triu(d < d_safe, 1))):
            below[(watched[a], watched[b])] = float(d[a, b])
        t = now - self.t0
        for key in [k for k in self._open_breaches if k not in below]:
            self._close_breach(key, t)
        started = False
        for key, dist in below.items():
            ep = self._open_breaches.get(key)
            if ep is None:
                ep = self._open_breaches[key] = {"vehicles": list(key), "start_s": t, "end_s": t,
                                                 "least_m": dist, "time_s": t, "d_safe_m": d_safe}
                text = (f"SAFETY BREACH: vehicles {key[0]} and {key[1]} {dist:.3f} m apart "
                        f"(D_safe {d_safe:g} m) at t = {t:.2f} s")
                self.event(text)
                self.outcome.breaches.append(text)
                started = True
            ep["end_s"] = t
            if dist < ep["least_m"]:
                ep["least_m"], ep["time_s"] = dist, t
        if started and self._velocity:  # acted on at once: the gate sends the pair apart now
            self._stream_setpoints()

    def _close_breach(self, key: tuple[int, int], t: float) -> None:
        ep = self._open_breaches.pop(key)
        ep["end_s"] = t
        self.outcome.breach_episodes.append(ep)

    def close_breaches(self, now: float) -> None:
        """End every breach episode still open (the flight is over, or fewer than two fly)."""
        for key in list(self._open_breaches):
            self._close_breach(key, now - self.t0)

    def wait_until(self, condition: Callable[[], bool], timeout: float) -> bool:
        end = self.clock.now() + timeout
        while self.clock.now() < end:
            self.pump(0.05)
            if condition():
                return True
        return condition()

    def stop_all(self) -> None:
        """Zero velocity to every vehicle in flight (not the lost), streamed from now on (through
        the gate, which may still send a vehicle apart from another)."""
        self._velocity = {s: np.zeros(3) for s in self._flying_now()}
        self._stream_setpoints()

    def stop_streaming(self) -> None:
        """Send no more setpoints (the vehicles hover on their guided timeout, or fly the mode
        they were given, e.g. LAND)."""
        self._velocity = {}

    # ------------------------------------------------------------------ phases
    def discover(self) -> None:
        """Wait for the scenario's vehicles (all, or ``min_vehicles`` of them), ask for their
        telemetry, read their limits and make sure their clocks run at the station's rate."""
        self.event(f"waiting for {len(self.systems)} vehicles on {self.link.url}")
        timeout = self.options.discover_timeout
        # By heartbeat: a vehicle's mode and arming come in it, and a station that restarts
        # mid-manoeuvre must know them before it decides whether the fleet is already flying.
        unseen = lambda: [s for s in self.systems if self.fleet.vehicles[s].last_heartbeat is None]  # noqa: E731
        if not self.wait_until(lambda: not unseen(), timeout):
            missing = unseen()
            heard = len(self.systems) - len(missing)
            need = self.options.min_vehicles
            if need is None or heard < need:
                raise MissionError(f"vehicles {_ids(missing)} not heard within {timeout:g} s on {self.link.url}")
            self.present = [s for s in self.systems if s not in missing]
            self.event(f"vehicles {_ids(missing)} not heard within {timeout:g} s: starting with {heard}; "
                       "the others join when they are heard")
        else:
            self.event(f"all {len(self.systems)} vehicles heard")
        for s in self.present:
            self._request_streams(s)
        if not self.wait_until(lambda: all(self.fleet.vehicles[s].position is not None for s in self.present), 10.0):
            missing = [s for s in self.present if self.fleet.vehicles[s].position is None]
            raise MissionError(f"vehicles {_ids(missing)} sent no GLOBAL_POSITION_INT after SET_MESSAGE_INTERVAL")
        self.read_limits()
        # Vehicles started at another --speedup than the station fly every plan at the wrong
        # speed (horizons of swinging error): their fixes' time_boot says how fast their clocks
        # run against ours. Waited for only until every rate is told (under a second of fixes on
        # a clean link), at most 10 s; one clearly off stops the mission here, before take-off.
        rates = lambda: self.fleet.clock_rates(self.present)  # noqa: E731
        self.wait_until(lambda: all(verdict is not None for _, verdict in rates().values()), 10.0)
        told = self.fleet.clock_rates(self.present, final=True)
        off = [(s, est) for s, (est, verdict) in told.items() if verdict == "off"]
        times = lambda r: f"{r:.1f}" if r >= 0.95 else f"{r:.2f}"  # noqa: E731  (4.0x, 0.25x)
        # A simulator says its speed-up (SIM_SPEEDUP: ArduPilot SITL's and vehicle_sim's). One at
        # the station's own whose clock runs slow is a machine that cannot keep up with it (its
        # time slips), not a wrong --speedup: said, and flown as before.
        vs = self.fleet.vehicles
        asked = [s for s, _ in off]
        answered = lambda: all("SIM_SPEEDUP" in vs[s].params for s in asked)  # noqa: E731
        for _ in range(3 if asked else 0):  # asked again for what a lossy link dropped
            for s in asked:
                if "SIM_SPEEDUP" not in vs[s].params:
                    self.link.send(commands.param_request_read(self.link.mav, s, "SIM_SPEEDUP"), s)
            if self.wait_until(answered, 0.5):
                break
        ours = lambda s: math.isclose(vs[s].params.get("SIM_SPEEDUP", math.nan), self.clock.speedup, rel_tol=0.01)  # noqa: E731
        behind, off = [(s, e) for s, e in off if ours(s)], [(s, e) for s, e in off if not ours(s)]
        if off:
            (first, est), others = off[0], off[1:]
            says = vs[first].params.get("SIM_SPEEDUP")
            notes = [f"its SIM_SPEEDUP {says:g}, the station's --speedup {self.clock.speedup:g}"] if says and says > 0 else []
            if others:
                lo, hi = times(min(e.rate for _, e in others)), times(max(e.rate for _, e in others))
                notes.append(f"vehicles {_ids([s for s, _ in others])}: {lo if lo == hi else f'{lo}-{hi}'}x")
            also = f" ({'; '.join(notes)})" if notes else ""
            raise MissionError(f"vehicle {first}'s clock runs {times(est.rate)}x the ground station's{also}: "
                               "start the vehicles and the station at the same --speedup")
        known = [est.rate for est, verdict in told.values() if verdict is not None]
        unsure = [s for s, (_, verdict) in told.items() if verdict is None]
        text = f"vehicle clocks run {min(known):.2f}-{max(known):.2f}x the ground station's" if known else "vehicle clocks"
        if behind:
            text += (f" (vehicles {_ids([s for s, _ in behind])}: {times(min(e.rate for _, e in behind))}x although at the "
                     f"station's --speedup {self.clock.speedup:g}: this machine cannot keep up with their simulation, "
                     "a lower --speedup for both would fly truer)")
        self.event(text + (f" (vehicles {_ids(unsure)}: too few fixes in 10 s to measure; flying on)" if unsure else ""))

    def read_limits(self, timeout: float = 3.0) -> None:
        """Ask every vehicle for its speed and acceleration limits (PARAM_REQUEST_READ)."""
        vehicles = [self.fleet.vehicles[s] for s in self.present]
        have = lambda: all(name in v.params for v in vehicles for name in PARAMETERS)  # noqa: E731
        end = self.clock.now() + timeout
        while not have() and self.clock.now() < end:  # asked again for what a lossy link dropped
            for v in vehicles:
                for name in PARAMETERS:
                    if name not in v.params:
                        self.link.send(commands.param_request_read(self.link.mav, v.system, name), v.system)
            self.wait_until(have, 0.5)
        limits = VehicleLimits()
        for v in vehicles:
            for name, value in v.params.items():
                if name in PARAMETERS:
                    limits = limits.with_parameter(name, value)
        self.limits = limits
        self.gate.response = limits
        self._attitude = replace(self._attitude, max_accel=limits.accel_xy)
        silent = [v.system for v in vehicles if not all(n in v.params for n in PARAMETERS)]
        note = f" (ArduPilot defaults for vehicles {_ids(silent)}, which did not answer)" if silent else ""
        self.event(f"vehicle limits: {limits.speed_xy:g} m/s horizontal, {limits.speed_up:g} up, "
                   f"{limits.speed_down:g} down, {limits.accel_xy:g} m/s^2{note}")

    def _request_streams(self, system: int) -> None:
        now = self.clock.now()
        self.tracker.send(system, commands.message_interval(MAV.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, self.options.telemetry_rate), now)
        self.pump(0.05)
        self.tracker.send(system, commands.message_interval(MAV.MAVLINK_MSG_ID_ATTITUDE, self.options.telemetry_rate), now)

    def _takeoff_altitude(self) -> float:
        return self.options.takeoff_altitude if self.options.takeoff_altitude is not None else self.scenario.site.z0_height

    def take_off(self) -> None:
        """GUIDED, arm (retrying a refusal until ``ready_timeout``), NAV_TAKEOFF, climb."""
        alt = self._takeoff_altitude()
        self._check_apart("before take-off", self.present)
        flying = [s for s in self.present if self._flying(s, 0.8 * alt)]
        if flying:
            self.taken_as_they_are = True
            self.event(f"vehicles {_ids(flying)} already flying in GUIDED: taken as they are")
        states = {s: _TakeoffState(airborne=s in flying) for s in self.present}
        start = self.clock.now()
        while not all(st.airborne for st in states.values()):
            now = self.clock.now()
            if now - start > self.options.ready_timeout:
                late = [s for s, st in states.items() if not st.airborne]
                why = "; ".join(f"{s}: {self._why_not_ready(s)}" for s in late)
                raise MissionError(f"vehicles {_ids(late)} not flying after {self.options.ready_timeout:g} s ({why})")
            for s, st in states.items():
                self._takeoff_step(s, st, now, alt)
            self.pump(0.1)
        self.event("all vehicles airborne")

    def _flying(self, system: int, above: float) -> bool:
        v = self.fleet.vehicles[system]
        return v.armed and v.mode == GUIDED and (v.relative_altitude or 0.0) > above

    def _takeoff_step(self, s: int, st: "_TakeoffState", now: float, alt: float) -> None:
        """One step of a vehicle's way up: GUIDED, arm (a refusal retried, its reason told once), take off."""
        if st.airborne:
            return
        v = self.fleet.vehicles[s]
        climbing = v.velocity is not None and abs(float(v.velocity[2])) > 0.3
        if (v.relative_altitude or 0.0) >= alt - 0.5 and v.armed and not climbing:
            st.airborne = True
            self.event(f"vehicle {s} airborne at {v.relative_altitude:.1f} m")
            return
        if now - st.last_try < 1.0:
            return
        if v.mode != GUIDED:
            if self._idle(s, MAV.MAV_CMD_DO_SET_MODE):
                self.tracker.send(s, commands.set_mode(GUIDED), now)
                st.last_try = now
        elif not v.armed:
            entry = self.tracker.state(s, MAV.MAV_CMD_COMPONENT_ARM_DISARM)
            if entry is None or entry.done:
                if entry is not None and entry.state == commands.REJECTED:
                    st.refusals += 1
                    if st.refusals == 1:
                        self.event(f"vehicle {s} refused to arm ({self._why_not_ready(s)}); retrying")
                if entry is None or now - entry.sent_at >= 2.0:
                    self.tracker.send(s, commands.arm(), now)
                    st.last_try = now
        else:
            entry = self.tracker.state(s, MAV.MAV_CMD_NAV_TAKEOFF)
            if entry is None or (entry.done and entry.state != commands.ACCEPTED) or (
                    entry.state == commands.ACCEPTED and now - entry.sent_at > 30.0):
                self.tracker.send(s, commands.takeoff(alt), now)
                st.last_try = now
                self.event(f"vehicle {s} armed; taking off to {alt:g} m")

    def _idle(self, system: int, command: int) -> bool:
        entry = self.tracker.state(system, command)
        return entry is None or entry.done

    def _why_not_ready(self, system: int) -> str:
        v = self.fleet.vehicles[system]
        arm = self.tracker.state(system, MAV.MAV_CMD_COMPONENT_ARM_DISARM)
        parts = [f"mode {v.mode_name}", "armed" if v.armed else "disarmed"]
        if arm is not None and arm.state != commands.PENDING:
            parts.append(arm.describe().split(": ", 1)[1])
        text = self.fleet.last_text(system)
        if text:
            parts.append(repr(text))
        return ", ".join(parts)

    def _check_apart(self, when: str, systems: list[int]) -> None:
        d_safe = self.scenario.controller.d_safe
        x = self._positions(systems)
        for i in range(len(x)):
            for j in range(i + 1, len(x)):
                d = float(np.linalg.norm(x[i] - x[j]))
                if d < d_safe:
                    raise MissionError(f"{when}: vehicles {systems[i]} and {systems[j]} are {d:.2f} m apart, "
                                       f"under D_safe {d_safe:g} m; move them apart first")

    def _positions(self, systems: list[int], t: float | None = None) -> np.ndarray:
        vs = self.fleet.vehicles
        if t is None:
            return np.stack([vs[s].position for s in systems])
        return np.stack([vs[s].position_at(t) for s in systems])

    # ------------------------------------------------------------------ membership
    def _membership_changes(self, now: float) -> list[str]:
        """Losses and joins since the last horizon (one line each); late vehicles on their way up
        are advanced here, one take-off step per horizon."""
        f = self.formation
        assert f is not None
        changes = []
        for s in list(f.members):
            v = self.fleet.vehicles[s]
            if self._silent(v, now):
                lost = LostVehicle(s, v.last_heard or now, v.position.copy(), v.velocity.copy(), now)
                positions = {m: self.fleet.vehicles[m].position for m in f.members if m != s}
                text = f.lose(lost, positions)
                self._velocity.pop(s, None)
                self.outcome.losses.append((now - self.t0, s))
                changes.append(f"{text} (no heartbeat for {now - lost.last_heard:.1f} s; last at "
                               f"{_xyz(lost.position)}, kept clear of it)")
                if not f.members:
                    raise MissionError("every vehicle of the formation is lost")
        heard = {s for s in self.systems if self._heartbeat_since(s, now)}
        for s in self.systems:
            if s in f.members or s in self.joining or s not in heard:
                continue
            self.joining[s] = _TakeoffState()
            self.event(f"vehicle {s} heard: taking it up to join the formation")
            self._request_streams(s)
        alt = self._takeoff_altitude()
        for s, st in list(self.joining.items()):
            if s not in heard:
                continue
            if self.fleet.vehicles[s].position is None:
                continue
            self._takeoff_step(s, st, now, alt)
            if st.airborne:
                del self.joining[s]
                text = f.join(s)
                self.outcome.joins.append((now - self.t0, s))
                changes.append(text)
        return changes

    def _silent(self, v: Any, now: float) -> bool:
        """Lost: nothing at all from it for ``lost_after``. Heartbeats alone would not do: at 40 %
        loss six in a row go missing in about one flight in two (a vehicle wrongly dropped, its
        slot reassigned mid-manoeuvre); its 10 Hz telemetry does not fall silent for 3 s."""
        heard = v.last_heard if v.last_heard is not None else v.last_heartbeat
        return heard is None or now - heard > self.fleet.lost_after

    def _heartbeat_since(self, system: int, now: float) -> bool:
        """A recent heartbeat, and, for a vehicle declared lost, one that came after that."""
        v = self.fleet.vehicles[system]
        if v.last_heartbeat is None or now - v.last_heartbeat > self.fleet.lost_after:
            return False
        lost = self.formation.lost.get(system) if self.formation is not None else None
        return lost is None or v.last_heartbeat > lost.declared

    def _stale_keep_out(self, system: int, age: float) -> Obstacle:
        """Where a vehicle whose last fix is ``age`` seconds old can be: its last velocity held
        that long, plus braking-scale drift, round the dead-reckoned position."""
        v = self.fleet.vehicles[system]
        speed = float(np.linalg.norm(v.velocity))
        reach = speed * age + 0.5 * self.limits.accel_xy * age ** 2
        return Obstacle(tuple(float(c) for c in v.position), reach + 0.5 * self.scenario.controller.d_safe)

    def _extra_obstacles(self, now: float) -> tuple[Obstacle, ...]:
        """Lost vehicles (growing keep-outs) and vehicles on their way up to join."""
        d_safe = self.scenario.controller.d_safe
        f = self.formation
        obstacles = list(f.keep_outs(now, d_safe, self.limits.accel_xy)) if f is not None else []
        for s in self.joining:
            v = self.fleet.vehicles[s]
            if v.position is not None:
                obstacles.append(Obstacle(tuple(float(c) for c in v.position), 0.5 * d_safe + self.limits.speed_up))
        return tuple(obstacles)

    @staticmethod
    def _hovering_keep_out(position: np.ndarray, others: np.ndarray, d_safe: float) -> Obstacle:
        """A hovering vehicle as a keep-out for the planner: ``d_safe`` round it, less where a
        vehicle being planned is already closer (it must be free to move away)."""
        nearest = float(np.linalg.norm(others - position, axis=1).min()) if len(others) else math.inf
        return Obstacle(tuple(float(c) for c in position), max(0.0, min(0.5 * d_safe, nearest - 0.5 * d_safe - 0.05)))

    # ------------------------------------------------------------------ the closed loop
    def fly_rhc(self, systems: list[int], targets: np.ndarray, leader: int, config: RHCConfig,
                tolerance: float, phase: str, max_horizons: int) -> str:
        """Close the loop for ``systems`` (row i flies to ``targets[i]``; row ``leader`` leads):
        plan each horizon from telemetry, send only safe plans. Returns ``reached`` when the RMS
        error stayed under ``tolerance`` for ``options.hold`` seconds, ``changed`` when a vehicle
        was lost or joined (the caller assigns again), ``timeout`` after ``max_horizons``."""
        sc = self.scenario
        margin = self.options.separation_margin
        margin = 0.5 * config.d_safe if margin is None else float(margin)
        if config.d_safe > 0 and margin > 0:  # plan and check with room for the copters' lag
            config = replace(config, d_safe=config.d_safe + margin, d_com=max(config.d_com, config.d_safe + margin + 1e-6))
        ctl = RecedingHorizonController(targets, leader, config, seed=sc.seed, obstacles=sc.obstacles)
        self.targets_by_system = {s: targets[i] for i, s in enumerate(systems)}
        T = float(config.horizon)
        solve_est = 0.0
        start = self.clock.now()
        within_since: float | None = None
        next_plan = start
        best_error, progress_at, held_back, last_gate_note = math.inf, start, False, -5
        waiting: dict[int, int] = {}   # a deadlock's way out: vehicles held still (row) while ...
        mover: int | None = None       # ... this one (row) flies to its slot first
        turn: RecedingHorizonController | None = None   # (planning the others meanwhile)
        wait_until = math.inf
        if phase != "stage":
            self.priority = [systems[leader]] + [s for s in systems if s != systems[leader]]
        for k in range(max_horizons):
            self._window_min = math.inf
            decision: GateDecision | None = None
            self.pump(max(0.0, next_plan - self.clock.now()))
            now = self.clock.now()
            if self.formation is not None:
                changes = self._membership_changes(now)
                if changes:
                    for text in changes:
                        self.event(f"{phase}: {text}")
                    return "changed"
            ages = np.array([now - (self.fleet.vehicles[s].fix_time or -math.inf) for s in systems])
            x_now = self._positions(systems, now)
            emax, erms, _ = ctl.errors(x_now)
            if erms < tolerance:
                within_since = now if within_since is None else within_since
                if now - within_since >= self.options.hold:
                    self.stop_all()
                    self.event(f"{phase}: formation reached (RMS {erms:.3f} m, max {emax:.3f} m) after {k} horizons")
                    return "reached"
            else:
                within_since = None
            plan_sent, planned_min = False, math.nan
            t_solve = time.perf_counter()
            stale = np.flatnonzero(ages > self.options.max_fix_age)
            if stale.size == len(systems):
                self.stop_all()
                self.event(f"{phase}: telemetry {ages.min():.2f} s old or older from every vehicle; holding")
                solve_wall = 0.0
            else:
                # A vehicle whose position is too old is not planned for: it is told to stop and
                # kept clear of, as far as it could have gone since its last fix.
                obstacles = tuple(sc.obstacles) + self._extra_obstacles(now) + tuple(
                    self._stale_keep_out(systems[i], float(ages[i])) for i in stale)
                if stale.size:
                    self.event(f"{phase}: telemetry from vehicles {_ids([systems[i] for i in stale])} "
                               f"{ages[stale].max():.2f} s old: told to stop and kept clear of")
                # The planner sees each keep-out wider by the room the gate keeps for a copter's
                # tracking at full speed, so that it routes where the gate lets it fly.
                room = planning_room(self.limits.speed_xy)
                ctl.obstacles = tuple(Obstacle(o.center, o.radius + room) for o in obstacles)
                x_plan = self._positions(systems, now + solve_est)
                # Nothing goes out while the plan is made: send just before, so the gap in each
                # vehicle's stream is the plan time, not up to a period more.
                if self._velocity:
                    self._stream_setpoints()
                    self._next_setpoints = self.clock.now() + 1.0 / self.options.setpoint_rate
                if waiting:  # the others planned round the hovering ones (kept D_safe off), which stay still
                    active = [i for i in range(len(systems)) if i not in waiting.values()]
                    turn.obstacles = ctl.obstacles + tuple(self._hovering_keep_out(x_plan[i], x_plan[active], config.d_safe)
                                                           for i in waiting.values())
                    plan = turn.plan(x_plan[active])
                    velocities = np.zeros((1, len(systems), 3))
                    velocities[0][active] = turn.model.velocity(plan.inputs[:1])[0]
                else:
                    plan = ctl.plan(x_plan)
                    velocities = ctl.model.velocity(plan.inputs[:1])  # the station replans every T: only step 1 flies
                solve_wall = time.perf_counter() - t_solve
                velocities[0] = self.limits.shape(velocities[0], x_plan, targets)
                velocities[0][stale] = 0.0
                # The one gate between the planner and the wire: the plan held a horizon, then
                # braked, on the copters' predicted paths. What it lets through is what is sent.
                decision = self.guard(systems, velocities[0], (T,))
                planned_min = decision.least_distance
                if plan.refused:
                    self.outcome.plans_refused += 1
                    self.event(f"{phase}: the optimizer's plan was refused ({plan.proposed.describe()}); "
                               f"flying its safe fallback ({plan.fallback})")
                if decision.intervened:
                    held_back = held_back or bool(np.any(decision.levels >= BRAKE))
                    if k - last_gate_note >= 5:
                        last_gate_note = k
                        self.event(f"{phase}: safety gate {decision.describe(systems)}")
                # What the plan-time verdict lets through (checked held a whole horizon) is
                # streamed, each set through the fast layer again. Streaming the plan itself (only
                # the fast layer's short holds) let dense fleets finish sooner but flew a
                # 25-vehicle case into a breach (issue 15).
                self._velocity = {s: decision.velocities[i].copy() for i, s in enumerate(systems)}
                self._stream_setpoints()  # the new plan goes out at once; the schedule goes on
                plan_sent = True
            # Deadlock: no progress while the gate holds vehicles back. First the right of way
            # turns over (the vehicles held back go first) and the followers fly to their own
            # slots; if the fleet stalls again, one vehicle at a time (a turn ends at its slot or
            # after 2 x deadlock_after). Each step is an event and a line of the report.
            if mover is not None and (float(np.linalg.norm(x_now[mover] - targets[mover])) < max(tolerance, 0.25 * config.d_safe)
                                      or now > wait_until):
                self.event(f"{phase}: vehicle {systems[mover]} "
                           + ("is at its slot" if now <= wait_until else "had its turn")
                           + f"; vehicles {_ids(sorted(waiting))} go on")
                waiting, mover, wait_until, turn = {}, None, math.inf, None
                progress_at, best_error = now, math.inf
            if erms < best_error - 0.05 * max(tolerance, 1.0):  # progress (a relative rule, 2 %, declared spurious deadlocks)
                best_error, progress_at = erms, now
                self._held.clear()
            elif held_back and mover is None and not ctl.relative and now - progress_at > self.options.deadlock_after:
                # Still stuck with every vehicle flying to its own slot: one at a time. The held
                # vehicle farthest from its slot flies first; the others held back hover and
                # are kept clear of, until it is at its slot (or has had its turn).
                rows = [systems.index(s) for s in sorted(self._held) if s in systems] or list(range(len(systems)))
                far = np.linalg.norm(x_now - targets, axis=1)
                mover = max(rows, key=lambda i: far[i])
                waiting = {systems[i]: i for i in rows if i != mover and far[i] >= tolerance}
                active = [i for i in range(len(systems)) if i not in waiting.values()]
                turn = RecedingHorizonController(targets[active], active.index(mover), config, seed=sc.seed + k)
                turn.relative = False
                self.priority = [systems[mover]] + [s for s in self.priority if s != systems[mover]]
                wait_until = now + 2.0 * self.options.deadlock_after
                what = (f"{phase}: deadlock (RMS error {erms:.2f} m, no progress for {now - progress_at:.0f} s "
                        f"with the gate holding vehicles back): vehicle {systems[mover]} flies to its slot first; "
                        f"vehicles {_ids(sorted(waiting)) or 'none'} hover until it is there")
                self.outcome.deadlocks.append(what)
                self.event(what)
                progress_at, held_back, best_error = now, False, math.inf
                self._held.clear()
            elif held_back and mover is None and now - progress_at > self.options.deadlock_after:
                names = sorted(self._held) or ([systems[i] for i in decision.changed] if decision is not None else [])
                self.priority = names + [s for s in self.priority if s not in names]
                what = (f"{phase}: deadlock (RMS error {erms:.2f} m, no progress for {now - progress_at:.0f} s "
                        f"with the gate holding vehicles back): right of way given to vehicles {_ids(names) or 'none'}")
                if ctl.relative and len(systems) > 1:
                    # Followers chasing a held leader's offsets gather where it is stuck, in the
                    # way: from here every vehicle flies to its own slot.
                    ctl.relative = False
                    what += "; the followers now fly to their own slots, not to their offsets from the leader"
                self.outcome.deadlocks.append(what)
                self.event(what)
                progress_at, held_back, best_error = now, False, math.inf
                self._held.clear()
            solve_sim = solve_wall * self.clock.speedup
            solve_est = solve_sim if k == 0 else 0.7 * solve_est + 0.3 * solve_sim
            row = HorizonRow(
                phase=phase, index=k, time=now - start, error_rms=erms, error_max=emax,
                least_separation=self._window_min, planned_min_distance=planned_min,
                solve_time=solve_wall, compensation=solve_est, heard=len(self.fleet.heard(now)),
                fix_age_max=float(ages.max()), plan_sent=plan_sent,
            )
            self.outcome.rows.append(row)
            if self._on_horizon:
                self._on_horizon(row)
            next_plan = max(next_plan + T, self.clock.now())
        self.stop_all()
        self.event(f"{phase}: not reached within {max_horizons} horizons")
        return "timeout"

    def stage(self) -> None:
        """Fly to the scenario's starts, each vehicle to the nearest free start (collision free).
        Skipped when the vehicles were found already flying (a restarted ground station takes
        them as they are)."""
        if self.taken_as_they_are:
            self.event("staging skipped: the vehicles were already flying")
            return
        systems = self.present
        starts = np.asarray(self.scenario.starts, dtype=float)
        a = assign_targets(self._positions(systems), starts, "optimal")
        tol = self.options.stage_tolerance
        if rms_error(self._positions(systems), starts[a.slots]) < tol:
            self.event("vehicles already at their starts")
            return
        self.event("staging: flying to the scenario's starts")
        cfg = self.scenario.controller
        if self.fly_rhc(systems, starts[a.slots], 0, cfg, tol, "stage", max(60, cfg.max_horizons)) != "reached":
            raise MissionError(f"staging: the vehicles did not reach the scenario's starts (RMS tolerance {tol:g} m)")

    def reconfigure(self) -> None:
        """Assign and fly; a vehicle lost or joining ends the epoch and the assignment is solved again."""
        sc = self.scenario
        self.formation = f = Formation.of(sc, self.systems, self.present)
        tol = self.options.tolerance if self.options.tolerance is not None else sc.controller.error_tolerance
        horizons = self.options.max_horizons or max(30, sc.controller.max_horizons)
        self.outcome.reconfigure_started = self.clock.now() - self.t0
        result = "changed"
        for _epoch in range(4 * len(self.systems) + 1):
            targets, leader_row, a = f.assign(self._positions(f.members))
            self.outcome.assignment, self.outcome.targets = a.slots, targets
            self.event(f"assignment ({a.method}) for {f.describe()}: vehicles {_ids(f.members)} to slots "
                       f"{' '.join(str(f.slots[int(k)] + 1) for k in a.slots)}, total {a.total:.2f} m")
            result = self.fly_rhc(f.members, targets, leader_row, sc.controller, tol, "reconfigure", horizons)
            if result != "changed":
                break
        self.outcome.final_members = list(f.members)
        self.outcome.reconfigure_ended = self.clock.now() - self.t0
        self.outcome.reached = result == "reached"
        if self.outcome.reached:
            self.outcome.time_to_formation = self.outcome.reconfigure_ended - self.outcome.reconfigure_started - self.options.hold

    def _flying_now(self) -> list[int]:
        return self.formation.members if self.formation is not None else self.present

    def finish(self) -> None:
        members = self._flying_now()
        if self.options.land:
            now = self.clock.now()
            self._velocity = {}
            for s in members:
                self.tracker.send(s, commands.set_mode(LAND), now)
            self.event("landing")
            landed = self.wait_until(lambda: all(not self.fleet.vehicles[s].armed for s in members), 90.0)
            self.event("all vehicles landed and disarmed" if landed else "not every vehicle disarmed within 90 s of LAND")
        else:
            self.stop_all()
            self.pump(0.3)
            self.event("holding: setpoints stop, the vehicles hover on their guided timeout")
            self._velocity = {}

    def fly(self) -> FlightOutcome:
        """Every phase in order; a :class:`MissionError` ends the flight with ``outcome.failure`` set."""
        try:
            with threadpool_limits(limits=1):
                self.discover()
                self.take_off()
                if self.options.stage:
                    self.stage()
                self.reconfigure()
                self.finish()
        except MissionError as exc:
            self.outcome.failure = str(exc)
            self.event(f"failed: {exc}")
            if self._velocity:
                self.stop_all()
        self.close_breaches(self.clock.now())
        return self.outcome


@dataclass
class _TakeoffState:
    airborne: bool = False
    refusals: int = 0
    last_try: float = -math.inf


def _xyz(p: np.ndarray) -> str:
    return "(" + ", ".join(f"{c:.1f}" for c in p) + ")"


def rms_error(positions: np.ndarray, targets: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.sum((positions - targets) ** 2, axis=1))))


def _ids(systems: list[int]) -> str:
    return ", ".join(map(str, systems))


__all__ = ["FlightOutcome", "GroundStation", "HorizonRow", "MissionError", "StationOptions"]
