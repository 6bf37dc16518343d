"""Encoders of the controller's inputs: one function per MAVLink setpoint message.

* :func:`velocity_setpoint`: SET_POSITION_TARGET_LOCAL_NED, frame LOCAL_NED, velocity with yaw
  rate 0 (type_mask 1479, holds heading) or a fixed yaw (2503). Velocity-only (3527) would make
  ArduPilot turn each copter to face its travel.
* :func:`attitude_setpoint`: SET_ATTITUDE_TARGET, a quaternion from roll/pitch/yaw and the
  thrust field read as ArduPilot reads it by default in GUIDED: a climb rate, 0.5 holding
  altitude.

Inputs are NED (frames are converted by the caller through :mod:`mavlink_bridge.frames`).
"""

from __future__ import annotations

import math
from typing import Any, Sequence

from .dialect import MAV, MASK_VELOCITY_YAW, MASK_VELOCITY_YAW_RATE

# SET_ATTITUDE_TARGET.type_mask: ignore the body rates, use the quaternion and thrust.
ATTITUDE_IGNORE_RATES = (
    MAV.ATTITUDE_TARGET_TYPEMASK_BODY_ROLL_RATE_IGNORE
    | MAV.ATTITUDE_TARGET_TYPEMASK_BODY_PITCH_RATE_IGNORE
    | MAV.ATTITUDE_TARGET_TYPEMASK_BODY_YAW_RATE_IGNORE
)


def velocity_setpoint(codec: Any, target_system: int, velocity_ned: Sequence[float],
                      yaw: float | None = None, time_boot_ms: int = 0) -> Any:
    """SET_POSITION_TARGET_LOCAL_NED with a velocity (m/s, NED); ``yaw`` (rad) fixes the heading,
    None holds it (yaw rate 0)."""
    vn, ve, vd = (float(c) for c in velocity_ned)
    if not all(map(math.isfinite, (vn, ve, vd))):
        raise ValueError(f"velocity setpoint must be finite, got {(vn, ve, vd)}")
    mask = MASK_VELOCITY_YAW if yaw is not None else MASK_VELOCITY_YAW_RATE
    return codec.set_position_target_local_ned_encode(
        int(time_boot_ms) & 0xFFFFFFFF, int(target_system), 1, MAV.MAV_FRAME_LOCAL_NED, mask,
        0.0, 0.0, 0.0, vn, ve, vd, 0.0, 0.0, 0.0, float(yaw or 0.0), 0.0,
    )


def euler_to_quaternion(roll: float, pitch: float, yaw: float) -> tuple[float, float, float, float]:
    """(w, x, y, z) of the ZYX (yaw, pitch, roll) rotation, MAVLink's body-to-NED convention."""
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return (cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy)


def quaternion_to_euler(q: tuple[float, float, float, float]) -> tuple[float, float, float]:
    """(w, x, y, z) -> roll, pitch, yaw (rad), ZYX: the inverse of :func:`euler_to_quaternion`."""
    w, x, y, z = q
    roll = math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2.0 * (w * y - z * x))))
    yaw = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return roll, pitch, yaw


def attitude_setpoint(codec: Any, target_system: int, roll: float, pitch: float, yaw: float,
                      climb: float, time_boot_ms: int = 0) -> Any:
    """SET_ATTITUDE_TARGET: attitude (rad) and ``climb`` in [0, 1] (0.5 holds altitude, 1 climbs
    at the vehicle's full climb rate, 0 descends at its full descent rate)."""
    values = (roll, pitch, yaw, climb)
    if not all(map(math.isfinite, values)):
        raise ValueError(f"attitude setpoint must be finite, got {values}")
    q = euler_to_quaternion(roll, pitch, yaw)
    return codec.set_attitude_target_encode(
        int(time_boot_ms) & 0xFFFFFFFF, int(target_system), 1, ATTITUDE_IGNORE_RATES,
        q, 0.0, 0.0, 0.0, min(1.0, max(0.0, float(climb))),
    )
