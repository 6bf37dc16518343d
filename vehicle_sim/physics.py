"""The fleet's rigid-body dynamics as arrays: every vehicle integrated by one step.

State per vehicle (rows of ``(N, 3)`` / ``(N,)`` arrays): position and velocity in NED metres
from the vehicle's own origin, attitude (roll, pitch, yaw in radians, ZYX Euler), collective
thrust as specific force (m/s^2 along -body z). The attitude follows the autopilot's target
with a first-order lag (the rate loop's response), the thrust follows the motor command with
the motors' time constant, and the body is pushed by thrust, gravity and drag on the velocity
relative to the air (wind plus seeded gusts). The ground (down = 0) stops a vehicle that does
not produce more than its weight.

The onboard position estimate is the true position plus a seeded, smooth error (a Gauss-Markov
wander of ``noise`` metres one sigma, 1.5 x vertically, correlated over a minute and smoothed
over 5 s as an EKF would): what the autopilot controls and reports.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

GRAVITY = 9.80665


@dataclass(frozen=True)
class Airframe:
    """A quadrotor like ArduPilot SITL's default '+' copter."""

    mass: float = 1.5                 # kg
    hover_thrust_fraction: float = 0.235  # thrust at MOT_THST_HOVER 0.39 with MOT_THST_EXPO 0.65
    drag_linear: float = 0.375        # N per m/s of airspeed
    drag_quadratic: float = 0.0225    # N per (m/s)^2
    attitude_tc: float = 0.05         # s, attitude response to the rate loop's target
    motor_tc: float = 0.05            # s, thrust response to the motor command

    @property
    def thrust_max(self) -> float:
        """Full-throttle specific thrust, m/s^2."""
        return GRAVITY / self.hover_thrust_fraction


def wrap_pi(a: np.ndarray) -> np.ndarray:
    """Angles wrapped to [-pi, pi)."""
    return (np.asarray(a) + np.pi) % (2.0 * np.pi) - np.pi


def body_z_axis(att: np.ndarray) -> np.ndarray:
    """NED direction of each body z axis (down through the belly) for ZYX Euler ``att`` (N, 3)."""
    cr, sr = np.cos(att[:, 0]), np.sin(att[:, 0])
    cp, sp = np.cos(att[:, 1]), np.sin(att[:, 1])
    cy, sy = np.cos(att[:, 2]), np.sin(att[:, 2])
    return np.stack([cr * sp * cy + sr * sy, cr * sp * sy - sr * cy, cr * cp], axis=1)


class FleetPhysics:
    """Dynamics of ``n`` quadrotors, stepped together."""

    def __init__(self, n: int, *, airframe: Airframe = Airframe(), wind_ned=(0.0, 0.0, 0.0),
                 gust_sigma: float | None = None, noise: float = 0.0, seed: int = 0,
                 yaw0: np.ndarray | None = None) -> None:
        self.n = n
        self.air = airframe
        self.rng = np.random.default_rng(seed)
        self.pos = np.zeros((n, 3))
        self.vel = np.zeros((n, 3))
        self.acc = np.zeros((n, 3))
        self.att = np.zeros((n, 3))
        if yaw0 is not None:
            self.att[:, 2] = wrap_pi(np.asarray(yaw0, dtype=float))
        self.rates = np.zeros((n, 3))
        self.thrust = np.zeros(n)
        self.on_ground = np.ones(n, dtype=bool)
        self.wind = np.asarray(wind_ned, dtype=float).reshape(3)
        speed = float(np.linalg.norm(self.wind))
        self.gust_sigma = 0.15 * speed if gust_sigma is None else float(gust_sigma)
        self.gust_tc = 3.0
        self.gust = np.zeros((n, 3))
        if noise < 0.0:
            raise ValueError(f"noise must be >= 0 metres, got {noise}")
        self.noise = float(noise)
        self.noise_tc = 60.0      # s: correlation time of the GPS-like wander
        self.noise_smooth = 5.0   # s: the EKF's smoothing of it
        self.noise_sigma = np.array([1.0, 1.0, 1.5]) * self.noise
        self._wander = self.rng.normal(0.0, 1.0, (n, 3)) * self.noise_sigma if self.noise > 0 else np.zeros((n, 3))
        self.est_err = self._wander.copy()

    # ------------------------------------------------------------------ estimate
    @property
    def pos_est(self) -> np.ndarray:
        """What the autopilot believes its position is (true + estimate error)."""
        return self.pos + self.est_err

    @property
    def air_velocity(self) -> np.ndarray:
        return self.vel - (self.wind + self.gust)

    # ------------------------------------------------------------------ step
    def step(self, dt: float, att_target: np.ndarray, thrust_cmd: np.ndarray) -> None:
        """Advance every vehicle by ``dt`` seconds toward ``att_target`` (N, 3) with ``thrust_cmd`` (N,)."""
        air = self.air
        k_att = min(1.0, dt / air.attitude_tc)
        d_att = wrap_pi(att_target - self.att) * k_att
        self.att += d_att
        self.att[:, 2] = wrap_pi(self.att[:, 2])
        self.rates = d_att / dt
        k_mot = min(1.0, dt / air.motor_tc)
        self.thrust += (np.minimum(np.maximum(thrust_cmd, 0.0), air.thrust_max) - self.thrust) * k_mot

        if self.gust_sigma > 0.0:
            a = dt / self.gust_tc
            self.gust += -self.gust * a + self.rng.normal(0.0, self.gust_sigma * np.sqrt(2.0 * a), (self.n, 3))
        if self.noise > 0.0:
            a = dt / self.noise_tc
            self._wander += -self._wander * a + self.rng.normal(0.0, 1.0, (self.n, 3)) * self.noise_sigma * np.sqrt(2.0 * a)
            self.est_err += (self._wander - self.est_err) * (dt / self.noise_smooth)

        zb = body_z_axis(self.att)
        v_air = self.air_velocity
        speed = np.sqrt(np.einsum("ij,ij->i", v_air, v_air))[:, None]
        drag = -(air.drag_linear + air.drag_quadratic * speed) * v_air / air.mass
        acc = -self.thrust[:, None] * zb + drag
        acc[:, 2] += GRAVITY
        self.vel += acc * dt
        self.pos += self.vel * dt

        ground = self.pos[:, 2] >= 0.0
        if ground.any():
            lifting = self.thrust * zb[:, 2] > GRAVITY
            self.pos[ground, 2] = 0.0
            self.vel[ground, 2] = np.minimum(self.vel[ground, 2], 0.0)
            stuck = ground & ~lifting
            self.vel[stuck] = 0.0
            acc[stuck] = 0.0
        self.on_ground = ground
        self.acc = acc
