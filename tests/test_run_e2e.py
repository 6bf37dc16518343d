"""End to end over real UDP on loopback: ``formation run`` in its own process starts 9 simulated
quadrotors, flies the paper's line-to-circle reconfiguration and writes its .tlog. The verdict
is recomputed from the .tlog by :mod:`gcs.flight_log`, which shares no bookkeeping with the
ground station: the formation reached, no pair ever closer than D_safe, every vehicle's
setpoints streamed at >= 10 Hz (the median gap a period, none longer than the beats a lossy
link may drop and the longest plan), every setpoint finite and addressed to a vehicle of the scenario.
"""

from __future__ import annotations

import csv
import json
import math
import subprocess
import sys

import numpy as np
import pytest

from gcs.flight_log import flight_metrics, load_flight
from gcs.scenario import load_scenario
from gcs.station.mission import StationOptions
from mavlink_bridge.tlog import read_tlog

NINE = "table10-line-to-circle-9"
SPEEDUP = 4.0


@pytest.fixture(scope="module", params=["velocity", "attitude"])
def nine_uav_flight(request, tmp_path_factory):
    """One flight per setpoint encoder: velocity (SET_POSITION_TARGET_LOCAL_NED) and attitude
    (SET_ATTITUDE_TARGET from the station's inner velocity loop)."""
    out = tmp_path_factory.mktemp(f"run-nine-{request.param}")
    cmd = [sys.executable, "-m", "gcs.cli", "run", NINE, "--out", str(out), "--speedup", str(SPEEDUP),
           "--port", "0", "--arm-delay", "3", "--quiet", "--encoder", request.param, "--max-horizons", "60"]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    out.joinpath("encoder").write_text(request.param)
    return out, proc


def test_run_exits_zero_and_says_so(nine_uav_flight) -> None:
    out, proc = nine_uav_flight
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    assert "formation reached" in proc.stdout
    report = json.loads((out / "report.json").read_text())
    assert report["ok"] and report["reached"]


def test_the_tlog_shows_the_formation_reached_and_d_safe_kept(nine_uav_flight) -> None:
    out, _ = nine_uav_flight
    sc = load_scenario(NINE)
    flight = load_flight(out / "flight.tlog")
    m = flight_metrics(flight, scenario=sc, systems=list(range(1, 10)))
    assert m.least_separation >= sc.controller.d_safe, m
    assert not m.breaches
    assert m.time_to_formation is not None and m.final_error_rms < sc.controller.error_tolerance


def test_every_vehicle_got_its_setpoints_at_ten_hertz_and_only_sane_ones(nine_uav_flight) -> None:
    out, _ = nine_uav_flight
    encoder = (out / "encoder").read_text()
    kind = "SET_POSITION_TARGET_LOCAL_NED" if encoder == "velocity" else "SET_ATTITUDE_TARGET"
    times: dict[int, list[float]] = {}
    for t, msg in read_tlog(out / "flight.tlog"):
        if msg.get_srcSystem() != 255 or msg.get_type() not in ("SET_POSITION_TARGET_LOCAL_NED", "SET_ATTITUDE_TARGET"):
            continue
        assert msg.get_type() == kind, f"{encoder} encoder sent {msg.get_type()}"
        assert 1 <= msg.target_system <= 9
        if kind == "SET_POSITION_TARGET_LOCAL_NED":
            assert all(math.isfinite(v) for v in (msg.vx, msg.vy, msg.vz))
            assert math.hypot(msg.vx, msg.vy, msg.vz) <= 15.0 + 1e-6  # Table 11's speed bound
        else:
            w, x, y, z = msg.q
            assert math.isclose(w * w + x * x + y * y + z * z, 1.0, abs_tol=1e-5) and 0.0 <= msg.thrust <= 1.0
            tilt = math.acos(max(-1.0, min(1.0, 1 - 2 * (x * x + y * y))))  # body z from vertical
            assert tilt <= math.radians(30.0) + 1e-4  # ANGLE_MAX
        times.setdefault(msg.target_system, []).append(t)
    assert sorted(times) == list(range(1, 10))
    # The largest gap the stream may have: one period and the ``missed_setpoints`` beats in a row
    # the gate allows a lossy link to drop, plus the longest plan the station made (it plans in
    # its I/O loop and streams just before and just after; the gate checks every set held that
    # long). Any longer silence is a stall of the stream itself.
    options = StationOptions()
    with open(out / "horizons.csv") as fh:
        solve = max(float(row["solve_time"]) for row in csv.DictReader(fh)) * SPEEDUP
    longest = (1 + options.missed_setpoints) / options.setpoint_rate + solve
    for sysid, ts in times.items():
        gaps = np.diff(ts)  # tlog stamps are in the run's (simulated) seconds
        assert np.median(gaps) <= 0.1 + 1e-3, f"vehicle {sysid}: median setpoint gap {np.median(gaps):.3f} s"
        worst = int(np.argmax(gaps))
        assert gaps[worst] <= longest + 1e-3, (
            f"vehicle {sysid}: no setpoint for {gaps[worst]:.3f} s from t = {ts[worst] - ts[0]:.2f} s of its stream "
            f"(> {longest:.1f} s: {int(np.sum(gaps > longest + 1e-3))} gaps that long)")
