"""The ground-station process: MAVLink telemetry in, assignment and RHC, setpoints out.

* :mod:`gcs.station.clock`: the time source (wall clock, or scaled for a faster-than-real-time
  simulation).
* :mod:`gcs.station.fleet_state`: each vehicle's state built from its telemetry, in the
  scenario's z-up frame.
* :mod:`gcs.station.mission`: the phases (discover, ready, take off, stage, reconfigure, hold
  or land) and the closed loop, with the safety check between the planner and the wire.
* :mod:`gcs.station.report`: what a flight writes (per-horizon CSV, report, figures).
* :mod:`gcs.station.launch`: starting simulated vehicles for ``formation run``.

Data flows one way: telemetry -> fleet state -> assignment -> RHC -> setpoints.
"""
