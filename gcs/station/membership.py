"""Who is in the formation now: vehicles lost in flight and vehicles that join late.

The paper reconfigures because things go wrong: a member fails, a member is replaced. A
:class:`Formation` keeps, without any I/O, which of the scenario's vehicles fly in the formation
(its *members*), which slots they fill, who leads, and what became of the lost ones:

* a lost member leaves; its formation drops one slot by the scenario's rule
  (:attr:`gcs.scenario.Scenario.lost_slot`: the slot nearest its last position, or the one it
  was flying to; never the leader's slot); it stays an obstacle at its last known position with
  a keep-out that grows with the time since it was last heard (:meth:`LostVehicle.keep_out`);
* a lost leader hands over to the member nearest the leader's slot, and the references (eq. (16))
  are rebuilt around it;
* a vehicle that joins (late, or back from being lost) brings back the most recently dropped slot.

:meth:`Formation.assign` solves eqs. (21)-(23) again for the members over the slots in use.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from gcs.assignment import Assignment, assign_targets
from gcs.rhc.cost import Obstacle
from gcs.scenario import Scenario

GUIDED_TIMEOUT = 3.0
"""Seconds a copter keeps its last velocity before it stops by itself (ArduPilot's GUID_TIMEOUT)."""


@dataclass
class LostVehicle:
    system: int
    last_heard: float
    """Clock time of its last heartbeat."""
    position: np.ndarray
    """Last known position (scenario frame)."""
    velocity: np.ndarray
    """Last known velocity (scenario frame)."""
    declared: float
    """Clock time it was declared lost."""

    def keep_out(self, now: float, d_safe: float, accel: float) -> Obstacle:
        """A sphere round its last position that holds it wherever it can be by ``now``: it may
        have kept its last velocity for the guided timeout, then braked at ``accel`` to a stop;
        ``d_safe`` of unknown drift on top (wind, a failing copter), growing as ``accel t^2 / 4``.
        The obstacle's radius is that reach plus ``d_safe/2`` (the lost vehicle's own half), so
        the keep-out (radius + d_safe/2) keeps every member D_safe from anywhere it can be."""
        dt = max(0.0, now - self.last_heard)
        speed = float(np.linalg.norm(self.velocity))
        coast = speed * min(dt, GUIDED_TIMEOUT)
        tb = min(max(0.0, dt - GUIDED_TIMEOUT), speed / accel)
        brake = speed * tb - 0.5 * accel * tb ** 2
        drift = min(0.25 * accel * dt ** 2, d_safe)
        return Obstacle(tuple(float(c) for c in self.position), coast + brake + drift + 0.5 * d_safe)


@dataclass
class Formation:
    """The members (system ids, in the scenario's vehicle order) and the slots in use."""

    scenario: Scenario
    systems: list[int]
    """The scenario's vehicles: ``systems[i]`` is vehicle ``i``."""
    members: list[int] = field(default_factory=list)
    slots: list[int] = field(default_factory=list)
    """Indices of the scenario's slots the members fill (as many as members)."""
    leader: int | None = None
    """System id of the leader."""
    dropped: list[int] = field(default_factory=list)
    """Slots dropped by losses, the most recent last."""
    lost: dict[int, LostVehicle] = field(default_factory=dict)
    assigned: dict[int, int] = field(default_factory=dict)
    """System id -> slot index from the last :meth:`assign`."""

    @classmethod
    def of(cls, scenario: Scenario, systems: list[int], members: list[int]) -> "Formation":
        """The formation of ``members`` (a subset of ``systems``): fewer members than slots drop
        slots by the scenario's rule, from the end of the list."""
        f = cls(scenario, list(systems))
        f.members = [s for s in systems if s in members]
        f.leader = systems[scenario.leader] if systems[scenario.leader] in f.members else None
        f.slots = list(range(len(scenario.slots)))
        if f.leader is None and f.members:
            f.leader = f._nearest_member_to(f._leader_point(), f.members)
        while len(f.slots) > len(f.members):
            f.dropped.append(f.slots.pop(f._droppable_from_end()))
        return f

    # ------------------------------------------------------------------ queries
    @property
    def leader_slot(self) -> int | None:
        return self.scenario.leader_slot

    def _leader_point(self) -> np.ndarray:
        sc = self.scenario
        if sc.leader_slot is not None:
            return np.asarray(sc.slots[sc.leader_slot], dtype=float)
        return np.asarray(sc.starts[sc.leader], dtype=float)

    def _nearest_member_to(self, point: np.ndarray, members: list[int], positions: dict[int, np.ndarray] | None = None) -> int:
        if positions is None:
            positions = {s: np.asarray(self.scenario.starts[self.systems.index(s)], float) for s in members}
        return min(members, key=lambda s: float(np.linalg.norm(positions[s] - point)))

    def _droppable_from_end(self) -> int:
        for k in range(len(self.slots) - 1, -1, -1):
            if self.slots[k] != self.leader_slot:
                return k
        raise ValueError("no slot left to drop")

    def keep_outs(self, now: float, d_safe: float, accel: float) -> tuple[Obstacle, ...]:
        return tuple(v.keep_out(now, d_safe, accel) for v in self.lost.values())

    # ------------------------------------------------------------------ changes
    def lose(self, lost: LostVehicle, positions: dict[int, np.ndarray]) -> str:
        """Take ``lost.system`` out; returns what happened, in one line."""
        s = lost.system
        self.members.remove(s)
        self.lost[s] = lost
        what = [f"vehicle {s} lost"]
        if not self.members:
            return what[0] + "; no vehicle left in the formation"
        if s == self.leader:
            self.leader = self._nearest_member_to(self._leader_point(), self.members, positions)
            what.append(f"vehicle {self.leader} leads now")
        if self.scenario.lost_slot == "assigned" and s in self.assigned and self.assigned[s] != self.leader_slot:
            slot = self.assigned[s]
        elif self.scenario.lost_slot == "assigned" and self.leader in self.assigned:
            slot = self.assigned[self.leader]  # the lost leader's slot goes to the new leader
        else:
            candidates = [k for k in self.slots if k != self.leader_slot]
            slot = min(candidates, key=lambda k: float(np.linalg.norm(self.scenario.slots[k] - lost.position)))
        self.slots.remove(slot)
        self.dropped.append(slot)
        what.append(f"slot {slot + 1} dropped ({self.scenario.lost_slot} rule), {len(self.slots)} slots left")
        return "; ".join(what)

    def join(self, system: int) -> str:
        """Bring ``system`` in, with the most recently dropped slot; returns what happened."""
        self.lost.pop(system, None)
        self.members = [s for s in self.systems if s in self.members or s == system]
        if not self.dropped:
            raise ValueError(f"vehicle {system} joins but no slot is free")
        slot = self.dropped.pop()
        self.slots.append(slot)
        if self.leader is None:
            self.leader = system
        return f"vehicle {system} joins the formation; slot {slot + 1} back, {len(self.slots)} slots"

    def assign(self, positions: np.ndarray) -> tuple[np.ndarray, int, Assignment]:
        """Eqs. (21)-(23) for the members at ``positions`` (rows in :attr:`members` order) over the
        slots in use; the leader pinned to the leader's slot when the scenario fixes one.
        Returns the targets (row i: member i), the leader's row and the assignment."""
        sc = self.scenario
        slot_points = np.asarray(sc.slots, dtype=float)[self.slots]
        leader_row = self.members.index(self.leader)
        fixed = None
        if sc.leader_slot is not None and sc.leader_slot in self.slots:
            fixed = {leader_row: self.slots.index(sc.leader_slot)}
        method = sc.assignment if len(self.members) > 1 or sc.assignment == "optimal" else "optimal"
        a = assign_targets(positions, slot_points, method, fixed=fixed, seed=sc.seed)
        self.assigned = {s: self.slots[int(k)] for s, k in zip(self.members, a.slots)}
        return slot_points[a.slots], leader_row, a

    def describe(self) -> str:
        return (f"{len(self.members)} of {len(self.systems)} vehicles, leader {self.leader}, "
                f"slots {' '.join(str(k + 1) for k in sorted(self.slots))}")
