"""The ground station's picture of the fleet when telemetry comes late, twice or out of order:
records fed by hand on an injected clock (exact, whatever the machine is doing), then a real
vehicle behind the lossy relay on loopback UDP (judged on what does not depend on timing)."""

from __future__ import annotations

import time

import numpy as np
import pytest

from gcs.station.clock import Clock
from gcs.station.fleet_state import (
    OFFSET_WINDOW, RATE_BAND, RATE_MIN_SECONDS, REBOOT_GAP, TEXT_REPEAT, ClockRate, FleetState, RateEstimate,
)
from mavlink_bridge import commands
from mavlink_bridge.dialect import MAV
from mavlink_bridge.frames import SITL_HOME, Site
from mavlink_bridge.link import Link
from mavlink_bridge.relay import Impairment, Relay
from mavlink_bridge.telemetry import Attitude, GlobalPosition, Heartbeat, StatusText, decode
from vehicle_sim import SimulatedFleet, homes_on_line

SITE = Site(*SITL_HOME, z0_height=0.0)
T0 = 1.7e9  # the station's clock: seconds since the epoch


def fix(boot: float, east: float = 0.0, ve: float = 0.0, system: int = 1) -> GlobalPosition:
    """A GLOBAL_POSITION_INT ``east`` metres east of the site at ``boot``, moving east at ``ve``."""
    lat, lon, alt = SITE.to_geodetic(np.array([east, 0.0, 10.0]))
    return GlobalPosition(system, boot, float(lat), float(lon), float(alt), 10.0, (0.0, ve, 0.0), None)


def heartbeat(system: int = 1) -> Heartbeat:
    return Heartbeat(system, 1, MAV.MAV_TYPE_QUADROTOR, MAV.MAV_AUTOPILOT_ARDUPILOTMEGA, 0, 4, MAV.MAV_STATE_STANDBY)


def test_a_fix_not_newer_than_the_last_one_kept_is_ignored() -> None:
    fleet = FleetState([1], SITE)
    arrivals = [(10.0, 0.0), (10.2, 2.0), (10.1, 1.0), (10.2, 2.0), (10.3, 3.0)]  # (time_boot, east): late, then twice
    taken = [fleet.update(fix(b, e), T0 + b + 0.05 * k) is not None for k, (b, e) in enumerate(arrivals)]
    v = fleet.vehicles[1]
    assert taken == [True, True, False, False, True]
    assert (v.fixes, v.stale_fixes, v.time_boot) == (3, 2, 10.3)
    assert v.position[0] == pytest.approx(3.0, abs=1e-3)  # the newest measurement, not the last arrival


def test_a_fix_is_dated_when_it_was_measured_through_the_least_delay_seen() -> None:
    fleet = FleetState([1], SITE)
    offset = T0 - 50.0  # the station's clock minus the vehicle's boot clock
    delays = [0.30, 0.02, 0.25, 0.10]
    for k, d in enumerate(delays):
        boot = 50.0 + 0.1 * k
        fleet.update(fix(boot, ve=2.0), offset + boot + d)
        v = fleet.vehicles[1]
        least = min(delays[: k + 1])
        assert v.fix_time == pytest.approx(offset + boot + least)
        assert v.fix_received == pytest.approx(offset + boot + d)
        assert fleet.fix_ages(offset + boot + d)[0] == pytest.approx(d - least)  # the jitter part of its age
    v = fleet.vehicles[1]
    later = v.fix_time + 0.5
    assert fleet.positions(later)[0, 0] == pytest.approx(v.position[0] + 2.0 * 0.5)  # dead reckoned from then


def test_the_clock_offset_follows_a_vehicle_clock_that_slips() -> None:
    fleet = FleetState([1], SITE)
    offset = T0 - 50.0
    t = 0.0
    for k in range(20):  # 2 s of fixes delivered at once
        t = 0.1 * k
        fleet.update(fix(50.0 + t), offset + 50.0 + t)
    slipped = offset + 1.0  # the vehicle's clock stood still for 1 s (an overloaded simulator)
    for k in range(20, 20 + int(10 * (OFFSET_WINDOW + 0.3))):
        t = 0.1 * k
        fleet.update(fix(50.0 + t), slipped + 50.0 + t)
    v = fleet.vehicles[1]
    assert v.clock_offset == pytest.approx(slipped)
    assert fleet.fix_ages(slipped + 50.0 + t)[0] == pytest.approx(0.0, abs=1e-9)


def test_a_reboot_starts_the_vehicle_clock_afresh() -> None:
    fleet = FleetState([1], SITE)
    fleet.update(fix(500.0, 1.0), T0)
    assert fleet.update(fix(500.0 - REBOOT_GAP / 2, 2.0), T0 + 1.0) is None  # only late
    assert fleet.update(fix(0.5, 3.0), T0 + 2.0) is not None  # booted again
    v = fleet.vehicles[1]
    assert (v.reboots, v.time_boot, v.clock_offset) == (1, 0.5, pytest.approx(T0 + 1.5))
    assert v.position[0] == pytest.approx(3.0, abs=1e-3)


def test_a_vehicle_is_heard_while_anything_comes_from_it_not_only_heartbeats() -> None:
    fleet = FleetState([1, 2], SITE, lost_after=3.0)
    fleet.update(heartbeat(1), T0)
    fleet.update(heartbeat(2), T0)
    for k in range(1, 60):  # 6 s: vehicle 1's heartbeats all lost, its positions and attitude come
        fleet.update(fix(100.0 + 0.1 * k, system=1), T0 + 0.1 * k)
        fleet.update(Attitude(1, 0.0, 0.0, 0.0), T0 + 0.1 * k)
    assert fleet.heard(T0 + 6.0) == [1]
    assert fleet.missing(T0 + 6.0) == [2]
    assert fleet.vehicles[1].last_heartbeat == T0  # what the heartbeat said stays dated
    assert fleet.missing(T0 + 5.9 + 3.01) == [1, 2]


def test_a_text_repeated_at_once_is_a_duplicate_and_later_a_new_message() -> None:
    fleet = FleetState([1], SITE)
    text = StatusText(1, MAV.MAV_SEVERITY_CRITICAL, "PreArm: Need Position Estimate")
    assert fleet.update(text, T0) is not None
    assert fleet.update(text, T0 + TEXT_REPEAT / 2) is None
    assert fleet.update(text, T0 + 2 * TEXT_REPEAT) is not None
    assert [t for t, _, _ in fleet.vehicles[1].texts] == [T0, T0 + 2 * TEXT_REPEAT]


def test_no_position_yet_is_not_a_position() -> None:
    fleet = FleetState([1], SITE)
    assert fleet.update(GlobalPosition(1, 1.0, 0.0, 0.0, 0.0, 0.0, (0.0, 0.0, 0.0), None), T0) is None
    assert not fleet.have_positions()


def jittery_link(measured: np.ndarray, seed: int, *, jitter: float = 0.4, delay: float = 0.0, loss: float = 0.0,
                 duplicate: float = 0.2, reorder: float = 0.2) -> list[tuple[int, float]]:
    """What a link like :class:`mavlink_bridge.relay.Relay` (same impairments, seeded) delivers
    of fixes measured at station times ``measured``: ``(index, arrival time)`` in arrival order.
    The station's clock is injected: exact, whatever the machine is doing."""
    rng = np.random.default_rng(seed)
    out = []
    for k, m in enumerate(measured):
        if rng.random() < loss:
            continue
        due = m + delay + rng.uniform(0.0, jitter)
        if rng.random() < reorder:  # held back until the next one has left
            due += 1.0 / 10.0 + rng.uniform(0.0, jitter)
        out.append((k, due))
        if rng.random() < duplicate:
            out.append((k, m + delay + rng.uniform(0.0, jitter)))
    return sorted(out, key=lambda kd: kd[1])


def test_over_a_jittery_link_fixes_are_dated_by_the_vehicle_not_by_their_arrival() -> None:
    """Fixes at 10 Hz delayed by U(0, 0.4 s), 20 % reordered, 20 % twice, on an injected clock."""
    state = FleetState([1], SITE)
    measured = T0 + 0.1 * np.arange(150)  # station time each fix was measured
    boots = 50.0 + 0.1 * np.arange(150)  # the vehicle's clock, at the station's rate
    errors, true_ages = [], []
    for k, now in jittery_link(measured, seed=5):
        if state.update(fix(boots[k]), now) is not None:
            errors.append(state.fix_ages(now)[0] - (now - measured[k]))
            true_ages.append(now - measured[k])
    # Dated on arrival, a fix would look fresh (age 0) however long it travelled; dated by its
    # time_boot through the least delay of the last second, its age is short only by that least delay.
    assert np.mean(true_ages) > 0.08
    assert abs(float(np.mean(errors))) < 0.4 * float(np.mean(true_ages))
    # Once the offset has a second of fixes behind it (the first ones know only their own delay):
    assert float(np.max(np.abs(errors[10:]))) < 0.2  # half the jitter


@pytest.fixture
def vehicle_behind_a_jittery_link():
    """One simulated copter at speed-up 4 sending through a relay that jitters its telemetry by
    up to 0.4 s, reorders 20 % and duplicates 20 % of it; the station's link on loopback."""
    speedup = 4.0
    link = Link("udpin:127.0.0.1:0")
    relay = Relay(link.local_address, down=Impairment(jitter=0.4, reorder=0.2, duplicate=0.2), seed=5,
                  time_scale=speedup).start()
    fleet = None
    try:
        fleet = SimulatedFleet(homes_on_line(1), out=relay.address, speedup=speedup, arm_delay=0.5).start()
        yield fleet, relay, link, Clock(speedup)
    finally:
        if fleet is not None:
            fleet.stop()
        relay.stop()
        link.close()


def test_over_a_jittery_link_fixes_are_kept_in_measurement_order(vehicle_behind_a_jittery_link) -> None:
    """The real relay and vehicle: what is judged is the order of the fixes, not how fast they
    came (the wall-clock limit only ends a hung run)."""
    _, relay, link, clock = vehicle_behind_a_jittery_link
    state = FleetState([1], SITE)
    raw: list[float] = []
    asked = -1e9
    hung = time.monotonic() + 120.0
    while len(raw) < 150 and time.monotonic() < hung:
        if not raw and time.monotonic() - asked > 0.5 and 1 in link.peers:  # 10 Hz of GLOBAL_POSITION_INT
            link.send(commands.message_interval(MAV.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, 10.0).encode(link.mav, 1), 1)
            asked = time.monotonic()
        for msg in link.recv(0.05):
            record = decode(msg)
            if isinstance(record, GlobalPosition):
                raw.append(record.time_boot)
                state.update(record, clock.now())
    v = state.vehicles[1]
    assert len(raw) >= 150, f"only {len(raw)} fixes before the run was given up as hung"
    running_max = np.maximum.accumulate(raw)
    late = int(np.sum(np.array(raw[1:]) <= running_max[:-1]))
    assert late > 10 and relay.stats["down"]["duplicated"] > 0  # the link really reordered and repeated
    assert v.stale_fixes == late and v.fixes == len(raw) - late
    assert v.time_boot == max(raw)


# ------------------------------------------------------------------ the vehicle's clock rate
def rate_arrivals(rate: float, seconds: float, seed: int = 0, slip: tuple[float, float] | None = None,
                  **link) -> list[tuple[float, float]]:
    """``(arrival, time_boot)`` of 10 Hz fixes (of the vehicle's clock) from a vehicle whose clock
    runs ``rate`` times the station's, over ``seconds`` of the station's clock, through
    :func:`jittery_link` (``link``: its impairments; none by default). ``slip`` = (at, for): the
    vehicle's clock stood still ``for`` station seconds at ``at`` (an overloaded simulator)."""
    boots = 50.0 + np.arange(0.0, rate * seconds, 0.1)
    measured = T0 + (boots - 50.0) / rate
    if slip is not None:
        measured = np.where(measured > T0 + slip[0], measured + slip[1], measured)
    settings = dict(jitter=0.0, duplicate=0.0, reorder=0.0) | link
    return [(due, float(boots[k])) for k, due in jittery_link(measured, seed, **settings)]


def first_verdict(arrivals: list[tuple[float, float]]) -> tuple[str | None, float, RateEstimate | None]:
    """Fed one fix at a time: the first verdict, the station seconds of fixes it took, its estimate."""
    rate = ClockRate()
    est = None
    for received, boot in arrivals:
        rate.add(received, boot)
        est = rate.estimate()
        if est is not None and est.verdict() is not None:
            return est.verdict(), est.seconds, est
    return None, rate.seconds, est


def test_a_clock_at_the_stations_rate_is_told_in_well_under_a_second_of_fixes() -> None:
    verdict, seconds, est = first_verdict(rate_arrivals(1.0, 5.0))
    assert verdict == "same" and seconds <= 1.0 and est.rate == pytest.approx(1.0, abs=1e-6)


def test_a_clock_at_four_times_the_stations_is_told_off_once_there_are_enough_seconds() -> None:
    verdict, seconds, est = first_verdict(rate_arrivals(4.0, 5.0))
    assert verdict == "off" and RATE_MIN_SECONDS <= seconds <= RATE_MIN_SECONDS + 0.2
    assert est.rate == pytest.approx(4.0, rel=0.01)


LOSSY = dict(loss=0.2, jitter=0.1, duplicate=0.2, reorder=0.2)
"""The lossy-link tests' setting (20 % loss, 100 ms jitter), reordered and repeated too."""
BAD = dict(loss=0.3, jitter=0.4, delay=0.3, duplicate=0.2, reorder=0.2)
"""Worse: 30 % loss, 300 ms delay and 400 ms of jitter."""


@pytest.mark.parametrize("rate", [1.0, 4.0, 0.25, 1.1])
@pytest.mark.parametrize("seed", [1, 2, 3])
def test_the_rate_is_told_through_loss_jitter_reordering_and_repeats(rate, seed) -> None:
    verdict, seconds, est = first_verdict(rate_arrivals(rate, 10.0, seed=seed, **LOSSY))
    assert verdict == ("same" if RATE_BAND[0] <= rate <= RATE_BAND[1] else "off"), est
    assert est.rate == pytest.approx(rate, rel=0.1), est
    assert seconds <= 2.5, est  # told within a few seconds of fixes


@pytest.mark.parametrize("rate", [1.0, 4.0, 0.25, 1.1])
@pytest.mark.parametrize("seed", [1, 2, 3])
def test_on_a_bad_link_the_rate_takes_longer_and_is_right_when_the_waiting_ends(rate, seed) -> None:
    rate_now = ClockRate()
    for received, boot in rate_arrivals(rate, 10.0, seed=seed, **BAD):  # the station waits 10 s at most
        rate_now.add(received, boot)
    est = rate_now.estimate()
    assert est.verdict(final=True) == ("same" if RATE_BAND[0] <= rate <= RATE_BAND[1] else "off"), est
    assert est.rate == pytest.approx(rate, rel=0.1), est
    assert est.low <= rate <= est.high, est  # its error says how far it may be off


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_a_clock_that_stood_still_once_still_runs_at_the_stations_rate(seed) -> None:
    """An overloaded simulator lets its time slip (vehicle_sim's MAX_LAG: at least a second of its
    clock): the mean rate over those seconds is far below 1, the clock's rate is not."""
    arrivals = rate_arrivals(1.0, 4.0, seed=seed, slip=(1.0, 1.0), jitter=0.02)
    verdict, _, est = first_verdict(arrivals)
    assert verdict == "same", est
    assert (arrivals[-1][1] - arrivals[0][1]) / (arrivals[-1][0] - arrivals[0][0]) < 0.8  # what one slope would say


def test_fixes_fed_to_the_fleet_state_give_each_vehicle_its_rate_late_and_repeated_ones_too() -> None:
    fleet = FleetState([1, 2], SITE)
    fast = [(r, b, 1) for r, b in rate_arrivals(4.0, 3.0, seed=4, **LOSSY)]
    same = [(r, b, 2) for r, b in rate_arrivals(1.0, 3.0, seed=5, **LOSSY)]
    for received, boot, system in sorted(fast + same):
        fleet.update(fix(boot, system=system), received)
    rates = fleet.clock_rates()
    assert rates[1][1] == "off" and rates[1][0].rate == pytest.approx(4.0, rel=0.05)
    assert rates[2][1] == "same" and rates[2][0].rate == pytest.approx(1.0, rel=0.05)
    assert fleet.vehicles[1].stale_fixes > 0  # some came late or twice, and still counted for the rate
    assert rates[1][0].samples > fleet.vehicles[1].fixes


def test_a_reboot_starts_the_rate_afresh_and_too_few_fixes_tell_nothing() -> None:
    rate = ClockRate()
    assert rate.estimate() is None
    for received, boot in rate_arrivals(4.0, 3.0):
        rate.add(received, boot)
    assert rate.estimate().verdict() == "off"
    rate.add(T0 + 3.1, 0.1)  # booted again
    assert rate.estimate() is None and rate.seconds == 0.0


def test_a_rate_not_settled_in_time_goes_by_its_value_when_there_is_no_more_waiting() -> None:
    est = RateEstimate(rate=1.3, error=0.1, seconds=RATE_MIN_SECONDS + 1.0, samples=40)
    assert est.verdict() is None and est.verdict(final=True) == "off"
    assert RateEstimate(1.2, 0.1, RATE_MIN_SECONDS + 1.0, 40).verdict(final=True) == "same"
    assert RateEstimate(4.0, 0.1, RATE_MIN_SECONDS / 2, 10).verdict(final=True) is None  # too soon to say


# ------------------------------------------------------------------ impossible telemetry
def test_an_impossible_jump_is_flagged_and_not_used() -> None:
    fleet = FleetState([1], SITE)
    fleet.update(fix(10.0, 0.0, ve=5.0), T0)
    fleet.update(fix(10.1, 0.5, ve=5.0), T0 + 0.1)
    assert fleet.update(fix(10.2, 40.0, ve=5.0), T0 + 0.2) is None  # 39.5 m in 0.1 s
    v = fleet.vehicles[1]
    assert v.position[0] == pytest.approx(0.5, abs=1e-3) and v.implausible_fixes == 1
    assert fleet.flags and "impossible fix (a jump of 39.5 m in 0.10 s)" in fleet.flags[-1][2]
    assert fleet.update(fix(10.3, 1.5, ve=5.0), T0 + 0.3) is not None  # back on track: taken


def test_a_speed_no_copter_makes_and_non_finite_fixes_are_not_used() -> None:
    fleet = FleetState([1], SITE)
    fleet.update(fix(10.0, 0.0), T0)
    assert fleet.update(fix(10.1, 0.0, ve=200.0), T0 + 0.1) is None
    nan = GlobalPosition(1, 10.2, float("nan"), SITE.longitude, SITE.altitude, 0.0, (0.0, 0.0, 0.0), None)
    assert fleet.update(nan, T0 + 0.2) is None
    v = fleet.vehicles[1]
    assert v.implausible_fixes == 2 and np.all(np.isfinite(v.position)) and v.position[0] == pytest.approx(0.0, abs=1e-3)


def test_a_jump_confirmed_by_consistent_fixes_is_believed_and_said() -> None:
    fleet = FleetState([1], SITE)
    fleet.update(fix(10.0, 0.0), T0)
    taken = [fleet.update(fix(10.1 + 0.1 * k, 100.0 + 0.1 * k, ve=1.0), T0 + 0.1 + 0.1 * k) is not None for k in range(6)]
    assert taken == [False, False, False, False, True, True]  # CONFIRM = 5 in a row
    assert fleet.vehicles[1].position[0] == pytest.approx(100.5, abs=1e-3)
    assert "taken as its position" in fleet.flags[-1][2]


def test_a_nan_yaw_and_an_impossible_latitude_do_not_reach_the_state() -> None:
    fleet = FleetState([1], SITE)
    fleet.update(Attitude(1, 0.0, 0.0, 0.5), T0)
    fleet.update(Attitude(1, 0.0, 0.0, float("nan")), T0 + 0.1)
    assert fleet.vehicles[1].yaw == 0.5
    bad = GlobalPosition(1, 10.0, 123.0, SITE.longitude, SITE.altitude, 0.0, (0.0, 0.0, 0.0), None)
    assert fleet.update(bad, T0 + 0.2) is None and fleet.vehicles[1].position is None
    assert fleet.vehicles[1].implausible_fixes == 1
