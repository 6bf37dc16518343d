"""``formation bench ...``: the optimizer and controller benchmarks."""

from __future__ import annotations

import os
import sys
from pathlib import Path
from typing import Optional

import typer

from .common import make_output_folder, stdout_console

bench_app = typer.Typer(help="Benchmarks: CEC 2017 campaigns, evaluator speed, assignment, RHC, the ground-station link.", no_args_is_help=True)

DEFAULT_FUNCTIONS = "1,10,20,30"
"""One function of each CEC 2017 type (unimodal, multimodal, hybrid, composition)."""


@bench_app.command("cec2017")
def cec2017_command(
    algorithms: str = typer.Option(
        "all",
        help="Comma-separated optimizer names; all: the paper's eight; peers: scipy-de, cma-es, "
        "pymoo-pso (the libraries' optimizers, pip install 'formation-gcs[peers]'); e.g. all,peers.",
    ),
    functions: str = typer.Option(
        DEFAULT_FUNCTIONS,
        help="CEC 2017 functions: all, or numbers and ranges like 1,3-10 (F2 is excluded).",
    ),
    dim: int = typer.Option(10, help="Dimension D (the paper: 30 and 50)."),
    runs: int = typer.Option(5, help="Independent runs per algorithm and function (paper: 15)."),
    pop: int = typer.Option(100, help="Population size (the paper: 100)."),
    generations: int = typer.Option(1500, help="Generations per run (the paper: 3000)."),
    seed: int = typer.Option(
        0, help="Base seed; each run's seed derives from it, the algorithm, function, D and run."
    ),
    workers: Optional[int] = typer.Option(
        None, show_default="CPU count", help="Local worker processes; 1 runs in this process."
    ),
    scheduler: Optional[str] = typer.Option(
        None,
        help="Dask distributed scheduler address (e.g. tcp://127.0.0.1:8786): run the runs there.",
    ),
    out: Optional[Path] = typer.Option(
        None, show_default="results/cec2017-D{dim}[-{profile}]", help="Output folder."
    ),
    data_dir: Optional[Path] = typer.Option(
        None,
        show_default="$FORMATION_CEC2017_DATA, else the cached copy",
        help="Folder of the CEC 2017 input data.",
    ),
    profile: str = typer.Option(
        "default",
        help="Readings of the paper the algorithms run with: default, paper (Table 3 and "
        "Algorithm 1 read literally), default+READING or paper-READING (ablation); "
        "`formation bench profiles` lists the readings.",
    ),
    resume: bool = typer.Option(
        False,
        "--resume",
        help="Go on with the campaign in --out: keep the runs it holds (runs.csv, or the "
        "runs.csv.partial an interrupted campaign left) that this one plans, run the rest.",
    ),
    reuse: Optional[list[Path]] = typer.Option(
        None,
        help="Also take planned runs from this campaign folder (repeatable): a run is taken when "
        "algorithm, parameters, function, D, pop, generations and seed agree, so a default "
        "campaign's SDE serves --profile paper.",
    ),
) -> None:
    """Run a CEC 2017 campaign (the paper's Tables 4, 5, 14, 15); write its results.

    The paper: population 100, 3000 generations, 15 runs, D = 30 and 50, i.e.
    --functions all --dim 30 --runs 15 --generations 3000.

    The defaults are a quick look, about a minute on 2 cores: 8 algorithms ×
    F1, F10, F20, F30 (one of each type) × 5 runs × 1500 generations, D = 10.

    Writes into --out: runs.csv (one row per run), convergence.npz (best-so-far
    per generation), summary.md (Table 14/15 layout, Table 4/5 counts, Wilcoxon
    +/=/- and Friedman ranks, rank per function class, the paper's Table 14/15),
    boxplot_F{k}.png and convergence_F{k}.png; prints the summary.
    `formation bench cec2017-summary` rebuilds it from folders, and merges them.
    """
    from rich.console import Console
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )

    from gcs.bench.campaign import (
        CampaignConfig,
        check_data,
        check_scheduler_address,
        parse_algorithms,
        parse_functions,
        plan,
        run_campaign,
    )
    from gcs.bench.campaign_resume import (
        PARTIAL_CSV,
        PARTIAL_HISTORIES,
        find_done_runs,
        refuse_foreign_partial,
    )
    from gcs.bench.report import summary_tables, write_outputs
    from gcs.errors import UserError

    config = CampaignConfig(
        algorithms=parse_algorithms(algorithms, peers=True),
        functions=parse_functions(functions),
        dim=dim,
        runs=runs,
        pop=pop,
        generations=generations,
        seed=seed,
        data_dir=None if data_dir is None else str(data_dir),
        profile=profile,
    )
    n_workers = (os.cpu_count() or 1) if workers is None else workers
    if n_workers < 1:
        raise UserError(f"--workers must be at least 1, got {n_workers}")
    if scheduler is None:
        check_data(config)  # a missing data file: one error line before anything runs
    else:
        check_scheduler_address(scheduler)
    suffix = "" if profile == "default" else f"-{profile}"
    folder = out if out is not None else Path("results") / f"cec2017-D{dim}{suffix}"
    make_output_folder(folder)
    specs = plan(config)
    if (folder / PARTIAL_CSV).exists():
        if not resume:
            raise UserError(
                f"{folder} holds the {PARTIAL_CSV} of an unfinished campaign: add --resume to go "
                "on with it, or choose another --out"
            )
        refuse_foreign_partial(
            specs, folder,
            "this campaign does not plan (other options or seed?); resume with the options it "
            "began with, or choose another --out",
        )  # fmt: skip
    sources = ([folder] if resume else []) + list(reuse or [])
    done = find_done_runs(specs, sources)

    console = Console(stderr=True)
    total = len(specs)
    if scheduler:
        where = f"Dask at {scheduler}"
    else:
        where = f"{n_workers} processes" if n_workers > 1 else "this process"
    console.print(
        f"CEC 2017 D={dim}: {len(config.algorithms)} algorithms × {len(config.functions)} "
        f"functions × {runs} runs, pop {pop}, {generations} generations, "
        f"profile {profile}, on {where}"
    )
    if sources:
        console.print(f"{len(done)} of {total} runs taken from {', '.join(map(str, sources))}; "
                      f"{total - len(done)} to run")
    with Progress(
        TextColumn("[progress.description]{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        TimeRemainingColumn(),
        console=console,
    ) as progress:
        task = progress.add_task("runs", total=total - len(done))

        def advance(record) -> None:
            description = f"{record.algorithm} F{record.function}"
            progress.update(task, advance=1, description=description)

        result = run_campaign(
            config,
            workers=n_workers,
            scheduler=scheduler,
            on_result=advance,
            partial_csv=folder / PARTIAL_CSV,
            partial_histories=folder / PARTIAL_HISTORIES,
            done=done,
        )
    write_outputs(result, folder)
    stdout = stdout_console()
    for table in summary_tables(result, width=stdout.width):
        stdout.print(table)
    stdout.print(
        f"{total - len(done)} runs in {result.seconds:.1f} s"
        + (f" ({len(done)} taken from earlier campaigns)" if done else "")
        + "; "
        f"results in {folder}/ (runs.csv, summary.md, convergence.npz, plots)"
    )


@bench_app.command("cec2017-summary")
def cec2017_summary_command(
    folders: list[Path] = typer.Argument(
        ..., help="Finished campaign folders (runs.csv, convergence.npz), one dimension."
    ),
    out: Optional[Path] = typer.Option(
        None,
        show_default="the folder, if only one",
        help="Output folder: summary.md and plots; runs.csv and convergence.npz of the merge.",
    ),
    reference: Optional[str] = typer.Option(
        None,
        show_default="ahpsode",
        help="The series the Wilcoxon tests set against the others, e.g. ahpsode\\[paper].",
    ),
) -> None:
    """Rebuild a CEC 2017 campaign's summary from its folder, or merge several folders.

    E.g. the paper's eight in one folder and the peers (--algorithms peers) in
    another, or two profiles, on the same functions, dimension and seed:
    formation bench cec2017-summary A B --out AB. A series is an algorithm under
    a profile (ahpsode, ahpsode\\[paper]); each may come from one folder only, and
    the summary takes the functions every series ran.
    """
    from gcs.bench.campaign_folder import read_campaigns
    from gcs.bench.report import pick_reference, summary_tables, write_outputs
    from gcs.errors import UserError

    runs = read_campaigns(folders)
    if out is None and len(folders) > 1:
        raise UserError("--out is needed to merge several folders")
    folder = out if out is not None else folders[0]
    try:
        pick_reference(runs.series, reference)
    except ValueError as exc:
        raise UserError(str(exc)) from None
    make_output_folder(folder)
    in_place = any(folder.resolve() == Path(f).resolve() for f in folders)
    write_outputs(runs, folder, reference=reference, data_files=not in_place)
    stdout = stdout_console()
    for table in summary_tables(runs, reference, width=stdout.width):
        stdout.print(table)
    wrote = "summary.md, plots" if in_place else "runs.csv, convergence.npz, summary.md, plots"
    stdout.print(f"{len(runs.series)} series × {len(runs.functions)} functions; results in {folder}/ ({wrote})")


@bench_app.command("speed")
def speed_command(
    dim: int = typer.Option(30, help="Dimension D."),
    generations: int = typer.Option(
        300, help="Generations of the AHPSODE vs peers comparison (pop 100)."
    ),
    functions: str = typer.Option(
        "1,10,20,30", help="CEC 2017 functions: numbers and ranges like 1,3-10, or all."
    ),
    repeats: int = typer.Option(3, help="Repeats of every timing; the median is shown."),
    full: bool = typer.Option(
        False, "--full", help="Also time one paper-size run (100 × 3000) on the first function."
    ),
    seed: int = typer.Option(0, help="Seed of the runs (the same for every optimizer's runs)."),
    data_dir: Optional[Path] = typer.Option(None, help="Folder of the CEC 2017 input data."),
    peers: Optional[str] = typer.Option(
        None,
        show_default="every peer whose library is installed",
        help="Peers timed against AHPSODE: comma-separated scipy-de, cma-es, pymoo-pso, or none.",
    ),
) -> None:
    """Print how fast the CEC 2017 evaluator and AHPSODE are, and AHPSODE vs the peers.

    (1) evaluations per second, batches of 100; (2) mean wall time of one AHPSODE
    generation (pop 100); (3) each peer (scipy's differential_evolution, CMA-ES from
    cma, pymoo's PSO; population 100, the same seed, the same budget): its time and
    best value beside AHPSODE's, and peer time / AHPSODE time.

    A benchmark, not a test: the figures depend on the machine and its load.
    """
    from gcs.bench.campaign import parse_functions
    from gcs.bench.peers import INSTALL_HINT, PEERS
    from gcs.bench.speed import SpeedConfig, run_speed, speed_tables
    from gcs.errors import UserError

    console = stdout_console()
    if peers is None:
        chosen, missing = [], []
        for name in PEERS:
            try:
                PEERS[name].require()
                chosen.append(name)
            except UserError:
                missing.append(name)
        if missing:
            console.print(f"not timed (library missing): {', '.join(missing)}; {INSTALL_HINT}", style="dim")
    else:
        chosen = [p.strip().lower() for p in peers.split(",") if p.strip()]
        chosen = [] if chosen == ["none"] else chosen
        for name in chosen:
            if name not in PEERS:
                raise UserError(f"unknown peer {name!r} in --peers; choose from {', '.join(PEERS)}, or none")
            PEERS[name].require()
    if seed < 0:
        raise UserError(f"--seed must be non-negative, got {seed}")
    config = SpeedConfig(
        functions=parse_functions(functions),
        dim=dim,
        generations=generations,
        repeats=repeats,
        full=full,
        seed=seed,
        data_dir=None if data_dir is None else str(data_dir),
        peers=tuple(dict.fromkeys(chosen)),
    )
    report = run_speed(config, log=lambda text: console.print(text, style="dim"))
    for table in speed_tables(report):
        console.print(table)


@bench_app.command("complexity")
def complexity_command(
    algorithms: str = typer.Option(
        "spso,sde,apso,ade,ahpsode", help="Comma-separated optimizer names, or all (the paper's Table 6: the default)."
    ),
    dims: str = typer.Option("10,30,50", help="Dimensions D, comma-separated (F18 has data at 10, 30, 50, 100)."),
    repeats: int = typer.Option(5, help="Runs averaged into T2 (the report: 5)."),
    seed: int = typer.Option(0, help="Base seed of the runs and of T1's points."),
    evaluations: int = typer.Option(200_000, help="Evaluations of T1 and of every run (the report: 200 000)."),
    single: bool = typer.Option(
        True, "--single/--no-single", help="Also time T1 one point at a time (the report's way; about a minute)."
    ),
    clock: str = typer.Option(
        "cpu", help="cpu: this process's CPU time (a shared machine); wall: elapsed time (an idle one)."
    ),
    data_dir: Optional[Path] = typer.Option(
        None, show_default="$FORMATION_CEC2017_DATA, else the cached copy", help="Folder of the CEC 2017 input data."
    ),
) -> None:
    """CEC 2017 running-time complexity (T2 − T1)/T0 beside the paper's Table 6.

    T0: the report's fixed loop (pure Python). T1: 200 000 evaluations of
    F18 in 2000 batches of 100 points, as the optimizers call it (and one
    point at a time, shown beside). T2: mean of --repeats runs of each
    algorithm (pop 100, max_evals 200 000).

    Per D, --repeats rounds each time T0, T1 and one run of every algorithm;
    the figures are the rounds' means. BLAS is limited to one thread during
    the measurement. About 4 minutes with the defaults.
    """
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    from gcs.bench.campaign import parse_algorithms
    from gcs.bench.complexity import (
        ComplexityConfig,
        complexity_notes,
        complexity_tables,
        parse_dims,
        run_complexity,
    )

    config = ComplexityConfig(
        algorithms=parse_algorithms(algorithms),
        dims=parse_dims(dims, None if data_dir is None else str(data_dir)),
        repeats=repeats,
        seed=seed,
        data_dir=None if data_dir is None else str(data_dir),
        evaluations=evaluations,
        single=single,
        clock=clock,
    )
    with Progress(
        TextColumn("[progress.description]{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        console=Console(stderr=True),
        refresh_per_second=2,
    ) as progress:
        task = progress.add_task("complexity", total=config.steps)
        report = run_complexity(
            config, on_step=lambda done, what: progress.update(task, completed=done, description=what)
        )
    console = stdout_console()
    for table in complexity_tables(report):
        console.print(table)
        console.print()
    for line in complexity_notes(report):
        console.print(line)


@bench_app.command("assignment")
def assignment_command(
    seeds: int = typer.Option(20, help="Seeds per method (Table 7) and instances per size."),
    sizes: str = typer.Option("20,50,100", help="Group sizes of the scaling part, comma-separated."),
    methods: str = typer.Option("all", help="Comma-separated optimizer names, or all."),
    pop: int = typer.Option(100, help="Population of the discrete heuristics."),
    generations: int = typer.Option(100, help="Generations of the discrete heuristics."),
    repair: bool = typer.Option(False, "--repair", help="Add the 2-swap descent to each generation's best."),
) -> None:
    """Discrete assignment heuristics against the exact optimum (the paper's Fig. 11, Table 7).

    Table 7 (10 UAVs, optimum 282.016 m): hit rate and mean gap of every method over --seeds
    seeds. Then, at each size, random starts in a ball of radius 30 m to a circle: mean gap to
    linear_sum_assignment and the time ratio heuristic / exact.
    """
    from rich.console import Console

    from gcs.bench.assignment_bench import run_assignment_benchmark
    from gcs.bench.campaign import parse_algorithms
    from gcs.errors import UserError

    try:
        chosen = parse_algorithms(methods)
    except UserError as exc:  # its words are the campaign's option: say this command's
        raise UserError(str(exc).replace("--algorithms", "--methods")) from None
    if pop < 4:
        raise UserError(f"--pop must be at least 4, got {pop}")
    run_assignment_benchmark(
        seeds=_positive(seeds, "--seeds"),
        sizes=_positive_list(sizes, "--sizes"),
        methods=chosen,
        pop_size=pop,
        generations=_positive(generations, "--generations"),
        repair=repair,
        console=stdout_console(),
        progress_console=Console(stderr=True),  # progress on stderr: stdout stays the result
    )


@bench_app.command("rhc")
def rhc_command(
    repeats: int = typer.Option(10, help="Table 12 runs per algorithm (the paper: 10)."),
    algorithms: str = typer.Option(
        "ide,pio,hpsoga,ahpsode", help="Table 12's optimizers (comma-separated), or all."
    ),
    sizes: str = typer.Option(
        "10,20,30,40,50,60,70,80,90,100", help="Table 13's group sizes, comma-separated."
    ),
    horizons: int = typer.Option(8, help="Table 12 horizons (the paper: 8)."),
    warm_start: bool = typer.Option(
        False,
        "--warm-start",
        help="Tables 12 and 13: seed each horizon with the shifted plan and the straight-at-target input "
        "(the speed part always runs the controller as it flies, warm-started).",
    ),
    parts: Optional[str] = typer.Option(
        None, show_default="table12,table13,speed (--scale alone: scale)",
        help="Which parts to run: table12, table13, speed, load, scale (the last two not by default).",
    ),
    seed: int = typer.Option(0, min=0, help="Base seed (non-negative)."),
    load: int = typer.Option(
        0, "--load", min=0,
        help="Busy-looping processes competing for the CPU in the load part (given: the load part runs; "
        "--parts load alone: 1).",
    ),
    load_sizes: str = typer.Option("60", help="Load part: Table 13 group sizes besides the 9-UAV case."),
    load_repeats: int = typer.Option(3, help="Load part: runs per case, setting and load."),
    load_seconds: float = typer.Option(
        300.0, help="Load part: each busy process ends itself after this long at the latest (s)."
    ),
    scale: bool = typer.Option(
        False, "--scale", help="Time per horizon at 100, 1000, 10 000 vehicles (the scale part; alone unless "
        "--parts names others)."
    ),
    scale_counts: str = typer.Option("100,1000,10000", help="Scale part: fleet sizes, comma-separated."),
    scale_horizons: int = typer.Option(5, help="Scale part: warm-started horizons timed per size (the median)."),
    scale_all_pairs_max: int = typer.Option(
        1000, min=0, help="Scale part: also run the all-pairs path up to this many vehicles (the ratio)."
    ),
    scale_spacing: float = typer.Option(5.0, help="Scale part: grid spacing (m)."),
) -> None:
    """The RHC controller against the paper's Tables 12 and 13, and its speed per horizon.

    Table 12: the 9-UAV line-to-circle case with IDE, PIO, HPSOGA and AHPSODE, mean best cost
    per 1-s horizon and time per run, next to the paper's values as ratios. Table 13: time and
    final cost against group size (pop 50, 50 generations, collisions off). Speed: one cost
    call and one horizon for 9 and 100 UAVs. Load (--load K or --parts load): time per horizon
    of the 9-UAV case and --load-sizes, idle and with K busy processes, BLAS unlimited and
    limited to one thread, with the ratios. Scale (--scale): a grid flying to a rotated, lifted
    grid with collisions on, seconds per warm-started horizon at --scale-counts vehicles against
    the targets, the growth exponent, each run's memory peak and least separation (exit 1 if a
    run went below D_safe). Progress on stderr.
    """
    from rich.console import Console

    from gcs.bench.campaign import parse_algorithms
    from gcs.bench.rhc_bench import print_rhc_benchmark, rhc_parts, rich_progress, run_rhc_benchmark
    from gcs.bench.rhc_scale import scale_breaches
    from gcs.errors import UserError

    known = ("table12", "table13", "speed", "load", "scale")
    chosen = rhc_parts(parts, scale)
    unknown = sorted(set(chosen) - set(known))
    if unknown or not chosen:
        raise UserError(f"--parts: unknown part(s) {', '.join(unknown) or '(none)'}; choose from {', '.join(known)}")
    if load > 0 and "load" not in chosen:
        chosen.append("load")
    if not (load_seconds > 0):
        raise UserError(f"--load-seconds must be positive, got {load_seconds}")
    settings = dict(
        repeats=_positive(repeats, "--repeats"),
        algorithms=parse_algorithms(algorithms),
        sizes=_positive_list(sizes, "--sizes"),
        horizons=_positive(horizons, "--horizons"),
        warm_start=warm_start,
        seed=seed,
        parts=chosen,
        load=max(load, 1),
        load_sizes=_positive_list(load_sizes, "--load-sizes"),
        load_repeats=_positive(load_repeats, "--load-repeats"),
        load_seconds=load_seconds,
        scale_counts=_positive_list(scale_counts, "--scale-counts"),
        scale_horizons=_positive(scale_horizons, "--scale-horizons"),
        scale_all_pairs_max=scale_all_pairs_max,
        scale_spacing=scale_spacing,
    )
    with rich_progress(Console(stderr=True)) as progress:  # bad input is reported before this
        result = run_rhc_benchmark(**settings, progress=progress, show=False)
    print_rhc_benchmark(result, stdout_console())
    if scale_breaches(result.scale):
        raise typer.Exit(1)


@bench_app.command("link")
def link_command(
    counts: Optional[str] = typer.Option(
        None, show_default="9,25,50,100 (--quick: 9,25)", help="Fleet sizes, comma-separated (1..100)."
    ),
    duration: Optional[float] = typer.Option(
        None, show_default="20 (--quick: 10)", help="Seconds of closed loop per run (after discovery and take-off)."
    ),
    load: int = typer.Option(1, "--load", min=0, help="Busy-looping processes in the loaded runs; 0: idle runs only."),
    quick: bool = typer.Option(False, "--quick", help="9 and 25 vehicles, 10 s each (about a minute and a half)."),
    out: Path = typer.Option(Path("results/bench-link"), help="Output folder (summary.csv, summary.md, one folder per run)."),
    speedup: float = typer.Option(1.0, help="Simulated seconds per wall second; 1 (real time) is the benchmark."),
    arm_delay: float = typer.Option(1.0, help="Seconds after boot before the simulated vehicles can arm."),
) -> None:
    """How many vehicles one ground-station process drives in real time at 10 Hz, idle and under load.

    For each N: N simulated copters (their own process, on this machine), the real ground
    station against them on 127.0.0.1 (discover, take off, --duration s of closed loop with
    the scenario's RHC settings), then the same with --load busy processes. From the station's
    tlog: setpoint rate per vehicle, lateness against the 10 Hz schedule, telemetry-to-setpoint
    latency; plan time per horizon, CPU; loaded / idle as ratios. The default sweep takes about
    5 minutes.
    """
    from gcs.bench.link_bench import DEFAULT_COUNTS, DEFAULT_DURATION, QUICK_COUNTS, QUICK_DURATION, parse_counts, run_link_benchmark

    from gcs.errors import UserError

    try:
        sizes = (QUICK_COUNTS if quick else DEFAULT_COUNTS) if counts is None else parse_counts(counts)
    except UserError as exc:
        raise UserError(str(exc) if str(exc).startswith("--counts") else f"--counts: {exc}") from None
    make_output_folder(out)
    cases = run_link_benchmark(
        sizes, duration=(QUICK_DURATION if quick else DEFAULT_DURATION) if duration is None else duration,
        load=load, speedup=speedup, arm_delay=arm_delay, out=out, console=stdout_console(),
    )
    if any(c.failure for c in cases):
        raise typer.Exit(1)



@bench_app.command("faults")
def faults_command(
    cases: str = typer.Option("all", help="Comma-separated cases, or all: fault-free, follower-lost, leader-lost, late-join, station-restart, loss-10, loss-20, loss-30, loss-40 (fault-free always runs, as the reference)."),
    out: Path = typer.Option(Path("results/bench-faults"), help="Output folder (summary.csv, summary.md, one folder per case)."),
    speedup: float = typer.Option(3.0, help="Simulated seconds per wall second (the station plans in wall time: faster starves it)."),
    seed: int = typer.Option(0, min=0, help="Seed of the simulated vehicles and of the lossy link."),
) -> None:
    """The 9-UAV reconfiguration under each fault (a follower or the leader lost, a late joiner, the
    station killed and restarted, 10-40 % loss each way with 100 ms jitter), next to the fault-free run:
    time to formation (and its ratio), least separation, final error, commands retried, frames rejected."""
    from gcs.bench.faults_bench import parse_cases, run_faults_benchmark

    chosen = parse_cases(cases)
    if not speedup > 0:
        from gcs.errors import UserError

        raise UserError(f"--speedup must be positive, got {speedup}")
    make_output_folder(out)
    results = run_faults_benchmark(chosen, out=out, speedup=speedup, seed=seed, console=stdout_console())
    if any(c.failure for c in results):
        raise typer.Exit(1)

@bench_app.command("safety")
def safety_command(
    cases: str = typer.Option("all", help="Comma-separated cases, or all: grid-to-line-16, grid-to-v-16, table10-line-to-circle-9."),
    out: Path = typer.Option(Path("results/bench-safety"), help="Output folder (summary.md, summary.json, one folder per flight)."),
    speedup: float = typer.Option(2.0, help="Simulated seconds per wall second (16 vehicles: faster starves the station)."),
) -> None:
    """Each dense case flown over MAVLink with the safety gate and without it: least separation,
    time to formation and distance flown from the .tlog, as ratios; how often the gate intervened."""
    from gcs.bench.safety_bench import parse_cases, run_safety_benchmark

    chosen = parse_cases(cases)
    if not speedup > 0:
        from gcs.errors import UserError

        raise UserError(f"--speedup must be positive, got {speedup}")
    make_output_folder(out)
    console = stdout_console()

    def said(r) -> None:
        print(f"{r.case} gate {'on ' if r.gate else 'off'}: least {r.least_separation:.3f} m (D_safe {r.d_safe:g}), "
              f"breaches {r.breaches}, reached {r.reached}, changed {r.gate_interventions} sets, {r.wall:.0f} s",
              file=sys.stderr, flush=True)

    runs = run_safety_benchmark(chosen, out, speedup, on_run=said)
    console.print((out / "summary.md").read_text(), markup=False, highlight=False)
    if any(r.gate and (r.breaches or not r.reached) for r in runs):
        raise typer.Exit(1)


@bench_app.command("cptd")
def cptd_command(
    scenario: str = typer.Option("table10-line-to-circle-9", help="Scenario file or shipped name (the paper: the 9-UAV case)."),
    steps: int = typer.Option(8, help="Periods of 1 horizon each: CPTD's span and the RHC's horizons (the paper: 8)."),
    pop: int = typer.Option(100, help="Population of both (the paper: 100)."),
    cptd_generations: int = typer.Option(800, help="Generations of the one CPTD optimisation (the paper: 800)."),
    rhc_generations: int = typer.Option(100, help="RHC generations per horizon (the paper: 800 over 8 horizons)."),
    seed: Optional[int] = typer.Option(None, show_default="the scenario's", help="Seed of both solves."),
    warm_start: bool = typer.Option(False, "--warm-start", help="Seed both with the straight-at-target inputs."),
    out: Path = typer.Option(Path("results/bench-cptd"), help="Output folder (convergence.png, summary.md, curves.csv)."),
) -> None:
    """Fig. 15: the AHPSODE-based CPTD controller (whole manoeuvre at once) against the RHC; exit 1 on a D_safe breach."""
    from gcs.bench.cptd_bench import cptd_command as run

    code = run(scenario=scenario, steps=steps, pop=pop, cptd_generations=cptd_generations,
               rhc_generations=rhc_generations, seed=seed, warm_start=warm_start, out=out)
    if code:
        raise typer.Exit(code)


def _positive(value: int, option: str) -> int:
    from gcs.errors import UserError

    if value < 1:
        raise UserError(f"{option} must be at least 1, got {value}")
    return value


def _positive_list(text: str, option: str) -> tuple[int, ...]:
    from gcs.errors import UserError

    try:
        values = tuple(int(v) for v in text.split(",") if v.strip())
    except ValueError:
        raise UserError(f"{option} must be comma-separated whole numbers, got {text!r}") from None
    if not values or min(values) < 2:
        raise UserError(f"{option} must list group sizes of at least 2, got {text!r}")
    return values


@bench_app.command("profiles")
def profiles_command() -> None:
    """List the readings of the paper behind --profile (default, paper, ablation forms)."""
    from rich.markup import escape

    from gcs.optim.profiles import FIXED_READINGS, READINGS

    console = stdout_console()
    console.print("[bold]Readings the paper leaves open, switchable with --profile[/bold]")
    for r in READINGS:
        where = "in the paper profile" if r.in_paper_profile else "not in the paper profile"
        console.print(f"\n[bold]{r.name}[/bold] ({where}; changes {', '.join(r.params)})")
        console.print(f"  paper:       {escape(r.paper)}")
        console.print(f"  default:     {escape(r.default)}")
        console.print(f"  alternative: {escape(r.alternative)}")
    console.print("\n[bold]Readings with one implementation[/bold]")
    for what, how in FIXED_READINGS:
        console.print(f"  {what}: {escape(how)}")
    console.print(
        "\nUse: formation bench cec2017 --profile default | paper | default+READING "
        "| paper-READING[,READING...]"
    )


@bench_app.command("ablation")
def ablation_command(
    baseline: Path = typer.Option(
        ..., help="Folder of a finished default-profile campaign (its runs.csv) to compare with."
    ),
    readings: str = typer.Option(
        "all", help="Comma-separated readings and/or paper (every reading at once), literal-baselines "
        "(the paper profile for all but AHPSODE), or all."
    ),
    runs: int = typer.Option(5, help="Runs per algorithm and function (the first N of the baseline)."),
    seed: int = typer.Option(0, help="The baseline campaign's --seed (checked against its runs)."),
    workers: Optional[int] = typer.Option(
        None, show_default="CPU count", help="Local worker processes; 1 runs in this process."
    ),
    scheduler: Optional[str] = typer.Option(
        None, help="Dask distributed scheduler address (e.g. tcp://127.0.0.1:8786)."
    ),
    out: Optional[Path] = typer.Option(
        None, show_default="results/ablation-D{dim}", help="Output folder (resumable)."
    ),
    data_dir: Optional[Path] = typer.Option(
        None,
        show_default="$FORMATION_CEC2017_DATA, else the cached copy",
        help="Folder of the CEC 2017 input data.",
    ),
) -> None:
    """Apply one reading of the paper at a time (issue 9's ablation); print its effect.

    Reruns only the algorithms each reading changes, on the baseline's functions, budget and
    seeds, and sets their mean errors and the Table 4 counts against the baseline's.
    """
    from rich.console import Console
    from rich.markdown import Markdown
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    from gcs.bench.ablation import ablation_markdown, read_baseline, run_ablation, validate_readings
    from gcs.bench.campaign import check_scheduler_address
    from gcs.bench.report import write_text
    from gcs.errors import UserError

    chosen = validate_readings(readings)
    _positive(runs, "--runs")
    n_workers = (os.cpu_count() or 1) if workers is None else workers
    if n_workers < 1:
        raise UserError(f"--workers must be at least 1, got {n_workers}")
    if not (baseline / "runs.csv").is_file():
        raise UserError(
            f"--baseline {baseline}: no runs.csv there; give the folder of a finished "
            "default-profile campaign (formation bench cec2017 --out FOLDER)"
        )
    if scheduler is not None:
        check_scheduler_address(scheduler)
    base = read_baseline(baseline, seed)
    folder = out if out is not None else Path("results") / f"ablation-D{base.dim}"
    make_output_folder(folder)
    console = Console(stderr=True)
    with Progress(
        TextColumn("[progress.description]{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        console=console,
    ) as progress:
        tasks: dict[str, int] = {}

        def start(reading: str, total: int) -> None:
            tasks["now"] = progress.add_task(reading, total=total)

        def advance(record) -> None:
            progress.update(tasks["now"], advance=1)

        rows, seconds = run_ablation(
            base, folder, readings=chosen, runs=runs, seed=seed,
            data_dir=None if data_dir is None else str(data_dir),
            workers=n_workers, scheduler=scheduler, on_start=start, on_result=advance,
        )  # fmt: skip
    text = ablation_markdown(base, rows, runs, seconds)
    write_text(text, folder / "ablation.md")
    stdout_console().print(Markdown(text))
    stdout_console().print(f"results in {folder}/ (ablation.md, READING/runs.csv)")
