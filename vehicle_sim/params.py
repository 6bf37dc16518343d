"""The ArduPilot Copter parameters a simulated vehicle uses, with Copter's defaults.

Defaults are those of ArduCopter V4.7 SITL (read from a real SITL's parameter list); names and
units are ArduPilot's (cm, cm/s, centidegrees where ArduPilot uses them). ``MAV_SYSID`` (4.7)
and ``SYSID_THISMAV`` (before) are one value under two names, as are ``MAV_GCS_SYSID`` and
``SYSID_MYGCS``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from mavlink_bridge.dialect import MAV

INT8, INT16, INT32, REAL32 = (MAV.MAV_PARAM_TYPE_INT8, MAV.MAV_PARAM_TYPE_INT16,
                              MAV.MAV_PARAM_TYPE_INT32, MAV.MAV_PARAM_TYPE_REAL32)


@dataclass(frozen=True)
class ParamDef:
    name: str
    default: float
    kind: int  # MAV_PARAM_TYPE_*


DEFINITIONS: tuple[ParamDef, ...] = (
    ParamDef("FORMAT_VERSION", 120, INT16),
    ParamDef("SYSID_THISMAV", 1, INT16),
    ParamDef("MAV_SYSID", 1, INT16),
    ParamDef("SYSID_MYGCS", 255, INT16),
    ParamDef("MAV_GCS_SYSID", 255, INT16),
    ParamDef("FRAME_CLASS", 1, INT8),
    ParamDef("FRAME_TYPE", 0, INT8),
    ParamDef("ARMING_CHECK", 1, INT32),
    ParamDef("DISARM_DELAY", 10, INT8),
    ParamDef("ANGLE_MAX", 3000, INT16),
    ParamDef("WPNAV_SPEED", 1000, REAL32),
    ParamDef("WPNAV_SPEED_UP", 250, REAL32),
    ParamDef("WPNAV_SPEED_DN", 150, REAL32),
    ParamDef("WPNAV_ACCEL", 250, REAL32),
    ParamDef("WPNAV_ACCEL_Z", 100, REAL32),
    ParamDef("WPNAV_RADIUS", 200, REAL32),
    ParamDef("WP_YAW_BEHAVIOR", 2, INT8),
    ParamDef("PSC_JERK_XY", 5.0, REAL32),
    ParamDef("PSC_JERK_Z", 5.0, REAL32),
    ParamDef("PSC_POSXY_P", 1.0, REAL32),
    ParamDef("PSC_VELXY_P", 2.0, REAL32),
    ParamDef("PSC_VELXY_I", 1.0, REAL32),
    ParamDef("PSC_POSZ_P", 1.0, REAL32),
    ParamDef("PSC_VELZ_P", 5.0, REAL32),
    ParamDef("ATC_INPUT_TC", 0.15, REAL32),
    ParamDef("ATC_ACCEL_R_MAX", 110000, REAL32),
    ParamDef("ATC_ACCEL_P_MAX", 110000, REAL32),
    ParamDef("ATC_ACCEL_Y_MAX", 27000, REAL32),
    ParamDef("ATC_SLEW_YAW", 6000, REAL32),
    ParamDef("LAND_SPEED", 50, INT16),
    ParamDef("LAND_SPEED_HIGH", 0, INT16),
    ParamDef("LAND_ALT_LOW", 1000, INT16),
    ParamDef("PILOT_SPEED_UP", 250, INT16),
    ParamDef("LOIT_SPEED", 1250, REAL32),
    ParamDef("LOIT_BRK_ACCEL", 250, REAL32),
    ParamDef("RTL_ALT", 1500, INT32),
    ParamDef("RTL_ALT_FINAL", 0, INT16),
    ParamDef("RTL_CONE_SLOPE", 3.0, REAL32),
    ParamDef("RTL_LOIT_TIME", 5000, INT32),
    ParamDef("RTL_SPEED", 0, INT16),
    ParamDef("FS_GCS_ENABLE", 0, INT8),
    ParamDef("FS_GCS_TIMEOUT", 5.0, REAL32),
    ParamDef("FS_OPTIONS", 16, INT32),
    ParamDef("GUID_TIMEOUT", 3.0, REAL32),
    ParamDef("GUID_OPTIONS", 0, INT32),
    ParamDef("SYSID_ENFORCE", 0, INT8),
    ParamDef("FENCE_ENABLE", 0, INT8),
    ParamDef("FENCE_TYPE", 7, INT8),
    ParamDef("FENCE_ACTION", 1, INT8),
    ParamDef("FENCE_ALT_MAX", 100.0, REAL32),
    ParamDef("FENCE_RADIUS", 300.0, REAL32),
    ParamDef("FENCE_MARGIN", 2.0, REAL32),
    ParamDef("MOT_THST_HOVER", 0.39, REAL32),
    ParamDef("MOT_THST_EXPO", 0.65, REAL32),
    ParamDef("MOT_SPIN_ARM", 0.10, REAL32),
    ParamDef("MOT_SPIN_MIN", 0.15, REAL32),
    ParamDef("MOT_SPOOL_TIME", 0.5, REAL32),
    ParamDef("BATT_CAPACITY", 3300, INT32),
    ParamDef("SIM_SPEEDUP", 1.0, REAL32),
    ParamDef("SIM_WIND_SPD", 0.0, REAL32),
    ParamDef("SIM_WIND_DIR", 180.0, REAL32),
    ParamDef("SIM_WIND_DIR_Z", 0.0, REAL32),
)

ALIASES = {"MAV_SYSID": "SYSID_THISMAV", "MAV_GCS_SYSID": "SYSID_MYGCS"}
"""Names that are another name's value (set one, both change)."""

# FS_GCS_ENABLE values (ArduCopter/defines.h)
FS_GCS_DISABLED, FS_GCS_RTL, FS_GCS_LAND, FS_GCS_BRAKE_OR_LAND = 0, 1, 5, 7
GCS_FAILSAFE_ACTIONS = {"continue": FS_GCS_DISABLED, "rtl": FS_GCS_RTL, "land": FS_GCS_LAND}

# FS_OPTIONS bits
FS_OPTION_CONTINUE_IF_LANDING = 8
FS_OPTION_GCS_CONTINUE_IF_PILOT_CONTROL = 16

# GUID_OPTIONS bits
GUID_OPTION_THRUST_AS_THRUST = 8


class ParamStore:
    """One vehicle's parameters: ordered, typed, with ArduPilot's integer rounding."""

    def __init__(self, overrides: dict[str, float] | None = None) -> None:
        self._defs = {d.name: d for d in DEFINITIONS}
        self.names: list[str] = [d.name for d in DEFINITIONS]
        self._values: dict[str, float] = {d.name: float(d.default) for d in DEFINITIONS}
        for name, value in (overrides or {}).items():
            if not self.set(name, value):
                raise ValueError(f"unknown parameter {name}")

    def __contains__(self, name: str) -> bool:
        return name in self._defs

    def __getitem__(self, name: str) -> float:
        return self._values[ALIASES.get(name, name)]

    def __len__(self) -> int:
        return len(self.names)

    def kind(self, name: str) -> int:
        return self._defs[name].kind

    def index(self, name: str) -> int:
        return self.names.index(name)

    def set(self, name: str, value: float) -> bool:
        """Set ``name`` (rounded as its integer type stores it); False if unknown or not finite."""
        if name not in self._defs or not math.isfinite(value):
            return False
        if self._defs[name].kind != REAL32:
            value = float(int(round(value)))
        self._values[ALIASES.get(name, name)] = float(value)
        return True
