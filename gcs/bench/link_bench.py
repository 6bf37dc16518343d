"""``formation bench link``: how many vehicles one ground-station process drives in real time.

For each fleet size N the benchmark starts N simulated ArduPilot Copters (``python -m
vehicle_sim``, one process for the whole fleet, as in a deployment the vehicles are elsewhere;
here that process shares the machine's cores with the ground station) and runs the real
:class:`gcs.station.mission.GroundStation` against them over MAVLink on 127.0.0.1: discover,
take off, then the closed loop towards the scenario's formation for ``duration`` seconds (the
scenario's RHC settings; the formation tolerance is 0 so the loop runs every horizon).

Everything is measured from what happened, mostly from the station's own ``flight.tlog`` (every
frame in and out, stamped by the link with the station's clock), over the window from the
loop's first setpoint to its last:

* **setpoint rate** per vehicle: (setpoints sent to it − 1) / window; min and median over the
  vehicles. The station streams on a fixed 10 Hz schedule and sends each new plan at once (one
  extra per horizon), so a healthy loop shows about 10 + 1/T Hz.
* **lateness**: for every setpoint, how much later than one period (0.1 s) after the previous
  one to the same vehicle it went out (0 when on time); p95 and max over all of them, and
  again *between plans*, leaving out the one gap per horizon that ends with the new plan's
  setpoint (the station does no I/O while it plans, so that gap is about 0.1 s + the plan time:
  this separates what the planner costs from what the link and the I/O loop sustain). The
  horizon (1 s) is ten setpoint periods, so the two schedules stay locked for a whole run:
  each plan gap is late by (time since the last setpoint when planning began) + plan time
  − 0.1 s, the same phase every horizon, set by when the first plan finished. A plan time
  under 50 ms keeps the schedule whatever the phase; above it the verdict of one run depends
  on the phase it drew.
* **telemetry-to-setpoint latency**: for every GLOBAL_POSITION_INT received from a vehicle, the
  time until the next setpoint sent to that vehicle; median and p95. Both streams run at 10 Hz
  from one clock each, so this is mostly their phase (0-100 ms) plus any hole in the stream.
* **fix-to-plan latency**: for every horizon and vehicle, the age of the fix the plan was made
  from when the plan's setpoint went out (the last GLOBAL_POSITION_INT received before that
  setpoint: the station reads nothing while it plans); median and p95. This is how old the
  telemetry behind a new command is.
  (All times are the station's receive and send stamps: time a datagram waited in the socket
  before the station read it is not included; a station that falls behind shows it as lost
  telemetry and late setpoints.)
* **telemetry** received per vehicle (Hz, median) and **loss** (gaps in each vehicle's MAVLink
  sequence numbers), and the vehicles' clock against the station's (``time_boot_ms`` advance
  per station second; below 1 the simulator itself fell behind, which the figures then include).
* **plan time** per horizon (the station's wall seconds from ``HorizonRow.solve_time``) and
  the CPU used by the station and by the vehicles' process during the window.

**Real time** means: every vehicle's setpoint rate >= 9.5 Hz and p95 lateness < 50 ms, and no
vehicle declared lost (the station flies on without a vehicle whose heartbeats stop for
``lost_after``; at a high load that can be heartbeats dropped by the station's own socket).

Each N runs twice, idle and with ``load`` busy-looping processes
(:func:`gcs.bench.rhc_bench.busy_processes`) competing for the CPU for the whole run, one after
the other so that a drift of the shared machine touches both; the table shows loaded / idle
as ratios. Each case writes its ``flight.tlog``, ``events.txt`` and the simulator's log into
its own folder under ``out``; ``summary.csv`` and ``summary.md`` hold the table.
"""

from __future__ import annotations

import csv
import math
import os
import time
import tomllib
from collections import defaultdict
from contextlib import ExitStack
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Sequence

import numpy as np
from rich.console import Console
from rich.table import Table
from threadpoolctl import threadpool_limits

from ..errors import UserError
from ..scenario import SHIPPED_SCENARIOS, Scenario, load_scenario, scenario_from_dict
from .rhc_bench import busy_processes

DEFAULT_COUNTS = (9, 25, 50, 100)
QUICK_COUNTS = (9, 25)
DEFAULT_DURATION = 20.0
QUICK_DURATION = 10.0
MAX_VEHICLES = 100
"""The vehicle simulator's limit."""
RATE_OK = 9.5
"""Hz: the least setpoint rate per vehicle that counts as real time at 10 Hz."""
LATE_OK = 0.050
"""Seconds: the p95 lateness under which the loop counts as keeping its schedule."""
SETPOINT_TYPES = ("SET_POSITION_TARGET_LOCAL_NED", "SET_POSITION_TARGET_GLOBAL_INT", "SET_ATTITUDE_TARGET")
GCS_SYSTEM = 255


def real_time(rate_min: float, late_p95: float) -> bool:
    """The verdict: every vehicle got >= :data:`RATE_OK` Hz and the p95 lateness is under :data:`LATE_OK`."""
    return bool(rate_min >= RATE_OK and late_p95 < LATE_OK)


# ----------------------------------------------------------------------------- scenarios
def parse_counts(text: str) -> tuple[int, ...]:
    """``--counts``: comma-separated fleet sizes, each 1..:data:`MAX_VEHICLES`."""
    try:
        values = tuple(int(v) for v in text.split(",") if v.strip())
    except ValueError:
        raise UserError(f"--counts must be comma-separated whole numbers, got {text!r}") from None
    if not values:
        raise UserError("--counts names no fleet size")
    for n in values:
        if not 1 <= n <= MAX_VEHICLES:
            raise UserError(f"the vehicle simulator runs 1 to {MAX_VEHICLES} vehicles, got {n}")
    return values


def bench_scenario(n: int) -> Scenario:
    """The scenario flown with ``n`` vehicles: the paper's 9-UAV case, the shipped Table 13 case
    for n = 10, 20, ..., 100, else a Table 13-like case built the same way (an equidistant grid
    spanning x in [-30, 30] at z = 0, the most square one of exactly n points, to n slots on the
    radius-15 circle about (0, 0, 50); Table 13's controller)."""
    if not 1 <= n <= MAX_VEHICLES:
        raise UserError(f"the vehicle simulator runs 1 to {MAX_VEHICLES} vehicles, got {n}")
    if n == 9:
        return load_scenario("table10-line-to-circle-9")
    if n % 10 == 0:
        return load_scenario(f"table13-scale-{n}")
    with (SHIPPED_SCENARIOS / "table13-scale-10.toml").open("rb") as fh:
        data = tomllib.load(fh)
    rows = max(r for r in range(1, int(math.isqrt(n)) + 1) if n % r == 0)
    cols = n // rows
    spacing = 60.0 / (cols - 1) if cols > 1 else 15.0
    data.update(
        name=f"table13-like-{n}",
        description=f"Table 13's pattern with {n} UAVs: a {rows} x {cols} grid on x in [-30, 30] to a radius-15 circle",
        starts={"kind": "grid", "origin": [-30.0, -spacing * (rows - 1) / 2, 0.0], "spacing": spacing,
                "rows": rows, "cols": cols},
        targets={"kind": "circle", "center": [0.0, 0.0, 50.0], "radius": 15.0, "count": n, "start_angle": 0.0},
    )
    return scenario_from_dict(data)


# ----------------------------------------------------------------------------- the tlog
@dataclass
class LinkMetrics:
    """What the station's tlog shows over the loop's window (seconds of the station's clock)."""

    start: float
    end: float
    setpoints: dict[int, int]
    """Setpoints sent to each vehicle within [start, end]."""
    rates: dict[int, float]
    """Hz: (setpoints − 1) / (end − start), per vehicle."""
    late_p95: float
    late_max: float
    gap_p95: float
    between_p95: float
    """Lateness p95 leaving out each horizon's plan gap (NaN when no plan times were given)."""
    between_max: float
    latency_median: float
    latency_p95: float
    latency_max: float
    latencies: int
    """GLOBAL_POSITION_INT fixes that the latency figures are over."""
    plan_latency_median: float
    plan_latency_p95: float
    """Fix-to-plan latency (NaN when no plan times were given)."""
    telemetry_rate_median: float
    telemetry_loss: float
    """Fraction of the vehicles' messages missing from their sequence numbers."""
    vehicle_clock: float
    """Least over vehicles of time_boot_ms advance per station second."""

    @property
    def window(self) -> float:
        return self.end - self.start

    @property
    def rate_min(self) -> float:
        return min(self.rates.values()) if self.rates else 0.0

    @property
    def rate_median(self) -> float:
        return float(np.median(list(self.rates.values()))) if self.rates else 0.0


def link_metrics(tlog: str | os.PathLike[str], systems: Sequence[int], after: float, before: float,
                 period: float = 0.1, plan_ends: Sequence[float] = ()) -> LinkMetrics:
    """The figures of the module docstring from the station's tlog, for the loop that ran
    between station times ``after`` and ``before``; ``period``: the setpoint schedule (s);
    ``plan_ends``: station times just after each horizon's plan went out (its gap, the one
    ending at the last setpoint before that time, is left out of the *between plans* figures).

    The window starts at the first setpoint sent to one of ``systems`` at or after ``after``
    and ends at the last one at or before ``before``. ValueError if there is none."""
    from mavlink_bridge.tlog import read_tlog

    wanted = {int(s) for s in systems}
    sent: dict[int, list[float]] = defaultdict(list)
    fixes: dict[int, list[tuple[float, int]]] = defaultdict(list)
    seqs: dict[tuple[int, int], list[tuple[float, int]]] = defaultdict(list)
    for t, msg in read_tlog(tlog):
        if not after <= t <= before:
            continue
        src, kind = msg.get_srcSystem(), msg.get_type()
        if src == GCS_SYSTEM:
            if kind in SETPOINT_TYPES and msg.target_system in wanted:
                sent[msg.target_system].append(t)
            continue
        if src not in wanted:
            continue
        seqs[(src, msg.get_srcComponent())].append((t, msg.get_seq()))
        if kind == "GLOBAL_POSITION_INT" and msg.get_srcComponent() == 1:
            fixes[src].append((t, int(msg.time_boot_ms)))
    if not sent:
        raise ValueError(f"{tlog}: no setpoint to systems {sorted(wanted)} between {after:.3f} and {before:.3f}")
    start = min(v[0] for v in sent.values())
    end = max(v[-1] for v in sent.values())
    span = end - start
    times = {s: np.asarray(sent.get(s, []), dtype=float) for s in sorted(wanted)}
    counts = {s: int(t.size) for s, t in times.items()}
    rates = {s: (c - 1) / span if span > 0 and c > 0 else 0.0 for s, c in counts.items()}
    gaps = np.concatenate([np.diff(t) for t in times.values()] + [np.empty(0)])
    late = np.maximum(gaps - period, 0.0)
    ends = np.asarray(sorted(plan_ends), dtype=float)
    between = []
    for t in times.values():
        if t.size < 2:
            continue
        keep = np.ones(t.size - 1, dtype=bool)
        k = np.searchsorted(t, ends, side="right") - 1  # the plan's own setpoint; its gap is k - 1
        keep[k[(k >= 1) & (k <= t.size - 1)] - 1] = False
        between.append(np.maximum(np.diff(t)[keep] - period, 0.0))
    late_between = np.concatenate(between + [np.empty(0)]) if ends.size else np.empty(0)
    plan_latency = []
    for s in sorted(wanted):
        t_fix = np.array([t for t, _ in fixes.get(s, [])])
        t = times[s]
        if not (t.size and t_fix.size and ends.size):
            continue
        k = np.searchsorted(t, ends, side="right") - 1  # the plan's setpoint to s
        t_plan = t[k[k >= 0]]
        j = np.searchsorted(t_fix, t_plan, side="left") - 1  # the last fix received before it
        plan_latency.append(t_plan[j >= 0] - t_fix[j[j >= 0]])
    plan_lat = np.concatenate(plan_latency + [np.empty(0)])
    latency: list[np.ndarray] = []
    telemetry_rates, clocks = [], []
    for s in sorted(wanted):
        rows = [(t, b) for t, b in fixes.get(s, []) if start <= t <= end]
        telemetry_rates.append(len(rows) / span if span > 0 else 0.0)
        if not rows:
            continue
        t_fix = np.array([r[0] for r in rows])
        k = np.searchsorted(times[s], t_fix, side="left")
        ok = k < times[s].size
        latency.append(times[s][k[ok]] - t_fix[ok])
        if len(rows) >= 2 and rows[-1][0] > rows[0][0]:
            clocks.append((rows[-1][1] - rows[0][1]) / 1000.0 / (rows[-1][0] - rows[0][0]))
    lat = np.concatenate(latency + [np.empty(0)])
    lost = got = 0
    for rows in seqs.values():
        s = np.array([q for t, q in rows if start <= t <= end], dtype=int)
        if s.size:
            d = np.diff(s) % 256
            lost += int(np.sum(d[d > 0] - 1))
            got += int(s.size)

    def q(x: np.ndarray, p: float) -> float:
        return float(np.percentile(x, p)) if x.size else math.nan

    return LinkMetrics(
        start=start, end=end, setpoints=counts, rates=rates,
        late_p95=q(late, 95), late_max=float(late.max()) if late.size else math.nan, gap_p95=q(gaps, 95),
        between_p95=q(late_between, 95),
        between_max=float(late_between.max()) if late_between.size else math.nan,
        latency_median=q(lat, 50), latency_p95=q(lat, 95), latency_max=float(lat.max()) if lat.size else math.nan,
        latencies=int(lat.size), plan_latency_median=q(plan_lat, 50), plan_latency_p95=q(plan_lat, 95),
        telemetry_rate_median=float(np.median(telemetry_rates)) if telemetry_rates else 0.0,
        telemetry_loss=lost / (lost + got) if lost + got else math.nan,
        vehicle_clock=min(clocks) if clocks else math.nan,
    )


# ----------------------------------------------------------------------------- one case
@dataclass
class LinkCase:
    """One fleet size flown once, idle (``load`` 0) or under ``load`` busy processes."""

    n: int
    load: int
    scenario: str
    folder: Path
    metrics: LinkMetrics | None = None
    plan_times: list[float] = field(default_factory=list)
    """Wall seconds each horizon's plan took (holds without a plan left out)."""
    horizons: int = 0
    plans_refused: int = 0
    station_cpu: float = math.nan
    """CPU seconds of the station's process per wall second over the loop (1 = one core)."""
    vehicles_cpu: float = math.nan
    """The same for the vehicles' process."""
    load_average: float = math.nan
    """The machine's 1-minute load average when the case started."""
    vehicles_pid: int | None = None
    lost: list[int] = field(default_factory=list)
    """Vehicles the station declared lost (no heartbeat for ``lost_after``) and flew on without."""
    failure: str | None = None

    @property
    def real_time(self) -> bool:
        m = self.metrics
        return self.failure is None and not self.lost and m is not None and real_time(m.rate_min, m.late_p95)

    @property
    def stream_keeps_up(self) -> bool:
        """The 10 Hz stream kept its schedule between plans: every vehicle >= :data:`RATE_OK` Hz
        and the lateness p95 without each horizon's plan gap under :data:`LATE_OK`."""
        m = self.metrics
        return self.failure is None and not self.lost and m is not None and real_time(m.rate_min, m.between_p95)

    @property
    def plan_median(self) -> float:
        return float(np.median(self.plan_times)) if self.plan_times else math.nan

    @property
    def plan_max(self) -> float:
        return float(np.max(self.plan_times)) if self.plan_times else math.nan

    def row(self) -> dict[str, object]:
        """One CSV row (times in ms, rates in Hz, fractions in %)."""
        m = self.metrics
        ms = lambda x: round(1e3 * x, 2) if x is not None and math.isfinite(x) else ""  # noqa: E731
        pct = lambda x: round(100 * x, 2) if x is not None and math.isfinite(x) else ""  # noqa: E731
        return {
            "n": self.n, "load": self.load, "scenario": self.scenario, "real_time": "yes" if self.real_time else "no",
            "setpoint_hz_min": round(m.rate_min, 3) if m else "", "setpoint_hz_median": round(m.rate_median, 3) if m else "",
            "late_p95_ms": ms(m.late_p95) if m else "", "late_max_ms": ms(m.late_max) if m else "",
            "late_between_plans_p95_ms": ms(m.between_p95) if m else "",
            "late_between_plans_max_ms": ms(m.between_max) if m else "",
            "gap_p95_ms": ms(m.gap_p95) if m else "",
            "latency_median_ms": ms(m.latency_median) if m else "", "latency_p95_ms": ms(m.latency_p95) if m else "",
            "latency_max_ms": ms(m.latency_max) if m else "", "latency_samples": m.latencies if m else "",
            "fix_to_plan_median_ms": ms(m.plan_latency_median) if m else "",
            "fix_to_plan_p95_ms": ms(m.plan_latency_p95) if m else "",
            "plan_median_ms": ms(self.plan_median), "plan_max_ms": ms(self.plan_max), "horizons": self.horizons,
            "plans_refused": self.plans_refused,
            "telemetry_hz_median": round(m.telemetry_rate_median, 3) if m else "",
            "telemetry_loss_pct": pct(m.telemetry_loss) if m else "",
            "vehicle_clock": round(m.vehicle_clock, 4) if m and math.isfinite(m.vehicle_clock) else "",
            "station_cpu_pct": pct(self.station_cpu), "vehicles_cpu_pct": pct(self.vehicles_cpu),
            "window_s": round(m.window, 3) if m else "", "load_average": round(self.load_average, 2),
            "lost_vehicles": " ".join(map(str, self.lost)), "failure": self.failure or "", "folder": str(self.folder),
        }


def _process_cpu(pid: int | None) -> float:
    """CPU seconds (user + system) a process has used so far, from /proc; NaN if unknown."""
    if pid is None:
        return math.nan
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
    except (OSError, IndexError, ValueError):
        return math.nan


def run_link_case(n: int, folder: Path, *, load: int = 0, duration: float = DEFAULT_DURATION, speedup: float = 1.0,
                  arm_delay: float = 1.0, load_seconds: float = 600.0,
                  on_event: Callable[[float, str], None] | None = None) -> LinkCase:
    """Fly ``n`` simulated vehicles with the ground station for ``duration`` seconds of closed
    loop (with ``load`` busy processes running throughout when ``load`` > 0) and measure it.

    A mission failure (a vehicle not heard, not flying, lost) is recorded in ``failure``; every
    process and socket opened here is closed before this returns or raises."""
    from gcs.station.clock import Clock
    from gcs.station.launch import SimulatedVehicles, homes_under_starts
    from gcs.station.mission import GroundStation, MissionError, StationOptions
    from mavlink_bridge.link import Link
    from mavlink_bridge.tlog import TlogWriter

    sc = bench_scenario(n)
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    case = LinkCase(n=n, load=int(load), scenario=sc.name, folder=folder, load_average=os.getloadavg()[0])
    systems = list(range(1, n + 1))
    horizon = float(sc.controller.horizon)
    options = StationOptions(tolerance=0.0, max_horizons=max(1, math.ceil(duration / horizon)), stage=False)
    tlog_path = folder / "flight.tlog"
    tlog_path.unlink(missing_ok=True)
    events: list[tuple[float, str]] = []

    def event(t: float, text: str) -> None:
        events.append((t, text))
        if on_event is not None:
            on_event(t, text)

    clock = Clock(speedup)
    window = None
    plan_ends: list[float] = []
    with ExitStack() as stack:
        if load > 0:
            stack.enter_context(busy_processes(load, load_seconds))
        tlog = stack.enter_context(TlogWriter(tlog_path))
        link = stack.enter_context(Link("udpin:127.0.0.1:0", tlog=tlog, clock=clock.now))
        vehicles = SimulatedVehicles(homes_under_starts(sc), link.local_address[1], folder, speedup=speedup,
                                     arm_delay=arm_delay, seed=sc.seed)
        stack.callback(vehicles.stop)
        station = GroundStation(link, sc, systems, clock=clock, options=options, on_event=event,
                                on_horizon=lambda row: plan_ends.append(clock.now()))
        try:
            vehicles.start()
            case.vehicles_pid = vehicles.process.pid if vehicles.process is not None else None
            with threadpool_limits(limits=1):  # as GroundStation.fly plans
                station.discover()
                station.take_off()
                loop = (clock.now(), time.monotonic(), time.process_time(), _process_cpu(case.vehicles_pid))
                try:
                    station.reconfigure()
                finally:  # a loop cut short by a failure is measured up to it
                    wall = time.monotonic() - loop[1]
                    case.station_cpu = (time.process_time() - loop[2]) / wall
                    case.vehicles_cpu = (_process_cpu(case.vehicles_pid) - loop[3]) / wall
                    window = (loop[0], clock.now())
                station.pump(0.2)
        except MissionError as exc:
            case.failure = str(exc)
        except RuntimeError as exc:  # the simulator did not start
            case.failure = str(exc)
        finally:
            (folder / "events.txt").write_text("".join(f"{t:9.3f} {text}\n" for t, text in events))
    out = station.outcome
    case.horizons = len(out.rows)
    case.plans_refused = out.plans_refused
    case.lost = sorted({s for _, s in out.losses})
    case.plan_times = [r.solve_time for r in out.rows if r.solve_time > 0]
    if window is not None:
        try:
            case.metrics = link_metrics(tlog_path, systems, *window, period=1.0 / options.setpoint_rate,
                                        plan_ends=plan_ends)
        except ValueError as exc:
            case.failure = case.failure or str(exc)
    return case


# ----------------------------------------------------------------------------- the sweep
def run_link_benchmark(counts: Sequence[int] = DEFAULT_COUNTS, *, duration: float = DEFAULT_DURATION, load: int = 1,
                       speedup: float = 1.0, arm_delay: float = 1.0, out: Path = Path("results/bench-link"),
                       console: Console | None = None, log: Console | None = None) -> list[LinkCase]:
    """Every N of ``counts`` idle then under ``load`` busy processes (``load`` 0: idle only);
    print the table, write ``summary.csv`` and ``summary.md`` into ``out``. Interrupted, it
    writes what it has measured and re-raises."""
    counts = [int(n) for n in counts]
    for n in counts:
        bench_scenario(n)  # one error line before anything runs
    if not duration > 0:
        raise UserError(f"--duration must be positive, got {duration:g}")
    if not speedup > 0:
        raise UserError(f"--speedup must be positive, got {speedup:g}")
    if load < 0:
        raise UserError(f"--load must be >= 0, got {load}")
    if not arm_delay >= 0:
        raise UserError(f"--arm-delay must be >= 0 seconds, got {arm_delay:g}")
    console = console if console is not None else Console()
    log = log if log is not None else Console(stderr=True)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    cases: list[LinkCase] = []
    try:
        for n in counts:
            for k in ([0, load] if load > 0 else [0]):
                label = "idle" if k == 0 else f"load{k}"
                log.print(f"N = {n}, {'idle' if k == 0 else f'{k} busy process' + ('es' if k > 1 else '')}: "
                          f"vehicles starting, then {duration:g} s of closed loop", highlight=False)
                case = run_link_case(n, out / f"n{n}-{label}", load=k, duration=duration, speedup=speedup,
                                     arm_delay=arm_delay, load_seconds=max(600.0, 20 * duration))
                cases.append(case)
                log.print("  " + _one_line(case), highlight=False)
    finally:
        if cases:
            write_summary(cases, out, speedup=speedup)
    console.print(link_table(cases, speedup=speedup))
    for line in verdict_lines(cases):
        console.print(line, highlight=False)
    console.print(f"results in {out}/ (summary.csv, summary.md, one folder per run with flight.tlog)", highlight=False)
    return cases


def _one_line(case: LinkCase) -> str:
    m = case.metrics
    if m is None:
        return f"failed: {case.failure}"
    return (f"setpoints {m.rate_min:.2f} Hz min, late p95 {1e3 * m.late_p95:.1f} ms, latency p95 "
            f"{1e3 * m.latency_p95:.1f} ms, plan {1e3 * case.plan_median:.1f} ms: real time "
            f"{'yes' if case.real_time else 'no'}" + (f" ({case.failure})" if case.failure else ""))


def largest_real_time(cases: Sequence[LinkCase], load: int, between_plans: bool = False) -> int | None:
    """The largest N that ran in real time with ``load`` busy processes (``between_plans``: whose
    stream kept its schedule between plans, :meth:`LinkCase.stream_keeps_up`); None if none did."""
    ok = [c.n for c in cases if c.load == load and (c.stream_keeps_up if between_plans else c.real_time)]
    return max(ok) if ok else None


def verdict_lines(cases: Sequence[LinkCase]) -> list[str]:
    lines = []
    slow = [c for c in cases if c.metrics is not None and c.metrics.vehicle_clock < 0.98]
    if slow:
        lines.append("the vehicles' own clock fell behind (their process was starved) in: " + ", ".join(
            f"N = {c.n} {'idle' if c.load == 0 else f'load {c.load}'} ({c.metrics.vehicle_clock:.3f})" for c in slow))
    for load in sorted({c.load for c in cases}):
        group = sorted((c for c in cases if c.load == load), key=lambda c: c.n)
        what = "idle" if load == 0 else f"with {load} busy process{'es' if load > 1 else ''}"
        for between, name in ((False, "driven in real time"), (True, "whose 10 Hz stream keeps up between plans")):
            best = largest_real_time(group, load, between)
            bad = [str(c.n) for c in group if not (c.stream_keeps_up if between else c.real_time)]
            lines.append(f"largest fleet {name}, {what}: " + (f"{best} vehicles" if best is not None else "none")
                         + (f" (not: {', '.join(bad)})" if bad else f" (all of {', '.join(str(c.n) for c in group)})"))
    return lines


# ----------------------------------------------------------------------------- printing
def _ms(x: float) -> str:
    return f"{1e3 * x:.1f}" if math.isfinite(x) else "—"


def _ratio(a: float, b: float) -> str:
    return f"{a / b:.3g}x" if math.isfinite(a) and math.isfinite(b) and b > 0 else "—"


COLUMNS = ("N", "load", "setpoint Hz min / med", "late ms p95 / max", "between plans ms p95 / max",
           "fix→next setpoint ms med / p95", "fix→plan ms med / p95", "plan ms med / max", "telemetry Hz / loss",
           "CPU station / vehicles", "real time")


def _pair(a: float, b: float, f: Callable[[float], str]) -> str:
    return f"{f(a)} / {f(b)}"


def _cells(c: LinkCase) -> list[str]:
    m = c.metrics
    load = "idle" if c.load == 0 else f"{c.load} busy"
    plan = _pair(c.plan_median, c.plan_max, _ms)
    if m is None:
        return [str(c.n), load, "—", "—", "—", "—", "—", plan, "—", "—", _verdict(c)]
    pct = lambda x: f"{100 * x:.0f}%" if math.isfinite(x) else "—"  # noqa: E731
    return [str(c.n), load, f"{m.rate_min:.2f} / {m.rate_median:.2f}", _pair(m.late_p95, m.late_max, _ms),
            _pair(m.between_p95, m.between_max, _ms), _pair(m.latency_median, m.latency_p95, _ms),
            _pair(m.plan_latency_median, m.plan_latency_p95, _ms), plan,
            f"{m.telemetry_rate_median:.1f} / {100 * m.telemetry_loss:.1f}%",
            _pair(c.station_cpu, c.vehicles_cpu, pct), _verdict(c)]


def _short(text: str, limit: int = 48) -> str:
    """A failure in a table cell: vehicle lists cut to their ends ("vehicles 57, ..., 100 lost")."""
    import re

    text = re.sub(r"(\d+), (?:\d+, )+(\d+)", r"\1, ..., \2", text)
    return text if len(text) <= limit else text[: limit - 1] + "…"


def _verdict(c: LinkCase) -> str:
    """yes, or no with the reason: a failure, a vehicle under the rate, or late setpoints (only
    in the gaps the plans leave, or also between plans)."""
    m = c.metrics
    if c.failure or m is None:
        return f"no ({_short(c.failure or '')})"
    if c.real_time:
        return "yes"
    if c.lost:
        return f"no: {len(c.lost)} lost"
    if m.rate_min < RATE_OK:
        return f"no: {m.rate_min:.2f} Hz"
    return "no: plan gaps" if c.stream_keeps_up else "no: late"


def _ratio_cells(idle: LinkCase, loaded: LinkCase) -> list[str]:
    a, b = loaded.metrics, idle.metrics
    if a is None or b is None:
        return [str(idle.n), "ratio"] + ["—"] * (len(COLUMNS) - 2)
    r = lambda x, y: f"{_ratio(x[0], y[0])}/{_ratio(x[1], y[1])}"  # noqa: E731
    return [str(idle.n), "ratio", r((a.rate_min, a.rate_median), (b.rate_min, b.rate_median)),
            r((a.late_p95, a.late_max), (b.late_p95, b.late_max)),
            r((a.between_p95, a.between_max), (b.between_p95, b.between_max)),
            r((a.latency_median, a.latency_p95), (b.latency_median, b.latency_p95)),
            r((a.plan_latency_median, a.plan_latency_p95), (b.plan_latency_median, b.plan_latency_p95)),
            r((loaded.plan_median, loaded.plan_max), (idle.plan_median, idle.plan_max)),
            f"{_ratio(a.telemetry_rate_median, b.telemetry_rate_median)}/—",
            r((loaded.station_cpu, loaded.vehicles_cpu), (idle.station_cpu, idle.vehicles_cpu)), ""]


def _rows(cases: Sequence[LinkCase]) -> list[tuple[list[str], bool]]:
    """Table rows in order (cells, is-a-ratio-row): each N idle, loaded, then loaded/idle."""
    out = []
    for n in sorted({c.n for c in cases}):
        group = sorted((c for c in cases if c.n == n), key=lambda c: c.load)
        out += [(_cells(c), False) for c in group]
        idle = next((c for c in group if c.load == 0), None)
        for c in group:
            if idle is not None and c.load > 0:
                out.append((_ratio_cells(idle, c), True))
    return out


def _caption(cases: Sequence[LinkCase], speedup: float) -> str:
    window = [c.metrics.window for c in cases if c.metrics is not None]
    clock = "real time (speed-up 1)" if speedup == 1 else f"speed-up {speedup:g}: rates and times in simulated seconds"
    span = f"{min(window):.1f}-{max(window):.1f} s" if window else "no"
    loads = [c.load_average for c in cases if math.isfinite(c.load_average)]
    machine = f", its 1-min load average {min(loads):.1f}-{max(loads):.1f} as the runs began" if loads else ""
    return (f"one ground-station process against N simulated copters (their own process, on the same "
            f"{os.cpu_count()}-core machine{machine}), {clock}; {span} of closed loop per run; 10 Hz setpoint schedule "
            f"+ each new plan at once; late = gap after the previous setpoint to that vehicle beyond 100 ms; "
            f"between plans = without the gap that ends with each horizon's plan; fix->next setpoint = fix received -> "
            f"next setpoint to that vehicle; fix->plan = age of the fix a plan used when its setpoint went out; "
            f"real time: every vehicle >= {RATE_OK:g} Hz and late p95 < "
            f"{1e3 * LATE_OK:.0f} ms; 'ratio' rows: loaded / idle")


def link_table(cases: Sequence[LinkCase], speedup: float = 1.0) -> Table:
    t = Table(title="Ground-station link: vehicles driven at 10 Hz, idle and under a competing CPU load",
              caption=_caption(cases, speedup))
    for col in COLUMNS:
        t.add_column(col, justify="left" if col in ("load", "real time") else "right")
    for cells, is_ratio in _rows(cases):
        t.add_row(*cells, style="dim" if is_ratio else None)
    return t


def write_summary(cases: Sequence[LinkCase], folder: Path, speedup: float = 1.0) -> None:
    """``summary.csv`` (one row per run, every figure) and ``summary.md`` (the printed table)."""
    rows = [c.row() for c in cases]
    with (folder / "summary.csv").open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    lines = ["# formation bench link", "", _caption(cases, speedup), "",
             "| " + " | ".join(COLUMNS) + " |", "|" + "---|" * len(COLUMNS)]
    lines += ["| " + " | ".join(cells) + " |" for cells, _ in _rows(cases)]
    lines += [""] + [f"- {line}" for line in verdict_lines(cases)] + [""]
    (folder / "summary.md").write_text("\n".join(lines))


__all__ = ["DEFAULT_COUNTS", "LinkCase", "LinkMetrics", "bench_scenario", "largest_real_time", "link_metrics",
           "link_table", "parse_counts", "real_time", "run_link_benchmark", "run_link_case", "write_summary"]
