"""Run a CEC 2017 campaign: every algorithm on every function, several independent runs.

This is the experiment behind the paper's Tables 4, 5, 14 and 15 ("Experiment setting": N = 100,
G = 3000 generations, 15 runs per function and dimension, F2 excluded). A campaign is a list of
independent runs; each run is one call of :func:`run_one`, a top-level (picklable) function, so
the same runs can be executed

* in this process (``workers=1``),
* in local processes (``workers > 1``, :class:`concurrent.futures.ProcessPoolExecutor` with the
  ``spawn`` start method, which is safe next to the progress bar's thread), or
* on a Dask distributed cluster (``scheduler="tcp://host:8786"``; the workers need this package
  installed and the CEC 2017 data, see :func:`gcs.bench.cec2017.find_data_dir`).

Reproducibility: run ``r`` of algorithm ``a`` on function ``F_k`` at dimension ``D`` gets the seed
:func:`run_seed` ``(seed, a, k, D, r)``, derived with :class:`numpy.random.SeedSequence`, so a
run's result depends only on its own parameters, never on the scheduling, the number of workers
or on which other runs the campaign contains.

Results are recorded as the best function *value* (bias ``100·k`` included), which is what the
paper's tables report (e.g. F1 ≈ 1.59E+08, F10 ≈ 5.00E+03), and its error ``value - 100·k``.
"""

from __future__ import annotations

import concurrent.futures as cf
import csv
import dataclasses
import hashlib
import multiprocessing
import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Iterator, Mapping, Sequence

import numpy as np

from gcs.bench.cec2017 import CEC2017_FUNCTIONS, DIMENSIONS, cec2017
from gcs.bench.peers import PEERS, get_peer, require_peers
from gcs.errors import UserError
from gcs.optim import ALGORITHMS, get_optimizer
from gcs.optim.profiles import parse_profile, profile_params

PAPER_ORDER: tuple[str, ...] = ("spso", "sde", "apso", "ade", "ahpsode", "hpsoga", "ide", "pio")
"""Column order of the paper's tables; algorithms it does not list follow alphabetically."""

DASK_CONNECT_TIMEOUT = "10s"
"""How long to try to reach a Dask scheduler before giving up."""

RUN_COLUMNS: tuple[str, ...] = (
    "algorithm",
    "profile",
    "function",
    "dim",
    "run",
    "seed",
    "pop",
    "generations",
    "evaluations",
    "best_value",
    "error",
    "seconds",
)
"""Columns of ``runs.csv``, one row per run."""


@dataclass(frozen=True)
class RunSpec:
    """One run of a campaign, with its derived seed."""

    algorithm: str
    function: int
    dim: int
    run: int
    seed: int
    pop: int
    generations: int
    profile: str = field(default="default", kw_only=True)
    """The readings the algorithm runs with (:func:`gcs.optim.profiles.parse_profile`)."""


@dataclass(frozen=True)
class RunRecord(RunSpec):
    """The outcome of one run: what was run (its :class:`RunSpec`), what it found, what it cost."""

    evaluations: int
    best_value: float
    """Best function value found, bias ``100·function`` included (what the paper reports)."""
    error: float
    """``best_value - 100·function``: the distance to the known optimum value."""
    seconds: float
    """Wall time of the optimisation (data loading excluded)."""

    def row(self) -> dict[str, object]:
        """The ``runs.csv`` row (floats written with full precision)."""
        values = dataclasses.asdict(self)
        for key in ("best_value", "error", "seconds"):
            values[key] = repr(float(values[key]))
        return values


@dataclass(frozen=True)
class CampaignConfig:
    """What a campaign runs. Paper: pop 100, generations 3000, runs 15, D in {30, 50}."""

    algorithms: tuple[str, ...]
    functions: tuple[int, ...]
    dim: int = 10
    runs: int = 5
    pop: int = 100
    generations: int = 1500
    seed: int = 0
    data_dir: str | None = None
    profile: str = "default"
    """Readings of the paper the algorithms run with: ``default``, ``paper``, or an ablation
    form (:mod:`gcs.optim.profiles`). Seeds do not depend on it: every profile sees the same
    initial populations (common random numbers), which sharpens the comparison."""

    def __post_init__(self) -> None:
        try:
            parse_profile(self.profile)
        except ValueError as exc:
            raise UserError(str(exc)) from None
        if not self.algorithms:
            raise UserError("no algorithms to run")
        if not self.functions:
            raise UserError("no functions to run")
        for name in self.algorithms:
            if name not in ALGORITHMS and name not in PEERS:
                raise UserError(
                    f"unknown algorithm {name!r}; choose from {', '.join([*ALGORITHMS, *PEERS])}"
                )
        for fid in self.functions:
            if fid not in CEC2017_FUNCTIONS:
                raise UserError(
                    f"unknown CEC 2017 function F{fid}; valid: 1 and 3-30 (F2 is excluded)"
                )
        if self.dim not in DIMENSIONS:
            raise UserError(
                f"--dim {self.dim} is not a CEC 2017 dimension; "
                f"choose from {', '.join(map(str, DIMENSIONS))}"
            )
        for option, value, least in (
            ("--runs", self.runs, 1),
            ("--pop", self.pop, 4),
            ("--generations", self.generations, 1),
        ):
            if value < least:
                raise UserError(f"{option} must be at least {least}, got {value}")
        if self.seed < 0:
            raise UserError(f"--seed must be non-negative, got {self.seed}")
        if self.pop < 5 and any(name in PEERS for name in self.algorithms):
            raise UserError(f"--pop must be at least 5 with the peers (scipy's DE needs 5), got {self.pop}")


@dataclass
class CampaignResult:
    """All runs of a campaign, in plan order (algorithm, function, run)."""

    config: CampaignConfig
    records: list[RunRecord]
    histories: dict[tuple[str, int], np.ndarray]
    """Best-so-far value per generation, shape ``(runs, generations + 1)``, per (algorithm, fid)."""
    seconds: float
    """Wall time of the whole campaign."""
    reused: int = 0
    """How many of the runs were taken from earlier campaigns (``done``) rather than run here."""


# ------------------------------------------------------------------------------ option parsing
def parse_algorithms(text: str | None, peers: bool = False) -> tuple[str, ...]:
    """``"all"``/None: every registered algorithm (the paper's eight), in the paper's order; else a
    comma list of names and keywords.

    With ``peers=True`` (the CEC 2017 campaign) the list may also name the peers of
    :mod:`gcs.bench.peers` (``scipy-de``, ``cma-es``, ``pymoo-pso``) or the keyword ``peers``
    for all of them, e.g. ``all,peers``; a peer whose library is missing is one clear error.
    """
    everything = [a for a in PAPER_ORDER if a in ALGORITHMS]
    everything += sorted(set(ALGORITHMS) - set(everything))
    if text is None:
        return tuple(everything)
    choices = f"{', '.join(ALGORITHMS)}, all" + (f", {', '.join(PEERS)}, peers" if peers else "")
    names: list[str] = []
    for part in text.split(","):
        name = part.strip().lower()
        if not name:
            continue
        if name == "all":
            chosen = everything
        elif peers and name == "peers":
            chosen = list(PEERS)
        elif name in ALGORITHMS or (peers and name in PEERS):
            chosen = [name]
        else:
            where = "" if peers or name not in {*PEERS, "peers"} else " (peers run in bench cec2017 and bench speed only)"
            raise UserError(
                f"unknown algorithm {part.strip()!r} in --algorithms{where}; choose from {choices}"
            )
        names += [n for n in chosen if n not in names]
    if not names:
        raise UserError("--algorithms is empty")
    require_peers(names)
    return tuple(names)


def parse_functions(text: str) -> tuple[int, ...]:
    """``"all"`` or a comma list of numbers and ranges (``"1,3-10"``), sorted, deduplicated.

    A range skips F2 (``"1-30"`` is the whole suite); naming F2 alone is an error.
    """
    if text.strip().lower() == "all":
        return CEC2017_FUNCTIONS
    chosen: set[int] = set()
    for part in text.split(","):
        item = part.strip()
        if not item:
            continue
        try:
            if "-" in item:
                a, b = (int(s) for s in item.split("-", 1))
                if a > b:
                    raise UserError(f"empty range {item!r} in --functions")
                span = [k for k in range(a, b + 1) if k != 2]
            else:
                span = [int(item)]
        except ValueError as exc:
            if isinstance(exc, UserError):
                raise
            raise UserError(
                f"bad --functions item {item!r}: use numbers and ranges like 1,3-10, or all"
            ) from None
        for k in span:
            if k not in CEC2017_FUNCTIONS:
                why = " (F2 is excluded from CEC 2017)" if k == 2 else ""
                raise UserError(
                    f"unknown CEC 2017 function F{k} in --functions{why}; valid: 1 and 3-30"
                )
        chosen.update(span)
    if not chosen:
        raise UserError("--functions is empty")
    return tuple(sorted(chosen))


# ------------------------------------------------------------------------------------ planning
def run_seed(seed: int, algorithm: str, fid: int, dim: int, run: int) -> int:
    """The seed of run ``run`` of ``algorithm`` on F``fid`` at ``dim``: a 64-bit integer.

    ``SeedSequence(seed, spawn_key=(h(algorithm), fid, dim, run))`` with ``h`` the first 32
    bits of the SHA-256 of the name: independent streams for every run, stable across
    processes and Python versions (no ``hash()``).
    """
    key = int.from_bytes(hashlib.sha256(algorithm.encode()).digest()[:4], "little")
    sequence = np.random.SeedSequence(int(seed), spawn_key=(key, int(fid), int(dim), int(run)))
    return int(sequence.generate_state(1, np.uint64)[0])


def plan(config: CampaignConfig) -> list[RunSpec]:
    """Every run of the campaign, ordered by algorithm, function, run."""
    return [
        RunSpec(
            alg,
            fid,
            config.dim,
            r,
            run_seed(config.seed, alg, fid, config.dim, r),
            config.pop,
            config.generations,
            profile=config.profile,
        )
        for alg in config.algorithms
        for fid in config.functions
        for r in range(config.runs)
    ]


# ------------------------------------------------------------------------------------- one run
def run_one(
    algorithm: str,
    fid: int,
    dim: int,
    pop: int,
    generations: int,
    seed: int,
    data_dir: str | None,
    run: int = 0,
    profile: str = "default",
) -> tuple[RunRecord, np.ndarray]:
    """One run: ``algorithm`` with population ``pop`` for ``generations`` generations on F``fid``.

    ``profile`` chooses the readings of the paper the algorithm runs with.

    Returns the run's record and its best-so-far history (generation 0 first, length
    ``generations + 1``). Top-level so that process pools and Dask can pickle it.
    """
    function = cec2017(fid, dim, data_dir)
    bounds = np.column_stack(function.bounds)
    if algorithm in PEERS:  # a library's optimizer, with its own defaults under every profile
        optimizer = get_peer(algorithm, pop)
    else:
        optimizer = get_optimizer(algorithm, pop_size=pop, **profile_params(algorithm, profile))
    start = time.perf_counter()
    result = optimizer.minimize(function, bounds, generations=generations, seed=seed)
    seconds = time.perf_counter() - start
    record = RunRecord(
        algorithm=algorithm,
        function=fid,
        dim=dim,
        run=run,
        seed=seed,
        pop=pop,
        generations=int(result.generations),
        evaluations=int(result.evaluations),
        best_value=float(result.cost),
        error=float(result.cost - function.bias),
        seconds=seconds,
        profile=profile,
    )
    return record, np.asarray(result.history, dtype=float)


def _args(s: RunSpec, data_dir: str | None) -> tuple:
    """The arguments of :func:`run_one` for a planned run."""
    return (
        s.algorithm, s.function, s.dim, s.pop, s.generations, s.seed, data_dir, s.run, s.profile
    )


# ------------------------------------------------------------------------------------ executors
Outcome = tuple[RunRecord, np.ndarray]


def _in_process(specs: Sequence[RunSpec], data_dir: str | None) -> Iterator[Outcome]:
    for spec in specs:
        yield run_one(*_args(spec, data_dir))


PARENT_POLL_S = 1.0
"""How often a pool worker checks that the campaign that started it is still there."""


def _exit_with_parent(parent: int) -> None:
    """Pool-worker initializer: exit as soon as the campaign process is gone.

    A campaign killed with SIGTERM or SIGKILL cannot shut its pool down, and a worker
    blocked in a 3000-generation run would otherwise go on computing for nobody.
    """
    import threading

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(PARENT_POLL_S)
        os._exit(1)

    threading.Thread(target=watch, name="exit-with-parent", daemon=True).start()


def _process_pool(
    specs: Sequence[RunSpec], data_dir: str | None, workers: int
) -> Iterator[Outcome]:
    context = multiprocessing.get_context("spawn")
    pool = cf.ProcessPoolExecutor(
        max_workers=min(workers, len(specs)),
        mp_context=context,
        initializer=_exit_with_parent,
        initargs=(os.getpid(),),
    )
    try:
        futures = [pool.submit(run_one, *_args(spec, data_dir)) for spec in specs]
        for future in cf.as_completed(futures):
            yield future.result()
    finally:
        pool.shutdown(wait=True, cancel_futures=True)


def check_scheduler_address(scheduler: str) -> None:
    """A Dask address is ``[scheme://]host:port``; anything else is one clear error.

    Checked before a :class:`distributed.Client` is made: a client built on a bad address
    fails, then hangs 20 s at exit in its ``__del__`` and prints a traceback.
    """
    from distributed.comm.addressing import parse_address, parse_host_port

    try:
        scheme, location = parse_address(scheduler)
        if scheme in ("tcp", "tls"):
            parse_host_port(location)
    except (ValueError, TypeError) as exc:
        raise UserError(
            f"--scheduler {scheduler!r} is not a Dask address like tcp://127.0.0.1:8786: {exc}"
        ) from None


def _dask(specs: Sequence[RunSpec], data_dir: str | None, scheduler: str) -> Iterator[Outcome]:
    from distributed import Client, as_completed

    check_scheduler_address(scheduler)
    try:
        client = Client(scheduler, timeout=DASK_CONNECT_TIMEOUT, set_as_default=False)
    except Exception as exc:  # OSError (timeout, refused), ValueError/TypeError (bad address)
        raise UserError(f"cannot reach the Dask scheduler at {scheduler!r}: {exc}") from None
    try:
        futures = [client.submit(run_one, *_args(spec, data_dir), pure=False) for spec in specs]
        for future in as_completed(futures, loop=client.loop):
            try:
                yield future.result()
            except ValueError as exc:  # e.g. the CEC 2017 data is missing on a worker
                raise UserError(f"a run failed on the Dask cluster at {scheduler}: {exc}") from None
    finally:
        client.close()


# ------------------------------------------------------------------------------------- campaign
def check_data(config: CampaignConfig) -> None:
    """Load every function once here so a missing data file is one clear error, not N failures."""
    for fid in config.functions:
        try:
            cec2017(fid, config.dim, config.data_dir)
        except ValueError as exc:
            raise UserError(str(exc)) from None


def run_campaign(
    config: CampaignConfig,
    *,
    workers: int = 1,
    scheduler: str | None = None,
    on_result: Callable[[RunRecord], None] | None = None,
    partial_csv: str | os.PathLike[str] | None = None,
    partial_histories: str | os.PathLike[str] | None = None,
    done: Mapping[tuple[str, int, int], tuple[RunRecord, np.ndarray | None]] | None = None,
) -> CampaignResult:
    """Run every run of ``config`` and collect records and histories in plan order.

    ``workers`` local processes (1: this process) unless ``scheduler`` names a Dask scheduler.
    ``on_result`` is called as each run completes (e.g. a progress bar). If ``partial_csv`` is
    given, completed runs are appended to it as they arrive (completion order), and their
    histories to ``partial_histories`` (one ``np.save`` array per row), so an interrupted
    campaign leaves its finished runs there; both are deleted when the campaign ends.

    ``done`` holds runs already made, by ``(algorithm, function, run)``
    (:func:`gcs.bench.campaign_resume.find_done_runs`): they are not run again, and go first
    into the partial files. A (algorithm, function) with a run whose history is not known
    has no entry in ``histories``.
    """
    if workers < 1:
        raise UserError(f"--workers must be at least 1, got {workers}")
    specs = plan(config)
    finished: dict[tuple[str, int, int], tuple[RunRecord, np.ndarray | None]] = dict(done or {})
    todo = [s for s in specs if (s.algorithm, s.function, s.run) not in finished]
    outcomes: Iterator[Outcome]
    if not todo:
        outcomes = _in_process(todo, config.data_dir)
    elif scheduler is None:
        check_data(config)
        outcomes = (
            _in_process(todo, config.data_dir)
            if workers == 1
            else _process_pool(todo, config.data_dir, workers)
        )
    else:
        outcomes = _dask(todo, config.data_dir, scheduler)

    start = time.perf_counter()
    partial = histories_file = None
    writer = None
    if partial_csv is not None:
        partial = open(partial_csv, "w", newline="", encoding="utf-8")
        writer = csv.DictWriter(partial, fieldnames=RUN_COLUMNS)
        writer.writeheader()
        if partial_histories is not None:
            histories_file = open(partial_histories, "wb")

    def keep(record: RunRecord, history: np.ndarray | None) -> None:
        if writer is not None and partial is not None:
            writer.writerow(record.row())
            if histories_file is not None:
                empty = history is None
                np.save(histories_file, np.empty(0) if empty else np.asarray(history, dtype=float))
                histories_file.flush()
            partial.flush()

    try:
        for s in specs:
            key = (s.algorithm, s.function, s.run)
            if key in finished:
                keep(*finished[key])
        for record, history in outcomes:
            finished[(record.algorithm, record.function, record.run)] = (record, history)
            keep(record, history)
            if on_result is not None:
                on_result(record)
    finally:
        outcomes.close()  # shuts a pool or a client down, also on Ctrl-C
        if partial is not None:
            partial.close()
        if histories_file is not None:
            histories_file.close()
    seconds = time.perf_counter() - start
    for path in (partial_csv, partial_histories):
        if path is not None:
            Path(path).unlink(missing_ok=True)

    records = [finished[(s.algorithm, s.function, s.run)][0] for s in specs]
    histories = {}
    for alg in config.algorithms:
        for fid in config.functions:
            runs = [finished[(alg, fid, r)][1] for r in range(config.runs)]
            if all(h is not None for h in runs):
                histories[(alg, fid)] = np.stack(runs)
    return CampaignResult(config, records, histories, seconds, reused=len(specs) - len(todo))
