"""Hard separation checks over straight segments: the one test every plan and every flown path passes.

Between two applied steps every vehicle flies a straight segment at constant velocity (eq. (28)
with the input held, eq. (29)), so on a segment the distance of two vehicles, or of a vehicle
and a point, is ``|r0 + w t|``, the square root of a quadratic in ``t``: its minimum over the
segment is at the clipped closest-approach time ``t* = clip(−r0·w / |w|², 0, T)``, exactly (as
:func:`gcs.rhc.cost.segment_distance_extremes`). Nothing passes through anything unseen.

The limits (those of :class:`gcs.rhc.cost.HorizonCost`, but hard):

* every pair: ``|x_i(t) − x_j(t)| >= d_safe`` (eq. (18)); ``d_safe = 0`` switches it off;
* every obstacle (:class:`gcs.rhc.Obstacle`): ``|x_i(t) − centre| >= radius + d_safe/2`` (the
  vehicle is a ball of diameter ``d_safe``).

* :func:`check_plan`: the verdict on a plan's applied steps from the current positions (what
  the controller tests before it returns a plan, and what a ground station may re-test).
* :func:`check_trajectory`, :func:`find_breaches`: the same on a flown path, every breach with
  its vehicles, its time interval and its least distance.
* :func:`yield_scales`: per-vehicle speed factors that make an unsafe plan safe by slowing
  (at worst stopping) the vehicles involved, the controller's first fallback.

A verdict has two answers. ``ok``: every limit holds all along. ``no_worse``: every distance
that starts at or above its limit (plus ``margin``) stays so, and every distance that already
starts below it does not get smaller (holding still is always ``no_worse``; from a safe start
``no_worse`` implies ``ok``). The controller accepts a plan only when it is ``no_worse`` with
a small margin, so rounding in a recomputation of the flown path cannot turn an accepted plan
into a breach.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache
from typing import TYPE_CHECKING, Sequence

import numpy as np

if TYPE_CHECKING:  # (gcs.rhc imports this module: no import cycle at run time)
    from gcs.rhc.cost import Obstacle

__all__ = [
    "ACCEPT_MARGIN",
    "Breach",
    "SafetyVerdict",
    "check_plan",
    "check_trajectory",
    "find_breaches",
    "yield_scales",
]

ACCEPT_MARGIN = 1e-9
"""Metres a planned distance must clear its limit by for the controller to accept it (far
above the rounding of a recomputation, about 1e-14 m here; far below anything physical)."""

YIELD_LEVELS = (1.0, 0.75, 0.5, 0.25, 0.0)
"""Speed factors :func:`yield_scales` steps a vehicle through, full speed first, stopped last."""


@dataclass(frozen=True)
class SafetyVerdict:
    """The exact least distances of a motion against the limits (indices 0-based)."""

    ok: bool
    """Every pair stays at least ``d_safe`` apart and every vehicle out of every keep-out."""
    no_worse: bool
    """Every distance starting at or above its limit (+ margin) stays so, and none that starts
    below gets smaller. True for holding still; implies ``ok`` from a safe start."""
    start_ok: bool
    """The start positions themselves satisfy every limit (holding still is ``ok``)."""
    least_distance: float
    """Least distance between two vehicles along the segments (inf for fewer than two)."""
    pair: tuple[int, int] | None
    """The two vehicles of ``least_distance``."""
    step: int | None
    """The segment in which ``least_distance`` occurs."""
    time: float | None
    """When ``least_distance`` occurs, seconds from the start of the checked motion."""
    d_safe: float
    obstacle_clearance: float
    """Least ``|x − centre| − (radius + d_safe/2)`` along the segments (inf without obstacles;
    negative inside a keep-out)."""
    obstacle: tuple[int, int] | None
    """``(vehicle, obstacle index)`` of ``obstacle_clearance``."""
    obstacle_time: float | None

    def describe(self) -> str:
        """One line: the least distance against ``d_safe`` and the obstacle clearance."""
        if self.pair is None:
            text = "fewer than two vehicles"
        else:
            i, j = self.pair
            text = (f"least separation {self.least_distance:.4g} m (vehicles {i + 1} and {j + 1}, "
                    f"t = {self.time:.4g} s) vs D_safe {self.d_safe:g} m")
        if self.obstacle is not None:
            v, k = self.obstacle
            text += (f"; obstacle {k + 1} clearance {self.obstacle_clearance:.4g} m "
                     f"(vehicle {v + 1}, t = {self.obstacle_time:.4g} s)")
        return text + ("" if self.ok else ": UNSAFE")


@dataclass(frozen=True)
class Breach:
    """One breach of a limit on a flown path: an interval where a distance was below it."""

    kind: str
    """``"pair"`` (two vehicles closer than d_safe) or ``"obstacle"`` (inside a keep-out)."""
    first: int
    """The vehicle (0-based)."""
    second: int
    """The other vehicle (pair) or the obstacle's index (obstacle), 0-based."""
    start: float
    """Seconds from the start of the path when the distance fell below the limit."""
    end: float
    """... and when it was back above it (or the path ended)."""
    time: float
    """When the distance was least (s)."""
    distance: float
    """The least distance (m): between the vehicles, or from the vehicle to the obstacle's centre."""
    limit: float
    """``d_safe``, or the obstacle's ``radius + d_safe/2`` (m)."""

    def describe(self) -> str:
        """One line, 1-based ids, e.g. ``vehicles 3 and 17: 0.476 m < D_safe 0.5 m at t = 12.3 s``."""
        if self.kind == "pair":
            what = f"vehicles {self.first + 1} and {self.second + 1}: {self.distance:.4g} m < D_safe {self.limit:g} m"
        else:
            what = (f"vehicle {self.first + 1} inside obstacle {self.second + 1}'s keep-out: "
                    f"{self.distance:.4g} m from its centre < {self.limit:g} m")
        return f"{what} at t = {self.time:.4g} s (below from {self.start:.4g} s to {self.end:.4g} s)"

    def as_dict(self) -> dict[str, object]:
        """JSON-ready, 1-based ids."""
        out: dict[str, object] = {"kind": self.kind}
        if self.kind == "pair":
            out["vehicles"] = [self.first + 1, self.second + 1]
        else:
            out["vehicle"], out["obstacle"] = self.first + 1, self.second + 1
        out.update(time_s=self.time, distance_m=self.distance, limit_m=self.limit,
                   start_s=self.start, end_s=self.end)
        return out


# ----------------------------------------------------------------------------- geometry
@lru_cache(maxsize=16)
def _pairs(n: int) -> tuple[np.ndarray, np.ndarray]:
    I, J = np.triu_indices(n, 1)
    I.flags.writeable = J.flags.writeable = False
    return I, J


def _closest(r0: np.ndarray, w: np.ndarray, T: float) -> tuple[np.ndarray, ...]:
    """``a = |w|², b = r0·w, c = |r0|²``, the closest-approach time ``t*`` in [0, T] and the
    least distance ``√(c + t*(2b + a t*))`` of ``|r0 + w t|`` (arrays ``(..., 3)``). With
    ``t* = 0`` (not closing) the least distance is exactly ``√c``, the start distance."""
    a = np.einsum("...k,...k->...", w, w)
    b = np.einsum("...k,...k->...", r0, w)
    c = np.einsum("...k,...k->...", r0, r0)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.where(a > 0, np.clip(-b / np.where(a > 0, a, 1.0), 0.0, T), 0.0)
    d = np.sqrt(np.maximum(c + t * (2.0 * b + a * t), 0.0))
    return a, b, c, t, d


def _as_steps(positions: np.ndarray, velocities: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    x0 = np.asarray(positions, dtype=float)
    V = np.asarray(velocities, dtype=float)
    if V.ndim == 2:
        V = V[None]
    if x0.ndim != 2 or x0.shape[1] != 3 or V.ndim != 3 or V.shape[1:] != x0.shape:
        raise ValueError(f"positions must be (N, 3) and velocities (m, N, 3); got {x0.shape} and {V.shape}")
    return x0, V


def _starts(x0: np.ndarray, V: np.ndarray, T: float) -> np.ndarray:
    """Segment start points ``(m, N, 3)``, added step by step as the vehicles fly them."""
    S = np.empty_like(V)
    x = x0
    for j in range(V.shape[0]):
        S[j] = x
        x = x + T * V[j]
    return S


def _limits(obstacles: Sequence[Obstacle], d_safe: float) -> tuple[np.ndarray, np.ndarray]:
    centres = np.array([o.center for o in obstacles], dtype=float).reshape(-1, 3)
    limits = np.array([o.radius for o in obstacles], dtype=float) + 0.5 * float(d_safe)
    return centres, limits


@dataclass
class _Motion:
    """Per segment minima of one motion: pairs ``(m, P)``, vehicle-obstacle ``(m, N, K)``."""

    T: float
    d_safe: float
    I: np.ndarray
    J: np.ndarray
    pair_min: np.ndarray
    pair_t: np.ndarray
    pair_floor: np.ndarray
    """Per pair ``(P,)``: the least distance allowed for ``no_worse``."""
    obst_min: np.ndarray
    obst_t: np.ndarray
    obst_floor: np.ndarray
    """``(N, K)``."""
    limits: np.ndarray
    start_ok: bool

    @classmethod
    def of(cls, starts: np.ndarray, V: np.ndarray, T: float, d_safe: float,
           obstacles: Sequence[Obstacle], margin: float,
           pairs: tuple[np.ndarray, np.ndarray] | None = None) -> "_Motion":
        m, n = V.shape[:2]
        I, J = _pairs(n) if pairs is None else pairs
        if I.size:
            _, _, c, t, d = _closest(starts[:, I] - starts[:, J], V[:, I] - V[:, J], T)
            d0 = np.sqrt(np.maximum(c[0], 0.0))  # bit for bit the least distance of a pair not closing
            floor = np.minimum(d_safe + margin, d0) if d_safe > 0 else np.zeros_like(d0)
            start_ok = bool(d0.min() >= d_safe)
        else:
            t = d = np.zeros((m, 0))
            floor = np.zeros(0)
            start_ok = True
        centres, limits = _limits(obstacles, d_safe)
        if centres.shape[0]:
            _, _, c, ot, od = _closest(starts[:, :, None, :] - centres, np.broadcast_to(V[:, :, None, :], (m, n, centres.shape[0], 3)), T)
            od0 = np.sqrt(np.maximum(c[0], 0.0))
            ofloor = np.where(limits > 0, np.minimum(limits + margin, od0), 0.0)
            start_ok = start_ok and bool(np.all(od0 >= limits))
        else:
            ot = od = np.zeros((m, n, 0))
            ofloor = np.zeros((n, 0))
        return cls(float(T), float(d_safe), I, J, d, t, floor, od, ot, ofloor, limits, start_ok)

    def pair_bad(self) -> np.ndarray:
        """``(m, P)``: the segments where a pair breaks its ``no_worse`` floor."""
        return self.pair_min < self.pair_floor

    def obstacle_bad(self) -> np.ndarray:
        """``(m, N, K)``: likewise for vehicle-obstacle distances."""
        return self.obst_min < self.obst_floor

    def verdict(self) -> SafetyVerdict:
        no_worse = not (self.pair_bad().any() or self.obstacle_bad().any())
        least, pair, step, when = math.inf, None, None, None
        if self.pair_min.size:
            s, k = np.unravel_index(int(np.argmin(self.pair_min)), self.pair_min.shape)
            least = float(self.pair_min[s, k])
            pair, step, when = (int(self.I[k]), int(self.J[k])), int(s), float(s * self.T + self.pair_t[s, k])
        ok = least >= self.d_safe
        clearance, obstacle, o_when = math.inf, None, None
        if self.obst_min.size:
            gap = self.obst_min - self.limits
            s, v, k = np.unravel_index(int(np.argmin(gap)), gap.shape)
            clearance, obstacle = float(gap[s, v, k]), (int(v), int(k))
            o_when = float(s * self.T + self.obst_t[s, v, k])
            ok = ok and clearance >= 0.0
        return SafetyVerdict(ok=bool(ok), no_worse=bool(no_worse), start_ok=self.start_ok,
                             least_distance=least, pair=pair, step=step, time=when, d_safe=self.d_safe,
                             obstacle_clearance=clearance, obstacle=obstacle, obstacle_time=o_when)


def _check_inputs(T: float, d_safe: float) -> tuple[float, float]:
    T, d_safe = float(T), float(d_safe)
    if not (math.isfinite(T) and T > 0):
        raise ValueError(f"T must be a positive number of seconds, got {T}")
    if not (math.isfinite(d_safe) and d_safe >= 0):
        raise ValueError(f"d_safe must be a non-negative number of metres, got {d_safe}")
    return T, d_safe


# ----------------------------------------------------------------------------- the checks
def check_plan(
    positions: np.ndarray,
    velocities: np.ndarray,
    T: float,
    d_safe: float,
    obstacles: Sequence[Obstacle] = (),
    *,
    margin: float = 0.0,
    pairs: tuple[np.ndarray, np.ndarray] | None = None,
) -> SafetyVerdict:
    """The verdict on flying ``velocities`` ``(m, N, 3)`` (world velocities of the applied steps,
    each held ``T`` seconds; ``(N, 3)`` for one step) from ``positions`` ``(N, 3)``, exact over
    the straight segments. ``margin`` (m) tightens ``no_worse`` only (see the module docstring).
    ``pairs`` ``(I, J)``, ``I < J`` in lexicographic order: check those only (default every
    pair); :func:`gcs.rhc.pairs.check_pairs` gives pairs with which the verdict is that of every pair."""
    T, d_safe = _check_inputs(T, d_safe)
    x0, V = _as_steps(positions, velocities)
    return _Motion.of(_starts(x0, V, T), V, T, d_safe, obstacles, float(margin), pairs).verdict()


def _path_motion(trajectory: np.ndarray, T: float) -> tuple[np.ndarray, np.ndarray]:
    traj = np.asarray(trajectory, dtype=float)
    if traj.ndim != 3 or traj.shape[2] != 3 or traj.shape[0] < 1:
        raise ValueError(f"trajectory must be (H + 1, N, 3), got {traj.shape}")
    if traj.shape[0] == 1:  # no step flown: the start, held
        return traj, np.zeros_like(traj)
    return traj[:-1], np.diff(traj, axis=0) / T


def check_trajectory(trajectory: np.ndarray, T: float, d_safe: float, obstacles: Sequence[Obstacle] = ()) -> SafetyVerdict:
    """The verdict on a flown path ``(H + 1, N, 3)`` (positions every ``T`` seconds, straight in
    between), recomputed from the positions alone."""
    T, d_safe = _check_inputs(T, d_safe)
    starts, V = _path_motion(trajectory, T)
    return _Motion.of(starts, V, T, d_safe, obstacles, 0.0).verdict()


def _interval(a: float, b: float, c: float, limit: float, T: float) -> tuple[float, float]:
    """Where ``a t² + 2bt + c < limit²`` on [0, T] (it is somewhere: the minimum is below)."""
    if a <= 0.0:
        return 0.0, T
    root = math.sqrt(max(b * b - a * (c - limit * limit), 0.0))
    return min(max((-b - root) / a, 0.0), T), min(max((-b + root) / a, 0.0), T)


def find_breaches(trajectory: np.ndarray, T: float, d_safe: float, obstacles: Sequence[Obstacle] = ()) -> list[Breach]:
    """Every breach of the limits along a flown path ``(H + 1, N, 3)``, in time order.

    A breach is one interval where a pair was closer than ``d_safe`` (or a vehicle inside an
    obstacle's keep-out): consecutive segments below the limit across their common end point
    make one breach, reported with its least distance and when it occurred."""
    T, d_safe = _check_inputs(T, d_safe)
    starts, V = _path_motion(trajectory, T)
    n = V.shape[1]
    centres, limits = _limits(obstacles, d_safe)
    events: list[tuple[str, int, int, int, float, float, float, float, float]] = []
    I, J = _pairs(n)
    for s in range(V.shape[0]):
        if d_safe > 0 and n > 1:
            a, b, c, t, d = _closest(starts[s, I] - starts[s, J], V[s, I] - V[s, J], T)
            for k in np.nonzero(d < d_safe)[0]:
                lo, hi = _interval(float(a[k]), float(b[k]), float(c[k]), d_safe, T)
                events.append(("pair", int(I[k]), int(J[k]), s, lo, hi, float(t[k]), float(d[k]), d_safe))
        if centres.shape[0]:
            w = np.broadcast_to(V[s, :, None, :], (n, centres.shape[0], 3))
            a, b, c, t, d = _closest(starts[s, :, None, :] - centres, w, T)
            for v, k in zip(*np.nonzero(d < limits)):
                lo, hi = _interval(float(a[v, k]), float(b[v, k]), float(c[v, k]), float(limits[k]), T)
                events.append(("obstacle", int(v), int(k), s, lo, hi, float(t[v, k]), float(d[v, k]), float(limits[k])))
    open_: dict[tuple[str, int, int], list] = {}
    out: list[Breach] = []

    def close(key: tuple[str, int, int], cur: list) -> None:
        kind, i, j = key
        out.append(Breach(kind, i, j, start=cur[0], end=cur[3], time=cur[4], distance=cur[5], limit=cur[6]))

    for kind, i, j, s, lo, hi, t, d, limit in events:  # in step order
        key = (kind, i, j)
        cur = open_.get(key)
        if cur is not None and cur[1] == s - 1 and cur[2] and lo == 0.0:  # goes on across the step boundary
            cur[1], cur[2], cur[3] = s, hi == T, s * T + hi
            if d < cur[5]:
                cur[4], cur[5] = s * T + t, d
            continue
        if cur is not None:
            close(key, cur)
        # [start time, last step, reached its end, end time, time of the least, least, limit]
        open_[key] = [s * T + lo, s, hi == T, s * T + hi, s * T + t, d, limit]
    for key, cur in open_.items():
        close(key, cur)
    out.sort(key=lambda br: (br.start, br.kind, br.first, br.second))
    return out


def yield_scales(
    positions: np.ndarray,
    velocities: np.ndarray,
    T: float,
    d_safe: float,
    obstacles: Sequence[Obstacle] = (),
    *,
    margin: float = ACCEPT_MARGIN,
    levels: Sequence[float] = YIELD_LEVELS,
    priority: Sequence[int] | None = None,
    pairs: tuple[np.ndarray, np.ndarray] | None = None,
) -> np.ndarray:
    """Per-vehicle speed factors ``(N,)`` (from ``levels``) under which the plan is ``no_worse``.

    Every vehicle starts at full speed. While some pair breaks its floor, the vehicle of the
    pair later in ``priority`` (a sequence of all vehicle indices, first = right of way;
    default 0, 1, ...) goes one level down, or the other one if it is already at the last
    level; a vehicle breaking a keep-out goes down itself. All of a vehicle's steps are scaled.
    Giving way one at a time breaks the symmetry of two vehicles converging on one point. The
    last level should be 0 (stopped); when everything involved is stopped and it still fails
    (only with a limit already broken at the start), the factors reached are returned: check
    the result. ``pairs``: as for :func:`check_plan` (those of the unscaled plan serve)."""
    T, d_safe = _check_inputs(T, d_safe)
    x0, V = _as_steps(positions, velocities)
    n = x0.shape[0]
    lv = np.asarray(levels, dtype=float)
    top = len(lv) - 1
    rank = np.empty(n, dtype=int)
    rank[np.asarray(priority if priority is not None else range(n), dtype=int)] = np.arange(n)
    level = np.zeros(n, dtype=int)
    for _ in range(n * len(lv) + 1):
        scales = lv[level]
        Vs = V * scales[None, :, None]
        motion = _Motion.of(_starts(x0, Vs, T), Vs, T, d_safe, obstacles, float(margin), pairs)
        bad = motion.pair_bad().any(axis=0)
        i, j = motion.I[bad], motion.J[bad]
        later = np.where(rank[i] > rank[j], i, j)  # gives way ...
        other = np.where(later == i, j, i)
        down = np.where(level[later] < top, later, other)  # ... unless it already stopped
        slow = np.zeros(n, dtype=bool)
        slow[down] = True
        slow |= motion.obstacle_bad().any(axis=(0, 2))
        slow &= level < top
        if not slow.any():
            return scales
        level[slow] += 1
    return lv[level]
