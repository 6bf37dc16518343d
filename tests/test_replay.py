"""``formation replay`` and gcs.flight_log: the real SITL session's timeline is what
/work/shared/sitl-reference/README.md lists, the synthetic flight's metrics are its known
geometry, a cut log replays up to the cut, garbage is survived, bad input is one error line."""

from __future__ import annotations

import importlib.util
import json
import math
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gcs.cli import main
from gcs.flight_log import closest_approach, flight_metrics, load_flight
from gcs.errors import UserError
from gcs.scenario import load_scenario
from mavlink_bridge.tlog import TlogStats, read_tlog

DATA = Path(__file__).resolve().parent / "data" / "tlogs"
SITL = DATA / "sitl-copter-2-vehicles-cut.tlog"
SYNTH = DATA / "synthetic-3.tlog"
SYNTH_CUT = DATA / "synthetic-3-truncated.tlog"
SYNTH_SCENARIO = DATA / "synthetic-3.toml"


def _load_generator():
    spec = importlib.util.spec_from_file_location("make_synthetic", DATA / "make_synthetic.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


GEN = _load_generator()


def run_cli(args: list[str], monkeypatch, capsys) -> tuple[int, str, str]:
    monkeypatch.setattr(sys, "argv", ["formation", *args])
    try:
        main()
        code = 0
    except SystemExit as exc:
        code = int(exc.code or 0)
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def scenario_file(tmp_path: Path, text: str, name: str = "s.toml") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


# ------------------------------------------------ the real SITL session (README's tables)
README_ACKS = [  # /work/shared/sitl-reference/README.md, "COMMAND_ACK (t, system, command, result)"
    (1.9, 410, 4), (4.0, 410, 4), (5.1, 400, 4), (6.0, 410, 4), (8.0, 410, 4), (9.1, 176, 0),
    (10.0, 410, 4), (10.2, 400, 4), (12.0, 410, 4), (14.0, 410, 4), (15.2, 176, 0), (16.0, 410, 4),
    (16.2, 400, 4), (18.0, 410, 4), (21.2, 176, 0), (22.2, 400, 4), (27.2, 176, 0), (28.2, 400, 4),
    (33.2, 176, 0), (34.2, 400, 4), (39.2, 176, 0), (40.2, 400, 0), (45.2, 176, 0), (46.2, 400, 0),
    (51.2, 176, 0), (52.3, 400, 0), (57.2, 22, 0), (76.2, 176, 0),
]
README_CRITICAL = [  # system 2's severity-2 STATUSTEXTs
    (5.1, "Arm: Accels inconsistent"), (10.2, "Arm: Accels inconsistent"), (10.2, "Arm: AHRS: waiting for home"),
    (16.2, "Arm: Gyros inconsistent"), (16.2, "Arm: AHRS: waiting for home"), (22.2, "Arm: Need Position Estimate"),
    (28.2, "Arm: Need Position Estimate"), (28.6, "PreArm: Need Position Estimate"), (34.2, "Arm: Need Position Estimate"),
]


@pytest.fixture(scope="module")
def sitl():
    return load_flight(SITL)


def test_sitl_systems_counts_and_rates_are_the_readmes(sitl) -> None:
    assert sitl.vehicles == [1, 2] and 255 in sitl.gcs and sitl.systems[255].role == "gcs"
    v1, v2, g = sitl.systems[1], sitl.systems[2], sitl.systems[255]
    assert (v1.counts["HEARTBEAT"], v2.counts["HEARTBEAT"], g.counts["HEARTBEAT"]) == (93, 95, 92)
    assert v1.counts["GLOBAL_POSITION_INT"] == v2.counts["GLOBAL_POSITION_INT"] == 304
    assert (v1.counts["STATUSTEXT"], v2.counts["STATUSTEXT"], v2.counts["COMMAND_ACK"]) == (14, 31, 28)
    assert (g.counts["COMMAND_LONG"], g.counts["REQUEST_DATA_STREAM"], g.counts["SET_POSITION_TARGET_LOCAL_NED"]) == (28, 12, 3)
    for v in (v1, v2):
        assert v.rates["HEARTBEAT"] == pytest.approx(1.0, abs=0.05)
        assert v.rates["GLOBAL_POSITION_INT"] == pytest.approx(4.0, abs=0.05)
        assert (v.vehicle_type, v.autopilot) == ("QUADROTOR", "ARDUPILOTMEGA")
    assert sitl.stats.bad_frames == 0 and not sitl.stats.truncated


def test_sitl_every_ack_is_the_readmes_with_its_command_and_result_named(sitl) -> None:
    acks = [e for e in sitl.events if e.kind == "ack"]
    assert all(e.system == 2 for e in acks)
    assert [(e.fields["command"], e.fields["result"]) for e in acks] == [(c, r) for _, c, r in README_ACKS]
    for e, (t, _, _) in zip(acks, README_ACKS):
        assert abs(e.t - t) <= 0.051, (e, t)
        assert e.fields["sent"] is not None and 0 <= e.t - e.fields["sent"] < 0.1  # its command was found
    arms = [e for e in acks if e.fields["command"] == 400]
    assert [e.fields["result_name"] for e in arms] == ["MAV_RESULT_FAILED"] * 6 + ["MAV_RESULT_ACCEPTED"] * 3
    assert "MAV_CMD_COMPONENT_ARM_DISARM → MAV_RESULT_FAILED" in arms[0].text
    assert arms[6].t == pytest.approx(40.2, abs=0.05)


def test_sitl_modes_arming_and_status_are_the_readmes(sitl) -> None:
    ev = lambda kind, system: [(round(e.t, 1), e.text) for e in sitl.events if e.kind == kind and e.system == system]  # noqa: E731
    assert ev("mode", 2) == [(0.1, "mode STABILIZE"), (9.1, "mode GUIDED"), (76.2, "mode LAND")]
    assert [e.fields["custom_mode"] for e in sitl.events if e.kind == "mode" and e.system == 2] == [0, 4, 9]
    assert ev("mode", 1) == [(0.2, "mode STABILIZE")]
    assert ev("arming", 2) == [(0.1, "disarmed"), (41.2, "armed"), (50.2, "disarmed"), (53.2, "armed")]
    assert ev("status", 2) == [(0.1, "status BOOT"), (1.2, "status STANDBY"), (58.2, "status ACTIVE")]


def test_sitl_commands_setpoints_and_texts(sitl) -> None:
    cmds = [e for e in sitl.events if e.kind == "command"]
    assert len(cmds) == 28 and all(e.fields["from"] == 255 and e.system == 2 for e in cmds)
    guided = next(e for e in cmds if e.fields["command"] == 176)
    assert guided.t == pytest.approx(9.1, abs=0.06) and "MAV_CMD_DO_SET_MODE (GUIDED)" in guided.text
    takeoff = next(e for e in cmds if e.fields["command"] == 22)
    assert takeoff.t == pytest.approx(57.2, abs=0.06) and "(to 10 m)" in takeoff.text
    assert "MAV_CMD_DO_SET_MODE (LAND)" in cmds[-1].text
    (sp,) = [e for e in sitl.events if e.kind == "setpoints"]
    assert sp.system == 2 and sp.fields["count"] == 3 and sp.fields["frame"] == 8 and sp.fields["type_mask"] == 4039
    assert sp.t == pytest.approx(69.2, abs=0.06)
    crit = [(e.t, e.fields["text"]) for e in sitl.events if e.kind == "text" and e.fields["severity"] == 2]
    assert [s for _, s in crit] == [s for _, s in README_CRITICAL]
    assert all(abs(t - u) <= 0.051 for (t, _), (u, _) in zip(crit, README_CRITICAL))


def dense_min_distance(ta, pa, tb, pb, step: float = 1e-3) -> tuple[float, float]:
    """Brute force: the two tracks interpolated every ``step`` seconds over their common span."""
    t = np.arange(max(ta[0], tb[0]), min(ta[-1], tb[-1]), step)
    d = np.linalg.norm(np.stack([np.interp(t, tb, pb[:, c]) - np.interp(t, ta, pa[:, c]) for c in range(3)], -1), axis=1)
    return float(d.min()), float(t[d.argmin()])


def test_sitl_least_separation_is_the_exact_minimum_of_the_tracks(sitl) -> None:
    m = flight_metrics(sitl)
    (ta, pa), (tb, pb) = (sitl.positions()[0][s] for s in (1, 2))
    brute, _ = dense_min_distance(ta, pa, tb, pb)
    assert m.pair == (1, 2) and m.least_separation <= brute + 1e-9 and m.least_separation > brute - 1e-3
    assert 4.5 < m.least_separation < 5.5  # the homes are 5 m apart and vehicle 2 flew away from 1
    assert m.fix_counts == {1: 304, 2: 304} and m.fix_rates[1] == pytest.approx(4.0, abs=0.05)
    assert m.breaches == [] and m.d_safe is None and m.time_to_formation is None


def test_replay_cli_on_the_sitl_log(monkeypatch, capsys) -> None:
    code, out, err = run_cli(["replay", str(SITL)], monkeypatch, capsys)
    assert code == 0 and err == ""
    for text in ("MAV_CMD_COMPONENT_ARM_DISARM → MAV_RESULT_FAILED", "MAV_CMD_DO_SET_MODE (GUIDED)", "mode LAND",
                 "CRITICAL: Arm: Need Position Estimate", "least separation:", "2636 messages"):
        assert text in out
    code, out, _ = run_cli(["replay", str(SITL), "--json"], monkeypatch, capsys)
    doc = json.loads(out)
    assert code == 0 and doc["read"]["messages"] == 2636
    assert [s["system"] for s in doc["systems"]] == [1, 2, 255]
    assert sum(e["kind"] == "ack" for e in doc["timeline"]) == 28
    assert doc["metrics"]["pair"] == [1, 2] and doc["metrics"]["least_separation"] > 4.5


SITL_TWO = """
name = "sitl-two"
leader = 1
starts = [[0.0, 0.0, 0.0], [5.0, 0.0, 0.0]]
targets = [[0.0, 0.0, 0.0], [5.0, 0.0, 0.0]]
[site]
origin = [-35.363262, 149.165237, 584.0]
z0_height = 0.0
[controller]
model = "velocity"
d_safe = {d_safe}
d_com = 80.0
penalty_weight = 1e4
error_tolerance = 0.5
max_horizons = 30
"""


def test_replay_cli_exit_code_says_whether_d_safe_was_broken(monkeypatch, capsys, tmp_path) -> None:
    """The two SITL vehicles stood 5 m apart: D_safe 2 m holds, 4.999 m... is broken at the closest."""
    ok = scenario_file(tmp_path, SITL_TWO.format(d_safe=2.0), "ok.toml")
    code, out, err = run_cli(["replay", str(SITL), "--scenario", str(ok)], monkeypatch, capsys)
    assert code == 0 and "D_safe 2 m: never broken" in out and err == ""
    least = flight_metrics(load_flight(SITL), load_scenario(ok)).least_separation
    tight = scenario_file(tmp_path, SITL_TWO.format(d_safe=round(least + 0.01, 3)).replace("5.0, 0.0, 0.0", "6.0, 0.0, 0.0"),
                          "tight.toml")
    code, out, err = run_cli(["replay", str(SITL), "--scenario", str(tight)], monkeypatch, capsys)
    assert code == 1 and "BROKEN" in out and "broken" in err and "systems 1 and 2" in err


# ------------------------------------------------ the synthetic flight (known geometry)
@pytest.fixture(scope="module")
def synth():
    return load_flight(SYNTH)


def test_synthetic_file_is_what_its_seeded_script_writes(tmp_path) -> None:
    full, cut = GEN.write(tmp_path)
    assert full.read_bytes() == SYNTH.read_bytes() and cut.read_bytes() == SYNTH_CUT.read_bytes()


def test_synthetic_closest_approach_is_found_to_the_centimetre(synth) -> None:
    m = flight_metrics(synth)
    assert m.pair == GEN.CLOSEST["pair"]
    assert m.least_separation == pytest.approx(GEN.CLOSEST["distance"], abs=0.01)
    assert m.time == pytest.approx(GEN.CLOSEST["time"], abs=0.01)


def test_synthetic_judge_counts_only_the_autopilots_fixes(synth) -> None:
    """The GCS's own GLOBAL_POSITION_INT, a companion computer's, a (0, 0) fix and a fix logged
    twice are left out: else the least separation would be 0 m."""
    m = flight_metrics(synth)
    assert [v.system for v in m.vehicles] == [1, 2, 3]
    n = sum(1 for t in (0.2 + np.array(GEN.FIX_PHASE)[:, None] + GEN.FIX_PERIOD * np.arange(60)).ravel() if t < 12.05)
    assert sum(m.fix_counts.values()) in range(n - 3, n + 1) and synth.dropped_fixes == 2
    assert synth.systems[1].counts["GLOBAL_POSITION_INT"] == m.fix_counts[1] + 1  # component 191's
    assert synth.systems[255].counts["GLOBAL_POSITION_INT"] == 1
    assert all(v.rate == pytest.approx(5.0, abs=0.1) and v.max_gap < 0.25 for v in m.vehicles)


def _truth_error(t: np.ndarray) -> np.ndarray:
    """RMS distance of each vehicle's true position to its slot (the end it was flying to, offset)."""
    slots = GEN.ENDS + GEN.SLOT_OFFSETS
    return np.sqrt(np.mean([np.sum((GEN.position(k, t) - slots[k]) ** 2, axis=-1) for k in range(3)], axis=0))


def test_synthetic_scenario_judges_breach_formation_and_final_error(synth) -> None:
    sc = load_scenario(SYNTH_SCENARIO)
    m = flight_metrics(synth, sc)
    assert m.d_safe == 2.0 and m.broke_d_safe
    (b,) = m.breaches
    half = math.sqrt((2.0**2 - 1.5**2) / 8.0)  # |r|^2 = 8 (t - 4.2)^2 + 1.5^2 < 2^2
    assert b.pair == (1, 2) and b.start == pytest.approx(4.2 - half, abs=0.01) and b.end == pytest.approx(4.2 + half, abs=0.01)
    assert b.least == pytest.approx(1.5, abs=0.01) and b.time == pytest.approx(4.2, abs=0.01)
    assert m.systems == [1, 2, 3] and m.missing == []
    assert m.assignment == {GEN.SLOT_ORDER[j] + 1: j + 1 for j in range(3)}
    offsets = np.linalg.norm(GEN.SLOT_OFFSETS, axis=1)
    assert m.final_error_rms == pytest.approx(math.sqrt(np.mean(offsets**2)), abs=0.01)
    assert m.final_error_max == pytest.approx(offsets.max(), abs=0.01)
    t = np.arange(0.0, 12.0, 1e-4)
    e = _truth_error(t)
    reached = t[np.flatnonzero(e >= sc.controller.error_tolerance)[-1] + 1]
    assert m.formation_time == pytest.approx(reached, abs=0.02)
    assert m.start_reason == "first setpoint" and m.start_time == pytest.approx(GEN.T_GO, abs=0.01)
    assert m.time_to_formation == pytest.approx(reached - GEN.T_GO, abs=0.02)


def test_synthetic_replay_cli_exit_1_on_the_breach_0_with_a_smaller_d_safe(monkeypatch, capsys, tmp_path) -> None:
    code, out, err = run_cli(["replay", str(SYNTH), "--scenario", str(SYNTH_SCENARIO)], monkeypatch, capsys)
    assert code == 1
    assert "D_safe 2 m: BROKEN 1 time(s)" in out and "least 1.500 m at 4.20 s" in out
    assert err.strip().splitlines() == ["D_safe 2 m broken 1 time(s): least 1.500 m between systems 1 and 2 at 4.20 s"]
    loose = scenario_file(tmp_path, SYNTH_SCENARIO.read_text().replace("d_safe = 2.0", "d_safe = 1.0"))
    code, out, err = run_cli(["replay", str(SYNTH), "--scenario", str(loose)], monkeypatch, capsys)
    assert code == 0 and "D_safe 1 m: never broken" in out and "reached at" in out and err == ""
    code, out, _ = run_cli(["replay", str(SYNTH), "--scenario", str(SYNTH_SCENARIO), "--json"], monkeypatch, capsys)
    doc = json.loads(out)
    assert code == 1 and doc["metrics"]["broke_d_safe"] and doc["metrics"]["breaches"][0]["pair"] == [1, 2]
    assert doc["metrics"]["assignment"] == {"1": 2, "2": 3, "3": 1}


def test_scenario_vehicles_can_be_other_system_ids_and_missing_ones_are_named(synth) -> None:
    sc = load_scenario(SYNTH_SCENARIO)
    m = flight_metrics(synth, sc, systems=[1, 2, 7])
    assert m.systems == [1, 2] and m.missing == [7]
    assert m.assignment == {1: 2, 2: 3}  # the two present, to the slots nearest their ends
    assert m.final_error_max == pytest.approx(0.2, abs=0.01)
    shrunk = flight_metrics(synth, sc, systems=[1, 2])  # a formation that lost a vehicle
    assert shrunk.systems == [1, 2] and len(set(shrunk.assignment.values())) == 2  # distinct slots
    with pytest.raises(UserError, match=r"3 vehicles \(slots\) but 4 system ids"):
        flight_metrics(synth, sc, systems=[1, 2, 3, 4])
    assert flight_metrics(synth, sc, d_safe=1.0).breaches == []


def test_synthetic_timeline(synth) -> None:
    acks = [(e.system, e.fields["name"], e.fields["result_name"]) for e in synth.events if e.kind == "ack"]
    assert acks[:6] == [(1, "MAV_CMD_DO_SET_MODE", "MAV_RESULT_ACCEPTED"), (2, "MAV_CMD_DO_SET_MODE", "MAV_RESULT_ACCEPTED"),
                        (3, "MAV_CMD_DO_SET_MODE", "MAV_RESULT_ACCEPTED"),
                        (1, "MAV_CMD_COMPONENT_ARM_DISARM", "MAV_RESULT_ACCEPTED"),
                        (2, "MAV_CMD_COMPONENT_ARM_DISARM", "MAV_RESULT_ACCEPTED"),
                        (3, "MAV_CMD_COMPONENT_ARM_DISARM", "MAV_RESULT_FAILED")]
    texts = [(e.system, e.fields["text"]) for e in synth.events if e.kind == "text"]
    assert texts == [(3, "Arm: Need Position Estimate")]
    runs = [e for e in synth.events if e.kind == "setpoints"]
    assert [(e.system, e.fields["count"], e.fields["type_mask"]) for e in runs] == [(s, 80, 3527) for s in (1, 2, 3)]
    assert [e.text for e in synth.events if e.kind == "mode" and e.system == 3] == ["mode STABILIZE", "mode GUIDED", "mode LAND"]


# ------------------------------------------------ cuts and garbage
def test_truncated_copy_replays_up_to_the_cut(synth, monkeypatch, capsys) -> None:
    stats = TlogStats()
    cut = [bytes(m.get_msgbuf()) for _, m in read_tlog(SYNTH_CUT, stats)]
    full = [bytes(m.get_msgbuf()) for _, m in read_tlog(SYNTH)]
    assert stats.truncated and 0 < len(cut) < len(full) and cut == full[:len(cut)]
    flight = load_flight(SYNTH_CUT)
    assert flight.duration == pytest.approx(GEN.CUT_AT, abs=0.05)
    m = flight_metrics(flight, load_scenario(SYNTH_SCENARIO))
    assert m.least_separation == pytest.approx(1.5, abs=0.01) and m.time == pytest.approx(4.2, abs=0.01)
    assert m.formation_time is None and m.time_to_formation is None and m.broke_d_safe
    code, out, _ = run_cli(["replay", str(SYNTH_CUT)], monkeypatch, capsys)
    assert code == 0 and "cut short inside its last record" in out


def test_garbage_inside_a_log_is_counted_and_the_metrics_survive(tmp_path, monkeypatch, capsys) -> None:
    data = bytearray(SYNTH.read_bytes())
    rng = np.random.default_rng(5)
    for at in sorted(rng.integers(0, len(data), 25))[::-1]:
        data[at:at] = rng.integers(0, 256, int(rng.integers(1, 80)), dtype=np.uint8).tobytes()
    path = tmp_path / "garbled.tlog"
    path.write_bytes(bytes(data))
    flight = load_flight(path)
    assert flight.stats.bad_frames >= 10 and flight.stats.messages >= 490 - 30
    m = flight_metrics(flight)
    assert m.pair == (1, 2) and m.least_separation == pytest.approx(1.5, abs=0.05)
    code, out, _ = run_cli(["replay", str(path)], monkeypatch, capsys)
    assert code == 0 and "stretch(es) of garbage skipped" in out


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 2**32 - 1), st.integers(2, 12), st.integers(2, 12))
def test_closest_approach_is_the_exact_minimum_of_piecewise_linear_tracks(seed: int, na: int, nb: int) -> None:
    rng = np.random.default_rng(seed)
    ta = np.sort(rng.uniform(0, 10, na)) + np.arange(na) * 1e-3
    tb = np.sort(rng.uniform(0, 10, nb)) + np.arange(nb) * 1e-3
    pa, pb = rng.normal(0, 3, (na, 3)), rng.normal(0, 3, (nb, 3))
    res = closest_approach(ta, pa, tb, pb, limit=2.0)
    lo, hi = max(ta[0], tb[0]), min(ta[-1], tb[-1])
    if lo > hi:
        assert res is None
        return
    least, when, breaches = res
    t = np.union1d(np.linspace(lo, hi, 20001), [when])
    d = np.linalg.norm(np.stack([np.interp(t, tb, pb[:, c]) - np.interp(t, ta, pa[:, c]) for c in range(3)], -1), axis=1)
    assert least <= d.min() + 1e-9  # never above any sampled distance
    assert d[np.searchsorted(t, when)] == pytest.approx(least, abs=1e-9)  # and attained when it says
    inside = np.zeros_like(t, dtype=bool)
    for s, e, m, tm in breaches:
        assert lo <= s <= tm <= e <= hi and m < 2.0
        inside |= (t > s + 1e-9) & (t < e - 1e-9)
        assert np.all(d[(t > s + 1e-9) & (t < e - 1e-9)] < 2.0 + 1e-9)
    assert not np.any((d < 2.0 - 1e-6) & ~inside & ~np.isin(t, [s for s, *_ in breaches] + [e for _, e, *_ in breaches]))


# ------------------------------------------------ bad input
def test_replay_bad_input_is_one_error_line_and_exit_2(monkeypatch, capsys, tmp_path) -> None:
    empty = tmp_path / "empty.tlog"
    empty.write_bytes(b"")
    text = tmp_path / "notes.tlog"
    text.write_text("this is not a telemetry log\n" * 20)
    bad_scenario = scenario_file(tmp_path, "leader = 1\n", "bad.toml")
    cases = [
        (["replay", str(tmp_path / "missing.tlog")], "file not found"),
        (["replay", str(empty)], "is empty"),
        (["replay", str(text)], "not a .tlog"),
        (["replay", str(tmp_path)], "is a directory"),
        (["replay", str(SYNTH), "--scenario", str(bad_scenario)], "bad.toml"),
    ]
    for args, message in cases:
        code, out, err = run_cli(args, monkeypatch, capsys)
        lines = err.strip().splitlines()
        assert code == 2 and len(lines) == 1 and lines[0].startswith("error:") and message in lines[0], (args, err)
        assert "Traceback" not in err


def test_load_flight_raises_user_error_for_a_file_that_is_not_a_tlog(tmp_path) -> None:
    path = tmp_path / "x.tlog"
    path.write_bytes(bytes(range(256)) * 10)
    with pytest.raises(UserError, match="not a .tlog"):
        load_flight(path)
