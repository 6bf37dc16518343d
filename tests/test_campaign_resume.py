"""Resuming an interrupted campaign and reusing another folder's runs: the same numbers as
running everything, nothing lost, nothing taken that is not the same computation."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import pytest

from gcs.bench.campaign import CampaignConfig, RunRecord, plan, run_campaign
from gcs.bench.campaign_resume import (
    PARTIAL_CSV,
    PARTIAL_HISTORIES,
    find_done_runs,
    foreign_partial_rows,
    read_partial_histories,
    same_computation,
)
from gcs.bench.report import write_outputs
from cli_main import run_main


def tiny(**overrides) -> CampaignConfig:
    params = dict(algorithms=("spso", "sde"), functions=(1, 10), dim=10, runs=3, pop=12, generations=8, seed=5)
    params.update(overrides)
    return CampaignConfig(**params)


def numbers(records: list[RunRecord]) -> list[tuple]:
    """Everything of the records but the wall time."""
    return [(r.algorithm, r.profile, r.function, r.run, r.seed, r.evaluations, r.best_value) for r in records]


def interrupted(config: CampaignConfig, folder: Path, after: int) -> None:
    """Run ``config`` into ``folder``'s partial files and stop it (Ctrl-C) after ``after`` runs."""
    seen = []

    def stop(record: RunRecord) -> None:
        seen.append(record)
        if len(seen) == after:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run_campaign(config, on_result=stop, partial_csv=folder / PARTIAL_CSV,
                     partial_histories=folder / PARTIAL_HISTORIES)  # fmt: skip


@pytest.fixture(scope="module")
def whole():
    return run_campaign(tiny())


def test_an_interrupted_campaign_resumed_gives_the_numbers_of_one_never_interrupted(tmp_path, whole):
    config = tiny()
    interrupted(config, tmp_path, after=5)
    done = find_done_runs(plan(config), [tmp_path])
    assert len(done) == 5 and all(h is not None for _, h in done.values())
    ran = []
    resumed = run_campaign(config, done=done, on_result=ran.append, partial_csv=tmp_path / PARTIAL_CSV,
                           partial_histories=tmp_path / PARTIAL_HISTORIES)  # fmt: skip
    assert len(ran) == len(plan(config)) - 5  # only the missing runs were run
    assert numbers(resumed.records) == numbers(whole.records)
    assert resumed.histories.keys() == whole.histories.keys()
    for key, history in whole.histories.items():
        np.testing.assert_array_equal(resumed.histories[key], history)
    assert not (tmp_path / PARTIAL_CSV).exists() and not (tmp_path / PARTIAL_HISTORIES).exists()


def test_a_resumed_campaign_interrupted_again_keeps_the_runs_it_took_over(tmp_path):
    config = tiny()
    interrupted(config, tmp_path, after=4)
    done = find_done_runs(plan(config), [tmp_path])
    seen = []

    def stop(record: RunRecord) -> None:
        seen.append(record)
        if len(seen) == 2:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run_campaign(config, done=done, on_result=stop, partial_csv=tmp_path / PARTIAL_CSV,
                     partial_histories=tmp_path / PARTIAL_HISTORIES)  # fmt: skip
    assert len(find_done_runs(plan(config), [tmp_path])) == 6  # 4 taken over + 2 new: none lost


def test_a_finished_campaign_grows_to_more_runs_and_keeps_its_histories(tmp_path, whole):
    small = run_campaign(tiny(runs=2))
    write_outputs(small, tmp_path / "two")
    done = find_done_runs(plan(tiny()), [tmp_path / "two"])
    assert sorted({run for _, _, run in done}) == [0, 1]
    grown = run_campaign(tiny(), done=done)
    assert numbers(grown.records) == numbers(whole.records)
    for key, history in whole.histories.items():
        np.testing.assert_array_equal(grown.histories[key], history)


def test_a_paper_campaign_takes_from_a_default_one_only_the_algorithms_the_profile_leaves_alone(tmp_path):
    default = run_campaign(tiny())
    write_outputs(default, tmp_path / "default")
    paper_config = tiny(profile="paper")
    done = find_done_runs(plan(paper_config), [tmp_path / "default"])
    assert {alg for alg, _, _ in done} == {"sde"}  # the paper profile changes SPSO (no clamp)
    reused = run_campaign(paper_config, done=done)
    fresh = run_campaign(paper_config)
    assert numbers(reused.records) == numbers(fresh.records)
    assert {r.profile for r in reused.records} == {"paper"}


@pytest.mark.parametrize("column, value", [("seed", "1"), ("generations", "9"), ("pop", "13"), ("dim", "30"), ("profile", "paper")])
def test_a_row_differing_in_what_is_computed_is_not_the_planned_run(column, value):
    spec = plan(tiny(algorithms=("spso",)))[0]
    row = {"algorithm": "spso", "function": str(spec.function), "dim": "10", "run": "0", "seed": str(spec.seed),
           "pop": "12", "generations": "8", "profile": "default"}  # fmt: skip
    assert same_computation(spec, row)
    assert not same_computation(spec, {**row, column: value})


def test_a_history_file_cut_short_gives_the_whole_arrays_then_none(tmp_path):
    path = tmp_path / PARTIAL_HISTORIES
    with open(path, "wb") as fh:
        for k in range(3):
            np.save(fh, np.arange(5.0) + k)
    data = path.read_bytes()
    path.write_bytes(data[: len(data) - 7])  # the last array is cut
    got = read_partial_histories(path, 4)
    assert [h is None for h in got] == [False, False, True, True]
    np.testing.assert_array_equal(got[1], np.arange(5.0) + 1)


def test_runs_reused_without_history_leave_their_convergence_out(tmp_path):
    config = tiny(algorithms=("spso",), functions=(1,), runs=2)
    first = run_campaign(config)
    folder = tmp_path / "csv-only"
    write_outputs(first, folder)
    (folder / "convergence.npz").unlink()
    done = find_done_runs(plan(config), [folder])
    result = run_campaign(config, done=done)
    assert len(done) == 2 and result.histories == {}
    written = {p.name for p in write_outputs(result, tmp_path / "out")}
    assert "boxplot_F1.png" in written and "convergence_F1.png" not in written


def test_foreign_rows_of_a_partial_file_are_counted(tmp_path):
    interrupted(tiny(seed=6), tmp_path, after=3)
    assert foreign_partial_rows(plan(tiny()), tmp_path) == 3
    assert foreign_partial_rows(plan(tiny(seed=6)), tmp_path) == 0




TINY_ARGS = ("bench", "cec2017", "--algorithms", "spso,sde", "--functions", "1,10", "--dim", "10", "--runs", "3",
             "--pop", "12", "--generations", "8", "--seed", "5", "--workers", "1")  # fmt: skip


def test_cli_refuses_to_overwrite_an_unfinished_campaign_without_resume(monkeypatch, capsys, tmp_path):
    interrupted(tiny(), tmp_path, after=4)
    before = (tmp_path / PARTIAL_CSV).read_bytes()
    code, out, err = run_main(monkeypatch, capsys, *TINY_ARGS, "--out", str(tmp_path))
    assert code == 2 and "--resume" in err and len(err.strip().splitlines()) == 1
    assert (tmp_path / PARTIAL_CSV).read_bytes() == before  # nothing lost


def test_cli_resume_with_other_options_is_one_error_and_loses_nothing(monkeypatch, capsys, tmp_path):
    interrupted(tiny(), tmp_path, after=4)
    before = (tmp_path / PARTIAL_CSV).read_bytes()
    args = [a if a != "5" else "6" for a in TINY_ARGS]  # --seed 6
    code, out, err = run_main(monkeypatch, capsys, *args, "--out", str(tmp_path), "--resume")
    assert code == 2 and "does not plan" in err and len(err.strip().splitlines()) == 1
    assert (tmp_path / PARTIAL_CSV).read_bytes() == before


def test_cli_resume_runs_only_the_rest_and_writes_the_whole_campaign(monkeypatch, capsys, tmp_path, whole):
    interrupted(tiny(), tmp_path, after=4)
    code, out, err = run_main(monkeypatch, capsys, *TINY_ARGS, "--out", str(tmp_path), "--resume")
    assert code == 0, err
    assert "4 of 12 runs taken" in " ".join(err.split())
    assert "for the 8 runs made here; 4 runs were taken from earlier campaigns" in (tmp_path / "summary.md").read_text()
    with open(tmp_path / "runs.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    got = sorted((r["algorithm"], int(r["function"]), int(r["run"]), float(r["best_value"])) for r in rows)
    want = sorted((r.algorithm, r.function, r.run, r.best_value) for r in whole.records)
    assert got == want
    assert not (tmp_path / PARTIAL_CSV).exists()


def test_cli_reuse_of_a_missing_folder_is_one_error(monkeypatch, capsys, tmp_path):
    code, out, err = run_main(monkeypatch, capsys, *TINY_ARGS, "--out", str(tmp_path / "o"), "--reuse", str(tmp_path / "nope"))
    assert code == 2 and "nope" in err and len(err.strip().splitlines()) == 1
