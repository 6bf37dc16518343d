"""pymavlink's ArduPilot dialect, always MAVLink 2, and ArduPilot Copter's numbers.

pymavlink speaks MAVLink 1 unless ``MAVLINK20`` is set before it is first imported, so every
module of this project imports the dialect from here, never from pymavlink directly.
"""

from __future__ import annotations

import os

os.environ.setdefault("MAVLINK20", "1")

from pymavlink.dialects.v20 import ardupilotmega as mavlink  # noqa: E402

MAV = mavlink
"""The generated dialect module: message classes, ``MAV_*`` constants, ``MAVLink`` codec."""

# ArduPilot Copter flight modes (custom_mode of HEARTBEAT, param2 of MAV_CMD_DO_SET_MODE).
COPTER_MODES: dict[str, int] = {
    "STABILIZE": 0, "ACRO": 1, "ALT_HOLD": 2, "AUTO": 3, "GUIDED": 4, "LOITER": 5, "RTL": 6,
    "CIRCLE": 7, "LAND": 9, "DRIFT": 11, "SPORT": 13, "FLIP": 14, "AUTOTUNE": 15,
    "POSHOLD": 16, "BRAKE": 17, "THROW": 18, "AVOID_ADSB": 19, "GUIDED_NOGPS": 20,
    "SMART_RTL": 21, "FLOWHOLD": 22, "FOLLOW": 23, "ZIGZAG": 24, "SYSTEMID": 25,
    "AUTOROTATE": 26, "AUTO_RTL": 27, "TURTLE": 28,
}
COPTER_MODE_NAMES: dict[int, str] = {v: k for k, v in COPTER_MODES.items()}
STABILIZE, GUIDED, LOITER, RTL, LAND, BRAKE = 0, 4, 5, 6, 9, 17

# SET_POSITION_TARGET_*.type_mask: a set bit means "ignore this field".
IGNORE_PX, IGNORE_PY, IGNORE_PZ = 1, 2, 4
IGNORE_VX, IGNORE_VY, IGNORE_VZ = 8, 16, 32
IGNORE_AX, IGNORE_AY, IGNORE_AZ = 64, 128, 256
FORCE_SET = 512
IGNORE_YAW, IGNORE_YAW_RATE = 1024, 2048
IGNORE_POSITION = IGNORE_PX | IGNORE_PY | IGNORE_PZ
IGNORE_VELOCITY = IGNORE_VX | IGNORE_VY | IGNORE_VZ
IGNORE_ACCEL = IGNORE_AX | IGNORE_AY | IGNORE_AZ

MASK_VELOCITY = IGNORE_POSITION | IGNORE_ACCEL | IGNORE_YAW | IGNORE_YAW_RATE          # 3527
MASK_VELOCITY_YAW = IGNORE_POSITION | IGNORE_ACCEL | IGNORE_YAW_RATE                   # 2503
MASK_VELOCITY_YAW_RATE = IGNORE_POSITION | IGNORE_ACCEL | IGNORE_YAW                   # 1479
MASK_POSITION = IGNORE_VELOCITY | IGNORE_ACCEL | IGNORE_YAW | IGNORE_YAW_RATE          # 3576

GCS_SYSTEM_ID = 255
GCS_COMPONENT_ID = mavlink.MAV_COMP_ID_MISSIONPLANNER  # 190, what MAVProxy uses


def mode_name(custom_mode: int) -> str:
    """ArduPilot Copter's name of ``custom_mode`` (``MODE<n>`` when unknown)."""
    return COPTER_MODE_NAMES.get(int(custom_mode), f"MODE{int(custom_mode)}")


def new_codec(system: int, component: int) -> "mavlink.MAVLink":
    """A MAVLink 2 encoder/decoder for ``(system, component)`` that turns bad bytes into
    ``BAD_DATA`` messages instead of raising."""
    codec = mavlink.MAVLink(None, srcSystem=int(system), srcComponent=int(component))
    codec.robust_parsing = True
    return codec
