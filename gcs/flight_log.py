"""A flight as its .tlog tells it, and the metrics recomputed from the telemetry alone.

:func:`load_flight` decodes a .tlog (ours, MAVProxy's or QGroundControl's) with
:func:`mavlink_bridge.tlog.read_tlog` into a :class:`FlightLog`: who was on the link (system
ids, message counts and rates), a timeline (modes, arming, system status, commands and their
acks, data-stream requests, runs of setpoints, STATUSTEXTs) and each vehicle's position fixes.

:func:`flight_metrics` is the independent judge of a flight: it reads nothing but the log (never
the ground station's own bookkeeping).

* **Who counts.** A vehicle is a system id that sent GLOBAL_POSITION_INT from its autopilot
  (component 1), other than a ground station (system 255, or any system whose HEARTBEAT says
  MAV_TYPE_GCS). Fixes at exactly (0, 0) (no position yet) and repeats of the same
  ``time_boot_ms`` (one message logged twice) are dropped.
* **Frame.** lat/lon (1e-7 deg) and alt (mm AMSL) go through pymap3d via
  :class:`mavlink_bridge.frames.Site`: the scenario's site when a scenario is given (the
  scenario's z-up frame, its slots directly comparable), else a local east-north-up frame at
  the first fix of the log.
* **Least separation.** Each track is piecewise linear between its fixes; for every pair the
  relative position is linear between consecutive times of the union of their fix times (over
  the span both are known), so the exact minimum per interval is the closed form of
  :func:`gcs.rhc.cost.segment_distance_extremes`, and a D_safe breach is where that quadratic
  is below D_safe² (entry and exit times exact).
* **Formation** (given a scenario): its N vehicles are systems 1..N unless ``systems`` says
  otherwise. Final positions (each vehicle's last fix) are assigned to the slots optimally
  (:func:`gcs.assignment.optimal_assignment`); the error is the RMS over vehicles of the
  distance to the assigned slot. Between fix times it is the square root of a convex quadratic,
  so the time it falls below ``controller.error_tolerance`` for good is exact. Time to formation
  is counted from the first setpoint a ground station sent to one of those vehicles (or, with
  none in the log, from the first moment all of them have a fix). Final error: RMS and max at
  the last fixes.

Times in a :class:`FlightLog` and :class:`FlightMetrics` are seconds since the log's first
message (``FlightLog.t0``, seconds since the epoch).
"""

from __future__ import annotations

import math
import os
from collections import Counter, defaultdict
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Iterable, Sequence

import numpy as np

from gcs.assignment import distance_matrix, optimal_assignment
from gcs.errors import UserError
from gcs.rhc.cost import segment_distance_extremes
from mavlink_bridge.dialect import (
    GCS_SYSTEM_ID, IGNORE_ACCEL, IGNORE_POSITION, IGNORE_VELOCITY, IGNORE_YAW, IGNORE_YAW_RATE, MAV,
    mode_name,
)
from mavlink_bridge.frames import Site, ned_offset_geodetic, ned_to_enu
from mavlink_bridge.tlog import TlogStats, read_tlog

AUTOPILOT_COMPONENT = 1
SETPOINT_TYPES = ("SET_POSITION_TARGET_LOCAL_NED", "SET_POSITION_TARGET_GLOBAL_INT", "SET_ATTITUDE_TARGET")
SETPOINT_RUN_GAP = 2.0
"""Seconds without a setpoint after which the next one starts a new run in the timeline."""

_COPTER_TYPES = {
    getattr(MAV, n) for n in (
        "MAV_TYPE_QUADROTOR", "MAV_TYPE_COAXIAL", "MAV_TYPE_HELICOPTER", "MAV_TYPE_HEXAROTOR",
        "MAV_TYPE_OCTOROTOR", "MAV_TYPE_TRICOPTER", "MAV_TYPE_DODECAROTOR", "MAV_TYPE_DECAROTOR",
        "MAV_TYPE_GENERIC_MULTIROTOR",
    ) if hasattr(MAV, n)
}


REBOOT_MS = 10_000
"""A ``time_boot_ms`` this far behind a vehicle's last fix is a reboot, not a late fix."""


def enum_name(enum: str, value: int, strip: bool = False) -> str:
    """The dialect's name of ``value`` in ``enum`` (``MAV_CMD_COMPONENT_ARM_DISARM``), or the number;
    ``strip`` drops the enum's prefix (``CRITICAL`` for ``MAV_SEVERITY_CRITICAL``)."""
    entry = MAV.enums.get(enum, {}).get(int(value))
    if entry is None or entry.name.endswith("_ENUM_END"):
        return f"{enum}({int(value)})" if not strip else str(int(value))
    return entry.name[len(enum) + 1:] if strip and entry.name.startswith(enum + "_") else entry.name


# ----------------------------------------------------------------------------- data model
@dataclass(frozen=True)
class Event:
    """One line of the timeline."""

    t: float
    """Seconds since the log's first message."""
    system: int
    """The system it is about: the sender of a HEARTBEAT, ack or text; the target of a command."""
    kind: str
    """``mode``, ``arming``, ``status``, ``command``, ``ack``, ``request``, ``setpoints`` or ``text``."""
    text: str
    """One line for people (:attr:`who` names the systems)."""
    fields: dict[str, Any] = field(default_factory=dict)
    """The numbers behind it (command id, result, custom_mode, ...; ``from``: a sender)."""

    @property
    def who(self) -> str:
        """``"255 → 2"`` for what one system sent another, else ``"2"``."""
        return f"{self.fields['from']} → {self.system}" if "from" in self.fields else str(self.system)


@dataclass
class SystemSummary:
    """What one system id sent."""

    system: int
    role: str
    """``vehicle`` (sent an autopilot HEARTBEAT or positions), ``gcs`` or ``other``."""
    components: list[int]
    messages: int
    first: float
    last: float
    counts: dict[str, int]
    rates: dict[str, float]
    """Mean rate (Hz) of each message type over the time it was seen; 0 for a type seen once."""
    vehicle_type: str | None = None
    autopilot: str | None = None


@dataclass
class Fixes:
    """One vehicle's GLOBAL_POSITION_INT fixes, in time order."""

    t: np.ndarray
    lat: np.ndarray
    """Degrees."""
    lon: np.ndarray
    alt: np.ndarray
    """Metres above mean sea level."""
    relative_alt: np.ndarray
    """Metres above home."""

    def __len__(self) -> int:
        return int(self.t.size)


@dataclass
class FlightLog:
    """A decoded .tlog: systems, timeline and positions (times since ``t0``)."""

    path: Path | None
    t0: float
    """Seconds since the epoch of the first message."""
    duration: float
    stats: TlogStats
    systems: dict[int, SystemSummary]
    events: list[Event]
    fixes: dict[int, Fixes]
    """System id -> its autopilot's position fixes (ground stations never)."""
    gcs: set[int]
    """System ids of ground stations."""
    setpoint_times: dict[int, np.ndarray]
    """Target system -> times (since ``t0``) a ground station sent it a setpoint."""
    dropped_fixes: int = 0
    """GLOBAL_POSITION_INT left out: no position yet (lat = lon = 0) or logged twice."""

    @property
    def vehicles(self) -> list[int]:
        return sorted(s for s, v in self.systems.items() if v.role == "vehicle")

    def positions(self, site: Site | None = None) -> tuple[dict[int, tuple[np.ndarray, np.ndarray]], Site]:
        """Each vehicle's ``(t, xyz)`` in ``site``'s z-up frame (default: a local frame at the
        log's first fix, ground level there), and the site used."""
        if site is None:
            first = min(self.fixes.items(), key=lambda kv: kv[1].t[0], default=None)
            if first is None:
                return {}, Site(z0_height=0.0)
            f = first[1]
            site = Site(float(f.lat[0]), float(f.lon[0]), float(f.alt[0]), z0_height=0.0)
        out = {}
        for s, f in self.fixes.items():
            out[s] = (f.t, site.from_geodetic(f.lat, f.lon, f.alt).reshape(-1, 3))
        return out, site


# ----------------------------------------------------------------------------- loading
def load_flight(path: str | os.PathLike[str]) -> FlightLog:
    """Decode the .tlog at ``path``; UserError (one line) when it is missing or not a .tlog."""
    p = Path(path)
    if not p.exists():
        raise UserError(f"{p}: file not found")
    if p.is_dir():
        raise UserError(f"{p}: is a directory, not a .tlog")
    try:
        size = p.stat().st_size
    except OSError as exc:
        raise UserError(f"{p}: {exc.strerror or exc}") from None
    if size == 0:
        raise UserError(f"{p}: is empty, not a .tlog")
    stats = TlogStats()
    try:
        flight = flight_from_messages(read_tlog(p, stats), stats, path=p)
    except PermissionError:
        raise UserError(f"{p}: permission denied") from None
    if stats.messages == 0:
        raise UserError(f"{p}: not a .tlog: no MAVLink frame behind an 8-byte timestamp in its {size} bytes")
    return flight


def flight_from_messages(messages: Iterable[tuple[float, Any]], stats: TlogStats | None = None,
                         path: Path | None = None) -> FlightLog:
    """Build a :class:`FlightLog` from ``(t, message)`` pairs (``t`` seconds since the epoch)."""
    builder = _Builder()
    for t, msg in messages:
        builder.add(float(t), msg)
    return builder.finish(stats if stats is not None else TlogStats(messages=builder.n), path)


class _Builder:
    def __init__(self) -> None:
        self.n = 0
        self.t0: float | None = None
        self.t_last = 0.0
        self.counts: dict[int, Counter[str]] = defaultdict(Counter)
        self.first: dict[tuple[int, str], float] = {}
        self.last: dict[tuple[int, str], float] = {}
        self.components: dict[int, set[int]] = defaultdict(set)
        self.heartbeat: dict[int, tuple[int, int]] = {}  # system -> (type, autopilot)
        self.state: dict[int, tuple[int, bool, int]] = {}  # system -> (custom_mode, armed, system_status)
        self.events: list[Event] = []
        self.pending: dict[tuple[int, int], list[float]] = defaultdict(list)  # (target, command) -> send times
        self.setpoints: dict[tuple[int, int, str], list[tuple[float, Any]]] = defaultdict(list)
        self.fix_rows: dict[int, list[tuple[float, int, int, int, int]]] = defaultdict(list)
        self.fix_boot: dict[int, int] = {}
        self.gcs: set[int] = {GCS_SYSTEM_ID}
        self.dropped = 0
        self.text_chunks: dict[tuple[int, int], int] = {}  # (system, statustext id) -> event index

    def rel(self, t: float) -> float:
        return t - (self.t0 or 0.0)

    def add(self, t: float, msg: Any) -> None:
        kind = msg.get_type()
        if self.t0 is None:
            self.t0 = t
        self.n += 1
        self.t_last = max(self.t_last, t)
        src, comp = msg.get_srcSystem(), msg.get_srcComponent()
        self.counts[src][kind] += 1
        self.first.setdefault((src, kind), t)
        self.last[(src, kind)] = t
        self.components[src].add(comp)
        rt = self.rel(t)
        handler = getattr(self, "on_" + kind, None)
        if handler is not None:
            handler(rt, src, comp, msg)

    # -- messages
    def on_HEARTBEAT(self, t: float, src: int, comp: int, m: Any) -> None:
        if m.type == MAV.MAV_TYPE_GCS:
            self.gcs.add(src)
            return
        if comp != AUTOPILOT_COMPONENT or m.autopilot == MAV.MAV_AUTOPILOT_INVALID or src in self.gcs:
            return  # a camera, gimbal, companion computer or other peripheral
        self.heartbeat[src] = (m.type, m.autopilot)
        armed = bool(m.base_mode & MAV.MAV_MODE_FLAG_SAFETY_ARMED)
        new = (int(m.custom_mode), armed, int(m.system_status))
        old = self.state.get(src)
        self.state[src] = new
        if old is None or old[0] != new[0]:
            self.events.append(Event(t, src, "mode", f"mode {self.mode(src, new[0])}",
                                     {"custom_mode": new[0], "base_mode": int(m.base_mode)}))
        if old is None or old[1] != new[1]:
            self.events.append(Event(t, src, "arming", "armed" if armed else "disarmed", {"armed": armed}))
        if old is None or old[2] != new[2]:
            self.events.append(Event(t, src, "status", f"status {enum_name('MAV_STATE', new[2], strip=True)}",
                                     {"system_status": new[2]}))

    def mode(self, system: int, custom_mode: int) -> str:
        kind = self.heartbeat.get(system)
        if kind is None or (kind[1] == MAV.MAV_AUTOPILOT_ARDUPILOTMEGA and kind[0] in _COPTER_TYPES):
            return mode_name(custom_mode)
        return f"custom_mode {custom_mode}"

    def command(self, t: float, src: int, target: int, command: int, params: Sequence[float], via: str) -> None:
        name = enum_name("MAV_CMD", command)
        detail = _command_detail(command, params, lambda n: self.mode(target, n))
        self.pending[(target, command)].append(t)
        self.events.append(Event(t, target, "command", f"{name}{detail}",
                                 {"from": src, "command": command, "name": name,
                                  "params": [float(p) if math.isfinite(p) else None for p in params],
                                  "message": via}))

    def on_COMMAND_LONG(self, t: float, src: int, comp: int, m: Any) -> None:
        self.command(t, src, m.target_system, m.command,
                     (m.param1, m.param2, m.param3, m.param4, m.param5, m.param6, m.param7), "COMMAND_LONG")

    def on_COMMAND_INT(self, t: float, src: int, comp: int, m: Any) -> None:
        self.command(t, src, m.target_system, m.command, (m.param1, m.param2, m.param3, m.param4, m.x, m.y, m.z),
                     "COMMAND_INT")

    def on_COMMAND_ACK(self, t: float, src: int, comp: int, m: Any) -> None:
        if src in self.gcs:
            return
        name, result = enum_name("MAV_CMD", m.command), enum_name("MAV_RESULT", m.result)
        sent = None
        for key in ((src, m.command), (0, m.command)):
            times = self.pending.get(key)
            if times:
                sent = times.pop()
                times.clear()  # older unanswered repeats are answered by this ack too
                break
        after = f" ({(t - sent) * 1e3:.0f} ms after it was sent)" if sent is not None else " (no command seen)"
        self.events.append(Event(t, src, "ack", f"{name} → {result}{after}",
                                 {"command": int(m.command), "name": name, "result": int(m.result),
                                  "result_name": result, "sent": sent}))

    def on_SET_MODE(self, t: float, src: int, comp: int, m: Any) -> None:
        self.events.append(Event(t, m.target_system, "command",
                                 f"SET_MODE {self.mode(m.target_system, m.custom_mode)}",
                                 {"from": src, "custom_mode": int(m.custom_mode), "message": "SET_MODE"}))

    def on_REQUEST_DATA_STREAM(self, t: float, src: int, comp: int, m: Any) -> None:
        stream = enum_name("MAV_DATA_STREAM", m.req_stream_id)
        what = f"{stream} at {m.req_message_rate} Hz" if m.start_stop else f"stop {stream}"
        self.events.append(Event(t, m.target_system, "request", f"REQUEST_DATA_STREAM {what}",
                                 {"from": src, "stream": int(m.req_stream_id), "rate": int(m.req_message_rate),
                                  "start": bool(m.start_stop)}))

    def on_STATUSTEXT(self, t: float, src: int, comp: int, m: Any) -> None:
        text = m.text if isinstance(m.text, str) else m.text.decode("utf-8", "replace")
        text = text.rstrip("\x00")
        chunk_id, seq = getattr(m, "id", 0), getattr(m, "chunk_seq", 0)
        key = (src, chunk_id)
        if chunk_id and seq and key in self.text_chunks:  # MAVLink 2 long text, continued
            k = self.text_chunks[key]
            e = self.events[k]
            self.events[k] = Event(e.t, e.system, e.kind, e.text + text, {**e.fields, "text": e.fields["text"] + text})
            return
        severity = enum_name("MAV_SEVERITY", m.severity, strip=True)
        self.events.append(Event(t, src, "text", f"{severity}: {text}",
                                 {"severity": int(m.severity), "severity_name": severity, "text": text}))
        if chunk_id:
            self.text_chunks[key] = len(self.events) - 1

    def on_GLOBAL_POSITION_INT(self, t: float, src: int, comp: int, m: Any) -> None:
        if comp != AUTOPILOT_COMPONENT or src in self.gcs:
            return
        if m.lat == 0 and m.lon == 0:
            self.dropped += 1
            return
        last = self.fix_boot.get(src)
        if last is not None and m.time_boot_ms and last - REBOOT_MS < m.time_boot_ms <= last:
            # The same fix logged twice (heard on two links), or overtaken on the link: the
            # vehicle measured it before the one already taken, so it is not the newest position.
            self.dropped += 1
            return
        self.fix_boot[src] = m.time_boot_ms
        self.fix_rows[src].append((t, m.lat, m.lon, m.alt, m.relative_alt))

    def setpoint(self, t: float, src: int, comp: int, m: Any) -> None:
        if src in self.gcs:
            self.setpoints[(src, m.target_system, m.get_type())].append((t, m))

    on_SET_POSITION_TARGET_LOCAL_NED = on_SET_POSITION_TARGET_GLOBAL_INT = on_SET_ATTITUDE_TARGET = setpoint

    # -- the result
    def finish(self, stats: TlogStats, path: Path | None) -> FlightLog:
        t0 = self.t0 or 0.0
        events = list(self.events)
        setpoint_times: dict[int, list[float]] = defaultdict(list)
        for (src, target, kind), rows in self.setpoints.items():
            setpoint_times[target].extend(t for t, _ in rows)
            for run in _runs(rows, SETPOINT_RUN_GAP):
                events.append(_setpoint_event(src, target, kind, run))
        events.sort(key=lambda e: e.t)  # stable: same-time events keep their order

        fixes = {}
        for s, rows in self.fix_rows.items():
            a = np.array(rows, dtype=float)
            order = np.argsort(a[:, 0], kind="stable")
            a = a[order]
            fixes[s] = Fixes(a[:, 0], a[:, 1] * 1e-7, a[:, 2] * 1e-7, a[:, 3] * 1e-3, a[:, 4] * 1e-3)

        systems = {}
        for s in sorted(self.counts):
            counts = dict(sorted(self.counts[s].items()))
            first = min(self.first[(s, k)] for k in counts) - t0
            last = max(self.last[(s, k)] for k in counts) - t0
            rates = {}
            for k, c in counts.items():
                span = self.last[(s, k)] - self.first[(s, k)]
                rates[k] = (c - 1) / span if c > 1 and span > 0 else 0.0
            role = "gcs" if s in self.gcs else ("vehicle" if s in self.heartbeat or s in fixes else "other")
            hb = self.heartbeat.get(s)
            systems[s] = SystemSummary(
                system=s, role=role, components=sorted(self.components[s]), messages=sum(counts.values()),
                first=first, last=last, counts=counts, rates=rates,
                vehicle_type=enum_name("MAV_TYPE", hb[0], strip=True) if hb else None,
                autopilot=enum_name("MAV_AUTOPILOT", hb[1], strip=True) if hb else None,
            )
        return FlightLog(
            path=path, t0=t0, duration=self.t_last - t0 if self.n else 0.0, stats=stats, systems=systems,
            events=events, fixes={s: f for s, f in sorted(fixes.items())}, gcs=set(self.gcs),
            setpoint_times={s: np.sort(np.array(v)) for s, v in setpoint_times.items()},
            dropped_fixes=self.dropped,
        )


def _runs(rows: list[tuple[float, Any]], gap: float) -> list[list[tuple[float, Any]]]:
    runs: list[list[tuple[float, Any]]] = []
    for row in rows:
        if runs and row[0] - runs[-1][-1][0] <= gap:
            runs[-1].append(row)
        else:
            runs.append([row])
    return runs


def _command_detail(command: int, p: Sequence[float], mode: Any) -> str:
    if command == MAV.MAV_CMD_COMPONENT_ARM_DISARM:
        what = "arm" if p[0] >= 0.5 else "disarm"
        return f" ({what}{', forced' if int(p[1]) in (2989, 21196) else ''})"
    if command == MAV.MAV_CMD_DO_SET_MODE and int(p[0]) & MAV.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
        return f" ({mode(int(p[1]))})"
    if command == MAV.MAV_CMD_NAV_TAKEOFF:
        return f" (to {p[6]:g} m)"
    if command == MAV.MAV_CMD_SET_MESSAGE_INTERVAL:
        interval = f"{1e6 / p[1]:g} Hz" if p[1] > 0 else ("off" if p[1] < 0 else "default rate")
        cls = MAV.mavlink_map.get(int(p[0]))
        return f" ({cls.msgname if cls is not None else int(p[0])} at {interval})"
    shown = [f"param{k + 1}={v:g}" for k, v in enumerate(p) if v and math.isfinite(v)]
    return f" ({', '.join(shown)})" if shown else ""


def _type_mask_uses(mask: int) -> str:
    uses = [name for bits, name in ((IGNORE_POSITION, "position"), (IGNORE_VELOCITY, "velocity"),
                                    (IGNORE_ACCEL, "acceleration"), (IGNORE_YAW, "yaw"), (IGNORE_YAW_RATE, "yaw rate"))
            if (mask & bits) != bits]
    return " + ".join(uses) or "nothing"


def _setpoint_event(src: int, target: int, kind: str, run: list[tuple[float, Any]]) -> Event:
    t, m = run[0]
    span = run[-1][0] - t
    fields: dict[str, Any] = {"from": src, "message": kind, "count": len(run), "span": span}
    if kind == "SET_ATTITUDE_TARGET":
        detail = f"type_mask {m.type_mask}"
    else:
        frame = enum_name("MAV_FRAME", m.coordinate_frame, strip=True)
        detail = f"{frame}, type_mask {m.type_mask} ({_type_mask_uses(m.type_mask)})"
        if (m.type_mask & IGNORE_VELOCITY) != IGNORE_VELOCITY:
            detail += f", first v = ({m.vx + 0.0:g}, {m.vy + 0.0:g}, {m.vz + 0.0:g}) m/s"
        fields.update(frame=int(m.coordinate_frame), type_mask=int(m.type_mask))
    return Event(t, target, "setpoints", f"{len(run)} × {kind} over {span:.1f} s ({detail})", fields)


# ----------------------------------------------------------------------------- metrics
@dataclass(frozen=True)
class VehicleFixes:
    """How well one vehicle's position was known."""

    system: int
    fixes: int
    rate: float
    """Mean fixes per second over its span (0 with one fix)."""
    first: float
    last: float
    max_gap: float
    """Longest time between two consecutive fixes (s)."""


@dataclass(frozen=True)
class Breach:
    """An interval during which two vehicles were closer than D_safe."""

    pair: tuple[int, int]
    start: float
    end: float
    least: float
    time: float
    """When the least distance of the breach happened."""


@dataclass
class FlightMetrics:
    """What the telemetry says about a flight (times: seconds since the log's first message)."""

    frame: str
    site: Site
    vehicles: list[VehicleFixes]
    least_separation: float | None = None
    pair: tuple[int, int] | None = None
    time: float | None = None
    d_safe: float | None = None
    breaches: list[Breach] = field(default_factory=list)
    systems: list[int] = field(default_factory=list)
    """The scenario's vehicles (system ids, vehicle 1 first) found in the log."""
    missing: list[int] = field(default_factory=list)
    """The scenario's vehicles with no fix in the log."""
    assignment: dict[int, int] = field(default_factory=dict)
    """System id -> slot (1-based) its final position was assigned to."""
    error_tolerance: float | None = None
    formation_time: float | None = None
    """When the RMS slot error fell below the tolerance for good (None: it never did)."""
    start_time: float | None = None
    start_reason: str | None = None
    time_to_formation: float | None = None
    final_error_rms: float | None = None
    final_error_max: float | None = None

    @property
    def broke_d_safe(self) -> bool:
        return bool(self.breaches)

    @property
    def fix_counts(self) -> dict[int, int]:
        return {v.system: v.fixes for v in self.vehicles}

    @property
    def fix_rates(self) -> dict[int, float]:
        return {v.system: v.rate for v in self.vehicles}

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["site"] = asdict(self.site)
        d["broke_d_safe"] = self.broke_d_safe
        d["assignment"] = {str(k): v for k, v in self.assignment.items()}
        return d


def flight_metrics(flight: FlightLog, scenario: Any = None, *, systems: Sequence[int] | None = None,
                   d_safe: float | None = None) -> FlightMetrics:
    """Least separation (and which pair, when) over every vehicle of the log; given a scenario,
    D_safe breaches, time to formation and final error of its vehicles (``systems``: their
    system ids in the scenario's order, default 1..N). ``d_safe`` overrides the scenario's."""
    site = getattr(scenario, "site", Site()) if scenario is not None else None
    tracks, used = flight.positions(site)
    tracks = {s: _strictly_increasing(t, p) for s, (t, p) in tracks.items()}
    if scenario is not None:
        frame = (f"scenario {getattr(scenario, 'name', '')} site ({used.latitude:.7f}, {used.longitude:.7f}, "
                 f"{used.altitude:g} m AMSL, z = 0 at {used.z0_height:g} m), x east, y north, z up")
    elif tracks:
        frame = (f"local frame at the first fix ({used.latitude:.7f}, {used.longitude:.7f}, {used.altitude:g} m AMSL), "
                 "x east, y north, z up")
    else:
        frame = "no positions"
    if d_safe is None and scenario is not None:
        d_safe = float(scenario.controller.d_safe) if getattr(scenario.controller, "collisions", True) else None
    out = FlightMetrics(frame=frame, site=used, vehicles=[_vehicle_fixes(s, t) for s, (t, _) in tracks.items()],
                        d_safe=d_safe)

    limit = d_safe if d_safe is not None and d_safe > 0 else None
    best: tuple[float, tuple[int, int], float] | None = None
    ids = sorted(tracks)
    for i, a in enumerate(ids):
        for b in ids[i + 1:]:
            res = closest_approach(*tracks[a], *tracks[b], limit)
            if res is None:
                continue
            least, when, breaches = res
            if best is None or least < best[0]:
                best = (least, (a, b), when)
            out.breaches.extend(Breach((a, b), *iv) for iv in breaches)
    if best is not None:
        out.least_separation, out.pair, out.time = best
    out.breaches.sort(key=lambda br: (br.start, br.pair))

    if scenario is not None:
        _formation(out, flight, scenario, tracks, systems)
    return out


def _strictly_increasing(t: np.ndarray, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Keep the last fix of each time stamp (np.interp needs increasing times)."""
    if t.size < 2:
        return t, p
    keep = np.append(t[1:] != t[:-1], True)
    return t[keep], p[keep]


def _vehicle_fixes(system: int, t: np.ndarray) -> VehicleFixes:
    span = float(t[-1] - t[0])
    gap = float(np.diff(t).max()) if t.size > 1 else 0.0
    return VehicleFixes(system, int(t.size), (t.size - 1) / span if span > 0 else 0.0, float(t[0]), float(t[-1]), gap)


def _interp(t: np.ndarray, tk: np.ndarray, pk: np.ndarray) -> np.ndarray:
    return np.stack([np.interp(t, tk, pk[:, c]) for c in range(3)], axis=-1)


def _common_times(tracks: Sequence[tuple[np.ndarray, np.ndarray]]) -> np.ndarray | None:
    lo = max(float(t[0]) for t, _ in tracks)
    hi = min(float(t[-1]) for t, _ in tracks)
    if lo > hi:
        return None
    inside = [t[(t >= lo) & (t <= hi)] for t, _ in tracks]
    return np.unique(np.concatenate(inside + [np.array([lo, hi])]))


def closest_approach(ta: np.ndarray, pa: np.ndarray, tb: np.ndarray, pb: np.ndarray, limit: float | None = None
                     ) -> tuple[float, float, list[tuple[float, float, float, float]]] | None:
    """Exact least distance of two piecewise-linear tracks (times ``t*`` strictly increasing,
    points ``p*`` ``(k, 3)``) over the span both are known, when it happens, and the intervals
    closer than ``limit`` as (start, end, least, time of least); None if the spans do not meet."""
    t = _common_times([(ta, pa), (tb, pb)])
    if t is None:
        return None
    r = _interp(t, tb, pb) - _interp(t, ta, pa)
    if t.size == 1:
        d = float(np.linalg.norm(r[0]))
        return d, float(t[0]), ([(float(t[0]), float(t[0]), d, float(t[0]))] if limit is not None and d < limit else [])
    r0, w = r[:-1], np.diff(r, axis=0)  # r(s) = r0 + w s on s in [0, 1] of each interval
    dmin, _ = segment_distance_extremes(r0, w, 1.0)
    a = np.einsum("ij,ij->i", w, w)
    b = np.einsum("ij,ij->i", r0, w)
    c = np.einsum("ij,ij->i", r0, r0)
    with np.errstate(divide="ignore", invalid="ignore"):
        s_min = np.where(a > 0, np.clip(-b / a, 0.0, 1.0), 0.0)
    dt = np.diff(t)
    k = int(np.argmin(dmin))
    least, when = float(dmin[k]), float(t[k] + s_min[k] * dt[k])
    breaches: list[tuple[float, float, float, float]] = []
    if limit is not None:
        below = np.flatnonzero(dmin < limit)
        if below.size:
            D2 = limit * limit
            with np.errstate(divide="ignore", invalid="ignore"):
                root = np.sqrt(np.maximum(b[below] ** 2 - a[below] * (c[below] - D2), 0.0))
                moving = a[below] > 0
                s1 = np.where(moving, np.clip((-b[below] - root) / a[below], 0.0, 1.0), 0.0)
                s2 = np.where(moving, np.clip((-b[below] + root) / a[below], 0.0, 1.0), 1.0)
            starts = t[below] + s1 * dt[below]
            ends = t[below] + s2 * dt[below]
            prev = -2
            for j, kk in enumerate(below):
                tmin = float(t[kk] + s_min[kk] * dt[kk])
                if breaches and kk - 1 == prev and abs(breaches[-1][1] - starts[j]) <= 1e-9 * max(1.0, abs(starts[j])):
                    s, _, m, tm = breaches[-1]
                    breaches[-1] = (s, float(ends[j]), min(m, float(dmin[kk])), tm if m <= dmin[kk] else tmin)
                else:
                    breaches.append((float(starts[j]), float(ends[j]), float(dmin[kk]), tmin))
                prev = kk
    return least, when, breaches


def _formation(out: FlightMetrics, flight: FlightLog, scenario: Any, tracks: dict[int, tuple[np.ndarray, np.ndarray]],
               systems: Sequence[int] | None) -> None:
    slots = np.asarray(scenario.slots, dtype=float)
    n = int(scenario.n_vehicles)
    ids = [int(s) for s in systems] if systems is not None else list(range(1, n + 1))
    if not 1 <= len(ids) <= n:
        # Fewer is a formation that shrank (vehicles lost): they are judged in distinct slots.
        raise UserError(f"the scenario has {n} vehicles (slots) but {len(ids)} system ids were given")
    out.systems = [s for s in ids if s in tracks]
    out.missing = [s for s in ids if s not in tracks]
    out.error_tolerance = float(scenario.controller.error_tolerance)
    if not out.systems:
        return
    final = np.array([tracks[s][1][-1] for s in out.systems])
    assign = optimal_assignment(distance_matrix(final, slots)).slots
    out.assignment = {s: int(j) + 1 for s, j in zip(out.systems, assign)}
    target = slots[assign]
    err = np.linalg.norm(final - target, axis=1)
    out.final_error_rms = float(np.sqrt(np.mean(err ** 2)))
    out.final_error_max = float(err.max())

    chosen = [tracks[s] for s in out.systems]
    t = _common_times(chosen)
    if t is None:
        return
    e2 = np.zeros(t.size)  # one vehicle at a time: memory stays O(times)
    for (tk, pk), goal in zip(chosen, target):
        d = _interp(t, tk, pk) - goal
        e2 += np.einsum("ij,ij->i", d, d)
    e2 /= len(chosen)
    tol2 = out.error_tolerance ** 2
    above = np.flatnonzero(e2 >= tol2)
    if above.size == 0:
        out.formation_time = float(t[0])
    elif above[-1] < t.size - 1:
        # The last interval that starts at or above the tolerance ends below it: on it the
        # squared error is the convex quadratic A s² + 2 B s + e2[k], s in [0, 1].
        k = int(above[-1])
        ends = np.array([_interp(t[k:k + 2], tk, pk) - goal for (tk, pk), goal in zip(chosen, target)])  # (n, 2, 3)
        de = ends[:, 1] - ends[:, 0]
        A = float(np.mean(np.sum(de * de, axis=1)))
        B = float(np.mean(np.sum(ends[:, 0] * de, axis=1)))
        C = float(e2[k]) - tol2  # >= 0, and A + 2B + C < 0: one root in [0, 1)
        disc = math.sqrt(max(B * B - A * C, 0.0))
        s = C / (disc - B) if disc - B > 0 else 0.0
        out.formation_time = float(t[k] + min(max(s, 0.0), 1.0) * (t[k + 1] - t[k]))
    sent = [flight.setpoint_times[s] for s in out.systems if s in flight.setpoint_times and flight.setpoint_times[s].size]
    if sent:
        out.start_time, out.start_reason = float(min(x[0] for x in sent)), "first setpoint"
    else:
        out.start_time, out.start_reason = float(t[0]), "first moment every vehicle had a fix"
    if out.formation_time is not None:
        out.time_to_formation = max(0.0, out.formation_time - out.start_time)


def flight_summary(flight: FlightLog, metrics: FlightMetrics | None = None) -> dict[str, Any]:
    """Everything :func:`load_flight` and :func:`flight_metrics` found, as plain JSON data."""
    s = flight.stats
    return {
        "file": str(flight.path) if flight.path else None,
        "t0": flight.t0,
        "duration": flight.duration,
        "read": asdict(s),
        "systems": [asdict(v) for v in flight.systems.values()],
        "timeline": [asdict(e) for e in flight.events],
        "dropped_fixes": flight.dropped_fixes,
        "metrics": metrics.to_dict() if metrics is not None else None,
    }



def setpoint_rates(flight: FlightLog) -> dict[int, dict[str, float]]:
    """Per target system: setpoints received from a ground station per second over the span
    they were streamed (``rate``: (count − 1) / span), the longest gap between two, and the count."""
    out: dict[int, dict[str, float]] = {}
    for s, t in sorted(flight.setpoint_times.items()):
        if t.size < 2:
            continue
        span = float(t[-1] - t[0])
        out[s] = {"rate": (t.size - 1) / span if span > 0 else math.inf,
                  "max_gap": float(np.diff(t).max()), "count": int(t.size)}
    return out


# ----------------------------------------------------------------------------- setpoint audit
GUIDED_TIMEOUT = 3.0
"""Seconds ArduPilot Copter keeps flying the last GUIDED velocity or attitude target (then it
stops): the longest a setpoint can act when no other follows it."""
SETPOINT_VIOLATIONS = ("not_finite", "target", "bounds", "geofence")
"""What :func:`audit_setpoints` looks for: a used field that is NaN or infinite; a target that is
not one vehicle of the scenario (0, a foreign system); a velocity faster than the controller's
speed bound, a roll or pitch outside its angle bounds, a thrust outside [0, 1] or a quaternion
that is not a rotation; a setpoint that would take its vehicle outside the scenario's
state_bounds (or further out)."""
_GRAVITY = 9.80665
_SPEED_UP, _SPEED_DOWN = 2.5, 1.5
"""ArduPilot's WPNAV_SPEED_UP / WPNAV_SPEED_DN defaults: the climb and descent rates GUIDED reads
SET_ATTITUDE_TARGET's thrust 1 and 0 as (0.5 holds altitude)."""
_VELOCITY_FRAMES = {getattr(MAV, f"MAV_FRAME_{n}") for n in (
    "LOCAL_NED", "LOCAL_OFFSET_NED", "GLOBAL", "GLOBAL_INT", "GLOBAL_RELATIVE_ALT", "GLOBAL_RELATIVE_ALT_INT",
    "GLOBAL_TERRAIN_ALT", "GLOBAL_TERRAIN_ALT_INT")}
"""Frames whose velocity is north-east-down over the ground (the body frames turn with the vehicle)."""


@dataclass(frozen=True)
class SetpointViolation:
    """One setpoint that breaks a rule."""

    t: float
    """Seconds since the log's first message."""
    sender: int
    target: int
    message: str
    kind: str
    """One of :data:`SETPOINT_VIOLATIONS`."""
    reason: str


@dataclass
class SetpointAudit:
    """Every setpoint a ground station sent in a log, against one scenario's rules."""

    systems: list[int]
    checked: int = 0
    """Setpoints looked at (every SET_POSITION_TARGET_* and SET_ATTITUDE_TARGET from a ground station)."""
    by_message: dict[str, int] = field(default_factory=dict)
    violations: dict[str, int] = field(default_factory=lambda: {k: 0 for k in SETPOINT_VIOLATIONS})
    """Setpoints breaking each rule (one setpoint may break several)."""
    examples: list[SetpointViolation] = field(default_factory=list)
    """The first few of each kind, in time order."""
    speed_limit: float | None = None
    roll_bounds: tuple[float, float] | None = None
    pitch_bounds: tuple[float, float] | None = None
    state_bounds: list[list[float]] | None = None
    """The geofence (x, y, z rows of [min, max], scenario frame); None: no geofence to check."""
    sent_outside: dict[int, dict[str, int]] = field(default_factory=dict)
    """Every message (setpoint or not) a ground station addressed to a system outside the
    scenario, by target and type (:func:`addressed_outside`)."""
    geofence_unchecked: int = 0
    """Setpoints whose effect on the position could not be judged (a non-finite field, no fix of
    the vehicle yet, a body frame, terrain altitude, a local position with no origin in the log)."""

    @property
    def ok(self) -> bool:
        return not any(self.violations.values())

    @property
    def violated(self) -> int:
        return sum(self.violations.values())

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["ok"] = self.ok
        return d

    def describe(self) -> str:
        """One line: what was checked and what broke."""
        if not self.checked:
            return "no setpoints sent"
        fence = "no geofence (state_bounds) to check" if self.state_bounds is None else "inside the geofence"
        if self.ok:
            return (f"all {self.checked} setpoints finite, addressed to vehicles {_id_list(self.systems)}, within "
                    f"the input bounds and {fence}"
                    + (f" ({self.geofence_unchecked} not judged against the geofence)" if self.geofence_unchecked else ""))
        broken = ", ".join(f"{n} {k.replace('_', '-')}" for k, n in self.violations.items() if n)
        return f"{self.checked} setpoints, VIOLATIONS: {broken}"


def _id_list(ids: Sequence[int]) -> str:
    return ", ".join(map(str, ids)) or "none"


def audit_setpoints(flight: "FlightLog | str | os.PathLike[str]", scenario: Any, systems: Sequence[int] | None = None,
                    *, max_examples: int = 10) -> SetpointAudit:
    """Go over every setpoint a ground station sent in the log (SET_POSITION_TARGET_LOCAL_NED,
    SET_POSITION_TARGET_GLOBAL_INT, SET_ATTITUDE_TARGET from a system in ``flight.gcs``) and
    report each that breaks one of :data:`SETPOINT_VIOLATIONS`, for ``scenario``'s vehicles
    (``systems``: their ids, default 1..N).

    The geofence check moves the vehicle's logged position at the setpoint's time by what the
    setpoint asks for as long as it acts (until the next setpoint to it, at most
    :data:`GUIDED_TIMEOUT`): a velocity at that velocity; an attitude by the acceleration of its
    tilt from the velocity the vehicle last reported (GLOBAL_POSITION_INT), climbing at
    ArduPilot's default reading of thrust; a position is the point itself. Out of the box, or further out on an axis it is already out
    on, is a violation.
    """
    if not isinstance(flight, FlightLog):
        flight = load_flight(flight)
    if flight.path is None:
        raise ValueError("audit_setpoints needs a FlightLog read from a file (load_flight)")
    n = int(scenario.n_vehicles)
    ids = [int(s) for s in systems] if systems is not None else list(range(1, n + 1))
    if not 1 <= len(ids) <= n:
        # Fewer is a formation that shrank (vehicles lost): they are judged in distinct slots.
        raise UserError(f"the scenario has {n} vehicles (slots) but {len(ids)} system ids were given")
    cfg = scenario.controller
    bounds = cfg.input_bounds
    box = None if cfg.state_bounds is None else np.asarray(cfg.state_bounds, dtype=float)
    audit = SetpointAudit(
        systems=ids, speed_limit=float(max(abs(bounds.speed[0]), abs(bounds.speed[1]))),
        roll_bounds=tuple(map(float, bounds.roll)), pitch_bounds=tuple(map(float, bounds.pitch)),
        state_bounds=None if box is None else box.tolist(),
    )
    site = scenario.site
    tracks, _ = flight.positions(site)
    tracks = {s: _strictly_increasing(t, p) for s, (t, p) in tracks.items()}
    homes = {s: float(f.alt[0] - f.relative_alt[0]) for s, f in flight.fixes.items() if len(f)}
    members = set(ids)

    # The setpoints in time order, each with how long it acts (until the next one to its target).
    rows: list[tuple[float, int, Any]] = []
    origins: dict[int, list[tuple[float, tuple[float, float, float]]]] = defaultdict(list)
    reported: dict[int, list[tuple[float, int, int, int]]] = defaultdict(list)  # the velocity each fix reports
    outside: dict[int, Counter[str]] = defaultdict(Counter)
    for t, msg in read_tlog(flight.path):
        kind = msg.get_type()
        src = msg.get_srcSystem()
        if src in flight.gcs:
            target = getattr(msg, "target_system", None)
            if target and int(target) not in members:
                outside[int(target)][kind] += 1
            if kind in SETPOINT_TYPES:
                rows.append((t - flight.t0, src, msg))
        elif kind == "GLOBAL_POSITION_INT" and msg.get_srcComponent() == AUTOPILOT_COMPONENT and (msg.lat or msg.lon):
            reported[src].append((t - flight.t0, msg.vx, msg.vy, msg.vz))
        elif kind in ("GPS_GLOBAL_ORIGIN", "HOME_POSITION"):
            origins[src].append((t - flight.t0, (msg.latitude * 1e-7, msg.longitude * 1e-7, msg.altitude * 1e-3)))
    audit.sent_outside = {k: dict(v) for k, v in sorted(outside.items())}
    rows.sort(key=lambda r: r[0])
    velocities = {}
    for s, v in reported.items():
        a = np.array(v, dtype=float)
        velocities[s] = (a[:, 0], ned_to_enu(a[:, 1:] * 0.01))
    next_time: dict[int, float] = {}
    holds = [0.0] * len(rows)
    for k in range(len(rows) - 1, -1, -1):
        t, _, msg = rows[k]
        target = int(msg.target_system)
        holds[k] = min(next_time.get(target, math.inf) - t, GUIDED_TIMEOUT)
        next_time[target] = t

    shown: Counter[str] = Counter()
    for (t, src, msg), hold in zip(rows, holds):
        kind = msg.get_type()
        target = int(msg.target_system)
        audit.checked += 1
        audit.by_message[kind] = audit.by_message.get(kind, 0) + 1
        found: list[tuple[str, str]] = []
        if target not in members:
            found.append(("target", f"addressed to system {target}" + (" (broadcast)" if target == 0 else
                                                                       ", not a vehicle of the scenario")))
        if kind == "SET_ATTITUDE_TARGET":
            found += _attitude_findings(msg, audit)
            step = None if box is None else _attitude_step(msg, hold, velocities.get(target), t)
        else:
            found += _position_target_findings(msg, audit)
            step = None
        if box is not None and any(k == "not_finite" for k, _ in found):
            audit.geofence_unchecked += 1  # no displacement to judge
        elif box is not None:
            where = _position_at(tracks.get(target), t)
            if kind == "SET_ATTITUDE_TARGET":
                target_point = None if where is None or step is None else where + step
            else:
                target_point = _position_target_point(msg, hold, where, site, homes.get(target),
                                                      _origin_at(origins.get(target), t))
            if target_point is None or where is None:
                audit.geofence_unchecked += 1
            else:
                reason = _outside(box, where, target_point)
                if reason:
                    found.append(("geofence", reason))
        for k, reason in found:
            audit.violations[k] += 1
            if shown[k] < max_examples:
                shown[k] += 1
                audit.examples.append(SetpointViolation(t, src, target, kind, k, reason))
    audit.examples.sort(key=lambda v: v.t)
    return audit


def _position_at(track: tuple[np.ndarray, np.ndarray] | None, t: float) -> np.ndarray | None:
    """Where the fixes put the vehicle at ``t`` (None before its first fix)."""
    if track is None or track[0].size == 0 or t < track[0][0]:
        return None
    return _interp(np.array([t]), *track)[0]


def _origin_at(rows: list[tuple[float, tuple[float, float, float]]] | None, t: float) -> tuple[float, float, float] | None:
    """The vehicle's last EKF origin (or home) reported before ``t``."""
    best = None
    for when, origin in rows or ():
        if when <= t:
            best = origin
    return best


def _finite_fields(msg: Any, names: Iterable[str]) -> list[str]:
    bad = []
    for name in names:
        value = getattr(msg, name)
        values = value if isinstance(value, (list, tuple)) else [value]
        if not all(math.isfinite(float(v)) for v in values):
            bad.append(name)
    return bad


def _uses(mask: int, bits: int) -> bool:
    """A field group counts as used unless all its ignore bits are set (ArduPilot ignores a group
    once any bit is set; the audit is the stricter of the two)."""
    return (mask & bits) != bits


def _position_target_findings(msg: Any, audit: SetpointAudit) -> list[tuple[str, str]]:
    mask = int(msg.type_mask)
    names: list[str] = []
    if _uses(mask, IGNORE_POSITION) and msg.get_type() == "SET_POSITION_TARGET_LOCAL_NED":
        names += ["x", "y", "z"]
    elif _uses(mask, IGNORE_POSITION):
        names += ["alt"]
    if _uses(mask, IGNORE_VELOCITY):
        names += ["vx", "vy", "vz"]
    if _uses(mask, IGNORE_ACCEL):
        names += ["afx", "afy", "afz"]
    if _uses(mask, IGNORE_YAW):
        names.append("yaw")
    if _uses(mask, IGNORE_YAW_RATE):
        names.append("yaw_rate")
    bad = _finite_fields(msg, names)
    if bad:
        return [("not_finite", f"{', '.join(bad)} not finite")]
    out = []
    if _uses(mask, IGNORE_VELOCITY):
        speed = math.sqrt(msg.vx ** 2 + msg.vy ** 2 + msg.vz ** 2)
        limit = audit.speed_limit
        if limit is not None and speed > limit * (1 + 1e-6) + 1e-6:
            out.append(("bounds", f"speed {speed:.3f} m/s above the bound {limit:g} m/s"))
    return out


def _attitude_euler(q: Sequence[float]) -> tuple[float, float, float]:
    """(roll, pitch, yaw) of a unit quaternion (w, x, y, z), MAVLink's body-to-NED ZYX."""
    w, x, y, z = (float(c) for c in q)
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x))))
    yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return roll, pitch, yaw


def _attitude_findings(msg: Any, audit: SetpointAudit) -> list[tuple[str, str]]:
    mask = int(msg.type_mask)
    names = []
    if not mask & MAV.ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE:
        names.append("q")
    if not mask & MAV.ATTITUDE_TARGET_TYPEMASK_THROTTLE_IGNORE:
        names.append("thrust")
    for bit, name in ((MAV.ATTITUDE_TARGET_TYPEMASK_BODY_ROLL_RATE_IGNORE, "body_roll_rate"),
                      (MAV.ATTITUDE_TARGET_TYPEMASK_BODY_PITCH_RATE_IGNORE, "body_pitch_rate"),
                      (MAV.ATTITUDE_TARGET_TYPEMASK_BODY_YAW_RATE_IGNORE, "body_yaw_rate")):
        if not mask & bit:
            names.append(name)
    bad = _finite_fields(msg, names)
    if bad:
        return [("not_finite", f"{', '.join(bad)} not finite")]
    out = []
    if "q" in names:
        norm = math.sqrt(sum(float(c) ** 2 for c in msg.q))
        if abs(norm - 1.0) > 1e-3:
            out.append(("bounds", f"quaternion of norm {norm:.4f}, not a rotation"))
        else:
            roll, pitch, _ = _attitude_euler(msg.q)
            for name, value, (lo, hi) in (("roll", roll, audit.roll_bounds), ("pitch", pitch, audit.pitch_bounds)):
                if not lo - 1e-5 <= value <= hi + 1e-5:
                    out.append(("bounds", f"{name} {math.degrees(value):.2f} deg outside "
                                          f"[{math.degrees(lo):g}, {math.degrees(hi):g}] deg"))
    if "thrust" in names and not 0.0 <= float(msg.thrust) <= 1.0:
        out.append(("bounds", f"thrust {float(msg.thrust):g} outside [0, 1]"))
    return out


def _attitude_step(msg: Any, hold: float, velocity: tuple[np.ndarray, np.ndarray] | None, t: float) -> np.ndarray | None:
    """How far (scenario frame) an attitude setpoint moves its vehicle while it acts."""
    mask = int(msg.type_mask)
    if velocity is None or velocity[0].size == 0 or mask & MAV.ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE:
        return None
    norm = math.sqrt(sum(float(c) ** 2 for c in msg.q))
    if abs(norm - 1.0) > 1e-3:
        return None
    k = int(np.searchsorted(velocity[0], t, side="right")) - 1
    v = velocity[1][max(k, 0)]  # the velocity the vehicle last reported (fixes are stamped on arrival)
    roll, pitch, yaw = _attitude_euler(msg.q)
    # Thrust along body -z; level flight holds altitude, so the horizontal acceleration is
    # g times the thrust axis' horizontal part over its vertical part.
    cr, sr, cp, sp, cy, sy = math.cos(roll), math.sin(roll), math.cos(pitch), math.sin(pitch), math.cos(yaw), math.sin(yaw)
    up_n = -(cy * sp * cr + sy * sr)  # -(R e_z), north component
    up_e = -(sy * sp * cr - cy * sr)
    up_d = cp * cr
    a_n, a_e = _GRAVITY * up_n / max(up_d, 1e-6), _GRAVITY * up_e / max(up_d, 1e-6)
    thrust = 0.5 if mask & MAV.ATTITUDE_TARGET_TYPEMASK_THROTTLE_IGNORE else float(msg.thrust)
    climb = (thrust - 0.5) * 2 * (_SPEED_UP if thrust >= 0.5 else _SPEED_DOWN)
    step = np.array([v[0] * hold + 0.5 * a_e * hold ** 2, v[1] * hold + 0.5 * a_n * hold ** 2, climb * hold])
    return step


def _position_target_point(msg: Any, hold: float, where: np.ndarray | None, site: Site, home_alt: float | None,
                           origin: tuple[float, float, float] | None) -> np.ndarray | None:
    """The point (scenario frame) a SET_POSITION_TARGET_* takes its vehicle to while it acts, or None."""
    mask = int(msg.type_mask)
    frame = int(msg.coordinate_frame)
    global_int = msg.get_type() == "SET_POSITION_TARGET_GLOBAL_INT"
    if _uses(mask, IGNORE_POSITION):
        if global_int:
            lat, lon, alt = msg.lat_int * 1e-7, msg.lon_int * 1e-7, float(msg.alt)
            if frame in (MAV.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, MAV.MAV_FRAME_GLOBAL_RELATIVE_ALT):
                if home_alt is None:
                    return None
                alt += home_alt
            elif frame not in (MAV.MAV_FRAME_GLOBAL_INT, MAV.MAV_FRAME_GLOBAL):
                return None
            if not (-90 <= lat <= 90 and -180 <= lon <= 180):
                return np.full(3, math.inf)  # nowhere on Earth: outside any fence
            return site.from_geodetic(lat, lon, alt).reshape(3)
        ned = np.array([msg.x, msg.y, msg.z], dtype=float)
        if frame == MAV.MAV_FRAME_LOCAL_NED:
            if origin is None:
                return None
            lat, lon, alt = ned_offset_geodetic(ned, *origin)
            return site.from_geodetic(lat, lon, alt).reshape(3)
        if frame == MAV.MAV_FRAME_LOCAL_OFFSET_NED and where is not None:
            return where + ned_to_enu(ned)
        return None
    if _uses(mask, IGNORE_VELOCITY):
        if frame not in _VELOCITY_FRAMES or where is None:
            return None
        return where + ned_to_enu(np.array([msg.vx, msg.vy, msg.vz], dtype=float)) * hold
    return where  # acceleration or yaw alone: no displacement the audit can judge


def _outside(box: np.ndarray, start: np.ndarray, end: np.ndarray) -> str | None:
    """Why moving from ``start`` to ``end`` leaves the box ``(3, 2)`` (or goes further out), or None."""
    for axis, name in enumerate("xyz"):
        lo, hi = box[axis]
        if end[axis] > hi and end[axis] > start[axis]:
            return f"takes it to {name} = {end[axis]:.2f} m, above the geofence's {hi:g} m"
        if end[axis] < lo and end[axis] < start[axis]:
            return f"takes it to {name} = {end[axis]:.2f} m, below the geofence's {lo:g} m"
    return None


def addressed_outside(flight: "FlightLog | str | os.PathLike[str]", systems: Sequence[int]) -> dict[int, dict[str, int]]:
    """Messages a ground station of the log addressed to a system outside ``systems`` (a
    non-zero ``target_system`` of another id), by target and message type: what a station that
    drives only its scenario's vehicles never sends."""
    if not isinstance(flight, FlightLog):
        flight = load_flight(flight)
    if flight.path is None:
        raise ValueError("addressed_outside needs a FlightLog read from a file (load_flight)")
    members = {int(s) for s in systems}
    out: dict[int, Counter[str]] = defaultdict(Counter)
    for _, msg in read_tlog(flight.path):
        if msg.get_srcSystem() not in flight.gcs:
            continue
        target = getattr(msg, "target_system", None)
        if target and int(target) not in members:
            out[int(target)][msg.get_type()] += 1
    return {k: dict(v) for k, v in sorted(out.items())}
