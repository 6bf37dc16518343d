"""``formation bench faults``: its table says what the run folders say.

Two short cases (the fault-free reference and 20 % loss each way) through the CLI; every figure
in summary.csv is checked against that case's own report.json and against its .tlog judged
again by :func:`gcs.flight_log.flight_metrics`. No timing thresholds: speed is the benchmark's.
"""

from __future__ import annotations

import csv
import json
import subprocess
import sys

import pytest

from gcs.bench.faults_bench import lost_timing, parse_cases, ratio
from gcs.errors import UserError
from gcs.flight_log import flight_metrics, load_flight
from gcs.scenario import load_scenario

SC = load_scenario("table10-line-to-circle-9")


def _num(text: str) -> float | None:
    return None if text == "" else float(text)


@pytest.fixture(scope="module")
def bench(tmp_path_factory):
    out = tmp_path_factory.mktemp("bench-faults")
    cmd = [sys.executable, "-m", "gcs.cli", "bench", "faults", "--cases", "loss-20", "--out", str(out), "--seed", "3"]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    rows = {}
    if (out / "summary.csv").exists():
        with (out / "summary.csv").open() as fh:
            rows = {r["case"]: r for r in csv.DictReader(fh)}
    return out, proc, rows


def test_the_fault_free_reference_runs_first_and_both_cases_succeed(bench) -> None:
    out, proc, rows = bench
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    assert list(rows) == ["fault-free", "loss-20"]
    assert all(r["exit_code"] == "0" and r["failure"] == "" and r["reached"] == "True" for r in rows.values())
    assert "fault-free" in (out / "summary.md").read_text() and "loss-20" in proc.stdout


@pytest.mark.parametrize("case", ["fault-free", "loss-20"])
def test_every_figure_agrees_with_the_case_folder(bench, case) -> None:
    out, _, rows = bench
    row, folder = rows[case], out / case
    report = json.loads((folder / "report.json").read_text())
    members = sorted(report["final_members"])
    assert members == list(range(1, 10)) and int(row["final_members"]) == 9
    assert _num(row["time_to_formation_station"]) == pytest.approx(report["time_to_formation_s"], rel=1e-12)
    assert int(row["commands_resent"]) == report["commands"].get("resent", 0)
    assert int(row["commands_given_up"]) == report["commands"].get("given_up", 0)
    link = report["link"]
    assert int(row["frames_rejected"]) == link["bad"] + link["truncated"] + link["unknown"]
    m = flight_metrics(load_flight(folder / "flight.tlog"), scenario=SC, systems=members)
    assert _num(row["time_to_formation_tlog"]) == pytest.approx(m.time_to_formation, rel=1e-12)
    assert _num(row["least_separation"]) == pytest.approx(m.least_separation, rel=1e-12)
    assert _num(row["final_error_rms"]) == pytest.approx(m.final_error_rms, rel=1e-12)
    assert m.least_separation >= SC.controller.d_safe and m.final_error_rms < SC.controller.error_tolerance
    assert row["detect_s"] == "" and row["replan_s"] == ""  # nobody was lost


def test_the_lossy_case_really_went_through_the_lossy_link(bench) -> None:
    out, _, rows = bench
    relay = json.loads((out / "loss-20" / "relay.json").read_text())
    for direction in ("up", "down"):
        assert relay["settings"][direction]["loss"] == 0.2 and relay["settings"][direction]["jitter"] == 0.1
        assert _num(rows["loss-20"][f"loss_{direction}"]) == pytest.approx(relay[direction]["loss_rate"])
        assert abs(relay[direction]["loss_rate"] - 0.2) < 0.05
    assert rows["fault-free"]["loss_up"] == "" and not (out / "fault-free" / "relay.json").exists()
    assert int(rows["loss-20"]["commands_resent"]) > 0  # a fifth of the commands or acks lost: some retried


def test_the_table_shows_time_to_formation_as_a_ratio_to_the_fault_free_run(bench) -> None:
    out, _, rows = bench
    ref, lossy = rows["fault-free"], rows["loss-20"]
    r = ratio(_num(lossy["time_to_formation_tlog"]), _num(ref["time_to_formation_tlog"]))
    table = (out / "summary.md").read_text().splitlines()
    (line,) = [t for t in table if t.startswith("| loss-20 |")]
    cells = [c.strip() for c in line.strip("|").split("|")]
    assert cells[5] == f"{_num(lossy['time_to_formation_tlog']):.2f}" and cells[6] == f"{r:.2f}"
    (ref_line,) = [t for t in table if t.startswith("| fault-free |")]
    assert [c.strip() for c in ref_line.strip("|").split("|")][6] == "1.00"


def test_lost_timing_reads_the_silence_and_the_next_assignment() -> None:
    report = {"events": [
        {"t": 10.0, "text": "assignment (exact) for 9 slots: ..."},
        {"t": 20.5, "text": "reconfigure: vehicle 9 lost (no heartbeat for 3.2 s; last at (1, 2, 3), kept clear of it)"},
        {"t": 20.6, "text": "vehicle 4: something"},
        {"t": 20.9, "text": "assignment (exact) for 8 slots: ..."},
    ]}
    detect, replan = lost_timing(report, 9)
    assert detect == 3.2 and replan == pytest.approx(0.4)
    assert lost_timing(report, 5) == (None, None)


def test_cases_are_checked_and_the_reference_always_comes_first() -> None:
    assert parse_cases("loss-40,late-join") == ("fault-free", "late-join", "loss-40")
    assert parse_cases("all")[0] == "fault-free" and len(parse_cases("all")) == 10  # 6 faults + 4 loss rates
    with pytest.raises(UserError, match="unknown case"):
        parse_cases("loss-50")
    proc = subprocess.run([sys.executable, "-m", "gcs.cli", "bench", "faults", "--cases", "nope"],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode != 0 and "error: --cases: unknown case(s) nope" in proc.stdout + proc.stderr
    assert "Traceback" not in proc.stdout + proc.stderr
