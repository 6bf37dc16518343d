"""What the ground station needs from a vehicle's telemetry, decoded from MAVLink into SI units.

:func:`decode` turns one received message into a small frozen record (or None when the ground
station has no use for it). Units: degrees for latitude/longitude, metres, metres per second,
radians, seconds. Velocities and local positions are NED, as on the wire; turning them into the
scenario's z-up frame is :mod:`mavlink_bridge.frames`' job.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from .dialect import MAV


@dataclass(frozen=True)
class Heartbeat:
    system: int
    component: int
    vehicle_type: int
    autopilot: int
    base_mode: int
    custom_mode: int
    system_status: int

    @property
    def armed(self) -> bool:
        return bool(self.base_mode & MAV.MAV_MODE_FLAG_SAFETY_ARMED)

    @property
    def is_gcs(self) -> bool:
        return self.vehicle_type == MAV.MAV_TYPE_GCS


@dataclass(frozen=True)
class GlobalPosition:
    system: int
    time_boot: float
    """Vehicle's time since boot (s)."""
    latitude: float
    longitude: float
    altitude: float
    """Metres above mean sea level."""
    relative_altitude: float
    """Metres above home."""
    velocity_ned: tuple[float, float, float]
    heading: float | None
    """Radians from north, None when unknown."""


@dataclass(frozen=True)
class Attitude:
    system: int
    roll: float
    pitch: float
    yaw: float


@dataclass(frozen=True)
class CommandAck:
    system: int
    command: int
    result: int

    @property
    def accepted(self) -> bool:
        return self.result == MAV.MAV_RESULT_ACCEPTED

    @property
    def result_name(self) -> str:
        return result_name(self.result)


@dataclass(frozen=True)
class StatusText:
    system: int
    severity: int
    text: str


@dataclass(frozen=True)
class HomePosition:
    system: int
    latitude: float
    longitude: float
    altitude: float


@dataclass(frozen=True)
class ParamValue:
    system: int
    name: str
    value: float


Telemetry = Heartbeat | GlobalPosition | Attitude | CommandAck | StatusText | HomePosition | ParamValue


def result_name(result: int) -> str:
    """``MAV_RESULT`` name of an ack's result (``ACCEPTED``, ``FAILED``, ...)."""
    entry = MAV.enums["MAV_RESULT"].get(int(result))
    return entry.name.removeprefix("MAV_RESULT_") if entry else str(result)


def command_name(command: int) -> str:
    """``MAV_CMD`` name of a command id (``COMPONENT_ARM_DISARM``, ...)."""
    entry = MAV.enums["MAV_CMD"].get(int(command))
    return entry.name.removeprefix("MAV_CMD_") if entry else str(command)


def decode(msg: Any) -> Telemetry | None:
    """The record for a received message, or None for messages the ground station ignores."""
    kind = msg.get_type()
    src = msg.get_srcSystem()
    if kind == "HEARTBEAT":
        return Heartbeat(src, msg.get_srcComponent(), msg.type, msg.autopilot, msg.base_mode,
                         msg.custom_mode, msg.system_status)
    if kind == "GLOBAL_POSITION_INT":
        return GlobalPosition(
            src, msg.time_boot_ms * 1e-3, msg.lat * 1e-7, msg.lon * 1e-7, msg.alt * 1e-3,
            msg.relative_alt * 1e-3, (msg.vx * 1e-2, msg.vy * 1e-2, msg.vz * 1e-2),
            None if msg.hdg == 65535 else msg.hdg * 1e-2 * 3.141592653589793 / 180.0,
        )
    if kind == "ATTITUDE":
        return Attitude(src, msg.roll, msg.pitch, msg.yaw)
    if kind == "COMMAND_ACK":
        return CommandAck(src, msg.command, msg.result)
    if kind == "STATUSTEXT":
        text = msg.text.decode(errors="replace") if isinstance(msg.text, bytes) else str(msg.text)
        return StatusText(src, msg.severity, text.rstrip("\x00"))
    if kind == "PARAM_VALUE":
        name = msg.param_id.decode(errors="replace") if isinstance(msg.param_id, bytes) else str(msg.param_id)
        return ParamValue(src, name.rstrip("\x00"), float(msg.param_value))
    if kind == "HOME_POSITION":
        return HomePosition(src, msg.latitude * 1e-7, msg.longitude * 1e-7, msg.altitude * 1e-3)
    return None
