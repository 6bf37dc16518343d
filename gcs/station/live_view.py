"""A live view of the fleet for a terminal (rich): one row per vehicle, refreshed as the
ground station reports events and horizons."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from rich.table import Table


def fleet_table(station: Any) -> Table:
    """Mode, arming, altitude, speed, distance to its slot and telemetry age of every vehicle."""
    now = station.clock.now()
    targets = station.targets_by_system
    table = Table(title=f"{station.scenario.name}: fleet", title_justify="left", box=None, pad_edge=False)
    for header in ("vehicle", "mode", "armed", "alt m", "speed m/s", "to slot m", "fix age s", "heard"):
        table.add_column(header, justify="right")
    for s in station.systems:
        v = station.fleet.vehicles[s]
        alt = f"{v.relative_altitude:.1f}" if v.relative_altitude is not None else "-"
        speed = f"{float(np.linalg.norm(v.velocity)):.1f}" if v.velocity is not None else "-"
        gap = "-"
        if s in targets and v.position is not None:
            gap = f"{float(np.linalg.norm(v.position - targets[s])):.2f}"
        age = f"{now - v.fix_time:.2f}" if v.fix_time is not None else "-"
        heard = v.last_heartbeat is not None and now - v.last_heartbeat <= station.fleet.lost_after
        lost = station.formation is not None and s in station.formation.lost
        table.add_row(str(s), v.mode_name, "yes" if v.armed else "no", alt, speed, gap, age,
                      "[red]lost[/red]" if lost else ("yes" if heard else "[red]no[/red]"))
    least = station.outcome.least_separation
    table.caption = (f"least separation so far {least:.2f} m (D_safe {station.scenario.controller.d_safe:g} m)"
                     if math.isfinite(least) else None)
    return table
