"""The cost of one receding horizon (eqs. (16)-(20), (30)), vectorised over a population.

A decision vector follows eq. (31): ``[u_1(k|k) … u_N(k|k), …, u_1(k+p−1|k) … u_N(k+p−1|k)]``,
so a population ``X`` of shape ``(pop, p·N·d)`` reshapes to ``(pop, p, N, d)``. Inputs are held
over each sampling period ``T`` (eq. (29)) and the models make the velocity depend on the input
only, so each vehicle flies ``p`` straight segments and every quantity below is exact.

**Tracking (eq. (30)), leader–follower reference of Fig. 9.** The leader ``L`` tracks its
absolute target; follower ``i`` tracks its offset from the leader ``Δx_ref,i = target_i −
target_L``, i.e. ``e_i = Δx_ref,i − (x_i − x_L)`` (eq. (16)), and ``e_L = target_L − x_L``.
``J = Σ_j Σ_i e_iᵀ Q e_i`` over the predicted states ``x(k+1|k) … x(k+p|k)``, ``Q`` diagonal
with three weights (eq. (16) prints ``diag(q1..q4)`` for a 3-D state: read as a typo).

**Penalties (eq. (20)), exact.** Eq. (17)'s minus sign before the z term is a typo; the
Euclidean distance is used. On a segment the relative position ``r(t) = r0 + w t`` is linear,
so ``d(t) = |r(t)|`` is the square root of a quadratic in ``t``: its minimum is at the clipped
closest-approach time, its maximum at an endpoint (``d`` is convex), and
``∫ max(0, D − d(t)) dt`` has a closed form (``∫ √(σ² + L²) dσ = ½[σ√(σ²+L²) + L² asinh(σ/L)]``
with ``L`` the miss distance of the line). Nothing can pass through anything unseen. Each
violated constraint ``g(t) <= 0`` of a segment adds::

    penalty_weight * ( ∫_0^T max(0, g(t)) dt  +  T * max(0, max_t g(t)) )

The integral is eq. (20); the second, *guard* term (same units, m·s) is ours: the integral
alone vanishes like depth^1.5 for a grazing violation, so the guard makes the penalty grow
linearly with the depth of the worst violation; both are zero exactly when the constraint holds
all along the segment. The constraints:

* ``D_safe <= d_ij(t)`` and ``d_ij(t) <= D_com`` for every pair (eqs. (18), (19)), summed over
  ordered pairs ``i ≠ j`` as eq. (20) writes it (each unordered pair counts twice). Only when
  ``collisions`` is on.
* a static spherical obstacle ``(centre, radius)``: ``|x_i(t) − centre| >= radius + D_safe/2``
  (the vehicle is a ball of diameter ``D_safe``), once per vehicle.
* state bounds (eq. (29), Table 11): ``x_min <= x_i(k+j|k) <= x_max`` at the predicted states;
  a box is convex, so a segment between two inside points stays inside. Adds
  ``penalty_weight * T * Σ`` (distance outside the box, per coordinate).

**Prefilter.** Over ``p`` segments a pair's distance changes by at most ``2·v_max·T·p`` (the
model's ``max_speed``), so only pairs with ``d_ij(k) < D_safe + 2 v_max T p`` are checked for
``D_safe`` and only those with ``d_ij(k) > D_com − 2 v_max T p`` for ``D_com`` (likewise for
obstacles with ``v_max T p``, and the state bounds are checked only if some vehicle is within
``v_max T p`` of a face). The lists are built once per horizon, from the current state, so the
prefilter never changes a cost. They are found without building every pair
(:mod:`gcs.rhc.pairs`: a kd-tree for the near pairs, a bound on the distance through the
fleet's centre for the far ones, O(N log N) when few pairs qualify) and kept by the same test,
so they are the pairs, in the order, of the all-pairs computation (``pair_search="all"``).
Eq. (19) binds every pair: a fleet much wider than ``D_com`` has O(N²) far pairs, all kept.

**Evaluation** (see :class:`HorizonCost`). Per call the population is laid out component-major
with the population last (``(3, N, p, pop)``), so a velocity component is one contiguous block.
The kept rows of a constraint are then filtered per member by one matrix product: ``β = r0·w``
for every (row, segment, member) is linear in the velocities, ``β = E V`` with ``E`` holding
``±r0`` in the columns of the two vehicles (dense for a few vehicles, sparse beyond). Two exact
bounds use it:

* below (``d >= D``): ``d(t) >= r̂0·r(t) >= |r0| + (T/|r0|) Σ_{l<=j} min(0, β_l)`` over segment
  ``j``, so a member whose bound is ``>= D`` by a margin cannot violate;
* above (``d <= D``): the farthest point of a segment is an endpoint and
  ``|r|² <= |r0|² + 2T Σ_l β_l + (2 v T (j+1))²`` at the end of segment ``j``, ``v`` the
  largest speed of the population.

Only the rows and members that pass (a handful, usually) are gathered and tested exactly, and
only the violated ones pay for the closed-form integral. The margin (:data:`_SLACK`, 1 nm) is
far above rounding, so the filter drops nothing the exact test would keep: costs are those of
the plain evaluation of every kept row, up to rounding.

With ``p = 1`` and more than 20 vehicles (the hot path at scale) the ``D_safe`` and obstacle
filter runs in float32 with its bound widened far beyond float32's rounding
(:func:`_single_precision_filter`), chunk by chunk of rows, each chunk's candidates tested
exactly (float64) at once while they are in the cache: it keeps a superset of the float64
filter's candidates, and the same exact operations give the same costs, bit for bit.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np
from scipy import sparse

from gcs.errors import UserError

from .model import VehicleModel
from .pairs import all_pairs, least_and_greatest, pairs_beyond, pairs_within

_STILL = 1e-9
"""Relative displacement (m) over a segment below which a distance is treated as constant."""

_SLACK = 1e-9
"""Margin (m) of the per-call filter: a member is dropped only if it clears the limit by more."""

_DENSE_COLUMNS = 60
"""``E`` (one column per vehicle and axis, 3 N) is dense up to this many columns, sparse beyond
(measured: a dense product is faster up to about 20 vehicles)."""

_CHUNK_ROWS = 4096
"""Rows of ``E`` per product in the single-precision filter: a chunk's products (0.8 MB at pop
50), candidates and vehicles stay in the cache for its exact test (measured, 1000 vehicles: 4096
rows per chunk 16 ms per call, 32768 rows 23 ms)."""

_SINGLE_SLACK = 1e-4
"""Relative margin of the single-precision filter (float32 rounds at 6e-8; see
:func:`_single_precision_filter`)."""

PAIR_SEARCHES = ("tree", "all")
"""How :class:`HorizonCost` finds the pairs to check: ``tree`` (kd-tree, O(N log N), the default)
or ``all`` (every pair, O(N²) memory: the reference, for tests and benchmarks)."""


@dataclass(frozen=True)
class Obstacle:
    """A static sphere to keep out of: ``|x − centre| >= radius + D_safe/2``."""

    center: tuple[float, float, float]
    radius: float

    def __post_init__(self) -> None:
        c = tuple(float(v) for v in self.center)
        if len(c) != 3 or not all(math.isfinite(v) for v in c):
            raise UserError(f"obstacle center must be 3 finite numbers, got {self.center!r}")
        if not (math.isfinite(self.radius) and self.radius >= 0):
            raise UserError(f"obstacle radius must be a non-negative number, got {self.radius!r}")
        object.__setattr__(self, "center", c)
        object.__setattr__(self, "radius", float(self.radius))


# --------------------------------------------------------------------------- segment geometry
def _quadratic(r0: np.ndarray, w: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``a = |w|², b = r0·w, c = |r0|²`` of ``|r0 + w t|² = a t² + 2 b t + c``."""
    a = w[..., 0] * w[..., 0] + w[..., 1] * w[..., 1] + w[..., 2] * w[..., 2]
    b = r0[..., 0] * w[..., 0] + r0[..., 1] * w[..., 1] + r0[..., 2] * w[..., 2]
    c = r0[..., 0] * r0[..., 0] + r0[..., 1] * r0[..., 1] + r0[..., 2] * r0[..., 2]
    return a, b, c


def _extremes(a: np.ndarray, b: np.ndarray, c: np.ndarray, T: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact ``min`` and ``max`` over ``t ∈ [0, T]`` of ``√(a t² + 2 b t + c)``."""
    with np.errstate(divide="ignore", invalid="ignore"):
        t_star = np.where(a > 0, np.clip(-b / a, 0.0, T), 0.0)
    dmin = np.sqrt(np.maximum(c + t_star * (2.0 * b + a * t_star), 0.0))
    dmax = np.sqrt(np.maximum(c, c + T * (2.0 * b + a * T)))
    return dmin, dmax


def segment_distance_extremes(r0: np.ndarray, w: np.ndarray, T: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact min and max over ``t ∈ [0, T]`` of ``|r0 + w t|`` (arrays ``(..., 3)``)."""
    return _extremes(*_quadratic(np.asarray(r0, float), np.asarray(w, float)), float(T))


def _primitive(S: np.ndarray, L2: np.ndarray) -> np.ndarray:
    """``F(σ) = σ √(σ² + L²) + L² asinh(σ / L) = 2 ∫_0^σ √(s² + L²) ds`` for every row of ``S``.

    Fine at ``L = 0``: below ``L = 1e-150`` the second term is under 1e-297, so ``L`` is clamped
    there and ``σ / L`` stays finite.
    """
    root = S * S
    root += L2
    np.sqrt(root, out=root)
    root *= S
    arg = S / np.maximum(np.sqrt(L2), 1e-150)
    np.arcsinh(arg, out=arg)
    arg *= L2
    root += arg
    return root


def _violation_integral(
    a: np.ndarray, b: np.ndarray, c: np.ndarray, T: float, D: float | np.ndarray, above: bool
) -> np.ndarray:
    """Eq. (20)'s integral on a segment, exact: ``∫_0^T max(0, D − d(t)) dt`` (``above=False``)
    or ``∫_0^T max(0, d(t) − D) dt``, with ``d(t) = √(a t² + 2bt + c)`` (1-D arrays; ``D`` a
    scalar or one per element).

    With ``σ = (a t + b)/√a`` the distance is ``√(σ² + L²)``, ``L² = c − b²/a`` the squared miss
    distance of the line, and ``dt = dσ/√a``; ``d < D`` exactly on ``|σ| < ρ = √(D² − L²)``.
    With ``G(σ) = D σ − F(σ)/2`` (:func:`_primitive`), ``σ0 = b/√a``, ``σT = σ0 + √a T`` and
    ``[s1, s2]`` the segment ``[σ0, σT]`` clipped into ``[−ρ, ρ]`` (empty, ``s1 = s2``, when they
    are disjoint, since ``σ0 <= σT``)::

        below = (G(s2) − G(s1)) / √a,    above = below − (G(σT) − G(σ0)) / √a

    (``∫ (d − D) dt = −[G]_{σ0}^{σT} / √a``). All the ``G`` come from one stacked evaluation. A
    segment whose relative displacement is below ``_STILL`` keeps the constant distance ``√c``.
    """
    any_still = bool(a.min() <= (_STILL / T) ** 2) if a.size else False
    if any_still:
        still = a <= (_STILL / T) ** 2
        a = np.where(still, 1.0, a)
    sa = np.sqrt(a)
    S = np.empty((4 if above else 2,) + a.shape)  # rows s1, s2 (then σ0, σT)
    np.divide(b, sa, out=S[0])  # σ0
    np.multiply(sa, T, out=S[1])
    S[1] += S[0]  # σT
    L2 = S[0] * S[0]
    np.subtract(c, L2, out=L2)
    np.maximum(L2, 0.0, out=L2)
    rho = D * D - L2
    np.maximum(rho, 0.0, out=rho)
    np.sqrt(rho, out=rho)
    if above:
        S[2:] = S[:2]
    np.minimum(S[:2], rho, out=S[:2])
    np.maximum(S[:2], np.negative(rho, out=rho), out=S[:2])
    G = _primitive(S, L2)
    G *= -0.5
    G += D * S
    value = G[1] - G[0]
    if above:
        value -= G[3]
        value += G[2]
    value /= sa
    np.maximum(value, 0.0, out=value)
    if any_still:
        gap = D - np.sqrt(c) if not above else np.sqrt(c) - D
        value = np.where(still, T * np.maximum(gap, 0.0), value)
    return value


def _least_distance2(a: np.ndarray, b: np.ndarray, c: np.ndarray, T: float, out: np.ndarray) -> np.ndarray:
    """``c + t* (2b + a t*)`` at the closest-approach time ``t* = clip(−b/a, 0, T)``, into ``out``.

    The squared least distance on each segment, in place; the operations round exactly like
    ``c + t (2b + a t)`` (sign flips being exact), so every caller gets the same values."""
    s = np.maximum(a, 1e-300)
    np.divide(b, s, out=s)
    np.maximum(s, -T, out=s)
    np.minimum(s, 0.0, out=s)  # s = −t*
    np.multiply(a, s, out=out)
    np.subtract(b + b, out, out=out)  # 2b + a t*
    out *= s
    return np.subtract(c, out, out=out)  # c + t* (2b + a t*)


def _guarded_violation(
    a: np.ndarray, b: np.ndarray, c: np.ndarray, d2: np.ndarray, T: float, limit: float | np.ndarray, above: bool
) -> np.ndarray:
    """Eq. (20)'s penalty of each violated segment: the exact integral
    (:func:`_violation_integral`) plus the guard ``T · max_t g(t)``, ``d2`` the squared extreme
    distance (least for ``above=False``, greatest otherwise)."""
    value = _violation_integral(a, b, c, T, limit, above)
    depth = np.sqrt(np.maximum(d2, 0.0))  # the extreme distance
    depth -= limit
    np.abs(depth, out=depth)  # max_t g(t) of the violated constraint
    depth *= T
    value += depth
    return value


def distance_below_integral(r0: np.ndarray, w: np.ndarray, T: float, D: float) -> np.ndarray:
    """``∫_0^T max(0, D − |r0 + w t|) dt``, exact, for arrays ``(..., 3)``."""
    a, b, c = _quadratic(np.asarray(r0, float), np.asarray(w, float))
    return _violation_integral(a.ravel(), b.ravel(), c.ravel(), float(T), float(D), False).reshape(a.shape)


def distance_above_integral(r0: np.ndarray, w: np.ndarray, T: float, D: float) -> np.ndarray:
    """``∫_0^T max(0, |r0 + w t| − D) dt``, exact, for arrays ``(..., 3)``."""
    a, b, c = _quadratic(np.asarray(r0, float), np.asarray(w, float))
    return _violation_integral(a.ravel(), b.ravel(), c.ravel(), float(T), float(D), True).reshape(a.shape)


def pairwise_extremes(
    positions: np.ndarray, velocities: np.ndarray, T: float, pair_search: str = "tree"
) -> tuple[float, float]:
    """Least and greatest distance between any two vehicles while they fly ``positions (N, 3)``
    + ``t · velocities (N, 3)``, ``t ∈ [0, T]`` (exact, the values of every pair; from the pairs
    that can attain them, :func:`gcs.rhc.pairs.least_and_greatest`; ``pair_search="all"``: from
    every pair). ``(inf, 0)`` for fewer than 2 vehicles."""
    if pair_search == "tree":
        return least_and_greatest(positions, velocities, T)
    n = positions.shape[0]
    if n < 2:
        return math.inf, 0.0
    I, J = all_pairs(n)
    dmin, dmax = segment_distance_extremes(positions[I] - positions[J], velocities[I] - velocities[J], T)
    return float(dmin.min()), float(dmax.max())


# --------------------------------------------------------------------------------- the cost
@dataclass(eq=False)
class _Constraints:
    """One family of distance constraints, one row each: vehicle ``first[k]`` against vehicle
    ``second[k]`` (pairs) or against the fixed point ``points[:, k]`` (obstacles, ``second`` None).

    ``below``: ``d >= limit`` (safe distance, obstacles), else ``d <= limit`` (communication).
    ``count`` multiplies the row's penalty: 2 for pairs (eq. (20) sums ordered pairs), 1 else.
    """

    below: bool
    first: np.ndarray
    second: np.ndarray | None
    points: np.ndarray | None
    limit: float | np.ndarray
    limit2: float | np.ndarray
    """``limit²``."""
    per_row: bool
    """True when ``limit`` is one value per row."""
    count: float
    r0: np.ndarray
    """Current relative positions, ``(3, K)``."""
    c0: np.ndarray
    """``|r0|²``, ``(K,)``."""
    project: np.ndarray | sparse.csr_array | None
    """``E (K, 3N)``: ``E @ V`` with ``V (3N, M)`` component-major gives ``r0·w`` per row and column
    (None when :attr:`single` replaces it)."""
    threshold: np.ndarray
    """The filter's bound per row, see :meth:`HorizonCost._candidates`."""
    single: list[tuple[int, sparse.csr_array, np.ndarray, np.ndarray]] | None
    """The single-precision filter (``below`` rows, p = 1, sparse ``E``): per chunk of rows its
    first row, its rows of ``E`` and its widened bounds (float32), its rows' vehicles; None: the
    float64 filter (:meth:`HorizonCost._candidates`)."""
    offset: np.ndarray
    """``(vehicles − row)``, ``(1 or 2, K)``: a candidate ``k·M + col`` of a ``(K, M)`` array has
    its vehicle ``v`` at column ``v·M + col`` of ``V (3, N·M)``, i.e. ``idx + offset[:, k]·M``."""


def _constraints(
    below: bool, first: np.ndarray, second: np.ndarray | None, points: np.ndarray | None,
    limit: float | np.ndarray, count: float, x0: np.ndarray, T: float, p: int, speed: float,
) -> _Constraints:
    """Precompute a family's relative positions, its projection matrix ``E`` and filter bounds
    (``speed``: the model's largest speed, for the single-precision filter's margin)."""
    n = x0.shape[0]
    K = first.size
    other = points.T if second is None else x0[second]
    r0 = np.ascontiguousarray((x0[first] - other).T)  # (3, K)
    c0 = np.einsum("ck,ck->k", r0, r0)
    dist = np.sqrt(c0)
    D = np.broadcast_to(np.asarray(limit, float), (K,))
    if below:
        # cannot violate if |r0| + (T/|r0|) Σ min(0, β) >= D + slack; always a candidate when
        # already within the slack of the limit
        threshold = np.where(dist > D + _SLACK, (D + _SLACK - dist) * dist / T, np.inf)
    else:
        # cannot violate if |r0|² + 2T max(0, Σβ) + (2 v T (j+1))² <= (D − slack)²; the speed
        # term is subtracted per call (see _candidates)
        threshold = ((D - _SLACK) ** 2 - c0) / (2.0 * T)
    vehicles = np.stack([first] if second is None else [first, second])
    offset = vehicles - np.arange(K)
    limit2 = limit * limit
    project = single = None
    if below and p == 1 and 3 * n > _DENSE_COLUMNS:
        single = _single_precision_filter(r0, threshold, dist, 2.0 * speed if second is not None else speed,
                                          vehicles, n)
    else:
        rows = np.tile(np.arange(K), 3)
        cols = (np.arange(3)[:, None] * n + first[None]).ravel()
        data = r0.ravel()
        if second is not None:
            rows = np.concatenate([rows, rows])
            cols = np.concatenate([cols, (np.arange(3)[:, None] * n + second[None]).ravel()])
            data = np.concatenate([data, -data])
        E = sparse.csr_array((data, (rows, cols)), shape=(K, 3 * n))
        project = E.toarray() if 3 * n <= _DENSE_COLUMNS else E
    return _Constraints(below, first, second, points, limit, limit2, np.ndim(limit) > 0, count, r0, c0, project,
                        threshold[:, None], single, offset)


def _single_precision_filter(
    r0: np.ndarray, threshold: np.ndarray, dist: np.ndarray, speed: float, vehicles: np.ndarray, n: int
) -> list[tuple[int, sparse.csr_array, np.ndarray, np.ndarray]]:
    """``E`` in float32, in chunks of rows, with bounds widened to cover float32's rounding, and
    each chunk's vehicles ``(1 or 2, rows)``. Its columns are vehicle-major, ``3 v + axis`` (a
    vehicle's three inputs adjacent: fewer cache lines per row); row ``k`` holds ``r0_k`` in the
    columns of its first vehicle and ``−r0_k`` in those of its second (if any).

    A row's ``β = r0·w`` sums six products of ``|r0_c| <= |r0|`` and ``|w_c| <= speed`` (the
    largest relative speed): float32 (relative rounding ``u = 2^-24`` per operation, about eight
    operations with the two inputs' rounding) is off by at most ``8 u · 6 |r0| speed``, and the
    bound itself by ``u |threshold|``. The widening, ``_SINGLE_SLACK (|r0| (6 speed + 1) +
    |threshold|)``, is about 200 times that: the float32 filter keeps every (row, member) the
    float64 one keeps (and a few more, which the exact test drops), so costs do not change."""
    widened = threshold + _SINGLE_SLACK * (dist * (6.0 * speed + 1.0) + np.abs(threshold))
    widened = np.where(np.isfinite(threshold), widened, np.inf).astype(np.float32)
    width, K = vehicles.shape
    index = np.int32 if 3 * n < 2**31 and 3 * width * K < 2**31 else np.int64
    columns = (3 * vehicles.T.astype(index))[:, :, None] + np.arange(3, dtype=index)  # (K, width, 3)
    data = np.empty((K, width, 3), dtype=np.float32)
    data[:, 0] = r0.T
    if width == 2:
        np.negative(data[:, 0], out=data[:, 1])
    nnz = 3 * width  # per row; first < second, so each row's columns ascend
    columns, data = columns.reshape(-1), data.reshape(-1)
    out = []
    for k0 in range(0, K, _CHUNK_ROWS):
        k1 = min(K, k0 + _CHUNK_ROWS)
        indptr = np.arange(0, (k1 - k0) * nnz + 1, nnz, dtype=index)
        E = sparse.csr_array((data[k0 * nnz : k1 * nnz], columns[k0 * nnz : k1 * nnz], indptr),
                             shape=(k1 - k0, 3 * n))
        out.append((k0, E, widened[k0:k1, None], vehicles[:, k0:k1]))
    return out


class HorizonCost:
    """Eq. (30) + eq. (20) penalties for one horizon, from the current state ``positions``.

    ``HorizonCost(...)(X)`` maps a population ``(pop, p·N·d)`` to ``(pop,)`` costs;
    :meth:`tracking` and :meth:`penalty` give the two parts, :meth:`trajectory` the predicted
    segment end points and velocities.

    Everything that does not depend on the population is computed here, once per horizon: the
    prefiltered constraint rows with their relative positions and projection matrices (see the
    module docstring, "Evaluation"), the tracking offsets and the ``√Q`` weights.
    """

    def __init__(
        self,
        model: VehicleModel,
        positions: np.ndarray,
        targets: np.ndarray,
        leader: int,
        *,
        horizon: float = 1.0,
        p: int = 1,
        Q: Sequence[float] = (1.0, 1.0, 1.0),
        penalty_weight: float = 1e4,
        d_safe: float = 2.0,
        d_com: float = 80.0,
        collisions: bool = True,
        obstacles: Sequence[Obstacle] = (),
        state_bounds: np.ndarray | None = None,
        pair_search: str = "tree",
        relative: bool = True,
    ) -> None:
        if pair_search not in PAIR_SEARCHES:
            raise UserError(f"pair_search must be one of {', '.join(PAIR_SEARCHES)}, got {pair_search!r}")
        x0 = np.asarray(positions, dtype=float)
        tg = np.asarray(targets, dtype=float)
        if x0.ndim != 2 or x0.shape[1] != 3 or tg.shape != x0.shape:
            raise UserError(f"positions and targets must both be (N, 3); got {x0.shape} and {tg.shape}")
        n = x0.shape[0]
        if not 0 <= leader < n:
            raise UserError(f"leader index must be in 0..{n - 1}, got {leader}")
        self.model, self.x0, self.targets, self.leader = model, x0, tg, int(leader)
        self.n, self.d, self.p, self.T = n, model.input_dim, int(p), float(horizon)
        self.dim = self.p * self.n * self.d
        self.Q = np.asarray(Q, dtype=float).reshape(3)
        self.weight = float(penalty_weight)
        self.d_safe, self.d_com = float(d_safe), float(d_com)
        # Leader–follower reference (Fig. 9): the leader's row is absolute, the others relative
        # (``relative``; else every row absolute: each vehicle tracks its own target).
        self.relative = bool(relative)
        self.follower = np.ones(n) if self.relative else np.zeros(n)
        self.follower[self.leader] = 0.0
        self.ref = tg - self.follower[:, None] * tg[self.leader]
        reach = self.model.max_speed * self.T * self.p
        self.safe_pairs = self.com_pairs = (np.empty(0, int), np.empty(0, int))
        self.pair_search = pair_search
        if collisions and n > 1:
            near, far = self.d_safe + 2.0 * reach, self.d_com - 2.0 * reach
            if pair_search == "all":
                I, J = all_pairs(n)
                d0 = np.linalg.norm(x0[I] - x0[J], axis=1)
                self.safe_pairs, self.com_pairs = (I[d0 < near], J[d0 < near]), (I[d0 > far], J[d0 > far])
            else:  # the same test on the candidates only: the same pairs, in the same order
                I, J = pairs_within(x0, near)
                keep = np.linalg.norm(x0[I] - x0[J], axis=1) < near
                self.safe_pairs = (I[keep], J[keep])
                I, J = pairs_beyond(x0, far)
                keep = np.linalg.norm(x0[I] - x0[J], axis=1) > far
                self.com_pairs = (I[keep], J[keep])
        self.obstacle_pairs = (np.empty(0, int), np.empty((0, 3)), np.empty(0))
        if obstacles:
            centres = np.array([o.center for o in obstacles], dtype=float)
            limits = np.array([o.radius for o in obstacles], dtype=float) + 0.5 * self.d_safe
            dist = np.linalg.norm(x0[:, None, :] - centres[None], axis=2)
            vi, oi = np.nonzero(dist < limits[None] + reach)
            self.obstacle_pairs = (vi, centres[oi], limits[oi])
        self.state_bounds = None if state_bounds is None else np.asarray(state_bounds, float).reshape(3, 2)
        # A vehicle farther than its reach from every face of the box cannot leave it this horizon.
        self._check_state = self.state_bounds is not None and bool(
            np.any(x0 - reach < self.state_bounds[:, 0]) or np.any(x0 + reach > self.state_bounds[:, 1])
        )
        T, v = self.T, self.model.max_speed
        self._constraints: list[_Constraints] = []
        if self.safe_pairs[0].size:
            self._constraints.append(_constraints(True, *self.safe_pairs, None, self.d_safe, 2.0, x0, T, self.p, v))
        if self.com_pairs[0].size:
            self._constraints.append(_constraints(False, *self.com_pairs, None, self.d_com, 2.0, x0, T, self.p, v))
        vi, centres, limits = self.obstacle_pairs
        if vi.size:
            self._constraints.append(_constraints(True, vi, None, centres.T, limits, 1.0, x0, T, self.p, v))
        self.has_penalties = bool(self._constraints) or self._check_state
        # Tracking (eq. (30)) with e = √Q ⊙ (T (C_i − f_i C_L) + g_i) per step, C the summed
        # velocities: the constant g_i = x0_i − f_i x0_L − ref_i and the factor T √Q are folded
        # here, so a call costs two passes before the squared sum.
        sq = np.sqrt(self.Q)
        g = x0 - self.follower[:, None] * x0[self.leader] - self.ref  # (N, 3)
        self._track_offset = (sq[:, None] * g.T)[:, :, None, None]  # (3, N, 1, 1)
        scale = T * sq
        self._track_scale = None if np.all(scale == 1.0) else scale[:, None, None, None]  # (3, 1, 1, 1)
        self._x0c = np.ascontiguousarray(x0.T)[:, :, None, None]  # (3, N, 1, 1)
        if self.state_bounds is not None:
            self._lo = self.state_bounds[:, 0, None, None, None]
            self._hi = self.state_bounds[:, 1, None, None, None]

    # ------------------------------------------------------------------ predicted motion
    def trajectory(self, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Segment end points ``(pop, p+1, N, 3)`` (index 0 is the current state) and
        velocities ``(pop, p, N, 3)`` of a population (eq. (30)'s recursion, exact)."""
        V, C = self._motion(np.asarray(X, dtype=float))
        pop = V.shape[-1]
        P = np.empty((pop, self.p + 1, self.n, 3))
        P[:, 0] = self.x0
        P[:, 1:] = (self._x0c + self.T * C).transpose(3, 2, 1, 0)
        return P, V.transpose(3, 2, 1, 0).copy()

    def _motion(self, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Velocities ``V`` and their running sums ``C`` over the steps, both ``(3, N, p, pop)``:
        the end point of step ``j`` is ``x0 + T C[:, :, j]`` (eq. (28), exact)."""
        pop = X.shape[0]
        Uc = np.ascontiguousarray(X.reshape(pop, self.p, self.n, self.d).transpose(3, 2, 1, 0))
        V = self.model.velocity_component_major(Uc)
        C = V if self.p == 1 else np.cumsum(V, axis=2)
        return V, C

    def tracking(self, X: np.ndarray) -> np.ndarray:
        """Eq. (30): ``Σ_j Σ_i e_iᵀ Q e_i`` with the leader–follower errors, ``(pop,)``."""
        return self._tracking(self._motion(np.asarray(X, dtype=float))[1])

    def penalty(self, X: np.ndarray) -> np.ndarray:
        """Eq. (20) penalties (with the guard terms, see the module docstring), ``(pop,)``."""
        return self._penalty(*self._motion(np.asarray(X, dtype=float)))

    def _tracking(self, C: np.ndarray) -> np.ndarray:
        if self.relative:
            e = C - C[:, self.leader, None]  # followers relative to the leader (eq. (16))
            e[:, self.leader] = C[:, self.leader]  # the leader absolute
        else:
            e = C.copy()
        if self._track_scale is not None:
            e *= self._track_scale
        e += self._track_offset
        e = e.reshape(-1, C.shape[-1])
        return np.einsum("km,km->m", e, e)

    def _penalty(self, V: np.ndarray, C: np.ndarray) -> np.ndarray:
        total = self._violations_sum(V, C)
        return np.zeros(V.shape[-1]) if total is None else self.weight * total

    def _violations_sum(self, V: np.ndarray, C: np.ndarray) -> np.ndarray | None:
        """Σ of the penalty terms per member (before ``penalty_weight``); None when all are 0."""
        n, p, T = self.n, self.p, self.T
        pop = V.shape[-1]
        M = p * pop
        total = None
        starts = speed2 = V32 = None
        for con in self._constraints:
            if not con.below and speed2 is None:
                speed2 = float(np.einsum("k...,k...->...", V, V).max())
            if con.single is not None:
                if V32 is None:
                    V32 = V.reshape(3, n, pop).transpose(1, 0, 2).astype(np.float32).reshape(3 * n, pop)  # vehicle-major
                part = self._single_violations(con, V.reshape(3, n * pop), V32, pop)
                if part is not None:
                    total = part if total is None else total + part
                continue
            idx = self._candidates(con, V, pop, speed2)
            if not idx.size:
                continue
            if p > 1 and starts is None:  # segment start points x0 + T C_{j−1}, laid out like V
                starts = np.empty_like(V)
                starts[:, :, 0] = self._x0c[:, :, 0]
                np.multiply(C[:, :, :-1], T, out=starts[:, :, 1:])
                starts[:, :, 1:] += self._x0c
                starts = starts.reshape(3, n * M)
            part = self._violations(con, idx, V.reshape(3, n * M), starts, pop)
            if part is not None:
                total = part if total is None else total + part
        if self._check_state:
            ends = C * T
            ends += self._x0c
            excess = np.maximum(self._lo - ends, ends - self._hi)  # > 0 outside on that axis
            np.maximum(excess, 0.0, out=excess)
            part = T * excess.reshape(-1, pop).sum(axis=0)
            total = part if total is None else total + part
        return total

    def _candidates(self, con: _Constraints, V: np.ndarray, pop: int, speed2: float | None) -> np.ndarray:
        """Flat indices into ``(K, p, pop)`` of the (row, segment, member) that may violate.

        ``β = r0·w = E V`` (one product); below: ``Σ_{l<=j} min(0, β_l) < threshold``, above:
        ``max_{l<=j} Σ_{l'<=l} β_l' > threshold − (2 v T (j+1))² / 2T`` (module docstring).
        """
        p, K = self.p, con.first.size
        beta = con.project @ V.reshape(3 * self.n, p * pop)  # (K, p·pop)
        if con.below:
            if p > 1:
                np.minimum(beta, 0.0, out=beta)
                beta = np.cumsum(beta.reshape(K, p, pop), axis=1)
                return (beta < con.threshold[:, :, None]).ravel().nonzero()[0]
            return (beta < con.threshold).ravel().nonzero()[0]
        reach = 2.0 * math.sqrt(speed2) * self.T * np.arange(1, p + 1)
        threshold = con.threshold - reach * reach / (2.0 * self.T)  # (K, p)
        threshold[threshold < 0.0] = -np.inf  # the bound exceeds D² whatever β
        if p > 1:
            beta = np.maximum.accumulate(np.cumsum(beta.reshape(K, p, pop), axis=1), axis=1)
            return (beta > threshold[:, :, None]).ravel().nonzero()[0]
        return (beta > threshold).ravel().nonzero()[0]

    def _single_violations(self, con: _Constraints, V: np.ndarray, V32: np.ndarray, pop: int) -> np.ndarray | None:
        """:meth:`_candidates` then :meth:`_violations` for p = 1 and a ``below`` family, chunk
        by chunk of rows with the float32 ``E`` (:func:`_single_precision_filter`), so that a
        chunk's products, candidates and vehicles stay in the cache. ``V`` is ``(3, N·pop)``,
        ``V32`` ``(3N, pop)`` vehicle-major (row ``3 v + axis``). The exact test and the integrals are :meth:`_violations`' own
        float64 operations, on the same candidates in the same order: the same values."""
        T = self.T
        kept: list[tuple[np.ndarray, ...]] = []
        for k0, E, bound, vehicles in con.single:
            flat = np.flatnonzero(E @ V32 < bound)
            if not flat.size:
                continue
            k = flat // pop  # the chunk's row of each candidate ...
            member = flat - k * pop  # ... and its member
            H = flat.size
            cols = vehicles.take(k, axis=1)
            cols *= pop
            cols += member  # columns of the candidates' vehicles in V, (1 or 2, H)
            wr = np.empty((2, 3, H))
            q = np.empty((4, H))  # rows a, b, c and the squared least distance
            k += k0
            if con.second is None:
                V.take(cols[0], axis=1, out=wr[0], mode="clip")
            else:
                v = V.take(cols, axis=1, mode="clip")
                np.subtract(v[:, 0], v[:, 1], out=wr[0])
            con.r0.take(k, axis=1, out=wr[1], mode="clip")
            con.c0.take(k, out=q[2], mode="clip")
            np.einsum("xch,ch->xh", wr, wr[0], out=q[:2])  # a = w·w, b = r·w
            a, b, c, d2 = q
            limit2 = con.limit2[k] if con.per_row else con.limit2
            _least_distance2(a, b, c, T, out=d2)
            hit = (d2 < limit2).nonzero()[0]
            if hit.size:
                kept.append((q[:, hit], member[hit], k[hit]))
        if not kept:
            return None
        q = np.concatenate([h[0] for h in kept], axis=1)
        member = np.concatenate([h[1] for h in kept])
        limit = con.limit[np.concatenate([h[2] for h in kept])] if con.per_row else con.limit
        a, b, c, d2 = q
        value = _guarded_violation(a, b, c, d2, T, limit, False)
        return con.count * np.bincount(member, weights=value, minlength=pop)

    def _violations(
        self, con: _Constraints, idx: np.ndarray, V: np.ndarray, starts: np.ndarray | None, pop: int
    ) -> np.ndarray | None:
        """Per member, ``count`` × Σ over the violated candidate segments of (exact integral +
        T · worst depth), None if none is violated. ``V`` and ``starts`` are ``(3, N·M)`` with
        ``M = p·pop`` (``starts`` None for p = 1); ``idx`` from :meth:`_candidates`.

        The candidates' ``w``, ``r`` are gathered once (one ``take``), their exact extreme
        distance tested, and only the violated ones go on to the closed-form integral."""
        T, H = self.T, idx.size
        M = V.shape[1] // self.n
        k = idx // M
        cols = (con.offset * M).take(k, axis=1)
        cols += idx  # columns of the candidates' vehicles in V, (1 or 2, H)
        wr = np.empty((2, 3, H))  # w and r of each candidate segment
        q = np.empty((4, H))  # rows a, b, c and the squared extreme distance
        # (the indices are valid: mode="clip" only spares take's buffered bounds check)
        if con.second is None:
            V.take(cols[0], axis=1, out=wr[0], mode="clip")
        else:
            v = V.take(cols, axis=1, mode="clip")
            np.subtract(v[:, 0], v[:, 1], out=wr[0])
        if starts is None:  # p = 1: every segment starts from the current state
            con.r0.take(k, axis=1, out=wr[1], mode="clip")
            con.c0.take(k, out=q[2], mode="clip")
        else:
            x = starts.take(cols, axis=1, mode="clip")
            other = x[:, 1] if con.second is not None else con.points.take(k, axis=1)
            np.subtract(x[:, 0], other, out=wr[1])
            np.einsum("ch,ch->h", wr[1], wr[1], out=q[2])
        np.einsum("xch,ch->xh", wr, wr[0], out=q[:2])  # a = w·w, b = r·w
        a, b, c, d2 = q
        limit, limit2 = con.limit, con.limit2
        if con.per_row:
            limit, limit2 = limit[k], limit2[k]
        if con.below:  # the minimum, at the clipped closest-approach time
            _least_distance2(a, b, c, T, out=d2)
            hit = (d2 < limit2).nonzero()[0]
        else:  # the maximum, at an endpoint (the distance is convex in t)
            np.multiply(a, T, out=d2)
            d2 += b + b
            d2 *= T
            d2 += c
            np.maximum(d2, c, out=d2)  # max(c, c + T (2b + aT))
            hit = (d2 > limit2).nonzero()[0]
        if hit.size == 0:
            return None
        if hit.size < H:
            a, b, c, d2 = q[:, hit]
            idx = idx[hit]
            if con.per_row:
                limit = limit[hit]
        value = _guarded_violation(a, b, c, d2, T, limit, not con.below)
        return con.count * np.bincount(idx % pop, weights=value, minlength=pop)

    def __call__(self, X: np.ndarray) -> np.ndarray:
        """Eq. (20): tracking cost plus penalties, ``(pop,)``."""
        X = np.asarray(X, dtype=float)
        if X.ndim != 2 or X.shape[1] != self.dim:
            raise ValueError(f"population must have shape (pop, {self.dim}), got {X.shape}")
        V, C = self._motion(X)
        cost = self._tracking(C)
        if self.has_penalties:
            total = self._violations_sum(V, C)
            if total is not None:
                total *= self.weight
                cost += total
        return cost
