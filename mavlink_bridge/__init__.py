"""The one package that knows MAVLink wire details.

* :mod:`mavlink_bridge.dialect`: pymavlink's MAVLink 2 ArduPilot dialect, ArduPilot Copter's
  mode numbers and the SET_POSITION_TARGET type masks.
* :mod:`mavlink_bridge.link`: a UDP link (udpin / udpout) that routes each outgoing message to
  the address its target system was last heard from.
* :mod:`mavlink_bridge.frames`: the paper's z-up scenario frame, NED, and geodetic (pymap3d).
* :mod:`mavlink_bridge.signing`: MAVLink 2 signing with one shared secret (a key file or
  FORMATION_SIGNING_KEY; MAVProxy's passphrase hash), checked as ArduPilot checks it.
* :mod:`mavlink_bridge.tlog`: the .tlog writer and reader (8-byte big-endian microseconds
  before each frame, as MAVProxy writes).

Nothing here knows about formations.
"""
