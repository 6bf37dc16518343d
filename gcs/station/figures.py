"""Figures of a flight drawn from its telemetry (the .tlog), like ``formation simulate``'s:
the vehicles' paths (3-D and top view, Figs. 12-13) and the least pairwise distance over time
against D_safe (Fig. 17). Everything plotted is what the vehicles reported, not what was planned."""

from __future__ import annotations

from pathlib import Path
from typing import Any, Sequence

import numpy as np
from matplotlib.figure import Figure

from gcs.flight_log import load_flight
from gcs.plots import START_COLOR, TARGET_COLOR, _equal_box, vehicle_colors
from gcs.simulation_report import write_figure

FIGURES = ("flight_paths.png", "flight_separation.png")


def _common_grid(tracks: dict[int, tuple[np.ndarray, np.ndarray]], systems: Sequence[int], step: float):
    t0 = max(tracks[s][0][0] for s in systems)
    t1 = min(tracks[s][0][-1] for s in systems)
    if not t1 > t0:
        return None, None
    grid = np.arange(t0, t1, step)
    pos = np.stack([np.stack([np.interp(grid, tracks[s][0], tracks[s][1][:, k]) for k in range(3)], axis=1)
                    for s in systems], axis=1)
    return grid, pos


def paths_figure(tracks, systems: Sequence[int], scenario: Any) -> Figure:
    n = len(systems)
    colors = vehicle_colors(n, scenario.leader)
    fig = Figure(figsize=(14.0, 6.5), layout="constrained")
    ax3 = fig.add_subplot(1, 2, 1, projection="3d")
    top = fig.add_subplot(1, 2, 2)
    pts = [np.asarray(scenario.slots), np.asarray(scenario.starts)]
    for i, s in enumerate(systems):
        _, xyz = tracks[s]
        pts.append(xyz)
        label = f"UAV {i + 1} (sys {s})" + (" leader" if i == scenario.leader else "")
        ax3.plot(xyz[:, 0], xyz[:, 1], xyz[:, 2], color=colors[i], lw=1.2, label=label if n <= 12 else None)
        top.plot(xyz[:, 0], xyz[:, 1], color=colors[i], lw=1.2)
    for ax in (ax3,):
        ax.scatter(*np.asarray(scenario.starts).T, marker="*", s=60, color=START_COLOR, label="starts")
        ax.scatter(*np.asarray(scenario.slots).T, marker="o", s=40, facecolors="none", edgecolors=TARGET_COLOR, label="slots")
    top.scatter(*np.asarray(scenario.slots)[:, :2].T, marker="o", s=40, facecolors="none", edgecolors=TARGET_COLOR)
    top.scatter(*np.asarray(scenario.starts)[:, :2].T, marker="*", s=60, color=START_COLOR)
    _equal_box(ax3, np.concatenate(pts))
    ax3.set_xlabel("x east (m)"), ax3.set_ylabel("y north (m)"), ax3.set_zlabel("z up (m)")
    top.set_aspect("equal"), top.set_xlabel("x east (m)"), top.set_ylabel("y north (m)"), top.grid(alpha=0.3)
    ax3.legend(fontsize=7, loc="upper left")
    fig.suptitle(f"{scenario.name}: flown paths from GLOBAL_POSITION_INT")
    return fig


def separation_figure(tracks, systems: Sequence[int], scenario: Any, step: float = 0.05) -> Figure | None:
    grid, pos = _common_grid(tracks, systems, step)
    if grid is None or len(systems) < 2:
        return None
    d = np.linalg.norm(pos[:, :, None, :] - pos[:, None, :, :], axis=3)
    iu = np.triu_indices(len(systems), 1)
    pair = d[:, iu[0], iu[1]]
    fig = Figure(figsize=(10.0, 4.5), layout="constrained")
    ax = fig.add_subplot(1, 1, 1)
    ax.plot(grid - grid[0], pair.min(axis=1), color="tab:red", label="least pairwise distance")
    ax.plot(grid - grid[0], pair.max(axis=1), color="tab:blue", label="greatest pairwise distance")
    c = scenario.controller
    ax.axhline(c.d_safe, color="tab:red", ls="--", lw=1, label=f"D_safe {c.d_safe:g} m")
    if np.isfinite(c.d_com):
        ax.axhline(c.d_com, color="tab:blue", ls="--", lw=1, label=f"D_com {c.d_com:g} m")
    ax.set_xlabel("time (s, from when every vehicle reported)"), ax.set_ylabel("distance (m)")
    ax.set_yscale("log"), ax.grid(alpha=0.3), ax.legend(fontsize=8)
    ax.set_title(f"{scenario.name}: separation in the telemetry (interpolated every {step:g} s)")
    return fig


def write_flight_figures(tlog: Path, scenario: Any, systems: Sequence[int], folder: Path) -> list[Path]:
    flight = load_flight(tlog)
    tracks, _ = flight.positions(scenario.site)
    systems = [s for s in systems if s in tracks and len(tracks[s][0]) >= 2]
    if not systems:
        return []
    written = [write_figure(paths_figure(tracks, systems, scenario), folder / FIGURES[0])]
    fig = separation_figure(tracks, systems, scenario)
    if fig is not None:
        written.append(write_figure(fig, folder / FIGURES[1]))
    return written
