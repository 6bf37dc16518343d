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
        """Update every row's desired state, demand, attitude and thrust targets; then the airframe."""
        phys = self.phys
        pe, ve = phys.pos_est, phys.vel
        yaw_now = phys.att[:, 2]
        kind = self.kind
        pva = kind == PVA
        vert = pva | (kind == ANGLE)
        idle = kind == IDLE

        # ---- horizontal shaping (PVA rows)
        if pva.any():
            hm = self.h_mode
            posrows = pva & ((hm == H_POS) | (hm == H_POSVEL))
            self.t_pos[posrows, :2] += self.t_vel[posrows, :2] * dt
            kpa = self.jmax_xy / self.amax_xy
            e = self.t_pos[:, :2] - self.d_pos[:, :2]
            corr = limit_norm(sqrt_controller_2d(e, 0.5 * kpa, 0.5 * self.amax_xy, dt), self.vmax_xy)
            vcmd = np.where(posrows[:, None], corr + self.t_vel[:, :2], self.t_vel[:, :2])
            atgt = sqrt_controller_2d(vcmd - self.d_vel[:, :2], kpa, self.jmax_xy, dt) + self.t_acc[:, :2]
            accrows = pva & (hm == H_ACC)
            atgt[accrows] = self.t_acc[accrows, :2]
            atgt = limit_norm(atgt, self.amax_xy)
            da = limit_norm(atgt - self.d_acc[:, :2], self.jmax_xy * dt)
            new_acc = self.d_acc[:, :2] + da
            self.d_acc[pva, :2] = new_acc[pva]
            self.d_vel[pva, :2] += self.d_acc[pva, :2] * dt
            self.d_pos[pva, :2] += self.d_vel[pva, :2] * dt

        # ---- vertical shaping (PVA and ANGLE rows)
        if vert.any():
            kpz = self.jmax_z / self.amax_z
            posz = vert & (self.v_mode == V_POS)
            self.t_pos[posz, 2] += self.t_vel[posz, 2] * dt
            ez = self.t_pos[:, 2] - self.d_pos[:, 2]
            corr = _clip(sqrt_controller(ez, 0.5 * kpz, 0.5 * self.amax_z, dt), -self.vmax_up, self.vmax_dn)
            vcmd = np.where(posz, corr + self.t_vel[:, 2], self.t_vel[:, 2])
            atgt = sqrt_controller(vcmd - self.d_vel[:, 2], kpz, self.jmax_z, dt) + self.t_acc[:, 2]
            accz = pva & (self.h_mode == H_ACC)
            atgt[accz] = self.t_acc[accz, 2]
            atgt = _clip(atgt, -self.amax_z, self.amax_z)
            new_acc = self.d_acc[:, 2] + _clip(atgt - self.d_acc[:, 2], -self.jmax_z * dt, self.jmax_z * dt)
            self.d_acc[vert, 2] = new_acc[vert]
            self.d_vel[vert, 2] += self.d_acc[vert, 2] * dt
            self.d_pos[vert, 2] += self.d_vel[vert, 2] * dt

        # ---- tracking: position P + velocity PI -> acceleration demand
        a_dem = np.zeros((self.n, 3))
        ep = self.d_pos[:, :2] - pe[:, :2]
        ep_lim = limit_norm(ep, POS_ERROR_MAX_XY)
        self.d_pos[pva, :2] = pe[pva, :2] + ep_lim[pva]
        ev = self.d_vel[:, :2] + self.kp_xy[:, None] * ep_lim - ve[:, :2]
        self.i_xy[pva] = limit_norm(self.i_xy + self.ki_xy[:, None] * ev * dt, VEL_I_MAX_XY)[pva]
        self.i_xy[~pva] = 0.0
        a_dem[:, :2] = np.where(pva[:, None], self.d_acc[:, :2] + self.kv_xy[:, None] * ev + self.i_xy, 0.0)

        epz = _clip(self.d_pos[:, 2] - pe[:, 2], -POS_ERROR_MAX_Z, POS_ERROR_MAX_Z)
        self.d_pos[vert, 2] = pe[vert, 2] + epz[vert]
        evz = self.d_vel[:, 2] + self.kp_z * epz - ve[:, 2]
        self.i_z = np.where(vert, _clip(self.i_z + self.ki_z * evz * dt, -VEL_I_MAX_Z, VEL_I_MAX_Z), 0.0)
        a_dem[:, 2] = np.where(vert, self.d_acc[:, 2] + self.kv_z * evz + self.i_z, 0.0)
        self.a_dem = a_dem

        # ---- yaw goal per behaviour (PVA rows); ANGLE rows take theirs from the attitude target
        rate_rows = self.yaw_mode == YAW_RATE
        self.yaw_goal[rate_rows] = wrap_pi(self.yaw_goal[rate_rows] + self.yaw_rate_goal[rate_rows] * dt)
        travel = pva & (self.yaw_mode == YAW_TRAVEL)
        if travel.any():
            sp = np.hypot(self.d_vel[:, 0], self.d_vel[:, 1])
            moving = travel & (sp > 0.05 * self.vmax_xy)
            self.yaw_goal[moving] = np.arctan2(self.d_vel[moving, 1], self.d_vel[moving, 0])

        # ---- lean angles from the horizontal demand, in the heading frame
        g_eff = GRAVITY - a_dem[:, 2]
        g_lean = np.maximum(g_eff, 0.2 * GRAVITY)
        a_h = limit_norm(a_dem[:, :2], g_lean * np.tan(self.angle_max))
        heading = self.att_tgt[:, 2]
        ch, sh = np.cos(heading), np.sin(heading)
        a_fwd = a_h[:, 0] * ch + a_h[:, 1] * sh
        a_rgt = -a_h[:, 0] * sh + a_h[:, 1] * ch
        pitch = np.arctan2(-a_fwd, g_lean)
        roll = np.arctan2(a_rgt * np.cos(pitch), g_lean)
        goal = np.stack([roll, pitch, self.yaw_goal], axis=1)

        angle_rows = kind == ANGLE
        if angle_rows.any():
            # the target attitude turns at the given body rates (feed-forward, or rates alone)
            self.ang_goal[angle_rows] += self.ang_rates[angle_rows] * dt
            self.ang_goal[:, 2] = wrap_pi(self.ang_goal[:, 2])
            goal[angle_rows] = self.ang_goal[angle_rows]
        goal[idle, 0:2] = 0.0
        goal[idle, 2] = yaw_now[idle]
        # total tilt within ANGLE_MAX
        tilt = np.arccos(_clip(np.cos(goal[:, 0]) * np.cos(goal[:, 1]), -1.0, 1.0))
        over = tilt > self.angle_max
        if over.any():
            goal[over, :2] *= (self.angle_max[over] / tilt[over])[:, None]

        # ---- attitude input shaping (ATC_INPUT_TC, ATC_ACCEL_*_MAX, yaw slew)
        err = wrap_pi(goal - self.att_tgt)
        k = 1.0 / self.input_tc
        rate = np.empty((self.n, 3))
        rate[:, 0] = sqrt_controller(err[:, 0], k, self.accel_rp_max, dt)
        rate[:, 1] = sqrt_controller(err[:, 1], k, self.accel_rp_max, dt)
        rate[:, 2] = sqrt_controller(err[:, 2], k, self.accel_y_max, dt)
        slew = np.where(rate_rows, np.maximum(self.yaw_slew, np.abs(self.yaw_rate_goal)), self.yaw_slew)
        slew = np.where(angle_rows, np.inf, slew)
        rate[:, 2] = _clip(rate[:, 2], -slew, slew)
        self.att_tgt = self.att_tgt + rate * dt
        self.att_tgt[:, 2] = wrap_pi(self.att_tgt[:, 2])
        self.att_tgt[idle] = np.stack([np.zeros(idle.sum()), np.zeros(idle.sum()), yaw_now[idle]], axis=1)
        rate[idle] = 0.0
        self.att_tgt_rate = rate

        # ---- collective thrust with angle boost
        tmax = phys.air.thrust_max
        tilt_now = np.maximum(np.cos(phys.att[:, 0]) * np.cos(phys.att[:, 1]), 0.5)
        thrust = np.maximum(g_eff, 0.0) / tilt_now
        t_min = throttle_to_thrust(self.spin_min, self.expo) * tmax
        thrust = _clip(thrust, t_min, tmax)
        raw = angle_rows & ~np.isnan(self.ang_thrust)
        if raw.any():
            thrust[raw] = throttle_to_thrust(_clip(self.ang_thrust[raw], 0.0, 1.0), self.expo) * tmax
        idle_thrust = throttle_to_thrust(self.spin_arm, self.expo) * tmax
        thrust[idle] = np.where(self.armed[idle], idle_thrust, 0.0)
        self.thrust_cmd = thrust

        phys.step(dt, self.att_tgt, thrust)

    def throttle(self) -> np.ndarray:
        """Each row's throttle (0..1) as a ground station sees it (VFR_HUD.throttle)."""
        return thrust_to_throttle(self.phys.thrust / self.phys.air.thrust_max, self.expo)
