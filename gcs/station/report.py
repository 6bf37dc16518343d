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


def report_dict(outcome: FlightOutcome, context: dict[str, Any], metrics: dict[str, Any] | None) -> dict[str, Any]:
    out: dict[str, Any] = dict(context)
    out.update({
        "ok": outcome.ok and (metrics is None or not metrics.get("breaches")),
        "reached": outcome.reached,
        "failure": outcome.failure,
        "time_to_formation_s": outcome.time_to_formation,
        "least_separation_live_m": _finite(outcome.least_separation),
        "least_pair_live": outcome.least_pair,
        "breaches_live": outcome.breaches[:20],
        "breach_count_live": len(outcome.breaches),
        "plans_refused": outcome.plans_refused,
        "vehicles_lost": [{"t": round(t, 3), "system": s} for t, s in outcome.losses],
        "vehicles_joined": [{"t": round(t, 3), "system": s} for t, s in outcome.joins],
        "final_members": outcome.final_members,
        "horizons": len(outcome.rows),
        "setpoints_sent": outcome.setpoints_sent,
        "assignment_slots_1based": None if outcome.assignment is None else [int(s) + 1 for s in outcome.assignment],
        "events": [{"t": round(t, 3), "text": text} for t, text in outcome.events],
        "from_tlog": metrics,
        "versions": versions(),
    })
    return out


def write_report(folder: Path, outcome: FlightOutcome, context: dict[str, Any],
                 metrics: dict[str, Any] | None) -> dict[str, Any]:
    """``report.json`` and ``report.md`` in ``folder``; returns the report's dict."""
    data = report_dict(outcome, context, metrics)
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
        f"- horizons: {d['horizons']}, plans refused by the safety check: {d['plans_refused']}",
        f"- vehicles lost: {_when(d['vehicles_lost'])}; joined late: {_when(d['vehicles_joined'])}",
        f"- setpoints sent per vehicle: {d['setpoints_sent']}",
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
