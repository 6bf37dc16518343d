"""``formation bench cptd``: the paper's Fig. 15, the AHPSODE-based RHC against CPTD (its ref. [14]).

The 9-UAV case (``scenarios/table10-line-to-circle-9.toml``: Table 10's line to the circle,
Table 11's bounds, UAV 5 the leader, the other targets assigned optimally) is solved twice,
with the same model, input box, ``Q``, ``penalty_weight``, D_safe and D_com:

* **CPTD** (:func:`gcs.rhc.cptd.run_cptd`): one AHPSODE run, pop 100, 800 generations, whose
  decision vector is every vehicle's piecewise-constant input over the ``steps`` = 8 periods of
  1 s (dimension 8 · 9 · 4 = 288); its cost is the RHC's horizon cost over the whole span
  (eq. (30) with p = 8, plus eq. (20)).
* **RHC**: the controller as ``formation simulate`` flies it (``p = m = 1``, pop 100), ``steps``
  horizons of ``rhc_generations`` = 100 generations each, stopping earlier only when the
  formation is reached (the scenario's tolerance).

The paper: "the population size is set as 100, and all populations will update 800 times ...
the CPTD method takes 28s for 800 iterations, while the RHC method only takes 7 s". Our
reading of the RHC's 800: the whole run, 8 horizons × 100 iterations — Fig. 14, the same
controller, "every 100 iterations represent a control time domain of 1s" and splits "the 800
iterations" into horizons 1-4 and 5-8; Table 12's AHPSODE run (8 horizons) takes 6.05 s, near
the 7 s. ``rhc_generations = 800`` gives the other reading (800 per horizon).

The figure (``convergence.png``) plots cost against iteration (generation; the RHC's count on
across its horizons) on one axis:

* CPTD: the best-so-far cost of its single optimisation (the whole-span cost);
* RHC, per horizon: each horizon's best-so-far cost (its own one-step cost, eq. (30)+(20) from
  the state reached), the horizons one after another — what the paper's Fig. 14 plots for the
  same controller, and our reading of Fig. 15's RHC curve;
* RHC, summed over horizons: the costs of the horizons already flown plus the current
  horizon's best. It ends at the whole-span cost of the inputs the RHC flew (the CPTD
  objective evaluated on them), so its end and CPTD's are the like-for-like comparison.

The table: wall and CPU time of each (the whole solve: optimisations, the RHC's safety checks
and stepping; CPU time is this process's, steadier than the wall clock on a shared machine),
the paper's times, the whole-span cost of each input sequence (an RHC that stopped
early is padded with standing still), the final RMS formation error, the least separation
flown against D_safe, and the ratios CPTD / RHC of the times next to the paper's 28 / 7.
Both trajectories are checked against D_safe (and any keep-out) exactly, from the positions,
as ``formation simulate`` checks a flown path (:func:`gcs.safety.find_breaches`): a breach of
either is printed as a ``SAFETY BREACH`` line and the command exits 1.

BLAS is limited to one thread (``RHCConfig.blas_threads``, threadpoolctl) during both solves.
Wall times depend on the machine and its load: a benchmark, not a test.
"""

from __future__ import annotations

import csv
import io
import math
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Callable

import numpy as np

from ..errors import UserError
from ..rhc import RecedingHorizonController, RHCConfig, pairwise_extremes
from ..rhc.cptd import CPTDResult, encode, run_cptd, span_cost
from ..safety import Breach, find_breaches
from ..scenario import Scenario, load_scenario
from ..simulate import apply_overrides, assign_scenario_targets

DEFAULT_SCENARIO = "table10-line-to-circle-9"
DEFAULT_OUT = Path("results/bench-cptd")
FIGURE = "convergence.png"
SUMMARY = "summary.md"
CURVES = "curves.csv"

PAPER_CPTD_SECONDS = 28.0
PAPER_RHC_SECONDS = 7.0
PAPER_STEPS = 8
"""Fig. 14 / Table 12: the controller converges in time domain 8; Fig. 16: eight time domains."""
PAPER_POP = 100
PAPER_ITERATIONS = 800


@dataclass
class RHCRun:
    """The RHC flown over the span, with each horizon's convergence curve."""

    histories: list[np.ndarray]
    """Per horizon, the optimizer's best-so-far cost after each generation (generation 0 first)."""
    horizon_costs: np.ndarray
    """Per horizon, the eq. (20) cost of the plan flown (the optimizer's best unless refused)."""
    inputs: np.ndarray
    """Applied inputs ``(H, N, d)``."""
    trajectory: np.ndarray
    """``(H + 1, N, 3)``, start first."""
    wall_time: float
    """Seconds of the whole flight (``time.perf_counter``): planning, checks and stepping."""
    cpu_time: float
    """CPU seconds of this process over the same (``time.process_time``)."""
    compute_time: float
    """Sum of the horizons' planning times (optimisation + safety check)."""
    converged: bool
    refused_plans: int
    breaches: list[Breach]
    error_max: float
    error_rms: float
    least_separation: float
    greatest_separation: float


@dataclass
class CPTDBenchmark:
    """Both solves of one case and what the table and figure show."""

    scenario: Scenario
    config: RHCConfig
    targets: np.ndarray
    steps: int
    cptd_generations: int
    rhc_generations: int
    seed: int
    cptd: CPTDResult
    cptd_wall_time: float
    cptd_cpu_time: float
    rhc: RHCRun
    rhc_span_cost: float
    """The CPTD objective of the RHC's flown inputs (padded with standing still to ``steps``)."""
    notes: list[str] = field(default_factory=list)

    @property
    def ratio(self) -> float:
        """Wall time CPTD / RHC."""
        return self.cptd_wall_time / self.rhc.wall_time if self.rhc.wall_time > 0 else math.nan

    @property
    def cpu_ratio(self) -> float:
        """CPU time CPTD / RHC (steadier than the wall time on a shared machine)."""
        return self.cptd_cpu_time / self.rhc.cpu_time if self.rhc.cpu_time > 0 else math.nan

    @property
    def breaches(self) -> list[str]:
        """One ``SAFETY BREACH`` line per breach of either trajectory."""
        return ([f"SAFETY BREACH (CPTD): {b.describe()}" for b in self.cptd.breaches]
                + [f"SAFETY BREACH (RHC): {b.describe()}" for b in self.rhc.breaches])


# ----------------------------------------------------------------------------- the RHC
def fly_rhc(
    starts: np.ndarray,
    targets: np.ndarray,
    leader: int,
    config: RHCConfig,
    *,
    steps: int,
    seed: int,
    obstacles: Any = (),
    on_horizon: Callable[[int], None] | None = None,
) -> RHCRun:
    """:func:`gcs.rhc.run_rhc`'s loop (the same controller, seed and stopping rule; at most
    ``steps`` applied steps), keeping each horizon's convergence curve."""
    ctl = RecedingHorizonController(targets, leader, config, seed=seed, obstacles=obstacles)
    model, T = ctl.model, float(config.horizon)
    x = np.asarray(starts, dtype=float).copy()
    traj, applied, histories, costs = [x.copy()], [], [], []
    least, greatest, refused = math.inf, 0.0, 0
    compute = 0.0
    converged = ctl.errors(x)[1] < config.error_tolerance
    t0, c0 = time.perf_counter(), time.process_time()
    while not converged and len(applied) < steps:
        plan = ctl.plan(x)
        compute += plan.compute_time
        histories.append(np.asarray(plan.result.history, dtype=float))
        costs.append(plan.cost)
        refused += bool(plan.refused)
        for u, v, _ in ctl.applied(x, plan):  # through the safety gate, as run_rhc
            lo, hi = pairwise_extremes(x, v, T)
            least, greatest = min(least, lo), max(greatest, hi)
            x = x + T * v
            traj.append(x.copy())
            applied.append(u.copy())
            if ctl.errors(x)[1] < config.error_tolerance:
                converged = True
                break
            if len(applied) >= steps:
                break
        if on_horizon is not None:
            on_horizon(len(histories))
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    trajectory = np.stack(traj)
    emax, erms, _ = ctl.errors(x)
    if not applied:
        least, greatest = pairwise_extremes(x, np.zeros_like(x), T)
    return RHCRun(
        histories=histories,
        horizon_costs=np.asarray(costs, dtype=float),
        inputs=np.stack(applied) if applied else np.empty((0, x.shape[0], model.input_dim)),
        trajectory=trajectory,
        wall_time=wall,
        cpu_time=cpu,
        compute_time=compute,
        converged=bool(converged),
        refused_plans=refused,
        breaches=find_breaches(trajectory, T, config.d_safe, obstacles),
        error_max=emax,
        error_rms=erms,
        least_separation=float(least),
        greatest_separation=float(greatest),
    )


def padded_inputs(config: RHCConfig, inputs: np.ndarray, n: int, steps: int) -> np.ndarray:
    """``inputs (H, N, d)`` followed by standing still (the input nearest zero velocity) up to ``steps``."""
    model = config.make_model()
    hold = model.straight_to(np.zeros((n, 3)), float(config.horizon))
    pad = max(0, int(steps) - inputs.shape[0])
    return np.concatenate([inputs.reshape(-1, n, model.input_dim), np.repeat(hold[None], pad, axis=0)])[:steps]


# ----------------------------------------------------------------------------- the run
def _checked(value: int, option: str, minimum: int = 1) -> int:
    if isinstance(value, bool) or int(value) < minimum:
        raise UserError(f"{option} must be an integer >= {minimum}, got {value!r}")
    return int(value)


@dataclass(frozen=True)
class BenchCase:
    """A checked case: the scenario (seed applied), the controller both solves use, the targets."""

    scenario: Scenario
    config: RHCConfig
    """The scenario's controller with ``pop_size``, ``generations`` (the RHC's per horizon),
    ``warm_start`` and ``max_horizons = steps`` replaced."""
    targets: np.ndarray
    steps: int
    cptd_generations: int


def prepare_case(
    scenario: str | Path = DEFAULT_SCENARIO,
    *,
    steps: int = PAPER_STEPS,
    pop: int = PAPER_POP,
    cptd_generations: int = PAPER_ITERATIONS,
    rhc_generations: int = PAPER_ITERATIONS // PAPER_STEPS,
    seed: int | None = None,
    warm_start: bool = False,
) -> BenchCase:
    """Check the options, load the scenario and assign its targets (one ``UserError`` line if wrong)."""
    steps = _checked(steps, "--steps")
    pop = _checked(pop, "--pop", 4)
    cptd_generations = _checked(cptd_generations, "--cptd-generations")
    rhc_generations = _checked(rhc_generations, "--rhc-generations")
    if seed is not None:
        _checked(seed, "--seed", 0)
    sc, _ = apply_overrides(load_scenario(scenario), seed=seed)
    config = replace(sc.controller, pop_size=pop, generations=rhc_generations, warm_start=bool(warm_start),
                     max_horizons=steps)
    _, targets = assign_scenario_targets(sc)
    return BenchCase(sc, config, targets, steps, cptd_generations)


def run_case(
    case: BenchCase,
    *,
    on_rhc_horizon: Callable[[int], None] | None = None,
    on_cptd_generation: Callable[[int, float], None] | None = None,
) -> CPTDBenchmark:
    """Fly the RHC, then solve the same span by CPTD, both seeded from the scenario's seed."""
    sc, config, targets, steps = case.scenario, case.config, case.targets, case.steps
    rhc = fly_rhc(sc.starts, targets, sc.leader, config, steps=steps, seed=sc.seed, obstacles=sc.obstacles,
                  on_horizon=on_rhc_horizon)
    t0, c0 = time.perf_counter(), time.process_time()
    cptd = run_cptd(sc.starts, targets, sc.leader, config, steps=steps, generations=case.cptd_generations,
                    seed=sc.seed, obstacles=sc.obstacles, on_generation=on_cptd_generation)
    cptd_wall, cptd_cpu = time.perf_counter() - t0, time.process_time() - c0
    model = config.make_model()
    whole = span_cost(model, sc.starts, targets, sc.leader, config, steps, sc.obstacles)
    rhc_span = float(whole(encode(padded_inputs(config, rhc.inputs, sc.n_vehicles, steps))[None])[0])
    notes = []
    if rhc.inputs.shape[0] < steps:
        notes.append(f"RHC in formation after {rhc.inputs.shape[0]} of {steps} steps; then standing still")
    if rhc.refused_plans:
        notes.append(f"RHC: {rhc.refused_plans} optimizer plan(s) refused by its check, safe fallbacks flown")
    return CPTDBenchmark(
        scenario=sc, config=config, targets=targets, steps=steps, cptd_generations=case.cptd_generations,
        rhc_generations=int(config.generations), seed=sc.seed, cptd=cptd, cptd_wall_time=cptd_wall,
        cptd_cpu_time=cptd_cpu, rhc=rhc, rhc_span_cost=rhc_span, notes=notes,
    )


def run_cptd_benchmark(scenario: str | Path = DEFAULT_SCENARIO, **options: Any) -> CPTDBenchmark:
    """:func:`prepare_case` with ``options`` (``steps``, ``pop``, ``cptd_generations``,
    ``rhc_generations``, ``seed``, ``warm_start``), then :func:`run_case`."""
    callbacks = {k: options.pop(k) for k in ("on_rhc_horizon", "on_cptd_generation") if k in options}
    return run_case(prepare_case(scenario, **options), **callbacks)


# ----------------------------------------------------------------------------- curves
def rhc_curves(run: RHCRun) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(iteration, per-horizon best, summed over horizons)`` of the RHC, the horizons one after
    another: horizon ``h``'s generation ``g`` at iteration ``h·G + g`` (``G`` its generations)."""
    its, per, summed = [], [], []
    done = 0.0
    offset = 0
    for hist, flown in zip(run.histories, run.horizon_costs):
        g = hist.size - 1
        its.append(offset + np.arange(hist.size))
        per.append(hist)
        summed.append(done + hist)
        done += float(flown)
        offset += g
    if not its:
        return np.zeros(0), np.zeros(0), np.zeros(0)
    return np.concatenate(its), np.concatenate(per), np.concatenate(summed)


def convergence_figure(bench: CPTDBenchmark):
    """Fig. 15: cost vs iteration of CPTD and the RHC (module docstring), log y."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(8.0, 5.0), layout="constrained")
    ax = fig.add_subplot()
    hist = bench.cptd.history
    ax.plot(np.arange(hist.size), hist, color="tab:red", linewidth=1.6,
            label=f"CPTD: best cost of its one optimisation (whole {bench.steps}-step span)")
    it, per, summed = rhc_curves(bench.rhc)
    if it.size:
        ax.plot(it, per, color="tab:blue", linewidth=1.3,
                label=f"RHC: each horizon's best cost ({bench.rhc_generations} iterations per horizon)")
        ax.plot(it, summed, color="tab:blue", linestyle="--", linewidth=1.3,
                label="RHC: summed over horizons (ends at its whole-span cost)")
        g = bench.rhc_generations
        for h in range(1, len(bench.rhc.histories)):
            ax.axvline(h * g, color="0.8", linewidth=0.7, zorder=0)
    values = np.concatenate([hist, per, summed])
    values = values[np.isfinite(values)]
    ax.set_yscale("log" if values.size and values.min() > 0 else "symlog")
    c = bench.config
    ax.set_title(
        f"Fig. 15: AHPSODE-based CPTD vs RHC, {bench.scenario.n_vehicles} UAVs, pop {c.pop_size}, seed {bench.seed}\n"
        f"wall (CPU): CPTD {bench.cptd_wall_time:.1f} s ({bench.cptd_cpu_time:.1f} s), "
        f"RHC {bench.rhc.wall_time:.2f} s ({bench.rhc.cpu_time:.2f} s); "
        f"paper: {PAPER_CPTD_SECONDS:g} s, {PAPER_RHC_SECONDS:g} s",
        fontsize="medium",
    )
    ax.set_xlabel("iteration (generation; the RHC's counted on across its horizons)")
    ax.set_ylabel("cost, eq. (30) + eq. (20) penalties")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize="small")
    return fig


# ----------------------------------------------------------------------------- table
TABLE_COLUMNS = ("method", "iters", "wall s", "CPU s", "paper s", "span cost", "RMS err m", "least sep m", "vs D_safe")
"""Headers (the rich table folds each onto two lines to fit 80 columns)."""


def table_rows(bench: CPTDBenchmark) -> list[tuple[str, ...]]:
    """The two rows of the table, formatted (CPTD first)."""
    def sep(breaches: list[Breach]) -> str:
        return "BREACH" if breaches else "ok"

    c, r = bench.cptd, bench.rhc
    horizons = len(r.histories)
    return [
        ("CPTD", f"{bench.cptd_generations}", f"{bench.cptd_wall_time:.2f}", f"{bench.cptd_cpu_time:.2f}",
         f"{PAPER_CPTD_SECONDS:g}",
         f"{c.cost:.4g}", f"{c.error_rms:.3g}", f"{c.least_separation:.3f}", sep(c.breaches)),
        ("RHC", f"{horizons}x{bench.rhc_generations}", f"{r.wall_time:.2f}", f"{r.cpu_time:.2f}",
         f"{PAPER_RHC_SECONDS:g}",
         f"{bench.rhc_span_cost:.4g}", f"{r.error_rms:.3g}", f"{r.least_separation:.3f}",
         sep(r.breaches)),
    ]


def summary_lines(bench: CPTDBenchmark) -> list[str]:
    """What follows the table: the ratio beside the paper's, the reading, the notes."""
    paper_ratio = PAPER_CPTD_SECONDS / PAPER_RHC_SECONDS
    c, r, cfg = bench.cptd, bench.rhc, bench.config
    dim = bench.steps * bench.scenario.n_vehicles * cfg.make_model().input_dim
    lines = [
        f"CPTD / RHC time: ours {bench.ratio:.2f} (wall), {bench.cpu_ratio:.2f} (CPU); "
        f"paper's {paper_ratio:.1f} ({PAPER_CPTD_SECONDS:g} s / {PAPER_RHC_SECONDS:g} s)",
        f"span cost: eq. (30) at all {bench.steps} steps + eq. (20), CPTD's objective",
        f"D_safe {cfg.d_safe:g} m; greatest separation: CPTD {c.greatest_separation:.2f} m, "
        f"RHC {r.greatest_separation:.2f} m, D_com {cfg.d_com:g} m",
        f"final max |x_i - target_i|: CPTD {c.error_max:.3g} m, RHC {r.error_max:.3g} m",
        f"CPTD: one run, dimension {dim}; "
        + (f"RHC: {len(r.histories)} horizons, the last costs {r.horizon_costs[-1]:.4g}" if r.histories
           else "RHC: no horizon (the start is the formation)"),
        f"warm start {'on' if cfg.warm_start else 'off (a uniform population)'}; "
        f"BLAS threads {cfg.blas_threads}; seed {bench.seed}",
    ]
    return lines + bench.notes


def results_table(bench: CPTDBenchmark):
    """The rich table of :func:`table_rows` (fits 80 columns)."""
    from rich import box
    from rich.table import Table

    table = Table(title=f"Fig. 15: CPTD vs RHC, {bench.scenario.name}", box=box.SIMPLE_HEAD, pad_edge=False)
    for k, name in enumerate(TABLE_COLUMNS):
        table.add_column(name.replace(" ", "\n", 1) if k else name, justify="left" if k in (0, 8) else "right",
                         no_wrap=True)
    for row in table_rows(bench):
        table.add_row(*row)
    return table


def summary_markdown(bench: CPTDBenchmark) -> str:
    rows = table_rows(bench)
    out = [f"# Fig. 15: AHPSODE-based CPTD vs RHC, {bench.scenario.name}", "",
           "| " + " | ".join(TABLE_COLUMNS) + " |", "|" + "---|" * len(TABLE_COLUMNS)]
    out += ["| " + " | ".join(r) + " |" for r in rows]
    out += [""] + [f"- {line}" for line in summary_lines(bench)]
    out += [f"- {line}" for line in bench.breaches]
    return "\n".join(out) + "\n"


def curves_csv(bench: CPTDBenchmark) -> str:
    """The plotted curves, one row per point: ``method, horizon, generation, iteration,
    best_cost, summed_cost`` (CPTD: horizon 1, summed = best; RHC: its horizons, 1-based)."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["method", "horizon", "generation", "iteration", "best_cost", "summed_cost"])
    for g, value in enumerate(bench.cptd.history):
        w.writerow(["CPTD", 1, g, g, repr(float(value)), repr(float(value))])
    it, per, summed = rhc_curves(bench.rhc)
    k = 0
    for h, hist in enumerate(bench.rhc.histories):
        for g in range(hist.size):
            w.writerow(["RHC", h + 1, g, int(it[k]), repr(float(per[k])), repr(float(summed[k]))])
            k += 1
    return buf.getvalue()


def write_outputs(bench: CPTDBenchmark, folder: Path) -> list[Path]:
    """``convergence.png``, ``summary.md`` and ``curves.csv`` into ``folder`` (created)."""
    from ..bench.report import write_text
    from ..simulation_report import write_figure

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    return [
        write_figure(convergence_figure(bench), folder / FIGURE),
        write_text(summary_markdown(bench), folder / SUMMARY),
        write_text(curves_csv(bench), folder / CURVES),
    ]


# ----------------------------------------------------------------------------- command
def cptd_command(
    *,
    scenario: str = DEFAULT_SCENARIO,
    steps: int = PAPER_STEPS,
    pop: int = PAPER_POP,
    cptd_generations: int = PAPER_ITERATIONS,
    rhc_generations: int = PAPER_ITERATIONS // PAPER_STEPS,
    seed: int | None = None,
    warm_start: bool = False,
    out: Path = DEFAULT_OUT,
    stdout: Any = None,
    stderr: Any = None,
) -> int:
    """Run, print the table (stdout) with progress on stderr, write ``out``; the exit code (1 on a breach)."""
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    from ..cli.common import make_output_folder, stdout_console

    case = prepare_case(scenario, steps=steps, pop=pop, cptd_generations=cptd_generations,
                        rhc_generations=rhc_generations, seed=seed, warm_start=warm_start)
    make_output_folder(Path(out))
    err = stderr if stderr is not None else Console(stderr=True)
    console = stdout if stdout is not None else stdout_console()
    err.print(f"Fig. 15 on {case.scenario.name}: RHC {steps} horizons x {rhc_generations} generations, then CPTD "
              f"{cptd_generations} generations over {steps} steps; pop {pop}", highlight=False)
    with Progress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
                  TextColumn("{task.fields[best]}"), console=err) as progress:
        rhc_task = progress.add_task("RHC horizons", total=steps, best="")
        cptd_task = progress.add_task("CPTD generations", total=cptd_generations, best="")

        def on_horizon(h: int) -> None:
            progress.update(rhc_task, completed=h)

        def on_generation(g: int, best: float) -> None:
            progress.update(cptd_task, completed=g, best=f"best {best:.4g}")

        bench = run_case(case, on_rhc_horizon=on_horizon, on_cptd_generation=on_generation)
        progress.update(rhc_task, total=max(1, len(bench.rhc.histories)), completed=len(bench.rhc.histories))
    written = write_outputs(bench, Path(out))
    console.print(results_table(bench))
    for line in summary_lines(bench):
        console.print(line, highlight=False, markup=False)
    console.print(f"figure and table in {Path(out)}/ ({', '.join(p.name for p in written)})", highlight=False)
    for line in bench.breaches:
        err.print(line, highlight=False, markup=False, soft_wrap=True)
    return 1 if bench.breaches else 0
