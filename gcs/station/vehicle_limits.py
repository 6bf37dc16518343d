"""What a real copter can fly, and the plan's velocities shaped to it before they are sent.

The paper's model moves a vehicle at the planned velocity at once; an ArduPilot copter in
GUIDED velocity control accelerates at most at WPNAV_ACCEL (2.5 m/s^2 by default), climbs at
WPNAV_SPEED_UP, descends at WPNAV_SPEED_DN and flies at most WPNAV_SPEED horizontally. Sent
as they are, the plan's 15 m/s inputs make every copter overshoot its slot by tens of metres
(it cannot stop in time) and the closed loop diverges. :meth:`VehicleLimits.shape` caps each
vehicle's velocity by its speed limits and by the speed from which it can still stop at its
target with half its acceleration (ArduPilot's own square-root rule, ``v <= sqrt(2 a d)``), so
the vehicle brakes early and the velocity sent is one it can follow. The ground station checks
the *shaped* velocities against D_safe (:func:`gcs.safety.check_plan`): what is checked is what
is sent.

The limits are read from the vehicles' parameters when they answer (the fleet's most
restrictive values); ArduPilot Copter's defaults otherwise.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from gcs.safety.copter import CopterResponse

PARAMETERS = {
    "WPNAV_SPEED": ("speed_xy", 0.01),
    "WPNAV_SPEED_UP": ("speed_up", 0.01),
    "WPNAV_SPEED_DN": ("speed_down", 0.01),
    "WPNAV_ACCEL": ("accel_xy", 0.01),
    "WPNAV_ACCEL_Z": ("accel_z", 0.01),
    "PSC_JERK_XY": ("jerk_xy", 1.0),
    "PSC_JERK_Z": ("jerk_z", 1.0),
}
"""ArduPilot parameter -> (field, factor to SI): WPNAV_* are in cm/s and cm/s^2, PSC_JERK_* in m/s^3."""


@dataclass(frozen=True)
class VehicleLimits(CopterResponse):
    """The fleet's limits (the most restrictive of its vehicles' parameters): what the safety gate
    predicts a copter flies (:class:`~gcs.safety.copter.CopterResponse`, whose speed,
    acceleration and jerk fields these are), and how a plan is shaped to it."""

    braking: float = 0.5
    """Fraction of the acceleration the stopping rule counts on (the rest absorbs the lag)."""
    gain: float = 0.7
    """1/s: at most this many m/s per metre from the target. The plan is held for a whole
    horizon and the copter lags it, so a gain of 1/T (the plan's own, straight at the target in
    one horizon) rings around the slot; below it the loop settles."""

    def with_parameter(self, name: str, value: float) -> "VehicleLimits":
        """These limits with one ArduPilot parameter applied, the lower value kept."""
        field, factor = PARAMETERS[name]
        si = float(value) * factor
        if not si > 0:
            return self
        return replace(self, **{field: min(getattr(self, field), si)})

    def shape(self, velocities: np.ndarray, positions: np.ndarray, targets: np.ndarray) -> np.ndarray:
        """Velocities ``(N, 3)`` (z up) capped by the speed limits and the stopping rule."""
        v = np.array(velocities, dtype=float)
        gap = np.asarray(targets, float) - np.asarray(positions, float)
        d_xy = np.hypot(gap[:, 0], gap[:, 1])
        cap_xy = np.minimum(np.minimum(self.speed_xy, np.sqrt(2.0 * self.braking * self.accel_xy * d_xy)), self.gain * d_xy)
        s_xy = np.hypot(v[:, 0], v[:, 1])
        scale = np.where(s_xy > cap_xy, cap_xy / np.maximum(s_xy, 1e-12), 1.0)
        v[:, :2] *= scale[:, None]
        stop_z = np.minimum(np.sqrt(2.0 * self.braking * self.accel_z * np.abs(gap[:, 2])), self.gain * np.abs(gap[:, 2]))
        v[:, 2] = np.clip(v[:, 2], -np.minimum(self.speed_down, stop_z), np.minimum(self.speed_up, stop_z))
        return v
