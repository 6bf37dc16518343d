"""The safety gate over MAVLink, end to end: ``formation run`` (its own process, loopback UDP)
flies the committed hard cases (``tests/scenarios/``: the newcomer's 16-vehicle crossings that
flew to 0.46 m and 0.785 m with D_safe 3 m before the gate), on both setpoint encoders and a lossy
link. Every verdict is recomputed from the .tlog by :mod:`gcs.flight_log`, which shares nothing
with the gate: no pair under D_safe while airborne. With the gate switched off (a test-only
variable) the same case breaches, and the live watch, the report and the exit code must say so.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from gcs.flight_log import flight_metrics, load_flight
from gcs.safety.gate import planning_room
from gcs.scenario import load_scenario
from gcs.simulate import run_simulation

HERE = Path(__file__).parent / "scenarios"
SPEEDUP = 2.0  # 16 vehicles, the planner and the gate at 10 Hz on a shared 2-core machine


def fly(scenario: Path, out: Path, *extra: str, env: dict | None = None) -> subprocess.CompletedProcess:
    cmd = [sys.executable, "-m", "gcs.cli", "run", str(scenario), "--out", str(out), "--speedup", str(SPEEDUP),
           "--port", "0", "--arm-delay", "3", "--quiet", "--max-horizons", "80", *extra]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=600,
                          env=dict(os.environ, **(env or {})), start_new_session=True)


def judged(scenario: Path, out: Path):
    sc = load_scenario(str(scenario))
    return sc, flight_metrics(load_flight(out / "flight.tlog"), scenario=sc, systems=list(range(1, sc.n_vehicles + 1)))


CASES = [
    ("grid-to-line-16.toml", ()),
    ("grid-to-v-16.toml", ()),
    ("grid-to-line-16.toml", ("--encoder", "attitude")),
    ("grid-to-v-16.toml", ("--loss", "0.2", "--jitter", "0.1")),
    ("generated-grid-to-v-25.toml", ("--encoder", "attitude", "--max-horizons", "40")),  # it does not finish: keep CI short
]


def model_gap(sc) -> float:
    """How far a MAVLink flight's least separation may lie from ``formation simulate``'s (the
    README, Safety): the station plans D_safe / 2 wider and the gate keeps each copter's tracking
    room at full speed (``planning_room``) on both vehicles of a pair."""
    return 0.5 * sc.controller.d_safe + 2.0 * planning_room(sc.controller.make_model().max_speed)


@pytest.mark.parametrize("name,extra", CASES, ids=["line", "v", "line-attitude", "v-lossy", "v25-attitude"])
def test_the_hard_crossing_cases_keep_d_safe_in_the_telemetry(tmp_path, name, extra) -> None:
    scenario = HERE / name
    proc = fly(scenario, tmp_path / "out", *extra)
    out = tmp_path / "out"
    sc, m = judged(scenario, out)
    d_safe = sc.controller.d_safe
    assert not m.breaches and m.least_separation >= d_safe, (m.least_separation, proc.stdout[-2000:])
    report = json.loads((out / "report.json").read_text())
    assert report["breach_count_live"] == 0 and not report["breach_episodes_live"]
    # the gate was needed: it changed what the planner proposed before it went out
    assert report["gate_interventions"] > 0
    assert proc.returncode == (0 if report["reached"] else 1), proc.stdout[-2000:] + proc.stderr[-2000:]
    # simulate (the paper's model, the same planner and seed) and the flight agree on the least
    # separation within the margin the README states
    simulated = run_simulation(sc).safety.least_distance
    assert simulated >= d_safe and abs(m.least_separation - simulated) <= model_gap(sc), (simulated, m.least_separation)
    # Whether these dense cases also finish is not asserted: the gate can hold them in a deadlock
    # that handing the right of way over does not resolve within the horizons (issue 15 stays
    # open on that); a run that does not finish must say so with exit 1 (above).


def test_without_the_gate_the_same_case_breaches_and_the_run_says_so(tmp_path) -> None:
    scenario = HERE / "grid-to-line-16.toml"
    out = tmp_path / "out"
    proc = fly(scenario, out, env={"FORMATION_TEST_NO_SAFETY_GATE": "1"})
    assert "safety gate is OFF" in proc.stderr
    sc, m = judged(scenario, out)
    assert m.breaches and m.least_separation < sc.controller.d_safe  # a real breach, in the telemetry
    report = json.loads((out / "report.json").read_text())
    assert report["ok"] is False and report["breach_episodes_live"]  # the live watch saw it ...
    pairs = {tuple(sorted(ep["vehicles"])) for ep in report["breach_episodes_live"]}
    assert {tuple(sorted(b.pair)) for b in m.breaches} & pairs
    for ep in report["breach_episodes_live"]:  # ... once per episode, with its span and least distance
        assert ep["start_s"] <= ep["time_s"] <= ep["end_s"] and ep["least_m"] < sc.controller.d_safe
    lines = [ln for ln in proc.stdout.splitlines() if "SAFETY BREACH:" in ln]
    assert len(lines) == len(report["breach_episodes_live"])  # one line per episode, not per sample
    assert "FAILED" in (out / "report.md").read_text()
    assert proc.returncode == 1
