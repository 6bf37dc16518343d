"""The receding-horizon controller: models, the horizon cost (eqs. (16)-(20), (30)) and the loop."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import quad
from gcs.bench.rhc_bench import nine_uav_case, nine_uav_config

from gcs.errors import UserError
from gcs.rhc import (
    AttitudeModel,
    HorizonCost,
    InputBounds,
    Obstacle,
    RHCConfig,
    RecedingHorizonController,
    VelocityModel,
    plan_horizon,
    run_rhc,
    segment_distance_extremes,
)
from gcs.rhc.controller import shift_solution
from gcs.rhc.cost import distance_above_integral, distance_below_integral

DEG = math.pi / 180


# ------------------------------------------------------------------------------- models
def test_attitude_model_hand_values():
    m = AttitudeModel()
    U = np.array(
        [
            [0, 0, 0, 10],  # level: straight up
            [0, 90 * DEG, 0, 1],  # pitched 90° (outside the box, formula only): +x
            [90 * DEG, 0, 0, 1],  # rolled 90°: -y
            [0, 90 * DEG, 90 * DEG, 1],  # pitched 90°, yawed 90°: +y
            [45 * DEG, 45 * DEG, 0, 2],  # (cφsθ, -sφ, cθcφ) * 2 = (1, -√2, 1)
            [0, 0, 0, -5],  # signed v_B: straight down
        ]
    )
    expected = np.array([[0, 0, 10], [1, 0, 0], [0, -1, 0], [0, 1, 0], [1, -math.sqrt(2), 1], [0, 0, -5]])
    np.testing.assert_allclose(m.velocity(U), expected, atol=1e-12)


def test_attitude_model_tilt_limit_and_bounds():
    m = AttitudeModel()
    np.testing.assert_allclose(m.bounds(), [[-DEG * 45, DEG * 45], [-DEG * 45, DEG * 45], [-DEG * 90, DEG * 90], [-15, 15]])
    assert m.max_tilt == pytest.approx(60 * DEG)
    rng = np.random.default_rng(0)
    U = rng.uniform(m.bounds()[:, 0], m.bounds()[:, 1], (20000, 4))
    V = m.velocity(U)
    speed = np.linalg.norm(V, axis=1)
    tilt = np.arccos(np.abs(V[:, 2]) / speed)
    assert tilt.max() <= 60 * DEG + 1e-12 and tilt.max() > 59 * DEG
    assert speed.max() <= 15 + 1e-12
    # the corner reaches exactly 60° from the vertical
    corner = m.velocity(np.array([45 * DEG, 45 * DEG, 0, 1]))
    assert math.degrees(math.acos(corner[2])) == pytest.approx(60.0)


def test_attitude_straight_to_reaches_every_reachable_velocity():
    m = AttitudeModel()
    rng = np.random.default_rng(1)
    U = rng.uniform(m.bounds()[:, 0], m.bounds()[:, 1], (5000, 4))
    V = m.velocity(U)
    U2 = m.straight_to(2.0 * V, 2.0)
    assert np.all(U2 >= m.bounds()[:, 0]) and np.all(U2 <= m.bounds()[:, 1])
    np.testing.assert_allclose(m.velocity(U2), V, atol=1e-9)


def test_attitude_straight_to_projects_unreachable_offsets():
    m = AttitudeModel()
    # Horizontal 10 m: nearest point of the 60° cone is t (sin60, cos60) with t = 10 sin60.
    v = m.velocity(m.straight_to(np.array([[10.0, 0, 0]]), 1.0))[0]
    np.testing.assert_allclose(v, [7.5, 0, 10 * math.sin(math.pi / 3) * 0.5], atol=1e-9)
    # Too far: the speed is capped at 15 m/s in the target's direction (inside the cone).
    v = m.velocity(m.straight_to(np.array([[0, 0, -100.0]]), 1.0))[0]
    np.testing.assert_allclose(v, [0, 0, -15], atol=1e-9)
    # Never worse than random inputs.
    rng = np.random.default_rng(2)
    W = rng.normal(size=(500, 3)) * 12
    err = np.linalg.norm(m.velocity(m.straight_to(W, 1.0)) - W, axis=1)
    for _ in range(20):
        Ur = rng.uniform(m.bounds()[:, 0], m.bounds()[:, 1], (500, 4))
        assert np.all(err <= np.linalg.norm(m.velocity(Ur) - W, axis=1) + 1e-9)


def test_velocity_model_speed_limit():
    m = VelocityModel(15.0)
    np.testing.assert_allclose(m.bounds(), [[-15, 15]] * 3)
    np.testing.assert_allclose(m.velocity(np.array([30.0, 40.0, 0.0])), [9, 12, 0])
    np.testing.assert_allclose(m.velocity(np.array([3.0, 4.0, 0.0])), [3, 4, 0])
    np.testing.assert_allclose(m.velocity(np.array([15.0, 15.0, 15.0])), [15 / math.sqrt(3)] * 3)
    np.testing.assert_allclose(m.straight_to(np.array([[0, 0, 60.0]]), 2.0), [[0, 0, 15]])
    assert VelocityModel(input_bounds=InputBounds(speed=(-12.0, 12.0))).v_max == 12.0


def test_bad_bounds_are_user_errors():
    with pytest.raises(UserError, match="roll"):
        InputBounds(roll=(1.0, -1.0))
    with pytest.raises(UserError, match="pitch"):
        AttitudeModel(InputBounds(pitch=(-2.0, 2.0)))
    with pytest.raises(UserError, match="model"):
        RHCConfig(model="rocket").make_model()


# --------------------------------------------------------------------------------- cost
def _two(model, x0, targets, **kw):
    kw.setdefault("state_bounds", None)
    return HorizonCost(model, np.asarray(x0, float), np.asarray(targets, float), 0, **kw)


def test_tracking_cost_hand_value():
    # Leader 0 flies (0,0,5), follower (0,5,5): e_L = (0,0,5), e_F = (10,10,0) − (10,5,0) = (0,5,0).
    c = _two(VelocityModel(15), [[0, 0, 0], [10, 0, 0]], [[0, 0, 10], [10, 10, 10]], Q=(1, 2, 3))
    X = np.array([[0, 0, 5, 0, 5, 5.0]])
    assert c(X)[0] == pytest.approx(3 * 25 + 2 * 25)
    assert c.penalty(X)[0] == 0.0
    # The same with the attitude model: level leader climbing 5 m/s; follower pitched to fly
    # (0,5,5)·√2/√2: θ = 0, φ = -45°, v_B = 5√2 gives v = (0, 5, 5).
    a = _two(AttitudeModel(), [[0, 0, 0], [10, 0, 0]], [[0, 0, 10], [10, 10, 10]], Q=(1, 2, 3))
    Xa = np.array([[0, 0, 0, 5, -45 * DEG, 0, 0, 5 * math.sqrt(2)]])
    assert a(Xa)[0] == pytest.approx(125.0)


def test_tracking_cost_two_steps_sums_both_predictions():
    # p = 2: the follower is off by (0,5,0) after step 1 and by (0,0,0) after step 2.
    c = _two(VelocityModel(15), [[0, 0, 0], [10, 0, 0]], [[0, 0, 0], [10, 10, 0]], p=2)
    X = np.array([[0, 0, 0, 0, 5, 0, 0, 0, 0, 0, 5, 0.0]])
    assert c(X)[0] == pytest.approx(25.0)


def test_head_on_pass_through_is_penalised_though_endpoints_are_far():
    # A and B swap sides at 20 m/s each: both endpoints 20 m apart, they meet at t = 0.5.
    x0 = [[-10, 0, 0], [10, 0, 0]]
    X = np.array([[20, 0, 0, -20, 0, 0.0]])
    c = _two(VelocityModel(30), x0, [[10, 0, 0], [-10, 0, 0]], penalty_weight=1.0, d_safe=2.0)
    assert c.tracking(X)[0] == pytest.approx(0.0, abs=1e-12)
    # integral D²/|w| = 4/40 plus guard T·(D − 0) = 2, counted for (i, j) and (j, i)
    assert c(X)[0] == pytest.approx(2 * (0.1 + 2.0))


def test_near_miss_penalty_hand_value():
    # Miss distance 1 m at 40 m/s relative: ∫ = (2√3 − asinh √3)/40, guard T·(2 − 1).
    x0 = [[-10, 0.5, 0], [10, -0.5, 0]]
    X = np.array([[20, 0, 0, -20, 0, 0.0]])
    c = _two(VelocityModel(30), x0, [[10, 0.5, 0], [-10, -0.5, 0]], penalty_weight=1.0)
    integral = (2 * math.sqrt(3) - math.asinh(math.sqrt(3))) / 40
    assert c.penalty(X)[0] == pytest.approx(2 * (integral + 1.0))


def test_respecting_every_bound_costs_no_penalty():
    # Parallel flight 5 m apart, inside the box, clear of the obstacle.
    x0 = [[0, 0, 0], [5, 0, 0]]
    X = np.array([[3, 4, 5, 3, 4, 5.0]])
    c = _two(
        VelocityModel(15), x0, [[0, 0, 0], [5, 0, 0]], penalty_weight=1e4,
        obstacles=[Obstacle((50, 50, 50), 5.0)], state_bounds=[(-100, 100)] * 3,
    )
    assert c.penalty(X)[0] == 0.0
    assert c(X)[0] == pytest.approx(c.tracking(X)[0])


def test_com_distance_violation_hand_value():
    # 70 m apart, separating at 30 m/s: d = 70 + 30 t > 80 for t > 1/3.
    x0 = [[0, 0, 0], [70, 0, 0]]
    X = np.array([[-15, 0, 0, 15, 0, 0.0]])
    c = _two(VelocityModel(15), x0, x0, penalty_weight=1.0, d_com=80.0)
    integral = 5 - (-10 / 3 + 15 / 9)  # ∫_{1/3}^1 (30 t − 10) dt
    assert c.penalty(X)[0] == pytest.approx(2 * (integral + 1.0 * (100 - 80)))


def test_obstacle_and_state_bounds_penalised():
    m = VelocityModel(15)
    # Climbing at 10 m/s through a sphere of radius 1 at z = 5: limit 1 + D_safe/2 = 2.
    c = HorizonCost(m, np.zeros((1, 3)), np.zeros((1, 3)), 0, penalty_weight=1.0, obstacles=[Obstacle((0, 0, 5), 1.0)])
    assert c.penalty(np.array([[0, 0, 10.0]]))[0] == pytest.approx(4 / 10 + 2.0)
    assert c.penalty(np.array([[0, 0, -10.0]]))[0] == 0.0
    # Ending 5 m above z = 100 costs T · 5.
    b = HorizonCost(m, np.array([[0, 0, 95.0]]), np.zeros((1, 3)), 0, penalty_weight=1.0,
                    state_bounds=[(-100, 100)] * 3, horizon=1.0)
    assert b.penalty(np.array([[0, 0, 10.0]]))[0] == pytest.approx(5.0)
    assert b.penalty(np.array([[0, 0, 4.0]]))[0] == 0.0


def test_collisions_off_disables_the_pair_penalty():
    x0 = [[-10, 0, 0], [10, 0, 0]]
    X = np.array([[20, 0, 0, -20, 0, 0.0]])
    c = _two(VelocityModel(30), x0, [[10, 0, 0], [-10, 0, 0]], collisions=False)
    assert c(X)[0] == pytest.approx(0.0, abs=1e-12)


def test_segment_integrals_match_quadrature():
    rng = np.random.default_rng(4)
    for _ in range(60):
        r0 = rng.normal(size=3) * rng.choice([0.5, 3.0, 30.0])
        w = rng.normal(size=3) * rng.choice([0.0, 1.0, 10.0, 30.0])
        T, D = float(rng.choice([0.5, 1.0])), float(rng.choice([2.0, 5.0, 40.0]))
        d = lambda t: np.linalg.norm(r0 + w * t)  # noqa: E731
        below = quad(lambda t: max(0.0, D - d(t)), 0, T, limit=200)[0]
        above = quad(lambda t: max(0.0, d(t) - D), 0, T, limit=200)[0]
        assert distance_below_integral(r0, w, T, D) == pytest.approx(below, abs=1e-6)
        assert distance_above_integral(r0, w, T, D) == pytest.approx(above, abs=1e-6)
        ts = np.linspace(0, T, 20001)
        dense = np.linalg.norm(r0 + np.outer(ts, w), axis=1)
        dmin, dmax = segment_distance_extremes(r0, w, T)
        assert dmin <= dense.min() + 1e-9 and dmin >= dense.min() - 1e-3
        assert dmax == pytest.approx(dense.max(), rel=1e-12)


def _reference_penalty(cost: HorizonCost, x: np.ndarray) -> float:
    """Eq. (20) + guard over ALL ordered pairs, one member, from the public segment helpers."""
    P, V = cost.trajectory(x[None])
    P, V = P[0], V[0]
    total = 0.0
    for j in range(cost.p):
        for a in range(cost.n):
            for b in range(cost.n):
                if a == b:
                    continue
                r0, w = P[j, a] - P[j, b], V[j, a] - V[j, b]
                dmin, dmax = segment_distance_extremes(r0, w, cost.T)
                total += distance_below_integral(r0, w, cost.T, cost.d_safe) + cost.T * max(0.0, cost.d_safe - dmin)
                total += distance_above_integral(r0, w, cost.T, cost.d_com) + cost.T * max(0.0, dmax - cost.d_com)
    return cost.weight * total


@pytest.mark.parametrize("p", [1, 2])
def test_population_call_equals_rows_and_reference(p):
    rng = np.random.default_rng(5)
    m = AttitudeModel()
    starts = np.c_[np.linspace(-20, 20, 9), np.zeros(9), np.zeros(9)]
    starts[8] = (60, 0, 0)  # a far vehicle, so the D_com term is exercised too
    targets = starts + (0, 0, 30)
    c = HorizonCost(m, starts, targets, 4, p=p, penalty_weight=10.0, d_safe=4.0, d_com=70.0, state_bounds=None)
    box = np.tile(m.bounds(), (p * 9, 1))
    X = rng.uniform(box[:, 0], box[:, 1], (60, box.shape[0]))
    full = c(X)
    rows = np.array([c(X[i : i + 1])[0] for i in range(len(X))])
    np.testing.assert_allclose(full, rows, rtol=1e-12)
    assert np.count_nonzero(c.penalty(X)) > 10  # random inputs collide: the test has teeth
    ref = np.array([_reference_penalty(c, x) for x in X[:15]])
    np.testing.assert_allclose(c.penalty(X[:15]), ref, rtol=1e-9, atol=1e-9)


# ------------------------------------------------ plain reference of the whole horizon cost
def _plain_velocity(model, u) -> np.ndarray:
    """Eq. (7) with math.cos/sin (attitude) or the scaled-down command (velocity model)."""
    if isinstance(model, AttitudeModel):
        phi, theta, psi, vb = (float(v) for v in u)
        return vb * np.array([
            math.cos(phi) * math.sin(theta) * math.cos(psi) + math.sin(phi) * math.sin(psi),
            math.cos(phi) * math.sin(theta) * math.sin(psi) - math.sin(phi) * math.cos(psi),
            math.cos(theta) * math.cos(phi),
        ])
    v = np.asarray(u, dtype=float)
    norm = math.sqrt(float(v @ v))
    return v if norm <= model.v_max else v * (model.v_max / norm)


def _plain_root_integral(a: float, b: float, c: float, t: float) -> float:
    """∫_0^t √(a s² + 2 b s + c) ds for a > 0 (textbook antiderivative in s)."""
    disc = a * c - b * b

    def F(s: float) -> float:
        u = a * s + b
        if disc > 0:
            q = math.sqrt(max(a * s * s + 2 * b * s + c, 0.0))
            return u * q / (2 * a) + disc / (2 * a**1.5) * math.asinh(u / math.sqrt(disc))
        return u * abs(u) / (2 * a**1.5)

    return F(t) - F(0.0)


def _plain_below(a: float, b: float, c: float, T: float, D: float) -> float:
    """∫_0^T max(0, D − d) dt: d < D between the roots of a t² + 2bt + c = D²."""
    if a * T * T <= 1e-18:
        return T * max(0.0, D - math.sqrt(c))
    disc = b * b - a * (c - D * D)
    if disc <= 0:
        return 0.0
    t1, t2 = max((-b - math.sqrt(disc)) / a, 0.0), min((-b + math.sqrt(disc)) / a, T)
    if t2 <= t1:
        return 0.0
    return D * (t2 - t1) - (_plain_root_integral(a, b, c, t2) - _plain_root_integral(a, b, c, t1))


def _plain_above(a: float, b: float, c: float, T: float, D: float) -> float:
    """∫_0^T max(0, d − D) dt = ∫_0^T (d − D) dt + ∫_0^T max(0, D − d) dt."""
    if a * T * T <= 1e-18:
        return T * max(0.0, math.sqrt(c) - D)
    return _plain_root_integral(a, b, c, T) - D * T + _plain_below(a, b, c, T, D)


def _plain_cost(model, x0, targets, leader, X, *, T=1.0, p=1, Q=(1.0, 1.0, 1.0), weight=1e4, d_safe=2.0,
                d_com=80.0, obstacles=(), state_bounds=None):
    """Eq. (30) + eq. (20) with the guard terms, member by member, ALL ordered pairs, no prefilter.

    Returns the costs and, per member, the penalty parts (safe, com, obstacle, state) so a test
    can check that every part is exercised."""
    n = len(x0)
    d = model.input_dim
    ref = np.array([targets[i] - (targets[leader] if i != leader else 0.0) for i in range(n)])
    costs, parts = [], []
    for x in X:
        U = x.reshape(p, n, d)
        pos = np.array(x0, dtype=float)
        track, part = 0.0, np.zeros(4)
        for j in range(p):
            V = np.array([_plain_velocity(model, U[j, i]) for i in range(n)])
            for i in range(n):
                for k in range(n):
                    if i == k:
                        continue
                    r0, w = pos[i] - pos[k], V[i] - V[k]
                    a, b, c = float(w @ w), float(r0 @ w), float(r0 @ r0)
                    t = min(max(-b / a, 0.0), T) if a > 0 else 0.0
                    dmin = float(np.linalg.norm(r0 + w * t))
                    dmax = max(float(np.linalg.norm(r0)), float(np.linalg.norm(r0 + w * T)))
                    part[0] += _plain_below(a, b, c, T, d_safe) + T * max(0.0, d_safe - dmin)
                    part[1] += _plain_above(a, b, c, T, d_com) + T * max(0.0, dmax - d_com)
            for o in obstacles:
                limit = o.radius + d_safe / 2
                for i in range(n):
                    r0, w = pos[i] - np.array(o.center), V[i]
                    a, b, c = float(w @ w), float(r0 @ w), float(r0 @ r0)
                    t = min(max(-b / a, 0.0), T) if a > 0 else 0.0
                    dmin = float(np.linalg.norm(r0 + w * t))
                    part[2] += _plain_below(a, b, c, T, limit) + T * max(0.0, limit - dmin)
            pos = pos + T * V
            if state_bounds is not None:
                for i in range(n):
                    for axis, (lo, hi) in enumerate(state_bounds):
                        part[3] += T * max(0.0, lo - pos[i, axis], pos[i, axis] - hi)
            for i in range(n):
                e = ref[i] - (pos[i] - (pos[leader] if i != leader else 0.0))
                track += sum(Q[axis] * e[axis] ** 2 for axis in range(3))
        costs.append(track + weight * part.sum())
        parts.append(part)
    return np.array(costs), np.array(parts)


def _line_case():
    starts = np.c_[np.arange(-20.0, 21.0, 5.0), np.zeros(9), np.zeros(9)]
    targets = starts + (0.0, 0.0, 30.0)
    return starts, targets


@pytest.mark.parametrize("model_name, p", [("attitude", 1), ("attitude", 2), ("velocity", 1), ("velocity", 3)])
def test_cost_equals_plain_reference_with_every_penalty(model_name, p):
    rng = np.random.default_rng(7 + p)
    model = AttitudeModel() if model_name == "attitude" else VelocityModel(15.0)
    starts, targets = _line_case()
    kw = dict(T=1.0, p=p, Q=(1.0, 2.0, 0.5), weight=3.0, d_safe=4.0, d_com=45.0,
              obstacles=(Obstacle((0.0, 0.0, 8.0), 3.0), Obstacle((10.0, 3.0, 3.0), 1.0)),
              state_bounds=((-25.0, 25.0), (-12.0, 12.0), (-4.0, 12.0)))
    cost = HorizonCost(model, starts, targets, 4, horizon=kw["T"], p=p, Q=kw["Q"], penalty_weight=kw["weight"],
                       d_safe=kw["d_safe"], d_com=kw["d_com"], obstacles=kw["obstacles"],
                       state_bounds=kw["state_bounds"])
    box = np.tile(model.bounds(), (p * 9, 1))
    X = rng.uniform(box[:, 0], box[:, 1], (24, box.shape[0]))
    ref, parts = _plain_cost(model, starts, targets, 4, X, **kw)
    # the test has teeth: every kind of penalty (safe, com, obstacle, state) is violated by
    # several members, and some members keep the safe distance
    assert np.all(np.count_nonzero(parts, axis=0) >= 5)
    assert np.any(parts[:, 0] == 0)
    np.testing.assert_allclose(cost(X), ref, rtol=1e-9)
    np.testing.assert_allclose(cost.penalty(X), kw["weight"] * parts.sum(axis=1), rtol=1e-9, atol=1e-9)


def test_cost_equals_plain_reference_many_vehicles_sparse_path():
    # 25 vehicles: the pair products go through a sparse matrix (3 N > 60 columns)
    rng = np.random.default_rng(11)
    g = np.arange(5) * 5.0
    starts = np.array([(x, y, 0.0) for y in g for x in g])
    targets = starts + (0.0, 0.0, 20.0)
    model = VelocityModel(15.0)
    cost = HorizonCost(model, starts, targets, 0, penalty_weight=2.0, d_safe=4.5, d_com=25.0, state_bounds=None)
    assert 3 * len(starts) > 60
    X = rng.uniform(-15, 15, (5, 75))
    ref, parts = _plain_cost(model, starts, targets, 0, X, weight=2.0, d_safe=4.5, d_com=25.0)
    assert np.all(parts[:, 0] > 0) and np.all(parts[:, 1] > 0)
    np.testing.assert_allclose(cost(X), ref, rtol=1e-9)


@pytest.mark.parametrize("p", [1, 2])
@pytest.mark.parametrize("sideways", [0.0, 0.3])
def test_violations_within_a_hair_of_the_limit_are_kept(p, sideways):
    # Head-on along the line joining them (the projection bound is then exact) or slightly
    # oblique: the closest approach is a hair below or above D; only below costs, exactly.
    m = VelocityModel(30.0)
    x0 = np.array([[-10.0, 0, 0], [10.0, 0, 0]])
    step = np.array([[9.0, sideways, 0, -9.0, -sideways, 0]] + [[0.0] * 6] * (p - 1)).reshape(1, -1)
    closest = math.sqrt(4.0 + (2 * sideways) ** 2)  # at t = T: 20 − 18 along x, 2·sideways across
    for D, violated in ((closest + 1e-7, True), (closest - 1e-7, False)):
        c = HorizonCost(m, x0, x0, 0, p=p, penalty_weight=1.0, d_safe=D, d_com=1e3, state_bounds=None)
        got = c.penalty(step)[0]
        ref = _plain_cost(m, x0, x0, 0, step, p=p, weight=1.0, d_safe=D, d_com=1e3)[1].sum()
        if violated:
            assert got > 1e-7 and got == pytest.approx(ref, rel=1e-6)
        else:
            assert got == 0.0 and ref == 0.0
    # the communication limit: 70 m apart separating at 10 m/s end 80 m apart (± a hair)
    y0 = np.array([[0.0, 0, 0], [70.0, 0, 0]])
    sep = np.array([[-5.0, 0, 0, 5.0, 0, 0]] + [[0.0] * 6] * (p - 1)).reshape(1, -1)
    for D, violated in ((80.0 - 1e-7, True), (80.0 + 1e-7, False)):
        c = HorizonCost(m, y0, y0, 0, p=p, penalty_weight=1.0, d_safe=0.5, d_com=D, state_bounds=None)
        got = c.penalty(sep)[0]
        ref = _plain_cost(m, y0, y0, 0, sep, p=p, weight=1.0, d_safe=0.5, d_com=D)[1].sum()
        assert (got > 1e-7 and got == pytest.approx(ref, rel=1e-6)) if violated else got == ref == 0.0


def test_component_major_velocity_matches_velocity_and_eq7():
    rng = np.random.default_rng(3)
    att, vel = AttitudeModel(), VelocityModel(15.0)
    U = rng.uniform(-3.5, 3.5, (2, 5, 4)) * np.array([1, 1, 1, 6])  # inside and outside the box
    plain = np.array([[_plain_velocity(att, u) for u in row] for row in U])
    np.testing.assert_allclose(att.velocity(U), plain, atol=1e-12)
    np.testing.assert_allclose(np.moveaxis(att.velocity_component_major(np.moveaxis(U, -1, 0)), 0, -1), plain, atol=1e-12)
    np.testing.assert_allclose(att.velocity(U[0, 0]), plain[0, 0], atol=1e-12)
    W = rng.normal(size=(7, 3)) * 15
    np.testing.assert_allclose(vel.velocity_component_major(W.T).T, vel.velocity(W), rtol=1e-15)


def test_prefilter_keeps_every_pair_that_can_collide():
    m = VelocityModel(15)
    x0 = np.array([[0, 0, 0], [31.9, 0, 0], [32.1, 0, 100]], float)
    c = HorizonCost(m, x0, x0, 0, d_safe=2.0, d_com=80.0)
    pairs = set(zip(*map(list, c.safe_pairs)))
    assert (0, 1) in pairs  # 31.9 < 2 + 2·15·1
    assert (1, 2) not in pairs and (0, 2) not in pairs
    assert set(zip(*map(list, c.com_pairs))) == {(0, 2), (1, 2)}  # 100 > 80 − 30


# ---------------------------------------------------------------------------- controller
def test_shift_solution_repeats_the_last_step():
    prev = np.arange(3)[:, None, None] * np.ones((3, 2, 4))
    np.testing.assert_array_equal(shift_solution(prev, 1)[:, 0, 0], [1, 2, 2])
    np.testing.assert_array_equal(shift_solution(prev, 2)[:, 0, 0], [2, 2, 2])


def _small_case():
    starts = np.array([[-10, 0, 0], [10, 0, 0], [0, -10, 0]], float)
    targets = np.array([[10, 0, 0], [-10, 0, 0], [0, 10, 0]], float)
    return starts, targets


def test_same_seed_same_trajectory_and_crossing_vehicles_keep_apart():
    starts, targets = _small_case()  # three vehicles crossing the same point
    cfg = RHCConfig(model="velocity", pop_size=30, generations=40, max_horizons=10)
    a = run_rhc(starts, targets, 0, cfg, seed=11)
    b = run_rhc(starts, targets, 0, cfg, seed=11)
    np.testing.assert_array_equal(a.trajectory, b.trajectory)
    np.testing.assert_array_equal(a.inputs, b.inputs)
    assert a.converged and a.least_separation >= cfg.d_safe
    assert a.distance_flown >= a.straight_line_distance - 1e-9


def test_plan_horizon_with_longer_prediction():
    starts, targets = _small_case()
    cfg = RHCConfig(model="velocity", p=3, m=2, pop_size=30, generations=30)
    plan = plan_horizon(starts, targets, 0, cfg, np.random.default_rng(0))
    assert plan.inputs.shape == (3, 3, 3)
    assert plan.cost == pytest.approx(plan.tracking + plan.penalty)
    res = run_rhc(starts, targets, 0, RHCConfig(model="velocity", p=2, m=2, pop_size=30, generations=30, max_horizons=6), seed=1)
    assert res.inputs.shape[0] == res.trajectory.shape[0] - 1
    assert all(h.inputs.shape[0] <= 2 for h in res.horizons)


def test_attitude_model_needs_two_horizons_for_a_level_move():
    # 5 m sideways at the same altitude: the 60° tilt limit forbids level flight, so the
    # controller climbs-and-slides, then descends-and-slides; p = 1 makes it in exactly two.
    cfg = RHCConfig(pop_size=20, generations=10, collisions=False)
    res = run_rhc(np.zeros((1, 3)), np.array([[5.0, 0, 0]]), 0, cfg, seed=0)
    assert res.converged and len(res.horizons) == 2
    assert res.trajectory[1, 0, 2] > 1.0  # it had to climb
    assert res.distance_flown > 5.0 * 1.01


def test_controller_rejects_bad_input():
    starts, targets = _small_case()
    with pytest.raises(UserError, match="leader"):
        RecedingHorizonController(targets, 3)
    with pytest.raises(UserError, match="starts"):
        run_rhc(starts[:, :2], targets, 0)
    with pytest.raises(UserError, match="m <= p"):
        RHCConfig(p=1, m=2)


def test_nine_uav_reconfiguration_reaches_formation_safely():
    starts, targets, leader = nine_uav_case()
    cfg = nine_uav_config("ahpsode", warm_start=True)  # the shipped scenario's controller (Tables 9, 11)
    res = run_rhc(starts, targets, leader, cfg, seed=2024)
    traj, U = res.trajectory, res.inputs
    model = AttitudeModel(cfg.input_bounds)
    # the trajectory is the model's: x(k+1) = x(k) + T f(u(k)), inputs inside Table 11's box
    np.testing.assert_allclose(traj[1:], traj[:-1] + cfg.horizon * model.velocity(U), atol=1e-9)
    assert np.all(U >= model.bounds()[:, 0]) and np.all(U <= model.bounds()[:, 1])
    assert np.all(np.abs(traj) <= 100)
    # it reaches the formation
    err = np.linalg.norm(traj[-1] - targets, axis=1)
    assert np.sqrt(np.mean(err**2)) < cfg.error_tolerance
    assert res.converged and len(res.horizons) <= cfg.max_horizons
    # no pair ever closer than D_safe nor farther than D_com, exactly along every segment
    I, J = np.triu_indices(9, 1)
    for k in range(len(U)):
        v = (traj[k + 1] - traj[k]) / cfg.horizon
        dmin, dmax = segment_distance_extremes(traj[k][I] - traj[k][J], v[I] - v[J], cfg.horizon)
        assert dmin.min() >= cfg.d_safe and dmax.max() <= cfg.d_com
    assert res.least_separation >= cfg.d_safe and res.greatest_separation <= cfg.d_com


def test_cold_start_ahpsode_alone_closes_the_9_uav_formation_safely():
    """Without the warm start (uniform population each horizon, the paper's plain reading) the
    optimizer alone must fly the vehicles in: with the warm start the straight-at-target input
    is already optimal for this unobstructed case, so this is the test of the search itself."""
    from dataclasses import replace

    starts, targets, leader = nine_uav_case()
    cfg = replace(nine_uav_config("ahpsode", warm_start=False), max_horizons=10)
    res = run_rhc(starts, targets, leader, cfg, seed=7)
    initial = np.sqrt(np.mean(np.sum((starts - targets) ** 2, axis=1)))
    final = res.horizons[-1].error_rms
    assert initial > 30 and final < 1.0, (initial, [h.error_rms for h in res.horizons])
    assert res.least_separation >= cfg.d_safe and res.greatest_separation <= cfg.d_com


def test_load_processes_run_during_the_block_and_are_gone_after():
    from gcs.bench.rhc_bench import busy_processes

    with busy_processes(2, seconds=60.0) as procs:
        assert len(procs) == 2 and all(p.poll() is None for p in procs)  # busy, not finished
    assert all(p.returncode is not None for p in procs)  # killed and reaped on leaving
    with busy_processes(1, seconds=0.2) as procs:  # bounded in time: ends by itself
        assert procs[0].wait(timeout=30) == 0


def test_planning_limits_blas_to_one_thread_and_restores_it(monkeypatch):
    from threadpoolctl import threadpool_info

    from gcs.rhc.controller import blas_limit

    def blas_threads() -> list[int]:
        return [i["num_threads"] for i in threadpool_info() if i["user_api"] == "blas"]

    before = blas_threads()
    with blas_limit(1):
        assert blas_threads() and all(n == 1 for n in blas_threads())
    assert blas_threads() == before
    seen = []
    cfg = RHCConfig(model="velocity", pop_size=8, generations=2)
    starts, targets = _small_case()
    cost_call = HorizonCost.__call__

    def spy(self, X):
        seen.append(blas_threads())
        return cost_call(self, X)

    monkeypatch.setattr(HorizonCost, "__call__", spy)
    plan_horizon(starts, targets, 0, cfg, np.random.default_rng(0))
    assert len(seen) >= 3 and all(n == 1 for s in seen for n in s)  # every cost call of the plan
    assert blas_threads() == before
