"""Simulated quadrotors that behave on the wire like ArduPilot Copter SITL (MAVLink 2 over UDP).

One process runs a fleet: every vehicle its own MAVLink system on its own UDP socket, sending to
a ground station as SITL's ``--out`` does. The dynamics of all vehicles are one numpy integrator
(:mod:`~vehicle_sim.physics`, :mod:`~vehicle_sim.control`); each vehicle's ArduPilot behaviour
(modes, arming, failsafes, commands) is :mod:`~vehicle_sim.autopilot`, what it sends when is
:mod:`~vehicle_sim.telemetry`, and :mod:`~vehicle_sim.fleet` runs them on a simulated clock.

    python -m vehicle_sim --count 3 --out 127.0.0.1:14550 --speedup 5

    from vehicle_sim import SimulatedFleet, homes_on_line
    with SimulatedFleet(homes_on_line(3), out=("127.0.0.1", 14550)) as fleet:
        ...

Knows nothing of formations; all MAVLink goes through :mod:`mavlink_bridge`.
"""

from .fleet import DEFAULT_ARM_DELAY, SimulatedFleet, VehicleInfo
from .homes import Home, homes_on_line, load_homes

__all__ = ["DEFAULT_ARM_DELAY", "Home", "SimulatedFleet", "VehicleInfo", "homes_on_line", "load_homes"]
