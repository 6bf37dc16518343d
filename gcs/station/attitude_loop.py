"""The ground station's inner velocity loop for the attitude encoder (SET_ATTITUDE_TARGET).

A real copter accelerates under an attitude; it does not move at the paper's v_B. To fly the
plan's velocity with attitude setpoints, the ground station closes a velocity loop itself: the
horizontal acceleration ``a = K (v_plan − v_measured)`` (capped by the tilt limit) becomes a
roll and pitch at the vehicle's heading, and the vertical velocity becomes ArduPilot's default
reading of the thrust field in GUIDED, a climb rate: 0.5 holds altitude, 1 climbs at
WPNAV_SPEED_UP, 0 descends at WPNAV_SPEED_DN (ArduCopter GCS_Mavlink.cpp, SET_ATTITUDE_TARGET).
Frames: velocities in the scenario's z-up frame (x east, y north), yaw from north (NED).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

GRAVITY = 9.80665


@dataclass(frozen=True)
class AttitudeLoop:
    gain: float = 1.2
    """1/s: acceleration per m/s of velocity error."""
    max_tilt: float = math.radians(30.0)
    """ArduPilot's ANGLE_MAX default (30 degrees)."""
    speed_up: float = 2.5
    """m/s: WPNAV_SPEED_UP default, the climb rate at thrust 1."""
    speed_down: float = 1.5
    """m/s: WPNAV_SPEED_DN default, the descent rate at thrust 0."""
    max_accel: float | None = None
    """m/s^2: the horizontal acceleration asked for at most, below the tilt limit's. The ground
    station sets the fleet's WPNAV_ACCEL, the limit the safety gate predicts the copters with,
    so that a copter flown by attitude accelerates and brakes no harder than predicted."""

    def command(self, v_plan: np.ndarray, v_measured: np.ndarray | None, yaw: float) -> tuple[float, float, float, float]:
        """(roll, pitch, yaw, thrust-as-climb-rate) that drive ``v_measured`` towards ``v_plan``."""
        v_plan = np.asarray(v_plan, dtype=float)
        v_meas = np.zeros(3) if v_measured is None else np.asarray(v_measured, dtype=float)
        a_east, a_north = self.gain * (v_plan[:2] - v_meas[:2])
        a_max = GRAVITY * math.tan(self.max_tilt)
        if self.max_accel is not None:
            a_max = min(a_max, self.max_accel)
        norm = math.hypot(a_east, a_north)
        if norm > a_max:
            a_east, a_north = a_east * a_max / norm, a_north * a_max / norm
        forward = a_north * math.cos(yaw) + a_east * math.sin(yaw)
        right = -a_north * math.sin(yaw) + a_east * math.cos(yaw)
        pitch = -math.atan2(forward, GRAVITY)
        roll = math.atan2(right * math.cos(pitch), GRAVITY)
        vz = float(v_plan[2])
        climb = 0.5 + (0.5 * min(1.0, vz / self.speed_up) if vz >= 0 else -0.5 * min(1.0, -vz / self.speed_down))
        return roll, pitch, yaw, climb
