"""gcs.station.membership: slots dropped and brought back, leader hand-over, lost keep-outs."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from gcs.scenario import load_scenario
from gcs.station.membership import GUIDED_TIMEOUT, Formation, LostVehicle

NINE = load_scenario("table10-line-to-circle-9")
SYSTEMS = list(range(1, 10))
LEADER_SLOT = NINE.leader_slot  # the centre, slot 9 (index 8)


def _positions(f: Formation) -> dict[int, np.ndarray]:
    return {s: np.asarray(NINE.starts[s - 1], float) for s in f.members}


def _lost(system: int, at, velocity=(0.0, 0.0, 0.0), heard: float = 0.0) -> LostVehicle:
    return LostVehicle(system, heard, np.asarray(at, float), np.asarray(velocity, float), heard + 3.0)


def test_a_lost_member_drops_the_slot_nearest_its_last_position() -> None:
    f = Formation.of(NINE, SYSTEMS, SYSTEMS)
    assert f.slots == list(range(9)) and f.leader == 5
    slot1 = NINE.slots[0]  # (21.2, 21.2, 30)
    text = f.lose(_lost(2, slot1 + [0.5, 0.0, 0.0]), _positions(f))
    assert 2 not in f.members and 0 not in f.slots and f.dropped == [0]
    assert "vehicle 2 lost" in text and "slot 1 dropped" in text and "8 slots left" in text


def test_the_assigned_rule_drops_the_slot_it_was_flying_to() -> None:
    f = Formation.of(replace(NINE, lost_slot="assigned"), SYSTEMS, SYSTEMS)
    targets, leader_row, a = f.assign(np.asarray(NINE.starts, float))
    slot_of_7 = f.assigned[7]
    f.lose(_lost(7, NINE.slots[(slot_of_7 + 4) % 8]), _positions(f))  # far from its own slot
    assert slot_of_7 not in f.slots


def test_the_leader_slot_is_never_dropped_and_a_lost_leader_hands_over() -> None:
    f = Formation.of(NINE, SYSTEMS, SYSTEMS)
    text = f.lose(_lost(5, NINE.slots[LEADER_SLOT]), _positions(f))
    assert LEADER_SLOT in f.slots and f.leader != 5 and f.leader in f.members
    assert f"vehicle {f.leader} leads now" in text
    # the new leader is the member nearest the leader's slot (all start at z = 0 under it)
    d = {s: np.linalg.norm(NINE.starts[s - 1] - NINE.slots[LEADER_SLOT]) for s in f.members}
    assert d[f.leader] == min(d.values())
    targets, leader_row, _ = f.assign(np.asarray([NINE.starts[s - 1] for s in f.members], float))
    np.testing.assert_array_equal(targets[leader_row], NINE.slots[LEADER_SLOT])  # pinned there
    assert len(targets) == 8 and len({tuple(t) for t in targets}) == 8


def test_a_vehicle_that_joins_brings_the_last_dropped_slot_back() -> None:
    f = Formation.of(NINE, SYSTEMS, SYSTEMS)
    f.lose(_lost(3, NINE.slots[2]), _positions(f))
    f.lose(_lost(4, NINE.slots[5]), _positions(f))
    assert f.dropped == [2, 5]
    text = f.join(4)
    assert f.dropped == [2] and 5 in f.slots and f.members == [1, 2, 4, 5, 6, 7, 8, 9] and 4 not in f.lost
    assert "slot 6 back" in text


def test_starting_short_drops_slots_and_late_vehicles_fill_them() -> None:
    f = Formation.of(NINE, SYSTEMS, [1, 2, 3, 4, 5, 6, 7])
    assert len(f.slots) == 7 and LEADER_SLOT in f.slots and len(f.dropped) == 2
    f.join(8)
    f.join(9)
    assert sorted(f.slots) == list(range(9)) and f.members == SYSTEMS
    with pytest.raises(ValueError, match="no slot is free"):
        f.join(10)


def test_lost_keep_out_grows_with_time_and_stops_growing() -> None:
    lost = _lost(1, (0.0, 0.0, 30.0), velocity=(6.0, 0.0, 0.0), heard=10.0)
    radii = [lost.keep_out(10.0 + dt, 2.0, 2.5).radius for dt in np.linspace(0.0, 30.0, 61)]
    assert radii[0] == pytest.approx(1.0)  # d_safe/2: the vehicle's own half
    assert all(b >= a for a, b in zip(radii, radii[1:]))
    bound = 6.0 * GUIDED_TIMEOUT + 6.0 ** 2 / (2 * 2.5) + 2.0 + 1.0  # coast, brake, drift, own half
    assert radii[-1] == pytest.approx(bound)
    assert lost.keep_out(10.0 + 1.0, 2.0, 2.5).radius >= 6.0 * 1.0  # covers where it could be after 1 s
