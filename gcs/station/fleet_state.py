"""Each vehicle's state, built from its telemetry, in the scenario's z-up frame.

Positions come from GLOBAL_POSITION_INT (the one report that puts vehicles with different EKF
origins in one frame), converted through the scenario's :class:`~mavlink_bridge.frames.Site`.
A vehicle is *heard* while its heartbeats keep coming (``lost_after`` seconds without one: lost).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from mavlink_bridge.dialect import mode_name
from mavlink_bridge.frames import Site, ned_to_enu
from mavlink_bridge.telemetry import Attitude, GlobalPosition, Heartbeat, HomePosition, ParamValue, StatusText, Telemetry


@dataclass
class VehicleState:
    system: int
    last_heartbeat: float | None = None
    mode: int | None = None
    armed: bool = False
    system_status: int | None = None
    position: np.ndarray | None = None
    """Scenario frame (m, z up)."""
    velocity: np.ndarray | None = None
    """Scenario frame (m/s, z up)."""
    fix_time: float | None = None
    relative_altitude: float | None = None
    yaw: float | None = None
    home: tuple[float, float, float] | None = None
    texts: list[tuple[float, int, str]] = field(default_factory=list)
    fixes: int = 0
    params: dict[str, float] = field(default_factory=dict)

    @property
    def mode_name(self) -> str:
        return mode_name(self.mode) if self.mode is not None else "?"

    def position_at(self, t: float) -> np.ndarray:
        """The last fix moved on by its velocity to time ``t`` (dead reckoning over the age of the fix)."""
        assert self.position is not None and self.velocity is not None and self.fix_time is not None
        return self.position + self.velocity * max(0.0, t - self.fix_time)


class FleetState:
    """The scenario's vehicles (system ids ``systems``), updated by :meth:`update`."""

    def __init__(self, systems: list[int], site: Site, *, lost_after: float = 3.0) -> None:
        self.systems = [int(s) for s in systems]
        self.site = site
        self.lost_after = float(lost_after)
        self.vehicles = {s: VehicleState(s) for s in self.systems}
        self.ignored: dict[int, int] = {}
        """Messages from systems not in the scenario, by system id."""

    def update(self, record: Telemetry, now: float) -> VehicleState | None:
        v = self.vehicles.get(record.system)
        if v is None:
            if not (isinstance(record, Heartbeat) and record.is_gcs):
                self.ignored[record.system] = self.ignored.get(record.system, 0) + 1
            return None
        if isinstance(record, Heartbeat):
            if record.component != 1 or record.is_gcs:
                return v
            v.last_heartbeat, v.mode, v.armed, v.system_status = now, record.custom_mode, record.armed, record.system_status
        elif isinstance(record, GlobalPosition):
            v.position = self.site.from_geodetic(record.latitude, record.longitude, record.altitude)
            v.velocity = ned_to_enu(np.asarray(record.velocity_ned))
            v.fix_time, v.relative_altitude = now, record.relative_altitude
            v.fixes += 1
        elif isinstance(record, Attitude):
            v.yaw = record.yaw
        elif isinstance(record, HomePosition):
            v.home = (record.latitude, record.longitude, record.altitude)
        elif isinstance(record, ParamValue):
            v.params[record.name] = record.value
        elif isinstance(record, StatusText):
            v.texts.append((now, record.severity, record.text))
        return v

    # ------------------------------------------------------------------ views
    def heard(self, now: float) -> list[int]:
        return [s for s, v in self.vehicles.items()
                if v.last_heartbeat is not None and now - v.last_heartbeat <= self.lost_after]

    def missing(self, now: float) -> list[int]:
        heard = set(self.heard(now))
        return [s for s in self.systems if s not in heard]

    def have_positions(self) -> bool:
        return all(v.position is not None for v in self.vehicles.values())

    def positions(self, t: float | None = None) -> np.ndarray:
        """``(N, 3)`` in system order; at ``t``, each fix dead-reckoned to that time."""
        if t is None:
            return np.stack([self.vehicles[s].position for s in self.systems])
        return np.stack([self.vehicles[s].position_at(t) for s in self.systems])

    def velocities(self) -> np.ndarray:
        return np.stack([self.vehicles[s].velocity for s in self.systems])

    def fix_ages(self, now: float) -> np.ndarray:
        return np.array([now - (self.vehicles[s].fix_time or -np.inf) for s in self.systems])

    def last_text(self, system: int) -> str | None:
        texts = self.vehicles[system].texts
        return texts[-1][2] if texts else None
