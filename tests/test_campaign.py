"""CEC 2017 campaigns: runs.csv, summary.md (Tables 14/15, 4/5), plots, seeds, executors, CLI."""

from __future__ import annotations

import csv
import re
import statistics
import sys
from pathlib import Path

import numpy as np
import pytest

from gcs.bench import campaign as campaign_module
from gcs.bench.campaign import (
    RUN_COLUMNS,
    CampaignConfig,
    CampaignResult,
    RunRecord,
    parse_algorithms,
    parse_functions,
    run_campaign,
    run_seed,
)
from gcs.bench.report import display_name, summarize, summary_markdown, write_outputs
from gcs.errors import UserError
from cli_main import run_main

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
ALGS = ("spso", "ahpsode")


def tiny(**overrides) -> CampaignConfig:
    params = dict(
        algorithms=ALGS, functions=(1, 10), dim=10, runs=2, pop=12, generations=10, seed=7
    )
    params.update(overrides)
    return CampaignConfig(**params)


def numbers(records: list[RunRecord]) -> list[tuple]:
    """Everything of the records but the wall time."""
    return [
        (r.algorithm, r.function, r.dim, r.run, r.seed, r.evaluations, r.best_value, r.error)
        for r in records
    ]


def best_values(rows: list[dict[str, str]], algorithm: str, fid: int) -> list[float]:
    return [
        float(r["best_value"])
        for r in rows
        if r["algorithm"] == algorithm and int(r["function"]) == fid
    ]


def read_csv(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as fh:
        reader = csv.DictReader(fh)
        assert tuple(reader.fieldnames or ()) == RUN_COLUMNS
        return list(reader)


def markdown_section(text: str, heading: str) -> list[list[str]]:
    """Cells of the first table after a ``## heading`` line (header and alignment rows dropped)."""
    lines = text.splitlines()
    start = next(i for i, line in enumerate(lines) if line.startswith("## ") and heading in line)
    rows = []
    for line in lines[start + 1 :]:
        if line.startswith("## "):
            break
        if line.startswith("|"):
            rows.append([c.strip() for c in line.strip().strip("|").split("|")])
    return rows[2:]


def bold(cell: str) -> bool:
    return cell.startswith("**") and cell.endswith("**")


def value(cell: str) -> float:
    return float(cell.strip("*"))


@pytest.fixture(scope="module")
def tiny_campaign(tmp_path_factory) -> tuple[CampaignResult, Path]:
    out = tmp_path_factory.mktemp("tiny")
    result = run_campaign(tiny(), workers=1)
    write_outputs(result, out)
    return result, out


# ----------------------------------------------------------------------------- files it writes
def test_runs_csv_has_one_row_per_run_with_consistent_values(tiny_campaign):
    result, out = tiny_campaign
    rows = read_csv(out / "runs.csv")
    assert [(r["algorithm"], int(r["function"]), int(r["run"])) for r in rows] == [
        (a, k, r) for a in ("spso", "ahpsode") for k in (1, 10) for r in range(2)
    ]
    histories = np.load(out / "convergence.npz")
    for row in rows:
        alg, fid, run = row["algorithm"], int(row["function"]), int(row["run"])
        best = float(row["best_value"])
        assert int(row["dim"]) == 10 and int(row["pop"]) == 12 and int(row["generations"]) == 10
        assert int(row["seed"]) == run_seed(7, alg, fid, 10, run)
        assert float(row["error"]) == pytest.approx(best - 100 * fid, abs=1e-9)
        assert best >= 100 * fid  # the optimum value is the bias
        assert 12 < int(row["evaluations"]) <= 12 * 11
        assert float(row["seconds"]) > 0
        history = histories[f"{alg}_F{fid}"][run]
        assert history.shape == (11,)
        assert np.all(np.diff(history) <= 0)  # best-so-far never gets worse
        assert history[-1] == best
    assert not (out / "runs.csv.partial").exists()


def test_summary_has_table14_layout_with_the_csv_statistics_and_the_minimum_in_bold(tiny_campaign):
    _, out = tiny_campaign
    rows = read_csv(out / "runs.csv")
    text = (out / "summary.md").read_text()
    algorithms = ["spso", "ahpsode"]
    header = next(line for line in text.splitlines() if line.startswith("| Fun"))
    assert [c.strip() for c in header.strip("|").split("|")] == ["Fun", "", "SPSO", "AHPSODE"]
    table = markdown_section(text, "Tables 14 and 15")
    assert [r[:2] for r in table] == [["F1", "Mean"], ["", "Std"], ["F10", "Mean"], ["", "Std"]]
    for i, fid in enumerate((1, 10)):
        per_alg = [best_values(rows, a, fid) for a in algorithms]
        means = [statistics.mean(v) for v in per_alg]
        stds = [statistics.stdev(v) for v in per_alg]  # ddof = 1
        mean_row, std_row = table[2 * i][2:], table[2 * i + 1][2:]
        assert all(re.fullmatch(r"\**\d\.\d\dE[+-]\d\d\**", c) for c in mean_row + std_row)
        assert [value(c) for c in mean_row] == pytest.approx(means, rel=5e-3)
        assert [value(c) for c in std_row] == pytest.approx(stds, rel=5e-3)
        assert [bold(c) for c in mean_row] == [m == min(means) for m in means]
        assert [bold(c) for c in std_row] == [s == min(stds) for s in stds]


def test_summary_counts_match_the_csv(tiny_campaign):
    _, out = tiny_campaign
    rows = read_csv(out / "runs.csv")
    text = (out / "summary.md").read_text()
    best_alg = {}
    for fid in (1, 10):
        means = {a: statistics.mean(best_values(rows, a, fid)) for a in ALGS}
        best_alg[fid] = min(means, key=means.get)
    table = markdown_section(text, "best mean (Table 4)")
    labels = [r[0] for r in table]
    assert labels == [
        "Unimodal functions",
        "Multimodal functions",
        "Hybrid functions",
        "Composition functions",
        "SUM",
    ]
    for row, fid in ((table[0], 1), (table[1], 10)):
        assert [c == "1" for c in row[2:]] == [a == best_alg[fid] for a in ("spso", "ahpsode")]
    assert table[2][2:] == ["", ""] and table[3][2:] == ["", ""]
    assert [int(c) for c in table[4][2:]] == [list(best_alg.values()).count(a) for a in ALGS]


def synthetic(means: dict[str, dict[int, tuple[float, float]]]) -> CampaignResult:
    """A campaign whose two runs per cell are mean ± d (so std = d·√2)."""
    algorithms = tuple(means)
    functions = tuple(sorted(next(iter(means.values()))))
    config = CampaignConfig(
        algorithms=algorithms, functions=functions, runs=2, pop=10, generations=1
    )
    records = [
        RunRecord(a, k, 10, r, 0, 10, 1, 20, v, v - 100 * k, 0.0)
        for a in algorithms
        for k, (m, d) in means[a].items()
        for r, v in enumerate((m - d, m + d))
    ]
    histories = {(a, k): np.zeros((2, 2)) for a in algorithms for k in functions}
    return CampaignResult(config, records, histories, 0.0)


def test_best_of_counts_by_hand_including_ties():
    result = synthetic({
        # F1, F3 unimodal; F4 multimodal; F11 hybrid; F21, F22 composition: (mean, half-spread)
        "spso":    {1: (900.0, 5.0), 3: (700.0, 1.0), 4: (600.0, 2.0),
                    11: (1500.0, 3.0), 21: (2500.0, 9.0), 22: (2300.0, 1.0)},
        "sde":     {1: (800.0, 4.0), 3: (700.0, 2.0), 4: (650.0, 2.0),
                    11: (1400.0, 8.0), 21: (2600.0, 1.0), 22: (2400.0, 3.0)},
        "ahpsode": {1: (850.0, 1.0), 3: (750.0, 3.0), 4: (640.0, 7.0),
                    11: (1450.0, 2.0), 21: (2400.0, 5.0), 22: (2350.0, 2.0)},
    })  # fmt: skip
    s = summarize(result)
    # best means: F1 sde; F3 tie spso+sde; F4 spso; F11 sde; F21 ahpsode; F22 spso
    expected_mean = {"Unimodal functions": [1, 2, 0], "Multimodal functions": [1, 0, 0],
                     "Hybrid functions": [0, 1, 0], "Composition functions": [1, 0, 1]}  # fmt: skip
    # lowest stds: F1 ahpsode; F3 spso; F4 tie spso+sde; F11 ahpsode; F21 sde; F22 spso
    expected_std = {"Unimodal functions": [1, 0, 1], "Multimodal functions": [1, 1, 0],
                    "Hybrid functions": [0, 0, 1], "Composition functions": [1, 1, 0]}  # fmt: skip
    for which, expected in (("mean", expected_mean), ("std", expected_std)):
        assert {name: list(c) for name, _, c in s.counts(which)} == expected
    text = summary_markdown(result)
    table4 = markdown_section(text, "best mean (Table 4)")
    assert table4[0] == ["Unimodal functions", "F1, F3", "1", "2", ""]
    assert table4[-1] == ["SUM", "6 functions", "3", "3", "1"]  # ties count for both: 7 > 6
    table5 = markdown_section(text, "lowest standard deviation (Table 5)")
    assert table5[-1] == ["SUM", "6 functions", "3", "2", "2"]
    f3_mean = markdown_section(text, "Tables 14 and 15")[2]
    assert f3_mean == ["F3", "Mean", "**7.00E+02**", "**7.00E+02**", "7.50E+02"]


def test_plots_are_png_files(tiny_campaign):
    import matplotlib.image

    _, out = tiny_campaign
    for fid in (1, 10):
        for name in (f"boxplot_F{fid}.png", f"convergence_F{fid}.png"):
            path = out / name
            assert path.read_bytes()[:8] == PNG_MAGIC
            image = matplotlib.image.imread(path)
            assert image.ndim == 3 and image.shape[0] > 100 and image.shape[1] > 100


def test_interrupted_campaign_leaves_only_a_partial_csv(tmp_path):
    seen = []

    def stop_after_three(record: RunRecord) -> None:
        seen.append(record)
        if len(seen) == 3:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run_campaign(
            tiny(), workers=1, on_result=stop_after_three, partial_csv=tmp_path / "runs.csv.partial"
        )
    rows = read_csv(tmp_path / "runs.csv.partial")
    assert [(r["algorithm"], int(r["function"]), int(r["run"])) for r in rows] == [
        (s.algorithm, s.function, s.run) for s in seen
    ]
    assert not (tmp_path / "runs.csv").exists()


# ----------------------------------------------------------------------------------- seeding
def test_same_seed_same_numbers_with_one_or_two_processes(tiny_campaign):
    result, _ = tiny_campaign
    again = run_campaign(tiny(), workers=2)
    assert numbers(again.records) == numbers(result.records)
    for key, history in result.histories.items():
        np.testing.assert_array_equal(again.histories[key], history)
    other_seed = run_campaign(tiny(seed=8, algorithms=("spso",), functions=(1,)), workers=1)
    assert [r.best_value for r in other_seed.records] != [r.best_value for r in result.records[:2]]


def test_a_run_does_not_depend_on_the_other_runs_of_the_campaign(tiny_campaign):
    result, _ = tiny_campaign
    alone = run_campaign(tiny(algorithms=("ahpsode",), functions=(10,)), workers=1)
    same_runs = [n for n in numbers(result.records) if n[0] == "ahpsode" and n[1] == 10]
    assert numbers(alone.records) == same_runs
    seeds = {run_seed(7, a, k, 10, r) for a in ALGS for k in (1, 10) for r in range(2)}
    assert len(seeds) == 8


def test_dask_cluster_gives_the_same_numbers(tiny_campaign):
    from distributed import LocalCluster

    result, _ = tiny_campaign
    with LocalCluster(
        n_workers=1,
        threads_per_worker=1,
        processes=False,
        protocol="tcp",
        host="127.0.0.1",
        dashboard_address=None,
        # the scheduler's HTTP server starts even without a dashboard: any free loopback port
        scheduler_kwargs={"dashboard_address": "127.0.0.1:0"},
    ) as cluster:
        assert cluster.scheduler_address.startswith("tcp://127.0.0.1:")
        on_dask = run_campaign(tiny(), scheduler=cluster.scheduler_address)
    assert numbers(on_dask.records) == numbers(result.records)


def test_unreachable_scheduler_is_a_user_error(monkeypatch):
    monkeypatch.setattr(campaign_module, "DASK_CONNECT_TIMEOUT", "1s")
    with pytest.raises(UserError, match="cannot reach the Dask scheduler at 'tcp://127.0.0.1:9'"):
        run_campaign(tiny(), scheduler="tcp://127.0.0.1:9")


@pytest.mark.parametrize("address", ["foo", "tcp://127.0.0.1", "tcp://127.0.0.1:port"])
def test_a_malformed_scheduler_address_is_one_error_before_any_client(address, capsys):
    """No Client is built on it (one would hang 20 s at exit and print a traceback)."""
    with pytest.raises(UserError, match="is not a Dask address like tcp://127.0.0.1:8786"):
        run_campaign(tiny(), scheduler=address)


# ------------------------------------------------------------------------------ option parsing
def test_function_and_algorithm_lists():
    assert parse_functions("1,3-5, 30") == (1, 3, 4, 5, 30)
    assert parse_functions("1-4") == (1, 3, 4)  # ranges skip the excluded F2
    assert parse_functions("all") == (1, *range(3, 31))
    assert parse_algorithms("AHPSODE,spso,ahpsode") == ("ahpsode", "spso")
    everything = parse_algorithms("all")
    assert set(everything) == set(campaign_module.ALGORITHMS)
    paper = [a for a in campaign_module.PAPER_ORDER if a in everything]
    assert list(everything[: len(paper)]) == paper
    assert display_name("pio") == "PIO" and display_name("ahpsode") == "AHPSODE"
    for bad, message in (("2", "F2"), ("31", "F31"), ("5-3", "empty range"), ("x", "'x'")):
        with pytest.raises(UserError, match=message):
            parse_functions(bad)
    for bad in ({"runs": 0}, {"pop": 3}, {"generations": 0}, {"dim": 7}, {"seed": -1}):
        with pytest.raises(UserError):
            tiny(**bad)


# ----------------------------------------------------------------------------------------- CLI


@pytest.mark.parametrize(
    "args, named",
    [
        (["--algorithms", "spso,nosuchopt"], "nosuchopt"),
        (["--functions", "1,2"], "F2"),
        (["--dim", "7"], "--dim 7"),
        (["--runs", "0"], "--runs"),
        (["--workers", "0"], "--workers"),
        (["--data-dir", "/nonexistent/cec2017-data"], "/nonexistent/cec2017-data"),
    ],
)
def test_cli_bad_option_is_one_error_line_and_exit_2(monkeypatch, capsys, tmp_path, args, named):
    out_dir = str(tmp_path / "o")
    code, out, err = run_main(monkeypatch, capsys, "bench", "cec2017", "--out", out_dir, *args)
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and named in lines[0]
    assert "Traceback" not in out + err


def test_cli_runs_a_tiny_campaign(monkeypatch, capsys, tmp_path):
    from gcs.cli import app
    from typer.testing import CliRunner

    out = tmp_path / "cli"
    result = CliRunner().invoke(
        app,
        ["bench", "cec2017", "--algorithms", "spso", "--functions", "1", "--runs", "2",
         "--pop", "8", "--generations", "3", "--workers", "1", "--out", str(out)],
    )  # fmt: skip
    assert result.exit_code == 0, result.output
    assert "SPSO" in result.output and "Table 4" in result.output
    assert len(read_csv(out / "runs.csv")) == 2
    for name in ("summary.md", "convergence.npz", "boxplot_F1.png", "convergence_F1.png"):
        assert (out / name).is_file()


def test_cli_help(monkeypatch, capsys):
    for command in ("cec2017", "speed"):
        code, out, _ = run_main(monkeypatch, capsys, "bench", command, "--help")
        assert code == 0 and "Usage" in out
    _, out, _ = run_main(monkeypatch, capsys, "bench", "cec2017", "--help")
    assert "3000" in out and "--scheduler" in out


# ------------------------------------------------------------------------------ speed benchmark
def test_speed_comparison_gives_ahpsode_and_every_peer_the_same_population_and_generations():
    from gcs.bench.cec2017 import cec2017
    from gcs.bench.peers import PEERS
    from gcs.bench.speed import SpeedConfig, compare, run_speed, speed_tables

    f = cec2017(1, 10)
    c = compare(f, generations=3, repeats=1, seed=0, peers=tuple(PEERS))
    assert set(c.peers) == set(PEERS)
    for peer in c.peers.values():
        assert peer.evaluations == 100 * 4  # initial population + 3 generations of 100
        assert peer.best >= 100
    assert c.ahpsode.evaluations == 100 * 4 - 30  # its regroup generation evaluates the inferior 70 %
    assert c.ahpsode.best >= 100
    with pytest.raises(UserError, match="unknown peer 'nosuch'"):
        SpeedConfig(peers=("nosuch",))
    report = run_speed(SpeedConfig(functions=(1,), dim=10, generations=2, repeats=1, peers=("scipy-de",)))
    from rich.console import Console

    console = Console(width=80, record=True, color_system=None)
    for table in speed_tables(report):
        console.print(table)
    text = console.export_text()
    assert "SCIPY-DE" in text and "…" not in text
    assert max(len(line) for line in text.splitlines()) <= 80


def test_the_papers_tables_14_and_15_are_transcribed_whole():
    from gcs.bench.report import paper_values

    for dim in (30, 50):
        values = paper_values(dim)
        assert len(values) == 29 * 2 * 8
        assert {k[0] for k in values} == {1, *range(3, 31)}
    t14, t15 = paper_values(30), paper_values(50)
    assert t14[(1, "mean", "ahpsode")] == 1.59e8 and t14[(30, "std", "ide")] == 2.09e4
    assert t15[(10, "mean", "ahpsode")] == 8.26e3 and t15[(13, "std", "ade")] == 2.21e8
    assert paper_values(10) == {}


def test_summary_sets_our_means_against_the_papers_as_ratios():
    import numpy as np

    from gcs.bench.report import Summary, paper_rows

    s = Summary(("ahpsode", "spso"), (1, 4), 30, 2, np.array([[3.18e8, 4.1e8], [558.0, 1250.0]]), np.ones((2, 2)))
    rows = paper_rows(s)
    assert rows[0][:2] == ["F1", "Paper mean"] and rows[0][2] == "1.59E+08"
    assert rows[1][2:] == ["2", "1"] and rows[3][2:] == ["1", "2"]
    # the last two rows: per algorithm the median ratio and on how many functions ours is lower
    s = Summary(("ahpsode", "spso"), (1, 4), 30, 2, np.array([[0.5 * 1.59e8, 3 * 4.1e8], [0.25 * 558.0, 1250.0]]), np.ones((2, 2)))
    rows = paper_rows(s)
    assert rows[-2] == ["All", "Median ours / paper", "0.375", "2.5"]
    assert rows[-1] == ["", "Functions below 1", "2/2", "0/2"]


def test_pool_workers_exit_when_the_campaign_is_killed(tmp_path):
    """A campaign killed with SIGKILL leaves no worker computing for nobody."""
    import os
    import signal
    import subprocess
    import sys
    import time

    script = (
        "from gcs.bench.campaign import CampaignConfig, run_campaign\n"
        "import os, sys\n"
        "cfg = CampaignConfig(algorithms=('spso',), functions=(1,), dim=10, runs=4, pop=20,"
        " generations=10**6)\n"
        "run_campaign(cfg, workers=2, on_result=print)\n"
    )
    parent = subprocess.Popen([sys.executable, "-c", script])
    children: list[int] = []
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and len(children) < 2:
            out = subprocess.run(["pgrep", "-P", str(parent.pid)], capture_output=True, text=True)
            children = [int(p) for p in out.stdout.split()]
            # the resource tracker is a child too; the workers are the ones running spawn_main
            children = [
                p for p in children
                if "spawn_main" in open(f"/proc/{p}/cmdline", "rb").read().decode(errors="replace")
            ]  # fmt: skip
            time.sleep(0.2)
        assert len(children) == 2, "the pool's two workers did not start"
        parent.send_signal(signal.SIGKILL)
        parent.wait(10)
        deadline = time.monotonic() + 20
        alive = children
        while alive and time.monotonic() < deadline:
            time.sleep(0.2)
            alive = [p for p in alive if os.path.exists(f"/proc/{p}") and
                     open(f"/proc/{p}/stat").read().split()[2] != "Z"]  # fmt: skip
        assert alive == [], f"workers {alive} outlived their campaign"
    finally:
        if parent.poll() is None:
            parent.kill()
            parent.wait(10)
        for p in children:
            try:
                os.kill(p, signal.SIGKILL)
            except ProcessLookupError:
                pass
