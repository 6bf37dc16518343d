"""The ablation of the paper's readings (gcs.bench.ablation)."""

from __future__ import annotations

import numpy as np
import pytest

from gcs.bench.ablation import (
    ablation_markdown,
    read_baseline,
    run_ablation,
    validate_readings,
)
from gcs.bench.campaign import CampaignConfig, run_campaign
from gcs.bench.campaign_folder import read_runs_csv
from gcs.bench.report import write_runs_csv
from gcs.errors import UserError


@pytest.fixture()
def baseline_folder(tmp_path):
    config = CampaignConfig(
        algorithms=("spso", "ide", "ahpsode"), functions=(1, 3), dim=10, runs=2, pop=10,
        generations=6, seed=4,
    )  # fmt: skip
    result = run_campaign(config)
    folder = tmp_path / "base"
    folder.mkdir()
    write_runs_csv(result.records, folder / "runs.csv")
    return folder


def test_a_reading_reruns_only_its_algorithms_with_the_same_seeds(baseline_folder, tmp_path):
    base = read_baseline(baseline_folder, seed=4)
    rows, seconds = run_ablation(base, tmp_path / "out", readings=["ide-constant-F"], runs=2, seed=4)
    variant = read_runs_csv(tmp_path / "out" / "ide-constant-F" / "runs.csv")
    assert {r["algorithm"] for r in variant} == {"ide"}
    assert {r["profile"] for r in variant} == {"default+ide-constant-F"}
    base_rows = {(r["function"], r["run"]): r for r in read_runs_csv(baseline_folder / "runs.csv")
                 if r["algorithm"] == "ide"}  # fmt: skip
    assert all(base_rows[(r["function"], r["run"])]["seed"] == r["seed"] for r in variant)
    # the effect is computed from exactly these runs
    (row,) = rows
    old = {f: np.mean([float(r["error"]) for r in base_rows.values() if int(r["function"]) == f]) for f in (1, 3)}
    new = {f: np.mean([float(r["error"]) for r in variant if int(r["function"]) == f]) for f in (1, 3)}
    assert row.better == sum(new[f] < old[f] for f in (1, 3))
    assert row.worse == sum(new[f] > old[f] for f in (1, 3))
    assert row.median_ratio == pytest.approx(np.median([new[f] / old[f] for f in (1, 3)]))
    assert int(row.counts.sum()) >= 2  # every function has at least one best mean
    assert set(seconds) == {"ide-constant-F"}


def test_an_interrupted_ablation_resumes_without_rerunning(baseline_folder, tmp_path):
    base = read_baseline(baseline_folder, seed=4)
    first, _ = run_ablation(base, tmp_path / "out", readings=["regroup-top50"], runs=2, seed=4)
    again, seconds = run_ablation(base, tmp_path / "out", readings=["regroup-top50"], runs=2, seed=4)
    assert seconds == {}
    assert [(r.algorithm, r.better, r.worse, r.median_ratio) for r in again] == [
        (r.algorithm, r.better, r.worse, r.median_ratio) for r in first
    ]
    assert all(np.array_equal(a.counts, b.counts) for a, b in zip(again, first))
    text = ablation_markdown(base, again, 2, seconds)
    assert "+regroup-top50" in text and "AHPSODE" in text


def test_a_reading_interrupted_halfway_keeps_its_runs_and_runs_only_the_rest(baseline_folder, tmp_path):
    base = read_baseline(baseline_folder, seed=4)
    whole, _ = run_ablation(base, tmp_path / "whole", readings=["ide-constant-F"], runs=2, seed=4)
    seen = []

    def stop(record) -> None:
        seen.append(record)
        if len(seen) == 3:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run_ablation(base, tmp_path / "out", readings=["ide-constant-F"], runs=2, seed=4, on_result=stop)
    assert len(read_runs_csv(tmp_path / "out" / "ide-constant-F" / "runs.csv.partial")) == 3
    started, ran = [], []
    again, _ = run_ablation(base, tmp_path / "out", readings=["ide-constant-F"], runs=2, seed=4,
                            on_start=lambda name, n: started.append(n), on_result=ran.append)  # fmt: skip
    assert started == [1] and len(ran) == 1  # 2 functions x 2 runs, 3 kept
    assert [(r.better, r.worse, r.median_ratio) for r in again] == [(r.better, r.worse, r.median_ratio) for r in whole]


def test_baseline_seed_and_reading_names_are_checked(baseline_folder):
    with pytest.raises(UserError, match="not seeded from --seed 0"):
        read_baseline(baseline_folder, seed=0)
    with pytest.raises(UserError, match="unknown reading 'nope'"):
        validate_readings("ide-constant-F,nope")
    assert "bounds-random" in validate_readings("all")


def test_the_paper_row_reruns_only_what_the_paper_profile_changes(baseline_folder, tmp_path):
    base = read_baseline(baseline_folder, seed=4)
    rows, _ = run_ablation(base, tmp_path / "out", readings=["paper"], runs=2, seed=4)
    variant = read_runs_csv(tmp_path / "out" / "paper" / "runs.csv")
    assert {r["profile"] for r in variant} == {"paper"}
    assert {r["algorithm"] for r in variant} == {"spso", "ide", "ahpsode"}
    assert {r.algorithm for r in rows} == {"spso", "ide", "ahpsode"}


def test_a_row_takes_the_runs_another_reading_already_made(baseline_folder, tmp_path):
    base = read_baseline(baseline_folder, seed=4)
    run_ablation(base, tmp_path / "out", readings=["ide-constant-F"], runs=2, seed=4)
    made = []
    run_ablation(base, tmp_path / "out", readings=["paper"], runs=2, seed=4, on_result=made.append)
    # the paper profile's IDE is ide-constant-F's IDE, bit for bit: only SPSO and AHPSODE run
    assert {r.algorithm for r in made} == {"spso", "ahpsode"} and len(made) == 8
    ide = lambda reading: sorted(  # noqa: E731
        (r["function"], r["run"], r["error"]) for r in read_runs_csv(tmp_path / "out" / reading / "runs.csv")
        if r["algorithm"] == "ide"
    )
    assert ide("paper") == ide("ide-constant-F")


def test_literal_baselines_gives_the_paper_profile_to_all_but_ahpsode(baseline_folder, tmp_path):
    base = read_baseline(baseline_folder, seed=4)
    paper_rows, _ = run_ablation(base, tmp_path / "out", readings=["paper"], runs=2, seed=4)
    made = []
    rows, seconds = run_ablation(base, tmp_path / "out", readings=["literal-baselines"], runs=2, seed=4,
                           on_result=made.append)  # fmt: skip
    assert made == [] and seconds == {}  # every run is the paper row's: none made, no time
    assert {r.algorithm for r in rows} == {"spso", "ide"}
    # the counts: SPSO and IDE as in the paper row, AHPSODE as in the baseline
    errors = {}
    for folder, algs in ((baseline_folder, {"ahpsode"}), (tmp_path / "out" / "paper", {"spso", "ide"})):
        for r in read_runs_csv(folder / "runs.csv"):
            if r["algorithm"] in algs:
                errors.setdefault(r["algorithm"], {}).setdefault(int(r["function"]), []).append(float(r["error"]))
    means = np.array([[np.mean(errors[a][f]) for a in base.algorithms] for f in base.functions])
    expected = [int((means[i] == means[i].min())[j]) for j in range(3) for i in range(2)]
    got = rows[0].counts
    assert list(got) == [sum(expected[j * 2:(j + 1) * 2]) for j in range(3)]
    text = ablation_markdown(base, rows, 2, {})
    assert "paper profile but AHPSODE" in text
