"""Which messages a simulated vehicle sends when, and what is in them (ArduPilot's GCS_MAVLINK streams).

As on SITL's ``--serial0`` link nothing but HEARTBEAT (1 Hz) and STATUSTEXT is sent until a
ground station asks: REQUEST_DATA_STREAM sets the rate of every message of a stream group (the
groups are ArduCopter's: EXTENDED_STATUS, POSITION, EXTRA1..3, RC_CHANNELS, RAW_SENSORS; ALL sets
every group), SET_MESSAGE_INTERVAL sets one message (0 = its stream's rate, -1 = off), and
REQUEST_MESSAGE sends one now. Rates are per simulated second. LOCAL_POSITION_NED and WIND are
only sent once the EKF has a position, HOME_POSITION / GPS_GLOBAL_ORIGIN once home is set, as
SITL does.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any, Callable

import numpy as np

from mavlink_bridge.dialect import MAV

from .identity import (EKF_FLAGS, FLIGHT_CUSTOM_VERSION, FLIGHT_SW_VERSION, SENSORS_ENABLED, SENSORS_HEALTH,
                       SENSORS_PRESENT)
from .setpoints import euler_to_quaternion

if TYPE_CHECKING:  # pragma: no cover
    from .autopilot import Autopilot

M = MAV
STREAMS: dict[int, tuple[int, ...]] = {
    M.MAV_DATA_STREAM_RAW_SENSORS: (M.MAVLINK_MSG_ID_RAW_IMU, M.MAVLINK_MSG_ID_SCALED_PRESSURE),
    M.MAV_DATA_STREAM_EXTENDED_STATUS: (M.MAVLINK_MSG_ID_SYS_STATUS, M.MAVLINK_MSG_ID_POWER_STATUS,
                                        M.MAVLINK_MSG_ID_MEMINFO, M.MAVLINK_MSG_ID_MISSION_CURRENT,
                                        M.MAVLINK_MSG_ID_GPS_RAW_INT, M.MAVLINK_MSG_ID_NAV_CONTROLLER_OUTPUT,
                                        M.MAVLINK_MSG_ID_POSITION_TARGET_GLOBAL_INT),
    M.MAV_DATA_STREAM_RC_CHANNELS: (M.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW, M.MAVLINK_MSG_ID_RC_CHANNELS),
    M.MAV_DATA_STREAM_POSITION: (M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, M.MAVLINK_MSG_ID_LOCAL_POSITION_NED),
    M.MAV_DATA_STREAM_EXTRA1: (M.MAVLINK_MSG_ID_ATTITUDE, M.MAVLINK_MSG_ID_AHRS2),
    M.MAV_DATA_STREAM_EXTRA2: (M.MAVLINK_MSG_ID_VFR_HUD,),
    M.MAV_DATA_STREAM_EXTRA3: (M.MAVLINK_MSG_ID_SYSTEM_TIME, M.MAVLINK_MSG_ID_BATTERY_STATUS,
                               M.MAVLINK_MSG_ID_EKF_STATUS_REPORT, M.MAVLINK_MSG_ID_VIBRATION, M.MAVLINK_MSG_ID_WIND),
}
STREAM_OF = {mid: sid for sid, mids in STREAMS.items() for mid in mids}
HEARTBEAT_INTERVAL = 1.0


class Telemetry:
    """One vehicle's message intervals and the builders of its messages."""

    def __init__(self, ap: "Autopilot") -> None:
        self.ap = ap
        self.stream_rate: dict[int, float] = {sid: 0.0 for sid in STREAMS}
        self.interval: dict[int, float] = {M.MAVLINK_MSG_ID_HEARTBEAT: HEARTBEAT_INTERVAL}
        self.next_due: dict[int, float] = {M.MAVLINK_MSG_ID_HEARTBEAT: 0.1}
        self._next_any = 0.1
        self.builders: dict[int, Callable[[], Any]] = {
            M.MAVLINK_MSG_ID_HEARTBEAT: self.heartbeat,
            M.MAVLINK_MSG_ID_SYS_STATUS: self.sys_status,
            M.MAVLINK_MSG_ID_POWER_STATUS: lambda: M.MAVLink_power_status_message(5000, 0, 0),
            M.MAVLINK_MSG_ID_MEMINFO: lambda: M.MAVLink_meminfo_message(0, 65535, 524288),
            M.MAVLINK_MSG_ID_MISSION_CURRENT: lambda: M.MAVLink_mission_current_message(0, 0, M.MISSION_STATE_NO_MISSION, 0),
            M.MAVLINK_MSG_ID_GPS_RAW_INT: self.gps_raw_int,
            M.MAVLINK_MSG_ID_NAV_CONTROLLER_OUTPUT: self.nav_controller_output,
            M.MAVLINK_MSG_ID_POSITION_TARGET_GLOBAL_INT: self.position_target_global_int,
            M.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED: self.position_target_local_ned,
            M.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW: self.servo_output_raw,
            M.MAVLINK_MSG_ID_RC_CHANNELS: self.rc_channels,
            M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: self.global_position_int,
            M.MAVLINK_MSG_ID_LOCAL_POSITION_NED: self.local_position_ned,
            M.MAVLINK_MSG_ID_ATTITUDE: self.attitude,
            M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: self.attitude_quaternion,
            M.MAVLINK_MSG_ID_ATTITUDE_TARGET: self.attitude_target,
            M.MAVLINK_MSG_ID_AHRS2: self.ahrs2,
            M.MAVLINK_MSG_ID_VFR_HUD: self.vfr_hud,
            M.MAVLINK_MSG_ID_SYSTEM_TIME: self.system_time,
            M.MAVLINK_MSG_ID_BATTERY_STATUS: self.battery_status,
            M.MAVLINK_MSG_ID_EKF_STATUS_REPORT: self.ekf_status_report,
            M.MAVLINK_MSG_ID_VIBRATION: self.vibration,
            M.MAVLINK_MSG_ID_WIND: self.wind,
            M.MAVLINK_MSG_ID_RAW_IMU: self.raw_imu,
            M.MAVLINK_MSG_ID_SCALED_PRESSURE: self.scaled_pressure,
            M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: self.extended_sys_state,
            M.MAVLINK_MSG_ID_HOME_POSITION: self.home_position,
            M.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN: self.gps_global_origin,
            M.MAVLINK_MSG_ID_AUTOPILOT_VERSION: self.autopilot_version,
        }
        self._cache_t = -1.0
        self._geo: tuple[float, float, float] = (0.0, 0.0, 0.0)

    # ------------------------------------------------------------------ rates
    def _set(self, msg_id: int, interval: float) -> None:
        if interval > 0:
            self.interval[msg_id] = interval
            self.next_due[msg_id] = self.ap.now + min(interval, 0.02)
        else:
            self.interval.pop(msg_id, None)
            self.next_due.pop(msg_id, None)
        self._next_any = min(self.next_due.values(), default=math.inf)

    def request_data_stream(self, stream_id: int, rate_hz: int, start_stop: int) -> None:
        """REQUEST_DATA_STREAM as GCS_MAVLINK::handle_request_data_stream (PARAMS is never touched)."""
        if start_stop not in (0, 1):
            return
        freq = float(rate_hz) if start_stop == 1 else 0.0
        streams = list(STREAMS) if stream_id == M.MAV_DATA_STREAM_ALL else [stream_id] if stream_id in STREAMS else []
        for sid in streams:
            self.stream_rate[sid] = max(freq, 0.0)
            for mid in STREAMS[sid]:
                self._set(mid, 1.0 / freq if freq > 0 else 0.0)

    def set_interval(self, msg_id: int, interval_us: int) -> int:
        """MAV_CMD_SET_MESSAGE_INTERVAL: the MAV_RESULT."""
        if msg_id not in self.builders:
            self.ap.text(M.MAV_SEVERITY_INFO, f"No ap_message for mavlink id ({msg_id})")
            return M.MAV_RESULT_DENIED
        if interval_us == 0:
            if msg_id == M.MAVLINK_MSG_ID_HEARTBEAT:
                interval = HEARTBEAT_INTERVAL
            else:
                rate = self.stream_rate.get(STREAM_OF.get(msg_id, -1), 0.0)
                interval = 1.0 / rate if rate > 0 else 0.0
        elif interval_us < 0:
            interval = 0.0
        else:
            interval = min(max(interval_us, 1000), 60_000_000) / 1e6
        self._set(msg_id, interval)
        return M.MAV_RESULT_ACCEPTED

    def get_interval_us(self, msg_id: int) -> int:
        """MESSAGE_INTERVAL.interval_us: 0 for a message this vehicle does not know, -1 when not sent."""
        if msg_id not in self.builders:
            return 0
        interval = self.interval.get(msg_id)
        return -1 if not interval else int(round(interval * 1e6))

    def send_now(self, msg_id: int, requested: bool = False) -> bool:
        """Send ``msg_id`` once now (if there is something to say); False if this vehicle has no such message."""
        builder = self.builders.get(msg_id)
        if builder is None:
            return False
        msg = builder()
        if msg is not None:
            self.ap._send(msg, None)
        return True

    def due(self, now: float) -> list[Any]:
        """The messages whose time has come at ``now``."""
        if now < self._next_any:
            return []
        out = []
        for mid, t in list(self.next_due.items()):
            if t <= now:
                interval = self.interval[mid]
                nxt = t + interval
                self.next_due[mid] = nxt if nxt > now else now + interval
                msg = self.builders[mid]()
                if msg is not None:
                    out.append(msg)
        self._next_any = min(self.next_due.values(), default=math.inf)
        return out

    # ------------------------------------------------------------------ state shared by builders
    @property
    def time_boot_ms(self) -> int:
        return int(self.ap.now * 1000) & 0xFFFFFFFF

    def _geodetic(self) -> tuple[float, float, float]:
        if self._cache_t != self.ap.now:
            self._geo = self.ap.geodetic()
            self._cache_t = self.ap.now
        return self._geo

    def _vel(self) -> np.ndarray:
        return self.ap.phys.vel[self.ap.i]

    def _heading_deg(self) -> float:
        return math.degrees(self.ap.heading) % 360.0

    # ------------------------------------------------------------------ builders
    def heartbeat(self):
        base, custom, status = self.ap.heartbeat_fields()
        return M.MAVLink_heartbeat_message(M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_ARDUPILOTMEGA, base, custom, status, 3)

    def sys_status(self):
        ph, ap = self.ap.boot_phase, self.ap
        return M.MAVLink_sys_status_message(
            SENSORS_PRESENT, SENSORS_ENABLED[ph], SENSORS_HEALTH[ph], 0, int(ap.batt_voltage * 1000),
            int(ap.batt_current * 100), ap.battery_remaining(), 0, 0, 0, 0, 0, 0, 0, 0, 0)

    def gps_raw_int(self):
        ap = self.ap
        if not ap.gps_fix:
            return M.MAVLink_gps_raw_int_message(int(ap.now * 1e6), 0, 0, 0, 0, 65535, 65535, 0, 0, 0, 0, 0, 0, 0, 0, 0)
        lat, lon, alt = self._geodetic()
        v = self._vel()
        speed = math.hypot(v[0], v[1])
        cog = int(round(math.degrees(math.atan2(v[1], v[0])) % 360.0 * 100)) % 36000 if speed > 0.1 else 0
        return M.MAVLink_gps_raw_int_message(
            int(ap.now * 1e6), 6, int(round(lat * 1e7)), int(round(lon * 1e7)), int(round(alt * 1000)), 121, 200,
            int(round(speed * 100)), cog, 10, int(round(alt * 1000)), 300, 300, 40, 0, 0)

    def nav_controller_output(self):
        ap, c, i = self.ap, self.ap.ctl, self.ap.i
        bearing = int(round(math.degrees(c.att_tgt[i, 2]))) % 360
        target = ap.position_target()
        wp_dist, target_bearing = 0, 0
        if target is not None and ap.g_sub == "pos":
            d = target[1][:2] - ap.position[:2]
            wp_dist = int(min(math.hypot(d[0], d[1]), 65535))
            target_bearing = int(round(math.degrees(math.atan2(d[1], d[0])))) % 360
        alt_error = float(ap.position[2] - c.d_pos[i, 2]) if c.kind[i] != 0 else 0.0   # desired minus actual, up
        return M.MAVLink_nav_controller_output_message(
            math.degrees(c.att_tgt[i, 0]), math.degrees(c.att_tgt[i, 1]), bearing, target_bearing, wp_dist,
            alt_error, 0.0, 0.0)

    def position_target_local_ned(self):
        target = self.ap.position_target()
        if target is None:
            return None
        mask, pos, vel, acc = target
        return M.MAVLink_position_target_local_ned_message(
            self.time_boot_ms, M.MAV_FRAME_LOCAL_NED, mask, *(float(v) for v in pos), *(float(v) for v in vel),
            *(float(v) for v in acc), 0.0, 0.0)

    def position_target_global_int(self):
        ap = self.ap
        target = ap.position_target()
        if target is None or ap.g_sub not in ("pos", "takeoff"):
            return None
        lat, lon, alt = ap.geodetic(target[1])
        mask = 0xF000 | 0x0FF8
        return M.MAVLink_position_target_global_int_message(
            self.time_boot_ms, M.MAV_FRAME_GLOBAL, mask, int(round(lat * 1e7)), int(round(lon * 1e7)), float(alt),
            0, 0, 0, 0, 0, 0, 0, 0)

    def servo_output_raw(self):
        thr = float(self.ap.ctl.throttle()[self.ap.i]) if self.ap.armed else 0.0
        pwm = int(1000 + 1000 * thr)
        return M.MAVLink_servo_output_raw_message(int(self.ap.now * 1e6) & 0xFFFFFFFF, 0, pwm, pwm, pwm, pwm,
                                                  0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0)

    def rc_channels(self):
        # SITL's default RC input: sticks centred, throttle at its minimum
        return M.MAVLink_rc_channels_message(self.time_boot_ms, 8, 1500, 1500, 1000, 1500, 1800, 1000, 1000, 1800,
                                             0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 255)

    def global_position_int(self):
        lat, lon, alt = self._geodetic()
        v = self._vel()
        rel = alt - self.ap.home_altitude
        return M.MAVLink_global_position_int_message(
            self.time_boot_ms, int(round(lat * 1e7)), int(round(lon * 1e7)), int(round(alt * 1000)),
            int(round(rel * 1000)), int(round(v[0] * 100)), int(round(v[1] * 100)), int(round(v[2] * 100)),
            int(round(self._heading_deg() * 100)) % 36000)

    def local_position_ned(self):
        if not self.ap.ekf_ready:
            return None
        p, v = self.ap.position, self._vel()
        return M.MAVLink_local_position_ned_message(self.time_boot_ms, float(p[0]), float(p[1]), float(p[2]),
                                                    float(v[0]), float(v[1]), float(v[2]))

    def attitude(self):
        a, r = self.ap.phys.att[self.ap.i], self.ap.phys.rates[self.ap.i]
        return M.MAVLink_attitude_message(self.time_boot_ms, float(a[0]), float(a[1]), float(a[2]),
                                          float(r[0]), float(r[1]), float(r[2]))

    def attitude_quaternion(self):
        a, r = self.ap.phys.att[self.ap.i], self.ap.phys.rates[self.ap.i]
        q = euler_to_quaternion(*(float(x) for x in a))
        return M.MAVLink_attitude_quaternion_message(self.time_boot_ms, *q, float(r[0]), float(r[1]), float(r[2]),
                                                     [0.0, 0.0, 0.0, 0.0])

    def attitude_target(self):
        c, i = self.ap.ctl, self.ap.i
        q = euler_to_quaternion(*(float(x) for x in c.att_tgt[i]))
        r = c.att_tgt_rate[i]
        return M.MAVLink_attitude_target_message(self.time_boot_ms, 0, list(q), float(r[0]), float(r[1]), float(r[2]),
                                                 float(c.throttle()[i]))

    def ahrs2(self):
        a = self.ap.phys.att[self.ap.i]
        lat, lon, alt = self._geodetic()
        return M.MAVLink_ahrs2_message(float(a[0]), float(a[1]), float(a[2]), float(alt),
                                       int(round(lat * 1e7)), int(round(lon * 1e7)))

    def vfr_hud(self):
        ap = self.ap
        v = self._vel()
        air = ap.phys.air_velocity[ap.i]
        lat, lon, alt = self._geodetic()
        throttle = int(round(100 * float(ap.ctl.throttle()[ap.i]))) if ap.armed else 0
        return M.MAVLink_vfr_hud_message(float(math.hypot(air[0], air[1])), float(math.hypot(v[0], v[1])),
                                         int(self._heading_deg()) % 360, throttle, float(alt), float(-v[2]))

    def system_time(self):
        return M.MAVLink_system_time_message(int((self.ap.unix_time0 + self.ap.now) * 1e6), self.time_boot_ms)

    def battery_status(self):
        ap = self.ap
        volts = [int(ap.batt_voltage * 1000)] + [65535] * 9
        return M.MAVLink_battery_status_message(
            0, M.MAV_BATTERY_FUNCTION_UNKNOWN, M.MAV_BATTERY_TYPE_UNKNOWN, 32767, volts, int(ap.batt_current * 100),
            int(ap.batt_consumed_mah), int(ap.batt_consumed_mah * 11.1 * 0.036), ap.battery_remaining(), 0,
            M.MAV_BATTERY_CHARGE_STATE_OK, [0, 0, 0, 0], 0, 0)

    def ekf_status_report(self):
        noise = self.ap.phys.noise
        return M.MAVLink_ekf_status_report_message(EKF_FLAGS[self.ap.boot_phase], 0.01, 0.001 + 0.02 * noise,
                                                   0.0015 + 0.03 * noise, 0.04, 0.0, 0.0)

    def vibration(self):
        return M.MAVLink_vibration_message(int(self.ap.now * 1e6), 0.0027, 0.0028, 0.0026, 0, 0, 0)

    def wind(self):
        if not self.ap.ekf_ready:
            return None
        w = self.ap.phys.wind + self.ap.phys.gust[self.ap.i]
        return M.MAVLink_wind_message(math.degrees(math.atan2(-w[1], -w[0])), float(math.hypot(w[0], w[1])), float(w[2]))

    def raw_imu(self):
        ap = self.ap
        phys = ap.phys
        # specific force in the body frame, in mg (level and still: z = -1000)
        f = phys.acc[ap.i].copy()
        f[2] -= 9.80665
        r, p, y = (float(x) for x in phys.att[ap.i])
        cr, sr, cp, sp, cy, sy = math.cos(r), math.sin(r), math.cos(p), math.sin(p), math.cos(y), math.sin(y)
        rot = np.array([[cp * cy, cp * sy, -sp],
                        [sr * sp * cy - cr * sy, sr * sp * sy + cr * cy, sr * cp],
                        [cr * sp * cy + sr * sy, cr * sp * sy - sr * cy, cr * cp]])
        fb = rot @ f / 9.80665 * 1000.0
        g = phys.rates[ap.i] * 1000.0
        return M.MAVLink_raw_imu_message(int(ap.now * 1e6), *(int(round(v)) for v in fb), *(int(round(v)) for v in g),
                                         232, 52, -528, 0, 2598)

    def scaled_pressure(self):
        _, _, alt = self._geodetic()
        press = 1013.25 * (1.0 - 2.25577e-5 * alt) ** 5.25588
        return M.MAVLink_scaled_pressure_message(self.time_boot_ms, float(press), 0.0, 2771, 0)

    def extended_sys_state(self):
        return M.MAVLink_extended_sys_state_message(M.MAV_VTOL_STATE_UNDEFINED, self.ap.landed_state())

    def home_position(self):
        ap = self.ap
        if ap.home is None:
            return None
        lat, lon, alt = ap.home
        h = ap.home_ned
        return M.MAVLink_home_position_message(
            int(round(lat * 1e7)), int(round(lon * 1e7)), int(round(alt * 1000)), float(h[0]), float(h[1]), float(h[2]),
            [math.nan] * 4, 0.0, 0.0, 0.0, int((ap.unix_time0 + ap.now) * 1e6))

    def gps_global_origin(self):
        ap = self.ap
        if not ap.origin_set:
            return None
        lat, lon, alt = ap.origin
        return M.MAVLink_gps_global_origin_message(int(round(lat * 1e7)), int(round(lon * 1e7)), int(round(alt * 1000)),
                                                   int((ap.unix_time0 + ap.now) * 1e6))

    def autopilot_version(self):
        caps = (M.MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT | M.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
                | M.MAV_PROTOCOL_CAPABILITY_MISSION_INT | M.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
                | M.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
                | M.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT
                | M.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET | M.MAV_PROTOCOL_CAPABILITY_FLIGHT_TERMINATION
                | M.MAV_PROTOCOL_CAPABILITY_MAVLINK2)
        uid = 0x1D00000000 + self.ap.sysid
        return M.MAVLink_autopilot_version_message(
            caps, FLIGHT_SW_VERSION, 0, 0, 0, FLIGHT_CUSTOM_VERSION, [0] * 8, [0] * 8, 0, 0, uid, [0] * 18)

