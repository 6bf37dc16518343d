"""What a simulated vehicle says it is and how healthy it is, in ArduPilot Copter SITL's words.

The SYS_STATUS sensor bitmasks and EKF_STATUS_REPORT flags are those a real ArduCopter V4.7
SITL reports while its EKF boots, once the EKF origin is set, and once the EKF uses GPS
(measured from /work/shared/sitl-reference).
"""

FIRMWARE = "ArduCopter V4.7.0-dev (5f1d6e2b)"
FRAME = "Frame: QUAD/PLUS"
FLIGHT_SW_VERSION = (4 << 24) | (7 << 16) | (0 << 8) | 0   # 4.7.0, FIRMWARE_VERSION_TYPE_DEV
FLIGHT_CUSTOM_VERSION = [ord(c) for c in "5f1d6e2b"]

SENSORS_PRESENT = 1399979055
SENSORS_ENABLED = (1396833327, 1398930479, 1398930479)   # indexed by boot phase: booting, origin, GPS
SENSORS_HEALTH = (1196555311, 1198652463, 1467087919)
EKF_FLAGS = (167, 167, 831)
