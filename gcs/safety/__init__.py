"""Safety: the one gate every setpoint passes, and the exact separation checks it is built on.

* :mod:`gcs.safety.segments`: exact closest approach over straight segments (a plan of the
  paper's ideal model, a flown path between telemetry samples).
* :mod:`gcs.safety.copter`: what a copter in GUIDED flies when told a velocity (ArduPilot's
  jerk- and acceleration-limited shaping, its lag, and the braking that follows).
* :mod:`gcs.safety.gate`: :class:`SafetyGate`, the one piece that decides what may be sent.
"""

from .segments import (
    ACCEPT_MARGIN,
    Breach,
    SafetyVerdict,
    check_plan,
    check_trajectory,
    find_breaches,
    yield_scales,
)
from .copter import CopterResponse, IdealResponse
from .gate import FleetSnapshot, GateDecision, SafetyGate

__all__ = [
    "ACCEPT_MARGIN",
    "Breach",
    "CopterResponse",
    "FleetSnapshot",
    "GateDecision",
    "IdealResponse",
    "SafetyGate",
    "SafetyVerdict",
    "check_plan",
    "check_trajectory",
    "find_breaches",
    "yield_scales",
]
