"""What a CEC 2017 campaign leaves behind: ``runs.csv``, ``convergence.npz``, ``summary.md``, plots.

``summary.md`` has the layout of the paper's appendix Tables 14/15 (rows ``F-k`` Mean / Std, one
column per algorithm, values like ``1.59E+08``; the lowest value of every row in bold), the
counts of Tables 4 (best mean) and 5 (lowest standard deviation) per function type, the
statistics CEC papers report (Wilcoxon rank-sum +/=/− of AHPSODE against each algorithm and
Friedman mean ranks, :mod:`gcs.bench.cec_statistics`) beside the paper's Table 4 and 5 counts,
the Friedman rank per function class, and at D = 30 and 50 our means against the paper's
Table 14 or 15.

A summary is built from :class:`CampaignRuns`: the best values and histories of every
(series, function). A *series* is an algorithm under one profile, labelled ``ahpsode`` for the
``default`` profile and ``ahpsode[paper]`` otherwise (:func:`series_label`); a campaign just run
(:class:`~gcs.bench.campaign.CampaignResult`) and finished campaign folders read back and merged
(:mod:`gcs.bench.campaign_folder`) give the same summary.

Conventions (stated in ``summary.md`` too):

* values are best function values with the bias ``100·k`` included, as in the paper's tables;
* Std is the sample standard deviation (``ddof = 1``, MATLAB's ``std``); with one run it is
  undefined and shown as ``n/a``;
* a row's best is its minimum; exact ties are all bold and all counted, so a SUM can exceed
  the number of functions;
* Table 4/5 counts are taken among the paper's algorithms of each profile, never the peers
  (:mod:`gcs.bench.peers`), so that they stay comparable with the paper's; the ranks and tests
  take every series.

Files are written to ``name.tmp`` and renamed, so a file that exists is complete. Plots use
matplotlib's object API on the Agg canvas (no pyplot, no window).
"""

from __future__ import annotations

import csv
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable, Sequence, Union

import numpy as np

from gcs.bench.campaign import RUN_COLUMNS, CampaignResult, RunRecord
from gcs.bench.cec_statistics import ALPHA, Friedman, RankSum, friedman, places, rank_sum_table
from gcs.bench.peers import is_peer

CATEGORIES: tuple[tuple[str, tuple[int, ...]], ...] = (
    ("Unimodal functions", (1, 3)),
    ("Multimodal functions", tuple(range(4, 11))),
    ("Hybrid functions", tuple(range(11, 21))),
    ("Composition functions", tuple(range(21, 31))),
)
"""Function types of CEC 2017 as in Tables 4 and 5."""

DISPLAY_NAMES: dict[str, str] = {}
"""Column headers differing from the upper-cased name. None: a header is the name the CLI
accepts, upper-cased (``pio`` is PIO, the optimizer the paper's tables call SPIO)."""

DEFAULT_PROFILE = "default"
REFERENCE = "ahpsode"
"""The algorithm the rank-sum tests set against every other (the paper's)."""


def series_label(algorithm: str, profile: str | None = DEFAULT_PROFILE) -> str:
    """``ahpsode`` under the default profile, ``ahpsode[paper]`` under another."""
    return algorithm if profile in (None, "", DEFAULT_PROFILE) else f"{algorithm}[{profile}]"


def algorithm_of(label: str) -> str:
    """The algorithm of a series label (``ahpsode[paper]`` -> ``ahpsode``)."""
    return label.split("[", 1)[0]


def profile_of(label: str) -> str:
    """The profile of a series label (``ahpsode[paper]`` -> ``paper``; no bracket: default)."""
    return label[len(algorithm_of(label)) + 1 : -1] if "[" in label else DEFAULT_PROFILE


def display_name(algorithm: str) -> str:
    """The column header of an algorithm: its CLI name upper-cased (``pio`` -> ``PIO``).

    A series label keeps its profile as written: ``ahpsode[paper]`` -> ``AHPSODE[paper]``.
    """
    name = algorithm_of(algorithm)
    return DISPLAY_NAMES.get(name, name.upper()) + algorithm[len(name) :]


def format_value(x: float) -> str:
    """The paper's number format: three significant digits, ``1.59E+08``; ``n/a`` for NaN."""
    return "n/a" if not np.isfinite(x) else f"{x:.2E}"


# ------------------------------------------------------------------------------ what is summed up
@dataclass
class CampaignRuns:
    """The runs a summary is made of: best values and histories per (series, function)."""

    series: tuple[str, ...]
    """Series labels in column order (:func:`series_label`)."""
    functions: tuple[int, ...]
    dim: int
    values: dict[tuple[str, int], np.ndarray]
    """Best value of each run, in run order."""
    histories: dict[tuple[str, int], np.ndarray]
    """Best-so-far per generation, ``(runs, generations + 1)``; may lack series (no plot then)."""
    settings: dict[str, tuple[int, int, int]]
    """Per series: ``(runs, pop, generations)``."""
    rows: list[dict[str, Any]] = field(default_factory=list)
    """The ``runs.csv`` rows."""
    seed: int | None = None
    """The base seed, when known (a campaign just run)."""
    seconds: float | None = None
    """Wall time of the campaign, when known."""
    run_seconds: float = 0.0
    """Sum of the runs' wall times."""
    reused: int = 0
    """Runs taken from earlier campaigns (``--resume``/``--reuse``): not in ``seconds``."""
    sources: tuple[str, ...] = ()
    """The folders it was read from."""
    left_out: tuple[int, ...] = ()
    """Functions some series ran and others did not (left out of the summary)."""

    @property
    def runs(self) -> int:
        """The fewest runs of any series."""
        return min(r for r, _, _ in self.settings.values())


CampaignLike = Union[CampaignResult, CampaignRuns]


def as_runs(result: CampaignLike) -> CampaignRuns:
    """A campaign just run, as :class:`CampaignRuns` (a :class:`CampaignRuns` is returned as is)."""
    if isinstance(result, CampaignRuns):
        return result
    cfg = result.config
    profile = getattr(cfg, "profile", DEFAULT_PROFILE)
    label = {a: series_label(a, profile) for a in cfg.algorithms}
    collected: dict[tuple[str, int], list[tuple[int, float]]] = {}
    for r in result.records:
        key = (series_label(r.algorithm, getattr(r, "profile", profile)), r.function)
        collected.setdefault(key, []).append((r.run, r.best_value))
    values = {k: np.asarray([v for _, v in sorted(runs)]) for k, runs in collected.items()}
    return CampaignRuns(
        series=tuple(label[a] for a in cfg.algorithms),
        functions=tuple(cfg.functions),
        dim=cfg.dim,
        values=values,
        histories={(label[a], fid): h for (a, fid), h in result.histories.items()},
        settings={label[a]: (cfg.runs, cfg.pop, cfg.generations) for a in cfg.algorithms},
        rows=[r.row() for r in result.records],
        seed=cfg.seed,
        seconds=result.seconds,
        run_seconds=float(sum(r.seconds for r in result.records)),
        reused=result.reused,
    )


@dataclass(frozen=True)
class Summary:
    """Mean and std of the best value per function (rows) and algorithm (columns)."""

    algorithms: tuple[str, ...]
    functions: tuple[int, ...]
    dim: int
    runs: int
    mean: np.ndarray
    """Shape ``(len(functions), len(algorithms))``."""
    std: np.ndarray
    """Sample standard deviation (ddof = 1); NaN with a single run."""

    def best(self, which: str) -> np.ndarray:
        """Boolean mask of the row minima of ``"mean"`` or ``"std"`` (ties all True)."""
        values = self.mean if which == "mean" else self.std
        with np.errstate(invalid="ignore"):
            finite = np.where(np.isfinite(values), values, np.inf)
            lowest = finite.min(axis=1, keepdims=True)
            return np.isfinite(lowest) & (finite == lowest)

    def counts(self, which: str) -> list[tuple[str, tuple[int, ...], np.ndarray]]:
        """Tables 4/5: per function type, the functions run and each algorithm's number of bests."""
        mask = self.best(which)
        rows = []
        for name, members in CATEGORIES:
            chosen = tuple(k for k in self.functions if k in members)
            index = [self.functions.index(k) for k in chosen]
            rows.append((name, chosen, mask[index].sum(axis=0).astype(int)))
        return rows

    def subset(self, algorithms: Sequence[str]) -> "Summary":
        """The same summary for some of its columns only."""
        index = [self.algorithms.index(a) for a in algorithms]
        return Summary(
            tuple(algorithms), self.functions, self.dim, self.runs, self.mean[:, index], self.std[:, index]
        )


def summarize(result: CampaignLike) -> Summary:
    """Mean/std of ``best_value`` over the runs of every (function, series)."""
    runs = as_runs(result)
    mean = np.full((len(runs.functions), len(runs.series)), np.nan)
    std = np.full_like(mean, np.nan)
    for i, fid in enumerate(runs.functions):
        for j, label in enumerate(runs.series):
            v = runs.values[(label, fid)]
            mean[i, j] = v.mean()
            if v.size > 1:
                std[i, j] = v.std(ddof=1)
    return Summary(runs.series, runs.functions, runs.dim, runs.runs, mean, std)


def count_groups(series: Sequence[str]) -> list[tuple[str, tuple[str, ...]]]:
    """The groups Table 4/5 counts are taken in: per profile, its algorithms that are not peers.

    A campaign of peers only is counted among its peers.
    """
    groups: dict[str, list[str]] = {}
    for label in series:
        if not is_peer(label):
            groups.setdefault(profile_of(label), []).append(label)
    if not groups:
        return [("peers", tuple(series))]
    return [(profile, tuple(labels)) for profile, labels in groups.items()]


# -------------------------------------------------------------------------------------- files
def _atomic_path(path: Path) -> Path:
    return path.with_name(path.name + ".tmp")


def write_runs_csv(records: Sequence[RunRecord], path: str | os.PathLike[str]) -> Path:
    """One row per run, columns :data:`~gcs.bench.campaign.RUN_COLUMNS`."""
    return write_run_rows([record.row() for record in records], path)


def write_run_rows(rows: Sequence[dict[str, Any]], path: str | os.PathLike[str]) -> Path:
    """``runs.csv`` from rows (dicts); a missing ``profile`` is written as ``default``.

    Columns: :data:`~gcs.bench.campaign.RUN_COLUMNS`, then any others the rows have.
    """
    path = Path(path)
    extra = sorted({k for row in rows for k in row} - set(RUN_COLUMNS))
    fieldnames = [*RUN_COLUMNS, *extra]
    tmp = _atomic_path(path)
    with open(tmp, "w", newline="", encoding="utf-8") as fh:
        writer = csv.DictWriter(fh, fieldnames=fieldnames, restval="")
        writer.writeheader()
        for row in rows:
            if "profile" in fieldnames and not row.get("profile"):
                row = {**row, "profile": DEFAULT_PROFILE}
            writer.writerow(row)
    os.replace(tmp, path)
    return path


def write_convergence(result: CampaignLike, path: str | os.PathLike[str]) -> Path:
    """``convergence.npz``: ``"{series}_F{k}"`` → best-so-far, ``(runs, generations + 1)``.

    Also ``generation`` (0 … G, the longest run) and ``algorithms``/``functions`` (the series
    labels and functions, in the campaign's order). A series is its algorithm's name under the
    default profile, so a default campaign's keys are ``"ahpsode_F1"``.
    """
    runs = as_runs(result)
    path = Path(path)
    arrays = {f"{label}_F{fid}": h for (label, fid), h in runs.histories.items()}
    longest = max((g for _, _, g in runs.settings.values()), default=0)
    arrays["generation"] = np.arange(longest + 1)
    arrays["algorithms"] = np.asarray(runs.series)
    arrays["functions"] = np.asarray(runs.functions)
    tmp = _atomic_path(path)
    with open(tmp, "wb") as fh:
        np.savez_compressed(fh, **arrays)
    os.replace(tmp, path)
    return path


def _bold(text: str, on: bool) -> str:
    return f"**{text}**" if on else text


def _markdown_table(
    header: Sequence[str], rows: Sequence[Sequence[str]], numeric_from: int = 2
) -> list[str]:
    align = ["---" if i < numeric_from else "---:" for i in range(len(header))]
    return ["| " + " | ".join(cells) + " |" for cells in (header, align, *rows)]


def results_rows(summary: Summary) -> list[list[str]]:
    """Rows of the Table 14/15 layout: ``[F-k, Mean, values…]``, ``["", Std, values…]``."""
    best_mean, best_std = summary.best("mean"), summary.best("std")
    rows = []
    for i, fid in enumerate(summary.functions):
        means = (_bold(format_value(v), b) for v, b in zip(summary.mean[i], best_mean[i]))
        stds = (_bold(format_value(v), b) for v, b in zip(summary.std[i], best_std[i]))
        rows.append([f"F{fid}", "Mean", *means])
        rows.append(["", "Std", *stds])
    return rows


PAPER_TABLES = Path(__file__).with_name("paper_tables_14_15.csv")
"""The paper's Tables 14 (30-D) and 15 (50-D): mean and std of each algorithm per function."""

PAPER_COUNTS = Path(__file__).with_name("paper_tables_4_5.csv")
"""The paper's Tables 4 (best mean) and 5 (lowest std): counts per function type, 30-D and 50-D.

As printed, cell by cell, with two misprints of Table 5 read as follows: its fourth 30-D row
is labelled "Hybrid functions" again but is the composition row (the rows come in the order
of Table 4), and its 50-D SUM row repeats the composition row (SDE 4, ADE 2, AHPSODE 2,
HPSOGA 1, SPIO 1), so the SUM used here is the column sum (SDE 7, AHPSODE 9, SPIO 7...).
Table 4's printed SUM rows equal its column sums.
"""

TYPE_KEYS = ("unimodal", "multimodal", "hybrid", "composition")
"""The function types of :data:`CATEGORIES`, as keyed in :data:`PAPER_COUNTS`."""


def paper_values(dim: int) -> dict[tuple[int, str, str], float]:
    """``{(function, "mean"|"std", algorithm): value}`` from Tables 14/15; empty for other D."""
    with PAPER_TABLES.open(newline="") as fh:
        return {
            (int(r["function"]), r["statistic"], r["algorithm"]): float(r["value"])
            for r in csv.DictReader(fh)
            if int(r["dim"]) == dim
        }


def paper_counts(table: int, dim: int) -> dict[str, dict[str, int]]:
    """``{algorithm: {type: count}}`` of the paper's Table 4 or 5 at ``dim``; empty for other D."""
    counts: dict[str, dict[str, int]] = {}
    with PAPER_COUNTS.open(newline="") as fh:
        for r in csv.DictReader(fh):
            if int(r["table"]) == table and int(r["dim"]) == dim:
                counts.setdefault(r["algorithm"], {})[r["type"]] = int(r["count"])
    return counts


def paper_rows(summary: Summary) -> list[list[str]]:
    """Rows ``[F-k, Paper mean, …]`` and ``["", Ours / paper, …]`` for the functions the paper has."""
    paper = paper_values(summary.dim)
    rows = []
    ratios: list[list[float]] = [[] for _ in summary.algorithms]
    for i, fid in enumerate(summary.functions):
        ref = [paper.get((fid, "mean", algorithm_of(a))) for a in summary.algorithms]
        if all(v is None for v in ref):
            continue
        rows.append([f"F{fid}", "Paper mean", *(format_value(v) if v else "–" for v in ref)])
        rows.append(["", "Ours / paper", *(f"{m / v:.3g}" if v else "–" for m, v in zip(summary.mean[i], ref))])
        for j, (m, v) in enumerate(zip(summary.mean[i], ref)):
            if v:
                ratios[j].append(m / v)
    if rows:
        rows.append(["All", "Median ours / paper", *(f"{np.median(r):.3g}" if r else "–" for r in ratios)])
        rows.append(["", "Functions below 1", *(f"{sum(x < 1 for x in r)}/{len(r)}" if r else "–" for r in ratios)])
    return rows


def function_list(functions: Sequence[int]) -> str:
    """``F1, F3, F4-F10``: runs of three or more consecutive numbers written as ranges."""
    groups: list[list[int]] = []
    for k in sorted(functions):
        if groups and k == groups[-1][-1] + 1:
            groups[-1].append(k)
        else:
            groups.append([k])
    return ", ".join(
        f"F{g[0]}" if len(g) == 1 else f"F{g[0]}, F{g[1]}" if len(g) == 2 else f"F{g[0]}-F{g[-1]}"
        for g in groups
    )


def count_rows(summary: Summary, which: str) -> list[list[str]]:
    """Rows of the Table 4/5 layout; zero counts blank like the paper's, SUM always shown."""
    rows = []
    total = np.zeros(len(summary.algorithms), dtype=int)
    for name, chosen, counts in summary.counts(which):
        run = function_list(chosen) if chosen else "none run"
        rows.append([name, run, *(str(c) if c else "" for c in counts)])
        total += counts
    rows.append(["SUM", f"{len(summary.functions)} functions", *(str(c) for c in total)])
    return rows


# --------------------------------------------------------------------------------- statistics
@dataclass(frozen=True)
class Standing:
    """Where every series stands: rank-sum tests against the reference, Friedman ranks, counts."""

    summary: Summary
    reference: str | None
    """The series the rank-sum tests set against the others; None if there is no AHPSODE."""
    rank_sums: dict[str, RankSum]
    friedman: Friedman
    best_mean: dict[str, int]
    """Table 4 SUM within each series' count group (peers: absent)."""
    lowest_std: dict[str, int]


def pick_reference(series: Sequence[str], wanted: str | None = None) -> str | None:
    """``wanted`` if given (must be a series), else ``ahpsode``, else the first AHPSODE series."""
    if wanted is not None:
        if wanted not in series:
            raise ValueError(f"--reference {wanted!r} is not a series here; choose from {', '.join(series)}")
        return wanted
    if REFERENCE in series:
        return REFERENCE
    return next((s for s in series if algorithm_of(s) == REFERENCE), None)


def standing(runs: CampaignRuns, reference: str | None = None, alpha: float = ALPHA) -> Standing:
    """The statistics of a campaign: rank-sum tests, Friedman ranks, Table 4/5 SUMs."""
    s = summarize(runs)
    ref = pick_reference(s.algorithms, reference)
    sums = {}
    if ref is not None:
        others = [a for a in s.algorithms if a != ref]
        sums = {t.other: t for t in rank_sum_table(runs.values, ref, others, s.functions, alpha)}
    best_mean, lowest_std = {}, {}
    for _, labels in count_groups(s.algorithms):
        sub = s.subset(labels)
        for which, out in (("mean", best_mean), ("std", lowest_std)):
            out.update(zip(labels, (int(c) for c in sub.best(which).sum(axis=0))))
    return Standing(s, ref, sums, friedman(s.mean, s.algorithms, s.functions), best_mean, lowest_std)


def _paper_sum(table: int, dim: int, label: str) -> str:
    counts = paper_counts(table, dim).get(algorithm_of(label))
    return "–" if counts is None or is_peer(label) else str(sum(counts.values()))


def statistics_rows(st: Standing) -> list[list[str]]:
    """Per series: ``[name, +/=/−, Friedman rank, place, T4 ours, T4 paper, T5 ours, T5 paper]``."""
    s = st.summary
    place = places(st.friedman.mean_rank)
    rows = []
    for j, label in enumerate(s.algorithms):
        test = "ref." if label == st.reference else st.rank_sums[label].text() if label in st.rank_sums else "–"
        rows.append([
            display_name(label), test, f"{st.friedman.mean_rank[j]:.2f}", str(place[j]),
            str(st.best_mean[label]) if label in st.best_mean else "–", _paper_sum(4, s.dim, label),
            str(st.lowest_std[label]) if label in st.lowest_std else "–", _paper_sum(5, s.dim, label),
        ])  # fmt: skip
    return rows


STATISTICS_HEADER = ("Algorithm", "+/=/−", "Rank", "Place", "T4", "T4 paper", "T5", "T5 paper")

CLASS_NAMES = ("Unimodal", "Multimodal", "Hybrid", "Composition")


def class_rank_rows(st: Standing) -> list[list[str]]:
    """Per series: mean Friedman rank (and place) in each function class and over all functions."""
    columns = [st.friedman.mean_rank_over(members) for _, members in CATEGORIES]
    columns.append(st.friedman.mean_rank)
    cells = []
    for ranks in columns:
        if np.all(np.isnan(ranks)):
            cells.append(["–"] * len(ranks))
        else:
            cells.append([f"{r:.2f} ({p})" for r, p in zip(ranks, places(ranks))])
    return [[display_name(label), *(c[j] for c in cells)] for j, label in enumerate(st.summary.algorithms)]


def class_header(functions: Sequence[int]) -> list[str]:
    """``Unimodal (2)``...: the classes with the number of their functions run, then ``All``."""
    return [
        *(f"{name} ({sum(k in members for k in functions)})" for name, (_, members) in zip(CLASS_NAMES, CATEGORIES)),
        f"All ({len(functions)})",
    ]


def statistics_notes(st: Standing, runs: CampaignRuns) -> list[str]:
    """What the statistics columns mean, in sentences (for ``summary.md``)."""
    s, fr = st.summary, st.friedman
    ref = display_name(st.reference) if st.reference else None
    test = (
        f"+/=/−: per function, the two-sided Wilcoxon rank-sum test (scipy.stats.mannwhitneyu: "
        f"tie-corrected, exact for small tie-free samples) of {ref}'s runs against the algorithm's, "
        f"p < {ALPHA:g}: + {ref} significantly better (lower), = no significant difference, "
        f"− {ref} significantly worse; counts over the {len(s.functions)} functions."
        if ref
        else "+/=/−: no AHPSODE series here to test the others against."
    )
    if runs.runs < 4:
        test += f" With {runs.runs} runs no difference can be significant (the least exact p is 0.1)."
    p = "undefined" if not np.isfinite(fr.pvalue) else f"{fr.pvalue:.3g}"
    chi = "" if not np.isfinite(fr.statistic) else f"χ² = {fr.statistic:.1f}, "
    paper = s.dim in (30, 50)
    return [
        test,
        f"Rank: Friedman mean rank, each function's means ranked (1 = lowest, ties averaged, "
        f"scipy.stats.rankdata) and averaged over the functions; Place orders them. Friedman's "
        f"test over {len(s.algorithms)} algorithms and {len(s.functions)} functions "
        f"(scipy.stats.friedmanchisquare): {chi}p = {p}.",
        "T4/T5: functions with the best mean / lowest std among the paper's algorithms of the same "
        "profile (Tables 4 and 5's SUM; peers are not counted)"
        + (
            f"; T4/T5 paper: the SUM of the paper's Tables 4 and 5 at {s.dim}-D (Table 5's 50-D SUM is "
            "the column sum: the printed row repeats the composition row)."
            if paper
            else f"; the paper has no Tables 4 and 5 at {s.dim}-D (only 30 and 50)."
        ),
    ]


# ------------------------------------------------------------------------------------ summary
def _settings_text(runs: CampaignRuns) -> str:
    """``population 100, 1000 generations, 5 runs`` (per group of series if they differ)."""
    groups: dict[tuple[int, int, int], list[str]] = {}
    for label in runs.series:
        groups.setdefault(runs.settings[label], []).append(label)

    def text(setting: tuple[int, int, int]) -> str:
        n, pop, gens = setting
        return f"population {pop}, {gens} generations, {n} runs"

    if len(groups) == 1:
        return text(next(iter(groups)))
    return "; ".join(f"{', '.join(display_name(a) for a in labels)}: {text(k)}" for k, labels in groups.items())


def summary_markdown(result: CampaignLike, reference: str | None = None) -> str:
    """``summary.md``: the campaign, Tables 14/15, 4/5, the CEC statistics, the paper's values."""
    runs = as_runs(result)
    st = standing(runs, reference)
    s = st.summary
    names = [display_name(a) for a in s.algorithms]
    timing = (
        f"Wall time {runs.seconds:.1f} s." if runs.seconds is not None
        else f"Runs' time {runs.run_seconds:.1f} s."
    )  # fmt: skip
    if runs.reused:
        made = len(runs.rows) - runs.reused
        timing = (f"Wall time {runs.seconds:.1f} s for the {made} runs made here; {runs.reused} runs were "
                  "taken from earlier campaigns (--resume/--reuse; their own times are in runs.csv).")  # fmt: skip
    seed = f", base seed {runs.seed}" if runs.seed is not None else ""
    lines = [
        f"# CEC 2017 campaign, D = {runs.dim}",
        "",
        f"{len(s.algorithms)} algorithms × {len(s.functions)} functions; {_settings_text(runs)}{seed} "
        f"(paper: population 100, 3000 generations, 15 runs, D = 30 and 50). {timing}",
    ]
    if runs.sources:
        what = "Merged from" if len(runs.sources) > 1 else "Read from"
        lines += ["", f"{what}: " + ", ".join(f"`{p}`" for p in runs.sources) + "."]
    if runs.left_out:
        lines += ["", f"Left out (not run by every algorithm): {function_list(runs.left_out)}."]
    peers = [display_name(a) for a in s.algorithms if is_peer(a)]
    lines += [
        "",
        "Values are the best function value found, bias 100·k included, as in the paper's tables; "
        "Std is the sample standard deviation (ddof = 1). The lowest value of each row is bold; "
        "exact ties are all bold and all counted below.",
        "",
        f"## Results at {runs.dim}-D (layout of Tables 14 and 15)",
        "",
        *_markdown_table(["Fun", "", *names], results_rows(s)),
        "",
    ]
    groups = count_groups(s.algorithms)
    for table, which, title in (
        (4, "mean", "the best mean"),
        (5, "std", "the lowest standard deviation"),
    ):
        lines += [f"## Number of functions where each algorithm has {title} (Table {table})", ""]
        if peers and len(groups) and groups[0][0] != "peers":
            lines += [
                f"Among the paper's algorithms; the peers ({', '.join(peers)}: the libraries' optimizers "
                "at the same budget, pop × (generations + 1) evaluations, and seeds; settings in "
                "`gcs/bench/peers.py`) are ranked below.",
                "",
            ]
        for profile, labels in groups:
            if len(groups) > 1:
                lines += [f"Profile `{profile}`:", ""]
            header = ["Function type", "Functions", *(display_name(a) for a in labels)]
            lines += [*_markdown_table(header, count_rows(s.subset(labels), which)), ""]
    lines += [
        f"## Wilcoxon rank-sum and Friedman ranks, beside the paper's Tables 4 and 5",
        "",
        *_markdown_table(STATISTICS_HEADER, statistics_rows(st), numeric_from=1),
        "",
        *(f"- {note}" for note in statistics_notes(st, runs)),
        "",
        "## Friedman rank per function class",
        "",
        "Mean rank (place) over the functions of each class, the ranks as above (among every "
        "algorithm of this summary, peers included).",
        "",
        *_markdown_table(["Algorithm", *class_header(s.functions)], class_rank_rows(st), numeric_from=1),
        "",
    ]
    against = paper_rows(s)
    if against:
        lines += [
            f"## Against the paper (Table {14 if runs.dim == 30 else 15})",
            "",
            "The paper's mean for each algorithm and function, and our mean divided by it "
            "(below 1: we found lower values; the paper ran MATLAB, pop 100, 3000 generations, 15 runs).",
            "",
            *_markdown_table(["Fun", "", *names], against),
            "",
        ]
    return "\n".join(lines)


def write_text(text: str, path: str | os.PathLike[str]) -> Path:
    """Write a text file atomically."""
    path = Path(path)
    tmp = _atomic_path(path)
    tmp.write_text(text, encoding="utf-8")
    os.replace(tmp, path)
    return path


# -------------------------------------------------------------------------------------- plots
def _save(fig, path: Path) -> Path:
    tmp = _atomic_path(path)
    fig.savefig(tmp, format="png", dpi=110)
    os.replace(tmp, path)
    return path


def _log_scale_helps(values: np.ndarray) -> bool:
    values = values[np.isfinite(values)]
    return values.size > 0 and values.min() > 0 and values.max() / values.min() > 100


def boxplot(result: CampaignLike, fid: int, path: str | os.PathLike[str]) -> Path:
    """Box plot of the runs' best values per algorithm on F``fid`` (the paper's Figs. 19-22)."""
    from matplotlib.figure import Figure

    runs = as_runs(result)
    data = [runs.values[(label, fid)] for label in runs.series]
    fig = Figure(figsize=(max(5.0, 1.0 + 0.9 * len(runs.series)), 4.5), layout="constrained")
    ax = fig.add_subplot()
    ax.boxplot(data, tick_labels=[display_name(a) for a in runs.series])
    if len(runs.series) > 8:
        ax.tick_params(axis="x", labelrotation=30)
    if _log_scale_helps(np.concatenate([np.asarray(d) for d in data])):
        ax.set_yscale("log")
    ax.set_title(f"CEC 2017 F{fid}, D = {runs.dim}\nbest value of {runs.runs} runs")
    ax.set_ylabel("best function value")
    ax.grid(True, axis="y", alpha=0.3)
    return _save(fig, Path(path))


def convergence_plot(result: CampaignLike, fid: int, path: str | os.PathLike[str]) -> Path:
    """Mean best-so-far value vs generation per algorithm, log y (the paper's Figs. 23-26).

    Peers are drawn dashed.
    """
    from matplotlib.figure import Figure

    runs = as_runs(result)
    fig = Figure(figsize=(7.0, 4.5), layout="constrained")
    ax = fig.add_subplot()
    lows = []
    for label in runs.series:
        if (label, fid) not in runs.histories:
            continue
        curve = runs.histories[(label, fid)].mean(axis=0)
        lows.append(curve.min())
        style = "--" if is_peer(label) else "-"
        ax.plot(np.arange(curve.size), curve, style, label=display_name(label), linewidth=1.3)
    ax.set_yscale("log" if lows and min(lows) > 0 else "symlog")
    ax.set_title(f"CEC 2017 F{fid}, D = {runs.dim}: mean best-so-far of {runs.runs} runs")
    ax.set_xlabel("generation")
    ax.set_ylabel("best function value")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize="small", ncols=2 if len(lows) > 8 else 1)
    return _save(fig, Path(path))


# ------------------------------------------------------------------------------------ all files
def write_outputs(
    result: CampaignLike,
    out: str | os.PathLike[str],
    *,
    reference: str | None = None,
    data_files: bool = True,
) -> list[Path]:
    """Everything of a campaign into folder ``out`` (created): CSV, NPZ, Markdown, PNGs.

    ``data_files=False`` leaves ``runs.csv`` and ``convergence.npz`` alone (a summary rebuilt
    in the folder it was read from). Convergence plots need histories; a series without them
    is left out of its plot.
    """
    runs = as_runs(result)
    folder = Path(out)
    folder.mkdir(parents=True, exist_ok=True)
    written = []
    if data_files:
        written.append(write_run_rows(runs.rows, folder / "runs.csv"))
        written.append(write_convergence(runs, folder / "convergence.npz"))
    written.append(write_text(summary_markdown(runs, reference), folder / "summary.md"))
    for fid in runs.functions:
        written.append(boxplot(runs, fid, folder / f"boxplot_F{fid}.png"))
        if any((label, fid) in runs.histories for label in runs.series):
            written.append(convergence_plot(runs, fid, folder / f"convergence_F{fid}.png"))
    return written


# ------------------------------------------------------------------------------ terminal tables
TERMINAL_WIDTH = 80
"""The printed tables are folded (their value columns split) to fit this many columns."""


def fold_columns(label_widths: Sequence[int], widths: Sequence[int], limit: int = TERMINAL_WIDTH) -> list[list[int]]:
    """Split value columns into consecutive groups whose table, with the label columns, fits ``limit``.

    A table's width is the sum of its columns' widths plus one space between columns.
    """
    fixed = sum(label_widths) + len(label_widths)
    groups: list[list[int]] = [[]]
    used = fixed
    for i, w in enumerate(widths):
        if groups[-1] and used + w > limit:
            groups.append([])
            used = fixed
        groups[-1].append(i)
        used += w + 1
    return groups


def summary_tables(result: CampaignLike, reference: str | None = None, width: int = TERMINAL_WIDTH) -> list:
    """The summary for the terminal, each table under its title: results, counts, statistics,
    class ranks.

    No borders, one space between columns; tables wider than ``width`` are folded into several
    with the same label columns, so that nothing is cut on an 80-column terminal.
    """
    from rich import box
    from rich.console import Group
    from rich.markup import escape
    from rich.table import Table
    from rich.text import Text

    runs = as_runs(result)
    st = standing(runs, reference)
    s = st.summary

    def plain(cell: str) -> str:
        return cell.strip("*")

    def stacked(h: str) -> str:  # a header on two lines: "AHPSODE" over "[paper]", "Hybrid" over "(10)"
        return h.replace("[", "\n[", 1).replace(" (", "\n(", 1) if len(h) > 8 else h

    def cell(c: str) -> str:  # rich markup: [paper] would be read as a style
        return f"[bold]{escape(plain(c))}[/bold]" if c.startswith("**") else escape(c)

    def tables(title: str, header: Sequence[str], rows: list[list[str]], labels: int) -> list[Group]:
        header = [stacked(h) if i >= labels else h for i, h in enumerate(header)]
        widths = [
            max([*(len(line) for line in h.split("\n")), *(len(plain(r[i])) for r in rows)])
            for i, h in enumerate(header)
        ]
        groups = fold_columns(widths[:labels], widths[labels:], width)
        out = []
        for n, group in enumerate(groups):
            keep = [*range(labels), *(labels + i for i in group)]
            suffix = f" ({n + 1}/{len(groups)})" if len(groups) > 1 else ""
            t = Table(
                box=box.SIMPLE_HEAD,
                padding=(0, 0),
                pad_edge=False,
                show_edge=False,
            )
            for i in keep:
                t.add_column(Text(header[i]), justify="left" if i < labels else "right", no_wrap=True)
            for row in rows:
                t.add_row(*(cell(row[i]) for i in keep))
            out.append(Group(Text(title + suffix, style="italic"), t))
        return out

    names = [display_name(a) for a in s.algorithms]
    results = [[f"{r[0]:<3} {r[1]}", *r[2:]] for r in results_rows(s)]
    printed = tables(
        f"CEC 2017 at {s.dim}-D: mean and std of the best value over {s.runs} runs (bold: lowest)",
        ["Fun", *names],
        results,
        labels=1,
    )
    for table, which in ((4, "mean"), (5, "std")):
        what = "the best mean" if which == "mean" else "the lowest std"
        for profile, labels in count_groups(s.algorithms):
            rows = count_rows(s.subset(labels), which)
            for row in rows:
                row[0] = row[0].replace(" functions", "")
            rows[-1][1] = rows[-1][1].replace(" functions", "")
            among = f", profile {profile}" if profile not in (DEFAULT_PROFILE, "peers") else ""
            printed += tables(
                f"Functions with {what} (Table {table}{among})",
                ["Type", "Functions", *(display_name(a) for a in labels)],
                rows,
                labels=2,
            )
    ref = display_name(st.reference) if st.reference else "-"
    p = st.friedman.pvalue
    printed += tables(
        f"+/=/−: Wilcoxon rank-sum of {ref} vs each, p < {ALPHA:g}; Rank: Friedman mean rank "
        f"(test p = {'n/a' if not np.isfinite(p) else f'{p:.3g}'}); "
        f"T4/T5: best-mean/lowest-std SUM, ours and the paper's",
        list(STATISTICS_HEADER),
        statistics_rows(st),
        labels=1,
    )
    printed += tables(
        "Friedman mean rank (place) per function class",
        ["Algorithm", *class_header(s.functions)],
        class_rank_rows(st),
        labels=1,
    )
    return printed
