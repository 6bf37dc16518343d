"""The setpoint audit (:func:`gcs.flight_log.audit_setpoints`): every setpoint a ground station
sent, read back from a .tlog, is finite, addressed to one vehicle of the scenario, inside the
controller's input bounds and inside the scenario's geofence (``state_bounds``).

Synthetic logs (a ground station and three vehicles whose fixes put them where each case
needs) hold one setpoint of each kind of fault; the audit must name exactly that fault, and
``formation replay --scenario`` must exit 1 for it (0 for a clean log). A real ``formation run``
with the attitude encoder passes the audit, in its report and in ``formation replay``, with a
stranger (a simulated copter of system 42) on its port that it reports and never addresses.
"""

from __future__ import annotations

import json
import math
import sys
import tomllib
from collections import Counter
from pathlib import Path

import numpy as np
import pytest

from gcs.cli import main
from gcs.flight_log import audit_setpoints, load_flight
from gcs.scenario import scenario_from_dict
from mavlink_bridge.dialect import GUIDED, MASK_POSITION, MASK_VELOCITY_YAW_RATE, MAV, new_codec
from mavlink_bridge.frames import enu_to_ned
from mavlink_bridge.setpoints import ATTITUDE_IGNORE_RATES, euler_to_quaternion
from mavlink_bridge.tlog import TlogWriter, read_tlog

sys.path.insert(0, str(Path(__file__).parent))
from small_flight import SMALL_TOML, SPEEDUP, FormationRun, free_udp_port, small_scenario  # noqa: E402

SC = scenario_from_dict(tomllib.loads(SMALL_TOML))
BOX = np.asarray(SC.controller.state_bounds)  # x, y in [-30, 30], z in [-10, 20]
T0 = 1_700_000_000.0
SETPOINT_AT = 5.0
"""Seconds into the log of the setpoint under test."""


def velocity(c, target: int, v_enu, mask: int = MASK_VELOCITY_YAW_RATE, **fields):
    vn, ve, vd = enu_to_ned(np.asarray(v_enu, dtype=float))
    values = dict(x=0.0, y=0.0, z=0.0, vx=vn, vy=ve, vz=vd, afx=0.0, afy=0.0, afz=0.0, yaw=0.0, yaw_rate=0.0)
    values.update(fields)
    return c.set_position_target_local_ned_encode(0, target, 1, MAV.MAV_FRAME_LOCAL_NED, mask, *values.values())


def attitude(c, target: int, roll=0.0, pitch=0.0, yaw=0.0, thrust=0.5, q=None):
    return c.set_attitude_target_encode(0, target, 1, ATTITUDE_IGNORE_RATES,
                                        list(q) if q is not None else list(euler_to_quaternion(roll, pitch, yaw)),
                                        0.0, 0.0, 0.0, thrust)


def global_position(c, target: int, xyz):
    lat, lon, alt = (float(v) for v in SC.site.to_geodetic(np.asarray(xyz, dtype=float)))
    return c.set_position_target_global_int_encode(0, target, 1, MAV.MAV_FRAME_GLOBAL_INT, MASK_POSITION,
                                                   int(round(lat * 1e7)), int(round(lon * 1e7)), alt,
                                                   0, 0, 0, 0, 0, 0, 0, 0)


def write_log(path: Path, setpoints, where=None, velocity_of=None, sender: int = 255) -> Path:
    """A 10 s log: a ground station's heartbeat, vehicles 1-3 (heartbeats, 5 Hz fixes at their
    starts, or ``where[s]`` moving at ``velocity_of[s]`` m/s), each vehicle's EKF origin, and
    ``setpoints(codec)``: a list of messages sent at SETPOINT_AT (or ``(seconds after, message)``)."""
    where = where or {}
    velocity_of = velocity_of or {}
    gcs = new_codec(sender, 190)
    vehicles = {s: new_codec(s, 1) for s in (1, 2, 3)}
    frames: list[tuple[float, bytes]] = []
    kind = MAV.MAV_TYPE_GCS if sender == 255 else MAV.MAV_TYPE_ONBOARD_CONTROLLER  # else a companion computer
    frames.append((0.0, gcs.heartbeat_encode(kind, MAV.MAV_AUTOPILOT_INVALID, 0, 0, 4).pack(gcs)))
    for s, c in vehicles.items():
        home = SC.site.to_geodetic(np.array([*SC.starts[s - 1][:2], -SC.site.z0_height]))
        lat, lon, alt = (float(v) for v in home)
        frames.append((0.1, c.gps_global_origin_encode(int(lat * 1e7), int(lon * 1e7), int(alt * 1e3), 0).pack(c)))
        for k in range(50):
            t = 0.2 * k
            if k % 5 == 0:
                frames.append((t, c.heartbeat_encode(MAV.MAV_TYPE_QUADROTOR, MAV.MAV_AUTOPILOT_ARDUPILOTMEGA, 217,
                                                     GUIDED, 4).pack(c)))
            v = np.asarray(velocity_of.get(s, (0.0, 0.0, 0.0)), dtype=float)
            p = np.asarray(where.get(s, SC.starts[s - 1]), dtype=float) + v * (t - SETPOINT_AT)
            la, lo, al = (float(x) for x in SC.site.to_geodetic(p))
            vn, ve, vd = enu_to_ned(v) * 100
            frames.append((t + 0.01 * s, c.global_position_int_encode(int(t * 1000) + 1, int(round(la * 1e7)),
                                                                     int(round(lo * 1e7)), int(round(al * 1e3)),
                                                                     int((p[2] + SC.site.z0_height) * 1e3),
                                                                     int(vn), int(ve), int(vd), 0).pack(c)))
    for m in setpoints(gcs):
        dt, m = m if isinstance(m, tuple) else (0.0, m)
        frames.append((SETPOINT_AT + dt, m.pack(gcs)))
    frames.sort(key=lambda f: f[0])
    with TlogWriter(path, append=False) as tlog:
        for t, buf in frames:
            tlog.write(buf, T0 + t)
    return path


# Each case: setpoints, vehicle positions / velocities, the one violation expected (None: clean).
CASES = {
    "a velocity inside everything": (lambda c: [velocity(c, 1, (2.0, 1.0, 0.0))], {}, {}, None),
    "NaN in ignored position fields": (lambda c: [velocity(c, 1, (2.0, 0.0, 0.0), x=math.nan, y=math.inf)], {}, {}, None),
    "a level attitude": (lambda c: [attitude(c, 2, roll=0.1, pitch=-0.2, yaw=2.5)], {}, {}, None),
    "a position inside the fence": (lambda c: [global_position(c, 3, (10.0, 10.0, 5.0))], {}, {}, None),
    "flying back in from outside": (lambda c: [velocity(c, 1, (-3.0, 0.0, 0.0))], {1: (33.0, 0.0, 0.0)}, {}, None),
    "a NaN velocity": (lambda c: [velocity(c, 1, (math.nan, 0.0, 0.0))], {}, {}, "not_finite"),
    "an infinite yaw rate": (lambda c: [velocity(c, 2, (0.0, 0.0, 0.0), yaw_rate=math.inf)], {}, {}, "not_finite"),
    "a NaN quaternion": (lambda c: [attitude(c, 1, q=(math.nan, 0.0, 0.0, 0.0))], {}, {}, "not_finite"),
    "broadcast to system 0": (lambda c: [velocity(c, 0, (1.0, 0.0, 0.0))], {}, {}, "target"),
    "to a foreign system": (lambda c: [velocity(c, 42, (1.0, 0.0, 0.0))], {}, {}, "target"),
    "faster than the speed bound": (lambda c: [velocity(c, 1, (12.0, 12.0, 0.0))], {1: (-28.0, -28.0, 0.0)}, {},
                                    "bounds"),
    # (held for 0.1 s only: for ArduPilot's 3 s such a tilt would carry it out of the fence too)
    "a roll beyond 45 degrees": (lambda c: [attitude(c, 1, roll=math.radians(50.0)), (0.1, attitude(c, 1))], {}, {},
                                 "bounds"),
    "a pitch beyond 45 degrees": (lambda c: [attitude(c, 3, pitch=math.radians(-60.0)), (0.1, attitude(c, 3))], {}, {},
                                  "bounds"),
    "a quaternion that is no rotation": (lambda c: [attitude(c, 1, q=(2.0, 0.0, 0.0, 0.0))], {}, {}, "bounds"),
    "a thrust above 1": (lambda c: [attitude(c, 2, thrust=1.2)], {}, {}, "bounds"),
    "a velocity out of the fence": (lambda c: [velocity(c, 1, (5.0, 0.0, 0.0))], {1: (27.0, 0.0, 0.0)}, {}, "geofence"),
    "a climb through the ceiling": (lambda c: [velocity(c, 2, (0.0, 0.0, 2.0))], {2: (0.0, 0.0, 17.0)}, {}, "geofence"),
    "a position out of the fence": (lambda c: [global_position(c, 3, (0.0, 45.0, 5.0))], {}, {}, "geofence"),
    "an attitude that carries it out": (lambda c: [attitude(c, 1, pitch=math.radians(-20.0), yaw=0.0)],
                                        {1: (0.0, 27.0, 0.0)}, {1: (0.0, 2.0, 0.0)}, "geofence"),
}


@pytest.mark.parametrize("case", list(CASES))
def test_the_audit_names_each_bad_setpoint_and_passes_good_ones(case, tmp_path) -> None:
    setpoints, where, moving, expected = CASES[case]
    log = write_log(tmp_path / "case.tlog", setpoints, where, moving)
    audit = audit_setpoints(load_flight(log), SC)
    assert audit.checked == len(setpoints(new_codec(255, 190)))
    no_effect_known = expected in ("target", "not_finite") or case == "a quaternion that is no rotation"
    assert audit.geofence_unchecked == (1 if no_effect_known else 0)
    if expected is None:
        assert audit.ok, audit.examples
        return
    assert {k: n for k, n in audit.violations.items() if n} == {expected: 1}, audit.examples
    (v,) = audit.examples
    assert v.kind == expected and v.t == pytest.approx(SETPOINT_AT, abs=1e-3) and v.sender == 255


def test_a_setpoint_held_for_longer_goes_further(tmp_path) -> None:
    """Inside the fence for the 0.1 s until the next setpoint, out of it when it is the last one
    (ArduPilot flies it for its 3 s guided timeout)."""
    where = {1: (27.0, 0.0, 0.0)}
    alone = write_log(tmp_path / "alone.tlog", lambda c: [velocity(c, 1, (5.0, 0.0, 0.0))], where)
    audit = audit_setpoints(alone, SC)
    assert audit.violations["geofence"] == 1
    # The same setpoint with a stop 0.1 s later: it acts for 0.1 s only (27 + 0.5 < 30).
    from gcs import flight_log

    rows = write_log(tmp_path / "stopped.tlog", lambda c: [velocity(c, 1, (5.0, 0.0, 0.0))], where)
    with TlogWriter(rows) as tlog:  # appended: a zero-velocity setpoint 0.1 s later
        gcs = new_codec(255, 190)
        tlog.write(velocity(gcs, 1, (0.0, 0.0, 0.0)).pack(gcs), T0 + SETPOINT_AT + 0.1)
    audit = flight_log.audit_setpoints(rows, SC)
    assert audit.checked == 2 and audit.ok, audit.examples


def test_setpoints_from_a_system_that_is_not_a_ground_station_are_not_the_stations(tmp_path) -> None:
    log = write_log(tmp_path / "other.tlog", lambda c: [velocity(c, 42, (math.nan, 0.0, 0.0))], sender=77)
    audit = audit_setpoints(log, SC)
    assert audit.checked == 0 and audit.ok


def _replay(args: list[str], monkeypatch, capsys) -> tuple[int, str, str]:
    monkeypatch.setattr(sys, "argv", ["formation", "replay", *args])
    try:
        main()
        code = 0
    except SystemExit as exc:
        code = int(exc.code or 0)
    out = capsys.readouterr()
    return code, out.out, out.err


def test_replay_reports_the_audit_and_exits_one_when_it_fails(tmp_path, monkeypatch, capsys) -> None:
    scenario = small_scenario(tmp_path)
    clean = write_log(tmp_path / "clean.tlog", CASES["a velocity inside everything"][0])
    code, out, err = _replay([str(clean), "--scenario", str(scenario)], monkeypatch, capsys)
    assert code == 0, err
    assert "all 1 setpoints finite, addressed to vehicles 1, 2, 3" in out
    bad = write_log(tmp_path / "bad.tlog", lambda c: [velocity(c, 42, (12.0, 12.0, 0.0)), velocity(c, 1, (math.nan, 0, 0))])
    code, out, err = _replay([str(bad), "--scenario", str(scenario)], monkeypatch, capsys)
    assert code == 1
    assert "setpoint audit: 2 setpoints, VIOLATIONS: 1 not-finite, 1 target, 1 bounds" in err
    assert "255 → 42" in out and "speed 16.971 m/s above the bound 15 m/s" in out
    code, out, _ = _replay([str(bad), "--scenario", str(scenario), "--json"], monkeypatch, capsys)
    assert code == 1 and json.loads(out)["setpoint_audit"]["violations"] == {
        "not_finite": 1, "target": 1, "bounds": 1, "geofence": 0}


def test_a_real_run_passes_the_audit_and_never_addresses_a_stranger_on_its_port(tmp_path, monkeypatch, capsys) -> None:
    """``formation run`` (attitude encoder) while a fourth simulated copter, system 42, 200 m
    away, sends its telemetry to the same port: the run completes; its report names system 42
    and passes the audit; its .tlog shows every message the station addressed going to systems
    1-3, and system 42 never armed or changed mode; ``formation replay --scenario`` passes."""
    from vehicle_sim.fleet import SimulatedFleet

    scenario = small_scenario(tmp_path)
    port = free_udp_port()
    lat, lon, alt = (float(c) for c in SC.site.to_geodetic(np.array([200.0, 0.0, -SC.site.z0_height])))
    stranger = SimulatedFleet([{"latitude": lat, "longitude": lon, "altitude": alt}], sysid_base=42,
                              out=("127.0.0.1", port), speedup=SPEEDUP, arm_delay=2.0, seed=42)
    stranger.start()
    run = FormationRun(scenario, tmp_path / "run", "--encoder", "attitude", "--quiet", port=port)
    try:
        code = run.wait(180.0)
    finally:
        run.close()
        stranger.stop()
    assert code == 0, run.output
    folder = tmp_path / "run"
    report = json.loads((folder / "report.json").read_text())
    audit = report["setpoint_audit"]
    assert report["ok"] and audit["ok"] and audit["geofence_unchecked"] == 0
    assert audit["by_message"] == {"SET_ATTITUDE_TARGET": audit["checked"]} and audit["checked"] > 100
    link = report["link"]
    assert set(link["foreign_systems"]) == {"42"} and link["foreign_systems"]["42"] > 10
    assert link["sent_to_foreign"] == {} and audit["sent_outside"] == {}
    md = (folder / "report.md").read_text()
    assert "setpoint audit (.tlog): all" in md and "42 (" in md
    assert "systems outside the scenario 42" in run.output
    targets: Counter = Counter()
    modes42, armed42 = set(), set()
    for _, m in read_tlog(folder / "flight.tlog"):
        if m.get_srcSystem() == 255 and hasattr(m, "target_system"):
            targets[m.target_system] += 1
        if m.get_srcSystem() == 42 and m.get_type() == "HEARTBEAT":
            modes42.add(m.custom_mode)
            armed42.add(bool(m.base_mode & MAV.MAV_MODE_FLAG_SAFETY_ARMED))
    assert set(targets) == {1, 2, 3}, targets  # every command, request and setpoint
    assert len(modes42) == 1 and armed42 == {False}
    assert 42 in load_flight(folder / "flight.tlog").vehicles  # the judge sees it, and passes the run all the same
    code, out, err = _replay([str(folder / "flight.tlog"), "--scenario", str(scenario)], monkeypatch, capsys)
    assert code == 0, err
    assert f"all {audit['checked']} setpoints finite, addressed to vehicles 1, 2, 3" in out
