"""Runs a campaign need not compute again: an interrupted campaign's, or another folder's.

A run's result depends only on what is computed: the algorithm and its constructor
parameters, the function, D, the population, the generations and the seed
(:func:`gcs.bench.campaign.run_one`). So a row of a ``runs.csv`` (or of an interrupted
campaign's ``runs.csv.partial``) can stand for a planned run when all of these agree. The
profile need not be the same label: SDE under ``paper`` is SDE under ``default`` (the paper
profile leaves its parameters alone, :func:`gcs.optim.profiles.profile_params`), so the runs
of a default campaign serve a paper campaign for the algorithms the profile does not change.
A reused record takes the planned profile's label and keeps its original seconds.

Histories (best-so-far per generation) come with a reused run where the folder kept them:
``convergence.npz`` of a finished campaign, ``convergence.npy.partial`` of an interrupted one
(one array per row of ``runs.csv.partial``, in the same order; an empty array stands for a
run whose history was not known). A run reused without its history leaves its function's
convergence plot without that algorithm.
"""

from __future__ import annotations

import os
import zipfile
from pathlib import Path
from typing import Sequence

import numpy as np

from gcs.bench.campaign import RunRecord, RunSpec
from gcs.bench.campaign_folder import read_runs_csv
from gcs.bench.peers import PEERS
from gcs.bench.report import DEFAULT_PROFILE, series_label
from gcs.errors import UserError
from gcs.optim.profiles import profile_params

PARTIAL_CSV = "runs.csv.partial"
"""Where a campaign appends each finished run's row as it arrives."""
PARTIAL_HISTORIES = "convergence.npy.partial"
"""Where it appends each finished run's history (``np.save``, one array per row)."""

DoneRun = tuple[RunRecord, "np.ndarray | None"]
RunKey = tuple[str, int, int]
"""``(algorithm, function, run)``: a run of one campaign."""


def same_computation(spec: RunSpec, row: dict[str, str]) -> bool:
    """Whether a ``runs.csv`` row is the planned run ``spec`` (see the module docstring)."""
    try:
        if (
            row["algorithm"] != spec.algorithm
            or int(row["function"]) != spec.function
            or int(row["dim"]) != spec.dim
            or int(row["run"]) != spec.run
            or int(row["seed"]) != spec.seed
            or int(row["pop"]) != spec.pop
            or int(row["generations"]) != spec.generations
        ):
            return False
    except (KeyError, ValueError):
        return False
    if spec.algorithm in PEERS:  # a library's optimizer: the same under every profile
        return True
    profile = row.get("profile") or DEFAULT_PROFILE
    try:
        return profile_params(spec.algorithm, profile) == profile_params(spec.algorithm, spec.profile)
    except ValueError:  # a profile this version does not know
        return False


def record_of(spec: RunSpec, row: dict[str, str]) -> RunRecord:
    """The record of planned run ``spec`` from a row that is the same computation."""
    try:
        return RunRecord(
            spec.algorithm, spec.function, spec.dim, spec.run, spec.seed, spec.pop, spec.generations,
            profile=spec.profile,
            evaluations=int(row["evaluations"]),
            best_value=float(row["best_value"]),
            error=float(row["error"]),
            seconds=float(row.get("seconds") or 0.0),
        )  # fmt: skip
    except (KeyError, ValueError) as exc:
        raise UserError(f"a runs.csv row of {spec.algorithm} F{spec.function} run {spec.run} is unreadable: {exc}") from None


def read_partial_histories(path: Path, rows: int) -> list[np.ndarray | None]:
    """The histories of ``convergence.npy.partial``, one per row (None where not kept).

    A file cut short by an interruption gives the arrays it holds whole, then None.
    """
    histories: list[np.ndarray | None] = []
    if path.is_file():
        with open(path, "rb") as fh:
            while len(histories) < rows:
                try:
                    array = np.load(fh, allow_pickle=False)
                except (EOFError, ValueError, OSError):
                    break
                histories.append(array if array.size else None)
    return histories + [None] * (rows - len(histories))


def _npz_histories(folder: Path, rows: Sequence[dict[str, str]]) -> list[np.ndarray | None]:
    """Each row's history from a finished campaign's ``convergence.npz`` (None where absent)."""
    path = folder / "convergence.npz"
    out: list[np.ndarray | None] = [None] * len(rows)
    if not path.is_file():
        return out
    runs_of: dict[tuple[str, int], list[int]] = {}
    for r in rows:
        label = series_label(r["algorithm"], r.get("profile") or DEFAULT_PROFILE)
        runs_of.setdefault((label, int(r["function"])), []).append(int(r["run"]))
    try:
        with np.load(path) as npz:
            for i, r in enumerate(rows):
                label = series_label(r["algorithm"], r.get("profile") or DEFAULT_PROFILE)
                fid = int(r["function"])
                key = f"{label}_F{fid}"
                if key not in npz.files:
                    continue
                array = npz[key]
                order = sorted(runs_of[(label, fid)])
                if array.ndim == 2 and array.shape[0] == len(order):
                    out[i] = np.asarray(array[order.index(int(r["run"]))], dtype=float)
    except (OSError, ValueError, zipfile.BadZipFile) as exc:
        raise UserError(f"cannot read {path}: {exc}") from None
    return out


def folder_runs(folder: str | os.PathLike[str]) -> list[tuple[dict[str, str], np.ndarray | None]]:
    """Every run a folder holds, finished (``runs.csv``) or not (``runs.csv.partial``), with its
    history where kept."""
    folder = Path(folder)
    found: list[tuple[dict[str, str], np.ndarray | None]] = []
    if (folder / "runs.csv").is_file():
        rows = read_runs_csv(folder / "runs.csv")
        found += zip(rows, _npz_histories(folder, rows))
    if (folder / PARTIAL_CSV).is_file():
        rows = read_runs_csv(folder / PARTIAL_CSV)
        found += zip(rows, read_partial_histories(folder / PARTIAL_HISTORIES, len(rows)))
    return found


def find_done_runs(
    specs: Sequence[RunSpec], folders: Sequence[str | os.PathLike[str]]
) -> dict[RunKey, DoneRun]:
    """The planned runs that ``folders`` already hold, by ``(algorithm, function, run)``.

    The first folder that holds a run gives it; a run with a history beats one without.
    """
    by_key = {(s.algorithm, s.function, s.run): s for s in specs}
    done: dict[RunKey, DoneRun] = {}
    for folder in folders:
        if not Path(folder).is_dir():
            raise UserError(f"--reuse {folder} is not a folder")
        for row, history in folder_runs(folder):
            try:
                key = (row["algorithm"], int(row["function"]), int(row["run"]))
            except (KeyError, ValueError):
                continue
            spec = by_key.get(key)
            if spec is None or not same_computation(spec, row):
                continue
            if history is not None and history.shape != (spec.generations + 1,):
                history = None
            if key not in done or (done[key][1] is None and history is not None):
                done[key] = (record_of(spec, row), history)
    return done


def foreign_partial_rows(specs: Sequence[RunSpec], folder: str | os.PathLike[str]) -> int:
    """How many rows of ``folder/runs.csv.partial`` are not a run of this plan.

    Resuming rewrites the partial file; rows of another campaign would be lost.
    """
    path = Path(folder) / PARTIAL_CSV
    if not path.is_file():
        return 0
    by_key = {(s.algorithm, s.function, s.run): s for s in specs}
    foreign = 0
    for row in read_runs_csv(path):
        try:
            spec = by_key.get((row["algorithm"], int(row["function"]), int(row["run"])))
        except (KeyError, ValueError):
            spec = None
        if spec is None or not same_computation(spec, row):
            foreign += 1
    return foreign


def refuse_foreign_partial(specs: Sequence[RunSpec], folder: str | os.PathLike[str], advice: str) -> None:
    """A one-line ``UserError`` (ending in ``advice``) if ``folder/runs.csv.partial`` holds runs
    this plan does not make: going on would overwrite them."""
    foreign = foreign_partial_rows(specs, folder)
    if foreign:
        raise UserError(f"{Path(folder) / PARTIAL_CSV} holds {foreign} runs {advice}")
