"""``formation bench faults``: the paper's 9-UAV reconfiguration under each fault the ground
station survives, next to the fault-free run.

Every case is the real station (``formation connect`` in its own process,
:mod:`gcs.bench.station_runs`) against simulated copters started in this process in groups:

* ``fault-free``: all nine, nothing goes wrong (the reference; always run);
* ``follower-lost`` / ``leader-lost``: the last follower / the leader stops for good once the
  station is at horizon k = 2 of the reconfiguration (``--lost-after 3``);
* ``late-join``: vehicle 9 starts once the station, started with eight, is at k = 2;
* ``station-restart``: the station is killed (SIGKILL) at k = 3, the copters brake and hover on
  their guided timeout, a new station takes them as they are (its folder ``second`` is judged);
* ``stale-telemetry``: at k = 2 vehicle 9 is told (SET_MESSAGE_INTERVAL from another
  system, as any MAVLink tool could) to stop its GLOBAL_POSITION_INT for 3 s, heartbeats going
  on: the station must stop it and keep clear of it, then fly it on when its fixes return;
* ``loss-10`` ... ``loss-40``: the relay (:class:`gcs.station.launch.LossyLink`) between the
  station and the vehicles drops that share of datagrams each way, with up to 100 ms jitter.

Figures per case, from the run's own ``report.json`` and its ``flight.tlog`` judged by
:func:`gcs.flight_log.flight_metrics` for the vehicles that ended in the formation: exit code,
time to formation (the station's and the tlog's), least separation and final RMS error (tlog),
commands resent and given up (the station's tracker), frames rejected by the link (bad +
truncated + unknown), and for a lost vehicle the silence after which it was declared lost
(from the "vehicle N lost" event) and the time from that event to the re-plan (the next
"assignment" event, which starts the new epoch's first horizon). Time to formation is also
shown as a ratio to the fault-free run. ``summary.csv`` and ``summary.md`` go into ``out``,
each case's station output into ``out/<case>/``.
"""

from __future__ import annotations

import csv
import json
import math
import re
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Callable, Sequence

from rich.console import Console
from rich.table import Table

from ..errors import UserError
from ..flight_log import flight_metrics, load_flight
from ..scenario import load_scenario
from ..station.launch import LossyLink, homes_under_starts
from .station_runs import NINE, SPEEDUP, FleetGroups, Station, free_port

LOSS_RATES = (10, 20, 30, 40)
JITTER = 0.1
FAULT_CASES = ("fault-free", "follower-lost", "leader-lost", "late-join", "station-restart", "stale-telemetry")
CASES = FAULT_CASES + tuple(f"loss-{p}" for p in LOSS_RATES)
REFERENCE = "fault-free"


def parse_cases(text: str) -> tuple[str, ...]:
    """``--cases``: ``all`` or comma-separated case names; the fault-free reference first, always."""
    chosen = [c.strip() for c in text.split(",") if c.strip()]
    if not chosen or chosen == ["all"]:
        return CASES
    unknown = [c for c in chosen if c not in CASES]
    if unknown:
        raise UserError(f"--cases: unknown case(s) {', '.join(unknown)}; choose from {', '.join(CASES)} or all")
    return (REFERENCE,) + tuple(c for c in CASES if c in chosen and c != REFERENCE)


@dataclass
class FaultCase:
    """One case's figures (None where the run gave none)."""

    case: str
    exit_code: int | None = None
    reached: bool | None = None
    time_to_formation_station: float | None = None
    time_to_formation_tlog: float | None = None
    least_separation: float | None = None
    final_error_rms: float | None = None
    final_members: int | None = None
    commands_resent: int | None = None
    commands_given_up: int | None = None
    frames_rejected: int | None = None
    detect_s: float | None = None
    replan_s: float | None = None
    loss_up: float | None = None
    loss_down: float | None = None
    folder: str = ""
    failure: str | None = None

    def row(self) -> dict[str, Any]:
        return asdict(self)


# ----------------------------------------------------------------------------- figures
def lost_timing(report: dict[str, Any], system: int) -> tuple[float | None, float | None]:
    """(silence before ``system`` was declared lost, seconds from that event to the next
    assignment event) from the report's events; None where absent."""
    events = report.get("events") or []
    for i, e in enumerate(events):
        if f"vehicle {system} lost" in e["text"]:
            m = re.search(r"no heartbeat for ([0-9.]+) s", e["text"])
            detect = float(m.group(1)) if m else None
            replan = next((n["t"] - e["t"] for n in events[i + 1:] if n["text"].startswith("assignment (")), None)
            return detect, replan
    return None, None


def case_figures(case: str, folder: Path, exit_code: int | None, scenario: Any, victim: int | None = None) -> FaultCase:
    """The figures of one finished run from ``folder/report.json`` and ``folder/flight.tlog``."""
    out = FaultCase(case, exit_code=exit_code, folder=str(folder))
    report_file = folder / "report.json"
    if not report_file.exists():
        out.failure = out.failure or "no report.json"
        return out
    report = json.loads(report_file.read_text())
    members = sorted(report.get("final_members") or range(1, scenario.n_vehicles + 1))
    out.reached = bool(report.get("reached"))
    out.time_to_formation_station = report.get("time_to_formation_s")
    out.final_members = len(members)
    counts = report.get("commands") or {}
    out.commands_resent, out.commands_given_up = int(counts.get("resent", 0)), int(counts.get("given_up", 0))
    link = report.get("link") or {}
    out.frames_rejected = sum(int(link.get(k, 0)) for k in ("bad", "truncated", "unknown"))
    m = flight_metrics(load_flight(folder / "flight.tlog"), scenario=scenario, systems=members)
    out.time_to_formation_tlog = m.time_to_formation
    out.least_separation = None if not math.isfinite(m.least_separation) else float(m.least_separation)
    out.final_error_rms = m.final_error_rms
    if victim is not None:
        out.detect_s, out.replan_s = lost_timing(report, victim)
    if report.get("failure"):
        out.failure = report["failure"]
    return out


# ----------------------------------------------------------------------------- running
def run_fault_case(case: str, folder: Path, *, speedup: float = SPEEDUP, seed: int = 0,
                   log: Callable[[str], None] = lambda s: None) -> FaultCase:
    """Fly one case into ``folder``; every process and fleet it starts is stopped on return."""
    sc = load_scenario(NINE)
    n = sc.n_vehicles
    folder.mkdir(parents=True, exist_ok=True)
    groups = FleetGroups(homes_under_starts(sc), speedup=speedup, seed=seed)
    port = free_port()
    stations: list[Station] = []
    relay: LossyLink | None = None
    judged, victim, code, waited = folder, None, None, None

    def station(out: Path, *extra: str) -> Station:
        s = Station(port, out, *extra, speedup=speedup)
        stations.append(s)
        return s

    try:
        if case in ("fault-free",) or case.startswith("loss-"):
            vehicles_port = port
            if case.startswith("loss-"):
                from mavlink_bridge.relay import Impairment

                both = Impairment(loss=int(case.split("-")[1]) / 100.0, jitter=JITTER)
                relay = LossyLink(port, folder, up=both, down=both, seed=seed, time_scale=speedup)
                vehicles_port = relay.start()
            st = station(folder)
            groups.start(1, n, vehicles_port)
            code = st.finish()
        elif case in ("follower-lost", "leader-lost"):
            victim = sc.leader if case == "leader-lost" else (n if sc.leader != n else n - 1)
            st = station(folder, "--lost-after", "3")
            parts = {g: groups.start(g[0], g[1], port) for g in [(1, victim - 1), (victim, victim), (victim + 1, n)]
                     if g[0] <= g[1]}
            st.wait_for("reconfigure k=2")
            parts[(victim, victim)].stop()
            st.wait_for(f"vehicle {victim} lost")
            code = st.finish()
        elif case == "late-join":
            st = station(folder, "--min-vehicles", str(n - 1), "--discover-timeout", "4")
            groups.start(1, n - 1, port)
            st.wait_for("reconfigure k=2")
            groups.start(n, n, port)
            st.wait_for(f"vehicle {n} joins the formation")
            code = st.finish()
        elif case == "station-restart":
            first = station(folder / "first")
            fleet = groups.start(1, n, port)
            first.wait_for("reconfigure k=3")
            first.kill()
            killed = fleet.sim_time()
            while fleet.sim_time() < killed + 9.0:  # guided timeout (3 s), braking (4 s), hover
                time.sleep(0.05)
            judged = folder / "second"
            code = station(judged).finish()
        elif case == "stale-telemetry":
            st = station(folder)
            groups.start(1, n - 1, port)
            frozen = groups.start(n, n, port)
            st.wait_for("reconfigure k=2")
            _position_stream(frozen, n, 0.0)
            start = frozen.sim_time()
            while frozen.sim_time() < start + 3.0:
                time.sleep(0.05)
            _position_stream(frozen, n, 10.0)
            code = st.finish()
        else:
            raise UserError(f"unknown case {case!r}")
    except AssertionError as exc:  # a station that never said what the case waits for
        waited = str(exc).splitlines()[0]
    finally:
        for s in stations:
            s.kill()
        groups.stop_all()
        stats = relay.stop() if relay is not None else None
        for i, s in enumerate(stations):
            name = "station.log" if len(stations) == 1 else f"station-{i + 1}.log"
            (folder / name).write_text("\n".join(s.lines) + "\n")
    result = case_figures(case, judged, code, sc, victim)
    result.failure = waited or result.failure
    if stats:
        result.loss_up, result.loss_down = stats["up"]["loss_rate"], stats["down"]["loss_rate"]
    if code != 0 and not result.failure:
        result.failure = f"exit code {code}"
    log(f"{case}: exit {code}" + (f" ({result.failure})" if result.failure else ""))
    return result


def run_faults_benchmark(cases: Sequence[str], *, out: Path, speedup: float = SPEEDUP, seed: int = 0,
                         console: Console | None = None) -> list[FaultCase]:
    """Run ``cases`` one after the other, print the table, write ``summary.csv`` and ``summary.md``."""
    console = console or Console()
    results = []
    for case in cases:
        console.print(f"[dim]{case} ...[/dim]", highlight=False)
        results.append(run_fault_case(case, out / case, speedup=speedup, seed=seed,
                                      log=lambda s: console.print(f"[dim]{s}[/dim]", highlight=False)))
    console.print(faults_table(results, speedup))
    write_summary(results, out, speedup)
    console.print(f"results in {out}/ (summary.csv, summary.md, one folder per case)", highlight=False)
    return results


# ----------------------------------------------------------------------------- the table
COLUMNS = ("case", "exit", "members", "formation s (station)", "ratio", "formation s (tlog)", "ratio",
           "least sep m", "final RMS m", "resent", "given up", "rejected frames", "detect s", "re-plan s")


def ratio(value: float | None, reference: float | None) -> float | None:
    """value / reference, None unless both are positive numbers."""
    if value is None or reference is None or not reference > 0:
        return None
    return value / reference


def _f(x: float | None, digits: int = 2) -> str:
    return "—" if x is None else f"{x:.{digits}f}"


def _rows(cases: Sequence[FaultCase]) -> list[list[str]]:
    ref = next((c for c in cases if c.case == REFERENCE), None)
    rows = []
    for c in cases:
        rs = ratio(c.time_to_formation_station, ref.time_to_formation_station if ref else None)
        rt = ratio(c.time_to_formation_tlog, ref.time_to_formation_tlog if ref else None)
        rows.append([c.case, "—" if c.exit_code is None else str(c.exit_code), _f(c.final_members, 0) if c.final_members else "—",
                     _f(c.time_to_formation_station), _f(rs), _f(c.time_to_formation_tlog), _f(rt),
                     _f(c.least_separation), _f(c.final_error_rms, 3),
                     "—" if c.commands_resent is None else str(c.commands_resent),
                     "—" if c.commands_given_up is None else str(c.commands_given_up),
                     "—" if c.frames_rejected is None else str(c.frames_rejected),
                     _f(c.detect_s, 1), _f(c.replan_s)])
    return rows


def _caption(speedup: float) -> str:
    return (f"the paper's 9-UAV line-to-circle case, vehicles simulated at {speedup:g}x (the station plans in wall "
            f"time, so a faster clock would starve it; times are simulated seconds); formation s: from the start "
            f"of the reconfiguration, ratio: / the fault-free run; least separation and final RMS from the .tlog for "
            f"the final members; resent / given up: commands; rejected frames: link bad + truncated + unknown; "
            f"detect: silence before a vehicle was declared lost; re-plan: that event -> the new assignment; "
            f"loss-P: P % dropped each way, up to {1e3 * JITTER:.0f} ms jitter; station-restart: the second station")


def faults_table(cases: Sequence[FaultCase], speedup: float = SPEEDUP) -> Table:
    t = Table(title="Ground station under faults: the 9-UAV reconfiguration", caption=_caption(speedup))
    for col in COLUMNS:
        t.add_column(col, justify="left" if col == "case" else "right", no_wrap=col == "case")
    for c, cells in zip(cases, _rows(cases)):
        t.add_row(*cells, style="red" if c.failure else None)
    return t


def write_summary(cases: Sequence[FaultCase], folder: Path, speedup: float = SPEEDUP) -> None:
    """``summary.csv`` (every figure, full precision) and ``summary.md`` (the printed table)."""
    folder.mkdir(parents=True, exist_ok=True)
    rows = [c.row() for c in cases]
    with (folder / "summary.csv").open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    lines = ["# formation bench faults", "", _caption(speedup), "",
             "| " + " | ".join(COLUMNS) + " |", "|" + "---|" * len(COLUMNS)]
    lines += ["| " + " | ".join(cells) + " |" for cells in _rows(cases)]
    lines += [""] + [f"- {c.case}: FAILED ({c.failure})" for c in cases if c.failure] + [""]
    (folder / "summary.md").write_text("\n".join(lines))


def _position_stream(fleet: Any, system: int, rate_hz: float) -> None:
    """Set a vehicle's GLOBAL_POSITION_INT rate from a third MAVLink system, as any tool may."""
    from mavlink_bridge import commands
    from mavlink_bridge.dialect import MAV
    from mavlink_bridge.link import Link

    port = fleet.vehicles[0].local_port
    with Link(f"udpout:127.0.0.1:{port}", system=250, component=190) as tool:
        for _ in range(3):  # it is UDP: say it three times
            tool.send(commands.message_interval(MAV.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, rate_hz).encode(tool.mav, system), system)
            time.sleep(0.02)


__all__ = ["CASES", "FaultCase", "case_figures", "faults_table", "lost_timing", "parse_cases", "ratio",
           "run_fault_case", "run_faults_benchmark", "write_summary"]
