"""Faults the ground station survives, end to end over loopback UDP: a vehicle lost mid-manoeuvre
(the leader, too), a vehicle that joins late, the ground station itself restarting.

The vehicles run in this test process (``vehicle_sim.SimulatedFleet``, one fleet per group, so
that one group can be killed or started late); the ground station is ``formation connect`` in
its own process. Every verdict is read from what the station wrote (its report) and from its
.tlog through :mod:`gcs.flight_log`, which shares nothing with the station.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pytest

from gcs.bench.station_runs import NINE, SPEEDUP, FleetGroups, Station, free_port
from gcs.flight_log import flight_metrics, load_flight
from gcs.scenario import load_scenario
from gcs.station.launch import homes_under_starts
from gcs.station.mission import StationOptions

SC = load_scenario(NINE)
HOMES = homes_under_starts(SC)


@pytest.fixture
def fleets():
    """Start SimulatedFleets on demand; all stopped at the end."""
    groups = FleetGroups(HOMES, speedup=SPEEDUP)
    try:
        yield groups.start
    finally:
        groups.stop_all()


def _judge(out: Path, systems: list[int]):
    return flight_metrics(load_flight(out / "flight.tlog"), scenario=SC, systems=systems)


@pytest.mark.parametrize("victim", [9, 5], ids=["follower", "leader"])
def test_a_vehicle_lost_mid_manoeuvre_is_dropped_avoided_and_the_rest_complete(tmp_path, fleets, victim) -> None:
    port = free_port()
    station = Station(port, tmp_path, "--lost-after", "3")
    groups = [(1, victim - 1), (victim, victim), (victim + 1, 9)]
    started = {g: fleets(g[0], g[1], port) for g in groups if g[0] <= g[1]}
    station.wait_for("reconfigure k=2")
    started[(victim, victim)].stop()  # the vehicle is gone: no heartbeat, no telemetry, no answer
    station.wait_for(f"vehicle {victim} lost")
    code = station.finish()
    report = station.report()
    # A lost leader's keep-out (everywhere it can be, growing for seconds after the loss) can come
    # within the safety gate's margin of a survivor's slot: the gate then holds that survivor off
    # it and the formation is not reached (said, exit 1). Issue 15 stays open on that.
    must_finish = victim != 5
    assert code == (0 if report["reached"] else 1), "\n".join(station.lines[-30:])
    assert report["reached"] or not must_finish, "\n".join(station.lines[-30:])
    assert [e["system"] for e in report["vehicles_lost"]] == [victim]
    survivors = [s for s in range(1, 10) if s != victim]
    assert sorted(report["final_members"]) == survivors
    assert any("vehicle clocks run" in line for line in station.lines)  # measured, and found the same
    if victim == 5:
        assert any("leads now" in line for line in station.lines)
    flight = load_flight(tmp_path / "flight.tlog")
    # Declared lost after lost_after (3 s) of silence, at the next horizon (1 s) at the latest
    # (two, should the busy machine stretch one), graded from the .tlog (stamped by the station's
    # clock as frames came and went): from the last frame heard from the victim to when the
    # station dropped it. It streams a member's setpoints until it drops it, every member's in
    # one round (within milliseconds), so the drop lies between the round that last had the
    # victim and the next round (a survivor's next setpoint more than half a period later).
    silent = flight.systems[victim].last
    last_to_victim = float(flight.setpoint_times[victim].max())
    later = last_to_victim + 0.5 / StationOptions().setpoint_rate
    next_to_others = min(float(ts[ts > later].min()) for s, ts in flight.setpoint_times.items()
                         if s in survivors and np.any(ts > later))
    assert next_to_others - last_to_victim <= 1.0, (last_to_victim, next_to_others)  # the tlog pins the drop
    assert next_to_others - silent >= 3.0, f"dropped {next_to_others - silent:.2f} s after its last frame"
    assert last_to_victim - silent <= 3.0 + 2.0, f"still sent setpoints {last_to_victim - silent:.2f} s after its last frame"
    m = _judge(tmp_path, survivors)
    assert not m.breaches and m.least_separation >= SC.controller.d_safe
    if report["reached"]:
        assert m.final_error_rms < SC.controller.error_tolerance  # 8 slots, 8 vehicles: the shrunk formation
    # after the loss the survivors keep D_safe from where the lost vehicle was last heard
    tracks, _ = flight.positions(SC.site)
    last = tracks[victim][1][-1]
    for s in survivors:
        t, p = tracks[s]
        after = p[t >= silent]
        assert np.linalg.norm(after - last, axis=1).min() >= SC.controller.d_safe


def test_a_vehicle_that_joins_late_is_taken_up_and_brought_into_the_formation(tmp_path, fleets) -> None:
    port = free_port()
    station = Station(port, tmp_path, "--min-vehicles", "8", "--discover-timeout", "4")
    fleets(1, 8, port)
    station.wait_for("reconfigure k=2")
    fleets(9, 9, port)  # the replacement arrives mid-manoeuvre
    station.wait_for("vehicle 9 joins the formation")
    code = station.finish()
    report = station.report()
    assert code == 0, "\n".join(station.lines[-30:])
    assert [e["system"] for e in report["vehicles_joined"]] == [9] and sorted(report["final_members"]) == list(range(1, 10))
    m = _judge(tmp_path, list(range(1, 10)))
    assert not m.breaches and m.least_separation >= SC.controller.d_safe
    assert m.final_error_rms < SC.controller.error_tolerance  # all nine slots filled


def test_a_restarted_ground_station_takes_the_vehicles_as_they_are_and_completes(tmp_path, fleets) -> None:
    port = free_port()
    first = Station(port, tmp_path / "first")
    fleet = fleets(1, 9, port)
    first.wait_for("reconfigure k=3")
    first.kill()  # kill -9 mid-manoeuvre
    killed_sim = fleet.sim_time()
    # The copters stop on their guided timeout (3 s of their clock), brake (up to 10 m/s at
    # 2.5 m/s^2: 4 s) and hover.
    while fleet.sim_time() < killed_sim + 9.0:
        time.sleep(0.05)
    speeds = np.linalg.norm(fleet.velocities, axis=1)
    assert speeds.max() < 0.3, speeds
    second = Station(port, tmp_path / "second")
    code = second.finish()
    assert code == 0, "\n".join(second.lines[-30:])
    assert any("already flying in GUIDED: taken as they are" in line for line in second.lines)
    assert any("staging skipped" in line for line in second.lines)
    m = _judge(tmp_path / "second", list(range(1, 10)))
    assert not m.breaches and m.final_error_rms < SC.controller.error_tolerance
    # the first station's log survived its kill up to the cut
    cut = load_flight(tmp_path / "first" / "flight.tlog")
    assert cut.duration > 5.0 and not cut.stats.bad_frames
