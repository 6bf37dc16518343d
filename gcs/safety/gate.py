"""The safety gate: the one piece that decides which velocity setpoints may be sent.

The planner proposes a velocity for every vehicle; :meth:`SafetyGate.filter` returns what may be
sent and its verdict. Everything that commands a vehicle calls it: the ground station once per
horizon on the plan (``hold`` = the horizon) and again at the setpoint rate on what it is about
to stream (``hold`` = one setpoint period, and the periods a lossy link may drop), ``simulate``
and the benchmarks on every applied step.

**The rule (a backup-policy check).** A set of setpoints passes when, flown for ``hold`` seconds
and followed by braking to rest (what every copter does if no further setpoint comes, and what
the gate itself sends next if nothing better passes), the *predicted* paths of every pair keep
at least ``d_safe`` apart with each vehicle anywhere inside its uncertainty, and every vehicle
stays out of every obstacle's keep-out. When a set fails, the vehicle of a failing pair that is
later in the priority order is slowed (half its proposed velocity), then braked (told zero); its
partner follows the same steps once the first is braked. This stops: every step changes one level
of one vehicle, and every vehicle braked passes by definition, since a pair already too close
for its speed (even both braking it comes under D_safe, as predicted) is held to what braking
keeps: nothing the gate sends does worse for any pair than braking both, and such a set's
verdict is ``ok = False`` (said at once, and counted in the report). Braking from now is the path
checked at the previous call (its setpoint held one period, then braking), so with the vehicles
inside their stated uncertainty a set that passed once keeps a passing answer every call after:
*the gate never sends a set whose own backup was not checked*.

**What is predicted.** :class:`gcs.safety.copter.CopterResponse` (ArduPilot's jerk- and
acceleration-limited shaping, the vehicle's lag and the link's delay, during which the vehicle
still flies the setpoint it has). With :class:`~gcs.safety.copter.IdealResponse` (the paper's
model, ``simulate``) the paths are the straight segments and the check is
:func:`gcs.safety.segments.check_plan`'s, exactly, with :func:`~gcs.safety.segments.yield_scales`
to slow the vehicles involved.

**The margin, from the dynamics and the latency** (each vehicle's uncertainty; horizontal and
vertical apart, since copters lag more in climb than in translation):

* ``accel · age²`` for a fix ``age`` seconds old (the vehicle's acceleration unknown within its
  limit while dead-reckoned, and the velocity error that leaves, braked out at the same limit);
* ``k · Δv · min(1, t / TRACKING_RAMP)`` for a velocity change ``Δv`` in the vehicle's schedule (from what it flies now to
  what it is told, and to rest): how far a copter strays from the shaped reference
  (``TRACKING_XY``, ``TRACKING_Z``, measured on ``vehicle_sim`` against random velocity steps,
  the worst case with headroom; ``tests/test_safety_gate.py`` checks them at every sample);
* the spacing of the check's samples (relative speed times half a sample interval).

A pair passes when the horizontal and vertical gaps, each reduced by both uncertainties, still
make ``d_safe``: ``max(0, d_xy − R_xy,i − R_xy,j)² + max(0, |d_z| − R_z,i − R_z,j)² >= d_safe²``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Sequence

import numpy as np
from scipy.spatial import cKDTree

from .copter import CopterResponse, IdealResponse
from .segments import ACCEPT_MARGIN, SafetyVerdict, check_plan, yield_scales

__all__ = ["FleetSnapshot", "GateDecision", "SafetyGate", "TRACKING_XY", "TRACKING_Z", "BRAKE", "planning_room", "tracking_ramp"]

TRACKING_XY = 0.22
"""Metres of horizontal tracking error per m/s of horizontal velocity change (0.19 measured)."""
TRACKING_Z = 2.5
"""Metres of vertical tracking error per m/s of vertical velocity change (2.2 measured: the
altitude loop overshoots a climb)."""
TRACKING_RAMP = 1.0
"""Seconds over which the tracking error grows to its bound (linearly from 0: the prediction
starts at the measured state; checked against vehicle_sim at every sample)."""
TRACKING_FLOOR = 0.1
"""Metres of tracking error of a vehicle told to keep its velocity (noise, rounding)."""
SUBSAMPLES = 4
"""Checked points between two predicted samples (linear in between)."""

LEVEL_FACTORS = (1.0, 0.5, 0.0)
"""The fraction of its proposed velocity a vehicle is sent at each level: as proposed, slowed
(halved), braked. A quarter-speed level between (tried in issue 15) let a dense 16-vehicle V
finish once, but with it the in-process property test's examples met a fleet the gate cannot
keep apart (nor can it with three levels: the strict xfails in tests/test_safety_gate.py)."""
FULL, SLOW, BRAKE = 0, 1, len(LEVEL_FACTORS) - 1
LEVEL_NAMES = ("as proposed",) + ("slowed",) * (BRAKE - 1) + ("braked",)


@dataclass(frozen=True)
class FleetSnapshot:
    """What the gate knows of the vehicles at one time (scenario frame, z up, SI units)."""

    positions: np.ndarray
    """(N, 3) positions, dead-reckoned to the snapshot's time."""
    velocities: np.ndarray
    """(N, 3) measured velocities."""
    commands: np.ndarray
    """(N, 3) the velocity setpoint each vehicle is flying now (zero: hovering or braking)."""
    fix_ages: np.ndarray | None = None
    """(N,) seconds since each fix was measured (None: 0)."""
    accelerations: np.ndarray | None = None
    """(N, 3) measured accelerations (None: 0)."""

    @classmethod
    def still(cls, positions: np.ndarray) -> "FleetSnapshot":
        x = np.asarray(positions, dtype=float)
        return cls(x, np.zeros_like(x), np.zeros_like(x))


@dataclass(frozen=True)
class GateDecision:
    """What may be sent and the verdict on it (indices 0-based)."""

    velocities: np.ndarray
    """(N, 3): the setpoints to send."""
    ok: bool
    """The predicted paths of what is sent keep every limit."""
    least_distance: float
    """Worst-case predicted least separation of what is sent (m; uncertainties taken off;
    negative: the uncertainties overlap by that much)."""
    pair: tuple[int, int] | None
    levels: np.ndarray
    """(N,) per vehicle: the index in ``LEVEL_FACTORS`` of what it is sent (0 as proposed,
    ``BRAKE`` braked)."""
    d_safe: float
    proposed_ok: bool
    """The proposal itself passed."""
    obstacle_clearance: float = math.inf
    cause: tuple[int, int] | None = None
    """The pair (or ``(v, v)``: a vehicle and a keep-out) that made the gate change the proposal."""

    @property
    def changed(self) -> np.ndarray:
        return np.flatnonzero(self.levels > FULL)

    @property
    def intervened(self) -> bool:
        return bool(np.any(self.levels > FULL))

    def describe(self, names: Sequence[object] | None = None) -> str:
        """One line: what the gate changed and the predicted least separation."""
        label = (lambda i: str(names[i])) if names is not None else (lambda i: str(i + 1))
        parts = []
        for name, which in (("slowed", (self.levels > FULL) & (self.levels < BRAKE)), ("braked", self.levels == BRAKE)):
            who = [label(i) for i in np.flatnonzero(which)]
            if who:
                parts.append(f"{name} {', '.join(who)}")
        what = "; ".join(parts) if parts else "passed as proposed"
        if self.cause is not None:
            i, j = self.cause
            what += (f" for vehicles {label(i)} and {label(j)}" if i != j else f" for vehicle {label(i)} near a keep-out")
        if self.pair is None:
            return f"{what} (no pair within reach)"
        i, j = self.pair
        verdict = "" if self.ok else ": UNSAFE, the best the gate could do"
        return (f"{what} (predicted least separation {self.least_distance:.2f} m, vehicles {label(i)} and "
                f"{label(j)}, vs D_safe {self.d_safe:g} m){verdict}")


@dataclass
class SafetyGate:
    """The one gate (module docstring). ``response``: how the vehicles fly a setpoint."""

    d_safe: float
    response: CopterResponse | IdealResponse = field(default_factory=CopterResponse)
    obstacles: Sequence = ()
    delay: float = 0.05
    """Seconds a setpoint takes to reach a vehicle (the uplink), measured or assumed."""
    priority: Sequence[int] | None = None
    """Vehicle indices, right of way first (default 0, 1, ...): who keeps going when two conflict."""
    pair_search: str = "all"
    """The paper's model only: ``tree`` checks the pairs a kd-tree finds within reach
    (:class:`gcs.rhc.pairs.CheckPairs`, the same verdict as every pair), ``all`` every pair."""

    def filter(self, snapshot: FleetSnapshot, proposal: np.ndarray, holds: float | Sequence[float]) -> GateDecision:
        """What may be sent of ``proposal`` (N, 3) from ``snapshot``, each set checked held for
        every duration in ``holds`` then braked to rest."""
        proposal = np.asarray(proposal, dtype=float)
        holds = (float(holds),) if np.isscalar(holds) else tuple(float(h) for h in holds)
        if self.response.ideal:
            return self._filter_ideal(snapshot, proposal, max(holds))
        return self._filter_copter(snapshot, proposal, holds)

    # ------------------------------------------------------------------ the paper's model
    def check(self, positions: np.ndarray, velocities: np.ndarray, T: float, *, pairs=None) -> SafetyVerdict:
        """The paper's model: the verdict on flying ``velocities`` ``(m, N, 3)`` (or ``(N, 3)``),
        each step held ``T``, from ``positions`` (exact over the straight segments; accepted when
        ``no_worse`` with :data:`~gcs.safety.segments.ACCEPT_MARGIN`). ``pairs``: a
        :class:`~gcs.rhc.pairs.CheckPairs` of ``positions`` to reuse (else one is made if
        ``pair_search`` is ``tree``)."""
        return check_plan(positions, velocities, T, self.d_safe, self.obstacles, margin=ACCEPT_MARGIN,
                          pairs=self._pairs(positions, velocities, T, pairs))

    def yield_factors(self, positions: np.ndarray, velocities: np.ndarray, T: float, *, pairs=None) -> np.ndarray:
        """The paper's model: per-vehicle speed factors that make ``velocities`` pass, slowing (at
        worst stopping) the vehicles involved, later in :attr:`priority` first."""
        return yield_scales(positions, velocities, T, self.d_safe, self.obstacles, priority=self.priority,
                            pairs=self._pairs(positions, velocities, T, pairs))

    def pair_index(self, positions: np.ndarray):
        """The paper's model: a :class:`~gcs.rhc.pairs.CheckPairs` of ``positions`` when
        ``pair_search`` is ``tree`` (None: every pair), to reuse over several checks from there."""
        if self.pair_search != "tree":
            return None
        from gcs.rhc.pairs import CheckPairs  # (gcs.rhc imports this package)

        return CheckPairs(positions)

    def _pairs(self, positions: np.ndarray, velocities: np.ndarray, T: float, index=None):
        index = self.pair_index(positions) if index is None else index
        return None if index is None else index(velocities, T, self.d_safe, ACCEPT_MARGIN)

    def _filter_ideal(self, snap: FleetSnapshot, proposal: np.ndarray, T: float) -> GateDecision:
        x0 = snap.positions
        index = self.pair_index(x0)
        verdict = self.check(x0, proposal, T, pairs=index)
        levels = np.zeros(x0.shape[0], dtype=int)
        sent, proposed_ok = proposal, verdict.no_worse
        if not verdict.no_worse:
            scales = self.yield_factors(x0, proposal, T, pairs=index)
            sent = proposal * scales[:, None]
            levels[scales < 1.0] = SLOW
            levels[scales == 0.0] = BRAKE
            verdict = self.check(x0, sent, T, pairs=index)
        return GateDecision(sent, bool(verdict.no_worse), verdict.least_distance, verdict.pair, levels,
                            self.d_safe, proposed_ok, verdict.obstacle_clearance)

    # ------------------------------------------------------------------ a copter's dynamics
    def _filter_copter(self, snap: FleetSnapshot, proposal: np.ndarray, holds: tuple[float, ...]) -> GateDecision:
        n = proposal.shape[0]
        rank = np.empty(n, dtype=int)
        rank[np.asarray(self.priority if self.priority is not None else range(n), dtype=int)] = np.arange(n)
        options = np.stack([f * proposal if f else np.zeros_like(proposal) for f in LEVEL_FACTORS])  # by level
        tables = [self._table(p) for p in self._paths(snap, options, holds)]
        # The floor of each pair: D_safe, or, where even both braking cannot keep it (the pair is
        # already too close for its speed), what braking keeps; nothing may do worse than that.
        level = np.zeros(n, dtype=int)
        bad = set().union(*(t.failing(level, False) for t in tables))
        if not bad:  # the proposal passes as it is (the usual case)
            return self._decision(proposal, level, tables, True)
        cause = min(bad)
        for _ in range(BRAKE * n + 1):
            bad = set().union(*(t.failing(level, True) for t in tables))
            if not bad:
                break
            for i, j in sorted(bad):
                later, other = (i, j) if rank[i] > rank[j] else (j, i)
                if level[later] < BRAKE:
                    level[later] += 1
                elif level[other] < BRAKE:
                    level[other] += 1
        sent = options[level, np.arange(n)]
        return self._decision(sent, level, tables, False, cause)

    def _decision(self, sent: np.ndarray, level: np.ndarray, tables: list["_Table"], proposed_ok: bool,
                  cause: tuple[int, int] | None = None) -> GateDecision:
        least, pair = min((t.least(level) for t in tables), key=lambda r: r[0])
        clearance = min(t.clearance(level) for t in tables)
        ok = not any(t.failing(level, False) for t in tables)
        return GateDecision(sent, ok, least, pair, level, self.d_safe, proposed_ok, clearance, cause)

    def _paths(self, snap: FleetSnapshot, options: np.ndarray, holds: tuple[float, ...]) -> list["_Paths"]:
        """Predicted paths and uncertainties of every vehicle under every option ``(L, N, 3)``,
        one :class:`_Paths` per hold (one prediction for them all)."""
        L, n = options.shape[:2]
        H = len(holds)
        rep = lambda a: np.tile(np.asarray(a, dtype=float), (H * L, 1))  # noqa: E731
        acc = None if snap.accelerations is None else rep(snap.accelerations)
        cmd = rep(snap.commands)
        targets = np.tile(options.reshape(L * n, 3), (H, 1))
        hold = np.repeat(np.asarray(holds, dtype=float), L * n)
        pred = self.response.predict(rep(snap.positions), rep(snap.velocities), acc,
                                     [(self.delay, cmd), (hold, targets)])
        X = pred.positions.reshape(-1, H, L, n, 3)
        v0 = rep(snap.velocities)
        change = np.stack([np.abs(targets - v0), np.abs(cmd - v0), np.abs(targets), np.abs(v0)])
        dxy = np.sqrt(change[..., 0] ** 2 + change[..., 1] ** 2).max(axis=0)
        dz = change[..., 2].max(axis=0)
        ages = np.zeros(n) if snap.fix_ages is None else np.nan_to_num(np.asarray(snap.fix_ages, float), posinf=1e3)
        ages = np.tile(np.clip(ages, 0.0, None), H * L)
        r = self.response
        base_xy = (TRACKING_FLOOR + r.accel_xy * ages ** 2).reshape(H, L, n)
        base_z = (TRACKING_FLOOR + r.accel_z * ages ** 2).reshape(H, L, n)
        track_xy, track_z = (TRACKING_XY * dxy).reshape(H, L, n), (TRACKING_Z * dz).reshape(H, L, n)
        return [_Paths(X[:, h], base_xy[h], base_z[h], track_xy[h], track_z[h], pred.step) for h in range(H)]

    def _table(self, paths: "_Paths") -> "_Table":
        """Every pair's worst-case least distance under every pair of levels, and every vehicle's
        obstacle clearance under every level, for one hold. Pairs that a cheap bound shows to
        keep D_safe whatever the levels are not computed further (their bound is kept)."""
        C, L, n = paths.X.shape[:3]
        S = (C - 1) * SUBSAMPLES + 1 if C > 1 else C                                      # fine samples
        # Each fine step is a quarter of a coarse one (linear in between), so the coarse samples
        # give the fine half gap and how far a path gets from its start (a segment's farthest point
        # is an end).
        steps = np.linalg.norm(np.diff(paths.X, axis=0), axis=3) if C > 1 else np.zeros((1, L, n))  # (C-1, L, N)
        half_gap = 0.5 * steps.max(axis=0) / (SUBSAMPLES if C > 1 else 1)                # (L, N)
        ramp = tracking_ramp(np.arange(S) * (paths.step / SUBSAMPLES))[:, None, None]
        rxy = paths.base_xy + half_gap + ramp * paths.track_xy                           # (S, L, N)
        rz = paths.base_z + ramp * paths.track_z
        table = _Table(self.d_safe, n)
        if n > 1 and self.d_safe > 0:
            travel = np.linalg.norm(paths.X - paths.X[:1], axis=3).max(axis=0)           # (L, N)
            reach = (travel + np.hypot(rxy, rz).max(axis=0)).max(axis=0)
            I, J = _candidate_pairs(paths.X[0, FULL], reach, self.d_safe)
            # The screen, a lower bound of every distance the fine check can find: a fine sample is
            # within half a step of the nearest coarse one (for both vehicles of a pair at once),
            # and no uncertainty there exceeds the one half a step later (it grows with time).
            near_step = 0.5 * np.maximum(np.concatenate([steps[:1], steps]), np.concatenate([steps, steps[-1:]]))[:C]
            at = np.minimum(np.arange(C) * SUBSAMPLES + SUBSAMPLES // 2, S - 1)
            Rxy, Rz = rxy[at], rz[at]                                                    # (C, L, N)
            # First over all levels at once: the coarse samples of level FULL, each vehicle
            # widened by how far any level is from them.
            Xc = paths.X[:, FULL]                                                        # (C, N, 3)
            slack = (np.linalg.norm(paths.X - Xc[:, None], axis=3) + near_step).max(axis=1)   # (C, N)
            rel = Xc[:, I] - Xc[:, J]
            wide = slack[:, I] + slack[:, J]
            bound = _signed_gap(np.hypot(rel[..., 0], rel[..., 1]) - Rxy.max(axis=1)[:, I] - Rxy.max(axis=1)[:, J] - wide,
                                np.abs(rel[..., 2]) - Rz.max(axis=1)[:, I] - Rz.max(axis=1)[:, J] - wide).min(axis=0)
            near = bound < self.d_safe
            if np.any(~near):
                k = int(np.argmin(np.where(near, np.inf, bound)))
                table.bound = (float(bound[k]), (int(I[k]), int(J[k])))
            I, J = I[near], J[near]
            if I.size:
                # The same bound for each pair of levels, then the exact worst case over the fine
                # samples where the bound is under D_safe.
                rel = paths.X[:, :, None, I] - paths.X[:, None, :, J]                    # (C, L, L, P, 3)
                wide = near_step[:, :, None, I] + near_step[:, None, :, J]
                gaps = _signed_gap(np.hypot(rel[..., 0], rel[..., 1]) - Rxy[:, :, None, I] - Rxy[:, None, :, J] - wide,
                                   np.abs(rel[..., 2]) - Rz[:, :, None, I] - Rz[:, None, :, J] - wide).min(axis=0)
                li, lj, k = np.nonzero(gaps < self.d_safe)
                if k.size:
                    i, j = I[k], J[k]
                    Xt = np.moveaxis(paths.X, 0, 2)                                      # (L, N, C, 3)
                    rel = _subsample(np.moveaxis(Xt[li, i] - Xt[lj, j], 1, 0), SUBSAMPLES)  # (S, Q, 3)
                    rt, zt = np.moveaxis(rxy, 0, 2), np.moveaxis(rz, 0, 2)               # (L, N, S)
                    gxy = np.hypot(rel[..., 0], rel[..., 1]) - (rt[li, i] + rt[lj, j]).T
                    gz = np.abs(rel[..., 2]) - (zt[li, i] + zt[lj, j]).T
                    gaps[li, lj, k] = _signed_gap(gxy, gz).min(axis=0)
                table.I, table.J, table.gaps = I, J, gaps                                # (L, L, P)
        if self.obstacles:
            Xf = _subsample(paths.X.reshape(C, L * n, 3), SUBSAMPLES).reshape(-1, L, n, 3)  # (S, L, N, 3)
            centres = np.array([o.center for o in self.obstacles], dtype=float)
            limits = np.array([o.radius for o in self.obstacles], dtype=float) + 0.5 * self.d_safe
            rel = Xf[..., None, :] - centres                                             # (S, L, N, K, 3)
            d = _signed_gap(np.hypot(rel[..., 0], rel[..., 1]) - rxy[..., None], np.abs(rel[..., 2]) - rz[..., None])
            table.obstacle = (d.min(axis=0) - limits).min(axis=-1)                      # (L, N)
        return table


@dataclass(frozen=True)
class _Paths:
    X: np.ndarray
    """(C, L, N, 3) predicted positions per option level, every ``step`` seconds."""
    base_xy: np.ndarray
    """(L, N) horizontal uncertainty at the start (the fix's age)."""
    base_z: np.ndarray
    track_xy: np.ndarray
    """(L, N) horizontal tracking uncertainty, reached :data:`TRACKING_RAMP` s into the path."""
    track_z: np.ndarray
    step: float


class _Table:
    """One hold's verdicts under any choice of levels (see :meth:`SafetyGate._table`): a pair
    fails under ``min(d_safe, what both braking keeps)`` (``floors``) or ``d_safe``; a vehicle
    ``(v, v)`` inside a keep-out by more than braking leaves it."""

    def __init__(self, d_safe: float, n: int) -> None:
        self.d_safe, self.n = d_safe, n
        self.I = self.J = np.zeros(0, dtype=int)
        self.gaps = np.zeros((BRAKE + 1, BRAKE + 1, 0))
        """(L, L, P): pair p's worst-case least distance with I[p] at the first level, J[p] at the
        second (exact where under d_safe; where not, a lower bound of it that is at least d_safe)."""
        self.bound: tuple[float, tuple[int, int]] | None = None
        """The least lower bound of the pairs screened out (all at least d_safe) and its pair."""
        self.obstacle: np.ndarray | None = None
        """(L, N): each vehicle's least clearance of every keep-out, per level."""

    def _pair_gaps(self, level: np.ndarray) -> np.ndarray:
        return self.gaps[level[self.I], level[self.J], np.arange(self.I.size)]

    def failing(self, level: np.ndarray, floors: bool) -> set[tuple[int, int]]:
        """The pairs (and ``(v, v)`` for keep-outs) that fail with ``level``; ``floors``: each
        limit lowered to what braking both (braking the vehicle) keeps."""
        g = self._pair_gaps(level)
        limit = np.minimum(self.d_safe, self.gaps[BRAKE, BRAKE]) if floors else self.d_safe
        bad = {(int(i), int(j)) for i, j in zip(self.I[g < limit - 1e-9], self.J[g < limit - 1e-9])}
        if self.obstacle is not None:
            o = self.obstacle[level, np.arange(self.n)]
            floor = np.minimum(0.0, self.obstacle[BRAKE]) if floors else 0.0
            bad |= {(int(v), int(v)) for v in np.flatnonzero(o < floor - 1e-9)}
        return bad

    def least(self, level: np.ndarray) -> tuple[float, tuple[int, int] | None]:
        """The worst-case least distance with ``level`` and its pair (a screened-out pair's bound
        where that is lower: then at least d_safe); ``(inf, None)``: no pair within reach."""
        best: tuple[float, tuple[int, int] | None] = (math.inf, None) if self.bound is None else self.bound
        if self.I.size:
            g = self._pair_gaps(level)
            k = int(np.argmin(g))
            if g[k] < best[0]:
                best = (float(g[k]), (int(self.I[k]), int(self.J[k])))
        return best

    def clearance(self, level: np.ndarray) -> float:
        return math.inf if self.obstacle is None else float(self.obstacle[level, np.arange(self.n)].min())


def planning_room(speed: float) -> float:
    """Metres of tracking uncertainty the gate keeps for one copter told ``speed`` m/s: what a
    planner should add round a keep-out so that its paths are ones the gate lets fly."""
    return TRACKING_FLOOR + TRACKING_XY * float(speed)


def tracking_ramp(t: np.ndarray) -> np.ndarray:
    """The fraction of its tracking bound a copter's error may have reached ``t`` s into a path."""
    return np.minimum(1.0, np.asarray(t, dtype=float) / TRACKING_RAMP)


def _signed_gap(gxy: np.ndarray, gz: np.ndarray) -> np.ndarray:
    """The least distance two uncertainty cylinders leave (``hypot`` of the positive gaps), or,
    when they overlap on both axes, the sum of both (negative) gaps: signed, so that among pairs
    already too close, deeper ranks lower (what "no worse than braking" compares)."""
    both = (gxy < 0.0) & (gz < 0.0)
    return np.where(both, gxy + gz, np.hypot(np.maximum(gxy, 0.0), np.maximum(gz, 0.0)))


def _subsample(X: np.ndarray, k: int) -> np.ndarray:
    """``k`` points per interval of the samples ``(S, N, 3)``, linear in between (and the last)."""
    if X.shape[0] < 2 or k <= 1:
        return X
    f = (np.arange(k) / k)[None, :, None, None]
    inner = X[:-1, None] + f * (X[1:, None] - X[:-1, None])
    return np.concatenate([inner.reshape(-1, *X.shape[1:]), X[-1:]])


def _candidate_pairs(x: np.ndarray, reach: np.ndarray, d_safe: float) -> tuple[np.ndarray, np.ndarray]:
    """Pairs ``I < J`` whose paths can come within ``d_safe``: start distance at most both reaches plus it."""
    n = x.shape[0]
    if n <= 64:
        I, J = np.triu_indices(n, 1)
    else:
        pairs = cKDTree(x).query_pairs(2.0 * float(reach.max()) + d_safe, output_type="ndarray")
        if not len(pairs):
            return np.zeros(0, int), np.zeros(0, int)
        I, J = pairs[:, 0], pairs[:, 1]
    near = np.linalg.norm(x[I] - x[J], axis=1) <= reach[I] + reach[J] + d_safe
    return I[near], J[near]
