"""The AHPSODE-based receding-horizon controller (Fig. 9, eqs. (28)-(31)).

Each horizon ``k`` the controller optimises the ``p`` next inputs of every vehicle (the
decision vector of eq. (31), dimension ``p·N·d``) against :class:`~gcs.rhc.cost.HorizonCost`,
applies the first ``m`` and re-plans from the state reached. The paper uses ``p = m = 1``.

* :func:`plan_horizon` is one planning step from measured positions (what the ground station
  calls with MAVLink in the loop); :class:`RecedingHorizonController` keeps the state that
  links horizons (the previous solution, for the warm start, and the random generator).
* :func:`run_rhc` is the plain simulation with a perfect model: the state evolves by the model.

Warm start: the rows of the optimizer's ``init`` are the previous solution shifted by ``m``
steps (its last step repeated) and the "straight at the target" inputs (each vehicle flies at
its own target, stopping on it, as far as the bounds allow; for ``p > 1`` from each predicted
state), both clipped into the box. The optimizer keeps its best member, so a horizon's
solution is never worse than its warm start.

Safety (hard, :mod:`gcs.safety`): the controller proposes, the one safety gate
(:class:`gcs.safety.SafetyGate`, here on the paper's model: straight segments) decides. The
optimizer's best plan is proposed only if the gate passes its applied segments (every pair at
least ``d_safe`` apart and every vehicle out of every obstacle's keep-out, exactly; ``d_safe`` is
the config's, whether the ``collisions`` penalties are on or not; 0 switches the pair check off).
Otherwise it is refused and replaced by the cheapest (eq. (20)) candidate the gate passes: the
plan with the vehicles involved slowed down or stopped one at a time by the gate, the leader
keeping the right of way, the whole plan scaled down (to 0: holding still, which keeps the
current distances, so a safe candidate always exists), the warm-start rows as they are and with
the vehicles involved slowed, the best members of the optimizer's last generation. Only the
``m`` applied steps are checked (the rest is re-planned). :attr:`HorizonPlan.safety` says which
happened; when the vehicles already start closer than ``d_safe`` no plan can be safe: the
returned one brings no pair closer, and ``HorizonPlan.safe`` is False (the caller must check).
:meth:`RecedingHorizonController.applied` passes the applied steps through the gate once more
(``run_rhc`` and the benchmarks fly what it returns, and record its verdict); a ground station
gates them again on the copters' dynamics.

Threads: BLAS (the optimizer's matrix products) is limited to ``blas_threads`` threads while
planning (threadpoolctl): a multi-threaded BLAS on a shared CPU loses time to the threads'
synchronisation whenever another process holds a core (``formation bench rhc --load``).

Formation error (reported per horizon, and the termination test): the absolute error
``|x_i − target_i|`` of each vehicle with respect to its assigned target, summarised by its
maximum and its RMS over the vehicles (``sqrt(mean |x_i − target_i|²)``). The leader-relative
error of eq. (16) (leader row absolute) is recorded too. The run stops when the RMS error is
below ``error_tolerance`` or after ``max_horizons`` horizons.
"""

from __future__ import annotations

import math
import time
from contextlib import AbstractContextManager, nullcontext
from dataclasses import dataclass, field
from typing import Any, Mapping, Sequence

import numpy as np

from gcs.errors import UserError
from gcs.optim import get_optimizer
from gcs.optim.base import OptimizeResult

from gcs.safety import FleetSnapshot, GateDecision, IdealResponse, SafetyGate, SafetyVerdict

from .cost import PAIR_SEARCHES, HorizonCost, Obstacle, pairwise_extremes
from .model import AttitudeModel, InputBounds, Interval, VehicleModel, VelocityModel, make_model

Seed = int | np.random.Generator | None


TABLE9_PARAMS: dict[str, dict[str, Any]] = {"ahpsode": {"F": 0.2}, "ide": {"F": 0.2}}
"""Table 9 (the controller's optimizers) where it differs from an optimizer's own defaults:
F = 0.2 for AHPSODE and IDE; HPSOGA's and PIO's settings are their defaults."""


@dataclass(frozen=True)
class RHCConfig:
    """The controller's settings (a scenario file's ``[controller]`` table, see ``gcs.scenario``).

    Defaults: the paper's 9-UAV case (Tables 9, 11; p = m = 1), with ``penalty_weight`` and
    ``Q`` our choices (the paper gives neither) and position bounds [-100, 100] on every axis
    (Table 11's x in [0, 100] is a typo: the UAVs start at x = -20).
    """

    model: str = "attitude"
    horizon: float = 1.0
    p: int = 1
    m: int = 1
    Q: tuple[float, float, float] = (1.0, 1.0, 1.0)
    penalty_weight: float = 1e4
    d_safe: float = 2.0
    d_com: float = 80.0
    input_bounds: InputBounds = field(default_factory=InputBounds)
    state_bounds: tuple[Interval, Interval, Interval] | None = ((-100.0, 100.0), (-100.0, 100.0), (-100.0, 100.0))
    optimizer: str = "ahpsode"
    optimizer_params: Mapping[str, Any] | None = None
    """The optimizer's parameters; None: Table 9's settings for it (:data:`TABLE9_PARAMS`)."""
    pop_size: int = 100
    generations: int = 100
    error_tolerance: float = 0.1
    max_horizons: int = 30
    collisions: bool = True
    warm_start: bool = True
    """Seed each horizon's population with the shifted previous plan and the straight-at-target
    inputs (ours; the paper does not say). False: a uniform initial population, as a plain
    reading of the paper."""
    blas_threads: int | None = 1
    """Threads BLAS may use while planning (threadpoolctl); None: leave the libraries' setting.
    One keeps a horizon's time steady when other processes share the CPU (ours)."""
    pair_search: str = "tree"
    """How the cost and the safety check find the vehicle pairs that can matter in a horizon:
    ``tree`` (kd-tree over the positions, O(N log N)) or ``all`` (build every pair and filter,
    O(N²) memory; the reference). Both give the same pairs, costs and verdicts."""

    def __post_init__(self) -> None:
        if self.optimizer_params is None:
            object.__setattr__(self, "optimizer_params", dict(TABLE9_PARAMS.get(self.optimizer, {})))
        object.__setattr__(self, "input_bounds", InputBounds.coerce(self.input_bounds))
        object.__setattr__(self, "Q", tuple(float(q) for q in self.Q))
        if len(self.Q) != 3 or min(self.Q) < 0 or not all(map(math.isfinite, self.Q)):
            raise UserError(f"Q must be 3 non-negative weights (the diagonal), got {self.Q}")
        if not (math.isfinite(self.horizon) and self.horizon > 0):
            raise UserError(f"horizon must be a positive number of seconds, got {self.horizon}")
        if int(self.p) < 1 or not 1 <= int(self.m) <= int(self.p):
            raise UserError(f"need p >= 1 and 1 <= m <= p, got p={self.p}, m={self.m}")
        if not self.d_safe >= 0 or not self.d_com > self.d_safe:
            raise UserError(f"need 0 <= d_safe < d_com, got d_safe={self.d_safe}, d_com={self.d_com}")
        if not self.penalty_weight >= 0:
            raise UserError(f"penalty_weight must be non-negative, got {self.penalty_weight}")
        if int(self.generations) < 1 or int(self.max_horizons) < 1 or int(self.pop_size) < 4:
            raise UserError("generations and max_horizons must be >= 1 and pop_size >= 4")
        if self.blas_threads is not None and (isinstance(self.blas_threads, bool) or int(self.blas_threads) < 1):
            raise UserError(f"blas_threads must be None or a positive integer, got {self.blas_threads!r}")
        if self.pair_search not in PAIR_SEARCHES:
            raise UserError(f"pair_search must be one of {', '.join(PAIR_SEARCHES)}, got {self.pair_search!r}")
        if not self.error_tolerance > 0:
            raise UserError(f"error_tolerance must be positive, got {self.error_tolerance}")
        if self.state_bounds is not None:
            sb = np.asarray(self.state_bounds, dtype=float)
            if sb.shape != (3, 2) or np.any(sb[:, 1] <= sb[:, 0]):
                raise UserError(f"state_bounds must be 3 (min, max) pairs with min < max, got {self.state_bounds}")
            object.__setattr__(self, "state_bounds", tuple((float(lo), float(hi)) for lo, hi in sb))

    def make_model(self) -> VehicleModel:
        return make_model(self.model, self.input_bounds)


SAFETY_OK, SAFETY_MODIFIED, SAFETY_UNSAFE = "ok", "modified", "unsafe"
"""Values of :attr:`HorizonPlan.safety`."""


@dataclass
class HorizonPlan:
    """One planning step: the ``p`` planned inputs of every vehicle, ``(p, N, d)``.

    Check :attr:`safe` before flying it: False only when the vehicles already start closer than
    ``d_safe`` (or inside a keep-out); the plan then brings no pair closer than it is."""

    inputs: np.ndarray
    cost: float
    """Eq. (20) of :attr:`inputs` (the optimizer's best cost unless the plan was refused)."""
    tracking: float
    penalty: float
    compute_time: float
    """Seconds spent planning (``time.perf_counter``): the horizon cost's set-up (its candidate
    pairs), the optimisation and the safety check."""
    result: OptimizeResult
    """The optimizer's run; ``result.x`` is its best plan, which may have been refused."""
    verdict: SafetyVerdict
    """:func:`gcs.safety.check_plan` of the applied steps of :attr:`inputs` (the least planned
    distance, its pair and step, obstacle clearance)."""
    proposed: SafetyVerdict
    """The same for the optimizer's best plan."""
    safety: str
    """``ok``: the optimizer's plan passed; ``modified``: it was refused and replaced by a safe
    one (:attr:`fallback`); ``unsafe``: no plan can be safe from these positions."""
    refused: bool
    """The optimizer's best plan failed the check and is not :attr:`inputs`."""
    fallback: str = ""
    """What replaced a refused plan: ``yield`` (vehicles involved slowed or stopped),
    ``scaled 0.5`` ..., ``hold`` (every vehicle stopped), ``straight``, ``previous``,
    ``population k``; empty when not refused."""
    check_time: float = 0.0
    """Seconds of the safety check and fallback (part of :attr:`compute_time`)."""

    @property
    def safe(self) -> bool:
        """The plan keeps every limit all along its applied steps."""
        return self.verdict.ok


@dataclass
class HorizonRecord:
    """What one horizon did (one row of :attr:`RHCResult.horizons`)."""

    index: int
    time: float
    """Simulated time at the end of the horizon (s)."""
    cost: float
    """Best cost the optimizer found (eq. (20))."""
    penalty: float
    error_max: float
    """max_i |x_i − target_i| after the horizon (m)."""
    error_rms: float
    """sqrt(mean_i |x_i − target_i|²) after the horizon (m)."""
    relative_error_rms: float
    """RMS of the eq. (16) errors (leader absolute, followers leader-relative)."""
    min_distance: float
    """Least pairwise distance during the applied segments (exact)."""
    max_distance: float
    """Greatest pairwise distance during the applied segments (exact)."""
    compute_time: float
    inputs: np.ndarray
    """Applied inputs ``(m, N, d)``."""
    positions: np.ndarray
    """Positions ``(N, 3)`` after the horizon."""
    safety: str = SAFETY_OK
    """:attr:`HorizonPlan.safety` of the plan flown."""
    refused: bool = False
    """The optimizer's plan was refused by the safety check."""
    planned_min_distance: float = math.inf
    """Least pairwise distance along the applied segments of the plan, as checked (exact)."""
    proposed_min_distance: float = math.inf
    """... and of the optimizer's own plan (below ``d_safe`` when it was refused for it)."""


@dataclass
class RHCResult:
    """A simulated run of the controller."""

    horizons: list[HorizonRecord]
    trajectory: np.ndarray
    """Positions at every applied step, ``(H + 1, N, 3)``, start first."""
    inputs: np.ndarray
    """Applied inputs, ``(H, N, d)``."""
    converged: bool
    time_to_formation: float | None
    """Simulated seconds until the RMS error fell below the tolerance (None if it did not)."""
    distance_flown: float
    """Sum over vehicles of the length of their path (m)."""
    straight_line_distance: float
    """Sum over vehicles of |target − start|: a lower bound on ``distance_flown``."""
    least_separation: float
    """Least pairwise distance over the whole run (exact; inf for one vehicle)."""
    greatest_separation: float
    """Greatest pairwise distance over the whole run (exact)."""
    total_compute_time: float
    refused_plans: int = 0
    """Horizons whose optimizer plan the safety check refused (and replaced)."""
    unsafe_plans: int = 0
    """Horizons that started with a limit already broken (no safe plan existed)."""

    @property
    def final_error_rms(self) -> float:
        return self.horizons[-1].error_rms if self.horizons else float("nan")


def formation_errors(positions: np.ndarray, targets: np.ndarray, leader: int) -> tuple[float, float, float]:
    """``(max, RMS)`` over vehicles of ``|x_i − target_i|`` and the RMS of the eq. (16) errors."""
    e = np.linalg.norm(positions - targets, axis=1)
    follower = np.ones(len(targets))
    follower[leader] = 0.0
    rel = (targets - follower[:, None] * targets[leader]) - (positions - follower[:, None] * positions[leader])
    return float(e.max()), float(np.sqrt(np.mean(e**2))), float(np.sqrt(np.mean(np.sum(rel**2, axis=1))))


def _check_positions(name: str, a: Any, n: int | None = None) -> np.ndarray:
    arr = np.asarray(a, dtype=float)
    if arr.ndim != 2 or arr.shape[1] != 3 or arr.shape[0] < 1 or (n is not None and arr.shape[0] != n):
        want = f"({n}, 3)" if n is not None else "(N, 3)"
        raise UserError(f"{name} must have shape {want}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise UserError(f"{name} must be finite")
    return arr


def straight_warm_start(model: VehicleModel, positions: np.ndarray, targets: np.ndarray, T: float, p: int) -> np.ndarray:
    """Inputs ``(p, N, d)`` flying each vehicle straight at its target, step after step."""
    x = positions.copy()
    steps = []
    for _ in range(p):
        u = model.straight_to(targets - x, T)
        steps.append(u)
        x = model.step(x, u, T)
    return np.stack(steps)


def shift_solution(previous: np.ndarray, m: int) -> np.ndarray:
    """The previous ``(p, N, d)`` solution shifted by ``m`` steps, its last step repeated."""
    p = previous.shape[0]
    idx = np.minimum(np.arange(p) + m, p - 1)
    return previous[idx]


_THREADPOOLS: Any = None


def blas_limit(threads: int | None) -> AbstractContextManager[Any]:
    """A context limiting BLAS to ``threads`` threads (None: a no-op), through one threadpoolctl
    controller made on first use (about 20 µs to enter, against about 1 ms for a fresh
    ``threadpool_limits``, which looks the libraries up again each time)."""
    if threads is None:
        return nullcontext()
    global _THREADPOOLS
    if _THREADPOOLS is None:
        from threadpoolctl import ThreadpoolController

        _THREADPOOLS = ThreadpoolController()
    return _THREADPOOLS.limit(limits=int(threads), user_api="blas")


def scale_inputs(model: VehicleModel, U: np.ndarray, scales: np.ndarray | float, dt: float) -> np.ndarray:
    """Inputs ``(..., N, d)`` whose velocities are those of ``U`` times ``scales`` (per vehicle,
    broadcast against ``(..., N)``; factors in [0, 1]), inside the box as far as it allows."""
    U = np.asarray(U, dtype=float)
    k = np.broadcast_to(np.asarray(scales, dtype=float), U.shape[:-1])
    if isinstance(model, AttitudeModel):  # v = v_B R e_z: scale the speed, keep the attitude
        out = U.copy()
        out[..., 3] *= k
    elif isinstance(model, VelocityModel):
        out = model.velocity(U) * k[..., None]
    else:
        out = model.straight_to(dt * k[..., None] * model.velocity(U), dt)
    box = model.bounds()
    return np.clip(out, box[:, 0], box[:, 1])


def _best_of_generation(store: dict[str, np.ndarray], count: int) -> list[np.ndarray]:
    """The ``count`` cheapest members of the last generation the optimizer evaluated."""
    X, c = store.get("X"), store.get("costs")
    if X is None or c is None:
        return []
    order = np.argsort(c, kind="stable")[:count]
    return [X[i] for i in order]


def _safe_plan(
    best: np.ndarray,
    x0: np.ndarray,
    leader: int,
    cost: HorizonCost,
    model: VehicleModel,
    config: RHCConfig,
    gate: SafetyGate,
    extra: Sequence[tuple[str, np.ndarray]],
) -> tuple[np.ndarray, SafetyVerdict, SafetyVerdict, str, float]:
    """The plan to propose: ``best`` if the gate passes it, else the cheapest candidate the gate
    passes (module docstring); returns ``(inputs, verdict, best's verdict, fallback name, its cost)``."""
    T, m, d_safe = float(config.horizon), int(config.m), float(config.d_safe)
    n = x0.shape[0]
    gate.priority = [leader] + [i for i in range(n) if i != leader]  # the leader has the right of way
    index = gate.pair_index(x0)

    def verdict(U: np.ndarray) -> SafetyVerdict:
        return gate.check(x0, model.velocity(U[:m]), T, pairs=index)

    proposed = verdict(best)
    if proposed.no_worse:
        return best, proposed, proposed, "", math.nan

    def yielded(U: np.ndarray) -> np.ndarray:
        factors = gate.yield_factors(x0, model.velocity(U[:m]), T, pairs=index)
        return scale_inputs(model, U, factors[None, :], T)

    candidates: list[tuple[str, np.ndarray]] = [("yield", yielded(best))]
    candidates += [(f"scaled {k:g}", scale_inputs(model, best, k, T)) for k in FALLBACK_SCALES]
    candidates.append(("hold", scale_inputs(model, best, 0.0, T)))
    candidates += list(extra)
    candidates += [(f"{name} yield", yielded(U)) for name, U in extra if name in ("straight", "previous")]
    X = np.stack([U.reshape(-1) for _, U in candidates])
    costs = cost(X)
    verdicts = [verdict(U) for _, U in candidates]
    passing = [i for i, v in enumerate(verdicts) if v.no_worse]
    if passing:
        i = min(passing, key=lambda k: (costs[k], k))
    else:  # nothing can hold still (a speed range without 0): the widest margin left
        i = max(range(len(candidates)),
                key=lambda k: min(verdicts[k].least_distance - d_safe, verdicts[k].obstacle_clearance))
    return candidates[i][1], verdicts[i], proposed, candidates[i][0], float(costs[i])


def ideal_gate(config: RHCConfig, obstacles: Sequence[Obstacle] = ()) -> SafetyGate:
    """The safety gate on the paper's model (eq. (28): straight segments) for ``config``."""
    return SafetyGate(float(config.d_safe), IdealResponse(), tuple(obstacles), pair_search=config.pair_search)


FALLBACK_SCALES = (0.75, 0.5, 0.25, 0.1)
"""Factors by which a refused plan is scaled down whole (besides 0: holding still)."""

POPULATION_CANDIDATES = 8
"""Best members of the optimizer's last generation tried when its best plan is refused."""


def plan_horizon(
    positions: np.ndarray,
    targets: np.ndarray,
    leader: int,
    config: RHCConfig,
    rng: np.random.Generator,
    *,
    previous: np.ndarray | None = None,
    obstacles: Sequence[Obstacle] = (),
    model: VehicleModel | None = None,
    gate: SafetyGate | None = None,
    relative: bool = True,
) -> HorizonPlan:
    """One RHC step (Fig. 9): optimise the ``p`` next inputs of every vehicle from ``positions``.
    ``relative``: followers track their offsets from the leader (eq. (16)); False: every
    vehicle its own target.

    ``previous`` is the last plan's ``(p, N, d)`` inputs, shifted by ``config.m`` for the warm
    start. Returns the full plan, checked (module docstring, "Safety"); apply its first
    ``config.m`` steps (``model.velocity`` turns them into world velocities) if ``plan.safe``.
    """
    x0 = _check_positions("positions", positions)
    tg = _check_positions("targets", targets, x0.shape[0])
    model = model or config.make_model()
    n, d, p, T = x0.shape[0], model.input_dim, int(config.p), float(config.horizon)
    t0 = time.perf_counter()
    cost = HorizonCost(
        model, x0, tg, leader,
        horizon=T, p=p, Q=config.Q, penalty_weight=config.penalty_weight,
        d_safe=config.d_safe, d_com=config.d_com, collisions=config.collisions,
        obstacles=obstacles, state_bounds=config.state_bounds, pair_search=config.pair_search,
        relative=relative,
    )
    box = model.bounds()
    bounds = np.tile(box, (p * n, 1))
    rows = [straight_warm_start(model, x0, tg, T, p)]
    if previous is not None:
        prev = np.asarray(previous, dtype=float)
        if prev.shape != (p, n, d):
            raise UserError(f"previous plan must have shape {(p, n, d)}, got {prev.shape}")
        rows.insert(0, shift_solution(prev, int(config.m)))
    clipped = [np.clip(r.reshape(-1), bounds[:, 0], bounds[:, 1]) for r in rows]
    init = np.stack(clipped) if config.warm_start else None
    optimizer = get_optimizer(config.optimizer, pop_size=int(config.pop_size), **dict(config.optimizer_params))
    last: dict[str, np.ndarray] = {}

    def objective(X: np.ndarray) -> np.ndarray:
        costs = cost(X)
        last["X"], last["costs"] = X, costs
        return costs

    with blas_limit(config.blas_threads):
        res = optimizer.minimize(objective, bounds, generations=int(config.generations), seed=rng, init=init)
        t1 = time.perf_counter()
        best = res.x.reshape(p, n, d)
        extra = [("straight" if k == len(rows) - 1 else "previous", r.reshape(p, n, d)) for k, r in enumerate(clipped)]
        extra += [(f"population {k + 1}", x.reshape(p, n, d))
                  for k, x in enumerate(_best_of_generation(last, POPULATION_CANDIDATES))]
        if gate is None:
            gate = ideal_gate(config, obstacles)
        inputs, verdict, proposed, fallback, chosen_cost = _safe_plan(best, x0, int(leader), cost, model, config,
                                                                      gate, extra)
        refused = inputs is not best
        t2 = time.perf_counter()
        flat = inputs.reshape(1, -1)
        tracking, penalty = float(cost.tracking(flat)[0]), float(cost.penalty(flat)[0])
    return HorizonPlan(
        inputs=inputs,
        cost=float(res.cost) if not refused else chosen_cost,
        tracking=tracking,
        penalty=penalty,
        compute_time=t2 - t0,
        result=res,
        verdict=verdict,
        proposed=proposed,
        safety=SAFETY_UNSAFE if not verdict.ok else (SAFETY_MODIFIED if refused else SAFETY_OK),
        refused=refused,
        fallback=fallback,
        check_time=t2 - t1,
    )


class RecedingHorizonController:
    """Stateful wrapper of :func:`plan_horizon` for a ground station: call :meth:`plan` with the
    measured positions once per horizon, apply the first ``m`` steps of the returned inputs."""

    def __init__(
        self,
        targets: np.ndarray,
        leader: int,
        config: RHCConfig | None = None,
        *,
        seed: Seed = None,
        obstacles: Sequence[Obstacle] = (),
        model: VehicleModel | None = None,
    ) -> None:
        self.config = config or RHCConfig()
        self.targets = _check_positions("targets", targets)
        if not 0 <= int(leader) < self.targets.shape[0]:
            raise UserError(f"leader index must be in 0..{self.targets.shape[0] - 1}, got {leader}")
        self.leader = int(leader)
        self.obstacles = tuple(obstacles)
        self.model = model or self.config.make_model()
        self.rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
        self.previous: np.ndarray | None = None
        self.gate = ideal_gate(self.config, self.obstacles)
        """The one safety gate, on the paper's model (a ground station gates again on the copters')."""
        self.relative = True
        """Followers track their offsets from the leader (eq. (16), the paper's); False: every
        vehicle its own target (a ground station's way out when the leader is held back)."""

    def plan(self, positions: np.ndarray) -> HorizonPlan:
        """Plan the horizon from the measured ``positions`` (N, 3), warm-started by the last plan."""
        self.gate.obstacles = self.obstacles
        plan = plan_horizon(
            positions, self.targets, self.leader, self.config, self.rng,
            previous=self.previous, obstacles=self.obstacles, model=self.model, gate=self.gate,
            relative=self.relative,
        )
        self.previous = plan.inputs
        return plan

    def applied(self, positions: np.ndarray, plan: HorizonPlan) -> list[tuple[np.ndarray, np.ndarray, GateDecision]]:
        """The plan's ``m`` applied steps from ``positions`` as the safety gate lets them through
        (the paper's model: straight segments): ``(input, world velocity, decision)`` per step,
        each step from where the previous one ends."""
        x = np.asarray(positions, dtype=float)
        T, out = float(self.config.horizon), []
        for u in plan.inputs[: int(self.config.m)]:
            v = self.model.velocity(u)
            decision = self.gate.filter(FleetSnapshot.still(x), v, T)
            if decision.intervened:  # the gate only slows: the same slowing of the input
                speed = np.linalg.norm(v, axis=1)
                factors = np.where(speed > 0, np.linalg.norm(decision.velocities, axis=1) / np.maximum(speed, 1e-300), 0.0)
                u = scale_inputs(self.model, u[None], factors[None], T)[0]
                v = decision.velocities
            out.append((u, v, decision))
            x = x + T * v
        return out

    def errors(self, positions: np.ndarray) -> tuple[float, float, float]:
        """:func:`formation_errors` of ``positions`` against this controller's targets."""
        return formation_errors(np.asarray(positions, float), self.targets, self.leader)


def run_rhc(
    starts: np.ndarray,
    targets: np.ndarray,
    leader: int,
    config: RHCConfig | None = None,
    seed: Seed = None,
    *,
    obstacles: Sequence[Obstacle] = (),
    model: VehicleModel | None = None,
) -> RHCResult:
    """Simulate the controller from ``starts`` to the assigned ``targets`` (row i: vehicle i).

    Perfect model: each applied input moves the vehicles by ``T · velocity`` (eq. (28)). One
    numpy Generator, from ``seed``, drives every horizon: the same seed gives the same run.
    """
    config = config or RHCConfig()
    x = _check_positions("starts", starts)
    ctl = RecedingHorizonController(_check_positions("targets", targets, x.shape[0]), leader, config,
                                    seed=seed, obstacles=obstacles, model=model)
    T = float(config.horizon)
    traj, applied, records = [x.copy()], [], []
    least, greatest = math.inf, 0.0
    converged = ctl.errors(x)[1] < config.error_tolerance
    for k in range(int(config.max_horizons)):
        if converged:
            break
        plan = ctl.plan(x)
        seg_min, seg_max, used, gated = math.inf, 0.0, [], math.inf
        for u, v, decision in ctl.applied(x, plan):
            gated = min(gated, decision.least_distance)
            dmin, dmax = pairwise_extremes(x, v, T, config.pair_search)
            seg_min, seg_max = min(seg_min, dmin), max(seg_max, dmax)
            x = x + T * v
            traj.append(x.copy())
            applied.append(u.copy())
            used.append(u)
            if ctl.errors(x)[1] < config.error_tolerance:
                converged = True
                break
        least, greatest = min(least, seg_min), max(greatest, seg_max)
        emax, erms, erel = ctl.errors(x)
        records.append(HorizonRecord(
            index=k, time=(len(traj) - 1) * T, cost=plan.cost, penalty=plan.penalty,
            error_max=emax, error_rms=erms, relative_error_rms=erel,
            min_distance=seg_min, max_distance=seg_max, compute_time=plan.compute_time,
            inputs=np.stack(used), positions=x.copy(), safety=plan.safety, refused=plan.refused,
            planned_min_distance=gated, proposed_min_distance=plan.proposed.least_distance,
        ))
    trajectory = np.stack(traj)
    d = ctl.model.input_dim
    inputs = np.stack(applied) if applied else np.empty((0, x.shape[0], d))
    steps = np.linalg.norm(np.diff(trajectory, axis=0), axis=2)
    if x.shape[0] < 2:
        least, greatest = math.inf, 0.0
    elif not applied:
        least, greatest = pairwise_extremes(trajectory[0], np.zeros_like(trajectory[0]), T, config.pair_search)
    return RHCResult(
        horizons=records,
        trajectory=trajectory,
        inputs=inputs,
        converged=bool(converged),
        time_to_formation=(len(traj) - 1) * T if converged else None,
        distance_flown=float(steps.sum()),
        straight_line_distance=float(np.linalg.norm(ctl.targets - trajectory[0], axis=1).sum()),
        least_separation=float(least),
        greatest_separation=float(greatest),
        total_compute_time=float(sum(r.compute_time for r in records)),
        refused_plans=sum(r.refused for r in records),
        unsafe_plans=sum(r.safety == SAFETY_UNSAFE for r in records),
    )
