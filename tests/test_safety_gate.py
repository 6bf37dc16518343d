"""The safety gate on a copter's real dynamics, without sockets (:mod:`gcs.safety.gate`).

The vehicles are ``vehicle_sim``'s airframes and onboard controllers (ArduPilot's shaping, the
position and velocity loops, the airframe; written apart from the gate's prediction, which is
what they test). The ground station's part is played here by a plain loop: telemetry every
0.1 s (the fix a little late), the most aggressive proposal there is (every vehicle straight at
its slot at full speed, paths crossing), the gate at 10 Hz, the setpoint reaching the vehicle
after a delay. Separation is judged from the airframes' true positions at every physics step,
by code that shares nothing with the gate.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from gcs.safety import CopterResponse, FleetSnapshot, SafetyGate
from gcs.safety.gate import TRACKING_FLOOR, TRACKING_XY, TRACKING_Z, tracking_ramp
from vehicle_sim import control as C
from vehicle_sim.control import FleetControl
from vehicle_sim.physics import FleetPhysics

DT = 0.01          # physics step (s)
TICK = 0.1         # telemetry and setpoint period (s)
DELAY = 0.05       # uplink: a setpoint acts this late
FIX_AGE = 0.05     # a fix is this old when the gate sees it
SETTINGS = settings(max_examples=12, deadline=None, derandomize=True,
                    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])


def enu_to_ned(v: np.ndarray) -> np.ndarray:
    return np.stack([v[..., 1], v[..., 0], -v[..., 2]], axis=-1)


ned_to_enu = enu_to_ned  # the swap is its own inverse


def hovering(positions: np.ndarray, *, wind=(0.0, 0.0, 0.0), noise: float = 0.0, seed: int = 0) -> FleetControl:
    """Copters hovering at ``positions`` (z up), in velocity control, settled."""
    n = positions.shape[0]
    ctl = FleetControl(FleetPhysics(n, wind_ned=wind, noise=noise, seed=seed))
    ctl.phys.pos[:] = enu_to_ned(positions)
    ctl.phys.pos_est[:] = ctl.phys.pos
    ctl.armed[:] = True
    for i in range(n):
        ctl.init_pva(i)
    ctl.h_mode[:], ctl.v_mode[:] = C.H_VEL, C.V_VEL
    for _ in range(200):
        ctl.step(DT)
    return ctl


def fly_through_gate(starts: np.ndarray, targets: np.ndarray, d_safe: float, speed: float, seconds: float,
                     gate_on: bool = True, **physics) -> tuple[float, float, int]:
    """(least true separation, final RMS error, sets the gate changed) of a crossing flight."""
    ctl = hovering(starts, **physics)
    n = starts.shape[0]
    gate = SafetyGate(d_safe, CopterResponse(), delay=DELAY)
    sent = np.zeros((n, 3))          # what each vehicle flies now (after the delay)
    pending: list[tuple[float, np.ndarray]] = []
    least, changed, t = math.inf, 0, 0.0
    fix = (ned_to_enu(ctl.phys.pos.copy()), ned_to_enu(ctl.phys.vel.copy()))
    v_before = fix[1]
    for tick in range(int(round(seconds / TICK))):
        x, v = fix
        a = (v - v_before) / TICK  # from two fixes, as the station estimates it
        v_before = v
        gap = targets - x
        dist = np.linalg.norm(gap, axis=1)
        want = gap / np.maximum(dist, 1e-9)[:, None] * np.minimum(speed, 0.7 * dist)[:, None]
        if gate_on:
            x_now = x + v * FIX_AGE  # dead-reckoned, as the station does
            decision = gate.filter(FleetSnapshot(x_now, v, sent, np.full(n, FIX_AGE), a), want, (TICK, 3 * TICK))
            changed += decision.intervened
            command = decision.velocities
        else:
            command = want
        pending.append((t + DELAY, command))
        for _ in range(int(round(TICK / DT))):
            t += DT
            while pending and pending[0][0] <= t + 1e-12:
                sent = pending.pop(0)[1]
                ctl.t_vel[:] = enu_to_ned(sent)
            ctl.step(DT)
            p = ctl.phys.pos
            d = np.linalg.norm(p[:, None] - p[None], axis=2)
            d[np.diag_indices(n)] = np.inf
            least = min(least, float(d.min()))
            if abs(t - (tick + 1) * TICK + FIX_AGE) < DT / 2:  # the fix the next tick sees
                fix = (ned_to_enu(ctl.phys.pos.copy()), ned_to_enu(ctl.phys.vel.copy()))
    x = ned_to_enu(ctl.phys.pos)
    return least, float(np.sqrt(np.mean(np.sum((x - targets) ** 2, axis=1)))), changed


# ----------------------------------------------------------------------------- layouts
def layout(kind: str, n: int, spacing: float, centre: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    if kind == "line":
        return centre + np.column_stack([(np.arange(n) - (n - 1) / 2) * spacing, np.zeros(n), np.zeros(n)])
    if kind == "circle":
        r = max(spacing * n / (2 * math.pi), spacing)
        a = 2 * math.pi * np.arange(n) / n
        return centre + np.column_stack([r * np.cos(a), r * np.sin(a), np.zeros(n)])
    if kind == "grid":
        cols = int(math.ceil(math.sqrt(n)))
        k = np.arange(n)
        return centre + np.column_stack([(k % cols - (cols - 1) / 2) * spacing, (k // cols - (cols - 1) / 2) * spacing, np.zeros(n)])
    if kind == "v":
        k = np.arange(n)
        side = np.where(k % 2 == 0, 1.0, -1.0) * ((k + 1) // 2)
        return centre + np.column_stack([side * spacing * 0.7, -np.abs(side) * spacing * 0.7, np.zeros(n)])
    # random, at least ``spacing`` apart
    pts: list[np.ndarray] = []
    box = spacing * math.sqrt(n) * 1.5
    while len(pts) < n:
        p = centre + np.array([*rng.uniform(-box, box, 2), 0.0])
        if all(np.linalg.norm(p - q) >= spacing for q in pts):
            pts.append(p)
    return np.array(pts)


@st.composite
def crossing_cases(draw):
    n = draw(st.integers(8, 32))
    d_safe = draw(st.floats(2.0, 5.0))
    speed = draw(st.floats(3.0, 15.0))
    seed = draw(st.integers(0, 2 ** 16))
    rng = np.random.default_rng(seed)
    spacing = d_safe * draw(st.floats(1.6, 3.0))
    start_kind = draw(st.sampled_from(["grid", "line", "circle", "random"]))
    target_kind = draw(st.sampled_from(["line", "v", "circle", "grid", "random"]))
    starts = layout(start_kind, n, spacing, np.array([0.0, 0.0, 20.0]), rng)
    targets = layout(target_kind, n, spacing, np.array([rng.uniform(-10, 10), rng.uniform(-10, 10), 20.0 + rng.uniform(-3, 3)]), rng)
    targets = targets[rng.permutation(n)]  # crossing paths: slots dealt at random
    return starts, targets, d_safe, speed


# ----------------------------------------------------------------------------- the prediction
@SETTINGS
@given(seed=st.integers(0, 2 ** 16), hold=st.sampled_from([0.1, 0.3, 1.0]))
def test_the_copters_stay_within_the_uncertainty_the_gate_allows_them(seed: int, hold: float) -> None:
    """The assumption the guarantee rests on: from any state reached by a random velocity step,
    a copter told a new velocity (after the link's delay), held, then braked, stays within the
    gate's horizontal and vertical uncertainty of the predicted path, all along it."""
    rng = np.random.default_rng(seed)
    ctl = hovering(np.zeros((1, 3)) + [0, 0, 20.0])

    def draw():
        v = np.array([*rng.uniform(-10, 10, 2), rng.uniform(-1.5, 2.5)])
        v[:2] *= min(1.0, 10.0 / max(np.hypot(*v[:2]), 1e-9))
        return v

    before, after = draw(), draw() * (rng.random() > 0.3)
    ctl.t_vel[0] = enu_to_ned(before)
    velocities = []
    for _ in range(int(rng.uniform(0.3, 4.0) / DT)):
        ctl.step(DT)
        velocities.append(ned_to_enu(ctl.phys.vel[0]))
    x0, v0 = ned_to_enu(ctl.phys.pos[0]), velocities[-1]
    a0 = (velocities[-1] - velocities[-11]) / TICK if len(velocities) > 10 else np.zeros(3)  # two fixes apart
    resp = CopterResponse()
    pred = resp.predict(x0[None], v0[None], a0[None], [(DELAY, before[None]), (hold, after[None])])
    actual = [x0]
    t, per = 0.0, int(round(resp.step / DT))
    for _ in range(pred.positions.shape[0] - 1):
        for _ in range(per):
            t += DT
            target = before if t <= DELAY else (after if t <= DELAY + hold else np.zeros(3))
            ctl.t_vel[0] = enu_to_ned(target)
            ctl.step(DT)
        actual.append(ned_to_enu(ctl.phys.pos[0]))
    err = np.array(actual) - pred.positions[:, 0]
    change = np.abs(np.stack([after - v0, before - v0, after, v0]))
    ramp = tracking_ramp(pred.times)
    r_xy = TRACKING_FLOOR + ramp * TRACKING_XY * np.hypot(change[:, 0], change[:, 1]).max()
    r_z = TRACKING_FLOOR + ramp * TRACKING_Z * change[:, 2].max()
    assert np.all(np.hypot(err[:, 0], err[:, 1]) <= r_xy)  # at every sample
    assert np.all(np.abs(err[:, 2]) <= r_z)


def test_braking_from_five_metres_per_second_matches_arducopter_sitl() -> None:
    """../shared/mavlink-notes.md: ArduPilot SITL flies 6.18 m after a 0 m/s command at 5 m/s."""
    resp = CopterResponse()
    pred = resp.predict(np.zeros((1, 3)), np.array([[5.0, 0, 0]]), None, [(DELAY, np.array([[5.0, 0, 0]])), (0.0, np.zeros((1, 3)))])
    travel = pred.positions[-1, 0, 0] - 5.0 * DELAY
    assert 5.6 <= travel <= 6.8
    assert np.abs(pred.velocities[-1]).max() < 0.05


# ----------------------------------------------------------------------------- the gate in the loop
def test_a_head_on_pair_at_ten_metres_per_second_stops_short_of_d_safe() -> None:
    starts = np.array([[-40.0, 0.0, 20.0], [40.0, 0.3, 20.0]])
    least, _, changed = fly_through_gate(starts, starts[::-1].copy(), 3.0, 10.0, 20.0)
    assert least >= 3.0 and changed > 0


def test_without_the_gate_the_same_pair_collides() -> None:
    """The case is a real one: the proposal alone brings the pair under D_safe."""
    starts = np.array([[-40.0, 0.0, 20.0], [40.0, 0.3, 20.0]])
    least, _, _ = fly_through_gate(starts, starts[::-1].copy(), 3.0, 10.0, 20.0, gate_on=False)
    assert least < 3.0


@SETTINGS
@given(case=crossing_cases())
def test_generated_crossing_fleets_never_come_under_d_safe(case) -> None:
    starts, targets, d_safe, speed = case
    least, _, _ = fly_through_gate(starts, targets, d_safe, speed, 15.0)
    assert least >= d_safe, f"{len(starts)} vehicles, D_safe {d_safe:.2f} m, {speed:.1f} m/s: {least:.3f} m"


@pytest.mark.parametrize("wind,noise", [((3.0, -2.0, 0.0), 0.0), ((0.0, 0.0, 0.0), 0.3), ((4.0, 4.0, 0.5), 0.2)],
                         ids=["wind", "noise", "gusty-wind-and-noise"])
def test_wind_and_sensor_noise_do_not_break_the_guarantee(wind, noise) -> None:
    rng = np.random.default_rng(5)
    starts = layout("grid", 16, 8.0, np.array([0.0, 0.0, 20.0]), rng)
    targets = layout("line", 16, 8.0, np.array([0.0, 5.0, 20.0]), rng)[rng.permutation(16)]
    least, _, _ = fly_through_gate(starts, targets, 3.0, 10.0, 15.0, wind=wind, noise=noise, seed=3)
    assert least >= 3.0


def test_a_set_that_passes_is_sent_unchanged_and_the_verdict_describes_it() -> None:
    x = np.array([[0.0, 0.0, 20.0], [50.0, 0.0, 20.0]])
    gate = SafetyGate(3.0, CopterResponse())
    proposal = np.array([[2.0, 0.0, 0.0], [-2.0, 0.0, 0.0]])
    d = gate.filter(FleetSnapshot.still(x), proposal, (0.1, 0.3))
    assert d.ok and d.proposed_ok and not d.intervened
    np.testing.assert_array_equal(d.velocities, proposal)
    close = np.array([[0.0, 0.0, 20.0], [8.0, 0.0, 20.0]])
    fast = np.array([[8.0, 0.0, 0.0], [-8.0, 0.0, 0.0]])
    d = gate.filter(FleetSnapshot(close, fast, fast), fast, (0.1, 0.3))
    assert d.intervened and not d.proposed_ok
    assert np.all(np.linalg.norm(d.velocities, axis=1) < 8.0)  # slowed or braked, never sped up
    assert "vehicles 1 and 2" in d.describe()


def test_the_right_of_way_goes_to_the_first_in_priority() -> None:
    # closing at 2 m/s each, 11.5 m apart, a horizon's plan: both going on for the horizon
    # breaks D_safe (predicted), one giving way keeps it
    x = np.array([[0.0, 0.0, 20.0], [11.5, 0.0, 20.0]])
    v = np.array([[2.0, 0.0, 0.0], [-2.0, 0.0, 0.0]])
    for first, second in ((0, 1), (1, 0)):
        d = SafetyGate(3.0, CopterResponse(), priority=[first, second]).filter(FleetSnapshot(x, v, v), v, (1.0,))
        assert d.ok and d.levels[first] == 0 and d.levels[second] > 0


def test_an_old_fix_widens_the_margin() -> None:
    x = np.array([[0.0, 0.0, 20.0], [9.0, 0.0, 20.0]])
    proposal = np.array([[1.5, 0.0, 0.0], [-1.5, 0.0, 0.0]])
    gate = SafetyGate(3.0, CopterResponse())
    fresh = gate.filter(FleetSnapshot(x, np.zeros_like(x), np.zeros_like(x), np.zeros(2)), proposal, (0.1, 0.3))
    stale = gate.filter(FleetSnapshot(x, np.zeros_like(x), np.zeros_like(x), np.full(2, 1.0)), proposal, (0.1, 0.3))
    assert fresh.least_distance > stale.least_distance + 2.0  # 2.5 m/s^2 x (1 s)^2 each


# A case Hypothesis found (in its example database, from a mutation run) that the gate does not
# save, before and after the speed-up of issue 15: 20 vehicles of a 5 x 4 grid (9 m) cross to a
# line 2.75 m lower at 12 m/s. Vehicle 7 follows vehicle 6 west at 11.7 m/s, 13.8 m behind; 6
# brakes for its slot at 3.0 m/s^2 (vehicle_sim's position loop adds to WPNAV_ACCEL's 2.5 that
# the prediction assumes) while 7, told to brake, still accelerates for 0.2 s: braking both is
# predicted at 1.4 m one period after it was predicted to keep D_safe, and they come to 1.18 m.
# The prediction's tube does not bound a leader braking harder than WPNAV_ACCEL ahead of a
# lagging follower. Strict: when the gate is fixed this test fails and the mark must go.
FOLLOWING_CASE_X = [79.2392, -46.7608, -1.7608, 7.2392, 16.2392, -64.7608, -73.7608, -28.7608, 88.2392, -55.7608,
                    52.2392, -10.7608, -82.7608, 25.2392, 61.2392, 34.2392, -19.7608, -37.7608, 70.2392, 43.2392]


@pytest.mark.xfail(strict=True, reason="known hole (issue 15 open): a leader braking harder than predicted "
                                       "ahead of a lagging follower; 1.18 m with D_safe 3 m")
def test_a_follower_behind_a_leader_braking_for_its_slot_keeps_d_safe() -> None:
    k = np.arange(20)
    starts = np.column_stack([(k % 5) * 9.0 - 18.0, (k // 5) * 9.0 - 18.0, np.full(20, 20.0)])
    targets = np.column_stack([FOLLOWING_CASE_X, np.full(20, -4.60426572), np.full(20, 17.24584114)])
    least, _, _ = fly_through_gate(starts, targets, 3.0, 12.0, 15.0)
    assert least >= 3.0, f"{least:.3f} m"


# A second one, from the same property once the gate had a quarter-speed level (issue 15): eight
# vehicles from random starts converge on a grid at 13 m/s with D_safe 5 m; vehicles 2 and 5 pass
# one set at 5.04 m predicted, and one period later even braking both is predicted under D_safe
# (4.89 m): the same jump in the prediction, and 4.26 m flown. Fails with the gate before the
# speed-up too. Strict, as above.
CROSSING_STARTS = [[8.5171, -8.8148, 20.0], [-51.666, -19.3363, 20.0], [15.4656, -60.8834, 20.0], [47.6829, 45.0631, 20.0],
                   [-58.0006, 38.4919, 20.0], [-40.119, 24.8989, 20.0], [58.3746, 61.7285, 20.0], [20.7841, -42.8182, 20.0]]
CROSSING_TARGETS = [[-15.6065, 9.0646, 22.734], [-21.2004, -4.4401, 22.734], [-15.6065, -17.9448, 22.734],
                    [16.9968, -4.4401, 22.734], [-2.1018, -23.5387, 22.734], [-2.1018, 14.6585, 22.734],
                    [11.403, 9.0646, 22.734], [11.403, -17.9448, 22.734]]


@pytest.mark.xfail(strict=True, reason="known hole (issue 15 open): the braking prediction jumps from one "
                                       "period to the next; 4.26 m with D_safe 5 m")
def test_eight_vehicles_converging_at_thirteen_metres_per_second_keep_d_safe() -> None:
    least, _, _ = fly_through_gate(np.array(CROSSING_STARTS), np.array(CROSSING_TARGETS), 5.0, 13.0, 15.0)
    assert least >= 5.0, f"{least:.3f} m"
