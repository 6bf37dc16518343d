"""The campaign summary's statistics and paper tables, and summaries rebuilt from folders and merged."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import pytest
from rich.console import Console

from gcs.bench.campaign import RUN_COLUMNS, CampaignConfig, CampaignResult, RunRecord, run_campaign
from gcs.bench.campaign_folder import merge_campaigns, read_campaign, read_campaigns
from gcs.bench.report import (
    paper_counts,
    series_label,
    summarize,
    summary_markdown,
    summary_tables,
    write_outputs,
)
from gcs.errors import UserError
from cli_main import run_main


def campaign(values: dict[str, dict[int, list[float]]], dim: int = 30, profile: str = "default") -> CampaignResult:
    """A campaign whose runs have the given best values: ``{algorithm: {function: [values]}}``."""
    algorithms = tuple(values)
    functions = tuple(sorted(next(iter(values.values()))))
    runs = len(next(iter(next(iter(values.values())).values())))
    config = CampaignConfig(algorithms=algorithms, functions=functions, dim=dim, runs=runs, pop=10,
                            generations=1, profile=profile)  # fmt: skip
    records = [
        RunRecord(a, k, dim, r, 0, 10, 1, 20, v, v - 100 * k, 0.0, profile=profile)
        for a in algorithms
        for k, vs in values[a].items()
        for r, v in enumerate(vs)
    ]
    histories = {(a, k): np.array([[v, v] for v in values[a][k]]) for a in algorithms for k in functions}
    return CampaignResult(config, records, histories, 0.0)


def section(text: str, heading: str) -> list[list[str]]:
    """Cells of the tables under a ``## heading`` (header and alignment rows dropped)."""
    lines = text.splitlines()
    start = next(i for i, line in enumerate(lines) if line.startswith("## ") and heading in line)
    rows = []
    for line in lines[start + 1 :]:
        if line.startswith("## "):
            break
        if line.startswith("|") and not line.startswith("| ---"):
            rows.append([c.strip() for c in line.strip().strip("|").split("|")])
    return rows


BETTER = [101.0, 102.0, 103.0, 104.0, 105.0]
WORSE = [201.0, 202.0, 203.0, 204.0, 205.0]
SAME = [150.0, 151.0, 152.0, 153.0, 154.0]


def test_wilcoxon_and_friedman_in_the_summary_beside_the_papers_table_4():
    result = campaign({
        # F1: ahpsode clearly better than both; F3: ahpsode and spso the same runs; F4: ahpsode worse
        "ahpsode": {1: BETTER, 3: SAME, 4: WORSE},
        "spso":    {1: WORSE,  3: SAME, 4: BETTER},
        "sde":     {1: [x + 300 for x in WORSE], 3: WORSE, 4: [x + 300 for x in WORSE]},
    })  # fmt: skip
    text = summary_markdown(result)
    rows = {r[0]: r[1:] for r in section(text, "Wilcoxon rank-sum and Friedman")[1:]}
    # columns: +/=/−, Rank, Place, T4, T4 paper, T5, T5 paper
    assert rows["AHPSODE"][0] == "ref." and rows["SPSO"][0] == "1/1/1" and rows["SDE"][0] == "3/0/0"
    # means per function: F1 (ahpsode, spso, sde) = 103, 203, 503 -> ranks 1, 2, 3; F3: 152, 152,
    # 203 -> 1.5, 1.5, 3; F4: 203, 103, 503 -> 2, 1, 3. Mean ranks 1.5, 1.5, 3.
    assert [rows[a][1] for a in ("AHPSODE", "SPSO", "SDE")] == ["1.50", "1.50", "3.00"]
    assert [rows[a][2] for a in ("AHPSODE", "SPSO", "SDE")] == ["1", "1", "3"]
    assert [rows[a][3] for a in ("AHPSODE", "SPSO", "SDE")] == ["2", "2", "0"]  # F3's tie counts twice
    assert [rows[a][4] for a in ("AHPSODE", "SPSO", "SDE")] == ["13", "6", "2"]  # the paper's Table 4
    assert [rows[a][6] for a in ("AHPSODE", "SPSO", "SDE")] == ["4", "4", "7"]  # the paper's Table 5
    classes = {r[0]: r[1:] for r in section(text, "Friedman rank per function class")[1:]}
    assert section(text, "per function class")[0][1:] == [
        "Unimodal (2)", "Multimodal (1)", "Hybrid (0)", "Composition (0)", "All (3)"]  # fmt: skip
    assert classes["AHPSODE"] == ["1.25 (1)", "2.00 (2)", "–", "–", "1.50 (1)"]
    assert classes["SPSO"] == ["1.75 (2)", "1.00 (1)", "–", "–", "1.50 (1)"]


def test_the_papers_table_4_and_5_counts_are_transcribed_whole():
    order = ("spso", "sde", "apso", "ade", "ahpsode", "hpsoga", "ide", "pio")

    def sums(table, dim):
        counts = paper_counts(table, dim)
        assert all(set(c) == {"unimodal", "multimodal", "hybrid", "composition"} for c in counts.values())
        return [sum(counts[a].values()) for a in order]

    assert sums(4, 30) == [6, 2, 0, 0, 13, 6, 0, 2]  # the printed SUM rows
    assert sums(4, 50) == [0, 0, 2, 0, 22, 4, 0, 1]
    assert sums(5, 30) == [4, 7, 0, 2, 4, 3, 0, 9]
    assert sums(5, 50) == [1, 7, 1, 3, 9, 1, 0, 7]  # the printed SUM repeats the composition row
    assert paper_counts(4, 50)["ahpsode"] == {"unimodal": 2, "multimodal": 7, "hybrid": 7, "composition": 6}
    assert paper_counts(4, 10) == {}


def test_table_4_counts_stay_among_the_papers_algorithms_when_peers_are_there():
    base = {"ahpsode": {1: BETTER, 4: SAME}, "spso": {1: WORSE, 4: WORSE}}
    with_peer = {**base, "cma-es": {1: [x - 50 for x in BETTER], 4: [x - 100 for x in SAME]}}
    alone, both = summary_markdown(campaign(base)), summary_markdown(campaign(with_peer))
    table4 = section(both, "best mean (Table 4)")
    assert table4[0] == ["Function type", "Functions", "AHPSODE", "SPSO"]  # no column for the peer
    assert table4 == section(alone, "best mean (Table 4)")
    results = section(both, "Tables 14 and 15")
    assert results[1][:2] == ["F1", "Mean"] and results[1][4].startswith("**")  # CMA-ES bold in results
    rows = {r[0]: r[1:] for r in section(both, "Wilcoxon")[1:]}
    assert rows["CMA-ES"][0] == "0/0/2" and rows["CMA-ES"][1:3] == ["1.00", "1"]
    assert rows["CMA-ES"][3] == rows["CMA-ES"][4] == "–"  # a peer has no Table 4 count


def test_at_50_d_the_summary_sets_the_means_against_table_15():
    result = campaign({"ahpsode": {10: [8260.0 * 0.5] * 2}, "ide": {10: [2 * 1e4] * 2}}, dim=50)
    rows = section(summary_markdown(result), "Against the paper (Table 15)")
    assert rows[1] == ["F10", "Paper mean", "8.26E+03", "1.16E+04"]  # the paper's Table 15
    assert rows[2] == ["", "Ours / paper", "0.5", "1.72"]
    rows30 = section(summary_markdown(campaign({"ahpsode": {10: [1.0] * 2}}, dim=30)), "Against the paper (Table 14)")
    assert rows30[1][2] == "5.00E+03"  # Table 14


def test_printed_tables_fold_to_80_columns_and_keep_every_value():
    algorithms = ("spso", "sde", "apso", "ade", "ahpsode", "hpsoga", "ide", "pio", "scipy-de", "cma-es", "pymoo-pso")
    rng = np.random.default_rng(1)
    values = {a: {k: list(1e3 * k + rng.random(4) * 1e5) for k in (1, 3, 12, 22)} for a in algorithms}
    result = campaign(values, dim=10, profile="paper")
    console = Console(width=80, record=True, color_system=None)
    for table in summary_tables(result, width=80):
        console.print(table)
    text = console.export_text()
    assert max(len(line) for line in text.splitlines()) <= 80
    assert "…" not in text
    s = summarize(result)
    for value in s.mean.ravel():
        assert f"{value:.2E}" in text
    assert "PYMOO-PSO[paper]" in text and "(2/2)" in text  # a label with its profile; folded in two


# ------------------------------------------------------------------------------ from folders
@pytest.fixture(scope="module")
def folders(tmp_path_factory):
    """Two finished campaigns on F1 and F10: the paper's spso and ahpsode, and a peer on F1, F10, F20."""
    root = tmp_path_factory.mktemp("folders")
    ours = run_campaign(CampaignConfig(algorithms=("spso", "ahpsode"), functions=(1, 10), dim=10, runs=4,
                                       pop=12, generations=10, seed=3))  # fmt: skip
    peers = run_campaign(CampaignConfig(algorithms=("scipy-de",), functions=(1, 10, 20), dim=10, runs=4,
                                        pop=12, generations=10, seed=3))  # fmt: skip
    write_outputs(ours, root / "ours")
    write_outputs(peers, root / "peers")
    return root, ours, peers


def test_a_folder_read_back_gives_the_same_summary(folders):
    root, ours, _ = folders
    back = read_campaign(root / "ours")
    assert back.series == ("spso", "ahpsode") and back.functions == (1, 10) and back.dim == 10
    assert back.settings == {"spso": (4, 12, 10), "ahpsode": (4, 12, 10)}
    a, b = summarize(ours), summarize(back)
    np.testing.assert_array_equal(a.mean, b.mean)
    np.testing.assert_array_equal(a.std, b.std)
    for key, history in ours.histories.items():
        np.testing.assert_array_equal(back.histories[key], history)

    def body(text):  # all but the line with the setting (the base seed and wall time are not in runs.csv)
        return [line for line in text.splitlines() if line and not line.startswith(("2 algorithms", "Read from"))]

    assert body(summary_markdown(back)) == body(summary_markdown(ours))


def test_merged_folders_summarise_the_functions_every_series_ran(folders):
    root, ours, peers = folders
    merged = read_campaigns([root / "ours", root / "peers"])
    assert merged.series == ("spso", "ahpsode", "scipy-de")
    assert merged.functions == (1, 10) and merged.left_out == (20,)
    text = summary_markdown(merged)
    assert "Left out (not run by every algorithm): F20." in text
    rows = {r[0]: r[1:] for r in section(text, "Wilcoxon")[1:]}
    assert set(rows) == {"SPSO", "AHPSODE", "SCIPY-DE"} and rows["AHPSODE"][0] == "ref."
    expected = [r.best_value for r in peers.records if r.function == 1]
    np.testing.assert_array_equal(merged.values[("scipy-de", 1)], expected)


def test_merging_refuses_a_series_twice_or_two_dimensions(folders, tmp_path):
    root, _, _ = folders
    with pytest.raises(UserError, match="spso is in both"):
        read_campaigns([root / "ours", root / "ours"])
    other = read_campaign(root / "peers")
    other.dim = 30
    with pytest.raises(UserError, match="different dimensions"):
        merge_campaigns([read_campaign(root / "ours"), other])
    with pytest.raises(UserError, match="has no runs.csv"):
        read_campaign(tmp_path)


def write_rows(path: Path, rows: list[dict], columns) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=columns, extrasaction="ignore")
        writer.writeheader()
        writer.writerows(rows)


def test_profiles_are_series_and_old_files_without_a_profile_column_are_default(tmp_path):
    def row(alg, run, value, profile="default"):
        return dict(algorithm=alg, profile=profile, function=1, dim=10, run=run, seed=0, pop=10,
                    generations=2, evaluations=30, best_value=value, error=value - 100, seconds=0.1)  # fmt: skip

    old_columns = [c for c in RUN_COLUMNS if c != "profile"]
    write_rows(tmp_path / "old" / "runs.csv", [row("ahpsode", r, 100 + r) for r in range(2)], old_columns)
    # a paper-profile campaign whose convergence.npz (written before keys named the profile) says ahpsode_F1
    write_rows(tmp_path / "paper" / "runs.csv", [row("ahpsode", r, 200 + r, "paper") for r in range(2)], RUN_COLUMNS)
    np.savez(tmp_path / "paper" / "convergence.npz", ahpsode_F1=np.array([[300.0, 250, 200], [300, 201, 201]]))
    merged = read_campaigns([tmp_path / "old", tmp_path / "paper"])
    assert merged.series == ("ahpsode", series_label("ahpsode", "paper")) == ("ahpsode", "ahpsode[paper]")
    assert ("ahpsode[paper]", 1) in merged.histories and ("ahpsode", 1) not in merged.histories
    text = summary_markdown(merged)
    assert section(text, "Tables 14 and 15")[0] == ["Fun", "", "AHPSODE", "AHPSODE[paper]"]
    assert "Profile `paper`:" in text  # Table 4 counts within each profile
    out = tmp_path / "merged"
    write_outputs(merged, out)
    with open(out / "runs.csv", newline="") as fh:
        written = list(csv.DictReader(fh))
    assert [r["profile"] for r in written] == ["default", "default", "paper", "paper"]
    assert set(np.load(out / "convergence.npz").files) >= {"ahpsode[paper]_F1"}
    assert read_campaign(out).series == ("ahpsode", "ahpsode[paper]")


# ------------------------------------------------------------------------------------- CLI
def run_cli(monkeypatch, capsys, *args: str) -> tuple[int, str, str]:
    return run_main(monkeypatch, capsys, "bench", "cec2017-summary", *args)


def test_cli_merges_folders_into_out(monkeypatch, capsys, folders, tmp_path):
    root, _, _ = folders
    out = tmp_path / "merged"
    code, stdout, _ = run_cli(monkeypatch, capsys, str(root / "ours"), str(root / "peers"), "--out", str(out))
    assert code == 0
    assert "SCIPY-DE" in stdout and "Wilcoxon" in stdout
    for name in ("runs.csv", "convergence.npz", "summary.md", "boxplot_F1.png", "convergence_F10.png"):
        assert (out / name).is_file()
    assert read_campaign(out).series == ("spso", "ahpsode", "scipy-de")


@pytest.mark.parametrize(
    "args, named",
    [
        (["{ours}", "{peers}"], "--out"),
        (["{missing}"], "no-such-folder"),
        (["{ours}", "--reference", "pio"], "--reference 'pio'"),
    ],
)
def test_cli_bad_input_is_one_error_line(monkeypatch, capsys, folders, tmp_path, args, named):
    root, _, _ = folders
    paths = {"ours": root / "ours", "peers": root / "peers", "missing": tmp_path / "no-such-folder"}
    code, out, err = run_cli(monkeypatch, capsys, *(a.format(**paths) for a in args))
    lines = err.strip().splitlines()
    assert code == 2 and len(lines) == 1 and lines[0].startswith("error: ") and named in lines[0]
