"""Tests written against the mutants that survived a mutation run (mutmut, issue 15) on the
safety gate (:mod:`gcs.safety.gate`), the copter prediction (:mod:`gcs.safety.copter`) and the
live breach watch (``GroundStation._watch_separation`` / ``_close_breach`` / ``close_breaches``).

Everything here is in-process and deterministic (no sockets, no subprocesses, a hand-driven
clock): the breach watch is fed fixes directly, the gate and the prediction are called on
hand-built fleets, and each test asserts a property, not an implementation detail: a gate
decision's velocities keep D_safe on the predicted paths, the prediction keeps ArduPilot's
acceleration and jerk limits and comes to rest, a breach episode has the right start, end and
least distance.
"""

from __future__ import annotations

import dataclasses
import math
import sys
from pathlib import Path

import numpy as np
import pytest

from gcs.safety import CopterResponse, FleetSnapshot, IdealResponse, SafetyGate
from gcs.scenario import load_scenario
from gcs.station.mission import GroundStation

sys.path.insert(0, str(Path(__file__).parent))
from small_flight import small_scenario  # noqa: E402


# ============================================================================ the live breach watch
class _Clock:
    """The station's clock, moved by hand."""

    def __init__(self, t: float = 1000.0) -> None:
        self.t = t

    def now(self) -> float:
        return self.t

    def wall(self, seconds: float) -> float:
        return seconds

    def sleep(self, seconds: float) -> None:
        self.t += seconds


class _Link:
    """Nothing on the wire: the watch never needs it."""

    mav = None

    def send(self, msg, system=None) -> bool:
        return False

    def recv(self, timeout: float = 0.0) -> list:
        return []


class Watch:
    """A real GroundStation (the small 3-vehicle scenario, D_safe 2 m) whose vehicles' fixes are
    set by hand; ``at(t, {system: position})`` moves them and runs the watch ``t`` s after the start."""

    def __init__(self, folder: Path, d_safe: float | None = None) -> None:
        sc = load_scenario(small_scenario(folder))
        if d_safe is not None:
            sc = dataclasses.replace(sc, controller=dataclasses.replace(sc.controller, d_safe=d_safe))
        self.clock = _Clock()
        self.station = GroundStation(_Link(), sc, [1, 2, 3], clock=self.clock)
        self.streams = 0

        def stream() -> None:  # what the watch asks of the gate when a breach starts
            self.streams += 1

        self.station._stream_setpoints = stream

    def fix(self, system: int, position, t: float, velocity=(0.0, 0.0, 0.0), armed: bool = True) -> None:
        v = self.station.fleet.vehicles[system]
        v.position = np.array(position, dtype=float)
        v.velocity = np.array(velocity, dtype=float)
        v.fix_time = self.station.t0 + t
        v.armed = armed

    def at(self, t: float, positions: dict | None = None) -> None:
        for s, p in (positions or {}).items():
            self.fix(s, p, t)
        self.clock.t = self.station.t0 + t
        self.station._watch_separation(self.clock.now())

    @property
    def outcome(self):
        return self.station.outcome

    def episodes(self) -> list[dict]:
        return self.station.outcome.breach_episodes

    def open(self) -> dict:
        return self.station._open_breaches


def test_a_breach_episode_is_said_once_with_its_start_end_and_least_distance(tmp_path) -> None:
    w = Watch(tmp_path)
    w.station._velocity = {1: np.zeros(3), 2: np.zeros(3), 3: np.zeros(3)}
    w.at(0.0, {1: (0, 0, 10), 2: (5, 0, 10), 3: (20, 0, 10)})
    assert w.outcome.least_separation == pytest.approx(5.0) and w.outcome.least_pair == (1, 2)
    assert not w.outcome.breaches and not w.open() and w.streams == 0
    w.at(1.0, {2: (1.5, 0, 10)})                       # under D_safe 2 m: an episode starts
    assert w.outcome.breaches == ["SAFETY BREACH: vehicles 1 and 2 1.500 m apart (D_safe 2 m) at t = 1.00 s"]
    assert [e[1] for e in w.outcome.events] == w.outcome.breaches
    assert w.streams == 1                              # acted on at once, not at the next horizon
    w.at(1.5, {2: (0.8, 0, 10)})
    w.at(2.0, {2: (1.2, 0, 10)})
    assert len(w.outcome.breaches) == 1 and w.streams == 1  # said once per episode
    assert w.open()[(1, 2)] == {"vehicles": [1, 2], "start_s": 1.0, "end_s": 2.0, "least_m": pytest.approx(0.8),
                                "time_s": 1.5, "d_safe_m": 2.0}
    assert not w.episodes()
    w.at(2.5, {2: (3.0, 0, 10)})                       # apart again: the episode ends
    assert not w.open()
    assert w.episodes() == [{"vehicles": [1, 2], "start_s": 1.0, "end_s": 2.5, "least_m": pytest.approx(0.8),
                             "time_s": 1.5, "d_safe_m": 2.0}]
    assert w.outcome.least_separation == pytest.approx(0.8) and w.outcome.least_pair == (1, 2)
    assert w.station._window_min == pytest.approx(0.8)
    w.at(3.0, {3: (4.0, 0, 10)})                       # another pair, another episode
    assert len(w.outcome.breaches) == 2 and "vehicles 2 and 3 1.000 m" in w.outcome.breaches[1]
    assert w.streams == 2
    assert w.outcome.least_separation == pytest.approx(0.8)  # the least is kept, not the latest
    w.station.close_breaches(w.station.t0 + 4.25)      # the flight is over: open episodes end now
    assert not w.open()
    assert [(e["vehicles"], e["start_s"], e["end_s"]) for e in w.episodes()] == [([1, 2], 1.0, 2.5), ([2, 3], 3.0, 4.25)]


def test_two_pairs_under_d_safe_at_once_are_two_episodes_each_ended_on_its_own(tmp_path) -> None:
    w = Watch(tmp_path)
    w.at(0.0, {1: (0, 0, 10), 2: (1.0, 0, 10), 3: (2.5, 0, 10)})  # 1-2 at 1.0, 2-3 at 1.5, 1-3 at 2.5
    assert sorted(w.open()) == [(1, 2), (2, 3)]
    assert {k: e["least_m"] for k, e in w.open().items()} == {(1, 2): pytest.approx(1.0), (2, 3): pytest.approx(1.5)}
    assert w.streams == 0                              # nothing desired, nothing streamed
    w.at(0.5, {1: (-5, 0, 10)})                        # 1 leaves: only 1-2 ends
    assert sorted(w.open()) == [(2, 3)]
    assert w.episodes() == [{"vehicles": [1, 2], "start_s": 0.0, "end_s": 0.5, "least_m": pytest.approx(1.0),
                             "time_s": 0.0, "d_safe_m": 2.0}]
    assert w.open()[(2, 3)]["end_s"] == 0.5


def test_exactly_d_safe_apart_is_not_a_breach(tmp_path) -> None:
    w = Watch(tmp_path)
    w.at(0.0, {1: (0, 0, 10), 2: (2.0, 0, 10), 3: (0, 2.0, 10)})
    assert w.outcome.least_separation == 2.0
    assert not w.open() and not w.outcome.breaches


def test_the_first_pair_to_reach_the_least_separation_is_the_one_reported(tmp_path) -> None:
    w = Watch(tmp_path)
    w.at(0.0, {1: (0, 0, 10), 2: (5, 0, 10), 3: (20, 0, 10)})
    w.at(1.0, {1: (-20, 0, 10), 3: (10, 0, 10)})       # 2-3 now also 5 m: not closer
    assert w.outcome.least_pair == (1, 2)


def test_positions_are_dead_reckoned_to_the_time_of_the_watch(tmp_path) -> None:
    w = Watch(tmp_path)
    w.at(0.0, {1: (0, 0, 10), 3: (30, 0, 10)})
    w.fix(2, (10, 0, 10), 0.0, velocity=(-4.0, 0.0, 0.0))  # its last fix: 10 m away, closing at 4 m/s
    w.at(2.0)                                          # now 2 m away: not a breach yet
    assert w.outcome.least_separation == pytest.approx(2.0) and not w.open()
    w.at(2.25)                                         # 1 m away, though no new fix came
    assert list(w.open()) == [(1, 2)] and w.open()[(1, 2)]["least_m"] == pytest.approx(1.0)


def test_only_armed_vehicles_with_a_fix_among_the_flying_and_joining_are_watched(tmp_path) -> None:
    w = Watch(tmp_path)
    w.fix(1, (0, 0, 10), 0.0)
    w.fix(2, (1, 0, 10), 0.0, armed=False)             # on the ground, 1 m away: not a breach
    w.at(0.0)                                          # vehicle 3 has no fix yet
    assert w.outcome.least_separation == math.inf and not w.open()
    w.station.present = [1, 2]                         # 3 not among those flying ...
    w.at(0.5, {3: (0, 1, 10)})
    assert w.outcome.least_separation == math.inf and not w.open()
    w.station.joining = {3: None}                      # ... until it joins
    w.at(1.0)
    assert list(w.open()) == [(1, 3)] and w.outcome.least_pair == (1, 3)


def test_an_episode_ends_when_fewer_than_two_vehicles_are_watched(tmp_path) -> None:
    w = Watch(tmp_path)
    w.station.present = [1, 2]
    w.at(0.0, {1: (0, 0, 10), 2: (1, 0, 10)})           # two watched: a breach
    assert list(w.open()) == [(1, 2)]
    w.fix(2, (1, 0, 10), 0.0, armed=False)              # it landed and disarmed
    w.at(0.75)
    assert not w.open() and w.episodes()[0]["end_s"] == 0.75
    assert w.outcome.least_separation == pytest.approx(1.0)


def test_a_small_d_safe_is_watched_too(tmp_path) -> None:
    w = Watch(tmp_path, d_safe=0.8)
    w.at(0.0, {1: (0, 0, 10), 2: (0.5, 0, 10), 3: (9, 0, 10)})
    assert list(w.open()) == [(1, 2)] and "(D_safe 0.8 m)" in w.outcome.breaches[0]


def test_the_time_of_the_least_distance_is_when_it_was_first_reached(tmp_path) -> None:
    w = Watch(tmp_path)
    w.at(0.0, {1: (0, 0, 10), 2: (1.0, 0, 10), 3: (20, 0, 10)})
    w.at(0.5, {2: (1.5, 0, 10)})
    w.at(1.0, {2: (1.0, 0, 10)})                       # as close again, not closer
    assert w.open()[(1, 2)]["time_s"] == 0.0 and w.open()[(1, 2)]["end_s"] == 1.0


def test_d_safe_zero_watches_the_separation_and_reports_no_breach(tmp_path) -> None:
    w = Watch(tmp_path, d_safe=0.0)
    w.at(0.0, {1: (0, 0, 10), 2: (0.5, 0, 10), 3: (9, 0, 10)})
    assert w.outcome.least_separation == pytest.approx(0.5) and w.outcome.least_pair == (1, 2)
    assert not w.open() and not w.outcome.breaches and not w.outcome.events


# ============================================================================ the copter prediction
DT = 0.01


def _enu_ned(v: np.ndarray) -> np.ndarray:  # its own inverse
    return np.stack([v[..., 1], v[..., 0], -v[..., 2]], axis=-1)


def _vehicle_sim_reference(x0: np.ndarray, schedule_at, seconds: float, settle: tuple, resp: CopterResponse) -> tuple:
    """vehicle_sim's own shaping of the desired velocity (FleetControl.d_vel, written apart from
    the prediction): rows hovering at ``x0``, flown ``settle = (velocity, seconds)`` first, then
    ``schedule_at(t)`` (the target each row has ``t`` s later) every DT for ``seconds``. Returns
    the desired position, velocity and acceleration where the schedule starts, and the velocities."""
    from vehicle_sim import control as C
    from vehicle_sim.control import FleetControl
    from vehicle_sim.physics import FleetPhysics

    n = x0.shape[0]
    ctl = FleetControl(FleetPhysics(n))
    ctl.vmax_xy[:], ctl.amax_xy[:], ctl.jmax_xy[:] = resp.speed_xy, resp.accel_xy, resp.jerk_xy
    ctl.vmax_up[:], ctl.vmax_dn[:], ctl.amax_z[:], ctl.jmax_z[:] = resp.speed_up, resp.speed_down, resp.accel_z, resp.jerk_z
    ctl.phys.pos[:] = _enu_ned(x0)
    ctl.phys.pos_est[:] = ctl.phys.pos
    ctl.armed[:] = True
    for i in range(n):
        ctl.init_pva(i)
    ctl.h_mode[:], ctl.v_mode[:] = C.H_VEL, C.V_VEL
    for _ in range(100):
        ctl.step(DT)
    ctl.t_vel[:] = _enu_ned(settle[0])
    for _ in range(int(round(settle[1] / DT))):
        ctl.step(DT)
    start = tuple(_enu_ned(a.copy()) for a in (ctl.d_pos, ctl.d_vel, ctl.d_acc))
    vs = [start[1]]
    for s in range(int(round(seconds / DT))):
        ctl.t_vel[:] = _enu_ned(schedule_at(s * DT))
        ctl.step(DT)
        vs.append(_enu_ned(ctl.d_vel.copy()))
    return start, np.array(vs)


@pytest.mark.parametrize("seed,limits", [
    (0, {}),                                                            # ArduPilot Copter's defaults
    (1, {}),
    (2, dict(accel_xy=3.0, jerk_xy=2.0, accel_z=1.5, jerk_z=1.2)),      # less jerk than acceleration
    (3, dict(accel_xy=2.0, jerk_xy=6.0, accel_z=0.7, jerk_z=4.0, speed_up=2.0, speed_down=1.0)),
])
def test_the_prediction_is_arducopters_shaping_sample_for_sample(seed: int, limits: dict) -> None:
    """Told one setpoint for the link's delay, another held (one hold per row), then braked: the
    prediction's velocities are vehicle_sim's shaped reference (ArduPilot's shape_vel_accel,
    written apart) at every 10 ms sample, with the lag added to the first segment, from a state
    with a velocity and an acceleration of its own, on to rest."""
    rng = np.random.default_rng(seed)
    n = 6
    x0 = np.column_stack([np.arange(n) * 30.0, np.zeros(n), np.full(n, 20.0)])
    flown = np.column_stack([rng.uniform(-6, 6, (n, 2)), rng.uniform(-1.4, 2.4, n)])
    told = np.column_stack([rng.uniform(-7, 7, (n, 2)), rng.uniform(-1.4, 2.4, n)])
    told[0] = 0.0                                          # one told to stop at once
    resp = CopterResponse(step=DT, **limits)
    told[:, 2] = np.clip(told[:, 2], -resp.speed_down, resp.speed_up)   # (vehicle_sim clips targets elsewhere)
    flown[:, 2] = np.clip(flown[:, 2], -resp.speed_down, resp.speed_up)
    delay, hold = 0.05, rng.uniform(0.2, 2.0, n)
    first = delay + resp.lag

    def schedule_at(t: float) -> np.ndarray:
        if t < first - 1e-9:
            return flown
        return np.where((t < first + hold - 1e-9)[:, None], told, 0.0)

    (xs, vs0, as0), reference = _vehicle_sim_reference(x0, schedule_at, 14.0, (flown, rng.uniform(0.3, 1.2)), resp)
    assert np.abs(as0).max() > 0.1                         # caught while still accelerating
    pred = resp.predict(xs, vs0, as0, [(delay, flown), (hold, told)])
    k = pred.velocities.shape[0]
    assert k < reference.shape[0]                          # it came to rest within the 14 s
    np.testing.assert_allclose(pred.velocities, reference[:k], rtol=0, atol=1e-9)
    assert np.abs(pred.velocities[-1]).max() < 0.05        # braked to rest
    # positions are the velocities integrated (semi-implicit, as the vehicle's reference)
    np.testing.assert_allclose(np.diff(pred.positions, axis=0), DT * pred.velocities[1:], rtol=0, atol=1e-12)
    np.testing.assert_allclose(pred.positions[0], xs)
    np.testing.assert_allclose(pred.times[:3], [0.0, DT, 2 * DT])


@pytest.mark.parametrize("limits", [{}, dict(accel_z=1.5, jerk_z=1.2)])
def test_from_a_full_descent_to_a_full_climb_the_prediction_is_arducopters_shaping(limits: dict) -> None:
    resp = CopterResponse(step=DT, lag=0.0, **limits)
    down, up = np.array([[0.0, 0.0, -resp.speed_down]]), np.array([[0.0, 0.0, resp.speed_up]])
    (xs, vs0, as0), reference = _vehicle_sim_reference(np.array([[0.0, 0.0, 40.0]]), lambda t: up if t < 3.0 - 1e-9 else 0 * up,
                                                       12.0, (down, 5.0), resp)
    assert abs(vs0[0, 2] + resp.speed_down) < 0.1           # (nearly) settled in the descent
    pred = resp.predict(xs, vs0, as0, [(3.0, up)])
    k = pred.velocities.shape[0]
    assert k < reference.shape[0]
    np.testing.assert_allclose(pred.velocities, reference[:k], rtol=0, atol=1e-9)


def test_the_prediction_keeps_the_acceleration_and_jerk_limits_and_comes_to_rest() -> None:
    rng = np.random.default_rng(11)
    n = 300
    resp = CopterResponse(accel_xy=2.0, accel_z=0.8, jerk_xy=4.0, jerk_z=3.0)
    x = rng.uniform(-50, 50, (n, 3))
    v = np.column_stack([rng.uniform(-7, 7, (n, 2)), rng.uniform(-1.5, 2.5, n)])
    a = np.column_stack([rng.uniform(-1, 1, (n, 2)), rng.uniform(-0.5, 0.5, n)])
    cmd, told = rng.uniform(-14, 14, (n, 3)), rng.uniform(-14, 14, (n, 3))
    pred = resp.predict(x, v, a, [(0.05, cmd), (rng.uniform(0.0, 3.0, n), told)])
    acc = np.concatenate([a[None], np.diff(pred.velocities, axis=0) / resp.step])
    assert np.hypot(acc[..., 0], acc[..., 1]).max() <= 2.0 + 1e-9
    assert np.abs(acc[..., 2]).max() <= 0.8 + 1e-9
    jerk = np.diff(acc, axis=0) / resp.step
    assert np.hypot(jerk[..., 0], jerk[..., 1]).max() <= 4.0 + 1e-6
    assert np.abs(jerk[..., 2]).max() <= 3.0 + 1e-6
    assert np.hypot(jerk[..., 0], jerk[..., 1]).max() >= 4.0 - 1e-6  # limits reached, not merely kept
    assert np.abs(acc[..., 2]).max() >= 0.8 - 1e-9
    assert np.abs(pred.velocities[-1]).max() < 0.05 and np.abs(acc[-1]).max() < 0.1


def test_told_more_than_its_limits_a_copter_flies_its_limits() -> None:
    resp = CopterResponse()
    x, still = np.zeros((3, 3)), np.zeros((3, 3))
    told = np.array([[30.0, 30.0, 0.0], [0.0, 0.0, 9.0], [0.0, 0.0, -9.0]])
    pred = resp.predict(x, still, None, [(0.0, still), (20.0, told)])
    v = pred.velocities[150]                                # 15 s in: settled at the target
    np.testing.assert_allclose(v[0], [10 / math.sqrt(2), 10 / math.sqrt(2), 0.0], atol=1e-6)  # WPNAV_SPEED, same heading
    np.testing.assert_allclose(v[1], [0.0, 0.0, 2.5], atol=1e-6)                          # WPNAV_SPEED_UP
    np.testing.assert_allclose(v[2], [0.0, 0.0, -1.5], atol=1e-6)                         # WPNAV_SPEED_DN
    assert np.hypot(pred.velocities[:, 0, 0], pred.velocities[:, 0, 1]).max() <= 10.0 + 1e-6


def test_the_lag_and_the_delay_fly_the_old_setpoint_and_then_the_new() -> None:
    """Flying 5 m/s east steadily, told to stop: the first 0.05 + 0.1 s are still flown at 5 m/s."""
    v = np.array([[5.0, 0.0, 0.0]])
    for lag in (0.1, 0.3):
        pred = CopterResponse(lag=lag).predict(np.zeros((1, 3)), v, None, [(0.05, v), (0.0, np.zeros((1, 3)))])
        steady = int(math.ceil((0.05 + lag) / 0.1 - 1e-9))
        np.testing.assert_allclose(pred.velocities[: steady + 1, 0], np.repeat(v, steady + 1, axis=0))
        assert pred.velocities[steady + 1, 0, 0] < 5.0
    # no lag, no delay: the braking starts at once
    pred = CopterResponse(lag=0.0).predict(np.zeros((1, 3)), v, None, [(0.0, np.zeros((1, 3)))])
    assert pred.velocities[1, 0, 0] < 5.0


def test_braking_from_ten_metres_per_second_takes_about_twenty_two_metres() -> None:
    v = np.array([[0.0, 10.0, 0.0]])
    pred = CopterResponse(lag=0.0).predict(np.zeros((1, 3)), v, None, [(0.0, np.zeros((1, 3)))])
    assert 20.0 <= pred.positions[-1, 0, 1] <= 24.0
    assert abs(pred.positions[-1, 0, 0]) < 1e-12 and abs(pred.positions[-1, 0, 2]) < 1e-12


def test_a_vehicle_at_rest_is_predicted_over_the_whole_schedule_and_max_time_caps_it() -> None:
    still = np.zeros((1, 3))
    pred = CopterResponse().predict(still, still, None, [(0.05, still), (2.0, still)])
    assert pred.times[-1] >= 2.15 - 1e-9 and np.all(pred.positions == 0.0)
    pred = CopterResponse(max_time=3.0).predict(still, still, None, [(0.05, still), (100.0, np.array([[4.0, 0, 0]]))])
    assert pred.positions.shape[0] == 31                    # 3 s of 0.1 s samples, and the start


@pytest.mark.parametrize("name", ["speed_xy", "speed_up", "speed_down", "accel_xy", "accel_z", "jerk_xy", "jerk_z",
                                  "step", "max_time"])
@pytest.mark.parametrize("value", [0.0, -1.0, math.nan, math.inf])
def test_a_limit_that_is_not_a_positive_number_is_refused(name: str, value: float) -> None:
    with pytest.raises(ValueError, match=name):
        CopterResponse(**{name: value})


def test_integer_and_list_inputs_are_predicted_as_floats() -> None:
    resp = CopterResponse()
    ints = resp.predict([[0, 0, 20], [5, 5, 20]], [[1, 0, 0], [0, 2, 1]], [[0, 0, 0], [1, 0, 0]],
                        [(0, [[1, 0, 0], [0, 2, 1]]), (1, [[30, 30, 0], [0, 0, -9]])])
    floats = resp.predict(np.array([[0.0, 0, 20], [5, 5, 20]]), np.array([[1.0, 0, 0], [0, 2, 1]]),
                          np.array([[0.0, 0, 0], [1, 0, 0]]),
                          [(0.0, np.array([[1.0, 0, 0], [0, 2, 1]])), (1.0, np.array([[30.0, 30, 0], [0, 0, -9]]))])
    np.testing.assert_allclose(ints.positions, floats.positions)
    still = resp.predict([[0, 0, 20]], [[0, 0, 0]], None, [(0, [[3, 0, 0]])])  # no acceleration given
    assert still.positions.dtype == float and still.positions[-1, 0, 0] > 0


def test_a_speed_limit_under_one_metre_per_second_is_kept() -> None:
    resp = CopterResponse(speed_xy=0.5, speed_up=0.3, speed_down=0.2)
    still = np.zeros((1, 3))
    pred = resp.predict(still, still, None, [(0.0, still), (10.0, np.array([[0.8, 0.0, 0.9]]))])
    np.testing.assert_allclose(pred.velocities[80, 0], [0.5, 0.0, 0.3], atol=1e-6)
    pred = resp.predict(still, still, None, [(0.0, still), (10.0, np.array([[0.0, -0.8, -0.9]]))])
    np.testing.assert_allclose(pred.velocities[80, 0], [0.0, -0.5, -0.2], atol=1e-6)


def test_with_nothing_scheduled_a_copter_brakes_at_once() -> None:
    resp = CopterResponse()
    x, v = np.zeros((2, 3)), np.array([[4.0, 0.0, 0.0], [0.0, 0.0, 0.0]])
    pred = resp.predict(x, v, None, [])
    assert pred.velocities[1, 0, 0] < 4.0                    # no lag held: braking from the first step
    assert np.abs(pred.velocities[-1]).max() < 0.05 and np.all(pred.positions[:, 1] == 0.0)
    rest = resp.predict(np.zeros((1, 3)), np.zeros((1, 3)), None, [])
    assert rest.positions.shape[0] == 2 and np.all(rest.positions == 0.0)  # at rest: done at once


def test_a_lag_must_be_a_non_negative_number() -> None:
    assert CopterResponse(lag=0.0).lag == 0.0
    for bad in (-0.1, math.nan, math.inf):
        with pytest.raises(ValueError, match="lag"):
            CopterResponse(lag=bad)


# ============================================================================ the gate's rule
def _signed(gxy: np.ndarray, gz: np.ndarray) -> np.ndarray:
    both = (gxy < 0) & (gz < 0)
    return np.where(both, gxy + gz, np.hypot(np.maximum(gxy, 0), np.maximum(gz, 0)))


def _worst_case(snap: FleetSnapshot, proposal: np.ndarray, hold: float, resp: CopterResponse, delay: float = 0.05):
    """The README's rule, recomputed from the prediction: each vehicle's predicted path (its
    setpoint for the delay, the proposal held, then braked) sampled 4 times per prediction step,
    with ``R_xy = 0.1 + 0.22 Δv_xy ramp(t) + a_xy τ² + half the sample spacing`` and
    ``R_z = 0.1 + 2.5 Δv_z ramp(t) + a_z τ²`` (``Δv``: the largest change among told - flown,
    sent - flown, told - rest, flown - rest). Returns (the fine samples (S, N, 3), R_xy (S, N), R_z (S, N))."""
    v, cmd = snap.velocities, snap.commands
    pred = resp.predict(snap.positions, v, snap.accelerations, [(delay, cmd), (hold, proposal)])
    X = pred.positions
    f = (np.arange(4) / 4)[None, :, None, None]
    fine = np.concatenate([(X[:-1, None] + f * (X[1:, None] - X[:-1, None])).reshape(-1, *X.shape[1:]), X[-1:]])
    t = np.arange(fine.shape[0]) * pred.step / 4
    ramp = np.minimum(1.0, t)[:, None]
    change = np.stack([proposal - v, cmd - v, proposal, v])
    dxy, dz = np.hypot(change[..., 0], change[..., 1]).max(axis=0), np.abs(change[..., 2]).max(axis=0)
    age = np.zeros(len(v)) if snap.fix_ages is None else np.asarray(snap.fix_ages, float)
    half = 0.5 * np.linalg.norm(np.diff(X, axis=0), axis=2).max(axis=0) / 4
    rxy = 0.1 + resp.accel_xy * age ** 2 + half + 0.22 * dxy * ramp
    rz = 0.1 + resp.accel_z * age ** 2 + 2.5 * dz * ramp
    return fine, rxy, rz


def _pair_gap(snap, proposal, holds, resp) -> float:
    """The worst-case least distance of vehicles 0 and 1 over every hold (README's rule)."""
    least = math.inf
    for hold in holds:
        X, rxy, rz = _worst_case(snap, proposal, hold, resp)
        rel = X[:, 0] - X[:, 1]
        g = _signed(np.hypot(rel[:, 0], rel[:, 1]) - rxy[:, 0] - rxy[:, 1], np.abs(rel[:, 2]) - rz[:, 0] - rz[:, 1])
        least = min(least, float(g.min()))
    return least


def _random_pair(rng: np.random.Generator):
    def velocity():
        return np.array([*rng.uniform(-5, 5, 2), rng.uniform(-1.2, 2.0)])

    x = np.array([[0.0, 0.0, 20.0], [*rng.uniform(-12, 12, 2), 20.0 + rng.uniform(-6, 6)]])
    v = np.stack([velocity(), velocity()]) * (rng.random((2, 1)) > 0.2)
    cmd = np.where(rng.random((2, 1)) > 0.5, v, np.stack([velocity(), velocity()]))
    prop = np.stack([velocity(), velocity()]) * (rng.random((2, 1)) > 0.15)
    acc = rng.uniform(-0.6, 0.6, (2, 3)) if rng.random() > 0.5 else None
    ages = rng.uniform(0.0, 0.4, 2) if rng.random() > 0.3 else None
    holds = tuple(sorted(rng.choice([0.1, 0.3, 1.0, 2.0], size=int(rng.integers(1, 3)), replace=False)))
    return FleetSnapshot(x, v, cmd, ages, acc), prop, holds


def _stacked_pair(rng: np.random.Generator):
    """One above the other (the vertical margin decides), climbing or descending."""
    snap, prop, holds = _random_pair(rng)
    x = snap.positions.copy()
    x[1] = x[0] + [*rng.uniform(-1.0, 1.0, 2), rng.choice([-1, 1]) * rng.uniform(5.0, 12.0)]
    prop = prop.copy()
    prop[:, :2] *= 0.2
    return FleetSnapshot(x, snap.velocities, snap.commands, snap.fix_ages, snap.accelerations), prop, holds


@pytest.mark.parametrize("seed", range(52))
def test_a_proposal_passes_exactly_when_the_readme_rule_keeps_d_safe(seed: int) -> None:
    """Set D_safe a hair above the pair's worst-case least distance by the README's rule: the
    gate must refuse the proposal; a little under: it must send it unchanged. So no term of the
    margin (floor, tracking, the fix's age, the sample spacing, every velocity change, the lag
    and the delay of the prediction) can be dropped or inflated without this failing. (Under:
    by 0.1 m, since the gate predicts every hold and level at once, on until the last of them
    has stopped, and a vehicle below the stopped speed still creeps a few centimetres.)"""
    rng = np.random.default_rng(seed)
    snap, prop, holds = _random_pair(rng) if seed < 40 else _stacked_pair(rng)
    resp = CopterResponse()
    g = _pair_gap(snap, prop, holds, resp)
    if not g > 0.3:  # already overlapping: not what this test is about (the draws are fixed)
        return
    above = SafetyGate(g + 0.005, resp).filter(snap, prop, holds)
    assert above.proposed_ok is False  # (sent as it is only if braking keeps no more: then not ok)
    assert above.intervened or not above.ok
    below = SafetyGate(g - 0.1, resp).filter(snap, prop, holds)
    assert below.proposed_ok is True and below.ok and not below.intervened
    np.testing.assert_array_equal(below.velocities, prop)
    assert below.pair == (0, 1) and g - 0.1 - 1e-9 <= below.least_distance <= g + 1e-9


@pytest.mark.parametrize("seed", range(12))
def test_a_keep_out_is_kept_exactly_as_the_readme_rule_says(seed: int) -> None:
    """The same for a keep-out (radius + D_safe/2 round its centre, the vehicle anywhere within
    its uncertainty): a hair inside refuses the proposal, a hair outside passes it unchanged, and
    the clearance the decision reports is the rule's."""
    from gcs.rhc import Obstacle

    rng = np.random.default_rng(100 + seed)
    snap, prop, holds = _random_pair(rng)
    snap = FleetSnapshot(snap.positions[:1], snap.velocities[:1], snap.commands[:1],
                         None if snap.fix_ages is None else snap.fix_ages[:1],
                         None if snap.accelerations is None else snap.accelerations[:1])
    prop = prop[:1]
    resp, d_safe = CopterResponse(), 2.0
    centre = snap.positions[0] + np.array([*rng.uniform(-9, 9, 2), rng.uniform(-5, 5)])
    least = math.inf
    for hold in holds:
        X, rxy, rz = _worst_case(snap, prop, hold, resp)
        rel = X[:, 0] - centre
        least = min(least, float(_signed(np.hypot(rel[:, 0], rel[:, 1]) - rxy[:, 0], np.abs(rel[:, 2]) - rz[:, 0]).min()))
    if not least > d_safe / 2 + 0.3:
        return
    inside = SafetyGate(d_safe, resp, obstacles=[Obstacle(tuple(centre), least - d_safe / 2 + 0.005)]).filter(snap, prop, holds)
    assert not inside.proposed_ok and (inside.intervened or not inside.ok)
    outside = SafetyGate(d_safe, resp, obstacles=[Obstacle(tuple(centre), least - d_safe / 2 - 0.05)]).filter(snap, prop, holds)
    assert outside.proposed_ok and outside.ok and not outside.intervened
    assert 0.0 <= outside.obstacle_clearance <= 0.05 + 1e-9  # (the creep: see the test above)
    assert outside.least_distance == math.inf and outside.pair is None  # one vehicle: no pair


def test_a_vehicle_heading_into_a_keep_out_is_stopped_short_of_it() -> None:
    from gcs.rhc import Obstacle

    x = np.array([[0.0, 0.0, 20.0], [0.0, 40.0, 20.0]])
    v = np.array([[6.0, 0.0, 0.0], [0.0, 0.0, 0.0]])
    wall = Obstacle((20.0, 0.0, 20.0), 4.0)
    gate = SafetyGate(3.0, CopterResponse(), obstacles=[wall])
    d = gate.filter(FleetSnapshot(x, v, v), v, (0.1, 1.0))
    assert not d.proposed_ok and d.ok and d.obstacle_clearance >= 0
    assert d.levels[1] == 0 and d.levels[0] > 0 and d.cause == (0, 0)
    assert "near a keep-out" in d.describe()
    pred = CopterResponse().predict(x[:1], v[:1], None, [(0.05, v[:1]), (1.0, d.velocities[:1])])
    assert np.linalg.norm(pred.positions[:, 0] - wall.center, axis=1).min() >= 4.0 + 1.5
    # already inside its keep-out: held to what braking keeps (no worse), and said to be unsafe
    x_in = np.array([[17.0, 0.0, 20.0], [0.0, 40.0, 20.0]])
    d = gate.filter(FleetSnapshot(x_in, v, v), v, (0.1,))
    braked = gate.filter(FleetSnapshot(x_in, v, v), np.zeros_like(v), (0.1,))
    assert not d.ok and not d.proposed_ok and d.levels[0] > 0 and d.levels[1] == 0
    assert braked.obstacle_clearance < 0 and d.obstacle_clearance >= braked.obstacle_clearance - 1e-9


def _fleet(rng: np.random.Generator, n: int, d_safe: float):
    """``n`` vehicles on a jittered grid, each flying a velocity of its own, all told to cross
    the fleet at up to 6 m/s (paths meeting near the middle)."""
    cols = int(math.ceil(math.sqrt(n)))
    k = np.arange(n)
    x = np.column_stack([(k % cols) * 2.2 * d_safe, (k // cols) * 2.2 * d_safe, np.full(n, 20.0)])
    x += rng.uniform(-0.3, 0.3, x.shape) * d_safe
    v = np.column_stack([rng.uniform(-3, 3, (n, 2)), rng.uniform(-0.5, 0.5, n)])
    goal = x[rng.permutation(n)] + rng.uniform(-1, 1, x.shape)
    prop = goal - x
    prop *= (rng.uniform(1.0, 6.0, n) / np.maximum(np.linalg.norm(prop, axis=1), 1e-9))[:, None]
    prop[:, 2] = np.clip(prop[:, 2], -1.0, 1.5)
    return FleetSnapshot(x, v, v.copy(), rng.uniform(0.0, 0.15, n), rng.uniform(-0.5, 0.5, (n, 3))), prop


@pytest.mark.parametrize("seed", range(10))
def test_what_the_gate_sends_keeps_d_safe_on_the_predicted_paths_and_is_never_worse_than_braking(seed: int) -> None:
    from gcs.safety.gate import BRAKE, FULL

    rng = np.random.default_rng(seed)
    d_safe, n = float(rng.uniform(2.0, 4.0)), int(rng.integers(4, 10))
    snap, prop = _fleet(rng, n, d_safe)
    holds = (0.1, 0.3)
    gate = SafetyGate(d_safe, CopterResponse(), priority=list(rng.permutation(n)))
    d = gate.filter(snap, prop, holds)
    # each vehicle is sent its proposal scaled by its level's factor: 1 as proposed, 0 braked
    c = np.einsum("ij,ij->i", d.velocities, prop) / np.einsum("ij,ij->i", prop, prop)
    np.testing.assert_allclose(d.velocities, c[:, None] * prop, atol=1e-12)
    assert np.all((c >= 0) & (c <= 1))
    assert np.all((c == 1) == (d.levels == FULL)) and np.all((c == 0) == (d.levels == BRAKE))
    for lo in range(BRAKE + 1):  # a higher level is never faster
        for hi in range(lo + 1, BRAKE + 1):
            if np.any(d.levels == lo) and np.any(d.levels == hi):
                assert c[d.levels == lo].min() > c[d.levels == hi].max()
    if d.proposed_ok:
        assert d.ok and not d.intervened and np.all(d.velocities == prop)
    assert d.ok == (d.least_distance >= d_safe - 1e-9)
    # never worse than braking every vehicle (up to the creep: a prediction of braking alone
    # stops sooner, when its own last vehicle is under the stopped speed, than one that also
    # holds the proposal; a vehicle "stopped" still creeps a centimetre or so after that)
    braked = gate.filter(snap, np.zeros_like(prop), holds)
    assert d.least_distance >= min(d_safe, braked.least_distance) - 0.05
    if d.ok:  # the README's rule holds for every pair of what is sent (the creep aside: see above)
        for i in range(n):
            for j in range(i + 1, n):
                pair = FleetSnapshot(*(None if a is None else a[[i, j]] for a in
                                       (snap.positions, snap.velocities, snap.commands, snap.fix_ages, snap.accelerations)))
                assert _pair_gap(pair, d.velocities[[i, j]], holds, CopterResponse()) >= d_safe - 0.1


def test_the_draws_above_are_not_trivial() -> None:
    """The gate changes most of the fleets of the test above, and most of those end ok."""
    changed, ok = 0, 0
    for seed in range(10):
        rng = np.random.default_rng(seed)
        d_safe, n = float(rng.uniform(2.0, 4.0)), int(rng.integers(4, 10))
        snap, prop = _fleet(rng, n, d_safe)
        d = SafetyGate(d_safe, CopterResponse(), priority=list(rng.permutation(n))).filter(snap, prop, (0.1, 0.3))
        changed, ok = changed + d.intervened, ok + (d.intervened and d.ok)
    assert changed >= 5 and ok >= 3


def test_the_partner_gives_way_only_once_the_later_vehicle_is_braked() -> None:
    """Vehicle 1 (right of way) flies at vehicle 2, hovering and told to stay: 2 is braked first
    (it has nothing to give), then 1 is slowed, and what is sent keeps D_safe."""
    from gcs.safety.gate import BRAKE

    x = np.array([[0.0, 0.0, 20.0], [22.0, 0.0, 20.0]])
    v = np.array([[5.0, 0.0, 0.0], [0.0, 0.0, 0.0]])
    d = SafetyGate(3.0, CopterResponse()).filter(FleetSnapshot(x, v, v), v, (3.0,))
    assert d.ok and not d.proposed_ok
    assert d.levels[1] == BRAKE and 0 < d.levels[0] < BRAKE
    assert 0 < d.velocities[0, 0] < 5.0 and np.all(d.velocities[1] == 0)
    assert d.cause == (0, 1) and "slowed 1; braked 2 for vehicles 1 and 2" in d.describe()
    pred = CopterResponse().predict(x, v, None, [(0.05, v), (3.0, d.velocities)])
    assert np.linalg.norm(pred.positions[:, 0] - pred.positions[:, 1], axis=1).min() >= 3.0


def test_a_pair_too_close_for_its_speed_is_held_to_what_braking_keeps_and_said_unsafe() -> None:
    """Side by side 10 m apart at 4 m/s, told to go on, D_safe 12 m: nothing keeps D_safe and
    going on is no worse than braking, so it is sent as it is with ok False and the README's
    least distance: 10 - 2 (0.1 + 0.22 x 4 + half of 0.4 m / 4)."""
    x = np.array([[0.0, 0.0, 20.0], [0.0, 10.0, 20.0]])
    v = np.array([[4.0, 0.0, 0.0], [4.0, 0.0, 0.0]])
    d = SafetyGate(12.0, CopterResponse()).filter(FleetSnapshot(x, v, v), v, (0.3,))
    assert not d.ok and not d.proposed_ok and not d.intervened
    assert d.least_distance == pytest.approx(10 - 2 * (0.1 + 0.88 + 0.05)) and d.pair == (0, 1)
    assert d.cause == (0, 1)
    assert d.describe([7, 9]) == ("passed as proposed for vehicles 7 and 9 (predicted least separation 7.94 m, "
                                  "vehicles 7 and 9, vs D_safe 12 m): UNSAFE, the best the gate could do")
    # stacked 10 m apart, both climbing 1 m/s: R_z = 0.1 + 2.5 x 1 each, no sample spacing in z
    x = np.array([[0.0, 0.0, 20.0], [0.0, 0.0, 30.0]])
    v = np.array([[0.0, 0.0, 1.0], [0.0, 0.0, 1.0]])
    d = SafetyGate(6.0, CopterResponse()).filter(FleetSnapshot(x, v, v), v, (0.3,))
    assert not d.ok and d.least_distance == pytest.approx(10 - 2 * 2.6)


@pytest.mark.parametrize("offset,ages,least", [
    ((2.0, 0.0, 0.0), (0.2, 0.4), 2.0 - 0.2 - 2.5 * (0.04 + 0.16)),   # horizontal: a_xy tau^2
    ((0.0, 0.0, 2.0), (0.2, 0.4), 2.0 - 0.2 - 1.0 * (0.04 + 0.16)),   # vertical: a_z tau^2
    ((1.2, 1.6, 0.0), (0.0, 0.0), 2.0 - 0.2),
    ((1.5, 0.0, 2.0), (0.0, 0.0), math.hypot(1.3, 1.8)),               # a gap on both axes
    ((0.1, 0.0, 0.1), (0.0, 0.0), -0.1 - 0.1),                         # overlapping on both: the sum
    ((0.0, 0.1, 0.7), (0.0, 0.0), 0.5),                                # overlapping across, 0.5 m apart up
    ((2.0, 0.0, 0.0), (-0.5, -1.0), 2.0 - 0.2),                        # a fix "from the future" is fresh
])
def test_vehicles_at_rest_have_the_readme_uncertainty(offset, ages, least) -> None:
    x = np.array([[0.0, 0.0, 20.0], np.add([0.0, 0.0, 20.0], offset)])
    snap = FleetSnapshot(x, np.zeros((2, 3)), np.zeros((2, 3)), np.array(ages))
    d = SafetyGate(3.0, CopterResponse()).filter(snap, np.zeros((2, 3)), (0.1, 0.3))
    assert d.least_distance == pytest.approx(least) and d.pair == (0, 1)
    assert not d.ok and not d.intervened


def test_a_vehicle_never_heard_is_anywhere_and_no_fix_age_means_a_fresh_one() -> None:
    x = np.array([[0.0, 0.0, 20.0], [30.0, 0.0, 20.0]])
    still = np.zeros((2, 3))
    gate = SafetyGate(3.0, CopterResponse())
    never = gate.filter(FleetSnapshot(x, still, still, np.array([0.0, math.inf])), still, 0.1)
    assert never.least_distance < -1e5 and not never.ok
    fresh = gate.filter(FleetSnapshot.still(x), still, 0.1)
    assert fresh.least_distance == math.inf  # 30 m apart at rest: no pair within reach
    assert fresh.ok and fresh.pair is None and fresh.describe() == "passed as proposed (no pair within reach)"


def test_a_single_hold_is_the_same_as_a_tuple_of_it() -> None:
    x = np.array([[0.0, 0.0, 20.0], [12.0, 0.0, 20.0]])
    v = np.array([[3.0, 0.0, 0.0], [-3.0, 0.0, 0.0]])
    gate = SafetyGate(3.0, CopterResponse())
    a, b = gate.filter(FleetSnapshot(x, v, v), v, 1.0), gate.filter(FleetSnapshot(x, v, v), v, (1.0,))
    np.testing.assert_array_equal(a.velocities, b.velocities)
    assert (a.ok, a.least_distance, a.pair) == (b.ok, b.least_distance, b.pair)
    # and a longer hold is checked as such: what passes held 0.1 s may not pass held 1 s
    short, both = gate.filter(FleetSnapshot(x, v, v), v, 0.1), gate.filter(FleetSnapshot(x, v, v), v, (0.1, 1.0))
    assert short.proposed_ok and not both.proposed_ok


def test_a_big_fleet_finds_its_close_pairs_through_the_tree() -> None:
    """Over 64 vehicles the pairs within reach come from a kd-tree: the verdict on a head-on
    pair inside a fleet of 80 at rest is the verdict on the pair alone."""
    g = np.arange(80)
    x = np.column_stack([(g % 10) * 25.0, (g // 10) * 25.0, np.full(80, 20.0)])
    x[1] = x[0] + [9.0, 0.0, 0.0]   # vehicle 1 moved next to 0, then both flying at each other
    v = np.zeros_like(x)
    v[0], v[1] = [3.0, 0.0, 0.0], [-3.0, 0.0, 0.0]
    gate = SafetyGate(3.0, CopterResponse())
    big = gate.filter(FleetSnapshot(x, v, v), v, (0.1, 1.0))
    alone = gate.filter(FleetSnapshot(x[:2], v[:2], v[:2]), v[:2], (0.1, 1.0))
    assert not big.proposed_ok and big.cause == (0, 1) and big.pair == (0, 1)
    np.testing.assert_array_equal(big.velocities[:2], alone.velocities)
    assert np.all(big.levels[2:] == 0) and big.least_distance == pytest.approx(alone.least_distance)
    quiet = gate.filter(FleetSnapshot.still(x[2:]), np.zeros((78, 3)), 0.1)   # 25 m apart at rest
    assert quiet.ok and quiet.least_distance >= 3.0


def test_the_paper_model_gate_slows_the_vehicles_involved_and_tree_agrees_with_all_pairs() -> None:
    from gcs.safety.gate import BRAKE, SLOW

    x = np.array([[-10.0, 0.0, 10.0], [0.0, -10.0, 10.0], [40.0, 40.0, 10.0]])
    v = np.array([[8.0, 0.0, 0.0], [0.0, 8.0, 0.0], [1.0, 0.0, 0.0]])  # 1 and 2 cross at the origin
    for search in ("all", "tree"):
        gate = SafetyGate(2.0, IdealResponse(), pair_search=search)
        d = gate.filter(FleetSnapshot.still(x), v, (0.1, 2.0))        # checked over the longest hold
        assert d.ok and not d.proposed_ok and d.intervened
        assert d.levels[2] == 0 and np.all(d.velocities[2] == v[2])
        moved = d.levels[:2]
        assert set(moved.tolist()) <= {0, SLOW, BRAKE} and moved.max() > 0
        for i in range(2):
            s = np.linalg.norm(d.velocities[i]) / 8.0
            assert d.levels[i] == (0 if s == 1 else BRAKE if s == 0 else SLOW)
        t = np.linspace(0, 2.0, 2001)[:, None]
        gap = np.linalg.norm((x[0] + t * d.velocities[0]) - (x[1] + t * d.velocities[1]), axis=1).min()
        assert gap >= 2.0 - 1e-6 and d.least_distance == pytest.approx(gap, abs=1e-3)
        assert gate.filter(FleetSnapshot.still(x), v, 0.1).proposed_ok   # 0.1 s of it is safe


def test_the_small_helpers_say_what_they_promise() -> None:
    from gcs.safety.gate import GateDecision, planning_room, tracking_ramp

    assert planning_room(5.0) == pytest.approx(0.1 + 0.22 * 5.0) and planning_room(0) == pytest.approx(0.1)
    np.testing.assert_allclose(tracking_ramp(np.array([0.0, 0.25, 1.0, 3.0])), [0.0, 0.25, 1.0, 1.0])
    s = FleetSnapshot.still([[1, 2, 3], [4, 5, 6]])
    assert s.positions.dtype == float and np.all(s.velocities == 0) and np.all(s.commands == 0)
    assert s.velocities.shape == s.commands.shape == (2, 3) and s.fix_ages is None and s.accelerations is None
    d = GateDecision(np.zeros((3, 3)), True, 5.0, (0, 2), np.array([0, 1, 2]), 3.0, False)
    assert d.intervened and d.changed.tolist() == [1, 2]
    assert not GateDecision(np.zeros((2, 3)), True, 5.0, None, np.array([0, 0]), 3.0, True).intervened


def test_the_later_vehicle_is_only_slowed_when_slowing_is_enough() -> None:
    """Closing at 2 m/s each, 11.5 m apart, a horizon's plan: the one without the right of way
    is slowed to half its speed (not braked), the other goes on as proposed."""
    from gcs.safety.gate import SLOW

    x = np.array([[0.0, 0.0, 20.0], [11.5, 0.0, 20.0]])
    v = np.array([[2.0, 0.0, 0.0], [-2.0, 0.0, 0.0]])
    for first, second in ((0, 1), (1, 0)):
        d = SafetyGate(3.0, CopterResponse(), priority=[first, second]).filter(FleetSnapshot(x, v, v), v, (1.0,))
        assert d.ok and d.levels[first] == 0 and d.levels[second] == SLOW
        np.testing.assert_allclose(d.velocities[second], 0.5 * v[second])
        assert d.describe() == (f"slowed {second + 1} for vehicles 1 and 2 (predicted least separation "
                                f"{d.least_distance:.2f} m, vehicles 1 and 2, vs D_safe 3 m)")


def test_d_safe_zero_lets_everything_through() -> None:
    x = np.array([[0.0, 0.0, 20.0], [0.5, 0.0, 20.0]])
    v = np.array([[2.0, 0.0, 0.0], [-2.0, 0.0, 0.0]])
    d = SafetyGate(0.0, CopterResponse()).filter(FleetSnapshot(x, v, v), v, (0.1, 0.3))
    assert d.ok and d.proposed_ok and not d.intervened and d.least_distance == math.inf


def test_a_vehicle_clear_of_a_keep_out_is_not_slowed_for_a_pair_elsewhere() -> None:
    """A pair conflicts while a third vehicle creeps towards a keep-out it stays clear of (by
    less than braking would): only the pair is changed, and the keep-out does not hide it."""
    from gcs.rhc import Obstacle

    x = np.array([[0.0, 0.0, 20.0], [11.5, 0.0, 20.0], [0.0, 30.0, 20.0]])
    v = np.array([[2.0, 0.0, 0.0], [-2.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    gate = SafetyGate(3.0, CopterResponse(), obstacles=[Obstacle((0.0, 34.0, 20.0), 0.0)])
    d = gate.filter(FleetSnapshot(x, v, v), v, (1.0,))
    braked = gate.filter(FleetSnapshot(x, v, v), np.zeros_like(v), (1.0,))
    assert d.ok and not d.proposed_ok and d.cause == (0, 1)
    assert d.levels[0] == 0 and d.levels[1] > 0 and d.levels[2] == 0
    assert 0.0 < d.obstacle_clearance < braked.obstacle_clearance - 0.5


def test_a_vehicle_flying_out_of_a_keep_out_is_let_out() -> None:
    from gcs.rhc import Obstacle

    x, v = np.array([[17.0, 0.0, 20.0]]), np.array([[-3.0, 0.0, 0.0]])
    d = SafetyGate(3.0, CopterResponse(), obstacles=[Obstacle((20.0, 0.0, 20.0), 4.0)]).filter(FleetSnapshot(x, v, v), v, (0.1, 0.3))
    assert not d.ok and not d.intervened and np.all(d.velocities == v)  # inside: said; but not held there


def test_a_far_head_on_pair_in_a_big_fleet_is_still_found() -> None:
    """14 m apart, closing at 3 m/s each: within both reaches plus D_safe, not within one reach
    twice less D_safe; the tree must still return it."""
    g = np.arange(80)
    x = np.column_stack([(g % 10) * 25.0, (g // 10) * 25.0, np.full(80, 20.0)])
    x[1] = x[0] + [14.0, 0.0, 0.0]
    v = np.zeros_like(x)
    v[0], v[1] = [3.0, 0.0, 0.0], [-3.0, 0.0, 0.0]
    d = SafetyGate(3.0, CopterResponse()).filter(FleetSnapshot(x, v, v), v, (0.1, 1.0))
    assert not d.proposed_ok and d.levels[:2].max() > 0 and np.all(d.levels[2:] == 0)


def test_the_paper_model_gate_keeps_priority_obstacles_and_never_speeds_up() -> None:
    from gcs.rhc import Obstacle

    x = np.array([[-10.0, 0.0, 10.0], [0.0, -10.0, 10.0], [40.0, 40.0, 10.0], [60.0, 0.0, 10.0]])
    v = np.array([[8.0, 0.0, 0.0], [0.0, 8.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 0.0]])
    for priority, yields in ((None, 1), ([1, 0, 2, 3], 0)):
        d = SafetyGate(2.0, IdealResponse(), priority=priority).filter(FleetSnapshot.still(x), v, (0.1, 2.0))
        assert d.ok and d.pair == (0, 1) and d.d_safe == 2.0 and d.levels.shape == (4,)
        assert d.levels[yields] > 0 and d.levels[1 - yields] == 0 and np.all(d.levels[2:] == 0)
        c = np.linalg.norm(d.velocities, axis=1) / np.maximum(np.linalg.norm(v, axis=1), 1e-12)
        np.testing.assert_allclose(d.velocities, c[:, None] * v)
        assert np.all(c <= 1.0 + 1e-12)
    # a keep-out on vehicle 4's way: refused, slowed to stop short of it, clearance reported
    wall = Obstacle((60.0, 10.0, 10.0), 2.0)
    go = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, 8.0, 0.0]])
    d = SafetyGate(2.0, IdealResponse(), obstacles=[wall]).filter(FleetSnapshot.still(x), go, (1.0,))
    assert not d.proposed_ok and d.ok and d.levels[3] > 0 and 0.0 <= d.obstacle_clearance < 5.0
    assert 10.0 - np.linalg.norm(d.velocities[3]) * 1.0 >= 2.0 + 1.0 - 1e-6   # radius + D_safe/2


def test_pair_index_is_a_tree_only_when_asked_for() -> None:
    x = np.array([[0.0, 0.0, 10.0], [5.0, 0.0, 10.0]])
    assert SafetyGate(2.0, IdealResponse()).pair_index(x) is None
    assert SafetyGate(2.0, IdealResponse(), pair_search="tree").pair_index(x) is not None


def test_describe_lists_every_vehicle_of_a_level_and_an_ok_verdict_has_no_warning() -> None:
    from gcs.safety.gate import BRAKE, GateDecision, SLOW

    d = GateDecision(np.zeros((4, 3)), True, 3.456, (1, 3), np.array([SLOW, 0, SLOW, BRAKE]), 3.0, False, cause=(0, 2))
    assert d.describe() == ("slowed 1, 3; braked 4 for vehicles 1 and 3 (predicted least separation 3.46 m, "
                            "vehicles 2 and 4, vs D_safe 3 m)")
    assert d.describe(["a", "b", "c", "d"]).startswith("slowed a, c; braked d for vehicles a and c")
