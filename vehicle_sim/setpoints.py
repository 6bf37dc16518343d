"""Guided-mode setpoints decoded as ArduPilot Copter decodes them (GCS_MAVLink_Copter.cpp).

SET_POSITION_TARGET_LOCAL_NED, SET_POSITION_TARGET_GLOBAL_INT and SET_ATTITUDE_TARGET become a
:class:`GuidedRequest`: which guided sub-mode to run (position, velocity+acceleration,
acceleration, position+velocity+acceleration, angle) or ``stop`` where ArduPilot rejects the
input by re-initialising guided mode (``mode_guided.init(true)``: hold where you are). As in
ArduPilot a group of type_mask bits is "ignored" as soon as any bit of it is set, force (bit 9)
with acceleration is refused, BODY frames rotate x/y by the current heading, the OFFSET and BODY
frames add the current position, and a yaw in a BODY frame is relative to the current heading.
Positions are NED metres from the vehicle's EKF origin.

Out-of-range values: a velocity with a NaN or a component beyond 1000 m/s is refused
(``sane_vel_or_acc_vector``), as is a quaternion not of unit length; ArduPilot passes a NaN or
infinite position, altitude, acceleration, yaw, yaw rate or body rate on unchecked (its
controllers' behaviour is then undefined), and here those are refused the same way (``stop``).
Finite but huge values are ArduPilot's to accept: a far position target is flown to at
WPNAV_SPEED, a yaw of 1e9 rad is wrapped, a yaw rate is slewed at ATC_SLEW_YAW. SET_ATTITUDE_TARGET's
thrust is constrained to its range as ArduPilot's ``constrain_float`` does: a NaN becomes the middle
of the range and marks the request (``constrained_nan``: ArduPilot's ``constraining_nan`` internal
error).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from mavlink_bridge.dialect import (FORCE_SET, IGNORE_ACCEL, IGNORE_POSITION, IGNORE_VELOCITY, IGNORE_YAW,
                                    IGNORE_YAW_RATE, MAV)
from mavlink_bridge.frames import geodetic_offset_ned
from mavlink_bridge.setpoints import euler_to_quaternion, quaternion_to_euler  # noqa: F401 (re-exported)

LOCAL_FRAMES = (MAV.MAV_FRAME_LOCAL_NED, MAV.MAV_FRAME_LOCAL_OFFSET_NED, MAV.MAV_FRAME_BODY_NED,
                MAV.MAV_FRAME_BODY_OFFSET_NED)
BODY_FRAMES = (MAV.MAV_FRAME_BODY_NED, MAV.MAV_FRAME_BODY_OFFSET_NED)
OFFSET_FRAMES = (MAV.MAV_FRAME_LOCAL_OFFSET_NED, MAV.MAV_FRAME_BODY_NED, MAV.MAV_FRAME_BODY_OFFSET_NED)
GLOBAL_AMSL_FRAMES = (MAV.MAV_FRAME_GLOBAL, MAV.MAV_FRAME_GLOBAL_INT)
GLOBAL_RELATIVE_FRAMES = (MAV.MAV_FRAME_GLOBAL_RELATIVE_ALT, MAV.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT)

# SET_ATTITUDE_TARGET.type_mask
ATT_IGNORE_ROLL_RATE, ATT_IGNORE_PITCH_RATE, ATT_IGNORE_YAW_RATE = 1, 2, 4
ATT_IGNORE_THRUST, ATT_IGNORE_ATTITUDE = 64, 128

STOP, POS, VELACCEL, ACCEL, POSVELACCEL, ANGLE = "stop", "pos", "velaccel", "accel", "posvelaccel", "angle"


@dataclass
class GuidedRequest:
    """What a setpoint asks guided mode to do (SI units, NED from the EKF origin)."""

    kind: str
    pos: np.ndarray | None = None
    vel: np.ndarray = field(default_factory=lambda: np.zeros(3))
    acc: np.ndarray = field(default_factory=lambda: np.zeros(3))
    use_yaw: bool = False
    yaw: float = 0.0            # rad
    use_yaw_rate: bool = False
    yaw_rate: float = 0.0       # rad/s
    yaw_relative: bool = False
    quat: tuple[float, float, float, float] | None = None  # w, x, y, z; None: body rates only
    body_rates: np.ndarray = field(default_factory=lambda: np.zeros(3))
    climb_rate: float = 0.0     # m/s up (angle requests, thrust read as climb rate)
    thrust: float | None = None  # 0..1 when GUID_OPTIONS makes thrust a thrust
    constrained_nan: bool = False  # a NaN was constrained to the middle of its range


def _rotate_body_to_ne(x: float, y: float, yaw: float) -> tuple[float, float]:
    c, s = math.cos(yaw), math.sin(yaw)
    return x * c - y * s, x * s + y * c


def _sane(vec: np.ndarray) -> bool:
    return bool(np.all(np.isfinite(vec)) and np.all(np.abs(vec) <= 1000.0))


def _finite(*values) -> bool:
    return all(v is None or bool(np.all(np.isfinite(v))) for v in values)


def _constrain(value: float, low: float, high: float) -> tuple[float, bool]:
    """ArduPilot's constrain_float: (value within low..high, True when it was a NaN)."""
    value = float(value)
    if math.isnan(value):
        return (low + high) / 2.0, True
    return min(max(value, low), high), False


def _yaw_fields(msg, type_mask: int, relative: bool) -> dict:
    use_yaw = not type_mask & IGNORE_YAW
    use_rate = not type_mask & IGNORE_YAW_RATE
    return dict(use_yaw=use_yaw, yaw=float(msg.yaw) if use_yaw else 0.0,
                use_yaw_rate=use_rate, yaw_rate=float(msg.yaw_rate) if use_rate else 0.0,
                yaw_relative=use_yaw and relative)


def _dispatch(pos, vel, acc, pos_ignore, vel_ignore, acc_ignore, yaw: dict) -> GuidedRequest:
    if not _finite(pos, acc, yaw["yaw"], yaw["yaw_rate"]):
        return GuidedRequest(STOP)  # undefined in ArduPilot: refused like a bad velocity
    if not pos_ignore and not vel_ignore:
        return GuidedRequest(POSVELACCEL, pos=pos, vel=vel, acc=acc, **yaw)
    if pos_ignore and not vel_ignore:
        return GuidedRequest(VELACCEL, vel=vel, acc=acc, **yaw)
    if pos_ignore and vel_ignore and not acc_ignore:
        return GuidedRequest(ACCEL, acc=acc, **yaw)
    if not pos_ignore and vel_ignore and acc_ignore:
        return GuidedRequest(POS, pos=pos, **yaw)
    return GuidedRequest(STOP)


def decode_local_ned(msg, position: np.ndarray, heading: float) -> GuidedRequest:
    """SET_POSITION_TARGET_LOCAL_NED, given the current position estimate (NED) and heading (rad)."""
    frame, mask = int(msg.coordinate_frame), int(msg.type_mask)
    if frame not in LOCAL_FRAMES:
        return GuidedRequest(STOP)
    pos_ignore, vel_ignore = bool(mask & IGNORE_POSITION), bool(mask & IGNORE_VELOCITY)
    acc_ignore = bool(mask & IGNORE_ACCEL)
    if mask & FORCE_SET and not acc_ignore:
        return GuidedRequest(STOP)
    body = frame in BODY_FRAMES
    pos = None
    if not pos_ignore:
        x, y = float(msg.x), float(msg.y)
        if body:
            x, y = _rotate_body_to_ne(x, y, heading)
        pos = np.array([x, y, float(msg.z)])
        if frame in OFFSET_FRAMES:
            pos = pos + np.asarray(position, dtype=float)
    vel = np.zeros(3)
    if not vel_ignore:
        vel = np.array([msg.vx, msg.vy, msg.vz], dtype=float)
        if not _sane(vel):
            return GuidedRequest(STOP)
        if body:
            vel[0], vel[1] = _rotate_body_to_ne(vel[0], vel[1], heading)
    acc = np.zeros(3)
    if not acc_ignore:
        acc = np.array([msg.afx, msg.afy, msg.afz], dtype=float)
        if body:
            acc[0], acc[1] = _rotate_body_to_ne(acc[0], acc[1], heading)
    return _dispatch(pos, vel, acc, pos_ignore, vel_ignore, acc_ignore, _yaw_fields(msg, mask, body))


def decode_global_int(msg, origin: tuple[float, float, float], home_altitude: float) -> GuidedRequest:
    """SET_POSITION_TARGET_GLOBAL_INT, given the EKF origin (lat, lon, alt AMSL) and home's altitude."""
    frame, mask = int(msg.coordinate_frame), int(msg.type_mask)
    pos_ignore, vel_ignore = bool(mask & IGNORE_POSITION), bool(mask & IGNORE_VELOCITY)
    acc_ignore = bool(mask & IGNORE_ACCEL)
    if mask & FORCE_SET and not acc_ignore:
        return GuidedRequest(STOP)
    pos = None
    if not pos_ignore:
        lat, lon = msg.lat_int * 1e-7, msg.lon_int * 1e-7
        if not (-90.0 <= lat <= 90.0 and -180.0 <= lon <= 180.0):
            return GuidedRequest(STOP)
        if not math.isfinite(msg.alt):
            return GuidedRequest(STOP)
        if frame in GLOBAL_AMSL_FRAMES:
            alt = float(msg.alt)
        elif frame in GLOBAL_RELATIVE_FRAMES:
            alt = home_altitude + float(msg.alt)
        else:  # terrain frames need terrain data this vehicle does not have; unknown frames are refused
            return GuidedRequest(STOP)
        pos = geodetic_offset_ned(lat, lon, alt, *origin)
    vel = np.zeros(3)
    if not vel_ignore:
        vel = np.array([msg.vx, msg.vy, msg.vz], dtype=float)
        if not _sane(vel):
            return GuidedRequest(STOP)
    acc = np.zeros(3) if acc_ignore else np.array([msg.afx, msg.afy, msg.afz], dtype=float)
    return _dispatch(pos, vel, acc, pos_ignore, vel_ignore, acc_ignore, _yaw_fields(msg, mask, False))


def decode_attitude_target(msg, speed_up: float, speed_down: float, thrust_as_thrust: bool = False) -> GuidedRequest:
    """SET_ATTITUDE_TARGET. By default thrust is a climb rate: 0.5 holds altitude, 1 climbs at
    WPNAV_SPEED_UP, 0 descends at WPNAV_SPEED_DN (``speed_up``/``speed_down`` in m/s)."""
    mask = int(msg.type_mask)
    if mask & ATT_IGNORE_THRUST:
        return GuidedRequest(STOP)
    quat = None
    if not mask & ATT_IGNORE_ATTITUDE:
        q = tuple(float(v) for v in msg.q)
        if not all(math.isfinite(v) for v in q) or abs(math.sqrt(sum(v * v for v in q)) - 1.0) > 1e-3:
            return GuidedRequest(STOP)
        quat = q
    rate_bits = [bool(mask & b) for b in (ATT_IGNORE_ROLL_RATE, ATT_IGNORE_PITCH_RATE, ATT_IGNORE_YAW_RATE)]
    rates = np.zeros(3)
    if not any(rate_bits):
        rates = np.array([msg.body_roll_rate, msg.body_pitch_rate, msg.body_yaw_rate], dtype=float)
        if not _finite(rates):
            return GuidedRequest(STOP)
    elif not all(rate_bits):
        return GuidedRequest(STOP)
    if thrust_as_thrust:
        thrust, was_nan = _constrain(msg.thrust, -1.0, 1.0)
        return GuidedRequest(ANGLE, quat=quat, body_rates=rates, thrust=thrust, constrained_nan=was_nan)
    thrust, was_nan = _constrain(msg.thrust, 0.0, 1.0)
    if thrust == 0.5:
        climb = 0.0
    elif thrust > 0.5:
        climb = (thrust - 0.5) * 2.0 * speed_up
    else:
        climb = -(0.5 - thrust) * 2.0 * speed_down
    return GuidedRequest(ANGLE, quat=quat, body_rates=rates, climb_rate=climb, constrained_nan=was_nan)


