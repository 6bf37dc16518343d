"""``formation replay LOG``: what a .tlog shows, and the metrics recomputed from its telemetry.

Mounted by ``gcs.cli`` as ``app.command("replay")(replay)``. Exit codes: 0 normally, 1 when a
scenario is given and the telemetry shows two vehicles closer than its D_safe, or a setpoint the
ground station sent breaks the scenario's rules (:func:`gcs.flight_log.audit_setpoints`), 2 for
bad input (a missing file, not a .tlog, a bad scenario: one ``error:`` line).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import TYPE_CHECKING, Any, Optional

import typer

if TYPE_CHECKING:
    from gcs.flight_log import FlightLog, FlightMetrics


def replay(
    log: Path = typer.Argument(..., help="A .tlog file: ours, MAVProxy's or QGroundControl's."),
    scenario: Optional[str] = typer.Option(
        None, "--scenario", "-s",
        help="A scenario .toml (or shipped name): its site frames the positions, its slots, "
             "error_tolerance and d_safe judge the flight (its N vehicles are systems 1..N).",
    ),
    as_json: bool = typer.Option(False, "--json", help="Print one JSON document instead of the report."),
) -> None:
    """Replay a .tlog: who was on the link, what happened, and the metrics from its telemetry.

    Prints the systems (ids, message counts, rates), a timeline of modes, arming, commands and
    their acks, setpoints and STATUSTEXTs, and the metrics recomputed from GLOBAL_POSITION_INT
    alone: the least separation of any two vehicles (which pair, when) and, with --scenario,
    D_safe breaches, time to formation and the final formation error.

    With --scenario, every setpoint a ground station sent is audited too: finite, addressed to
    one of the scenario's vehicles, inside its input bounds and its geofence (state_bounds).

    Exit code 1 when --scenario is given and its D_safe was broken or a setpoint broke a rule,
    2 on bad input.
    """
    from gcs.flight_log import audit_setpoints, flight_metrics, flight_summary, load_flight

    sc = None
    if scenario is not None:
        from gcs.scenario import load_scenario

        sc = load_scenario(scenario)
    flight = load_flight(log)
    metrics = flight_metrics(flight, sc)
    audit = audit_setpoints(flight, sc) if sc is not None else None
    if as_json:
        typer.echo(json.dumps(flight_summary(flight, metrics) | {"scenario": sc.name if sc else None,
                                                                 "setpoint_audit": audit.to_dict() if audit else None},
                              indent=1, default=_json_default))
    else:
        _print_report(flight, metrics, sc)
        if audit is not None:
            _print_audit(audit)
    failed = False
    if sc is not None and metrics.broke_d_safe:
        worst = min(metrics.breaches, key=lambda b: b.least)
        typer.echo(f"D_safe {metrics.d_safe:g} m broken {len(metrics.breaches)} time(s): least "
                   f"{worst.least:.3f} m between systems {worst.pair[0]} and {worst.pair[1]} at {worst.time:.2f} s",
                   err=True)
        failed = True
    if audit is not None and not audit.ok:
        typer.echo(f"setpoint audit: {audit.describe()}", err=True)
        failed = True
    if failed:
        raise typer.Exit(1)


_STATE_KINDS = ("mode", "arming", "status")


def _json_default(o: Any) -> Any:
    import numpy as np

    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, (set, tuple)):
        return list(o)
    if isinstance(o, Path):
        return str(o)
    raise TypeError(f"not JSON: {type(o).__name__}")


def _print_report(flight: "FlightLog", m: "FlightMetrics", sc: Any) -> None:
    from datetime import datetime, timezone

    from rich.table import Table

    from .common import stdout_console

    out = stdout_console()
    say = lambda text="": out.print(text, highlight=False, markup=False, soft_wrap=True)  # noqa: E731
    s = flight.stats
    when = datetime.fromtimestamp(flight.t0, tz=timezone.utc).strftime("%Y-%m-%d %H:%M:%S UTC")
    read = [f"{s.messages} messages over {flight.duration:.1f} s from {when}"]
    if s.bad_frames:
        read.append(f"{s.bad_frames} stretch(es) of garbage skipped ({s.bad_bytes} bytes)")
    if s.unknown:
        read.append(f"{s.unknown} frame(s) of unknown message ids skipped")
    if s.truncated:
        read.append(f"cut short inside its last record ({s.truncated_bytes} bytes): replayed up to the cut")
    say(f"{flight.path}: " + "; ".join(read))

    table = Table(title="Systems")
    for col in ("system", "role", "type", "components", "messages", "seen (s)", "HEARTBEAT Hz", "positions", "positions Hz"):
        table.add_column(col, justify="left" if col in ("role", "type") else "right")
    for v in flight.systems.values():
        kind = " ".join(x for x in (v.vehicle_type, v.autopilot) if x) or "-"
        pos = v.counts.get("GLOBAL_POSITION_INT", 0)
        table.add_row(str(v.system), v.role, kind, ",".join(map(str, v.components)), str(v.messages),
                      f"{v.first:.1f}-{v.last:.1f}", f"{v.rates.get('HEARTBEAT', 0.0):.2f}", str(pos),
                      f"{v.rates.get('GLOBAL_POSITION_INT', 0.0):.2f}")
    out.print(table)

    say()
    say("Timeline (s since the first message)")
    width = max((len(e.who) for e in flight.events), default=1)
    lines: list[tuple[float, str, str, str]] = []
    for e in flight.events:
        last = lines[-1] if lines else None
        if last and e.kind in _STATE_KINDS and last[2] == "state" and last[0] == e.t and last[1] == e.who:
            lines[-1] = (e.t, e.who, "state", f"{last[3]}, {e.text}")  # one HEARTBEAT's changes on one line
        else:
            lines.append((e.t, e.who, "state" if e.kind in _STATE_KINDS else e.kind, e.text))
    for t, who, kind, text in lines:
        say(f"{t:9.2f}  {who:>{width}}  {kind:9s}  {text}")

    say()
    say(f"Metrics from GLOBAL_POSITION_INT alone, in the {m.frame}")
    if not m.vehicles:
        say("  no positions in the log (no GLOBAL_POSITION_INT from a vehicle's autopilot)")
        return
    for v in m.vehicles:
        say(f"  system {v.system}: {v.fixes} fixes, {v.rate:.2f} Hz, {v.first:.1f}-{v.last:.1f} s, "
            f"largest gap {v.max_gap:.2f} s")
    if flight.dropped_fixes:
        say(f"  {flight.dropped_fixes} GLOBAL_POSITION_INT left out (no position yet, or logged twice)")
    if m.least_separation is None:
        say("  least separation: fewer than two vehicles known at the same time")
    else:
        say(f"  least separation: {m.least_separation:.3f} m between systems {m.pair[0]} and {m.pair[1]} "
            f"at {m.time:.2f} s")
    if sc is None:
        return
    if m.d_safe is None:
        say("  D_safe: none (the scenario's collisions are off)")
    elif not m.breaches:
        say(f"  D_safe {m.d_safe:g} m: never broken")
    else:
        say(f"  D_safe {m.d_safe:g} m: BROKEN {len(m.breaches)} time(s)")
        for b in m.breaches:
            say(f"    systems {b.pair[0]} and {b.pair[1]}: {b.start:.2f}-{b.end:.2f} s, least {b.least:.3f} m "
                f"at {b.time:.2f} s")
    counted = ", ".join(map(str, m.systems)) or "none"
    say(f"  formation ({sc.name}, {sc.n_vehicles} vehicles = systems {counted}"
        + (f"; no positions from {', '.join(map(str, m.missing))}" if m.missing else "") + ")")
    if not m.systems:
        return
    slots = ", ".join(f"{k}→{v}" for k, v in m.assignment.items())
    say(f"    final positions assigned to slots (system→slot): {slots}")
    if m.formation_time is None:
        say(f"    not reached: the RMS slot error never stayed below {m.error_tolerance:g} m")
    else:
        say(f"    reached at {m.formation_time:.2f} s: {m.time_to_formation:.2f} s after the {m.start_reason} "
            f"({m.start_time:.2f} s); RMS slot error below {m.error_tolerance:g} m from then on")
    say(f"    final error: RMS {m.final_error_rms:.3f} m, max {m.final_error_max:.3f} m")


def _print_audit(audit: Any) -> None:
    from .common import stdout_console

    out = stdout_console()
    say = lambda text="": out.print(text, highlight=False, markup=False, soft_wrap=True)  # noqa: E731
    say()
    say("Setpoints the ground station sent (finite, addressed to the scenario's vehicles, input bounds, geofence)")
    say(f"  {audit.describe()}")
    if audit.checked:
        counts = ", ".join(f"{n} {k}" for k, n in audit.by_message.items())
        bounds = f"speed <= {audit.speed_limit:g} m/s"
        if audit.by_message.get("SET_ATTITUDE_TARGET"):
            import math

            bounds += (f", roll in [{math.degrees(audit.roll_bounds[0]):g}, {math.degrees(audit.roll_bounds[1]):g}] deg, "
                       f"pitch in [{math.degrees(audit.pitch_bounds[0]):g}, {math.degrees(audit.pitch_bounds[1]):g}] deg")
        fence = ("no geofence" if audit.state_bounds is None else
                 "geofence " + " ".join(f"{a} [{lo:g}, {hi:g}]" for a, (lo, hi) in zip("xyz", audit.state_bounds)))
        say(f"  {counts}; {bounds}; {fence}")
    for v in audit.examples:
        say(f"  {v.t:9.2f}  {v.sender} → {v.target}  {v.kind:10s}  {v.message}: {v.reason}")
