"""A short flight for the end-to-end tests of interrupts, foreign systems and the setpoint audit:
three simulated copters, 4 m up, to a triangle 6-10 m away, with a geofence; and
``formation run`` in its own process group (so that a test can kill it and everything it
started), its output read line by line."""

from __future__ import annotations

from pathlib import Path

from gcs.bench.station_runs import ChildCommand, free_port

SMALL_TOML = """
name = "small-3"
description = "3 vehicles 5 m apart, 4 m up, to a triangle 6-10 m north: a short flight for the tests"
seed = 3
assignment = "optimal"
leader = 2
starts = [[-5.0, 0.0, 0.0], [0.0, 0.0, 0.0], [5.0, 0.0, 0.0]]
targets = [[-4.0, 6.0, 0.0], [0.0, 10.0, 0.0], [4.0, 6.0, 0.0]]

[site]
origin = [-35.363261, 149.165230, 584.0]
z0_height = 4.0

[controller]
model = "velocity"
horizon = 1.0
collisions = true
d_safe = 2.0
d_com = 50.0
penalty_weight = 1e4
pop_size = 20
generations = 20
error_tolerance = 0.3
max_horizons = 30

[controller.state_bounds]
x = [-30.0, 30.0]
y = [-30.0, 30.0]
z = [-10.0, 20.0]
"""
SPEEDUP = 4.0


def small_scenario(folder: Path) -> Path:
    path = Path(folder) / "small-3.toml"
    path.write_text(SMALL_TOML)
    return path


free_udp_port = free_port


class FormationRun(ChildCommand):
    """``formation run`` as a child process leading its own process group (it and the simulator
    it starts); :meth:`close` kills whatever is left of that group."""

    def __init__(self, scenario: Path, out: Path, *extra: str, port: int = 0, speedup: float = SPEEDUP) -> None:
        super().__init__(["run", str(scenario), "--out", str(out), "--speedup", str(speedup), "--port", str(port),
                          "--arm-delay", "2", *extra], out, new_session=True)
