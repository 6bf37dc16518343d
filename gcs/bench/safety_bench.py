"""``formation bench safety``: the safety gate against no gate, on a fixed set of dense cases.

Each case is flown twice over MAVLink (``formation run`` in its own process, simulated copters on
loopback): with the gate, and with it switched off (``FORMATION_TEST_NO_SAFETY_GATE=1``, the
planner's setpoints sent as they are). From each .tlog (:mod:`gcs.flight_log`, which shares
nothing with the gate): the least separation, the time to formation and the distance the
vehicles flew; from the report: how many setpoint sets the gate changed. The table gives both
and their ratios (gate / no gate), in the same run.

Cases: the newcomer's 16-vehicle crossings (``tests/scenarios/grid-to-line-16.toml``,
``grid-to-v-16.toml``, D_safe 3 m, 10 m/s) and the paper's 9-UAV line to circle.
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from gcs.errors import UserError
from gcs.flight_log import flight_metrics, load_flight
from gcs.scenario import load_scenario

ROOT = Path(__file__).resolve().parents[2]
CASES = {
    "grid-to-line-16": str(ROOT / "tests" / "scenarios" / "grid-to-line-16.toml"),
    "grid-to-v-16": str(ROOT / "tests" / "scenarios" / "grid-to-v-16.toml"),
    "table10-line-to-circle-9": "table10-line-to-circle-9",
}


@dataclass
class SafetyRun:
    case: str
    gate: bool
    exit_code: int
    reached: bool
    time_to_formation: float | None
    least_separation: float
    d_safe: float
    breaches: int
    distance_flown: float
    gate_interventions: int
    gate_unsafe: int
    deadlocks: int
    wall: float


def parse_cases(text: str) -> list[str]:
    names = list(CASES) if text == "all" else [c.strip() for c in text.split(",") if c.strip()]
    bad = [c for c in names if c not in CASES]
    if bad or not names:
        raise UserError(f"--cases: unknown case(s) {', '.join(bad) or '(none)'}; choose from {', '.join(CASES)} or all")
    return names


def _distance_flown(flight: Any, site: Any) -> float:
    tracks, _ = flight.positions(site)
    return float(sum(np.linalg.norm(np.diff(p, axis=0), axis=1).sum() for _, p in tracks.values() if len(p) > 1))


def fly_case(case: str, gate: bool, out: Path, speedup: float) -> SafetyRun:
    """One flight of ``case`` into ``out`` (a folder of its own)."""
    scenario = CASES[case]
    env = dict(os.environ)
    env.pop("FORMATION_TEST_NO_SAFETY_GATE", None)
    if not gate:
        env["FORMATION_TEST_NO_SAFETY_GATE"] = "1"
    cmd = [sys.executable, "-m", "gcs.cli", "run", scenario, "--out", str(out), "--overwrite", "--speedup", str(speedup),
           "--port", "0", "--arm-delay", "3", "--quiet", "--max-horizons", "80"]
    t0 = time.monotonic()
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=1200, env=env, start_new_session=True)
    wall = time.monotonic() - t0
    sc = load_scenario(scenario)
    flight = load_flight(out / "flight.tlog")
    m = flight_metrics(flight, scenario=sc, systems=list(range(1, sc.n_vehicles + 1)))
    report = json.loads((out / "report.json").read_text())
    return SafetyRun(case, gate, proc.returncode, bool(report.get("reached")), m.time_to_formation,
                     float(m.least_separation), float(sc.controller.d_safe), len(m.breaches),
                     _distance_flown(flight, sc.site), int(report.get("gate_interventions", 0)),
                     int(report.get("gate_unsafe", 0)), len(report.get("deadlocks") or []), wall)


def _ratio(a: float | None, b: float | None) -> str:
    if a is None or b is None or not (math.isfinite(a) and math.isfinite(b)) or b == 0:
        return "-"
    return f"{a / b:.2f}"


def _fmt(x: float | None, spec: str = ".2f") -> str:
    return "-" if x is None or not math.isfinite(x) else format(x, spec)


def summary_markdown(runs: list[SafetyRun], speedup: float) -> str:
    lines = [
        f"# formation bench safety (speed-up {speedup:g})",
        "",
        "| case | gate | least separation (m) | D_safe | breaches | time to formation (s) | distance flown (m) | sets the gate changed | of them unsafe | deadlocks | exit |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for r in runs:
        lines.append(f"| {r.case} | {'on' if r.gate else 'off'} | {_fmt(r.least_separation, '.3f')} | {r.d_safe:g} | {r.breaches} | "
                     f"{_fmt(r.time_to_formation)} | {r.distance_flown:.0f} | {r.gate_interventions} | {r.gate_unsafe} | "
                     f"{r.deadlocks} | {r.exit_code} |")
    lines += ["", "Ratios, gate on / gate off:", "",
              "| case | least separation | time to formation | distance flown |", "| --- | --- | --- | --- |"]
    by = {(r.case, r.gate): r for r in runs}
    for case in dict.fromkeys(r.case for r in runs):
        on, off = by.get((case, True)), by.get((case, False))
        if on and off:
            lines.append(f"| {case} | {_ratio(on.least_separation, off.least_separation)} | "
                         f"{_ratio(on.time_to_formation, off.time_to_formation)} | {_ratio(on.distance_flown, off.distance_flown)} |")
    return "\n".join(lines) + "\n"


def run_safety_benchmark(cases: list[str], out: Path, speedup: float, on_run=None) -> list[SafetyRun]:
    runs = []
    for case in cases:
        for gate in (True, False):
            folder = out / f"{case}-{'gate' if gate else 'no-gate'}"
            folder.mkdir(parents=True, exist_ok=True)
            run = fly_case(case, gate, folder, speedup)
            runs.append(run)
            if on_run is not None:
                on_run(run)
    (out / "summary.json").write_text(json.dumps([asdict(r) for r in runs], indent=1) + "\n")
    (out / "summary.md").write_text(summary_markdown(runs, speedup))
    return runs


__all__ = ["CASES", "SafetyRun", "parse_cases", "run_safety_benchmark", "summary_markdown"]
