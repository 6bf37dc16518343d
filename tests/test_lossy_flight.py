"""The ground station over a lossy link (:mod:`mavlink_bridge.relay` between it and the vehicles,
loopback UDP): commands retried until acknowledged or given up on with a clear message, and
the paper's 9-UAV reconfiguration flown through 20 % loss each way with 100 ms of jitter,
judged from the telemetry alone (the station's .tlog and the relay's own log of what the
vehicles really sent)."""

from __future__ import annotations

import json
import subprocess
import sys
from collections import defaultdict

import pytest

from gcs.flight_log import flight_metrics, load_flight
from gcs.scenario import load_scenario, scenario_from_dict
from gcs.station.clock import Clock
from gcs.station.mission import GroundStation, StationOptions
from mavlink_bridge import commands
from mavlink_bridge.dialect import MAV, new_codec
from mavlink_bridge.link import Link
from mavlink_bridge.relay import Impairment, Relay
from mavlink_bridge.telemetry import CommandAck
from mavlink_bridge.tlog import TlogWriter, read_tlog
from vehicle_sim import SimulatedFleet

NINE = "table10-line-to-circle-9"
GPI, ATTITUDE = MAV.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, MAV.MAVLINK_MSG_ID_ATTITUDE
SET_INTERVAL = MAV.MAV_CMD_SET_MESSAGE_INTERVAL


# ---------------------------------------------------------------------- the command tracker
def _tracker(**kwargs):
    wire: list = []
    return commands.CommandTracker(lambda msg, target: wire.append(msg), new_codec(255, 190), **kwargs), wire


def test_a_second_interval_request_waits_for_the_first_so_an_ack_is_never_given_to_the_wrong_one() -> None:
    tracker, wire = _tracker(timeout=1.0, attempts=3)
    first = tracker.send(1, commands.message_interval(GPI, 10.0), 0.0)
    second = tracker.send(1, commands.message_interval(ATTITUDE, 10.0), 0.1)
    assert second.state == commands.QUEUED and [m.param1 for m in wire] == [GPI]  # held back, not sent
    tracker.on_ack(CommandAck(1, SET_INTERVAL, MAV.MAV_RESULT_ACCEPTED), 0.3)
    assert first.state == commands.ACCEPTED and second.state == commands.PENDING
    assert [m.param1 for m in wire] == [GPI, ATTITUDE]  # its turn came with the first one's ack
    assert tracker.state(1, SET_INTERVAL) is second


def test_a_queued_request_goes_once_the_first_is_given_up_on() -> None:
    tracker, wire = _tracker(timeout=1.0, attempts=2)
    tracker.send(1, commands.message_interval(GPI, 10.0), 0.0)
    second = tracker.send(1, commands.message_interval(ATTITUDE, 10.0), 0.0)
    tracker.poll(1.0)  # resend 1
    gave_up = tracker.poll(2.0)
    assert [e.describe() for e in gave_up] == ["SET_MESSAGE_INTERVAL to system 1: no acknowledgement after 2 attempts"]
    assert second.state == commands.PENDING and [(m.param1, m.confirmation) for m in wire] == [(GPI, 0), (GPI, 1), (ATTITUDE, 0)]
    assert tracker.counts == {"sent": 2, "resent": 1, "given_up": 1}


def test_a_repeated_or_late_ack_changes_nothing_but_a_late_acceptance_is_believed() -> None:
    tracker, _ = _tracker(timeout=1.0, attempts=2)
    arm = tracker.send(2, commands.arm(), 0.0)
    tracker.on_ack(CommandAck(2, MAV.MAV_CMD_COMPONENT_ARM_DISARM, MAV.MAV_RESULT_ACCEPTED), 0.2)
    tracker.on_ack(CommandAck(2, MAV.MAV_CMD_COMPONENT_ARM_DISARM, MAV.MAV_RESULT_FAILED), 0.3)  # a stale answer
    assert arm.state == commands.ACCEPTED and len(arm.history) == 2
    mode = tracker.send(2, commands.set_mode(), 1.0)
    tracker.poll(2.0)
    tracker.poll(3.0)
    assert mode.state == commands.NO_ACK
    tracker.on_ack(CommandAck(2, MAV.MAV_CMD_DO_SET_MODE, MAV.MAV_RESULT_ACCEPTED), 3.5)  # an earlier send got through
    assert mode.state == commands.ACCEPTED and mode.describe() == "DO_SET_MODE to system 2: accepted"
    assert tracker.counts["late_acks"] == 2 and tracker.counts["given_up"] == 1


# ---------------------------------------------------------------------- giving up, end to end
ONE = {
    "name": "one-copter", "leader": 1, "seed": 0,
    "starts": {"kind": "explicit", "points": [[0.0, 0.0, 0.0]]},
    "targets": {"kind": "explicit", "points": [[0.0, 0.0, 10.0]]},
    "controller": {"error_tolerance": 0.5, "max_horizons": 5, "d_safe": 2.0, "d_com": 50.0, "penalty_weight": 1e4},
}


def test_with_every_command_lost_the_station_retries_gives_up_says_so_and_assumes_nothing(tmp_path) -> None:
    """A vehicle the station hears but that hears nothing (100 % loss up): every
    SET_MESSAGE_INTERVAL is sent ``attempts`` times with its confirmation counting up, then given up
    on with one clear line; the flight stops with a clear error instead of flying blind."""
    speedup = 10.0
    sc = scenario_from_dict(ONE)
    clock = Clock(speedup)
    tlog = TlogWriter(tmp_path / "flight.tlog")
    link = Link("udpin:127.0.0.1:0", tlog=tlog, clock=clock.now)
    relay = Relay(link.local_address, up=Impairment(loss=1.0), time_scale=speedup).start()
    fleet = SimulatedFleet([(-35.3632621, 149.1652374, 584.0)], out=relay.address, speedup=speedup, arm_delay=1.0)
    try:
        fleet.start()
        station = GroundStation(link, sc, [1], clock=clock, options=StationOptions(discover_timeout=10.0))
        outcome = station.fly()
        station.pump(1.5)  # long enough for the queued ATTITUDE request to go out
    finally:
        fleet.stop()
        relay.stop()
        link.close()
        tlog.close()
    attempts = station.tracker.attempts
    texts = [text for _, text in outcome.events]
    assert f"SET_MESSAGE_INTERVAL to system 1: no acknowledgement after {attempts} attempts" in texts
    assert outcome.failure == "vehicles 1 sent no GLOBAL_POSITION_INT after SET_MESSAGE_INTERVAL"
    assert not outcome.reached
    sent = [(t, m.param1, m.confirmation) for t, m in read_tlog(tmp_path / "flight.tlog")
            if m.get_type() == "COMMAND_LONG" and m.command == SET_INTERVAL]
    gpi = [c for _, p, c in sent if p == GPI]
    assert gpi == list(range(attempts))  # the same command, its confirmation counting the resends
    first_attitude = min(t for t, p, _ in sent if p == ATTITUDE)
    assert first_attitude > max(t for t, p, _ in sent if p == GPI)  # its turn came after the give-up
    up = relay.stats["up"]
    assert up["received"] >= len(sent) and up["dropped"] == up["received"] and up["delivered"] == 0
    assert fleet.autopilots[0].telemetry.interval.get(GPI, 0.0) == 0.0  # the vehicle never got one


# ---------------------------------------------------------------------- the 9-UAV flight
@pytest.fixture(scope="module")
def lossy_flight(tmp_path_factory):
    out = tmp_path_factory.mktemp("lossy-nine")
    cmd = [sys.executable, "-m", "gcs.cli", "run", NINE, "--out", str(out), "--speedup", "4", "--port", "0",
           "--arm-delay", "3", "--quiet", "--loss", "0.2", "--jitter", "0.1", "--link-seed", "11"]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    return out, proc


def test_the_lossy_flight_exits_zero_with_the_formation_reached(lossy_flight) -> None:
    out, proc = lossy_flight
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    report = json.loads((out / "report.json").read_text())
    assert report["ok"] and report["reached"] and report["failure"] is None
    assert "lossy link: up" in proc.stdout


@pytest.mark.parametrize("log", ["flight.tlog", "relay.tlog"])
def test_the_telemetry_shows_the_formation_reached_and_no_pair_ever_within_d_safe(lossy_flight, log) -> None:
    """flight.tlog: what reached the station through the faults; relay.tlog: what the vehicles sent."""
    out, _ = lossy_flight
    sc = load_scenario(NINE)
    m = flight_metrics(load_flight(out / log), scenario=sc, systems=list(range(1, 10)))
    assert m.systems == list(range(1, 10)) and not m.missing
    assert m.least_separation >= sc.controller.d_safe and not m.breaches, m.breaches[:3]
    assert m.time_to_formation is not None and m.final_error_rms < sc.controller.error_tolerance


def test_the_link_really_lost_a_fifth_each_way_and_jittered(lossy_flight) -> None:
    out, _ = lossy_flight
    report = json.loads((out / "report.json").read_text())
    link = report["lossy_link"]
    assert link == json.loads((out / "relay.json").read_text())
    for direction in ("up", "down"):
        s = link[direction]
        assert link["settings"][direction] == {"loss": 0.2, "delay": 0.0, "jitter": 0.1, "duplicate": 0.0, "reorder": 0.0}
        assert s["received"] > 1000 and abs(s["loss_rate"] - 0.2) < 0.035, s
        assert s["delay_min"] >= 0.0 and s["delay_max"] >= 0.08 and s["out_of_order"] > 0, s
    # The two logs agree with the counts: the station heard four in five of what the vehicles sent.
    heard = sum(1 for _, m in read_tlog(out / "flight.tlog") if m.get_srcSystem() != 255)
    said = sum(1 for _, m in read_tlog(out / "relay.tlog") if m.get_srcSystem() != 255)
    assert said == link["down"]["received"]
    assert abs(heard / said - 0.8) < 0.035


def test_commands_were_retried_with_a_rising_confirmation_and_none_given_up_silently(lossy_flight) -> None:
    out, _ = lossy_flight
    report = json.loads((out / "report.json").read_text())
    counts = report["commands"]
    runs: dict[tuple[int, int], list[list[int]]] = defaultdict(list)
    acked_after_retry = 0
    waiting: dict[tuple[int, int], int] = {}
    for _, m in read_tlog(out / "flight.tlog"):
        if m.get_type() == "COMMAND_LONG":
            key = (m.target_system, m.command)
            if m.confirmation == 0:
                runs[key].append([])
            runs[key][-1].append(m.confirmation)
            waiting[key] = m.confirmation
        elif m.get_type() == "COMMAND_ACK" and waiting.get((m.get_srcSystem(), m.command), 0) > 0:
            acked_after_retry += 1
            waiting.pop((m.get_srcSystem(), m.command))
    resent = sum(len(r) - 1 for rs in runs.values() for r in rs)
    assert all(r == list(range(len(r))) for rs in runs.values() for r in rs)  # 0, 1, 2, ... per command
    assert resent > 0 and resent == counts["resent"]  # the tlog and the tracker tell the same story
    assert acked_after_retry > 0  # a lost command (or ack) got through on a later try
    gave_up = [e["text"] for e in report["events"] if "no acknowledgement after" in e["text"]]
    assert len(gave_up) == counts.get("given_up", 0)  # every give-up said so, in the events
