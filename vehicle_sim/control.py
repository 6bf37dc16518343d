"""The autopilot's onboard controllers for the whole fleet, as arrays (ArduPilot AC_PosControl style).

Per vehicle, a *target* (position, velocity and/or acceleration, in NED metres from the
vehicle's origin, plus a yaw behaviour) is turned into a *desired* kinematic state by ArduPilot's
jerk-limited shaping (``shape_pos_vel_accel``: a square-root position controller with
``KPv = 0.5 jerk/accel`` limited to the mode's speed, then ``shape_vel_accel`` with
``KPa = jerk/accel`` limited to the mode's acceleration, then the acceleration slewed at the jerk
limit). The desired state is tracked by position P + velocity PI loops (PSC_POSXY_P,
PSC_VELXY_P/I, PSC_POSZ_P, PSC_VELZ_P) whose acceleration demand becomes a lean angle (limited by
ANGLE_MAX) and a collective thrust with ArduPilot's angle boost. Lean and yaw targets are shaped
with ATC_INPUT_TC and the ATC_ACCEL_*_MAX limits before the airframe (see ``physics``) follows.

Rows run one of three kinds: ``IDLE`` (on the ground or motors at idle: level, thrust at
MOT_SPIN_ARM if armed, else none), ``PVA`` (position/velocity/acceleration control) and
``ANGLE`` (an attitude target with a climb rate, or a raw thrust).
"""

from __future__ import annotations

import math

import numpy as np

from .physics import GRAVITY, FleetPhysics, wrap_pi

IDLE, PVA, ANGLE = 0, 1, 2
H_POS, H_VEL, H_ACC, H_POSVEL = 0, 1, 2, 3
V_POS, V_VEL = 0, 1
YAW_HOLD, YAW_ANGLE, YAW_RATE, YAW_TRAVEL = 0, 1, 2, 3

POS_ERROR_MAX_XY = 2.0   # m, the desired position is kept this close to the estimate
POS_ERROR_MAX_Z = 1.0
VEL_I_MAX_XY = 5.0       # m/s^2
VEL_I_MAX_Z = 3.0


def _clip(x, lo, hi):
    return np.minimum(np.maximum(x, lo), hi)


def sqrt_controller(err: np.ndarray, p: np.ndarray, limit: np.ndarray, dt: float) -> np.ndarray:
    """ArduPilot's sqrt_controller for scalars per row: P near zero, sqrt beyond, never overshooting in dt."""
    a = np.abs(err)
    lin = limit / (p * p)
    out = np.where(a > lin, np.copysign(np.sqrt(2.0 * limit * np.maximum(a - 0.5 * lin, 0.0)), err), err * p)
    a = a / dt
    return _clip(out, -a, a)


def sqrt_controller_2d(err: np.ndarray, p: np.ndarray, limit: np.ndarray, dt: float) -> np.ndarray:
    """The same on the length of 2-D vectors (N, 2), keeping their direction."""
    length = np.hypot(err[:, 0], err[:, 1])
    lin = limit / (p * p)
    mag = np.where(length > lin, np.sqrt(2.0 * limit * np.maximum(length - 0.5 * lin, 0.0)), length * p)
    mag = np.minimum(mag, length / dt)
    scale = mag / np.maximum(length, 1e-12)
    return err * scale[:, None]


def limit_norm(v: np.ndarray, limit: np.ndarray | float) -> np.ndarray:
    """Rows of 2-D vectors ``v`` (N, 2) scaled down to at most ``limit`` long."""
    length = np.hypot(v[:, 0], v[:, 1])
    scale = np.minimum(1.0, limit / np.maximum(length, 1e-12))
    return v * scale[:, None]


def throttle_to_thrust(throttle: np.ndarray, expo: float) -> np.ndarray:
    """Fraction of full thrust at ``throttle`` (0..1) with ArduPilot's MOT_THST_EXPO curve."""
    u = _clip(throttle, 0.0, 1.0)
    return (1.0 - expo) * u + expo * u * u


def thrust_to_throttle(fraction: np.ndarray, expo: float) -> np.ndarray:
    """Inverse of :func:`throttle_to_thrust`."""
    f = _clip(fraction, 0.0, 1.0)
    if expo <= 0.0:
        return f
    return (-(1.0 - expo) + np.sqrt((1.0 - expo) ** 2 + 4.0 * expo * f)) / (2.0 * expo)


class FleetControl:
    """Targets, shaped desired states and controller memory of every vehicle."""

    def __init__(self, phys: FleetPhysics, expo: float = 0.65, spin_arm: float = 0.10, spin_min: float = 0.15) -> None:
        n = phys.n
        self.phys = phys
        self.n = n
        self.expo = expo
        self.spin_arm, self.spin_min = spin_arm, spin_min
        self.kind = np.zeros(n, dtype=np.int8)
        self.armed = np.zeros(n, dtype=bool)
        self.h_mode = np.zeros(n, dtype=np.int8)
        self.v_mode = np.zeros(n, dtype=np.int8)
        self.t_pos, self.t_vel, self.t_acc = np.zeros((n, 3)), np.zeros((n, 3)), np.zeros((n, 3))
        self.d_pos, self.d_vel, self.d_acc = np.zeros((n, 3)), np.zeros((n, 3)), np.zeros((n, 3))
        self.i_xy, self.i_z = np.zeros((n, 2)), np.zeros(n)
        self.a_dem = np.zeros((n, 3))
        # limits (SI units) and gains, set from parameters by the autopilot
        self.vmax_xy, self.amax_xy, self.jmax_xy = np.full(n, 10.0), np.full(n, 2.5), np.full(n, 5.0)
        self.vmax_up, self.vmax_dn, self.amax_z, self.jmax_z = np.full(n, 2.5), np.full(n, 1.5), np.full(n, 1.0), np.full(n, 5.0)
        self.angle_max = np.full(n, math.radians(30.0))
        self.kp_xy, self.kv_xy, self.ki_xy = np.full(n, 1.0), np.full(n, 2.0), np.full(n, 1.0)
        self.kp_z, self.kv_z, self.ki_z = np.full(n, 1.0), np.full(n, 5.0), np.full(n, 1.0)
        self.input_tc = np.full(n, 0.15)
        self.accel_rp_max = np.full(n, math.radians(1100.0))
        self.accel_y_max = np.full(n, math.radians(270.0))
        self.yaw_slew = np.full(n, math.radians(60.0))
        # yaw
        self.yaw_mode = np.zeros(n, dtype=np.int8)
        self.yaw_goal = phys.att[:, 2].copy()
        self.yaw_rate_goal = np.zeros(n)
        # angle mode targets
        self.ang_goal = np.zeros((n, 3))
        self.ang_rates = np.zeros((n, 3))
        self.ang_thrust = np.full(n, np.nan)
        # shaped attitude targets (what the rate loop is asked to follow) and their rates
        self.att_tgt = phys.att.copy()
        self.att_tgt_rate = np.zeros((n, 3))
        self.thrust_cmd = np.zeros(n)

    # ------------------------------------------------------------------ per-row setup
    def set_idle(self, i: int) -> None:
        """Row ``i`` on the ground or at idle: no position control, level, yaw target reset."""
        self.kind[i] = IDLE
        self.yaw_mode[i] = YAW_HOLD
        self.yaw_goal[i] = self.phys.att[i, 2]

    def init_pva(self, i: int) -> None:
        """Start position control of row ``i`` from where it is (ArduPilot's init_*_controller)."""
        phys = self.phys
        self.d_pos[i] = phys.pos_est[i]
        self.d_vel[i] = phys.vel[i]
        self.d_acc[i] = 0.0
        self.t_pos[i] = phys.pos_est[i]
        self.t_vel[i] = 0.0
        self.t_acc[i] = 0.0
        self.i_xy[i] = 0.0
        if self.kind[i] != ANGLE:
            self.i_z[i] = 0.0
        self.kind[i] = PVA

    def init_angle(self, i: int) -> None:
        """Start attitude control of row ``i`` (vertical speed held at 0 until told otherwise)."""
        if self.kind[i] != PVA:
            self.d_pos[i, 2] = self.phys.pos_est[i, 2]
            self.d_vel[i, 2] = self.phys.vel[i, 2]
            self.d_acc[i, 2] = 0.0
            self.i_z[i] = 0.0
        self.kind[i] = ANGLE
        self.v_mode[i] = V_VEL
        self.t_vel[i, 2] = 0.0
        self.t_acc[i, 2] = 0.0
        self.ang_goal[i] = (0.0, 0.0, self.att_tgt[i, 2])
        self.ang_rates[i] = 0.0
        self.ang_thrust[i] = np.nan

    def set_yaw(self, i: int, mode: int, goal: float | None = None, rate: float = 0.0, slew: float | None = None) -> None:
        """Yaw behaviour of row ``i``: hold, turn to ``goal`` (rad), turn at ``rate`` (rad/s), or face travel."""
        self.yaw_mode[i] = mode
        if mode == YAW_HOLD:
            self.yaw_goal[i] = self.att_tgt[i, 2]
        elif goal is not None:
            self.yaw_goal[i] = float(wrap_pi(goal))
        self.yaw_rate_goal[i] = rate
        self.yaw_slew[i] = math.radians(60.0) if slew is None or slew <= 0 else slew

    # ------------------------------------------------------------------ the loop
    def step(self, dt: float) -> None:
        """Update every row's desired state, demand, attitude and thrust targets; then the airframe.

        Every row is computed and the kinds are applied as masks (cheaper than indexing for the
        small fleets this runs; the desired state of an IDLE row is reset when it starts again)."""
        phys = self.phys
        pe, ve = phys.pos_est, phys.vel
        yaw_now = phys.att[:, 2]
        kind = self.kind
        pva = kind == PVA
        idle = kind == IDLE
        angle_rows = kind == ANGLE
        fp = pva.astype(float)
        fv = 1.0 - idle.astype(float)
        hm = self.h_mode
        posxy = ((hm == H_POS) | (hm == H_POSVEL)).astype(float)
        accrows = pva & (hm == H_ACC)
        posz = (self.v_mode == V_POS).astype(float)
        tp, tv, ta = self.t_pos, self.t_vel, self.t_acc
        dp, dv, da = self.d_pos, self.d_vel, self.d_acc

        # ---- shaping of the desired state: horizontal (2-D, WPNAV limits) ...
        tp[:, :2] += tv[:, :2] * (dt * posxy)[:, None]
        kpa = self.jmax_xy / self.amax_xy
        corr = limit_norm(sqrt_controller_2d(tp[:, :2] - dp[:, :2], 0.5 * kpa, 0.5 * self.amax_xy, dt), self.vmax_xy)
        vcmd = tv[:, :2] + corr * posxy[:, None]
        atgt = sqrt_controller_2d(vcmd - dv[:, :2], kpa, self.jmax_xy, dt) + ta[:, :2]
        atgt = limit_norm(np.where(accrows[:, None], ta[:, :2], atgt), self.amax_xy)
        da[:, :2] += limit_norm(atgt - da[:, :2], self.jmax_xy * dt)
        dv[:, :2] += da[:, :2] * dt
        dp[:, :2] += dv[:, :2] * dt
        # ... and vertical (speed up / down limits)
        tp[:, 2] += tv[:, 2] * dt * posz
        kpz = self.jmax_z / self.amax_z
        corr_z = _clip(sqrt_controller(tp[:, 2] - dp[:, 2], 0.5 * kpz, 0.5 * self.amax_z, dt), -self.vmax_up, self.vmax_dn)
        atgt_z = sqrt_controller(tv[:, 2] + corr_z * posz - dv[:, 2], kpz, self.jmax_z, dt) + ta[:, 2]
        atgt_z = _clip(np.where(accrows, ta[:, 2], atgt_z), -self.amax_z, self.amax_z)
        jz = self.jmax_z * dt
        da[:, 2] += _clip(atgt_z - da[:, 2], -jz, jz)
        dv[:, 2] += da[:, 2] * dt
        dp[:, 2] += dv[:, 2] * dt

        # ---- tracking: position P + velocity PI -> acceleration demand
        ep = limit_norm(dp[:, :2] - pe[:, :2], POS_ERROR_MAX_XY)
        dp[:, :2] = pe[:, :2] + ep
        ev = dv[:, :2] + self.kp_xy[:, None] * ep - ve[:, :2]
        self.i_xy = limit_norm(self.i_xy + self.ki_xy[:, None] * ev * dt, VEL_I_MAX_XY) * fp[:, None]
        a_xy = (da[:, :2] + self.kv_xy[:, None] * ev + self.i_xy) * fp[:, None]
        epz = _clip(dp[:, 2] - pe[:, 2], -POS_ERROR_MAX_Z, POS_ERROR_MAX_Z)
        dp[:, 2] = pe[:, 2] + epz
        evz = dv[:, 2] + self.kp_z * epz - ve[:, 2]
        self.i_z = _clip(self.i_z + self.ki_z * evz * dt, -VEL_I_MAX_Z, VEL_I_MAX_Z) * fv
        a_z = (da[:, 2] + self.kv_z * evz + self.i_z) * fv
        self.a_dem = np.column_stack([a_xy, a_z])

        # ---- yaw goal: turn at a rate (at most the yaw slew, ATC_SLEW_YAW, as AC_AttitudeControl
        # constrains a heading rate), or face the desired velocity when moving (> 5 % of max speed)
        rate_rows = self.yaw_mode == YAW_RATE
        yaw_rate = _clip(self.yaw_rate_goal, -self.yaw_slew, self.yaw_slew)
        self.yaw_goal = wrap_pi(self.yaw_goal + yaw_rate * (dt * rate_rows))
        moving = pva & (self.yaw_mode == YAW_TRAVEL) & (np.hypot(dv[:, 0], dv[:, 1]) > 0.05 * self.vmax_xy)
        self.yaw_goal = np.where(moving, np.arctan2(dv[:, 1], dv[:, 0]), self.yaw_goal)

        # ---- lean angles from the horizontal demand, in the heading frame
        g_eff = GRAVITY - a_z
        g_lean = np.maximum(g_eff, 0.2 * GRAVITY)
        a_h = limit_norm(a_xy, g_lean * np.tan(self.angle_max))
        heading = self.att_tgt[:, 2]
        ch, sh = np.cos(heading), np.sin(heading)
        pitch = np.arctan2(-(a_h[:, 0] * ch + a_h[:, 1] * sh), g_lean)
        roll = np.arctan2((a_h[:, 1] * ch - a_h[:, 0] * sh) * np.cos(pitch), g_lean)
        goal = np.column_stack([roll, pitch, self.yaw_goal])
        # ANGLE rows: the target attitude, turning at the given body rates (feed-forward, or rates alone)
        self.ang_goal += self.ang_rates * (dt * angle_rows)[:, None]
        self.ang_goal[:, 2] = wrap_pi(self.ang_goal[:, 2])
        # ModeGuided::angle_control_run: the requested roll and pitch scaled so that their norm is at
        # most ANGLE_MAX (any attitude may be asked for, an upside-down one included)
        req = self.ang_goal[:, :2] * np.minimum(1.0, self.angle_max / np.maximum(np.hypot(
            self.ang_goal[:, 0], self.ang_goal[:, 1]), 1e-9))[:, None]
        goal = np.where(angle_rows[:, None], np.column_stack([req, self.ang_goal[:, 2]]), goal)
        level_now = np.column_stack([np.zeros(self.n), np.zeros(self.n), yaw_now])
        goal = np.where(idle[:, None], level_now, goal)
        tilt = np.arccos(_clip(np.cos(goal[:, 0]) * np.cos(goal[:, 1]), -1.0, 1.0))
        goal[:, :2] *= np.minimum(1.0, self.angle_max / np.maximum(tilt, 1e-9))[:, None]

        # ---- attitude input shaping (ATC_INPUT_TC, ATC_ACCEL_*_MAX, yaw slew)
        err = wrap_pi(goal - self.att_tgt)
        k = (1.0 / self.input_tc)[:, None]
        limits = np.column_stack([self.accel_rp_max, self.accel_rp_max, self.accel_y_max])
        rate = sqrt_controller(err, k, limits, dt)
        slew = np.where(angle_rows, np.inf, self.yaw_slew)
        rate[:, 2] = _clip(rate[:, 2], -slew, slew)
        att = self.att_tgt + rate * dt
        att[:, 2] = wrap_pi(att[:, 2])
        self.att_tgt = np.where(idle[:, None], level_now, att)
        self.att_tgt_rate = rate * fv[:, None]

        # ---- collective thrust with angle boost (idle: MOT_SPIN_ARM when armed, nothing disarmed)
        tmax = phys.air.thrust_max
        tilt_now = np.maximum(np.cos(phys.att[:, 0]) * np.cos(phys.att[:, 1]), 0.5)
        thrust = _clip(np.maximum(g_eff, 0.0) / tilt_now, throttle_to_thrust(self.spin_min, self.expo) * tmax, tmax)
        raw = angle_rows & ~np.isnan(self.ang_thrust)
        if raw.any():
            thrust = np.where(raw, throttle_to_thrust(np.nan_to_num(self.ang_thrust), self.expo) * tmax, thrust)
        idle_thrust = np.where(self.armed, throttle_to_thrust(self.spin_arm, self.expo) * tmax, 0.0)
        self.thrust_cmd = np.where(idle, idle_thrust, thrust)

        phys.step(dt, self.att_tgt, self.thrust_cmd)

    def throttle(self) -> np.ndarray:
        """Each row's throttle (0..1) as a ground station sees it (VFR_HUD.throttle)."""
        return thrust_to_throttle(self.phys.thrust / self.phys.air.thrust_max, self.expo)
