"""What a flight writes next to its .tlog: the per-horizon CSV, ``report.json`` and
``report.md``. The safety and timing figures in the report come from two sources, side by side:
the ground station's own live watch (:class:`~gcs.station.mission.FlightOutcome`) and the
independent recomputation from the .tlog alone (:mod:`gcs.flight_log`), which is the one the
verdict trusts."""

from __future__ import annotations

import json
import math
from dataclasses import asdict
from pathlib import Path
from typing import Any

from gcs.simulation_report import _atomic_write, _write_csv, versions

from .mission import FlightOutcome, HorizonRow

HORIZON_FIELDS = [f for f in HorizonRow.__dataclass_fields__]


def write_horizons_csv(rows: list[HorizonRow], path: Path) -> Path:
    return _write_csv(path, HORIZON_FIELDS, ([getattr(r, f) for f in HORIZON_FIELDS] for r in rows))


def _finite(x: Any) -> Any:
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x


LINK_COUNTS = ("datagrams_in", "messages_in", "bad", "truncated", "unknown", "datagrams_out", "messages_out",
               "send_errors", "unroutable", "refused", "closed", "forward_errors")
"""The link's counters a report shows (``Link.stats``), in this order."""


def link_report(link: Any, systems: list[int], ignored: dict[int, int] | None = None,
                addressed: dict[int, dict[str, int]] | None = None) -> dict[str, Any]:
    """What the link met: datagrams and messages in and out, bad bytes, cut frames, unknown
    message ids (by id), systems outside the scenario (by id: every message the link decoded from
    them, and the telemetry records the ground station ignored), send errors; ``addressed``:
    what the .tlog shows the station sent to systems outside the scenario
    (:func:`gcs.flight_log.addressed_outside`)."""
    stats = getattr(link, "stats", {}) or {}
    sources = getattr(link, "sources", {}) or {}
    members = set(int(s) for s in systems)
    out: dict[str, Any] = {k: int(stats.get(k, 0)) for k in LINK_COUNTS}
    out["unknown_ids"] = {str(k): int(v) for k, v in sorted((getattr(link, "unknown_ids", {}) or {}).items())}
    out["foreign_systems"] = {str(k): int(v) for k, v in sorted(sources.items()) if int(k) not in members}
    out["ignored_by_station"] = {str(k): int(v) for k, v in sorted((ignored or {}).items())}
    out["sent_to_foreign"] = None if addressed is None else {str(k): dict(v) for k, v in addressed.items()}
    return out


def report_dict(outcome: FlightOutcome, context: dict[str, Any], metrics: dict[str, Any] | None,
                link: dict[str, Any] | None = None, audit: dict[str, Any] | None = None) -> dict[str, Any]:
    out: dict[str, Any] = dict(context)
    out.update({
        "ok": outcome.ok and (metrics is None or not metrics.get("breaches")) and (audit is None or bool(audit.get("ok")))
              and not (link or {}).get("sent_to_foreign"),
        "reached": outcome.reached,
        "failure": outcome.failure,
        "time_to_formation_s": outcome.time_to_formation,
        "least_separation_live_m": _finite(outcome.least_separation),
        "least_pair_live": outcome.least_pair,
        "breaches_live": outcome.breaches[:20],
        "breach_count_live": len(outcome.breaches),
        "plans_refused": outcome.plans_refused,
        "breach_episodes_live": outcome.breach_episodes,
        "gate_interventions": outcome.gate_interventions,
        "gate_unsafe": outcome.gate_unsafe,
        "deadlocks": outcome.deadlocks,
        "vehicles_lost": [{"t": round(t, 3), "system": s} for t, s in outcome.losses],
        "vehicles_joined": [{"t": round(t, 3), "system": s} for t, s in outcome.joins],
        "final_members": outcome.final_members,
        "horizons": len(outcome.rows),
        "setpoints_sent": outcome.setpoints_sent,
        "assignment_slots_1based": None if outcome.assignment is None else [int(s) + 1 for s in outcome.assignment],
        "events": [{"t": round(t, 3), "text": text} for t, text in outcome.events],
        "from_tlog": metrics,
        "setpoint_audit": audit,
        "link": link,
        "versions": versions(),
    })
    return out


def write_report(folder: Path, outcome: FlightOutcome, context: dict[str, Any],
                 metrics: dict[str, Any] | None, link: dict[str, Any] | None = None,
                 audit: dict[str, Any] | None = None) -> dict[str, Any]:
    """``report.json`` and ``report.md`` in ``folder``; returns the report's dict. ``link``:
    :func:`link_report`; ``audit``: :meth:`gcs.flight_log.SetpointAudit.to_dict` (a violation
    makes the verdict FAILED)."""
    data = report_dict(outcome, context, metrics, link, audit)
    _atomic_write(folder / "report.json", lambda fh: fh.write(json.dumps(data, indent=1, default=_json_default) + "\n"))
    _atomic_write(folder / "report.md", lambda fh: fh.write(report_markdown(data)))
    return data


def _json_default(x: Any) -> Any:
    if hasattr(x, "tolist"):
        return x.tolist()
    if hasattr(x, "__dataclass_fields__"):
        return asdict(x)
    return str(x)


def report_markdown(d: dict[str, Any]) -> str:
    m = d.get("from_tlog") or {}
    lines = [
        f"# Flight report: {d.get('scenario')}",
        "",
        f"- verdict: **{'OK' if d['ok'] else 'FAILED'}**" + (f" ({d['failure']})" if d.get("failure") else ""),
        f"- formation reached: {'yes' if d['reached'] else 'no'}"
        + (f", {d['time_to_formation_s']:.2f} s after the reconfiguration began" if d.get("time_to_formation_s") is not None else ""),
    ]
    if m:
        lines.append(f"- least separation from the .tlog: {_fmt(m.get('least_separation'))} m "
                     f"(vehicles {m.get('pair')}, D_safe {d.get('d_safe')} m)")
        if m.get("time_to_formation") is not None:
            lines.append(f"- time to formation from the .tlog: {m['time_to_formation']:.2f} s")
        if m.get("final_error_rms") is not None:
            lines.append(f"- final formation error from the .tlog: RMS {m['final_error_rms']:.3f} m, max {m['final_error_max']:.3f} m")
        for b in (m.get("breaches") or [])[:10]:
            lines.append(f"- SAFETY BREACH (tlog): vehicles {b['pair']} {b['least']:.3f} m apart at t = {b['time']:.2f} s")
    lines += [
        f"- least separation seen live: {_fmt(d.get('least_separation_live_m'))} m (vehicles {d.get('least_pair_live')})",
        f"- horizons: {d['horizons']}, optimizer plans refused by its own check: {d['plans_refused']}",
        f"- setpoint sets the safety gate changed before sending: {d.get('gate_interventions', 0)}"
        f" (of which it could not make safe: {d.get('gate_unsafe', 0)})",
        f"- deadlocks resolved: {len(d.get('deadlocks') or [])}"
        + "".join(f"\n  - {text}" for text in d.get("deadlocks") or []),
    ]
    for ep in d.get("breach_episodes_live") or []:
        a, b = ep["vehicles"]
        lines.append(f"- SAFETY BREACH (live): vehicles {a} and {b} under D_safe {ep['d_safe_m']:g} m from "
                     f"t = {ep['start_s']:.2f} s to {ep['end_s']:.2f} s, least {ep['least_m']:.3f} m at {ep['time_s']:.2f} s")
    lines += [
        f"- vehicles lost: {_when(d['vehicles_lost'])}; joined late: {_when(d['vehicles_joined'])}",
        f"- setpoints sent per vehicle: {d['setpoints_sent']}",
    ]
    lines += _audit_markdown(d.get("setpoint_audit"))
    lines += _link_markdown(d.get("link"))
    lines += [
        "",
        "## Events",
        "",
    ]
    lines += [f"- {e['t']:8.2f} s  {e['text']}" for e in d["events"]]
    return "\n".join(lines) + "\n"


def _when(entries: list[dict[str, Any]]) -> str:
    return ", ".join(f"{e['system']} at {e['t']:.2f} s" for e in entries) or "none"


def _fmt(x: Any) -> str:
    return "n/a" if x is None else f"{x:.3f}"


def _audit_markdown(a: dict[str, Any] | None) -> list[str]:
    if not a:
        return []
    if a["ok"]:
        fence = "no geofence to check" if a.get("state_bounds") is None else "inside the geofence (state_bounds)"
        text = (f"- setpoint audit (.tlog): all {a['checked']} setpoints finite, addressed to a vehicle of the "
                f"scenario, within the input bounds, {fence}")
        if a.get("geofence_unchecked"):
            text += f"; {a['geofence_unchecked']} not judged against the geofence"
        return [text]
    broken = ", ".join(f"{n} {k}" for k, n in a["violations"].items() if n)
    lines = [f"- SETPOINT AUDIT FAILED (.tlog): {broken} of {a['checked']} setpoints"]
    lines += [f"  - {v['t']:.2f} s {v['message']} {v['sender']} → {v['target']}: {v['kind']}: {v['reason']}"
              for v in a.get("examples", [])[:10]]
    return lines


def _link_markdown(k: dict[str, Any] | None) -> list[str]:
    if not k:
        return []
    lines = ["", "## Link", "",
             f"- in: {k['datagrams_in']} datagrams, {k['messages_in']} messages; out: {k['datagrams_out']} datagrams, "
             f"{k['messages_out']} messages",
             f"- bad input: {k['bad']} stretch(es) of bad bytes (not MAVLink, bad CRC or length), "
             f"{k['truncated']} datagram(s) ending inside a frame, {k['unknown']} frame(s) of unknown message ids"
             + (f" (by id: {k['unknown_ids']})" if k.get("unknown_ids") else "")]
    foreign = k.get("foreign_systems") or {}
    sent = k.get("sent_to_foreign")
    heard = ", ".join(f"{s} ({n} messages)" for s, n in foreign.items()) or "none"
    lines.append(f"- systems outside the scenario heard: {heard}" + (": ignored" if foreign else ""))
    if sent:
        lines.append("- MESSAGES SENT TO SYSTEMS OUTSIDE THE SCENARIO (.tlog): "
                     + "; ".join(f"{s}: {dict(v)}" for s, v in sent.items()))
    elif sent is not None:
        lines.append("- messages sent to systems outside the scenario (.tlog): none")
    lines.append(f"- send errors: {k['send_errors']}, unroutable: {k['unroutable']}, refused: {k['refused']}")
    return lines
