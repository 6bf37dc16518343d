"""The hard D_safe check (gcs.safety) and the controller that must obey it.

Distances are checked against hand values and against an independent brute force (dense
sampling of the straight segments); the controller is run on a case built to breach without
the check: two vehicles whose straight-at-target paths meet at the same moment, with the
collision penalty off (``collisions = False``) or negligible, so only the check keeps them apart.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from gcs.rhc import Obstacle, RHCConfig, RecedingHorizonController, plan_horizon, run_rhc
from gcs.safety import ACCEPT_MARGIN, SafetyGate, check_plan, check_trajectory, find_breaches, yield_scales

T = 1.0


def sampled_least(x0: np.ndarray, V: np.ndarray, T: float, samples: int = 4001) -> float:
    """Least pairwise distance of ``x0 + motion`` by dense sampling (an upper bound of the exact one)."""
    x, least = x0.copy(), math.inf
    s = np.linspace(0.0, T, samples)[:, None, None]
    for v in V:
        pts = x[None] + s * v[None]
        d = np.linalg.norm(pts[:, :, None, :] - pts[:, None, :, :], axis=-1)
        iu = np.triu_indices(x0.shape[0], 1)
        least = min(least, float(d[:, iu[0], iu[1]].min()))
        x = x + T * v
    return least


def brute_force_least(traj: np.ndarray, per_step: int = 2001) -> float:
    """Least pairwise distance along a piecewise-linear path, sampled (independent of gcs)."""
    s = np.linspace(0.0, 1.0, per_step)[:, None, None]
    iu = np.triu_indices(traj.shape[1], 1)
    least = math.inf
    for a, b in zip(traj[:-1], traj[1:]):
        pts = a + s * (b - a)
        d = np.linalg.norm(pts[:, :, None, :] - pts[:, None, :, :], axis=-1)[:, iu[0], iu[1]]
        least = min(least, float(d.min()))
    return least


def crossing_case() -> tuple[np.ndarray, np.ndarray]:
    """Vehicle 1 along +x, vehicle 2 along +y, both through the origin 1.25 s in at 8 m/s."""
    starts = np.array([[-10.0, 0.0, 10.0], [0.0, -10.0, 10.0]])
    targets = np.array([[10.0, 0.0, 10.0], [0.0, 10.0, 10.0]])
    return starts, targets


def crossing_config(**changes) -> RHCConfig:
    base = dict(model="velocity", collisions=False, d_safe=2.0, d_com=1e9, penalty_weight=0.0,
                input_bounds=((-0.7, 0.7), (-0.7, 0.7), (-1.5, 1.5), (-8.0, 8.0)),
                state_bounds=None, pop_size=30, generations=30, max_horizons=12)
    base.update(changes)
    return RHCConfig(**base)


def disable_check(monkeypatch) -> None:
    """Make the safety gate pass everything on the paper's model (what the code did before it existed)."""
    real = SafetyGate.check

    def always_ok(self, *args, **kwargs):
        return dataclasses.replace(real(self, *args, **kwargs), ok=True, no_worse=True)

    monkeypatch.setattr(SafetyGate, "check", always_ok)


# ----------------------------------------------------------------------------- the check
def test_head_on_pair_hand_values():
    x0 = np.array([[-5.0, 0, 0], [5.0, 0, 0]])
    V = np.array([[[4.0, 0, 0], [-4.0, 0, 0]]])  # 8 m closer after 1 s: 2 m apart at t = 1
    v = check_plan(x0, V, T, 2.5)
    assert v.least_distance == pytest.approx(2.0) and v.pair == (0, 1) and v.step == 0
    assert v.time == pytest.approx(1.0)
    assert not v.ok and not v.no_worse and v.start_ok
    assert check_plan(x0, V, T, 2.0).ok  # exactly at the limit is allowed
    assert not check_plan(x0, V, T, 2.0, margin=ACCEPT_MARGIN).no_worse  # ... but not accepted
    # two steps: they pass through each other at t = 1.25 s
    v2 = check_plan(x0, np.repeat(V, 2, axis=0), T, 0.5)
    assert v2.least_distance == pytest.approx(0.0, abs=1e-12) and v2.step == 1 and v2.time == pytest.approx(1.25)
    assert not v2.ok
    # d_safe = 0: the pair check is off
    assert check_plan(x0, np.repeat(V, 2, axis=0), T, 0.0).ok
    # holding still keeps the current distances
    hold = check_plan(x0, np.zeros_like(V), T, 2.5)
    assert hold.ok and hold.no_worse and hold.least_distance == 10.0


def test_least_distance_is_exact_against_sampling():
    rng = np.random.default_rng(3)
    for _ in range(20):
        x0 = rng.uniform(-10, 10, (5, 3))
        V = rng.uniform(-8, 8, (3, 5, 3))
        v = check_plan(x0, V, 0.7, 1.0)
        sampled = sampled_least(x0, V, 0.7)
        assert v.least_distance <= sampled + 1e-12
        assert sampled - v.least_distance < 16 * 0.7 / 4000 * 2  # within one sample's travel
        assert v.ok == (v.least_distance >= 1.0)


def test_already_too_close_is_no_worse_only_when_nothing_closes():
    x0 = np.array([[0.0, 0, 0], [1.0, 0, 0], [10.0, 0, 0]])  # 1 and 2 at 1 m < D_safe 2
    apart = np.array([[[-1.0, 0, 0], [1.0, 0, 0], [0.0, 0, 0]]])
    closer = np.array([[[0.5, 0, 0], [0.0, 0, 0], [0.0, 0, 0]]])
    v = check_plan(x0, apart, T, 2.0)
    assert not v.start_ok and not v.ok and v.no_worse  # still too close, but opening
    v = check_plan(x0, closer, T, 2.0)
    assert not v.no_worse and v.least_distance == pytest.approx(0.5)
    # a third vehicle must not come under D_safe of anyone, even when the start is unsafe
    third = np.array([[[-1.0, 0, 0], [1.0, 0, 0], [-7.5, 0, 0]]])
    assert not check_plan(x0, third, T, 2.0).no_worse


def test_obstacle_keep_out_is_radius_plus_half_d_safe():
    ob = Obstacle((0.0, 0.0, 0.0), 3.0)
    x0 = np.array([[-10.0, 3.5, 0.0]])
    V = np.array([[[20.0, 0.0, 0.0]]])  # passes 3.5 m from the centre at t = 0.5
    v = check_plan(x0, V, T, 2.0, [ob])  # keep-out 3 + 1 = 4 m
    assert not v.ok and v.obstacle == (0, 0)
    assert v.obstacle_clearance == pytest.approx(-0.5) and v.obstacle_time == pytest.approx(0.5)
    assert check_plan(x0, V, T, 1.0, [ob]).ok  # keep-out 3.5 m: grazing it is allowed
    assert not check_plan(x0, V, T, 1.0, [ob], margin=ACCEPT_MARGIN).no_worse


def test_breaches_of_a_path_with_their_interval_across_steps():
    x0 = np.array([[-5.0, 0, 0], [5.0, 0, 0]])
    v = np.array([[4.8, 0, 0], [-4.8, 0, 0]])
    traj = np.stack([x0 + k * v for k in range(4)])  # distance |10 - 9.6 t|
    breaches = find_breaches(traj, T, 2.0)
    assert len(breaches) == 1  # below 2 m from t = 8/9.6 to 12/9.6, across the step at t = 1
    b = breaches[0]
    assert (b.kind, b.first, b.second) == ("pair", 0, 1)
    assert b.start == pytest.approx(8 / 9.6) and b.end == pytest.approx(12 / 9.6)
    assert b.time == pytest.approx(10 / 9.6) and b.distance == pytest.approx(0.0, abs=1e-12)
    assert "vehicles 1 and 2" in b.describe()
    assert check_trajectory(traj, T, 2.0).least_distance == pytest.approx(0.0, abs=1e-12)
    assert find_breaches(traj, T, 0.0) == []
    ob = find_breaches(traj, T, 2.0, [Obstacle((0.0, 0.0, 0.0), 1.0)])
    assert {(b.kind, b.first) for b in ob} == {("pair", 0), ("obstacle", 0), ("obstacle", 1)}


def test_yield_scales_make_the_plan_no_worse_and_keep_the_right_of_way():
    x0 = np.array([[-10.0, 0.0, 0.0], [0.0, -10.5, 0.0], [30.0, 30.0, 0.0]])
    V = np.array([[[8.0, 0, 0], [0, 8.0, 0], [1.0, 0, 0]]] * 2)  # 1 and 2 meet near the origin
    assert not check_plan(x0, V, T, 2.0).ok
    k = yield_scales(x0, V, T, 2.0)
    assert k[0] == 1.0 and k[2] == 1.0 and k[1] < 1.0  # vehicle 2 gives way, 3 is not involved
    assert check_plan(x0, V * k[None, :, None], T, 2.0, margin=ACCEPT_MARGIN).no_worse
    k = yield_scales(x0, V, T, 2.0, priority=[1, 0, 2])
    assert k[1] == 1.0 and k[0] < 1.0


# ----------------------------------------------------------------------------- the controller
def test_without_the_check_the_crossing_case_breaches(monkeypatch):
    """The case is a real test: with the check disabled the controller flies through D_safe."""
    starts, targets = crossing_case()
    disable_check(monkeypatch)
    cfg = crossing_config()
    res = run_rhc(starts, targets, 0, cfg, seed=5)
    assert res.least_separation < cfg.d_safe
    assert brute_force_least(res.trajectory) < cfg.d_safe
    assert find_breaches(res.trajectory, cfg.horizon, cfg.d_safe)
    assert res.refused_plans == 0


def test_with_the_check_the_crossing_case_stays_apart_and_arrives():
    starts, targets = crossing_case()
    cfg = crossing_config()
    res = run_rhc(starts, targets, 0, cfg, seed=5)
    assert res.refused_plans >= 1  # the optimizer's plan was refused at least once ...
    assert any(h.proposed_min_distance < cfg.d_safe for h in res.horizons if h.refused)
    assert res.least_separation >= cfg.d_safe  # ... and the flown path never broke D_safe
    assert brute_force_least(res.trajectory) >= cfg.d_safe
    assert find_breaches(res.trajectory, cfg.horizon, cfg.d_safe) == []
    assert res.converged and res.unsafe_plans == 0
    for h in res.horizons:
        assert h.planned_min_distance >= cfg.d_safe and h.safety in ("ok", "modified")


def test_tiny_penalty_weight_is_not_enough_but_the_check_is():
    """Collisions on, but a penalty too small to matter against the tracking cost."""
    starts, targets = crossing_case()
    cfg = crossing_config(collisions=True, penalty_weight=1e-3, d_com=1e3)
    res = run_rhc(starts, targets, 0, cfg, seed=1)
    assert res.least_separation >= cfg.d_safe and brute_force_least(res.trajectory) >= cfg.d_safe
    assert res.refused_plans >= 1


def test_a_refused_plan_is_reported_and_replaced(monkeypatch):
    starts, targets = crossing_case()
    cfg = crossing_config()
    x = starts + np.array([[8.0, 0, 0], [0, 8.0, 0]])  # 2.8 m from each other, 2 m from the crossing
    plan = plan_horizon(x, targets, 0, cfg, np.random.default_rng(0))
    assert plan.refused and plan.safety == "modified" and plan.fallback
    assert plan.proposed.least_distance < cfg.d_safe <= plan.verdict.least_distance
    assert plan.safe
    assert not np.array_equal(plan.result.x.reshape(plan.inputs.shape), plan.inputs)
    v = check_plan(x, cfg.make_model().velocity(plan.inputs[:1]), cfg.horizon, cfg.d_safe)
    assert v.ok and v.least_distance == plan.verdict.least_distance
    assert plan.cost == pytest.approx(plan.tracking + plan.penalty)


def test_already_too_close_says_so_and_brings_no_pair_closer():
    x = np.array([[0.0, 0.0, 10.0], [1.0, 0.0, 10.0]])  # 1 m apart, D_safe 2 m
    targets = np.array([[5.0, 0.0, 10.0], [-5.0, 0.0, 10.0]])  # straight at them: head-on
    ctl = RecedingHorizonController(targets, 0, crossing_config(), seed=0)
    plan = ctl.plan(x)
    assert not plan.safe and plan.safety == "unsafe" and not plan.verdict.start_ok
    v = ctl.model.velocity(plan.inputs[0])
    assert plan.verdict.no_worse
    assert check_plan(x, v, 1.0, 2.0).least_distance >= 1.0  # not closer than at the start


def test_collisions_off_and_d_safe_zero_is_trivially_ok():
    starts, targets = crossing_case()
    res = run_rhc(starts, targets, 0, crossing_config(d_safe=0.0), seed=5)
    assert res.refused_plans == 0 and all(h.safety == "ok" for h in res.horizons)
    assert res.converged


def test_blas_threads_setting_is_checked():
    from gcs.errors import UserError

    with pytest.raises(UserError, match="blas_threads"):
        RHCConfig(blas_threads=0)
    assert RHCConfig(blas_threads=None).blas_threads is None
