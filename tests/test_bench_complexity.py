"""``formation bench complexity``: the CEC 2017 running-time complexity (the paper's Table 6).

What is checked: the T0 loop computes what the report's loop computes (values of the C loop,
and its closed form before underflow); every T2 run spends the budget, counted by a wrapper;
the table has one row per (algorithm, D) with the paper's figure beside ours, in 80 columns;
bad options are one error line. Nothing here asserts a time.
"""

from __future__ import annotations

from fractions import Fraction

import numpy as np
import pytest
from rich.console import Console

from gcs.bench.cec2017 import cec2017
from gcs.bench.complexity import (
    DEFAULT_ALGORITHMS,
    ComplexityConfig,
    CountingObjective,
    complexity_notes,
    complexity_tables,
    paper_table6,
    run_complexity,
    t0_loop,
    time_run,
)
from gcs.errors import UserError
from cli_main import run_main

# x after n rounds of the report's loop, printed with %.17g by the loop compiled from C
# (gcc, glibc libm): ``x=x+x; x=x/2; x=x*x; x=sqrt(x); x=log(x); x=exp(x); x=x/(x+2)``.
C_LOOP = {
    1: 0.21568627450980396,
    2: 0.097345132743362844,
    10: 0.00034664229666278004,
    100: 2.7991838572356278e-31,
    500: 1.0840096773699493e-151,
    536: 1.5717277847026202e-162,
    537: 0.0,  # x*x underflows; then log(0) = -inf, exp(-inf) = 0: x stays 0
    2000: 0.0,
}


@pytest.mark.parametrize("n", sorted(C_LOOP))
def test_t0_loop_matches_the_report_loop_in_c(n):
    assert t0_loop(n) == C_LOOP[n]


def test_t0_loop_follows_its_closed_form_until_it_underflows():
    # Each round is x -> x/(x+2) in exact arithmetic: x_n = 11 / (31·2^n - 11) from x_0 = 11/20.
    for n in range(1, 537):
        exact = float(Fraction(11, 31 * 2**n - 11))
        assert t0_loop(n) == pytest.approx(exact, rel=1e-9), n


def test_t0_loop_runs_the_full_million_rounds_like_c():
    assert t0_loop() == 0.0  # math.log(0) would raise; the loop takes it as -inf, as C does


# --------------------------------------------------------------------------------- budget
@pytest.mark.parametrize("algorithm", DEFAULT_ALGORITHMS)
def test_runs_spend_the_budget_and_the_wrapper_counts_every_evaluation(algorithm):
    function = cec2017(18, 10)
    counted = CountingObjective(function)
    bounds = np.column_stack(function.bounds)
    seconds, evaluations = time_run(algorithm, counted, bounds, 3000, 100, seed=1)
    assert seconds > 0 and evaluations == counted.count
    if algorithm == "ahpsode":
        # Its regrouping generation evaluates only the 70 % it re-initialises; the optimizer
        # stops before a generation that would exceed the budget.
        assert evaluations == 3000 - 30
    else:
        assert evaluations == 3000


def test_counting_objective_counts_rows_and_single_points():
    counted = CountingObjective(lambda X: np.sum(X**2, axis=-1))
    counted(np.zeros((7, 3)))
    counted(np.zeros(3))
    assert counted.count == 8


# ---------------------------------------------------------------------------------- table
@pytest.fixture(scope="module")
def small_report():
    config = ComplexityConfig(dims=(10, 30, 100), repeats=2, evaluations=500, t0_iterations=2000)
    steps = []
    report = run_complexity(config, on_step=lambda done, what: steps.append((done, what)))
    return config, report, steps


def test_report_has_a_row_per_algorithm_and_dimension_with_every_run(small_report):
    config, report, steps = small_report
    assert [(r.algorithm, r.dim) for r in report.rows] == [
        (a, d) for d in config.dims for a in config.algorithms
    ]
    for row in report.rows:
        assert len(row.seconds) == config.repeats == len(row.evaluations)
        assert row.t1 == report.t1[row.dim] and row.t0 == report.t0
        assert row.complexity == pytest.approx((np.mean(row.seconds) - row.t1) / report.t0)
    assert set(report.t1_single) == set(config.dims)
    assert len(report.t0_samples) == config.repeats * len(config.dims)
    assert report.t0 == pytest.approx(np.mean(report.t0_samples))
    for dim in config.dims:
        assert len(report.t1_samples[dim]) == config.repeats
        assert report.t1[dim] == pytest.approx(np.mean(report.t1_samples[dim]))
    assert report.blas_threads == 1
    assert [done for done, _ in steps] == list(range(config.steps + 1))


def test_table_sets_the_papers_figure_beside_ours_in_80_columns(small_report):
    config, report, _ = small_report
    paper = paper_table6()
    console = Console(width=80, record=True)
    for table in complexity_tables(report):
        console.print(table)
    text = console.export_text()
    assert "…" not in text and max(len(line) for line in text.splitlines()) <= 80
    ours = {(r.algorithm, r.dim): r for r in report.rows}
    names = {a.upper(): a for a in config.algorithms}
    seen, algorithm = [], None
    for line in text.split("Table 6")[1].split("T1 per D")[0].splitlines():
        cells = line.split()
        if not cells or not (cells[0] in names or (algorithm and cells[0].isdigit())):
            continue
        if cells[0] in names:
            algorithm, cells = names[cells[0]], cells[1:]
        dim = int(cells[0])
        row, ref = ours[(algorithm, dim)], paper.get((algorithm, dim))
        assert cells[3] == f"{row.complexity:.2f}"
        if ref is None:  # D = 100: the paper has no figure
            assert cells[4:] == ["—"] * 4
        else:
            assert cells[4:7] == [f"{ref.t1:g}", f"{ref.t2:g}", f"{ref.complexity:.2f}"]
            assert cells[7] == f"{row.complexity / ref.complexity:.2f}"
        seen.append((algorithm, dim))
    assert sorted(seen) == sorted(ours)


def test_paper_table_6_transcription_is_consistent():
    paper = paper_table6()
    assert sorted(paper) == sorted((a, d) for a in DEFAULT_ALGORITHMS for d in (10, 30, 50))
    for ref in paper.values():
        # The printed (T2 - T1)/T0 agrees with the printed T0, T1, T2 (rounded in the paper).
        assert (ref.t2 - ref.t1) / ref.t0 == pytest.approx(ref.complexity, rel=0.01, abs=0.05)


def test_notes_state_the_budget_and_the_thread_limit(small_report):
    config, report, _ = small_report
    text = " ".join(complexity_notes(report))
    assert "SPSO, SDE, APSO, ADE exactly 500" in text and "AHPSODE 470" in text
    assert "BLAS limited to 1 thread with threadpoolctl" in text and "NOT" not in text
    assert "batches of 100" in text and "CPU time" in text
    assert f"mean of {len(report.t0_samples)}" in text


# ------------------------------------------------------------------------------------ CLI


@pytest.mark.parametrize(
    "args, named",
    [
        (["--dims", "7"], "--dims 7"),
        (["--dims", "10,x"], "--dims"),
        (["--dims", ","], "--dims is empty"),
        (["--algorithms", "spso,nosuchopt"], "nosuchopt"),
        (["--algorithms", ","], "--algorithms"),
        (["--repeats", "0"], "--repeats"),
        (["--evaluations", "150"], "--evaluations"),
        (["--seed", "-1"], "--seed"),
        (["--clock", "sundial"], "--clock"),
        (["--data-dir", "/nonexistent/cec2017-data"], "--data-dir"),
    ],
)
def test_cli_bad_option_is_one_error_line(monkeypatch, capsys, args, named):
    code, out, err = run_main(monkeypatch, capsys, "bench", "complexity", *args)
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and named in lines[0]
    assert "Traceback" not in out + err


def test_config_rejects_a_budget_that_is_not_whole_generations():
    with pytest.raises(UserError):
        ComplexityConfig(evaluations=250)


def test_cli_prints_the_table_beside_the_paper(monkeypatch, capsys):
    code, out, _ = run_main(
        monkeypatch, capsys, "bench", "complexity", "--algorithms", "spso,ahpsode", "--dims", "10",
        "--repeats", "1", "--evaluations", "300", "--no-single",
    )  # fmt: skip
    assert code == 0
    assert "SPSO" in out and "AHPSODE" in out and "1.24" in out and "73.15" in out
    assert "T0 =" in out and "threadpoolctl" in out
