"""ArduPilot Copter's behaviour for one simulated vehicle: modes, arming, failsafes, commands.

What it does follows ArduCopter V4.7 (mode.cpp, mode_guided.cpp, GCS_MAVLink_Copter.cpp,
GCS_Common.cpp, AP_Arming_Copter.cpp, events.cpp, land_detector.cpp, motors.cpp) and what a real
SITL does on the wire (/work/shared/sitl-reference):

* Boot: BOOT for the first second, then the banner; the EKF origin and home are set at 45 % of
  the arm delay ("EKF3 IMU0 origin set"; GET_HOME_POSITION fails before), and the position
  estimate is usable after the arm delay ("EKF3 IMU0 is using GPS"). Arming earlier fails with
  COMMAND_ACK FAILED and a CRITICAL "Arm: AHRS: waiting for home" or "Arm: Need Position
  Estimate" (modes that need a position), as SITL says; "PreArm: ..." every 30 s while not ready.
* Modes STABILIZE, GUIDED, LOITER, RTL, LAND, BRAKE (others: "No such mode", FAILED). Changing
  mode is always allowed while disarmed; armed, a mode that needs a position needs one. No RC is
  connected and, as on SITL's default RC input, the throttle stick is at its minimum: STABILIZE
  in the air cuts to idle, LOITER descends at PILOT_SPEED_UP.
* GUIDED moves only after NAV_TAKEOFF (or a climbing SET_ATTITUDE_TARGET); velocity,
  acceleration and attitude targets time out after GUID_TIMEOUT; setpoints are decoded in
  :mod:`vehicle_sim.setpoints`.
* Armed and landed, it disarms after DISARM_DELAY; LAND and RTL disarm on touchdown (1 s of
  ground contact with no climb demand: the land detector).
* The GCS failsafe (FS_GCS_ENABLE, FS_GCS_TIMEOUT, FS_OPTIONS) starts only once a heartbeat from
  SYSID_MYGCS was seen; disarmed it only announces itself, landed it disarms, flying it lands
  (after a 4 s pause) or returns, as events.cpp does.
* The geofence (FENCE_ENABLE, FENCE_TYPE: max altitude and circle, FENCE_ALT_MAX, FENCE_RADIUS,
  FENCE_ACTION), as AC_Fence and fence.cpp: a breach while armed disarms a landed vehicle,
  otherwise RTL (or LAND, or BRAKE, per FENCE_ACTION; LAND when more than 100 m out), with a
  backup fence 20 m further; a guided position target outside the fence is refused.

Bad input never raises and never moves the vehicle: what it refuses or ignores is counted in
:attr:`Autopilot.counts` by reason. Where ArduPilot checks a value (a velocity above 1000 m/s or
NaN, a quaternion of the wrong length, a frame, a type_mask) the simulator does the same; where a
NaN or infinity would reach ArduPilot's float-to-integer casts or its controllers unchecked
(undefined behaviour in C++), it refuses the input as ArduPilot refuses a bad velocity: a
setpoint stops guided mode where it is (``mode_guided.init(true)``), a command is answered
MAV_RESULT_DENIED. A NaN that ArduPilot's ``constrain_float`` meets (SET_ATTITUDE_TARGET thrust)
becomes the middle of its range and raises the ``constraining_nan`` internal error (0x400), which
makes the heartbeat's system_status CRITICAL and refuses arming, as on ArduPilot.
"""

from __future__ import annotations

import math
import time
from collections import Counter
from typing import Any, Callable

import numpy as np

from mavlink_bridge.dialect import BRAKE, GUIDED, LAND, LOITER, MAV, RTL, STABILIZE, mode_name
from mavlink_bridge.frames import geodetic_offset_ned, ned_offset_geodetic

from . import control as C
from .control import FleetControl
from .homes import Home
from .identity import FIRMWARE, FRAME
from .params import (FS_GCS_BRAKE_OR_LAND, FS_GCS_DISABLED, FS_GCS_LAND, FS_OPTION_CONTINUE_IF_LANDING,
                     FS_OPTION_GCS_CONTINUE_IF_PILOT_CONTROL, GUID_OPTION_THRUST_AS_THRUST, ParamStore)
from .physics import FleetPhysics
from .setpoints import (ACCEL, ANGLE, POS, POSVELACCEL, STOP, VELACCEL, GuidedRequest, decode_attitude_target,
                        decode_global_int, decode_local_ned, quaternion_to_euler)
from .telemetry import Telemetry

SUPPORTED_MODES = (STABILIZE, GUIDED, LOITER, RTL, LAND, BRAKE)
REQUIRES_POSITION = (GUIDED, LOITER, RTL, BRAKE)
ARMABLE = (STABILIZE, GUIDED, LOITER)
AUTOPILOT_MODES = (GUIDED, RTL, LAND)          # Mode::is_autopilot()
USER_TAKEOFF = (GUIDED, LOITER)                # Mode::has_user_takeoff()
POSITION_CONTROL_MODES = (GUIDED, LOITER, RTL, LAND, BRAKE)  # HEARTBEAT base_mode GUIDED_ENABLED

FORCE_ARM = 2989.0          # AP_Arming magic values in param2 of MAV_CMD_COMPONENT_ARM_DISARM
FORCE_DISARM = 21196.0
LAND_DETECTOR_TRIGGER_S = 1.0
LAND_PAUSE_S = 4.0          # LAND_WITH_DELAY_MS: a failsafe LAND waits before descending
BRAKE_DECEL = 7.5           # BRAKE_MODE_DECEL_RATE, m/s^2
RTL_ABS_MIN_CLIMB = 2.5     # m
PREARM_DISPLAY_S = 30.0
INTERNAL_ERROR_CONSTRAINING_NAN = 0x400   # AP_InternalError::error_t::constraining_nan
FENCE_ALT_MAX, FENCE_CIRCLE = 1, 2        # AC_FENCE_TYPE_* (polygon and floor are not modelled)
FENCE_NAMES = {FENCE_ALT_MAX: "Max Alt", FENCE_CIRCLE: "Circle"}
FENCE_BACKUP_DISTANCE = 20.0              # AC_FENCE_ALT_MAX_BACKUP_DISTANCE, ..._CIRCLE_RADIUS_BACKUP_DISTANCE
FENCE_GIVE_UP_DISTANCE = 100.0            # AC_FENCE_GIVE_UP_DISTANCE: further out, land where you are
FENCE_REPORT_ONLY, FENCE_ALWAYS_LAND, FENCE_BRAKE = 0, 2, 4
RESULT_COUNTS = {MAV.MAV_RESULT_DENIED: "command_denied", MAV.MAV_RESULT_FAILED: "command_failed",
                 MAV.MAV_RESULT_UNSUPPORTED: "command_unsupported",
                 MAV.MAV_RESULT_TEMPORARILY_REJECTED: "command_temporarily_rejected"}
UNSIGNED_OK = ("RADIO", "RADIO_STATUS")  # GCS_MAVLINK::accept_packet lets these through SYSID_ENFORCE
Send = Callable[[Any, "int | None"], None]


class Autopilot:
    """One vehicle's ArduPilot Copter, driving row ``index`` of the fleet's controller."""

    def __init__(self, index: int, sysid: int, home: Home, ctl: FleetControl, *, arm_delay: float,
                 send: Send, params: dict[str, float] | None = None, unix_time0: float | None = None,
                 setup_signing: Callable[[bytes, int], None] | None = None) -> None:
        self.i = index
        self.sysid = int(sysid)
        self.ctl = ctl
        self.phys: FleetPhysics = ctl.phys
        self._send = send
        self._setup_signing = setup_signing
        self.params = ParamStore({"SYSID_THISMAV": sysid, **(params or {})})
        self.origin = (home.latitude, home.longitude, home.altitude)
        self.arm_delay = max(0.0, float(arm_delay))
        self.unix_time0 = time.time() if unix_time0 is None else unix_time0
        d = self.arm_delay
        self.t_booted = min(1.0, d)
        self.t_origin = 0.45 * d
        self.t_gps = 0.2 * d
        self.t_ready = d
        self._boot_events = sorted([
            (self.t_booted, "_on_booted"), (0.07 * d, "_on_ekf_init"), (self.t_gps, "_on_gps"),
            (self.t_origin, "_on_origin"), (self.t_ready, "_on_ekf_ready"),
        ])
        self.booted = self.origin_set = self.gps_fix = self.ekf_ready = False
        self.home: tuple[float, float, float] | None = None
        self.home_ned = np.zeros(3)
        self.mode = STABILIZE
        self.armed = False
        self.land_complete = True
        self.failsafe_gcs = False
        self.gcs_last_seen: float | None = None
        self.heard_from_gcs = False
        self.spool_until: float | None = None
        self._land_timer = 0.0
        self._auto_disarm_begin = 0.0
        self._last_tick: float | None = None
        self._next_prearm = PREARM_DISPLAY_S
        self.now = 0.0
        # guided state
        self.g_sub: str = VELACCEL
        self.g_update = 0.0
        self.g_pos = np.zeros(3)
        self.g_vel = np.zeros(3)
        self.g_acc = np.zeros(3)
        self.g_takeoff_alt = 0.0
        self.g_takeoff_complete = False
        self.g_angle = (0.0, 0.0, 0.0)
        self.g_rates = np.zeros(3)
        self.g_climb = 0.0
        self.g_thrust: float | None = None
        # LAND / RTL
        self.land_pause_until = 0.0
        self.rtl_phase = ""
        self.rtl_alt = 0.0
        self.rtl_loiter_start = 0.0
        # battery
        self.batt_consumed_mah = 0.0
        self.batt_current = 0.0
        self.batt_voltage = 12.6
        self._param_queue: list[int] = []
        self.events: list[tuple[float, int, str]] = []
        """Every STATUSTEXT sent: (sim time, severity, text)."""
        self.counts: Counter[str] = Counter()
        """Messages and setpoints refused or ignored, commands not accepted, by reason."""
        self.internal_errors = 0
        """AP_InternalError bits raised (0x400: a NaN met constrain_float)."""
        self.fence_breaches = 0
        self.fence_breach_count = 0
        self._fence_backup = {FENCE_ALT_MAX: 0.0, FENCE_CIRCLE: 0.0}
        self.telemetry = Telemetry(self)
        self.apply_params()
        ctl.set_idle(index)

    # ================================================================== helpers
    @property
    def position(self) -> np.ndarray:
        """Position estimate, NED metres from the EKF origin."""
        return self.phys.pos_est[self.i]

    @property
    def heading(self) -> float:
        return float(self.phys.att[self.i, 2])

    @property
    def flying(self) -> bool:
        return self.armed and not self.land_complete

    @property
    def home_altitude(self) -> float:
        return self.home[2] if self.home is not None else self.origin[2]

    def altitude_above_home(self) -> float:
        return float(self.home_ned[2] - self.position[2])

    def geodetic(self, ned: np.ndarray | None = None) -> tuple[float, float, float]:
        """Latitude, longitude (deg) and altitude (m AMSL) of ``ned`` (default: the estimate)."""
        return ned_offset_geodetic(self.position if ned is None else ned, *self.origin)

    def text(self, severity: int, text: str) -> None:
        """A STATUSTEXT, as ArduPilot's gcs().send_text."""
        self.events.append((self.now, severity, text))
        self._send(MAV.MAVLink_statustext_message(severity, text[:50].encode(), 0, 0), None)

    def _ack(self, command: int, result: int, msg: Any) -> None:
        if result in RESULT_COUNTS:
            self.counts[RESULT_COUNTS[result]] += 1
        self._send(MAV.MAVLink_command_ack_message(command, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent()),
                   msg.get_srcSystem())

    def p(self, name: str) -> float:
        return self.params[name]

    def apply_params(self) -> None:
        """Gains and attitude limits from the parameters (position-control limits are set per mode)."""
        i, c, p = self.i, self.ctl, self.params
        c.kp_xy[i], c.kv_xy[i], c.ki_xy[i] = p["PSC_POSXY_P"], p["PSC_VELXY_P"], p["PSC_VELXY_I"]
        c.kp_z[i], c.kv_z[i] = p["PSC_POSZ_P"], p["PSC_VELZ_P"]
        c.input_tc[i] = max(p["ATC_INPUT_TC"], 0.01)
        c.angle_max[i] = math.radians(min(max(p["ANGLE_MAX"], 1000.0), 8000.0) / 100.0)
        c.accel_rp_max[i] = math.radians(max(p["ATC_ACCEL_R_MAX"], 100.0) / 100.0)
        c.accel_y_max[i] = math.radians(max(p["ATC_ACCEL_Y_MAX"], 100.0) / 100.0)

    def _set_limits(self, vmax_xy: float, amax_xy: float, vmax_up: float, vmax_dn: float, amax_z: float) -> None:
        i, c = self.i, self.ctl
        c.vmax_xy[i], c.amax_xy[i] = max(vmax_xy, 0.1), max(amax_xy, 0.1)
        c.vmax_up[i], c.vmax_dn[i], c.amax_z[i] = max(vmax_up, 0.1), max(vmax_dn, 0.1), max(amax_z, 0.1)
        c.jmax_xy[i], c.jmax_z[i] = max(self.p("PSC_JERK_XY"), 0.5), max(self.p("PSC_JERK_Z"), 0.5)

    def _wpnav_limits(self) -> None:
        self._set_limits(self.p("WPNAV_SPEED") / 100, self.p("WPNAV_ACCEL") / 100, self.p("WPNAV_SPEED_UP") / 100,
                         self.p("WPNAV_SPEED_DN") / 100, self.p("WPNAV_ACCEL_Z") / 100)

    def _pilot_speed_down(self) -> float:
        return self.p("PILOT_SPEED_UP") / 100.0  # PILOT_SPEED_DN 0 means PILOT_SPEED_UP

    def _start_pva(self, h_mode: int, v_mode: int) -> None:
        """Position control from where the vehicle is (a new sub-mode, as ArduPilot's *_control_start)."""
        c, i = self.ctl, self.i
        c.init_pva(i)
        c.h_mode[i], c.v_mode[i] = h_mode, v_mode

    def _hold(self, limits: Callable[[], None] | None = None, yaw_mode: int = C.YAW_HOLD) -> None:
        """Stop and hold position and altitude (velocity target zero)."""
        (limits or self._wpnav_limits)()
        self._start_pva(C.H_VEL, C.V_VEL)
        self.ctl.set_yaw(self.i, yaw_mode)

    def _default_yaw(self) -> int:
        """WP_YAW_BEHAVIOR: 0 never change yaw, otherwise face where the vehicle is going (guided)."""
        return C.YAW_HOLD if int(self.p("WP_YAW_BEHAVIOR")) == 0 else C.YAW_TRAVEL

    # ================================================================== boot
    def _on_booted(self) -> None:
        self.booted = True
        for line in (FIRMWARE, f"{0x1D0000 + self.sysid:032x}", FRAME):
            self.text(MAV.MAV_SEVERITY_INFO, line)

    def _on_ekf_init(self) -> None:
        self.text(MAV.MAV_SEVERITY_INFO, "EKF3 IMU0 initialised")
        self.text(MAV.MAV_SEVERITY_INFO, "AHRS: EKF3 active")

    def _on_gps(self) -> None:
        self.gps_fix = True
        self.text(MAV.MAV_SEVERITY_INFO, "GPS 1: detected u-blox")

    def _on_origin(self) -> None:
        self.origin_set = True
        self.text(MAV.MAV_SEVERITY_INFO, "EKF3 IMU0 origin set")
        self.text(MAV.MAV_SEVERITY_INFO, f"Field Elevation Set: {self.origin[2]:.0f}m")
        self._set_home(np.zeros(3))

    def _on_ekf_ready(self) -> None:
        self.ekf_ready = True
        self.text(MAV.MAV_SEVERITY_INFO, "EKF3 IMU0 is using GPS")

    @property
    def boot_phase(self) -> int:
        """0 booting, 1 origin set, 2 position estimate usable (indexes SENSORS_* and EKF_FLAGS)."""
        return 2 if self.ekf_ready else (1 if self.origin_set else 0)

    def _set_home(self, ned: np.ndarray) -> None:
        self.home_ned = np.array(ned, dtype=float)
        self.home = self.geodetic(self.home_ned)
        if self.heard_from_gcs:
            self.telemetry.send_now(MAV.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN)
            self.telemetry.send_now(MAV.MAVLINK_MSG_ID_HOME_POSITION)

    # ================================================================== arming
    def _arming_failure(self, force: bool) -> str | None:
        """Why arming is refused (None: it may arm). Forcing skips all but the mandatory checks."""
        if self.internal_errors:  # AP_Arming::system_checks, mandatory
            return f"Internal errors 0x{self.internal_errors:x} l:0 constraining_nan"
        if not self.origin_set:
            return "AHRS: waiting for home"
        if self.mode in REQUIRES_POSITION and not self.ekf_ready:
            return "Need Position Estimate"
        if not force and self.mode not in ARMABLE:
            return f"{mode_name(self.mode)} mode not armable"
        return None

    def arm(self, force: bool = False) -> bool:
        if self.armed:
            return True
        why = self._arming_failure(force)
        if why is not None:
            self.text(MAV.MAV_SEVERITY_CRITICAL, f"Arm: {why}")
            return False
        self.armed = True
        self.ctl.armed[self.i] = True
        self.text(MAV.MAV_SEVERITY_INFO, "Arming motors")
        if self.land_complete:
            ned = self.position.copy()
            self._set_home(ned)
        self._auto_disarm_begin = self.now
        return True

    def disarm(self, force: bool = False, gcs: bool = True) -> bool:
        if not self.armed:
            return True
        if gcs and not force and not self.land_complete:
            return False  # "do not allow disarm via mavlink if we think we are flying"
        self.armed = False
        self.ctl.armed[self.i] = False
        self.spool_until = None
        self.text(MAV.MAV_SEVERITY_INFO, "Disarming motors")
        self._set_land_complete(True)
        return True

    def _set_land_complete(self, landed: bool) -> None:
        if landed == self.land_complete:
            return
        self.land_complete = landed
        self._land_timer = 0.0
        if landed:
            self.ctl.set_idle(self.i)
            if self.armed and (self.mode == LAND or (self.mode == RTL and self.rtl_phase == "land")):
                self.disarm(gcs=False)

    # ================================================================== modes
    def set_mode(self, mode: int, with_pause: bool = False) -> bool:
        """Copter::set_mode: True when the vehicle is now in ``mode``."""
        if mode == self.mode:
            return True
        if mode not in SUPPORTED_MODES:
            self.text(MAV.MAV_SEVERITY_WARNING, f"No such mode {int(mode)}")
            return False
        ignore_checks = not self.armed
        if not ignore_checks and mode in REQUIRES_POSITION and not self.ekf_ready:
            self.text(MAV.MAV_SEVERITY_WARNING, f"Mode change to {mode_name(mode)} failed: requires position")
            return False
        if mode == RTL and not ignore_checks and self.home is None:
            self.text(MAV.MAV_SEVERITY_WARNING, "Mode change to RTL failed: init failed")
            return False
        self.spool_until = None  # exit_mode: a takeoff in progress is cancelled
        self.mode = mode
        self._enter_mode(with_pause)
        self.telemetry.send_now(MAV.MAVLINK_MSG_ID_HEARTBEAT)
        return True

    def _enter_mode(self, with_pause: bool) -> None:
        mode = self.mode
        if mode == GUIDED:
            self._guided_init()
        elif mode == LAND:
            self.land_pause_until = self.now + (LAND_PAUSE_S if with_pause else 0.0)
        elif mode == RTL:
            self.rtl_phase = "climb"
        if not self.flying:
            return
        if mode == GUIDED:
            self._hold(yaw_mode=self._default_yaw())
        elif mode == LOITER:
            self._hold(self._loiter_limits)
            self.ctl.t_vel[self.i, 2] = self._pilot_speed_down()  # throttle stick at minimum: descend
        elif mode == LAND:
            self._hold(self._loiter_limits)
        elif mode == BRAKE:
            self._hold(lambda: self._set_limits(self.p("WPNAV_SPEED") / 100, BRAKE_DECEL, self.p("WPNAV_SPEED_UP") / 100,
                                                self.p("WPNAV_SPEED_DN") / 100, self.p("WPNAV_ACCEL_Z") / 100))
        elif mode == RTL:
            self._rtl_start()
        elif mode == STABILIZE:
            self.ctl.set_idle(self.i)  # zero throttle: motors to idle, wherever it is

    def _loiter_limits(self) -> None:
        self._set_limits(self.p("LOIT_SPEED") / 100, self.p("LOIT_BRK_ACCEL") / 100, self.p("PILOT_SPEED_UP") / 100,
                         self._pilot_speed_down(), 2.5)

    def _set_mode_common(self, base_mode: int, custom_mode: int) -> int:
        """GCS_MAVLINK::_set_mode_common: only custom modes are understood."""
        if base_mode & MAV.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            return MAV.MAV_RESULT_ACCEPTED if self.set_mode(int(custom_mode)) else MAV.MAV_RESULT_FAILED
        return MAV.MAV_RESULT_DENIED

    # ================================================================== takeoff
    def do_user_takeoff(self, alt_above_home: float) -> bool:
        """Mode::do_user_takeoff: armed, landed, a mode that takes off, and upwards."""
        if not self.armed or not self.land_complete or self.mode not in USER_TAKEOFF:
            return False
        if alt_above_home <= self.altitude_above_home():
            return False
        self.g_sub = "takeoff"
        self.g_takeoff_alt = float(self.home_ned[2] - alt_above_home)  # NED down of the target
        self.g_takeoff_complete = False
        self.spool_until = self.now + max(self.p("MOT_SPOOL_TIME"), 0.0)
        return True

    def _liftoff(self) -> None:
        """The motors have spooled up: leave the ground under position control."""
        self.spool_until = None
        self.land_complete = False
        self._land_timer = 0.0
        c, i = self.ctl, self.i
        if self.g_sub == "takeoff":
            self._wpnav_limits()
            self._start_pva(C.H_VEL, C.V_POS)
            c.t_pos[i, 2] = self.g_takeoff_alt
            c.set_yaw(i, C.YAW_HOLD)
        elif self.g_sub == ANGLE:
            self._apply_angle(reinit=True)

    # ================================================================== guided
    def _guided_init(self) -> None:
        """ModeGuided::init: velocity control with zero velocity (stop and hold)."""
        self.g_sub = VELACCEL
        self.g_vel[:] = 0.0
        self.g_acc[:] = 0.0
        self.g_update = self.now

    def _guided_stop(self) -> None:
        """mode_guided.init(true): the input was refused; stop where you are."""
        self._guided_init()
        if self.flying:
            self._hold(yaw_mode=self._default_yaw())

    def _set_yaw_state(self, req: GuidedRequest) -> None:
        """ModeGuided::set_yaw_state."""
        c, i = self.ctl, self.i
        if req.use_yaw and req.yaw_relative:
            c.set_yaw(i, C.YAW_ANGLE, goal=c.att_tgt[i, 2] + req.yaw, slew=math.radians(self.p("ATC_SLEW_YAW") / 100))
        elif req.use_yaw and req.use_yaw_rate and req.yaw_rate != 0.0:
            c.set_yaw(i, C.YAW_RATE, goal=req.yaw, rate=req.yaw_rate, slew=self._yaw_slew())
        elif req.use_yaw:
            c.set_yaw(i, C.YAW_ANGLE, goal=req.yaw, slew=math.inf)
        elif req.use_yaw_rate:
            c.set_yaw(i, C.YAW_RATE, rate=req.yaw_rate, slew=self._yaw_slew())
        else:
            c.set_yaw(i, self._default_yaw())

    def _yaw_slew(self) -> float:
        """ATC_SLEW_YAW in rad/s: the fastest heading change asked of the attitude controller."""
        return math.radians(max(self.p("ATC_SLEW_YAW"), 500.0) / 100.0)

    def guided_request(self, req: GuidedRequest) -> None:
        """A decoded SET_POSITION_TARGET_* / SET_ATTITUDE_TARGET, already known to be for GUIDED."""
        if req.kind == STOP:
            self.counts["setpoint_refused"] += 1
            self._guided_stop()
            return
        if req.constrained_nan:
            self.internal_errors |= INTERNAL_ERROR_CONSTRAINING_NAN
            self.counts["setpoint_nan_constrained"] += 1
        if req.kind == ANGLE:
            self._guided_angle(req)
            return
        if req.kind in (POS, POSVELACCEL) and not self.within_fence(req.pos):
            self.counts["setpoint_outside_fence"] += 1  # set_destination() returns false: target kept
            return
        new_sub = req.kind != self.g_sub
        self.g_sub = req.kind
        self.g_update = self.now
        self.g_pos = req.pos.copy() if req.pos is not None else np.zeros(3)
        self.g_vel, self.g_acc = req.vel.copy(), req.acc.copy()
        if not self.flying or self.spool_until is not None:
            return  # ArduPilot keeps the target, but is_disarmed_or_landed(): the motors stay at idle
        c, i = self.ctl, self.i
        if new_sub or c.kind[i] != C.PVA:
            self._wpnav_limits()
            h, v = {POS: (C.H_POS, C.V_POS), VELACCEL: (C.H_VEL, C.V_VEL), ACCEL: (C.H_ACC, C.V_VEL),
                    POSVELACCEL: (C.H_POSVEL, C.V_POS)}[req.kind]
            self._start_pva(h, v)
        if req.kind in (POS, POSVELACCEL):
            c.t_pos[i] = self.g_pos
        c.t_vel[i] = self.g_vel
        c.t_acc[i] = self.g_acc
        self._set_yaw_state(req)

    def _guided_angle(self, req: GuidedRequest) -> None:
        self.g_sub = ANGLE
        self.g_update = self.now
        if req.quat is not None:
            self.g_angle = quaternion_to_euler(req.quat)
        else:
            self.g_angle = (0.0, 0.0, float(self.ctl.att_tgt[self.i, 2])) if self.ctl.kind[self.i] != C.ANGLE \
                else tuple(self.ctl.ang_goal[self.i])
        self.g_rates = req.body_rates.copy()
        self.g_climb = req.climb_rate
        self.g_thrust = req.thrust
        climbing = (req.thrust if req.thrust is not None else req.climb_rate) > 0
        if self.armed and self.land_complete and climbing and self.spool_until is None:
            self.spool_until = self.now + max(self.p("MOT_SPOOL_TIME"), 0.0)  # positive climb: take off
            return
        if self.flying and self.spool_until is None:
            self._apply_angle(reinit=self.ctl.kind[self.i] != C.ANGLE)

    def _apply_angle(self, reinit: bool) -> None:
        c, i = self.ctl, self.i
        if reinit:
            self._wpnav_limits()
            c.init_angle(i)
        c.ang_goal[i] = self.g_angle
        c.ang_rates[i] = self.g_rates
        up, dn = self.p("WPNAV_SPEED_UP") / 100, self.p("WPNAV_SPEED_DN") / 100
        c.t_vel[i, 2] = -min(max(self.g_climb, -dn), up)
        c.ang_thrust[i] = np.nan if self.g_thrust is None else self.g_thrust

    def _guided_timeout_check(self) -> None:
        timeout = max(self.p("GUID_TIMEOUT"), 0.1)
        if self.g_sub in (POS, "takeoff") or self.now - self.g_update <= timeout:
            return
        c, i = self.ctl, self.i
        if c.yaw_mode[i] == C.YAW_RATE:
            c.set_yaw(i, C.YAW_HOLD)
        if self.g_sub == ANGLE:
            if self.g_climb != 0.0 or any(self.g_rates) or self.g_angle[:2] != (0.0, 0.0) or self.g_thrust is not None:
                self.g_angle = (0.0, 0.0, float(c.att_tgt[i, 2]))
                self.g_rates = np.zeros(3)
                self.g_climb = 0.0
                self.g_thrust = None
                if self.flying and c.kind[i] == C.ANGLE:
                    self._apply_angle(reinit=False)
            return
        if self.g_vel.any() or self.g_acc.any():
            self.g_vel[:] = 0.0
            self.g_acc[:] = 0.0
            if self.flying and c.kind[i] == C.PVA:
                if self.g_sub == ACCEL:  # accel_control_run: zero velocity and acceleration targets
                    c.h_mode[i] = C.H_VEL
                c.t_vel[i] = 0.0
                c.t_acc[i] = 0.0

    # ================================================================== RTL / LAND
    def _rtl_start(self) -> None:
        """ModeRTL: climb to the return altitude (RTL_ALT, the cone, never lower), fly home, loiter, land."""
        cur = self.altitude_above_home()
        target = max(self.p("RTL_ALT") / 100.0, cur)
        slope = self.p("RTL_CONE_SLOPE")
        dist = float(np.hypot(*(self.position[:2] - self.home_ned[:2])))
        if slope > 0:
            target = max(cur, min(target, max(dist * slope, cur + RTL_ABS_MIN_CLIMB)))
        self.rtl_alt = target
        self.rtl_phase = "climb"
        speed = self.p("RTL_SPEED") / 100 if self.p("RTL_SPEED") > 0 else self.p("WPNAV_SPEED") / 100
        self._hold(lambda: self._set_limits(speed, self.p("WPNAV_ACCEL") / 100, self.p("WPNAV_SPEED_UP") / 100,
                                            self.p("WPNAV_SPEED_DN") / 100, self.p("WPNAV_ACCEL_Z") / 100))
        c, i = self.ctl, self.i
        c.v_mode[i] = C.V_POS
        c.t_pos[i, 2] = self.home_ned[2] - target

    def _rtl_run(self) -> None:
        c, i = self.ctl, self.i
        if self.rtl_phase == "climb":
            if abs(c.d_pos[i, 2] - c.t_pos[i, 2]) < 0.05 and abs(c.d_vel[i, 2]) < 0.05:
                self.rtl_phase = "return"
                c.h_mode[i] = C.H_POS
                c.t_pos[i, :2] = self.home_ned[:2]
        elif self.rtl_phase == "return":
            dist = float(np.hypot(*(self.position[:2] - self.home_ned[:2])))
            if dist < self.p("WPNAV_RADIUS") / 100 and float(np.hypot(*c.d_vel[i, :2])) < 0.1:
                self.rtl_phase = "loiter"
                self.rtl_loiter_start = self.now
        elif self.rtl_phase == "loiter":
            if self.now - self.rtl_loiter_start >= self.p("RTL_LOIT_TIME") / 1000.0:
                final = self.p("RTL_ALT_FINAL") / 100.0
                if 0 < final < self.altitude_above_home():
                    self.rtl_phase = "final"
                    c.t_pos[i, 2] = self.home_ned[2] - final
                else:
                    self.rtl_phase = "land"
                    c.v_mode[i] = C.V_VEL
        elif self.rtl_phase == "land":
            c.t_vel[i, 2] = self._land_descent_rate()

    def _land_descent_rate(self) -> float:
        """Mode::land_run_vertical_control: m/s down; LAND_SPEED below LAND_ALT_LOW, faster above."""
        alt = max(self.altitude_above_home(), 0.0)
        land_speed = abs(self.p("LAND_SPEED")) / 100
        high = self.p("LAND_SPEED_HIGH") / 100 if self.p("LAND_SPEED_HIGH") > 0 else self.p("WPNAV_SPEED_DN") / 100
        high = max(high, land_speed)
        alt_low = max(self.p("LAND_ALT_LOW"), 100) / 100
        if alt <= alt_low:
            return land_speed
        err = alt - alt_low
        kp, acc = self.p("PSC_POSZ_P"), self.p("WPNAV_ACCEL_Z") / 100
        lin = acc / (kp * kp)
        approach = math.sqrt(2 * acc * (err - lin / 2)) if err > lin else err * kp
        return min(high, land_speed + approach)

    # ================================================================== geofence
    def _fence_types(self) -> int:
        """The fences in force: FENCE_TYPE's max altitude and circle, once enabled and home is set."""
        if not int(self.p("FENCE_ENABLE")) or self.home is None:
            return 0
        return int(self.p("FENCE_TYPE")) & (FENCE_ALT_MAX | FENCE_CIRCLE)

    def within_fence(self, ned: np.ndarray) -> bool:
        """AC_Fence::check_destination_within_fence: not above FENCE_ALT_MAX (above home), not
        further than FENCE_RADIUS from home."""
        types = self._fence_types()
        if types & FENCE_ALT_MAX and self.home_ned[2] - ned[2] > self.p("FENCE_ALT_MAX"):
            return False
        if types & FENCE_CIRCLE and math.hypot(ned[0] - self.home_ned[0], ned[1] - self.home_ned[1]) > self.p("FENCE_RADIUS"):
            return False
        return True

    def _fence_check(self) -> None:
        """AC_Fence::check and Copter::fence_check: new breaches (a backup fence 20 m further out
        breaches again), then the FENCE_ACTION while armed."""
        types = self._fence_types()
        self.fence_breaches &= types
        if not types:
            return
        pos = self.position
        where = {FENCE_ALT_MAX: (self.altitude_above_home(), self.p("FENCE_ALT_MAX")),
                 FENCE_CIRCLE: (math.hypot(pos[0] - self.home_ned[0], pos[1] - self.home_ned[1]), self.p("FENCE_RADIUS"))}
        new, distance = 0, 0.0
        for kind, (value, limit) in where.items():
            if not types & kind:
                continue
            if value >= limit:
                backup = self._fence_backup[kind]
                if not self.fence_breaches & kind or (backup and value >= backup):
                    new |= kind
                    distance = max(distance, value - limit)
                    self._fence_backup[kind] = value + FENCE_BACKUP_DISTANCE
            elif self.fence_breaches & kind:
                self.fence_breaches &= ~kind
                self._fence_backup[kind] = 0.0
        if not new:
            return
        self.fence_breaches |= new
        self.fence_breach_count += 1
        if not self.armed:
            return
        names = [FENCE_NAMES[k] for k in (FENCE_ALT_MAX, FENCE_CIRCLE) if new & k]
        self.text(MAV.MAV_SEVERITY_NOTICE, " and ".join(names) + (" fences" if len(names) > 1 else " fence") + " breached")
        action = int(self.p("FENCE_ACTION"))
        if action == FENCE_REPORT_ONLY:
            return
        if self.land_complete:
            self.disarm(gcs=False)
        elif distance > FENCE_GIVE_UP_DISTANCE or action == FENCE_ALWAYS_LAND:
            self.set_mode(LAND)
        elif action == FENCE_BRAKE:
            if not self.set_mode(BRAKE):
                self.set_mode(LAND)
        elif not self.set_mode(RTL):  # RTL and land (1), and SmartRTL (3, 5) this vehicle does not have
            self.set_mode(LAND)

    # ================================================================== the 50 Hz loop
    def tick(self, now: float) -> None:
        """Timers, detectors and mode logic (ArduPilot's scheduler tasks), at simulated time ``now``."""
        dt = 0.0 if self._last_tick is None else now - self._last_tick
        self._last_tick = now
        self.now = now
        while self._boot_events and self._boot_events[0][0] <= now:
            getattr(self, self._boot_events.pop(0)[1])()
        self._prearm_display()
        if self.spool_until is not None and now >= self.spool_until:
            if self.flying or (self.armed and self.mode in USER_TAKEOFF):
                self._liftoff()
            else:
                self.spool_until = None
        if self.flying:
            if self.mode == GUIDED:
                self._guided_timeout_check()
                self._takeoff_check()
            elif self.mode == LOITER:
                if self._takeoff_check():  # the pilot's throttle (at its minimum) takes over: down
                    self.g_sub = VELACCEL
                    self.ctl.v_mode[self.i] = C.V_VEL
                    self.ctl.t_vel[self.i, 2] = self._pilot_speed_down()
            elif self.mode == LAND:
                self.ctl.t_vel[self.i, 2] = 0.0 if now < self.land_pause_until else self._land_descent_rate()
            elif self.mode == RTL:
                self._rtl_run()
        self._land_detector(dt)
        self._fence_check()
        if self.armed and self.land_complete and self.mode == LAND and self.spool_until is None:
            self.disarm(gcs=False)  # ModeLand::run: landed at ground idle disarms
        self._auto_disarm()
        self._gcs_failsafe_check()
        self._battery(dt)
        for _ in range(2):
            if self._param_queue:
                self._send_param(self._param_queue.pop(0))

    def _takeoff_check(self) -> bool:
        """True once, when a user takeoff reaches its altitude (auto_takeoff complete)."""
        if self.g_sub != "takeoff" or self.g_takeoff_complete:
            return False
        c, i = self.ctl, self.i
        if abs(c.d_pos[i, 2] - self.g_takeoff_alt) < 0.02 and abs(c.d_vel[i, 2]) < 0.05:
            self.g_takeoff_complete = True
            return True
        return False

    def _prearm_display(self) -> None:
        if self.now < self._next_prearm:
            return
        self._next_prearm += PREARM_DISPLAY_S
        if not self.armed:
            why = self._arming_failure(force=False)
            if why is not None and not why.endswith("not armable"):
                self.text(MAV.MAV_SEVERITY_CRITICAL, f"PreArm: {why}")

    def _land_detector(self, dt: float) -> None:
        """land_detector.cpp: 1 s on the ground without asking to climb means landed."""
        if not self.armed:
            self._set_land_complete(True)
            return
        if self.land_complete or self.spool_until is not None:
            return
        c, i = self.ctl, self.i
        climbing = c.kind[i] != C.IDLE and c.d_vel[i, 2] < -0.1
        if self.phys.on_ground[i] and not climbing:
            self._land_timer += dt
            if self._land_timer >= LAND_DETECTOR_TRIGGER_S:
                self._set_land_complete(True)
        else:
            self._land_timer = 0.0

    def _auto_disarm(self) -> None:
        """Copter::auto_disarm_check: landed with the throttle low for DISARM_DELAY seconds."""
        delay = int(self.p("DISARM_DELAY"))
        if not self.armed or delay <= 0 or not self.land_complete or self.spool_until is not None:
            self._auto_disarm_begin = self.now
            return
        if self.now - self._auto_disarm_begin >= min(delay, 127):
            self.disarm(gcs=False)

    def _gcs_failsafe_check(self) -> None:
        """Copter::failsafe_gcs_check."""
        if int(self.p("FS_GCS_ENABLE")) == FS_GCS_DISABLED or self.gcs_last_seen is None:
            return
        since = self.now - self.gcs_last_seen
        timeout = max(self.p("FS_GCS_TIMEOUT"), 0.0)
        if since < timeout and self.failsafe_gcs:
            self.failsafe_gcs = False
            self.text(MAV.MAV_SEVERITY_WARNING, "GCS Failsafe Cleared")
        elif since > timeout and not self.failsafe_gcs:
            self.failsafe_gcs = True
            self._gcs_failsafe_on()

    def _gcs_failsafe_on(self) -> None:
        """Copter::failsafe_gcs_on_event."""
        action = int(self.p("FS_GCS_ENABLE"))
        options = int(self.p("FS_OPTIONS"))
        landing = self.mode == LAND or (self.mode == RTL and self.rtl_phase == "land")
        if not self.armed:
            self.text(MAV.MAV_SEVERITY_WARNING, "GCS Failsafe")
            return
        if self.land_complete:
            self.disarm(gcs=False)
            self.text(MAV.MAV_SEVERITY_WARNING, "GCS Failsafe - Disarming")
            return
        if landing and options & FS_OPTION_CONTINUE_IF_LANDING:
            self.text(MAV.MAV_SEVERITY_WARNING, "GCS Failsafe - Continuing Landing")
            action = FS_GCS_LAND
        elif options & FS_OPTION_GCS_CONTINUE_IF_PILOT_CONTROL and self.mode not in AUTOPILOT_MODES:
            self.text(MAV.MAV_SEVERITY_WARNING, "GCS Failsafe - Continuing Pilot Control")
            return
        else:
            self.text(MAV.MAV_SEVERITY_WARNING, "GCS Failsafe")
        if action == FS_GCS_LAND:
            self.set_mode(LAND, with_pause=True)
        elif action == FS_GCS_BRAKE_OR_LAND:
            if not self.set_mode(BRAKE):
                self.set_mode(LAND, with_pause=True)
        elif not self.set_mode(RTL):  # RTL (1), and RTL for the SmartRTL/Auto actions this vehicle lacks
            self.set_mode(LAND, with_pause=True)

    def _battery(self, dt: float) -> None:
        """A 3S battery: current from thrust, capacity BATT_CAPACITY, sag with load."""
        if self.armed:
            frac = float(self.phys.thrust[self.i]) / (self.phys.air.thrust_max * self.phys.air.hover_thrust_fraction)
            self.batt_current = 1.0 + 11.0 * max(frac, 0.0) ** 1.5
        else:
            self.batt_current = 0.0
        self.batt_consumed_mah += self.batt_current * dt / 3.6
        remaining = self.battery_remaining() / 100.0
        self.batt_voltage = 3 * (3.6 + 0.6 * remaining) - 0.02 * self.batt_current

    def battery_remaining(self) -> int:
        cap = max(self.p("BATT_CAPACITY"), 1.0)
        return int(max(0.0, min(100.0, 100.0 * (1.0 - self.batt_consumed_mah / cap))))

    # ================================================================== incoming messages
    def handle(self, msg: Any, now: float) -> None:
        """A message from the link, at simulated time ``now``: routed, filtered and handled as
        GCS_MAVLINK::packetReceived does (what is not for this vehicle or not accepted is counted)."""
        kind = msg.get_type()
        if msg.get_msgId() == MAV.MAVLINK_MSG_ID_UNKNOWN:
            self.counts["unknown_message"] += 1
            return
        target = getattr(msg, "target_system", None)
        comp = getattr(msg, "target_component", None)
        if (target is not None and target not in (0, self.sysid)) or \
                (comp is not None and comp not in (0, MAV.MAV_COMP_ID_AUTOPILOT1)):
            self.counts["for_another_system"] += 1
            return
        src = msg.get_srcSystem()
        if int(self.p("SYSID_ENFORCE")) and src not in (self.sysid, int(self.p("SYSID_MYGCS"))) \
                and kind not in UNSIGNED_OK:
            self.counts["foreign_system"] += 1  # accept_packet(): SYSID_ENFORCE takes only SYSID_MYGCS
            return
        self.now = now
        self.heard_from_gcs = True
        handler = getattr(self, "_on_" + kind, None)
        if handler is None:
            self.counts["not_handled"] += 1
            return
        handler(msg)

    def _on_HEARTBEAT(self, msg: Any) -> None:
        if msg.get_srcSystem() == int(self.p("SYSID_MYGCS")):
            self.gcs_last_seen = self.now

    def _on_COMMAND_LONG(self, msg: Any) -> None:
        p = [msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7]
        frame = MAV.MAV_FRAME_GLOBAL_RELATIVE_ALT if msg.command == MAV.MAV_CMD_NAV_TAKEOFF else MAV.MAV_FRAME_GLOBAL
        self._ack(msg.command, self.command(int(msg.command), p, frame, msg), msg)

    def _on_COMMAND_INT(self, msg: Any) -> None:
        p = [msg.param1, msg.param2, msg.param3, msg.param4, msg.x, msg.y, msg.z]
        self._ack(msg.command, self.command(int(msg.command), p, int(msg.frame), msg, is_int=True), msg)

    def _on_SET_MODE(self, msg: Any) -> None:
        self._ack(MAV.MAVLINK_MSG_ID_SET_MODE, self._set_mode_common(int(msg.base_mode), int(msg.custom_mode)), msg)

    def _on_REQUEST_DATA_STREAM(self, msg: Any) -> None:
        self.telemetry.request_data_stream(int(msg.req_stream_id), int(msg.req_message_rate), int(msg.start_stop))

    def _on_PARAM_REQUEST_LIST(self, msg: Any) -> None:
        for line in (FIRMWARE, FRAME):
            self.text(MAV.MAV_SEVERITY_INFO, line)
        self._param_queue = list(range(len(self.params)))

    def _on_PARAM_REQUEST_READ(self, msg: Any) -> None:
        if msg.param_index >= 0:
            if msg.param_index < len(self.params):
                self._send_param(int(msg.param_index), msg.get_srcSystem())
            return
        name = _param_name(msg.param_id)
        if name in self.params:
            self._send_param(self.params.index(name), msg.get_srcSystem())

    def _on_PARAM_SET(self, msg: Any) -> None:
        name = _param_name(msg.param_id)
        if not self.params.set(name, float(msg.param_value)):
            return  # unknown or not a number: ArduPilot ignores it
        self.apply_params()
        self._send_param(self.params.index(name))

    def _send_param(self, index: int, target: int | None = None) -> None:
        name = self.params.names[index]
        self._send(MAV.MAVLink_param_value_message(name.encode(), float(self.params[name]), self.params.kind(name),
                                                   len(self.params), index), target)

    def _on_SET_POSITION_TARGET_LOCAL_NED(self, msg: Any) -> None:
        if self.mode == GUIDED:
            self.guided_request(decode_local_ned(msg, self.position.copy(), self.heading))
        else:
            self.counts["setpoint_not_guided"] += 1

    def _on_SET_POSITION_TARGET_GLOBAL_INT(self, msg: Any) -> None:
        if self.mode == GUIDED:
            self.guided_request(decode_global_int(msg, self.origin, self.home_altitude))
        else:
            self.counts["setpoint_not_guided"] += 1

    def _on_SET_ATTITUDE_TARGET(self, msg: Any) -> None:
        if self.mode != GUIDED:
            self.counts["setpoint_not_guided"] += 1
        else:
            thrust = bool(int(self.p("GUID_OPTIONS")) & GUID_OPTION_THRUST_AS_THRUST)
            self.guided_request(decode_attitude_target(msg, self.p("WPNAV_SPEED_UP") / 100,
                                                       self.p("WPNAV_SPEED_DN") / 100, thrust))

    def _on_SETUP_SIGNING(self, msg: Any) -> None:
        """GCS_Signing.cpp handle_setup_signing: a new key for this vehicle's links (all zeros and
        timestamp 0: signing off), only while disarmed. On a signed link it must itself be signed."""
        if self._setup_signing is None:
            self.counts["not_handled"] += 1
            return
        if self.armed:
            self.counts["setup_signing_refused"] += 1
            self.text(MAV.MAV_SEVERITY_WARNING, "ERROR: Won't setup signing when armed")
            return
        self._setup_signing(bytes(bytearray(msg.secret_key)), int(msg.initial_timestamp))

    def _on_TIMESYNC(self, msg: Any) -> None:
        if msg.tc1 == 0:
            self._send(MAV.MAVLink_timesync_message(int((self.unix_time0 + self.now) * 1e9), msg.ts1), msg.get_srcSystem())

    def _on_MISSION_REQUEST_LIST(self, msg: Any) -> None:
        mission_type = getattr(msg, "mission_type", 0)
        count = 1 if mission_type == MAV.MAV_MISSION_TYPE_MISSION and self.home is not None else 0
        self._send(MAV.MAVLink_mission_count_message(msg.get_srcSystem(), msg.get_srcComponent(), count, mission_type),
                   msg.get_srcSystem())

    def _on_MISSION_REQUEST_INT(self, msg: Any) -> None:
        if msg.seq != 0 or self.home is None or getattr(msg, "mission_type", 0) != MAV.MAV_MISSION_TYPE_MISSION:
            return
        lat, lon, alt = self.home
        self._send(MAV.MAVLink_mission_item_int_message(
            msg.get_srcSystem(), msg.get_srcComponent(), 0, MAV.MAV_FRAME_GLOBAL, MAV.MAV_CMD_NAV_WAYPOINT, 0, 1,
            0, 0, 0, 0, int(round(lat * 1e7)), int(round(lon * 1e7)), float(alt), MAV.MAV_MISSION_TYPE_MISSION),
            msg.get_srcSystem())

    _on_MISSION_REQUEST = _on_MISSION_REQUEST_INT

    # ================================================================== commands
    def command(self, cmd: int, p: list[float], frame: int, msg: Any, is_int: bool = False) -> int:
        """The MAV_RESULT for COMMAND_LONG / COMMAND_INT ``cmd`` with params ``p`` (x, y as given)."""
        R = MAV
        if cmd == R.MAV_CMD_COMPONENT_ARM_DISARM:
            if p[0] == 1.0:
                force = p[1] in (FORCE_ARM, FORCE_DISARM)
                return R.MAV_RESULT_ACCEPTED if self.arm(force) else R.MAV_RESULT_FAILED
            if p[0] == 0.0:
                return R.MAV_RESULT_ACCEPTED if self.disarm(force=p[1] == FORCE_DISARM) else R.MAV_RESULT_FAILED
            return R.MAV_RESULT_UNSUPPORTED
        if cmd == R.MAV_CMD_DO_SET_MODE:  # (uint8_t)param1, (uint32_t)param2 in ArduPilot
            base, custom = _integer(p[0], 0, 0xFF), _integer(p[1], 0, 0xFFFFFFFF)
            if base is None or custom is None:
                return R.MAV_RESULT_DENIED
            return self._set_mode_common(base, custom)
        if cmd == R.MAV_CMD_NAV_TAKEOFF:
            if frame not in (R.MAV_FRAME_GLOBAL_RELATIVE_ALT, R.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT):
                return R.MAV_RESULT_DENIED
            if _centimetres(p[6]) is None:  # NaN, infinite or beyond ArduPilot's int32 centimetres
                return R.MAV_RESULT_DENIED
            return R.MAV_RESULT_ACCEPTED if self.do_user_takeoff(float(p[6])) else R.MAV_RESULT_FAILED
        if cmd in (R.MAV_CMD_NAV_LAND, R.MAV_CMD_NAV_RETURN_TO_LAUNCH, R.MAV_CMD_NAV_LOITER_UNLIM):
            mode = {R.MAV_CMD_NAV_LAND: LAND, R.MAV_CMD_NAV_RETURN_TO_LAUNCH: RTL, R.MAV_CMD_NAV_LOITER_UNLIM: LOITER}[cmd]
            return R.MAV_RESULT_ACCEPTED if self.set_mode(mode) else R.MAV_RESULT_FAILED
        if cmd in (R.MAV_CMD_SET_MESSAGE_INTERVAL, R.MAV_CMD_GET_MESSAGE_INTERVAL, R.MAV_CMD_REQUEST_MESSAGE):
            msg_id = _integer(p[0], 0, 0xFFFFFF)
            interval = _integer(p[1], -0x80000000, 0x7FFFFFFF)
            if msg_id is None or (cmd == R.MAV_CMD_SET_MESSAGE_INTERVAL and interval is None):
                return R.MAV_RESULT_DENIED
            if cmd == R.MAV_CMD_SET_MESSAGE_INTERVAL:
                return self.telemetry.set_interval(msg_id, interval)
            if cmd == R.MAV_CMD_GET_MESSAGE_INTERVAL:
                self._send(MAV.MAVLink_message_interval_message(msg_id, self.telemetry.get_interval_us(msg_id)),
                           msg.get_srcSystem())
                return R.MAV_RESULT_ACCEPTED
            return R.MAV_RESULT_ACCEPTED if self.telemetry.send_now(msg_id, requested=True) else R.MAV_RESULT_FAILED
        if cmd == R.MAV_CMD_GET_HOME_POSITION:
            if self.home is None:
                return R.MAV_RESULT_FAILED
            self.telemetry.send_now(R.MAVLINK_MSG_ID_HOME_POSITION)
            self.telemetry.send_now(R.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN)
            return R.MAV_RESULT_ACCEPTED
        if cmd == R.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            if p[0] != 1.0:
                return R.MAV_RESULT_FAILED
            self.telemetry.send_now(R.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
            return R.MAV_RESULT_ACCEPTED
        if cmd == R.MAV_CMD_DO_CHANGE_SPEED:
            speed_type = _integer(p[0], 0, 0xFF)
            if speed_type is None or not math.isfinite(p[1]):
                return R.MAV_RESULT_DENIED
            return self._change_speed(speed_type, float(p[1]))
        if cmd == R.MAV_CMD_CONDITION_YAW:
            return self._condition_yaw(p)
        if cmd == R.MAV_CMD_DO_REPOSITION:
            return self._reposition(p, frame, is_int)
        return R.MAV_RESULT_UNSUPPORTED

    def _change_speed(self, speed_type: int, speed: float) -> int:
        if not speed > 0.0:
            return MAV.MAV_RESULT_DENIED
        if self.mode != GUIDED:
            return MAV.MAV_RESULT_FAILED
        c, i = self.ctl, self.i
        if speed_type in (MAV.SPEED_TYPE_AIRSPEED, MAV.SPEED_TYPE_GROUNDSPEED):
            c.vmax_xy[i] = speed
        elif speed_type == MAV.SPEED_TYPE_CLIMB_SPEED:
            c.vmax_up[i] = speed
        elif speed_type == MAV.SPEED_TYPE_DESCENT_SPEED:
            c.vmax_dn[i] = speed
        else:
            return MAV.MAV_RESULT_DENIED
        return MAV.MAV_RESULT_ACCEPTED

    def _condition_yaw(self, p: list[float]) -> int:
        angle, rate, direction, relative = p[0], p[1], p[2], p[3]
        if not (0.0 <= angle <= 360.0 and relative in (0.0, 1.0)):
            return MAV.MAV_RESULT_FAILED
        c, i = self.ctl, self.i
        goal = math.radians(angle)
        if relative:
            goal = c.att_tgt[i, 2] + (math.radians(angle) * (-1.0 if direction < 0 else 1.0))
        slew = math.radians(rate) if rate > 0 else math.radians(self.p("ATC_SLEW_YAW") / 100)
        c.set_yaw(i, C.YAW_ANGLE, goal=goal, slew=slew)
        return MAV.MAV_RESULT_ACCEPTED

    def _reposition(self, p: list[float], frame: int, is_int: bool) -> int:
        """MAV_CMD_DO_REPOSITION: fly to a location in GUIDED (param2 bit 0 allows the mode change)."""
        flags = _integer(p[1], -0x80000000, 0x7FFFFFFF)
        if flags is None or _centimetres(p[6]) is None:
            return MAV.MAV_RESULT_DENIED
        change_mode = flags & MAV.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE
        if self.mode != GUIDED and not change_mode:
            return MAV.MAV_RESULT_DENIED
        lat, lon = (p[4] * 1e-7, p[5] * 1e-7) if is_int else (p[4], p[5])
        if not (-90.0 <= lat <= 90.0 and -180.0 <= lon <= 180.0) or (lat == 0.0 and lon == 0.0):
            return MAV.MAV_RESULT_DENIED
        if frame in (MAV.MAV_FRAME_GLOBAL, MAV.MAV_FRAME_GLOBAL_INT):
            alt = float(p[6])
        elif frame in (MAV.MAV_FRAME_GLOBAL_RELATIVE_ALT, MAV.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT):
            alt = self.home_altitude + float(p[6])
        else:
            return MAV.MAV_RESULT_DENIED
        target = geodetic_offset_ned(lat, lon, alt, *self.origin)
        if not self.within_fence(target):
            return MAV.MAV_RESULT_FAILED  # ModeGuided::set_destination refuses it: a NAK
        if self.mode != GUIDED and not self.set_mode(GUIDED):
            return MAV.MAV_RESULT_FAILED
        self.guided_request(GuidedRequest(POS, pos=target))
        return MAV.MAV_RESULT_ACCEPTED

    # ================================================================== what telemetry reports
    def heartbeat_fields(self) -> tuple[int, int, int]:
        """(base_mode, custom_mode, system_status) as GCS_MAVLINK_Copter computes them."""
        if not self.booted:
            return (MAV.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED | MAV.MAV_MODE_FLAG_STABILIZE_ENABLED
                    | MAV.MAV_MODE_FLAG_GUIDED_ENABLED | MAV.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, self.mode, MAV.MAV_STATE_BOOT)
        base = MAV.MAV_MODE_FLAG_STABILIZE_ENABLED | MAV.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED | MAV.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        if self.mode in POSITION_CONTROL_MODES:
            base |= MAV.MAV_MODE_FLAG_GUIDED_ENABLED
        if self.armed:
            base |= MAV.MAV_MODE_FLAG_SAFETY_ARMED
        if self.failsafe_gcs or self.internal_errors:  # GCS_MAVLINK::system_status
            status = MAV.MAV_STATE_CRITICAL
        elif self.land_complete:
            status = MAV.MAV_STATE_STANDBY
        else:
            status = MAV.MAV_STATE_ACTIVE
        return base, self.mode, status

    def landed_state(self) -> int:
        if self.land_complete:
            return MAV.MAV_LANDED_STATE_ON_GROUND
        if self.mode == LAND or (self.mode == RTL and self.rtl_phase == "land"):
            return MAV.MAV_LANDED_STATE_LANDING
        if self.mode in USER_TAKEOFF and self.g_sub == "takeoff" and not self.g_takeoff_complete:
            return MAV.MAV_LANDED_STATE_TAKEOFF
        return MAV.MAV_LANDED_STATE_IN_AIR

    def position_target(self) -> tuple[int, np.ndarray, np.ndarray, np.ndarray] | None:
        """(type_mask, pos, vel, acc) of the guided target, as POSITION_TARGET_LOCAL_NED reports it."""
        if self.mode != GUIDED or self.g_sub == ANGLE:
            return None
        ign_v = MAV.POSITION_TARGET_TYPEMASK_VX_IGNORE | MAV.POSITION_TARGET_TYPEMASK_VY_IGNORE | MAV.POSITION_TARGET_TYPEMASK_VZ_IGNORE
        ign_p = MAV.POSITION_TARGET_TYPEMASK_X_IGNORE | MAV.POSITION_TARGET_TYPEMASK_Y_IGNORE | MAV.POSITION_TARGET_TYPEMASK_Z_IGNORE
        ign_a = MAV.POSITION_TARGET_TYPEMASK_AX_IGNORE | MAV.POSITION_TARGET_TYPEMASK_AY_IGNORE | MAV.POSITION_TARGET_TYPEMASK_AZ_IGNORE
        ign_y = MAV.POSITION_TARGET_TYPEMASK_YAW_IGNORE | MAV.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE
        zero = np.zeros(3)
        if self.g_sub == "takeoff":
            pos = self.position.copy()
            pos[2] = self.g_takeoff_alt
            return ign_v | ign_a | ign_y, pos, zero, zero
        if self.g_sub == POS:
            return ign_v | ign_a | ign_y, self.g_pos, zero, zero
        if self.g_sub == POSVELACCEL:
            return ign_y, self.g_pos, self.g_vel, self.g_acc
        if self.g_sub == VELACCEL:
            return ign_p | ign_y, zero, self.g_vel, self.g_acc
        return ign_p | ign_v | ign_y, zero, zero, self.g_acc


def _integer(value: float, low: int, high: int) -> int | None:
    """A command parameter as ArduPilot's C cast reads it (truncated toward zero), or None when
    it is NaN, infinite or outside ``low..high`` (where the cast is undefined)."""
    value = float(value)
    if not math.isfinite(value):
        return None
    number = int(value)
    return number if low <= number <= high else None


def _centimetres(metres: float) -> int | None:
    """An altitude in metres as ArduPilot's int32 centimetres, or None when it does not fit."""
    return _integer(float(metres) * 100.0 if math.isfinite(metres) else math.nan, -0x80000000, 0x7FFFFFFF)


def _param_name(raw: Any) -> str:
    if isinstance(raw, bytes):
        raw = raw.decode("ascii", "replace")
    return str(raw).split("\x00", 1)[0].strip()
