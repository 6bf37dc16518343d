"""The ablation: apply one reading of the paper at a time and see what it changes.

The baseline is a finished campaign of the paper's algorithms under the ``default`` profile
(its ``runs.csv``). For each reading of :data:`gcs.optim.profiles.READINGS`, only the algorithms
the reading changes are run again, under the profile ``default+READING``, on the same
functions, dimension, budget and seeds (runs ``0 .. runs-1``: every profile sees the same
initial populations). For each reading the summary gives

* per changed algorithm, on how many functions its mean error fell or rose, and the median
  over the functions of ``mean error with the reading / mean error without``;
* the Table 4 counts (functions on which each algorithm has the best mean) with the reading
  in place of the default, beside the baseline's and the paper's.

Each reading's runs go into ``OUT/READING/runs.csv``; a reading whose file already holds its
runs is not run again, and the runs an interrupted reading left in ``runs.csv.partial`` are
kept, so an interrupted ablation resumes where it stopped. A run another reading of ``OUT``
already made is taken from there (:mod:`gcs.bench.campaign_resume`): the ``paper`` row's IDE
is ``ide-constant-F``'s IDE, ``literal-baselines`` is the ``paper`` row without AHPSODE.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Mapping, Sequence

import numpy as np

from gcs.bench.campaign import CampaignConfig, RunRecord, plan, run_campaign, run_seed
from gcs.bench.campaign_folder import read_runs_csv
from gcs.bench.campaign_resume import PARTIAL_CSV, PARTIAL_HISTORIES, find_done_runs, refuse_foreign_partial
from gcs.bench.report import Summary, display_name, write_runs_csv
from gcs.errors import UserError
from gcs.optim.profiles import READINGS, affected_algorithms, parse_profile

PAPER_TABLE_4_SUM: Mapping[int, Mapping[str, int]] = {
    30: {"spso": 6, "sde": 2, "apso": 0, "ade": 0, "ahpsode": 13, "hpsoga": 6, "ide": 0, "pio": 2},
    50: {"spso": 0, "sde": 0, "apso": 2, "ade": 0, "ahpsode": 22, "hpsoga": 4, "ide": 0, "pio": 1},
}
"""The SUM row of the paper's Table 4 (functions on which each algorithm has the best mean)."""

LITERAL_BASELINES = "literal-baselines"
"""The ablation row that gives the paper profile to every algorithm but AHPSODE."""

Errors = dict[tuple[str, int], dict[int, float]]
"""``(algorithm, function) -> {run: error}``."""


@dataclass(frozen=True)
class Baseline:
    """What the ablation compares against: a campaign's errors and its setting."""

    errors: Errors
    dim: int
    pop: int
    generations: int
    algorithms: tuple[str, ...]
    functions: tuple[int, ...]


def read_baseline(folder: str | os.PathLike[str], seed: int) -> Baseline:
    """The default-profile runs of ``folder/runs.csv``, checked to come from base seed ``seed``."""
    rows = [r for r in read_runs_csv(Path(folder) / "runs.csv") if r.get("profile", "default") == "default"]
    if not rows:
        raise UserError(f"{folder}/runs.csv holds no runs of the default profile")
    settings = {(int(r["dim"]), int(r["pop"]), int(r["generations"])) for r in rows}
    if len(settings) != 1:
        raise UserError(f"{folder}/runs.csv mixes dimensions, populations or budgets: {settings}")
    (dim, pop, generations), = settings
    errors: Errors = {}
    for r in rows:
        alg, fid, run = r["algorithm"], int(r["function"]), int(r["run"])
        if int(r["seed"]) != run_seed(seed, alg, fid, dim, run):
            raise UserError(
                f"{folder}/runs.csv: run {run} of {alg} on F{fid} was not seeded from "
                f"--seed {seed}; give the campaign's seed"
            )
        errors.setdefault((alg, fid), {})[run] = float(r["error"])
    algorithms = tuple(dict.fromkeys(r["algorithm"] for r in rows))
    functions = tuple(sorted({int(r["function"]) for r in rows}))
    return Baseline(errors, dim, pop, generations, algorithms, functions)


def mean_errors(errors: Errors, algorithms: Sequence[str], functions: Sequence[int], runs: int) -> np.ndarray:
    """Mean error of runs ``0 .. runs-1``, shape ``(functions, algorithms)``; a gap is an error."""
    out = np.empty((len(functions), len(algorithms)))
    for j, alg in enumerate(algorithms):
        for i, fid in enumerate(functions):
            have = errors.get((alg, fid), {})
            missing = [r for r in range(runs) if r not in have]
            if missing:
                raise UserError(f"no run {missing[0]} of {alg} on F{fid} to compare with")
            out[i, j] = np.mean([have[r] for r in range(runs)])
    return out


def best_mean_counts(mean: np.ndarray, algorithms: Sequence[str], functions: Sequence[int], dim: int) -> np.ndarray:
    """Table 4's SUM row: on how many functions each algorithm has the best mean (ties count)."""
    summary = Summary(tuple(algorithms), tuple(functions), dim, 0, mean, np.full_like(mean, np.nan))
    return summary.best("mean").sum(axis=0).astype(int)


@dataclass(frozen=True)
class ReadingEffect:
    """What one reading does to one algorithm, and to the Table 4 counts."""

    reading: str
    algorithm: str
    better: int
    """Functions on which the mean error fell with the reading."""
    worse: int
    median_ratio: float
    """Median over the functions of mean error with the reading / without."""
    counts: np.ndarray
    """Table 4 SUM per algorithm (baseline order) with the reading applied."""


def variant_of(name: str) -> tuple[str, tuple[str, ...]]:
    """The profile of an ablation row and the algorithms it changes.

    ``name`` is a reading (profile ``default+name``), ``paper`` (every reading of the paper
    profile at once; the algorithms it leaves alone are the baseline's runs, bit for bit) or
    ``literal-baselines`` (the paper profile for every algorithm but AHPSODE, which keeps the
    defaults: were the paper's baselines run as Table 3 reads, and its AHPSODE not?).
    """
    if name in ("paper", LITERAL_BASELINES):
        changed = [a for r in parse_profile("paper").readings for a in affected_algorithms(r)]
        if name == LITERAL_BASELINES:
            changed = [a for a in changed if a != "ahpsode"]
        return "paper", tuple(dict.fromkeys(changed))
    return f"default+{name}", affected_algorithms(name)


def reading_config(reading: str, baseline: Baseline, runs: int, seed: int, data_dir: str | None) -> CampaignConfig:
    """The campaign that runs the algorithms ``reading`` changes, under its profile."""
    profile, changed = variant_of(reading)
    algorithms = tuple(a for a in changed if a in baseline.algorithms)
    return CampaignConfig(
        algorithms=algorithms,
        functions=baseline.functions,
        dim=baseline.dim,
        runs=runs,
        pop=baseline.pop,
        generations=baseline.generations,
        seed=seed,
        data_dir=data_dir,
        profile=profile,
    )


def errors_of(records: Sequence[RunRecord]) -> Errors:
    errors: Errors = {}
    for r in records:
        errors.setdefault((r.algorithm, r.function), {})[r.run] = r.error
    return errors


def load_reading(folder: Path, config: CampaignConfig) -> Errors | None:
    """The errors of a reading already run into ``folder``, or None if incomplete/different."""
    path = folder / "runs.csv"
    if not path.is_file():
        return None
    errors: Errors = {}
    for r in read_runs_csv(path):
        if r.get("profile") != config.profile or int(r["generations"]) != config.generations:
            return None
        errors.setdefault((r["algorithm"], int(r["function"])), {})[int(r["run"])] = float(r["error"])
    complete = all(
        run in errors.get((a, f), {})
        for a in config.algorithms
        for f in config.functions
        for run in range(config.runs)
    )
    return errors if complete else None


def effects(baseline: Baseline, reading: str, variant: Errors, runs: int) -> list[ReadingEffect]:
    """The per-algorithm effects of one reading against the baseline, on runs ``0 .. runs-1``."""
    algs, fns = baseline.algorithms, baseline.functions
    base = mean_errors(baseline.errors, algs, fns, runs)
    changed = [a for a in variant_of(reading)[1] if a in algs]
    with_reading = base.copy()
    for a in changed:
        with_reading[:, algs.index(a)] = mean_errors(variant, [a], fns, runs)[:, 0]
    counts = best_mean_counts(with_reading, algs, fns, baseline.dim)
    rows = []
    for a in changed:
        j = algs.index(a)
        old, new = base[:, j], with_reading[:, j]
        with np.errstate(divide="ignore", invalid="ignore"):
            ratio = np.where(old > 0, new / old, np.where(new > 0, np.inf, 1.0))
        rows.append(
            ReadingEffect(reading, a, int((new < old).sum()), int((new > old).sum()),
                          float(np.median(ratio)), counts)
        )  # fmt: skip
    return rows


def run_ablation(
    baseline: Baseline,
    out: Path,
    *,
    readings: Sequence[str],
    runs: int,
    seed: int,
    data_dir: str | None = None,
    workers: int = 1,
    scheduler: str | None = None,
    on_start: Callable[[str, int], None] | None = None,
    on_result: Callable[[RunRecord], None] | None = None,
) -> tuple[list[ReadingEffect], dict[str, float]]:
    """Run every reading not yet in ``out``; return the effects and each reading's seconds."""
    rows: list[ReadingEffect] = []
    seconds: dict[str, float] = {}
    for reading in readings:
        config = reading_config(reading, baseline, runs, seed, data_dir)
        folder = out / reading
        variant = load_reading(folder, config)
        if variant is None:
            folder.mkdir(parents=True, exist_ok=True)
            specs = plan(config)
            refuse_foreign_partial(
                specs, folder,
                "of another ablation (other seed, runs or baseline?); give the options it began with, or another --out",
            )  # fmt: skip
            done = find_done_runs(specs, [folder, *sorted(p for p in out.iterdir() if p.is_dir() and p != folder)])
            if on_start is not None:
                on_start(reading, len(specs) - len(done))
            result = run_campaign(
                config, workers=workers, scheduler=scheduler, on_result=on_result,
                partial_csv=folder / PARTIAL_CSV, partial_histories=folder / PARTIAL_HISTORIES,
                done=done,
            )  # fmt: skip
            write_runs_csv(result.records, folder / "runs.csv")
            if result.reused < len(specs):  # the wall time of the runs made here
                seconds[reading] = result.seconds
            variant = errors_of(result.records)
        rows.extend(effects(baseline, reading, variant, runs))
    return rows, seconds


def validate_readings(text: str) -> tuple[str, ...]:
    """``all`` (every reading, then ``paper`` and ``literal-baselines``) or a comma list of them."""
    names = [r.name for r in READINGS] + ["paper", LITERAL_BASELINES]
    if text.strip().lower() == "all":
        return tuple(names)
    chosen = tuple(dict.fromkeys(p.strip() for p in text.split(",") if p.strip()))
    for name in chosen:
        if name not in names:
            raise UserError(f"unknown reading {name!r} in --readings; choose from {', '.join(names)} or all")
    if not chosen:
        raise UserError("--readings is empty")
    return chosen


def ablation_markdown(baseline: Baseline, rows: Sequence[ReadingEffect], runs: int, seconds: Mapping[str, float]) -> str:
    """``ablation.md``: the effect table and the Table 4 counts per reading."""
    algs = baseline.algorithms
    base_counts = best_mean_counts(mean_errors(baseline.errors, algs, baseline.functions, runs),
                                   algs, baseline.functions, baseline.dim)  # fmt: skip
    lines = [
        f"# Ablation at D = {baseline.dim}: one reading at a time",
        "",
        f"{len(baseline.functions)} functions, runs 0-{runs - 1} (the same seeds in every "
        f"row), pop {baseline.pop}, {baseline.generations} generations. "
        "Ratio: median over the functions of the mean error with the reading divided by "
        "the mean error with the default; below 1 the reading helps. The row 'paper' applies "
        "every reading of the paper profile at once; 'literal-baselines' applies it to every "
        "algorithm but AHPSODE, which keeps the defaults.",
        "",
        "| reading | algorithm | better | worse | median ratio | seconds |",
        "|---|---|---|---|---|---|",
    ]
    for r in rows:
        took = seconds.get(r.reading)
        lines.append(
            f"| {r.reading} | {display_name(r.algorithm)} | {r.better} | {r.worse} | "
            f"{r.median_ratio:.3g} | {'' if took is None else f'{took:.0f}'} |"
        )
    lines += ["", "## Table 4 counts (best mean) with each reading", ""]
    lines.append("| | " + " | ".join(display_name(a) for a in algs) + " |")
    lines.append("|---" * (len(algs) + 1) + "|")
    paper = PAPER_TABLE_4_SUM.get(baseline.dim)
    if paper is not None:
        lines.append("| paper | " + " | ".join(str(paper.get(a, "")) for a in algs) + " |")
    lines.append("| default | " + " | ".join(str(c) for c in base_counts) + " |")
    seen: set[str] = set()
    for r in rows:
        if r.reading in seen:
            continue
        seen.add(r.reading)
        label = {"paper": "paper profile", LITERAL_BASELINES: "paper profile but AHPSODE"}.get(r.reading, f"+{r.reading}")
        lines.append(f"| {label} | " + " | ".join(str(c) for c in r.counts) + " |")
    return "\n".join(lines) + "\n"
