"""The output folder of ``formation simulate``: CSV tables, ``summary.json``/``summary.md`` and PNGs.

Files (every one written atomically: a temporary file in the same folder, then renamed; files
of the folder that are not in this list are never touched):

* ``horizons.csv`` — one row per horizon (:data:`HORIZON_COLUMNS`): ``horizon`` (1-based),
  ``time_s`` (simulated time at its end), ``best_cost`` (eq. (20): eq. (30) tracking +
  penalties), ``penalty`` (the eq. (20) penalty part), ``error_max_m``/``error_rms_m`` (max and
  RMS over vehicles of ``|x_i − target_i|`` after the horizon), ``relative_error_rms_m`` (RMS
  of the eq. (16) leader-relative errors), ``min_distance_m``/``max_distance_m`` (least and
  greatest pairwise distance during the horizon's segments, exact), ``compute_time_ms``,
  ``safety`` (``ok``: the optimizer's plan passed the hard D_safe check; ``modified``: it was
  refused and replaced by a safe one; ``unsafe``: no safe plan existed) and
  ``proposed_min_distance_m`` (the least distance the optimizer's own plan would have flown).
* ``trajectory.csv`` — long format: ``step`` (0 = start), ``time_s``, ``vehicle`` (1-based),
  ``x_m``, ``y_m``, ``z_m``.
* ``inputs.csv`` — the applied inputs: ``step`` (0-based; input ``step`` flies trajectory step
  ``step`` to ``step + 1``), ``time_s`` (its start), ``horizon`` (1-based), ``vehicle``, then
  one column per input component with its unit (``roll_rad``, ``pitch_rad``, ``yaw_rad``,
  ``v_B_mps`` for the attitude model; ``vx_mps``, ``vy_mps``, ``vz_mps`` for the velocity model, the
  velocity flown, i.e. the decision scaled down to the speed limit).
* ``summary.json`` — totals, ``safety`` (the flown path re-checked against D_safe and the
  keep-outs: ``ok``, every breach with its vehicles, interval, least distance; plans refused),
  assignment (1-based), settings, scenario name, seed, versions; non-finite numbers (e.g.
  ``d_com = inf``) are written as ``null``.
* ``summary.md`` — the same for a human, with the per-horizon table.
* ``trajectories_3d.png``, ``inputs.png``, ``distances.png``, ``convergence.png`` — see
  :mod:`gcs.plots`.
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
import platform
import uuid
from collections.abc import Callable, Iterable
from importlib import metadata
from pathlib import Path
from typing import Any

import numpy as np

from . import plots
from .simulate import SimulationResult

HORIZONS_CSV = "horizons.csv"
TRAJECTORY_CSV = "trajectory.csv"
INPUTS_CSV = "inputs.csv"
SUMMARY_JSON = "summary.json"
SUMMARY_MD = "summary.md"
FIGURES: dict[str, Callable[[SimulationResult], Any]] = {
    "trajectories_3d.png": plots.trajectories_figure,
    "inputs.png": plots.inputs_figure,
    "distances.png": plots.distances_figure,
    "convergence.png": plots.convergence_figure,
}

HORIZON_COLUMNS: tuple[tuple[str, str], ...] = (
    ("horizon", "horizon"),
    ("time_s", "t (s)"),
    ("best_cost", "best cost"),
    ("penalty", "penalty"),
    ("error_max_m", "error max (m)"),
    ("error_rms_m", "error RMS (m)"),
    ("relative_error_rms_m", "rel. error RMS (m)"),
    ("min_distance_m", "min dist (m)"),
    ("max_distance_m", "max dist (m)"),
    ("compute_time_ms", "compute (ms)"),
    ("safety", "plan"),
    ("proposed_min_distance_m", "proposed min (m)"),
)
"""``(CSV column, terminal header)`` of the per-horizon table, in order."""


# ----------------------------------------------------------------------------- tables
def horizon_rows(result: SimulationResult) -> list[dict[str, float | int | str]]:
    """The per-horizon table: one dict per horizon, keys = :data:`HORIZON_COLUMNS`' CSV names."""
    return [
        {
            "horizon": r.index + 1,
            "time_s": float(r.time),
            "best_cost": float(r.cost),
            "penalty": float(r.penalty),
            "error_max_m": float(r.error_max),
            "error_rms_m": float(r.error_rms),
            "relative_error_rms_m": float(r.relative_error_rms),
            "min_distance_m": float(r.min_distance),
            "max_distance_m": float(r.max_distance),
            "compute_time_ms": 1e3 * float(r.compute_time),
            "safety": r.safety,
            "proposed_min_distance_m": float(r.proposed_min_distance),
        }
        for r in result.rhc.horizons
    ]


def _horizon_of_steps(result: SimulationResult) -> np.ndarray:
    """``(H,)`` 1-based horizon that applied each step."""
    out = [r.index + 1 for r in result.rhc.horizons for _ in range(r.inputs.shape[0])]
    return np.asarray(out, dtype=int)


def _finite(x: Any) -> Any:
    """JSON-safe number: non-finite → None."""
    if x is None:
        return None
    x = float(x)
    return x if math.isfinite(x) else None


def _version(dist: str) -> str:
    try:
        return metadata.version(dist)
    except metadata.PackageNotFoundError:
        return "unknown"


def versions() -> dict[str, str]:
    """Versions of this package, Python and the numerical libraries."""
    return {
        "formation-gcs": _version("formation-gcs"),
        "python": platform.python_version(),
        "numpy": _version("numpy"),
        "scipy": _version("scipy"),
        "matplotlib": _version("matplotlib"),
    }


def summary_dict(result: SimulationResult) -> dict[str, Any]:
    """Everything ``summary.json`` holds (JSON-ready)."""
    sc, c, rhc, a = result.scenario, result.scenario.controller, result.rhc, result.assignment
    clearances = result.obstacle_clearances()
    return {
        "scenario": {
            "name": sc.name,
            "description": sc.description,
            "source": str(sc.source) if sc.source is not None else None,
            "n_vehicles": sc.n_vehicles,
            "leader": sc.leader + 1,
            "leader_slot": None if sc.leader_slot is None else sc.leader_slot + 1,
        },
        "seed": sc.seed,
        "overrides": result.overrides,
        "controller": {
            "model": c.model,
            "optimizer": c.optimizer,
            "optimizer_params": dict(c.optimizer_params),
            "pop_size": c.pop_size,
            "generations": c.generations,
            "horizon_s": c.horizon,
            "p": c.p,
            "m": c.m,
            "Q": list(c.Q),
            "collisions": c.collisions,
            "penalty_weight": c.penalty_weight,
            "d_safe_m": _finite(c.d_safe),
            "d_com_m": _finite(c.d_com),
            "error_tolerance_m": c.error_tolerance,
            "max_horizons": c.max_horizons,
            "warm_start": c.warm_start,
            "input_bounds": {ic.column: list(ic.bounds) for ic in result.input_components},
        },
        "assignment": {
            "method": a.method,
            "slots": [int(s) for s in a.one_based()],
            "slots_note": "slots[i] is the 1-based slot of vehicle i + 1 (eq. (21))",
            "total_distance_m": a.total,
        },
        "totals": {
            "converged": result.converged,
            "horizons": len(rhc.horizons),
            "steps": int(rhc.inputs.shape[0]),
            "time_to_formation_s": _finite(rhc.time_to_formation),
            "initial_error_rms_m": result.initial_error_rms,
            "final_error_rms_m": result.final_error_rms,
            "final_error_max_m": result.final_error_max,
            "distance_flown_m": rhc.distance_flown,
            "straight_line_distance_m": rhc.straight_line_distance,
            "distance_ratio": _finite(result.distance_ratio),
            "least_separation_m": _finite(rhc.least_separation),
            "greatest_separation_m": _finite(rhc.greatest_separation),
            "obstacles": [
                {"center_m": list(ob.center), "radius_m": ob.radius, "least_distance_to_centre_m": float(d)}
                for ob, d in zip(sc.obstacles, clearances)
            ],
            "total_compute_time_s": rhc.total_compute_time,
            "wall_time_s": result.wall_time,
        },
        "safety": safety_dict(result),
        "versions": versions(),
    }


def safety_dict(result: SimulationResult) -> dict[str, Any]:
    """``summary.json``'s ``safety``: the flown path re-checked exactly against the limits."""
    c, v, rhc = result.scenario.controller, result.safety, result.rhc
    return {
        "ok": result.safe,
        "d_safe_m": c.d_safe,
        "least_separation_m": _finite(v.least_distance),
        "least_separation_vehicles": None if v.pair is None else [v.pair[0] + 1, v.pair[1] + 1],
        "least_separation_time_s": v.time,
        "least_obstacle_clearance_m": _finite(v.obstacle_clearance),
        "breach_count": len(result.breaches),
        "breaches": [b.as_dict() for b in result.breaches],
        "plans_refused": rhc.refused_plans,
        "plans_unsafe": rhc.unsafe_plans,
        "note": "exact over the straight segments, recomputed from the trajectory; a breach is an "
                "interval where two vehicles were closer than D_safe or a vehicle was within "
                "radius + D_safe/2 of an obstacle's centre",
    }


def totals_lines(result: SimulationResult) -> list[str]:
    """The run's totals as short lines (terminal and ``summary.md``)."""
    sc, c, rhc, a = result.scenario, result.scenario.controller, result.rhc, result.assignment
    lines = []
    if result.breaches:
        pairs = sum(b.kind == "pair" for b in result.breaches)
        parts = [f"{pairs} of D_safe {c.d_safe:g} m (least separation {result.safety.least_distance:.4g} m)"] if pairs else []
        if len(result.breaches) > pairs:
            parts.append(f"{len(result.breaches) - pairs} of an obstacle keep-out")
        lines.append(f"SAFETY: {len(result.breaches)} breach{'es' if len(result.breaches) != 1 else ''}, "
                     f"{' and '.join(parts)}: this run is a failure")
    if result.converged:
        lines.append(f"converged: yes, time to formation {rhc.time_to_formation:g} s "
                     f"({len(rhc.horizons)} horizons), final RMS error {result.final_error_rms:.3g} m "
                     f"< tolerance {c.error_tolerance:g} m")
    else:
        lines.append(f"converged: no, after {len(rhc.horizons)} horizons the RMS error is "
                     f"{result.final_error_rms:.3g} m > tolerance {c.error_tolerance:g} m")
    lines.append(f"distance flown {rhc.distance_flown:.2f} m vs straight-line lower bound "
                 f"{rhc.straight_line_distance:.2f} m (ratio {result.distance_ratio:.3f})")
    least = result.safety.least_distance  # recomputed from the flown path
    versus = f"< D_safe {c.d_safe:g} m: BREACH" if least < c.d_safe else f"(D_safe {c.d_safe:g} m)"
    if c.collisions:
        lines.append(f"least separation {least:.4g} m {versus}, "
                     f"greatest {rhc.greatest_separation:.4g} m (D_com {c.d_com:g} m)")
    elif c.d_safe > 0:
        lines.append(f"least separation {least:.4g} m {versus}, greatest {rhc.greatest_separation:.4g} m "
                     f"(collision penalties off, D_safe enforced by the plan check)")
    else:
        lines.append(f"least separation {least:.4g} m, greatest "
                     f"{rhc.greatest_separation:.4g} m (collision penalties off, D_safe 0)")
    if rhc.refused_plans or rhc.unsafe_plans:
        lines.append(f"plans refused by the D_safe check: {rhc.refused_plans} of {len(rhc.horizons)} "
                     f"(replaced by safe ones), horizons with no safe plan: {rhc.unsafe_plans}")
    for k, (ob, d) in enumerate(zip(sc.obstacles, result.obstacle_clearances())):
        lines.append(f"obstacle {k + 1}: closest path {d:.3f} m from its centre (radius {ob.radius:g} m, "
                     f"clearance {d - ob.radius:.3f} m)")
    lines.append(f"compute time {rhc.total_compute_time:.2f} s ({c.optimizer}, pop {c.pop_size}, "
                 f"{c.generations} generations per horizon)")
    slots = " ".join(str(int(s)) for s in a.one_based())
    lines.append(f"assignment ({a.method}, vehicle i → slot): [{slots}], total distance {a.total:.3f} m")
    return lines


def summary_markdown(result: SimulationResult) -> str:
    """``summary.md``: the scenario, the totals and the per-horizon table."""
    sc = result.scenario
    out = [f"# Simulation of `{sc.name}`", ""]
    if sc.description:
        out += [sc.description, ""]
    out.append(f"{sc.n_vehicles} vehicles, leader {sc.leader + 1}, seed {sc.seed}"
               + (f", overrides: {result.overrides}" if result.overrides else ""))
    out += [""] + [f"- {line}" for line in totals_lines(result)] + [""]
    if result.breaches:
        out += ["## Safety breaches", ""] + [f"- SAFETY BREACH: {b.describe()}" for b in result.breaches] + [""]
    out.append("| " + " | ".join(h for _, h in HORIZON_COLUMNS) + " |")
    out.append("|" + "---|" * len(HORIZON_COLUMNS))
    for row in horizon_rows(result):
        out.append("| " + " | ".join(f"{row[k]:.4g}" if isinstance(row[k], float) else str(row[k])
                                     for k, _ in HORIZON_COLUMNS) + " |")
    v = versions()
    out += ["", "Versions: " + ", ".join(f"{k} {val}" for k, val in v.items()), ""]
    return "\n".join(out)


# ----------------------------------------------------------------------------- files
def _atomic_write(path: Path, write: Callable[[io.IOBase], None], binary: bool = False) -> Path:
    """Write ``path`` through a temporary file in the same folder, then rename it into place."""
    tmp = path.with_name(f".{path.name}.{os.getpid()}.{uuid.uuid4().hex[:8]}.tmp")
    try:
        if binary:
            with open(tmp, "xb") as fh:
                write(fh)
        else:
            with open(tmp, "x", newline="", encoding="utf-8") as fh:
                write(fh)
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return path


def _write_csv(path: Path, header: list[str], rows: Iterable[list[Any]]) -> Path:
    def write(fh: Any) -> None:
        w = csv.writer(fh)
        w.writerow(header)
        w.writerows(rows)

    return _atomic_write(path, write)


def write_horizons_csv(result: SimulationResult, path: Path) -> Path:
    """``horizons.csv``: one row per horizon (columns :data:`HORIZON_COLUMNS`, SI units)."""
    names = [k for k, _ in HORIZON_COLUMNS]
    return _write_csv(path, names, ([row[k] for k in names] for row in horizon_rows(result)))


def write_trajectory_csv(result: SimulationResult, path: Path) -> Path:
    """``trajectory.csv``: step, time_s, vehicle (1-based), x_m, y_m, z_m, start first."""
    traj, times = result.rhc.trajectory, result.step_times
    rows = (
        [k, float(times[k]), i + 1, *map(float, traj[k, i])]
        for k in range(traj.shape[0])
        for i in range(traj.shape[1])
    )
    return _write_csv(path, ["step", "time_s", "vehicle", "x_m", "y_m", "z_m"], rows)


def write_inputs_csv(result: SimulationResult, path: Path) -> Path:
    """``inputs.csv``: the applied input of every vehicle at every step, with units."""
    U, times, horizon = result.applied_inputs, result.step_times, _horizon_of_steps(result)
    header = ["step", "time_s", "horizon", "vehicle"] + [ic.column for ic in result.input_components]
    rows = (
        [k, float(times[k]), int(horizon[k]), i + 1, *map(float, U[k, i])]
        for k in range(U.shape[0])
        for i in range(U.shape[1])
    )
    return _write_csv(path, header, rows)


def write_summary_json(result: SimulationResult, path: Path) -> Path:
    """``summary.json``: the totals, the assignment and the settings (no NaN: null)."""
    text = json.dumps(summary_dict(result), indent=2, allow_nan=False) + "\n"
    return _atomic_write(path, lambda fh: fh.write(text))


def write_summary_markdown(result: SimulationResult, path: Path) -> Path:
    """``summary.md``: the totals and the assignment for a person to read."""
    text = summary_markdown(result)
    return _atomic_write(path, lambda fh: fh.write(text))


def write_figure(fig: Any, path: Path, dpi: int = 110) -> Path:
    """Save a :class:`matplotlib.figure.Figure` as PNG through the Agg canvas, atomically."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    FigureCanvasAgg(fig)
    return _atomic_write(path, lambda fh: fig.savefig(fh, format="png", dpi=dpi), binary=True)


def write_results(result: SimulationResult, out: str | os.PathLike[str]) -> list[Path]:
    """Every output file of a simulation into folder ``out`` (created if missing)."""
    folder = Path(out)
    folder.mkdir(parents=True, exist_ok=True)
    written = [
        write_horizons_csv(result, folder / HORIZONS_CSV),
        write_trajectory_csv(result, folder / TRAJECTORY_CSV),
        write_inputs_csv(result, folder / INPUTS_CSV),
        write_summary_json(result, folder / SUMMARY_JSON),
        write_summary_markdown(result, folder / SUMMARY_MD),
    ]
    for name, draw in FIGURES.items():
        written.append(write_figure(draw(result), folder / name))
    return written
