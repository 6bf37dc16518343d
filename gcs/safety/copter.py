"""What a copter in GUIDED flies when it is told a velocity: the prediction the safety gate checks.

An ArduPilot copter does not take a velocity setpoint at once. AC_PosControl turns the target
into a kinematic reference by ``shape_vel_accel``: the acceleration asked for is the square-root
controller of the velocity error (gain ``KPa = jerk / accel``, never more than ``accel``), and the
acceleration itself changes at most at ``jerk`` (PSC_JERK_XY, PSC_JERK_Z); the reference's speed
is never more than WPNAV_SPEED (up: WPNAV_SPEED_UP, down: WPNAV_SPEED_DN) and its acceleration
WPNAV_ACCEL (WPNAV_ACCEL_Z). The vehicle then tracks that reference a little late. A setpoint
reaches it after the link's delay, and when no further setpoint comes the vehicle holds the last
one (until GUID_TIMEOUT) and the gate assumes the next is "stop": braking, by the same shaping,
to zero velocity. Told to stop from 5 m/s it still flies about 6 m (``../shared/mavlink-notes.md``:
6.18 m for ArduPilot SITL); from 10 m/s about 22 m.

:meth:`CopterResponse.predict` integrates that reference for every vehicle at once (numpy over
the fleet), from each vehicle's measured position, velocity and acceleration, through a schedule
of velocity targets, and on until every vehicle has stopped. Written from ArduPilot's
``AC_PosControl::shape_vel_accel`` / ``sqrt_controller`` (libraries/AP_Math/control.cpp), not
from ``vehicle_sim``: the simulator is what the prediction is tested against.

:class:`IdealResponse` is the paper's model (eq. (28)): a velocity is flown at once and a stop
is instantaneous, so the path is the plan's straight segments.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np

__all__ = ["CopterResponse", "IdealResponse", "Prediction", "STOPPED_SPEED"]

STOPPED_SPEED = 0.05
"""m/s under which a braking vehicle counts as stopped (and its acceleration as settled)."""


@dataclass(frozen=True)
class Prediction:
    """Predicted reference positions ``(S + 1, N, 3)`` every ``step`` seconds from t = 0."""

    positions: np.ndarray
    velocities: np.ndarray
    step: float

    @property
    def times(self) -> np.ndarray:
        return np.arange(self.positions.shape[0]) * self.step


def _cap(v: np.ndarray, limit: float | np.ndarray) -> np.ndarray:
    """Rows of ``v`` shortened to at most ``limit``."""
    length = np.sqrt(np.einsum("...k,...k->...", v, v))
    return v * np.minimum(1.0, limit / np.maximum(length, 1e-12))[..., None]


@dataclass(frozen=True)
class CopterResponse:
    """A copter's response to velocity targets (SI units; defaults: ArduPilot Copter's)."""

    speed_xy: float = 10.0
    speed_up: float = 2.5
    speed_down: float = 1.5
    accel_xy: float = 2.5
    accel_z: float = 1.0
    jerk_xy: float = 5.0
    jerk_z: float = 5.0
    lag: float = 0.1
    """Seconds the vehicle runs behind its shaped reference (the position and velocity loops; 0.59 s
    to 10 % of a 5 m/s step is 0.45 s of jerk ramp and this). Held as a delay on every target."""
    step: float = 0.1
    """Seconds between predicted samples (the chord between two samples strays from the
    reference by at most ``accel · step² / 8``, counted in the gate's margin)."""
    max_time: float = 30.0
    """Seconds after which a prediction stops even if a vehicle has not come to rest."""

    def __post_init__(self) -> None:
        for name in ("speed_xy", "speed_up", "speed_down", "accel_xy", "accel_z", "jerk_xy", "jerk_z", "step", "max_time"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be a positive number, got {value}")
        if not (math.isfinite(self.lag) and self.lag >= 0):
            raise ValueError(f"lag must be a non-negative number of seconds, got {self.lag}")

    ideal = False

    def predict(
        self,
        position: np.ndarray,
        velocity: np.ndarray,
        acceleration: np.ndarray | None,
        schedule: Sequence[tuple[float, np.ndarray]],
    ) -> Prediction:
        """The reference path of every row (z up) through ``schedule`` then braking to rest.

        ``schedule``: ``(duration, targets (N, 3))`` segments flown in order, each target held
        for its duration (the first is usually the setpoint the vehicle already has, for the
        link's delay); after the last, the target is zero until every row has stopped (or
        ``max_time``). ``lag`` is added to the first segment: the vehicle's loops run that late."""
        x = np.array(position, dtype=float)
        v = np.array(velocity, dtype=float)
        a = np.zeros_like(x) if acceleration is None else np.array(acceleration, dtype=float)
        dt = self.step
        ends, targets = [], []
        t = np.zeros(x.shape[0])
        for k, (duration, target) in enumerate(schedule):  # a duration may be one per row
            t = t + np.asarray(duration, dtype=float) + (self.lag if k == 0 else 0.0)
            ends.append(t)
            targets.append(self._limit_target(np.broadcast_to(np.asarray(target, dtype=float), x.shape)))
        last = float(np.max(ends[-1])) if ends else 0.0
        kxy, kz = self.jerk_xy / self.accel_xy, self.jerk_z / self.accel_z
        jxy, jz, axy, az = self.jerk_xy * dt, self.jerk_z * dt, self.accel_xy, self.accel_z
        knee_xy, knee_z = self.jerk_xy / (kxy * kxy), self.jerk_z / (kz * kz)
        xs, vs = [x], [v]
        choices = np.stack(targets + [np.zeros_like(x)])
        ends = np.array(ends).reshape(len(ends), -1) if ends else np.zeros((0, x.shape[0]))
        rows = np.arange(x.shape[0])
        for s in range(int(math.ceil(self.max_time / dt))):
            t = s * dt
            segment = (t >= ends - 1e-12).sum(axis=0)  # the segment each row is in (len: braking)
            target = choices[segment, rows]
            ex, ey, ez = (target - v).T
            # horizontal: sqrt rule on the error's length, at most accel, reached at most at jerk
            e = np.sqrt(ex * ex + ey * ey)
            want = np.where(e > knee_xy, np.sqrt(2.0 * self.jerk_xy * np.maximum(e - 0.5 * knee_xy, 0.0)), kxy * e)
            want = np.minimum(np.minimum(want, e / dt), axy) / np.maximum(e, 1e-12)
            dax, day = want * ex - a[:, 0], want * ey - a[:, 1]
            d = np.sqrt(dax * dax + day * day)
            f = np.minimum(1.0, jxy / np.maximum(d, 1e-12))
            # vertical: the same on one axis
            mz = np.abs(ez)
            wz = np.where(mz > knee_z, np.sqrt(2.0 * self.jerk_z * np.maximum(mz - 0.5 * knee_z, 0.0)), kz * mz)
            wz = np.copysign(np.minimum(np.minimum(wz, mz / dt), az), ez)
            a[:, 0] += f * dax
            a[:, 1] += f * day
            a[:, 2] += np.clip(wz - a[:, 2], -jz, jz)
            v = v + a * dt
            x = x + v * dt
            xs.append(x)
            vs.append(v)
            if t >= last and np.abs(v).max() < STOPPED_SPEED and np.abs(a).max() < 0.1:
                break
        return Prediction(np.stack(xs), np.stack(vs), dt)

    def _limit_target(self, target: np.ndarray) -> np.ndarray:
        out = target.copy()
        out[:, :2] = _cap(out[:, :2], self.speed_xy)
        out[:, 2] = np.clip(out[:, 2], -self.speed_down, self.speed_up)
        return out


@dataclass(frozen=True)
class IdealResponse:
    """The paper's vehicle (eq. (28)): it flies a velocity at once and stops at once."""

    ideal = True
