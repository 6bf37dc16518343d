"""Vehicles started at another speed-up than the ground station: their clocks (the time_boot of
their GLOBAL_POSITION_INT) run at another rate than the station's, which says so in one line
and stops before take-off; a simulator at the station's own speed-up that the machine cannot
keep up with is said, and flown. Over loopback UDP; every vehicle and station started here is
stopped here."""

from __future__ import annotations

import re
from contextlib import contextmanager

import pytest

from gcs.bench.station_runs import NINE, FleetGroups, Station, free_port
from gcs.flight_log import load_flight
from gcs.scenario import load_scenario, scenario_from_dict
from gcs.station.clock import Clock
from gcs.station.fleet_state import RATE_BAND, RATE_MIN_SECONDS
from gcs.station.launch import homes_under_starts
from gcs.station.mission import GroundStation, MissionError
from mavlink_bridge.dialect import MAV
from mavlink_bridge.frames import SITL_HOME
from mavlink_bridge.link import Link
from vehicle_sim import SimulatedFleet

LINE = re.compile(r"error: vehicle \d's clock runs (\d+\.\d+)x the ground station's.*: "
                  r"start the vehicles and the station at the same --speedup$")


def test_vehicles_at_speedup_4_against_a_station_at_1_are_told_and_nothing_takes_off(tmp_path) -> None:
    """``formation connect`` at --speedup 1, the vehicles at 4: one line, exit 1, within
    seconds and before anything is armed."""
    homes = homes_under_starts(load_scenario(NINE))
    port = free_port()
    groups = FleetGroups(homes, speedup=4.0)
    station = Station(port, tmp_path, speedup=1.0)
    try:
        groups.start(1, 9, port)
        code = station.finish(timeout=90.0)
    finally:
        groups.stop_all()
        station.kill()
    assert code == 1, "\n".join(station.lines[-30:])
    errors = [m for m in map(LINE.match, station.lines) if m]
    # 4x, or less when this busy machine slows the simulator (the estimate follows what its clock does)
    assert len(errors) == 1 and RATE_BAND[1] < float(errors[0].group(1)) <= 4.4, "\n".join(station.lines[-30:])
    assert "its SIM_SPEEDUP 4, the station's --speedup 1" in errors[0].group(0)
    flight = load_flight(tmp_path / "flight.tlog")
    # Told once it had the seconds of fixes it needs (RATE_MIN_SECONDS of the station's clock),
    # not after waiting out its 10 s, let alone 30 horizons: from the first fix in the .tlog to
    # the station's last frame (the slack is for a busy machine's scheduling).
    first_fix = min(float(f.t[0]) for f in flight.fixes.values())
    stopped = flight.systems[255].last
    assert RATE_MIN_SECONDS - 0.05 <= stopped - first_fix <= RATE_MIN_SECONDS + 3.0, stopped - first_fix
    take_off = {MAV.MAV_CMD_COMPONENT_ARM_DISARM, MAV.MAV_CMD_NAV_TAKEOFF}
    assert not [e.text for e in flight.events if e.kind == "command" and e.fields.get("command") in take_off]
    assert not [e.system for e in flight.events if e.kind == "arming" and e.fields["armed"]]
    assert not flight.setpoint_times  # nothing flown


ONE = scenario_from_dict({
    "name": "one-copter", "leader": 1, "seed": 0,
    "starts": {"kind": "explicit", "points": [[0.0, 0.0, 0.0]]},
    "targets": {"kind": "explicit", "points": [[0.0, 0.0, 10.0]]},
    "controller": {"error_tolerance": 0.5, "max_horizons": 5, "d_safe": 2.0, "d_com": 50.0, "penalty_weight": 1e4},
})


@contextmanager
def discovering(station_speedup: float, vehicle_speedup: float, **params: float):
    """A station (in this process, at ``station_speedup``) and one simulated copter (at
    ``vehicle_speedup``, its parameters ``params``) on loopback; yields the station and its events."""
    link = Link("udpin:127.0.0.1:0")
    fleet = SimulatedFleet([SITL_HOME], out=("127.0.0.1", link.local_address[1]), speedup=vehicle_speedup,
                           params=params or None)
    events: list[str] = []
    try:
        fleet.start()
        yield GroundStation(link, ONE, [1], clock=Clock(station_speedup), on_event=lambda t, text: events.append(text)), events
    finally:
        fleet.stop()
        link.close()


def test_vehicles_at_1_against_a_station_at_4_are_told_too() -> None:
    with discovering(4.0, 1.0) as (station, _), pytest.raises(MissionError) as caught:
        station.discover()
    line = str(caught.value)
    assert re.fullmatch(r"vehicle 1's clock runs 0\.2\dx the ground station's \(its SIM_SPEEDUP 1, the station's "
                        r"--speedup 4\): start the vehicles and the station at the same --speedup", line), line


def test_a_simulator_at_the_stations_speedup_that_runs_slow_is_said_and_flown() -> None:
    """Its SIM_SPEEDUP is the station's (4) but its clock runs at 2 (as when the machine cannot
    keep up): not a wrong --speedup, so the station says so and goes on."""
    with discovering(4.0, 2.0, SIM_SPEEDUP=4.0) as (station, events):
        station.discover()
    (said,) = [e for e in events if e.startswith("vehicle clocks run")]
    assert re.search(r"vehicles 1: 0\.\d\dx although at the station's --speedup 4: this machine cannot keep up", said), said


def test_a_fleet_at_the_stations_speedup_is_not_kept_waiting() -> None:
    """Told on about a second of its fixes (counted in fixes, not in seconds of a busy machine)."""
    with discovering(4.0, 4.0) as (station, _):
        fixes: dict[str, int] = {}
        station._on_event = lambda t, text: fixes.setdefault(text.split(":")[0], station.fleet.vehicles[1].fixes)
        station.discover()
    (said,) = [e for e in fixes if e.startswith("vehicle clocks run")]
    assert "although" not in said and "too few" not in said, said
    # Typically 5-8 fixes past the first; on a loaded machine the simulator's catch-up bursts
    # scatter them, and it takes longer, but nothing like the 10 s (100 fixes) the station waits at most.
    assert fixes[said] <= 30, (said, fixes[said])
