"""Telemetry that is stale or impossible, end to end over loopback UDP: scripted vehicles send
the ground station (the real GroundStation, its Link and FleetState) a jump no copter can make
and a position that stops updating; the jump is set aside and reported, the vehicle whose
position went stale is told to stop while the others are planned for."""

from __future__ import annotations

import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from gcs.scenario import load_scenario
from gcs.station.clock import Clock
from gcs.station.mission import GroundStation
from mavlink_bridge.dialect import MAV, GUIDED
from mavlink_bridge.link import Link

sys.path.insert(0, str(Path(__file__).parent))
from small_flight import small_scenario  # noqa: E402

ARMED_GUIDED = MAV.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | MAV.MAV_MODE_FLAG_SAFETY_ARMED | MAV.MAV_MODE_FLAG_STABILIZE_ENABLED


class ScriptedVehicles:
    """Three 'vehicles' hovering at the scenario's starts: heartbeats at 1 Hz and fixes at 10 Hz,
    one Link (own address, own system id) each; ``jump`` and ``freeze`` script the faults."""

    def __init__(self, scenario, port: int) -> None:
        self.sc = scenario
        self.links = {s: Link(f"udpout:127.0.0.1:{port}", system=s, component=1) for s in (1, 2, 3)}
        self.jump: dict[int, float] = {}    # system -> metres east, once
        self.frozen: set[int] = set()       # systems whose fixes stop
        self.received: dict[int, list] = {s: [] for s in self.links}
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        t0, k = time.monotonic(), 0
        while not self._stop.is_set():
            boot_ms = int(1000 * (time.monotonic() - t0)) + 1000
            for s, link in self.links.items():
                if k % 10 == 0:
                    link.send(link.mav.heartbeat_encode(MAV.MAV_TYPE_QUADROTOR, MAV.MAV_AUTOPILOT_ARDUPILOTMEGA,
                                                        ARMED_GUIDED, GUIDED, MAV.MAV_STATE_ACTIVE))
                if s not in self.frozen:
                    p = np.asarray(self.sc.starts[s - 1], float) + np.array([self.jump.pop(s, 0.0), 0.0, 0.0])
                    lat, lon, alt = self.sc.site.to_geodetic(p)
                    link.send(link.mav.global_position_int_encode(
                        boot_ms, int(round(float(lat) * 1e7)), int(round(float(lon) * 1e7)), int(round(float(alt) * 1e3)),
                        int(round((float(alt) - self.sc.site.altitude) * 1e3)), 0, 0, 0, 0))
                for m in link.recv(0.0):
                    if m.get_type() == "SET_POSITION_TARGET_LOCAL_NED":
                        self.received[s].append(m)
            k += 1
            time.sleep(0.1)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(5.0)
        for link in self.links.values():
            link.close()


@pytest.fixture
def station_and_vehicles(tmp_path):
    sc = load_scenario(small_scenario(tmp_path))
    link = Link("udpin:127.0.0.1:0")
    vehicles = ScriptedVehicles(sc, link.local_address[1])
    station = GroundStation(link, sc, [1, 2, 3], clock=Clock(1.0))
    try:
        station.wait_until(lambda: station.fleet.have_positions(), 5.0)
        yield station, vehicles, sc
    finally:
        vehicles.close()
        link.close()


def test_an_impossible_jump_is_reported_and_never_reaches_the_fleet_state(station_and_vehicles) -> None:
    station, vehicles, sc = station_and_vehicles
    vehicles.jump[2] = 60.0  # 60 m in a tenth of a second
    seen = []
    for _ in range(20):
        station.pump(0.05)
        seen.append(float(station.fleet.vehicles[2].position[0]))
    assert max(abs(x - sc.starts[1][0]) for x in seen) < 0.05  # never took it
    assert station.fleet.vehicles[2].implausible_fixes == 1
    assert any("vehicle 2: impossible fix (a jump of 60" in text for _, text in station.outcome.events)


def test_a_vehicle_whose_position_goes_stale_is_told_to_stop_and_the_others_fly_on(station_and_vehicles) -> None:
    station, vehicles, sc = station_and_vehicles
    vehicles.frozen.add(3)  # its heartbeats go on, its position no longer updates
    station.pump(1.5)  # older than max_fix_age (1 s)
    station.formation = None
    result = station.fly_rhc([1, 2, 3], np.asarray(sc.slots, float), 1, sc.controller, 0.01, "test", 2)
    assert result == "timeout"
    assert any("telemetry from vehicles 3" in text and "told to stop" in text for _, text in station.outcome.events)
    station.pump(0.3)
    time.sleep(0.3)
    speeds = {s: [np.hypot(m.vx, m.vy) for m in vehicles.received[s][-10:]] for s in (1, 2, 3)}
    assert speeds[3] and max(speeds[3]) == 0.0, speeds[3]  # the stale one: stopped
    # vehicle 1, 10 m from the stale one, flies on to its slot; vehicle 2, 5 m from it, is inside
    # where the stale vehicle may be by now (its acceleration unknown for the fix's age: the
    # safety gate's margin) and is held there, braked, until the fix is fresh again
    assert max(speeds[1]) > 0.1 and max(speeds[2]) == 0.0
