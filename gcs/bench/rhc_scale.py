"""``formation bench rhc --scale``: the controller's time per horizon at 100, 1000, 10 000 vehicles.

**The case** (:func:`scale_case`, :func:`scale_config`): N vehicles on a square grid at z = 0
(spacing 5 m, ``ceil(√N)`` a side, centred on the origin) fly to the same grid rotated 30° about
its centre and lifted 20 m, vehicle ``i`` to slot ``i`` (a rigid motion, so the end formation
keeps every spacing); the vehicle nearest the centre leads. Velocity model with Table 11's
15 m/s, AHPSODE (Table 9: F = 0.2) with pop 50 × 50 generations per 1-s horizon, p = m = 1,
collisions on: D_safe 2 m, D_com the larger of the 9-UAV case's 80 m and 1.1 × the grid's
diagonal (eq. (19) binds every pair: a fleet wider than D_com breaks it from the start, and its
exact penalty is then O(N²) per member); no state bounds (Table 11's ±100 m box cannot hold a
500 m grid); warm start; BLAS on one thread.

**A run** (one child process per N and pair search, so its memory peak is its own): the
controller (:class:`gcs.rhc.RecedingHorizonController`) plans the first horizon from the grid
(not timed: its warm start has no previous plan), flies its step, then plans and flies
``horizons`` more, each warm-started by the last. Shown: the median over those of the wall and
CPU seconds of ``plan`` (the cost's set-up with its candidate pairs, the 51 population
evaluations and the optimizer, the safety check), next to the target; the same with
``pair_search="all"`` (every pair built, then filtered: the path before candidate pairs) where
affordable, as a ratio; the fitted growth exponent (least squares of log time on log N); the
peak resident memory (``ru_maxrss``) and its growth over the child's own after its imports;
the candidate pairs of the timed horizons' first cost and the groups they form (vehicles in
different groups share no pair: the sub-problems a cluster could solve apart); the least
separation of every flown segment (exact) against D_safe. A run below D_safe is printed in
red and makes ``formation bench rhc`` exit 1.
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
from rich.console import Console
from rich.table import Table

from ..errors import UserError

SCALE_COUNTS = (100, 1000, 10_000)
TARGETS = {100: 0.05, 1000: 0.5, 10_000: 5.0}
"""Seconds per horizon the issue asks for (on this 2-core machine, one BLAS thread)."""

ALL_PAIRS_MAX = 1000
"""Largest N also run with ``pair_search="all"`` (10 000 vehicles: 5·10⁷ pairs, gigabytes)."""

SPACING, ANGLE, LIFT = 5.0, math.radians(30.0), 20.0
D_SAFE, D_COM_MIN = 2.0, 80.0


# ---------------------------------------------------------------------------- the case
def scale_case(n: int, spacing: float = SPACING) -> tuple[np.ndarray, np.ndarray, int]:
    """``(starts, targets, leader)``: the grid, the rotated lifted grid, the central vehicle."""
    if n < 2:
        raise UserError(f"the scale benchmark needs at least 2 vehicles, got {n}")
    if not (math.isfinite(spacing) and spacing > 0):
        raise UserError(f"--scale-spacing must be a positive number of metres, got {spacing}")
    side = math.ceil(math.sqrt(n))
    k = np.arange(n)
    xy = np.stack([k % side, k // side], axis=1).astype(float) * spacing
    xy -= 0.5 * (xy.min(axis=0) + xy.max(axis=0))
    c, s = math.cos(ANGLE), math.sin(ANGLE)
    starts = np.column_stack([xy, np.zeros(n)])
    targets = np.column_stack([xy @ np.array([[c, s], [-s, c]]), np.full(n, LIFT)])
    return starts, targets, int(np.argmin(np.linalg.norm(xy, axis=1)))


def scale_config(starts: np.ndarray, pair_search: str = "tree"):
    """The controller of the scale case (module docstring)."""
    from ..rhc import RHCConfig

    diagonal = float(np.linalg.norm(np.ptp(starts, axis=0)))
    return RHCConfig(model="velocity", pop_size=50, generations=50, d_safe=D_SAFE,
                     d_com=max(D_COM_MIN, 1.1 * diagonal), collisions=True, state_bounds=None,
                     warm_start=True, blas_threads=1, pair_search=pair_search)


# ---------------------------------------------------------------------------- the runs
@dataclass
class ScaleRow:
    n: int
    pair_search: str
    wall: float
    """Median wall seconds per timed horizon."""
    cpu: float
    """Median CPU seconds per timed horizon (the child is single-threaded: an idle core's time)."""
    horizons: int
    """Horizons timed."""
    peak_mb: float
    """Peak resident memory of the run's process (MB)."""
    base_mb: float
    """... after its imports, before the case (MB)."""
    least: float
    """Least separation over every flown segment, warm-up included (m, exact)."""
    d_safe: float
    pairs: int
    """Candidate pairs (D_safe and D_com) of the first timed horizon's cost."""
    com_pairs: int
    groups: int
    """Connected components of those pairs (vehicles in different ones share no pair)."""
    refused: int
    """Horizons whose optimizer plan the safety check replaced."""
    load: tuple[float, float]
    """1-minute load average before and after the run."""

    @property
    def target(self) -> float | None:
        return TARGETS.get(self.n)

    @property
    def safe(self) -> bool:
        return self.least >= self.d_safe


def _child_main() -> None:
    """Entry of a run's child process: the spec as JSON in argv[1]; one ``step`` line per
    horizon and a ``result`` line on stdout."""
    import resource

    from ..rhc import HorizonCost, RecedingHorizonController, pairwise_extremes
    from ..rhc.pairs import components

    spec = json.loads(sys.argv[1])
    base = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    n, search, horizons = int(spec["n"]), str(spec["pair_search"]), int(spec["horizons"])
    starts, targets, leader = scale_case(n, float(spec["spacing"]))
    cfg = scale_config(starts, search)
    ctl = RecedingHorizonController(targets, leader, cfg, seed=int(spec["seed"]))
    T, x, least = cfg.horizon, starts, math.inf
    walls, cpus, pairs, com, groups, refused = [], [], 0, 0, 0, 0
    for k in range(1 + horizons):
        if k == 1:  # the first timed horizon's candidate pairs (not timed)
            cost = HorizonCost(ctl.model, x, targets, leader, horizon=T, d_safe=cfg.d_safe, d_com=cfg.d_com,
                               state_bounds=None, pair_search=search)
            pairs, com = cost.safe_pairs[0].size + cost.com_pairs[0].size, cost.com_pairs[0].size
            groups = components(n, [cost.safe_pairs, cost.com_pairs])[0]
            del cost
        w0, c0 = time.perf_counter(), time.process_time()
        plan = ctl.plan(x)
        wall, cpu = time.perf_counter() - w0, time.process_time() - c0
        if k:
            walls.append(wall)
            cpus.append(cpu)
            refused += plan.refused
        _, v, _ = ctl.applied(x, plan)[0]  # through the safety gate, as run_rhc
        least = min(least, pairwise_extremes(x, v, T, search)[0])
        x = x + T * v
        print("step", json.dumps({"k": k, "wall": wall}), flush=True)
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    print("result", json.dumps({
        "wall": float(np.median(walls)), "cpu": float(np.median(cpus)), "horizons": horizons,
        "peak_mb": peak, "base_mb": base, "least": least, "d_safe": cfg.d_safe, "pairs": int(pairs),
        "com_pairs": int(com), "groups": int(groups), "refused": int(refused),
    }), flush=True)


def run_one(n: int, pair_search: str, horizons: int, spacing: float = SPACING, seed: int = 0,
            on_step: Callable[[], None] | None = None) -> ScaleRow:
    """One run in a fresh child process (module docstring); ``on_step`` after each horizon."""
    spec = {"n": int(n), "pair_search": pair_search, "horizons": int(horizons), "spacing": float(spacing),
            "seed": int(seed)}
    root = str(Path(__file__).resolve().parents[2])
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([root, os.environ.get("PYTHONPATH", "")]).rstrip(os.pathsep))
    load0 = os.getloadavg()[0]
    result = None
    with tempfile.TemporaryFile("w+") as errors:
        proc = subprocess.Popen(
            [sys.executable, "-c", "from gcs.bench.rhc_scale import _child_main; _child_main()", json.dumps(spec)],
            stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=errors, text=True, env=env,
        )
        try:
            assert proc.stdout is not None
            for line in proc.stdout:
                kind, _, payload = line.partition(" ")
                if kind == "step" and on_step is not None:
                    on_step()
                elif kind == "result":
                    result = json.loads(payload)
            proc.wait()
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
            if proc.stdout is not None:
                proc.stdout.close()
        if proc.returncode != 0 or result is None:
            errors.seek(0)
            tail = errors.read().strip().splitlines()[-5:]
            raise RuntimeError(f"the {n}-vehicle run ({pair_search}) failed (exit {proc.returncode}): "
                               + " | ".join(tail))
    return ScaleRow(n=int(n), pair_search=pair_search, load=(load0, os.getloadavg()[0]), **result)


def run_scale(counts: Sequence[int] = SCALE_COUNTS, horizons: int = 5, all_pairs_max: int = ALL_PAIRS_MAX,
              spacing: float = SPACING, seed: int = 0,
              progress: Callable[[str, int], Callable[[], None]] | None = None) -> list[ScaleRow]:
    """Every count with candidate pairs, and with every pair up to ``all_pairs_max``.

    ``progress(description, total)`` (optional) returns the callback to advance one horizon."""
    if horizons < 1:
        raise UserError(f"--scale-horizons must be at least 1, got {horizons}")
    counts = [int(n) for n in counts]
    for n in counts:
        scale_case(n, spacing)  # bad input: one error line before anything runs
    runs = [(n, "tree") for n in counts] + [(n, "all") for n in counts if n <= all_pairs_max]
    step = progress("scale runs", len(runs) * (1 + horizons)) if progress is not None else None
    return [run_one(n, search, horizons, spacing, seed, step) for n, search in runs]


# ----------------------------------------------------------------------------- printing
def growth_exponent(rows: Sequence[ScaleRow], attr: str = "wall") -> float | None:
    """Slope of the least-squares line of log(time) on log(N) over the candidate-pair runs."""
    pts = [(r.n, getattr(r, attr)) for r in rows if r.pair_search == "tree" and getattr(r, attr) > 0]
    if len({n for n, _ in pts}) < 2:
        return None
    n, t = np.log([p[0] for p in pts]), np.log([p[1] for p in pts])
    return float(np.polyfit(n, t, 1)[0])


def _seconds(s: float) -> str:
    if s < 0.995:
        return f"{1e3 * s:.0f} ms" if s >= 0.0095 else f"{1e3 * s:.1f} ms"
    return f"{s:.2f} s" if s < 99.5 else f"{s:.0f} s"


def _thousands(k: int) -> str:
    return f"{k:,}".replace(",", " ")


def scale_tables(rows: Sequence[ScaleRow]) -> list[Table]:
    """The two tables of the scale part (each fits 80 columns)."""
    tree = [r for r in rows if r.pair_search == "tree"]
    full = {r.n: r for r in rows if r.pair_search == "all"}
    h = tree[0].horizons if tree else 0
    t = Table(title="RHC at scale: seconds per horizon (candidate pairs)",
              caption=f"median of {h} warm-started horizons; grid to rotated lifted grid, velocity "
                      "model, pop 50 x 50 gens, D_safe 2 m; all pairs: every pair built, then "
                      "filtered (ratio all/candidate)")
    for col in ("N", "wall", "CPU", "target", "met", "all pairs", "ratio"):
        t.add_column(col, justify="right", overflow="fold")
    for r in tree:
        target = r.target
        met = "—" if target is None else ("yes" if r.wall <= target else "NO")
        ref = full.get(r.n)
        t.add_row(_thousands(r.n), _seconds(r.wall), _seconds(r.cpu),
                  "—" if target is None else f"≤ {_seconds(target)}", met,
                  "—" if ref is None else _seconds(ref.wall), "—" if ref is None else f"{ref.wall / r.wall:.2f}x")
    m = Table(title="RHC at scale: pairs, memory, least separation",
              caption="via: candidate pairs (tree) or every pair (all); pairs: D_safe + D_com "
                      "candidates of one horizon; groups: vehicles linked by them; memory: the run's own "
                      "process, peak and growth over its imports; least: the least separation flown")
    for col in ("N", "via", "pairs", "groups", "peak MB", "growth MB", "least m", "safe"):
        m.add_column(col, justify="right", overflow="fold")
    for r in rows:
        m.add_row(_thousands(r.n), r.pair_search, _thousands(r.pairs), _thousands(r.groups),
                  f"{r.peak_mb:.0f}", f"{r.peak_mb - r.base_mb:.0f}", f"{r.least:.3f}",
                  "yes" if r.safe else "[bold red]NO[/]")
    return [t, m]


def print_scale(rows: Sequence[ScaleRow], console: Console) -> None:
    """The tables, the growth exponent, the load and any run below D_safe (loudly)."""
    if not rows:
        return
    for table in scale_tables(rows):
        console.print(table)
    wall, cpu = growth_exponent(rows, "wall"), growth_exponent(rows, "cpu")
    if wall is not None:
        console.print(f"growth: time per horizon ∝ N^{wall:.2f} (wall), N^{cpu:.2f} (CPU); "
                      f"log-log fit over N = {', '.join(_thousands(r.n) for r in rows if r.pair_search == 'tree')}",
                      highlight=False)
    loads = [x for r in rows for x in r.load]
    console.print(f"load average (1 min) during the runs: {min(loads):.1f} to {max(loads):.1f} on "
                  f"{os.cpu_count()} cores; refused plans: {sum(r.refused for r in rows)}", highlight=False)
    for r in rows:
        if not r.safe:
            console.print(f"[bold red]BELOW D_SAFE: {_thousands(r.n)} vehicles ({r.pair_search} pairs): least "
                          f"separation {r.least:.4g} m < D_safe {r.d_safe:g} m[/]", highlight=False)


def scale_breaches(rows: Sequence[ScaleRow]) -> list[ScaleRow]:
    """The runs whose least separation fell below D_safe."""
    return [r for r in rows if not r.safe]


def as_dicts(rows: Sequence[ScaleRow]) -> list[dict]:
    return [asdict(r) for r in rows]
