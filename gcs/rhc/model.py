"""Vehicle models of the receding-horizon controller: control input -> world velocity.

The paper keeps only the position of each UAV (eq. (14)): ``x_i' = f(x_i, u_i)``, and the input
``u_i`` is held constant over a sampling period ``T`` (eq. (29)). Every model here makes ``f``
depend on ``u`` alone, so eq. (28) integrates exactly into a straight segment::

    x_i(k+1) = x_i(k) + T * velocity(u_i(k))

A model is a small object with ``input_dim``, ``bounds()`` (the decision box of one vehicle,
``(input_dim, 2)``), ``max_speed`` (an upper bound on ``|velocity(u)|`` inside the box, used to
prefilter vehicle pairs), ``velocity(U)`` (vectorised over any leading axes),
``velocity_component_major(Uc)`` (the same with the component axis first, the cost's layout)
and ``straight_to(offset, dt)`` (the input that flies straight at a target, used to warm-start).

* :class:`AttitudeModel`: the paper's ``u = [phi, theta, psi, v_B]`` (eq. (29) order).
* :class:`VelocityModel`: ``u = (vx, vy, vz)`` with ``|v| <= v_max``, what a real autopilot takes
  best (MAVLink ``SET_POSITION_TARGET_LOCAL_NED`` velocity set-points).
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from gcs.errors import UserError

MODEL_NAMES = ("attitude", "velocity")

Interval = tuple[float, float]


@dataclass(frozen=True)
class InputBounds:
    """Bounds of one vehicle's inputs (Table 11), angles in rad, speed in m/s.

    The defaults are the paper's Table 11: ``v_B`` in [-15, 15] m/s, roll and pitch in
    [-45°, 45°], yaw in [-90°, 90°]. The velocity model uses only ``speed`` (its limit is
    ``max(|speed|)``).
    """

    roll: Interval = (-math.pi / 4, math.pi / 4)
    pitch: Interval = (-math.pi / 4, math.pi / 4)
    yaw: Interval = (-math.pi / 2, math.pi / 2)
    speed: Interval = (-15.0, 15.0)

    def __post_init__(self) -> None:
        for name in ("roll", "pitch", "yaw", "speed"):
            lo, hi = getattr(self, name)
            if not (math.isfinite(lo) and math.isfinite(hi)) or not lo < hi:
                raise UserError(f"input_bounds.{name} must be a finite (min, max) with min < max, got {(lo, hi)}")

    def as_array(self) -> np.ndarray:
        """``(4, 2)`` rows [roll, pitch, yaw, v_B] in the order of u_i in eq. (29)."""
        return np.array([self.roll, self.pitch, self.yaw, self.speed], dtype=float)

    @classmethod
    def coerce(cls, value: "InputBounds | Sequence[Interval] | None") -> "InputBounds":
        """Accept an :class:`InputBounds`, a 4-sequence ``(roll, pitch, yaw, speed)`` of pairs, or None."""
        if value is None:
            return cls()
        if isinstance(value, cls):
            return value
        pairs = list(value)
        if len(pairs) != 4:
            raise UserError(f"input_bounds must be 4 (min, max) pairs: roll, pitch, yaw, speed; got {len(pairs)}")
        return cls(*(tuple(map(float, p)) for p in pairs))


class VehicleModel(ABC):
    """Input -> constant world velocity over one sampling period (eqs. (14), (28))."""

    input_dim: int
    name: str

    @abstractmethod
    def bounds(self) -> np.ndarray:
        """Decision box of one vehicle, ``(input_dim, 2)``."""

    @property
    @abstractmethod
    def max_speed(self) -> float:
        """Upper bound on ``|velocity(u)|`` over the box."""

    @abstractmethod
    def velocity(self, U: np.ndarray) -> np.ndarray:
        """World velocity ``(..., 3)`` of inputs ``(..., input_dim)``."""

    @abstractmethod
    def straight_to(self, offset: np.ndarray, dt: float) -> np.ndarray:
        """Inputs ``(N, input_dim)`` inside the box whose displacement ``dt * velocity`` is the
        closest the model allows to ``offset`` ``(N, 3)`` (exactly ``offset`` when reachable)."""

    def velocity_component_major(self, Uc: np.ndarray) -> np.ndarray:
        """:meth:`velocity` with the component axis first: inputs ``(input_dim, ...)`` ->
        velocities ``(3, ...)``, C-contiguous. The cost's hot path keeps the population on the
        last axis, so every input and velocity component is one contiguous block."""
        return np.ascontiguousarray(np.moveaxis(self.velocity(np.moveaxis(Uc, 0, -1)), -1, 0))

    def step(self, positions: np.ndarray, U: np.ndarray, dt: float) -> np.ndarray:
        """Eq. (28), exact for a constant input: ``x + dt * velocity(u)``."""
        return positions + dt * self.velocity(U)


class AttitudeModel(VehicleModel):
    """The paper's input ``u = [phi, theta, psi, v_B]`` (roll, pitch, yaw, speed; eq. (29)).

    The paper does not say along which body axis ``v_B`` acts. We take the thrust axis, body
    ``z``: eqs. (6)-(7) put the only body force along body ``z``, and the translational dynamics
    (8) accelerate the vehicle along ``R(phi, theta, psi) e_z``. So the world velocity is ``v_B``
    times the third column of the rotation matrix of eq. (5), exactly the bracket of eq. (7)::

        v = v_B [cφ sθ cψ + sφ sψ,  cφ sθ sψ − sφ cψ,  cθ cφ]

    Implications with the Table 11 bounds (|φ|, |θ| <= 45°, |ψ| <= 90°):

    * the direction's vertical component is ``cθ cφ >= cos45° cos45° = 1/2``: the velocity is
      never more than ``arccos(cos φ_max cos θ_max) = 60°`` from the vertical; purely horizontal
      flight is impossible, so a horizontal correction takes a climb and a descent;
    * ``v_B`` is signed, so the reachable set is a *double* cone (up and down) of half-angle
      60° about the z axis, intersected with the ball ``|v| <= max|v_B|``; every direction in it
      is reached (ψ spans 180°, the sign of φ, θ gives the other half-plane).
    """

    input_dim = 4
    name = "attitude"

    def __init__(self, input_bounds: InputBounds | Sequence[Interval] | None = None) -> None:
        b = InputBounds.coerce(input_bounds)
        for name in ("roll", "pitch"):
            lo, hi = getattr(b, name)
            if lo <= -math.pi / 2 or hi >= math.pi / 2:
                raise UserError(f"input_bounds.{name} must lie inside (-90°, 90°) for the attitude model, got {(lo, hi)}")
        self.input_bounds = b
        self._bounds = np.array([b.roll, b.pitch, b.yaw, b.speed], dtype=float)
        self._bounds.flags.writeable = False
        # Largest symmetric roll/pitch limits inside the box; the analytic inverse uses them.
        self._roll_max = min(-b.roll[0], b.roll[1])
        self._pitch_max = min(-b.pitch[0], b.pitch[1])

    def bounds(self) -> np.ndarray:
        return self._bounds

    @property
    def max_speed(self) -> float:
        return float(max(abs(self._bounds[3, 0]), abs(self._bounds[3, 1])))

    @property
    def max_tilt(self) -> float:
        """Largest angle from the vertical (rad) of a velocity in the box: arccos(cφ_max cθ_max)."""
        return math.acos(math.cos(max(0.0, self._roll_max)) * math.cos(max(0.0, self._pitch_max)))

    def velocity(self, U: np.ndarray) -> np.ndarray:
        """``v_B R(φ, θ, ψ) e_z`` (eqs. (5), (7)) for inputs ``(..., 4)``."""
        U = np.asarray(U, dtype=float)
        return np.moveaxis(self.velocity_component_major(np.moveaxis(U, -1, 0)), 0, -1)

    def velocity_component_major(self, Uc: np.ndarray) -> np.ndarray:
        """Eq. (7)'s bracket times ``v_B``, inputs ``(4, ...)`` [φ, θ, ψ, v_B] -> ``(3, ...)``.

        Few numpy passes (this is the cost's hot path): cos and sin of the three angles come
        from one tangent of the half angle, ``t = tan(u/2)``: ``cos u = 2/(1 + t²) − 1`` and
        ``sin u = t · 2/(1 + t²)`` (valid for every angle; numpy's float64 tan is
        SIMD-vectorised, its cos and sin several times slower). Then with ``A = v_B cφ sθ`` and
        ``B = v_B sφ``: ``(vz, A) = v_B cφ (cθ, sθ)``, ``vx = A cψ + B sψ``, ``vy = A sψ − B cψ``.
        """
        Uc = np.asarray(Uc, dtype=float)
        shape = Uc.shape[1:]
        t = np.multiply(Uc[:3], 0.5)
        np.tan(t, out=t)
        k = np.multiply(t, t)
        k += 1.0
        np.divide(2.0, k, out=k)  # 2 / (1 + t²)
        trig = np.empty((2, 3) + shape)  # trig[0] cosines, trig[1] sines of φ, θ, ψ
        np.subtract(k, 1.0, out=trig[0])
        np.multiply(t, k, out=trig[1])
        vb_phi = Uc[3] * trig[:, 0]  # (v_B cφ, B = v_B sφ)
        out = np.empty((4,) + shape)  # rows vx, vy, vz, and A as scratch
        np.multiply(vb_phi[0], trig[:, 1], out=out[2:])  # (vz, A) = v_B cφ (cθ, sθ)
        np.multiply(out[3], trig[:, 2], out=out[:2])  # A (cψ, sψ)
        b_psi = vb_phi[1] * trig[::-1, 2]  # B (sψ, cψ)
        out[0] += b_psi[0]
        out[1] -= b_psi[1]
        return out[:3]

    def straight_to(self, offset: np.ndarray, dt: float) -> np.ndarray:
        """The input whose velocity is the point of the reachable set nearest ``offset / dt``.

        The reachable set (double cone of half-angle :attr:`max_tilt` about ±z, speed bounded)
        is convex on each sheet; the nearest point on a convex cone intersected with a ball is
        the ball projection of the cone projection. Both sheets are tried (``v_B > 0`` climbs,
        ``v_B < 0`` descends) and the closer is kept. The angles come from the closed-form
        inverse of eq. (7): for a tilt ``α`` and azimuth ``β``, ``ψ = β − γ``,
        ``θ = atan2(sin α cos γ, cos α)``, ``φ = −asin(sin α sin γ)`` with ``γ = 0`` while
        ``α <= θ_max`` and ``cos γ = tan θ_max / tan α`` beyond (then ``|θ| = θ_max`` and
        ``|φ| <= φ_max`` exactly while ``α <= max_tilt``); ψ is wrapped into the yaw range by
        ±180°, which flips the signs of φ and θ. Exact for symmetric roll/pitch bounds and a yaw
        range at least 180° wide; otherwise the result is clipped into the box (best effort).
        """
        w = np.asarray(offset, dtype=float) / float(dt)
        best, best_err = None, None
        lo, hi = self._bounds[3]
        for sign, smax in ((1.0, hi), (-1.0, -lo)):
            if smax <= 0:
                continue
            U = self._sheet_inverse(sign * w, sign, smax)
            err = np.linalg.norm(self.velocity(U) - w, axis=-1)
            if best is None:
                best, best_err = U, err
            else:
                better = err < best_err - 1e-9 * (1.0 + best_err)  # a tie (to rounding) keeps the climb
                best = np.where(better[..., None], U, best)
                best_err = np.minimum(err, best_err)
        if best is None:  # speed range excludes every nonzero speed of either sign
            best = np.zeros(w.shape[:-1] + (4,))
            best[..., 3] = lo if lo > 0 else hi
        return np.clip(best, self._bounds[:, 0], self._bounds[:, 1])

    def _sheet_inverse(self, u: np.ndarray, sign: float, smax: float) -> np.ndarray:
        """Input with ``v_B = sign * s`` whose direction is ``u``'s projection on the up-cone."""
        alpha_max = self.max_tilt
        h = np.hypot(u[..., 0], u[..., 1])
        z = u[..., 2]
        sa, ca = math.sin(alpha_max), math.cos(alpha_max)
        inside = h * ca <= z * sa
        t = np.maximum(h * sa + z * ca, 0.0)
        hp = np.where(inside, h, t * sa)
        zp = np.where(inside, z, t * ca)
        speed = np.minimum(np.hypot(hp, zp), smax)
        alpha = np.arctan2(hp, zp)
        beta = np.arctan2(u[..., 1], u[..., 0])
        tan_pm = math.tan(max(self._pitch_max, 0.0))
        with np.errstate(divide="ignore", invalid="ignore"):
            cos_gamma = np.where(alpha > self._pitch_max, tan_pm / np.tan(alpha), 1.0)
        gamma = np.arccos(np.clip(cos_gamma, -1.0, 1.0))
        sin_alpha = np.sin(alpha)
        theta = np.arctan2(sin_alpha * np.cos(gamma), np.cos(alpha))
        phi = -np.arcsin(np.clip(sin_alpha * np.sin(gamma), -1.0, 1.0))
        psi = beta - gamma
        ylo, yhi = self._bounds[2]
        centre = 0.5 * (ylo + yhi)
        psi = (psi - centre + math.pi) % (2 * math.pi) - math.pi + centre  # into centre ± 180°
        flip = psi > centre + math.pi / 2
        flip_low = psi < centre - math.pi / 2
        psi = np.where(flip, psi - math.pi, np.where(flip_low, psi + math.pi, psi))
        sgn = np.where(flip | flip_low, -1.0, 1.0)
        return np.stack([sgn * phi, sgn * theta, psi, sign * speed], axis=-1)


class VelocityModel(VehicleModel):
    """Input ``u = (vx, vy, vz)``, the world velocity itself, with ``|v| <= v_max``.

    The decision box is ``[-v_max, v_max]^3``; a point of the box whose norm exceeds ``v_max``
    (the box corners) flies at ``v * v_max / |v|``: the speed limit is enforced by scaling the
    vector down, keeping its direction, so every box point is a valid command and the optimizer
    needs no extra constraint. ``v_max = max(|input_bounds.speed|)``.
    """

    input_dim = 3
    name = "velocity"

    def __init__(self, v_max: float | None = None, input_bounds: InputBounds | Sequence[Interval] | None = None) -> None:
        if v_max is None:
            lo, hi = InputBounds.coerce(input_bounds).speed
            v_max = max(abs(lo), abs(hi))
        if not (math.isfinite(v_max) and v_max > 0):
            raise UserError(f"the velocity model's speed limit must be a positive number, got {v_max}")
        self.v_max = float(v_max)
        self._bounds = np.tile([-self.v_max, self.v_max], (3, 1)).astype(float)
        self._bounds.flags.writeable = False

    def bounds(self) -> np.ndarray:
        return self._bounds

    @property
    def max_speed(self) -> float:
        return self.v_max

    def velocity(self, U: np.ndarray) -> np.ndarray:
        """``u`` scaled down to ``|v| <= v_max``."""
        U = np.asarray(U, dtype=float)
        n2 = np.einsum("...k,...k->...", U, U)
        scale = np.where(n2 > self.v_max**2, self.v_max / np.sqrt(np.maximum(n2, 1e-300)), 1.0)
        return U * scale[..., None]

    def velocity_component_major(self, Uc: np.ndarray) -> np.ndarray:
        """:meth:`velocity` for inputs ``(3, ...)`` -> ``(3, ...)``."""
        Uc = np.asarray(Uc, dtype=float)
        n2 = np.einsum("k...,k...->...", Uc, Uc)
        scale = np.where(n2 > self.v_max**2, self.v_max / np.sqrt(np.maximum(n2, 1e-300)), 1.0)
        return Uc * scale

    def straight_to(self, offset: np.ndarray, dt: float) -> np.ndarray:
        """``offset / dt``, scaled down to ``v_max``."""
        return self.velocity(np.asarray(offset, dtype=float) / float(dt))


def make_model(name: str, input_bounds: InputBounds | Sequence[Interval] | None = None) -> VehicleModel:
    """The model called ``name`` ("attitude" or "velocity") with the given input bounds."""
    key = str(name).lower()
    if key == "attitude":
        return AttitudeModel(input_bounds)
    if key == "velocity":
        return VelocityModel(input_bounds=input_bounds)
    raise UserError(f"unknown vehicle model {name!r}; choose from {', '.join(MODEL_NAMES)}")
