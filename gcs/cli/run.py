"""``formation run``, ``formation connect`` and ``formation sim``: the ground station over MAVLink.

* ``run [SCENARIO]``: the main job. Starts the simulated vehicles on loopback (homes under the
  scenario's starts), the ground station against them, flies the reconfiguration, writes
  ``flight.tlog``, ``horizons.csv``, ``report.json``/``report.md`` and the figures.
* ``connect URL --scenario S``: the ground station alone, against vehicles already running
  (ours, ArduPilot SITL, real copters).
* ``sim``: the simulated vehicles alone.

Output folders: a flight cannot be made again, so a command never replaces an earlier one. When
``--out`` (or the default ``results/run-<scenario>/``, ``results/connect-<scenario>/``) already
holds a flight's files, the new one goes into the first free numbered sibling, ``FOLDER-2``,
``FOLDER-3``, ...; ``--overwrite`` replaces the earlier files instead, and only once the link is
open. Nothing is written before the link is open: a start that fails (a port in use) leaves
every file as it was and takes away the folder it made.

Ports: ``run`` starts its own vehicles, so its ground station takes a free UDP port on
127.0.0.1 unless ``--port`` names one; 14550, where MAVProxy and QGroundControl listen, stays
theirs. ``connect`` listens where its URL says (by convention ``udpin:127.0.0.1:14550``); a port
in use is one ``error:`` line saying who most likely holds it and what to do.

Exit codes: 0 the formation was reached with no D_safe breach; 1 not reached, a vehicle not
ready or lost, or a breach; 2 bad input; 130 interrupted by Ctrl-C (SIGINT), 143 by SIGTERM.

Interrupted, the ground station first does what ``--on-interrupt`` says: ``hold`` (zero
velocity to every vehicle for half a second, then no more setpoints: they hover on their
guided timeout) or ``land`` (LAND to every vehicle, then it waits until those it hears have
disarmed; a second Ctrl-C stops the wait). The .tlog is flushed frame by frame as the run goes,
and the report is written whatever ended the run (an interrupt, a failure, an internal error).
"""

from __future__ import annotations

import errno
import math
import os
import signal
import socket
import sys
import time
from pathlib import Path
from typing import Optional

import typer

from gcs.errors import UserError

from .common import make_output_folder, new_results_folder, remove_if_empty, stdout_console

DEFAULT_SCENARIO = "table10-line-to-circle-9"
NO_GATE_VARIABLE = "FORMATION_TEST_NO_SAFETY_GATE"
"""Set to 1 (tests only) to send the planner's setpoints without the safety gate, so that a test
can show the live breach watch, the report's verdict and exit 1 on a real breach."""
ON_INTERRUPT = ("hold", "land")
LAND_TIMEOUT = 120.0
"""Seconds (of the run's clock) an interrupted run waits for its vehicles to land and disarm."""
HOLD_TIME = 0.5
"""Seconds of zero-velocity setpoints an interrupted run sends before it goes silent."""
STATION_FILES = ("flight.tlog", "horizons.csv", "report.json", "report.md", "flight_paths.png", "flight_separation.png")
"""What the ground station writes in its output folder (the figures: :data:`gcs.station.figures.FIGURES`)."""
RUN_FILES = STATION_FILES + ("homes.json", "vehicles.log", "relay.log", "relay.json", "relay.tlog")
"""What ``formation run`` writes there: the station's files, the simulator's and the lossy link's."""
BUSY_PORT = ("UDP port {port} on {host} is in use, most likely by another ground station (MAVProxy, "
             "QGroundControl, or another formation run or connect)")
"""What a bind that failed with EADDRINUSE most likely means, for the error line."""


class OutputFolder:
    """Where a flight's files go: ``path``; ``created`` when this command made it (a start that
    fails takes it away again); ``kept`` the folder asked for when it holds an earlier flight;
    ``replace`` the files to remove there once the link is open (with ``--overwrite``)."""

    def __init__(self, requested: Path, files: tuple[str, ...], overwrite: bool) -> None:
        self.kept: Optional[Path] = None
        self.replace: tuple[str, ...] = files if overwrite else ()
        if overwrite:
            self.created = not requested.is_dir()
            make_output_folder(requested)
            self.path = requested
        else:
            self.path, self.created = new_results_folder(requested, files)
            if self.path != requested:
                self.kept = requested

    def link_failed(self) -> None:
        if self.created:
            remove_if_empty(self.path)

    def link_open(self) -> None:
        for name in self.replace:
            try:
                (self.path / name).unlink(missing_ok=True)
            except IsADirectoryError:  # writing it will fail with a line naming it
                pass


def _busy_udpin(urls: list[str]):
    """The first ``udpin`` URL whose port is taken (the one that made opening the link fail)."""
    from mavlink_bridge.link import parse_url

    udpin = [u for u in map(parse_url, urls) if u.kind == "udpin"]
    for u in udpin:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            try:
                s.bind((u.host, u.port))
            except OSError as exc:
                if exc.errno == errno.EADDRINUSE:
                    return u
    return udpin[0] if len(udpin) == 1 else None


def _connect_busy_line(url) -> str:
    other = 14551 if url.port != 14551 else 14560
    return (f"cannot open {url}: " + BUSY_PORT.format(port=url.port, host=url.host)
            + f": close it, or listen on another port that the vehicles send to (udpin:{url.host}:{other}; "
            f"MAVProxy can pass them on with --out udp:{url.host}:{other})")


def _run_busy_line(url) -> str:
    return (f"--port {url.port}: " + BUSY_PORT.format(port=url.port, host=url.host)
            + ": close it, pass another --port, or leave --port out (run then takes a free port)")


def _options(speedup: float, encoder: str, land: bool, tolerance: Optional[float], max_horizons: Optional[int],
             ready_timeout: float, no_stage: bool, *, lost_after: float = 3.0, min_vehicles: Optional[int] = None,
             discover_timeout: float = 30.0):
    from gcs.station.mission import StationOptions

    if not lost_after > 0:
        raise UserError(f"--lost-after must be a positive number of seconds, got {lost_after:g}")
    if min_vehicles is not None and min_vehicles < 1:
        raise UserError(f"--min-vehicles must be at least 1, got {min_vehicles}")
    if not discover_timeout > 0:
        raise UserError(f"--discover-timeout must be a positive number of seconds, got {discover_timeout:g}")

    if encoder not in ("velocity", "attitude"):
        raise UserError(f"--encoder must be velocity or attitude, got {encoder!r}")
    if not speedup > 0:
        raise UserError(f"--speedup must be positive, got {speedup:g}")
    if tolerance is not None and not tolerance > 0:
        raise UserError(f"--tolerance must be a positive number of metres, got {tolerance:g}")
    if max_horizons is not None and max_horizons < 1:
        raise UserError(f"--max-horizons must be at least 1, got {max_horizons}")
    if not ready_timeout >= 0:
        raise UserError(f"--ready-timeout must be a non-negative number of seconds, got {ready_timeout:g}")
    gate = os.environ.get(NO_GATE_VARIABLE) != "1"
    if not gate:
        print(f"WARNING: {NO_GATE_VARIABLE}=1: the safety gate is OFF (for tests that must see a breach; "
              "never fly real vehicles like this)", file=sys.stderr)
    return StationOptions(encoder=encoder, land=land, tolerance=tolerance, max_horizons=max_horizons,
                          ready_timeout=ready_timeout, stage=not no_stage, lost_after=lost_after,
                          min_vehicles=min_vehicles, discover_timeout=discover_timeout, gate=gate)


def _check_arm_delay(arm_delay: Optional[float]) -> None:
    if arm_delay is not None and not arm_delay >= 0:
        raise UserError(f"--arm-delay must be a non-negative number of seconds, got {arm_delay:g}")


def _weather(wind: str, noise: float) -> list[str]:
    """vehicle_sim's --wind/--noise arguments for ``formation run``/``sim`` (UserError on bad input)."""
    try:
        w = [float(t) for t in wind.split(",")]
    except ValueError:
        w = []
    if len(w) != 3 or not all(math.isfinite(v) for v in w):
        raise UserError(f"--wind must be N,E,D in m/s (three numbers), got {wind!r}")
    if not (math.isfinite(noise) and noise >= 0):
        raise UserError(f"--noise must be a number of metres >= 0, got {noise}")
    return ["--wind", ",".join(repr(v) for v in w), "--noise", repr(float(noise))]


def _check_on_interrupt(on_interrupt: str) -> str:
    if on_interrupt not in ON_INTERRUPT:
        raise UserError(f"--on-interrupt must be hold or land, got {on_interrupt!r}")
    return on_interrupt


class _Terminated(KeyboardInterrupt):
    """SIGTERM, taken like Ctrl-C."""


def _raise_terminated(signum, frame) -> None:
    raise _Terminated()


def _after_interrupt(station, action: str) -> str:
    """Hold or land the fleet once the operator interrupted the run; what was done, one phrase."""
    from mavlink_bridge import commands
    from mavlink_bridge.dialect import LAND

    if action == "hold":
        station.stop_all()
        station.pump(HOLD_TIME)
        station.stop_streaming()
        station.event("interrupted: holding (zero velocity sent, then no more setpoints: the vehicles hover "
                      "on their guided timeout)")
        return "held"
    station.stop_streaming()
    station.tracker.pending.clear()  # nothing of the interrupted phase is sent again
    station.tracker.queued.clear()
    now = station.clock.now()
    for s in station.systems:
        station.tracker.send(s, commands.set_mode(LAND), now)
    station.event("interrupted: landing every vehicle (interrupt again to stop waiting)")
    flying = lambda: [s for s in station.fleet.heard(station.clock.now()) if station.fleet.vehicles[s].armed]  # noqa: E731
    try:
        landed = station.wait_until(lambda: not flying(), LAND_TIMEOUT)
    except KeyboardInterrupt:
        station.event(f"interrupted again: stopped waiting; vehicles {', '.join(map(str, flying())) or 'none'} "
                      "still armed (in LAND)")
        return "landing (not awaited)"
    if landed:
        station.event("all vehicles landed and disarmed")
        return "landed"
    station.event(f"vehicles {', '.join(map(str, flying()))} still armed {LAND_TIMEOUT:g} s after LAND")
    return "landing (not every vehicle disarmed)"


def _fly(link_urls: list[str], scenario, systems: list[int], out: OutputFolder, options, speedup: float, quiet: bool,
         forward: Optional[str], context: dict, signing=None, before=None, after=None, on_interrupt: str = "hold",
         busy_line=_connect_busy_line) -> int:
    """Run the ground station on ``link_urls`` and write every output in ``out.path``; the exit code.
    Nothing is written before the link is open (a port in use: ``busy_line(url)`` is the error).
    ``before(link)`` runs once it is; ``after()``, called once the link is closed, returns more
    entries for the report; ``on_interrupt``: ``hold`` or ``land`` the fleet on Ctrl-C or SIGTERM."""
    from gcs.flight_log import audit_setpoints, flight_metrics, load_flight, setpoint_rates
    from gcs.station.clock import Clock
    from gcs.station.mission import GroundStation
    from gcs.station.report import link_report, write_horizons_csv, write_report
    from mavlink_bridge.link import Link, open_link
    from mavlink_bridge.tlog import TlogWriter

    link_url = " ".join(link_urls)
    console = stdout_console()
    err = typer.echo
    folder = out.path
    tlog_path = folder / "flight.tlog"
    clock = Clock(speedup)
    try:
        link = open_link(link_urls, clock=clock.now, forward=forward, signing=signing)
    except OSError as exc:
        out.link_failed()
        busy = _busy_udpin(link_urls) if exc.errno == errno.EADDRINUSE else None
        if busy is not None:
            raise UserError(busy_line(busy)) from None
        raise UserError(f"cannot open {link_url}: {exc.strerror or exc}") from None
    except BaseException:
        out.link_failed()
        raise
    if isinstance(link, Link):
        link_url = str(link.url)  # with udpin port 0: the port it was given
    try:  # only now is anything of an earlier flight replaced (--overwrite)
        out.link_open()
        tlog = TlogWriter(tlog_path, append=False)
    except BaseException:
        link.close()
        raise
    for one in getattr(link, "links", [link]):
        one.tlog = tlog
    if out.kept is not None and not quiet:
        console.print(f"{out.kept}/ holds an earlier flight, which is kept: this one goes into {folder}/",
                      highlight=False)

    def on_event(t: float, text: str) -> None:
        if not quiet or text.startswith("SAFETY") or text.startswith("failed"):
            console.print(f"[{t:7.2f} s] {text}", highlight=False)

    def on_horizon(r) -> None:
        if not quiet:
            console.print(
                f"  {r.phase:<11} k={r.index:<3} t={r.time:6.2f} s  err rms {r.error_rms:7.3f} m max {r.error_max:7.3f} m"
                f"  sep {r.least_separation:6.2f} m  plan {r.planned_min_distance:6.2f} m  solve {1e3 * r.solve_time:6.1f} ms"
                f"  link {r.heard}/{len(systems)} age {r.fix_age_max:4.2f} s" + ("" if r.plan_sent else "  HOLD"),
                highlight=False,
            )

    live = None
    last_refresh = [0.0]

    def refresh() -> None:  # at most 4 times a wall-clock second: drawing must not starve the loop
        if live is not None and time.monotonic() - last_refresh[0] >= 0.25:
            live.update(FoldedTable(fleet_table(station)), refresh=True)  # folded, never cut
            last_refresh[0] = time.monotonic()

    def on_event_live(t: float, text: str) -> None:
        on_event(t, text)
        refresh()

    def on_horizon_live(r) -> None:
        on_horizon(r)
        refresh()

    station = GroundStation(link, scenario, systems, clock=clock, options=options,
                            on_event=on_event_live, on_horizon=on_horizon_live)
    interrupted: str | None = None
    crashed: BaseException | None = None
    context = dict(context, on_interrupt=on_interrupt)
    try:
        old_term = signal.signal(signal.SIGTERM, _raise_terminated)
    except ValueError:  # not the main thread: SIGTERM stays as it was
        old_term = None
    try:
        if before is not None:
            before(link)
        if console.is_terminal and not quiet:  # a live view of the fleet under the scrolling lines
            from rich.live import Live

            from gcs.station.live_view import fleet_table

            from .fit_tables import FoldedTable

            with Live(console=console, auto_refresh=False, transient=False) as live:
                outcome = station.fly()
        else:
            outcome = station.fly()
    except KeyboardInterrupt as exc:
        interrupted = "SIGTERM" if isinstance(exc, _Terminated) else "SIGINT"
        outcome = station.outcome
        try:
            done = _after_interrupt(station, on_interrupt)
        except KeyboardInterrupt:  # again, while holding: the report still gets written
            done = f"{on_interrupt} cut short by a second interrupt"
        except Exception as inner:  # the report matters more than the landing's bookkeeping
            done = f"{on_interrupt} failed: {inner!r}"
        outcome.failure = f"interrupted by the operator ({interrupted}): {done}"
        context["interrupted"] = {"signal": interrupted, "action": on_interrupt, "result": done}
    except Exception as exc:  # a bug: hold the fleet, write the report, then let it be seen
        crashed = exc
        outcome = station.outcome
        outcome.failure = f"internal error: {type(exc).__name__}: {exc}"
        try:
            station.stop_all()
            station.stop_streaming()
        except Exception:
            pass
    finally:
        if old_term is not None:
            signal.signal(signal.SIGTERM, old_term)
        link.close()
        tlog.close()
    extra = after() if after is not None else {}
    metrics = audit = addressed = None
    if tlog_path.exists() and tlog_path.stat().st_size > 0:
        try:
            flight = load_flight(tlog_path)
        except UserError as exc:  # nothing decodable yet: the report says so
            context["tlog_error"] = str(exc)
        else:
            # The formation is judged for the vehicles that ended in it (some may have been lost);
            # separation is judged for every vehicle in the log.
            m = flight_metrics(flight, scenario=scenario, systems=outcome.final_members or systems)
            metrics = m.to_dict()
            metrics["setpoint_rates"] = {str(k): v for k, v in setpoint_rates(flight).items()}
            audit = audit_setpoints(flight, scenario, systems)
            addressed = audit.sent_outside
    link_counts = link_report(link, systems, getattr(station.fleet, "ignored", None), addressed)
    context = dict(context, d_safe=scenario.controller.d_safe, systems=systems, speedup=speedup,
                   encoder=options.encoder, link=link_url, commands=dict(station.tracker.counts), **extra)
    write_horizons_csv(outcome.rows, folder / "horizons.csv")
    data = write_report(folder, outcome, context, metrics, link=link_counts,
                        audit=audit.to_dict() if audit is not None else None)
    try:
        from gcs.station.figures import write_flight_figures

        write_flight_figures(tlog_path, scenario, systems, folder)
    except Exception as exc:  # figures are a convenience; never lose the report for them
        console.print(f"figures not written: {exc}", highlight=False)
    breaches = (metrics or {}).get("breaches") or []
    for b in breaches[:10]:
        err(f"SAFETY BREACH (from the tlog): vehicles {b['pair'][0]} and {b['pair'][1]} {b['least']:.3f} m apart "
            f"at t = {b['time']:.2f} s (below D_safe from {b['start']:.2f} to {b['end']:.2f} s)", err=True)
    m = metrics or {}
    console.print(
        f"{scenario.name}: {'formation reached' if outcome.reached else 'formation NOT reached'}"
        + (f" in {outcome.time_to_formation:.2f} s" if outcome.time_to_formation is not None else "")
        + f"; least separation {_m(m.get('least_separation'))} m from the tlog (D_safe {scenario.controller.d_safe:g} m)"
        + f"; setpoints {_rate(m)} Hz per vehicle; results in {folder}/",
        highlight=False,
    )
    relay = extra.get("lossy_link")
    if relay:
        console.print("lossy link: " + "; ".join(
            f"{d} {relay[d]['received']} datagrams, {100 * relay[d]['loss_rate']:.1f} % dropped, "
            f"{relay[d]['duplicated']} duplicated, {relay[d]['out_of_order']} out of order" for d in ("up", "down"))
            + f"; commands {_commands(context['commands'])}", highlight=False)
    if audit is not None and not audit.ok:
        err(f"SETPOINT AUDIT (from the tlog): {audit.describe()}", err=True)
        for v in audit.examples[:10]:
            err(f"  {v.t:.2f} s {v.message} to {v.target}: {v.kind}: {v.reason}", err=True)
    note = _link_note(link_counts)
    if note:
        console.print(f"link: {note}", highlight=False)
    if crashed is not None:
        raise crashed
    if interrupted:
        err(f"error: {outcome.failure}", err=True)
        return 143 if interrupted == "SIGTERM" else 130
    if outcome.failure:
        err(f"error: {outcome.failure}", err=True)
        return 1
    return 0 if data["ok"] else 1


def _signing(key_file: Optional[Path]):
    """The ground station's signing (required) from ``--signing-key-file`` or FORMATION_SIGNING_KEY; None without a key."""
    from mavlink_bridge.signing import SigningConfig, load_secret

    try:
        secret = load_secret(key_file)
    except ValueError as exc:  # say which option (or variable) the key came from
        raise UserError(f"--signing-key-file: {exc}" if key_file is not None else str(exc)) from None
    return None if secret is None else SigningConfig(secret, require=True)


def _m(x) -> str:
    return "n/a" if x is None else f"{x:.3f}"


def _link_note(k: dict) -> str:
    """What the link met that was not the scenario's traffic, one line ('' when nothing)."""
    parts = [f"{k[key]} {what}" for key, what in (("bad", "bad stretch(es)"), ("truncated", "cut frame(s)"),
                                                  ("unknown", "unknown message id(s)"), ("send_errors", "send error(s)"))
             if k.get(key)]
    foreign = k.get("foreign_systems") or {}
    if foreign:
        parts.append("systems outside the scenario " + ", ".join(f"{s} ({n} messages)" for s, n in foreign.items())
                     + " ignored")
    if k.get("sent_to_foreign"):
        parts.append(f"MESSAGES SENT TO SYSTEMS OUTSIDE THE SCENARIO: {k['sent_to_foreign']}")
    return "; ".join(parts)


def _commands(counts: dict) -> str:
    return ", ".join(f"{counts.get(k, 0)} {k.replace('_', ' ')}" for k in ("sent", "resent", "accepted", "rejected", "given_up"))


def _link_settings(loss: float, delay: float, jitter: float, duplicate: float, reorder: float,
                   uplink: Optional[str], downlink: Optional[str]):
    """Both directions' :class:`~mavlink_bridge.relay.Impairment`, or None for a clean link."""
    from mavlink_bridge.relay import Impairment, settings_from_options

    try:
        both = Impairment(loss, delay, jitter, duplicate, reorder)
        settings = settings_from_options(both, uplink, downlink)
    except ValueError as exc:
        raise UserError(f"lossy link: {exc}") from None
    if all(imp.clean for imp in settings.values()) and uplink is None and downlink is None:
        return None
    return settings


def _rate(metrics: dict) -> str:
    """The slowest vehicle's setpoint rate in the tlog (Hz of the run's clock)."""
    rates = [r["rate"] for r in (metrics.get("setpoint_rates") or {}).values()]
    return f"{min(rates):.1f}" if rates else "n/a"


def run(
    scenario: str = typer.Argument(DEFAULT_SCENARIO, help="A scenario .toml file or a shipped scenario's name."),
    out: Optional[Path] = typer.Option(None, "--out", show_default="results/run-<scenario name>", help="Output folder (holding an earlier flight: the first free FOLDER-2, FOLDER-3, ...)."),
    overwrite: bool = typer.Option(False, "--overwrite", help="Replace an earlier flight in the output folder (once the link is open); without it that flight is kept and this one goes into FOLDER-2, FOLDER-3, ..."),
    speedup: float = typer.Option(1.0, "--speedup", help="Simulated seconds per wall-clock second (vehicles and ground station)."),
    port: Optional[int] = typer.Option(None, "--port", show_default="a free port", help="Ground-station UDP port on 127.0.0.1 (0: a free one, as by default; 14550 is MAVProxy's and QGroundControl's)."),
    arm_delay: Optional[float] = typer.Option(None, "--arm-delay", show_default="the simulator's", help="Seconds after boot before the simulated vehicles can arm (their EKF)."),
    encoder: str = typer.Option("velocity", "--encoder", help="velocity (SET_POSITION_TARGET_LOCAL_NED) or attitude (SET_ATTITUDE_TARGET)."),
    land: bool = typer.Option(False, "--land", help="Land the vehicles once the formation is reached."),
    tolerance: Optional[float] = typer.Option(None, "--tolerance", show_default="the scenario's error_tolerance", help="RMS formation error (m) that counts as reached."),
    max_horizons: Optional[int] = typer.Option(None, "--max-horizons", help="Give up after this many horizons of the reconfiguration."),
    forward: Optional[str] = typer.Option(None, "--forward", help="Copy all traffic to this udpout:HOST:PORT (QGroundControl, MAVProxy)."),
    signing_key_file: Optional[Path] = typer.Option(None, "--signing-key-file", show_default="$FORMATION_SIGNING_KEY if set", help="MAVLink 2 signing: a file (mode 600) with the shared passphrase or 64 hex digits; unsigned input is then refused."),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="Only the final line (and safety events)."),
    loss: float = typer.Option(0.0, "--loss", help="Lossy link, both directions: probability a datagram is dropped."),
    delay: float = typer.Option(0.0, "--delay", help="Lossy link: seconds (of the run) added to every datagram."),
    jitter: float = typer.Option(0.0, "--jitter", help="Lossy link: up to this many seconds more, uniform."),
    duplicate: float = typer.Option(0.0, "--duplicate", help="Lossy link: probability a datagram is sent twice."),
    reorder: float = typer.Option(0.0, "--reorder", help="Lossy link: probability a datagram swaps places with the next."),
    uplink: Optional[str] = typer.Option(None, "--uplink", help="Station → vehicles only, e.g. loss=0.3,jitter=0.05 (over the options above)."),
    downlink: Optional[str] = typer.Option(None, "--downlink", help="Vehicles → station only, e.g. loss=0.1,duplicate=0.05."),
    link_seed: Optional[int] = typer.Option(None, "--link-seed", show_default="the scenario's seed", help="Seed of the lossy link's draws."),
    on_interrupt: str = typer.Option("hold", "--on-interrupt", help="On Ctrl-C or SIGTERM: hold (zero velocity, then silence: they hover) or land every vehicle; the report is written either way."),
    wind: str = typer.Option("0,0,0", "--wind", help="Simulated wind N,E,D in m/s (the air's velocity), with seeded gusts of 15 % of it."),
    noise: float = typer.Option(0.0, "--noise", help="Simulated position-estimate error, metres one sigma (a GPS-like wander)."),
) -> None:
    """Fly SCENARIO with simulated vehicles over MAVLink: the main job (default: the paper's 9-UAV case).
    With any --loss/--delay/--jitter/--duplicate/--reorder/--uplink/--downlink, a lossy link
    (mavlink_bridge.relay) sits between the ground station and the vehicles; its counts go in
    report.json ("lossy_link") and relay.json, what it received in relay.tlog."""
    from gcs.scenario import load_scenario
    from gcs.station.launch import LossyLink, SimulatedVehicles, homes_under_starts

    sc = load_scenario(scenario)
    on_interrupt = _check_on_interrupt(on_interrupt)
    _check_arm_delay(arm_delay)
    weather = _weather(wind, noise)
    options = _options(speedup, encoder, land, tolerance, max_horizons, 120.0, False)
    link_settings = _link_settings(loss, delay, jitter, duplicate, reorder, uplink, downlink)
    if port is not None and not 0 <= port <= 65535:
        raise UserError(f"--port must be 0..65535, got {port}")
    signing = _signing(signing_key_file)
    output = OutputFolder(out if out is not None else Path("results") / f"run-{sc.name}", RUN_FILES, overwrite)
    folder = output.path
    systems = list(range(1, sc.n_vehicles + 1))
    relay = None
    vehicles = None
    context = {"scenario": sc.name, "command": "run", "vehicles": "simulated (vehicle_sim)",
               "signing": "required" if signing else "off"}
    if weather != _weather("0,0,0", 0.0):
        context["weather"] = f"wind {wind} m/s (N,E,D), position noise {noise:g} m"
    started = {}

    def start_vehicles(link) -> None:  # the link is open: the vehicles (or the lossy link) send to its port
        nonlocal vehicles, relay
        gcs_port = link.local_address[1]
        vehicles_port = gcs_port
        if link_settings is not None:
            relay = LossyLink(gcs_port, folder, up=link_settings["up"], down=link_settings["down"],
                              seed=sc.seed if link_seed is None else link_seed, time_scale=speedup)
            vehicles_port = relay.start()
        vehicles = SimulatedVehicles(homes_under_starts(sc), vehicles_port, folder, speedup=speedup,
                                     arm_delay=arm_delay, seed=sc.seed, signing=signing, extra=weather)
        vehicles.start()
        started["t"] = time.monotonic()

    def stop_relay() -> dict:
        if relay is None:
            return {}
        return {"lossy_link": relay.stop()}

    try:
        code = _fly([f"udpin:127.0.0.1:{port or 0}"], sc, systems, output, options, speedup, quiet, forward, context,
                    signing, before=start_vehicles, after=stop_relay, on_interrupt=on_interrupt, busy_line=_run_busy_line)
    finally:
        if vehicles is not None:
            vehicles.stop()
        if relay is not None:
            relay.stop()
    if code:
        raise typer.Exit(code)


def connect(
    urls: list[str] = typer.Argument(..., help="Where the vehicles are, one or more: udpin:127.0.0.1:14550 (they send to us), udpout:HOST:PORT, tcp:HOST:PORT."),
    scenario: str = typer.Option(DEFAULT_SCENARIO, "--scenario", help="The scenario to fly."),
    sysids: Optional[str] = typer.Option(None, "--sysids", show_default="1..N", help="Comma-separated system ids, vehicle 1 first."),
    out: Optional[Path] = typer.Option(None, "--out", show_default="results/connect-<scenario name>", help="Output folder (holding an earlier flight: the first free FOLDER-2, FOLDER-3, ...)."),
    overwrite: bool = typer.Option(False, "--overwrite", help="Replace an earlier flight in the output folder (once the link is open); without it that flight is kept and this one goes into FOLDER-2, FOLDER-3, ..."),
    speedup: float = typer.Option(1.0, "--speedup", help="Only for vehicles simulated faster than real time (SITL --speedup)."),
    encoder: str = typer.Option("velocity", "--encoder", help="velocity or attitude."),
    land: bool = typer.Option(False, "--land", help="Land the vehicles once the formation is reached."),
    tolerance: Optional[float] = typer.Option(None, "--tolerance", help="RMS formation error (m) that counts as reached."),
    max_horizons: Optional[int] = typer.Option(None, "--max-horizons", help="Give up after this many horizons."),
    ready_timeout: float = typer.Option(120.0, "--ready-timeout", help="Seconds to keep retrying a refused arm (SITL's EKF takes ~40 s)."),
    lost_after: float = typer.Option(3.0, "--lost-after", help="Seconds without a heartbeat before a vehicle is declared lost."),
    min_vehicles: Optional[int] = typer.Option(None, "--min-vehicles", show_default="all", help="Start with this many vehicles if the others are not heard within --discover-timeout; they join when heard."),
    discover_timeout: float = typer.Option(30.0, "--discover-timeout", help="Seconds to wait for the vehicles' heartbeats."),
    no_stage: bool = typer.Option(False, "--no-stage", help="Start the reconfiguration from where the vehicles are."),
    forward: Optional[str] = typer.Option(None, "--forward", help="Copy all traffic to this udpout:HOST:PORT."),
    signing_key_file: Optional[Path] = typer.Option(None, "--signing-key-file", show_default="$FORMATION_SIGNING_KEY if set", help="MAVLink 2 signing: a file (mode 600) with the shared passphrase or 64 hex digits; unsigned input is then refused."),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="Only the final line (and safety events)."),
    on_interrupt: str = typer.Option("hold", "--on-interrupt", help="On Ctrl-C or SIGTERM: hold (zero velocity, then silence: they hover) or land every vehicle; the report is written either way."),
) -> None:
    """The ground station alone, against vehicles already running (ours, ArduPilot SITL, real copters)."""
    from gcs.scenario import load_scenario
    from mavlink_bridge.link import parse_url

    sc = load_scenario(scenario)
    for url in urls:
        parse_url(url)
    on_interrupt = _check_on_interrupt(on_interrupt)
    options = _options(speedup, encoder, land, tolerance, max_horizons, ready_timeout, no_stage,
                       lost_after=lost_after, min_vehicles=min_vehicles, discover_timeout=discover_timeout)
    systems = _parse_sysids(sysids, sc.n_vehicles)
    signing = _signing(signing_key_file)
    output = OutputFolder(out if out is not None else Path("results") / f"connect-{sc.name}", STATION_FILES, overwrite)
    context = {"scenario": sc.name, "command": "connect", "vehicles": " ".join(urls),
               "signing": "required" if signing else "off"}
    code = _fly(list(urls), sc, systems, output, options, speedup, quiet, forward, context, signing, on_interrupt=on_interrupt)
    if code:
        raise typer.Exit(code)


def _parse_sysids(text: Optional[str], n: int) -> list[int]:
    if text is None:
        return list(range(1, n + 1))
    try:
        ids = [int(t) for t in text.split(",") if t.strip()]
    except ValueError:
        raise UserError(f"--sysids must be comma-separated integers, got {text!r}") from None
    if len(ids) != n or len(set(ids)) != n or not all(1 <= i <= 255 for i in ids):
        raise UserError(f"--sysids must name {n} distinct system ids in 1..255 (the scenario has {n} vehicles), got {text!r}")
    return ids


def sim(
    scenario: Optional[str] = typer.Option(None, "--scenario", help="Place one vehicle under each of this scenario's starts."),
    count: Optional[int] = typer.Option(None, "--count", help="Or this many vehicles on a line east of ArduPilot SITL's home."),
    out: str = typer.Option("127.0.0.1:14550", "--out", help="The ground station's HOST:PORT the vehicles send to."),
    speedup: float = typer.Option(1.0, "--speedup", help="Simulated seconds per wall-clock second."),
    arm_delay: Optional[float] = typer.Option(None, "--arm-delay", help="Seconds after boot before they can arm."),
    seed: int = typer.Option(0, "--seed", help="Seed of wind gusts and sensor noise."),
    wind: str = typer.Option("0,0,0", "--wind", help="Simulated wind N,E,D in m/s (the air's velocity), with seeded gusts of 15 % of it."),
    noise: float = typer.Option(0.0, "--noise", help="Simulated position-estimate error, metres one sigma (a GPS-like wander)."),
    signing_key_file: Optional[Path] = typer.Option(None, "--signing-key-file", show_default="$FORMATION_SIGNING_KEY if set", help="MAVLink 2 signing key file (mode 600): the vehicles sign and refuse unsigned input."),
) -> None:
    """The simulated vehicles alone (ports and ids printed); Ctrl-C stops them."""
    import subprocess

    if (scenario is None) == (count is None):
        raise UserError("give exactly one of --scenario S or --count N")
    _check_arm_delay(arm_delay)
    if seed < 0:
        raise UserError(f"--seed must be non-negative, got {seed}")
    args = [sys.executable, "-m", "vehicle_sim", "--out", out, "--speedup", repr(speedup), "--seed", str(seed),
            *_weather(wind, noise)]
    if _signing(signing_key_file) is not None:  # the path (or the inherited environment), never the key
        args += (["--signing-key-file", str(signing_key_file)] if signing_key_file is not None else []) + ["--require-signing"]
    if arm_delay is not None:
        args += ["--arm-delay", repr(arm_delay)]
    if scenario is not None:
        import json
        import tempfile

        from gcs.scenario import load_scenario
        from gcs.station.launch import homes_under_starts

        sc = load_scenario(scenario)
        homes = homes_under_starts(sc)
        fd, path = tempfile.mkstemp(prefix="formation-homes-", suffix=".json")
        with os.fdopen(fd, "w") as fh:
            json.dump(homes, fh)
        args += ["--count", str(len(homes)), "--homes", path]
    else:
        if count < 1:
            raise UserError(f"--count must be at least 1, got {count}")
        args += ["--count", str(count)]
    try:
        code = subprocess.call(args)
    except KeyboardInterrupt:
        code = 0
    if code:
        raise typer.Exit(code)
