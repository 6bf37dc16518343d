"""A simulated vehicle under bad input: never a crash, a hang or a change of state; counted.

* Property-based (hypothesis, derandomized: the same examples every run): random bytes, bytes
  that start like MAVLink, mutated real frames (bit flips, cuts, insertions, wrong lengths and
  flags, unknown ids) and valid frames from systems that are not the ground station, thrown at a
  flying vehicle's socket: its true state (SimulatedFleet.vehicle_state) does not change, its
  route to the ground station does not move, and what it counts equals what a fresh decoder
  finds in the same datagrams. Random messages of every kind the vehicle handles, with NaN,
  infinite and huge fields, thrown at its message handler: no exception, every command answered
  by one COMMAND_ACK, every state variable finite and the lean within ANGLE_MAX afterwards.
* A flood (30 000 datagrams from another process) at one vehicle: it and its neighbour keep
  their heartbeat and stream schedule in simulated time, the flooded one counts every datagram
  it read and stays as it was, and answers a command right after.
* Out-of-range values, each test naming what ArduPilot does (refused with which ACK, or clamped
  to what) and what the simulator does where ArduPilot's behaviour is undefined; the geofence.
"""

from __future__ import annotations

import copy
import math
import subprocess
import sys
import time
from collections import Counter

import numpy as np
import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from mavlink_bridge.dialect import (BRAKE, GUIDED, LAND, LOITER, MASK_POSITION, MASK_VELOCITY, MASK_VELOCITY_YAW,
                                    MASK_VELOCITY_YAW_RATE, MAV, RTL, STABILIZE, new_codec)
from mavlink_bridge.link import Link
from vehicle_sim.autopilot import Autopilot
from vehicle_sim.control import FleetControl
from vehicle_sim.fleet import SimulatedFleet
from vehicle_sim.homes import Home, homes_on_line
from vehicle_sim.physics import FleetPhysics
from vehicle_sim.probe import Probe
from vehicle_sim.setpoints import euler_to_quaternion

R = MAV
ACCEPTED, DENIED, FAILED, UNSUPPORTED = (R.MAV_RESULT_ACCEPTED, R.MAV_RESULT_DENIED, R.MAV_RESULT_FAILED,
                                        R.MAV_RESULT_UNSUPPORTED)
RESULTS = {R.MAV_RESULT_ACCEPTED, R.MAV_RESULT_TEMPORARILY_REJECTED, R.MAV_RESULT_DENIED, R.MAV_RESULT_UNSUPPORTED,
           R.MAV_RESULT_FAILED, R.MAV_RESULT_IN_PROGRESS}
CUSTOM = R.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
NAN, INF = math.nan, math.inf
GCS = new_codec(255, 190)
HOME = Home(-35.363261, 149.165230, 584.0)
ANGLE_MAX = math.radians(30.0)


# ====================================================================== a vehicle on its own


class Vehicle:
    """One Autopilot with its controller and airframe, run on a simulated clock by the test
    (no sockets, no threads): the fleet loop's physics at 100 Hz, the autopilot at 50 Hz."""

    def __init__(self, params: dict[str, float] | None = None) -> None:
        self.phys = FleetPhysics(1, yaw0=np.zeros(1))
        self.ctl = FleetControl(self.phys)
        self.sent: list = []
        self.ap = Autopilot(0, 1, HOME, self.ctl, arm_delay=0.5, send=self._send, params=params, unix_time0=0.0)
        self.t = 0.0
        self.steps = 0

    def _send(self, msg, target=None) -> None:
        self.sent.append(msg)

    def run(self, seconds: float) -> None:
        for _ in range(int(round(seconds * 100))):
            self.ctl.step(0.01)
            self.t += 0.01
            self.steps += 1
            self.ap.now = self.t
            if self.steps % 2 == 0:
                self.ap.tick(self.t)
            self.ap.telemetry.due(self.t)

    def deliver(self, msg) -> None:
        """``msg`` as it would arrive: packed by a ground station (float32 on the wire), decoded."""
        decoded = new_codec(1, 1).parse_buffer(msg.pack(GCS))
        assert decoded and decoded[0].get_type() == msg.get_type()
        self.ap.handle(decoded[0], self.t)

    def command(self, cmd: int, *params: float, frame: int | None = None, x: int = 0, y: int = 0) -> int:
        """COMMAND_LONG (or COMMAND_INT with ``frame``); the result of its one COMMAND_ACK."""
        mark = len(self.sent)
        p = [float(v) for v in params] + [0.0] * (7 - len(params))
        if frame is None:
            self.deliver(R.MAVLink_command_long_message(1, 1, cmd, 0, *p))
        else:
            self.deliver(R.MAVLink_command_int_message(1, 1, frame, cmd, 0, 0, *p[:4], x, y, p[6]))
        acks = [m for m in self.sent[mark:] if m.get_type() == "COMMAND_ACK"]
        assert len(acks) == 1 and acks[0].command == cmd
        return acks[0].result

    def setpoint(self, mask: int, pos=(0.0, 0.0, 0.0), vel=(0.0, 0.0, 0.0), acc=(0.0, 0.0, 0.0), yaw: float = 0.0,
                 yaw_rate: float = 0.0, frame: int = R.MAV_FRAME_LOCAL_NED) -> None:
        self.deliver(R.MAVLink_set_position_target_local_ned_message(0, 1, 1, frame, mask, *pos, *vel, *acc, yaw, yaw_rate))

    def attitude(self, q, thrust: float, mask: int = 7, rates=(0.0, 0.0, 0.0)) -> None:
        self.deliver(R.MAVLink_set_attitude_target_message(0, 1, 1, mask, list(q), *rates, thrust))

    def texts(self) -> list[str]:
        return [text for _, _, text in self.ap.events]

    def state_is_finite(self) -> None:
        c, p, ap = self.ctl, self.phys, self.ap
        for name in ("pos", "vel", "att", "pos_est", "thrust"):
            assert np.all(np.isfinite(getattr(p, name))), name
        for name in ("t_pos", "t_vel", "t_acc", "d_pos", "d_vel", "d_acc", "att_tgt", "yaw_goal", "ang_goal",
                     "thrust_cmd", "a_dem"):
            assert np.all(np.isfinite(getattr(c, name))), name
        assert np.all(np.isfinite(ap.g_pos)) and np.all(np.isfinite(ap.g_vel)) and np.all(np.isfinite(ap.g_acc))
        assert all(math.isfinite(v) for v in ap.g_angle) and math.isfinite(ap.g_climb)
        tilt = math.acos(max(-1.0, min(1.0, math.cos(c.att_tgt[0, 0]) * math.cos(c.att_tgt[0, 1]))))
        assert tilt <= ANGLE_MAX + 1e-6


def guided_hover(alt: float = 10.0, params: dict[str, float] | None = None) -> Vehicle:
    v = Vehicle(params)
    v.run(0.6)
    assert v.command(R.MAV_CMD_DO_SET_MODE, CUSTOM, GUIDED) == ACCEPTED
    assert v.command(R.MAV_CMD_COMPONENT_ARM_DISARM, 1) == ACCEPTED
    assert v.command(R.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, alt) == ACCEPTED
    v.run(alt / 2.5 + 4.0)
    assert v.phys.pos[0, 2] == pytest.approx(-alt, abs=0.2) and not v.ap.land_complete
    return v


@pytest.fixture(scope="module")
def hover() -> Vehicle:
    """A vehicle hovering at 10 m in GUIDED; tests take a deep copy."""
    return guided_hover()


def fresh(v: Vehicle) -> Vehicle:
    w = copy.deepcopy(v)
    w.sent = []
    w.ap._send = w._send
    return w


# ====================================================================== the message handler, fuzzed

HANDLED = [R.MAV_CMD_COMPONENT_ARM_DISARM, R.MAV_CMD_DO_SET_MODE, R.MAV_CMD_NAV_TAKEOFF, R.MAV_CMD_NAV_LAND,
           R.MAV_CMD_NAV_RETURN_TO_LAUNCH, R.MAV_CMD_NAV_LOITER_UNLIM, R.MAV_CMD_SET_MESSAGE_INTERVAL,
           R.MAV_CMD_GET_MESSAGE_INTERVAL, R.MAV_CMD_REQUEST_MESSAGE, R.MAV_CMD_GET_HOME_POSITION,
           R.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, R.MAV_CMD_DO_CHANGE_SPEED, R.MAV_CMD_CONDITION_YAW,
           R.MAV_CMD_DO_REPOSITION]
SPECIAL = [0.0, -0.0, 1.0, -1.0, 0.5, 2.0, 4.0, 4.7, 5.0, 9.0, 17.0, 1e3, 1001.0, 2989.0, 21196.0, 1e9, -1e9,
           3.0e38, -3.0e38, NAN, INF, -INF]
f32 = st.one_of(st.sampled_from(SPECIAL), st.floats(width=32), st.floats(-50.0, 50.0, width=32))
u8, u16 = st.integers(0, 0xFF), st.integers(0, 0xFFFF)
i32 = st.one_of(st.integers(-(2 ** 31), 2 ** 31 - 1), st.sampled_from([0, 1, -353632610, 1491652300, 900000001]))
target = st.sampled_from([0, 1, 1, 1, 2])
component = st.sampled_from([0, 1, 1, 190])
command_id = st.one_of(st.sampled_from(HANDLED), u16)
masks = st.one_of(st.sampled_from([MASK_VELOCITY, MASK_VELOCITY_YAW, MASK_VELOCITY_YAW_RATE, MASK_POSITION, 0, 0xFFFF,
                                   0x0FFF ^ 0x1C0, 512]), u16)
frames = st.one_of(st.sampled_from([R.MAV_FRAME_LOCAL_NED, R.MAV_FRAME_LOCAL_OFFSET_NED, R.MAV_FRAME_BODY_NED,
                                    R.MAV_FRAME_BODY_OFFSET_NED, R.MAV_FRAME_GLOBAL, R.MAV_FRAME_GLOBAL_RELATIVE_ALT,
                                    R.MAV_FRAME_GLOBAL_INT, R.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT]), u8)
param_names = st.one_of(st.sampled_from([b"WPNAV_SPEED", b"ANGLE_MAX", b"SYSID_MYGCS", b"FENCE_ENABLE", b"GUID_TIMEOUT",
                                         b"DISARM_DELAY", b"ATC_SLEW_YAW", b"NO_SUCH"]), st.binary(max_size=16))
quats = st.one_of(st.lists(f32, min_size=4, max_size=4),
                  st.tuples(f32, f32, f32).map(lambda e: list(euler_to_quaternion(*(x if math.isfinite(x) else 0.0 for x in e)))))

messages = st.one_of(
    st.builds(R.MAVLink_command_long_message, target, component, command_id, u8, f32, f32, f32, f32, f32, f32, f32),
    st.builds(R.MAVLink_command_int_message, target, component, frames, command_id, u8, u8, f32, f32, f32, f32, i32, i32, f32),
    st.builds(R.MAVLink_set_mode_message, target, u8, st.integers(0, 2 ** 32 - 1)),
    st.builds(R.MAVLink_set_position_target_local_ned_message, st.integers(0, 2 ** 32 - 1), target, component, frames,
              masks, f32, f32, f32, f32, f32, f32, f32, f32, f32, f32, f32),
    st.builds(R.MAVLink_set_position_target_global_int_message, st.integers(0, 2 ** 32 - 1), target, component, frames,
              masks, i32, i32, f32, f32, f32, f32, f32, f32, f32, f32, f32),
    st.builds(R.MAVLink_set_attitude_target_message, st.integers(0, 2 ** 32 - 1), target, component, u8, quats,
              f32, f32, f32, f32),
    st.builds(R.MAVLink_param_set_message, target, component, param_names, f32, u8),
    st.builds(R.MAVLink_param_request_read_message, target, component, param_names, st.integers(-(2 ** 15), 2 ** 15 - 1)),
    st.builds(R.MAVLink_request_data_stream_message, target, component, u8, u16, u8),
    st.builds(R.MAVLink_mission_request_int_message, target, component, u16, u8),
    st.builds(R.MAVLink_timesync_message, st.integers(-(2 ** 63), 2 ** 63 - 1), st.integers(-(2 ** 63), 2 ** 63 - 1)),
)


@settings(max_examples=150, derandomize=True, database=None, deadline=None,
          suppress_health_check=[HealthCheck.too_slow])
@given(batch=st.lists(messages, min_size=1, max_size=3))
@example(batch=[R.MAVLink_set_attitude_target_message(0, 0, 0, 0, [0.3466, 0.0, 0.938, 0.0], 0, 0, 0, 0)])  # upside down
@example(batch=[R.MAVLink_set_mode_message(0, 1, 0)])
def test_random_messages_at_the_handler_never_raise_and_leave_every_state_finite(hover, batch) -> None:
    v = fresh(hover)
    for msg in batch:
        mark = len(v.sent)
        v.deliver(msg)
        if msg.get_type() in ("COMMAND_LONG", "COMMAND_INT") and msg.target_system in (0, 1) \
                and msg.target_component in (0, 1):
            acks = [m for m in v.sent[mark:] if m.get_type() == "COMMAND_ACK"]
            assert len(acks) == 1 and acks[0].command == msg.command and acks[0].result in RESULTS
    v.run(0.5)
    v.state_is_finite()
    assert v.ap.counts["handler_error"] == 0
    for build in v.ap.telemetry.builders.values():   # every message it can send still packs
        msg = build()                                # (None: nothing to send in this state)
        if msg is not None:
            msg.pack(new_codec(1, 1))


# ====================================================================== out-of-range values, one by one


def test_velocity_nan_or_above_1000_is_refused_by_stopping_and_999_is_not_clamped_to_wpnav_speed(hover) -> None:
    """GCS_MAVLink_Copter.cpp sane_vel_or_acc_vector: NaN or |v| > 1000 m/s -> mode_guided.init(true)
    (hold where it is). A sane velocity is not limited to WPNAV_SPEED in ArduPilot's velocity
    control (only position targets are): the acceleration is limited to WPNAV_ACCEL, the lean to ANGLE_MAX."""
    for bad in ((NAN, 0.0, 0.0), (1001.0, 0.0, 0.0), (0.0, 0.0, INF)):
        v = fresh(hover)
        v.setpoint(MASK_VELOCITY, vel=(3.0, 0.0, 0.0))
        v.run(2.0)
        v.setpoint(MASK_VELOCITY, vel=bad)
        assert v.ap.counts["setpoint_refused"] == 1 and v.ap.g_sub == "velaccel" and not v.ap.g_vel.any()
        v.run(4.0)
        assert float(np.linalg.norm(v.phys.vel[0])) < 0.2       # stopped and holding
        v.state_is_finite()
    v = fresh(hover)
    speeds = []
    for _ in range(60):                                        # 6 s of 999 m/s north, streamed at 10 Hz
        v.setpoint(MASK_VELOCITY, vel=(999.0, 0.0, 0.0))
        v.run(0.1)
        speeds.append(v.ctl.d_vel[0, 0])
        v.state_is_finite()
    accel = np.diff(speeds) / 0.1
    assert speeds[-1] > 10.0 + 1.0                             # beyond WPNAV_SPEED (10 m/s): not clamped to it
    assert accel.max() <= 2.5 + 1e-6                           # WPNAV_ACCEL
    assert v.ap.counts["setpoint_refused"] == 0


def test_a_far_position_target_is_flown_to_at_wpnav_speed_and_a_nan_one_stops(hover) -> None:
    """A finite position target 10 000 km away is accepted, its approach speed clamped to WPNAV_SPEED
    by the position controller; a NaN or infinite position reaches ArduPilot's controller unchecked
    (undefined), and is refused here like a bad velocity: init(true)."""
    v = fresh(hover)
    v.setpoint(MASK_POSITION, pos=(1e7, 0.0, -10.0))
    v.run(12.0)
    assert v.ap.g_sub == "pos" and v.ap.g_pos[0] == pytest.approx(1e7)
    assert max(abs(v.ctl.d_vel[0, 0]), abs(v.phys.vel[0, 0])) <= 10.0 * 1.05   # WPNAV_SPEED 10 m/s
    assert v.phys.vel[0, 0] > 8.0
    for bad in ((NAN, 0.0, -10.0), (0.0, -INF, -10.0)):
        w = fresh(hover)
        w.setpoint(MASK_POSITION, pos=bad)
        assert w.ap.counts["setpoint_refused"] == 1 and w.ap.g_sub == "velaccel"
        w.run(2.0)
        w.state_is_finite()
        assert float(np.linalg.norm(w.phys.pos[0] - hover.phys.pos[0])) < 0.5


def test_a_yaw_of_1e9_is_wrapped_a_nan_yaw_stops_and_a_huge_yaw_rate_is_slewed_at_atc_slew_yaw(hover) -> None:
    """ArduPilot wraps a yaw (set_yaw_state: 1e9 rad is a heading like any other) and constrains a
    heading rate to ATC_SLEW_YAW (60 deg/s by default) in AC_AttitudeControl."""
    v = fresh(hover)
    v.setpoint(MASK_VELOCITY_YAW, yaw=1e9)
    assert v.ap.counts["setpoint_refused"] == 0 and -math.pi <= v.ctl.yaw_goal[0] <= math.pi
    v.run(6.0)
    assert abs(math.remainder(v.phys.att[0, 2] - v.ctl.yaw_goal[0], 2 * math.pi)) < 0.02   # it turned there
    v.state_is_finite()
    w = fresh(hover)
    w.setpoint(MASK_VELOCITY_YAW, yaw=NAN)
    assert w.ap.counts["setpoint_refused"] == 1
    r = fresh(hover)
    yaws = []
    for _ in range(30):
        r.setpoint(MASK_VELOCITY_YAW_RATE, yaw_rate=1e9)
        r.run(0.1)
        yaws.append(r.phys.att[0, 2])
    rates = np.abs(np.diff(np.unwrap(yaws))) / 0.1
    assert rates[10:].min() > math.radians(50.0) and rates.max() <= math.radians(60.0) * 1.05
    r.state_is_finite()


def test_takeoff_with_a_nan_infinite_or_overflowing_altitude_is_denied() -> None:
    """NAV_TAKEOFF's altitude becomes int32 centimetres in ArduPilot (Location::set_alt_cm): NaN,
    infinity or more than 21 474 km is undefined there; DENIED here. 25 m is ACCEPTED."""
    v = Vehicle()
    v.run(0.6)
    assert v.command(R.MAV_CMD_DO_SET_MODE, CUSTOM, GUIDED) == ACCEPTED
    assert v.command(R.MAV_CMD_COMPONENT_ARM_DISARM, 1) == ACCEPTED
    for alt in (NAN, INF, -INF, 3e7):
        assert v.command(R.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, alt) == DENIED
        assert v.command(R.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, alt, frame=R.MAV_FRAME_GLOBAL_RELATIVE_ALT) == DENIED
    v.run(1.0)
    assert v.ap.land_complete and v.ap.spool_until is None
    assert v.command(R.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 25.0) == ACCEPTED


def test_do_set_mode_truncates_a_fractional_mode_and_denies_nan_infinite_or_negative_ones() -> None:
    """ArduPilot casts DO_SET_MODE's params ((uint8_t)param1, (uint32_t)param2): 4.7 is 4, GUIDED,
    ACCEPTED; NaN, infinity and negative numbers are undefined casts: DENIED. An integer that is no
    mode is FAILED ("No such mode"), as ArduPilot."""
    v = Vehicle()
    v.run(0.6)
    for mode in (NAN, INF, -1.0, 5e9):
        assert v.command(R.MAV_CMD_DO_SET_MODE, CUSTOM, mode) == DENIED
    assert v.command(R.MAV_CMD_DO_SET_MODE, NAN, GUIDED) == DENIED
    assert v.ap.mode == STABILIZE
    assert v.command(R.MAV_CMD_DO_SET_MODE, CUSTOM, 4.7) == ACCEPTED and v.ap.mode == GUIDED
    assert v.command(R.MAV_CMD_DO_SET_MODE, CUSTOM, 99) == FAILED and "No such mode 99" in v.texts()


def test_integer_command_params_that_are_nan_or_infinite_are_denied_and_condition_yaw_fails() -> None:
    """SET_MESSAGE_INTERVAL, GET_MESSAGE_INTERVAL, REQUEST_MESSAGE, DO_CHANGE_SPEED and
    DO_REPOSITION with NaN/infinite integer fields or altitude: DENIED. CONDITION_YAW with a NaN
    angle fails ArduPilot's 0..360 check: FAILED. ARM_DISARM with a NaN param1 is neither arm nor
    disarm: UNSUPPORTED."""
    v = guided_hover(5.0)
    intervals = dict(v.ap.telemetry.interval)
    for cmd, params in ((R.MAV_CMD_SET_MESSAGE_INTERVAL, (NAN, 1e5)), (R.MAV_CMD_SET_MESSAGE_INTERVAL, (33, INF)),
                        (R.MAV_CMD_GET_MESSAGE_INTERVAL, (INF,)), (R.MAV_CMD_REQUEST_MESSAGE, (NAN,)),
                        (R.MAV_CMD_DO_CHANGE_SPEED, (NAN, 5.0)), (R.MAV_CMD_DO_CHANGE_SPEED, (1, INF)),
                        (R.MAV_CMD_DO_REPOSITION, (-1, NAN, 0, 0, HOME.latitude, HOME.longitude, 20.0)),
                        (R.MAV_CMD_DO_REPOSITION, (-1, 1, 0, 0, HOME.latitude, HOME.longitude, NAN))):
        assert v.command(cmd, *params) == DENIED, (cmd, params)
    assert v.command(R.MAV_CMD_CONDITION_YAW, NAN, 10, 1, 0) == FAILED
    assert v.command(R.MAV_CMD_COMPONENT_ARM_DISARM, NAN) == UNSUPPORTED
    assert v.ap.telemetry.interval == intervals and v.ap.armed and v.ap.mode == GUIDED
    assert v.ap.counts["command_denied"] == 8
    assert v.command(R.MAV_CMD_DO_CHANGE_SPEED, 1, 3.0) == ACCEPTED and v.ctl.vmax_xy[0] == 3.0


def test_param_set_with_nan_or_infinity_is_ignored() -> None:
    """GCS_Param: a PARAM_SET whose value is NaN or infinite is ignored (no PARAM_VALUE)."""
    v = Vehicle()
    for value in (NAN, INF, -INF):
        mark = len(v.sent)
        v.deliver(R.MAVLink_param_set_message(1, 1, b"WPNAV_SPEED", value, R.MAV_PARAM_TYPE_REAL32))
        assert not [m for m in v.sent[mark:] if m.get_type() == "PARAM_VALUE"]
    assert v.ap.params["WPNAV_SPEED"] == 1000.0


def test_attitude_thrust_is_constrained_and_a_nan_one_raises_arducopters_internal_error(hover) -> None:
    """SET_ATTITUDE_TARGET thrust goes through constrain_float(thrust, 0, 1): 5.0 becomes 1 (climb at
    WPNAV_SPEED_UP); NaN becomes 0.5 (hold altitude) and raises the constraining_nan internal error
    (0x400): system_status CRITICAL, arming refused. A quaternion that is not of unit length is
    refused: init(true)."""
    level = euler_to_quaternion(0.0, 0.0, 0.0)
    v = fresh(hover)
    for _ in range(30):
        v.attitude(level, 5.0)
        v.run(0.1)
    assert v.ap.g_climb == pytest.approx(2.5) and v.phys.vel[0, 2] == pytest.approx(-2.5, abs=0.2)
    w = fresh(hover)
    z0 = w.phys.pos[0, 2]
    for _ in range(20):
        w.attitude(level, NAN)
        w.run(0.1)
    assert w.ap.g_climb == 0.0 and abs(w.phys.pos[0, 2] - z0) < 0.3
    assert w.ap.internal_errors == 0x400 and w.ap.heartbeat_fields()[2] == R.MAV_STATE_CRITICAL
    w.state_is_finite()
    q = fresh(hover)
    q.attitude((NAN, 0.0, 0.0, 0.0), 0.5)
    q.attitude((2.0, 0.0, 0.0, 0.0), 0.5)
    assert q.ap.counts["setpoint_refused"] == 2 and q.ap.internal_errors == 0
    grounded = Vehicle()
    grounded.run(0.6)
    assert grounded.command(R.MAV_CMD_DO_SET_MODE, CUSTOM, GUIDED) == ACCEPTED
    grounded.attitude(level, NAN)
    assert grounded.command(R.MAV_CMD_COMPONENT_ARM_DISARM, 1) == FAILED
    assert "Arm: Internal errors 0x400 l:0 constraining_nan" in grounded.texts()


def test_sysid_enforce_refuses_other_systems_and_by_default_they_are_obeyed_as_on_arducopter() -> None:
    """GCS_MAVLINK::accept_packet: with SYSID_ENFORCE 1 only SYSID_MYGCS (and RADIO_STATUS) is
    listened to; with the default 0 ArduPilot obeys any system, and so does the simulator."""
    other = new_codec(77, 190)
    for enforce, armed in ((1, False), (0, True)):
        v = Vehicle({"SYSID_ENFORCE": enforce})
        v.run(0.6)
        decoded = new_codec(1, 1).parse_buffer(
            R.MAVLink_command_long_message(1, 1, R.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0).pack(other))
        v.ap.handle(decoded[0], v.t)
        assert v.ap.armed == armed
        assert v.ap.counts["foreign_system"] == (1 if enforce else 0)


# ---------------------------------------------------------------------- the geofence


def test_a_guided_target_outside_the_fence_is_refused_and_a_breach_returns_home() -> None:
    """AC_Fence: ModeGuided::set_destination refuses a position beyond FENCE_RADIUS or above
    FENCE_ALT_MAX (SET_POSITION_TARGET is ignored, DO_REPOSITION is FAILED); flying out of the
    circle on velocity setpoints is a breach: "Circle fence breached", RTL (FENCE_ACTION 1)."""
    v = guided_hover(10.0, params={"FENCE_ENABLE": 1, "FENCE_RADIUS": 30, "FENCE_ALT_MAX": 20})
    v.setpoint(MASK_POSITION, pos=(10.0, 0.0, -10.0))
    assert v.ap.g_sub == "pos" and v.ap.g_pos[0] == 10.0
    for outside in ((40.0, 0.0, -10.0), (0.0, 0.0, -25.0)):
        v.setpoint(MASK_POSITION, pos=outside)
        assert v.ap.g_pos[0] == 10.0 and v.ap.g_pos[2] == -10.0          # the last target is kept
    assert v.ap.counts["setpoint_outside_fence"] == 2
    lat, lon, _ = v.ap.geodetic(np.array([45.0, 0.0, 0.0]))
    assert v.command(R.MAV_CMD_DO_REPOSITION, -1, 0, 0, 0, lat, lon, 10.0, frame=R.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                     x=int(round(lat * 1e7)), y=int(round(lon * 1e7))) == FAILED
    for _ in range(150):                                                  # 5 m/s north for up to 15 s
        v.setpoint(MASK_VELOCITY, vel=(5.0, 0.0, 0.0))
        v.run(0.1)
        if v.ap.mode != GUIDED:
            break
    assert v.ap.mode == RTL and "Circle fence breached" in v.texts()
    assert 30.0 <= math.hypot(*v.phys.pos[0, :2]) < 34.0
    v.run(16.0)
    assert v.ap.mode == RTL and math.hypot(*v.phys.pos[0, :2]) < 2.0    # back over home
    assert v.ap.fence_breaches == 0                                       # the breach cleared inside


def test_climbing_through_the_altitude_fence_lands_with_fence_action_2() -> None:
    """FENCE_ACTION 2 (always land): a climb through FENCE_ALT_MAX is "Max Alt fence breached", LAND."""
    v = guided_hover(5.0, params={"FENCE_ENABLE": 1, "FENCE_ALT_MAX": 12, "FENCE_ACTION": 2})
    for _ in range(100):
        v.setpoint(MASK_VELOCITY, vel=(0.0, 0.0, -2.0))
        v.run(0.1)
        if v.ap.mode != GUIDED:
            break
    assert v.ap.mode == LAND and "Max Alt fence breached" in v.texts()
    assert 12.0 <= v.ap.altitude_above_home() < 14.0


# ====================================================================== a vehicle's socket, fuzzed


@pytest.fixture(scope="module")
def rig():
    """Two vehicles hovering at 5 m in GUIDED, a ground station (the probe) heartbeating them and
    streaming their positions; vehicle 1 enforces SYSID_MYGCS (SYSID_ENFORCE 1, set by PARAM_SET)."""
    probe = Probe()
    fleet = SimulatedFleet(homes_on_line(2, spacing=10.0), out=("127.0.0.1", probe.port), speedup=4.0, arm_delay=1.0)
    probe.fleet = fleet
    attacker = Link("udpin:127.0.0.1:0")
    try:
        fleet.start()
        for s in (1, 2):
            assert probe.wait_msg(s, "HEARTBEAT", timeout=5) is not None
        probe.heartbeat_to = {1, 2}
        probe.run_until(1.2)
        probe.send(probe.link.mav.param_set_encode(1, 1, b"SYSID_ENFORCE", 1, R.MAV_PARAM_TYPE_INT8), 1)
        for s in (1, 2):
            probe.send(probe.link.mav.request_data_stream_encode(s, 1, R.MAV_DATA_STREAM_POSITION, 4, 1), s)
            assert probe.command(s, R.MAV_CMD_DO_SET_MODE, CUSTOM, GUIDED) == ACCEPTED
            assert probe.command(s, R.MAV_CMD_COMPONENT_ARM_DISARM, 1) == ACCEPTED
            assert probe.command(s, R.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 5) == ACCEPTED
        probe.run_for(6.0)
        assert fleet.autopilots[0].params["SYSID_ENFORCE"] == 1
        assert all(fleet.vehicle_state(k)["armed"] and fleet.positions[k][2] < -4.5 for k in (0, 1))
        probe.heartbeat_to = set()  # from now on the vehicles hear only what a test sends (FS_GCS_ENABLE 0)
        yield fleet, probe, attacker
    finally:
        fleet.stop()
        probe.close()
        attacker.close()


def state_equal(a: dict, b: dict) -> bool:
    return all(np.array_equal(a[k], b[k]) if isinstance(a[k], np.ndarray) else a[k] == b[k] for k in a)


def expected_counts(datagrams: list[bytes]) -> Counter:
    """What the vehicle must count for these datagrams, found by a fresh decoder (one per datagram)."""
    out: Counter = Counter()
    for data in datagrams:
        codec = new_codec(1, 1)
        try:
            msgs = codec.parse_buffer(data) or []
        except Exception:
            out["bad"] += 1
            continue
        if codec.buf_len():
            out["truncated"] += 1
        for m in msgs:
            if m.get_type() == "BAD_DATA":
                out["bad"] += 1
            elif m.get_msgId() == R.MAVLINK_MSG_ID_UNKNOWN:
                out["unknown"] += 1
                out["unknown_message"] += 1
            else:
                out["valid"] += 1
                t = getattr(m, "target_system", None)
                c = getattr(m, "target_component", None)
                if (t is not None and t not in (0, 1)) or (c is not None and c not in (0, 1)):
                    out["for_another_system"] += 1
                elif m.get_srcSystem() not in (1, 255):
                    out["foreign_system"] += 1
                else:
                    out["from_the_gcs"] += 1
    return out


def real_frames() -> list[bytes]:
    """Frames a ground station sends that would change the vehicle's state if accepted."""
    return [
        R.MAVLink_command_long_message(1, 1, R.MAV_CMD_COMPONENT_ARM_DISARM, 0, 0, 21196, 0, 0, 0, 0, 0).pack(GCS),
        R.MAVLink_command_long_message(1, 1, R.MAV_CMD_DO_SET_MODE, 0, CUSTOM, LAND, 0, 0, 0, 0, 0).pack(GCS),
        R.MAVLink_command_long_message(1, 1, R.MAV_CMD_NAV_LAND, 0, 0, 0, 0, 0, 0, 0, 0).pack(GCS),
        R.MAVLink_set_mode_message(1, CUSTOM, BRAKE).pack(GCS),
        R.MAVLink_set_position_target_local_ned_message(0, 1, 1, 1, MASK_VELOCITY, 0, 0, 0, 5, 0, 0, 0, 0, 0, 0, 0).pack(GCS),
        R.MAVLink_set_position_target_local_ned_message(0, 1, 1, 1, MASK_POSITION, 30, 0, -5, 0, 0, 0, 0, 0, 0, 0, 0).pack(GCS),
        R.MAVLink_param_set_message(1, 1, b"WPNAV_SPEED", 100.0, R.MAV_PARAM_TYPE_REAL32).pack(GCS),
        R.MAVLink_request_data_stream_message(1, 1, R.MAV_DATA_STREAM_ALL, 50, 1).pack(GCS),
        R.MAVLink_set_attitude_target_message(0, 1, 1, 7, [0.96, 0.26, 0, 0], 0, 0, 0, 0.9).pack(GCS),
    ]


@st.composite
def mutated(draw) -> bytes:
    """A real frame with at least one byte inside it changed, cut, removed or inserted."""
    frame = bytearray(draw(st.sampled_from(real_frames())))
    how = draw(st.sampled_from(["flip", "cut", "delete", "insert", "length", "flags", "unknown_id", "tail"]))
    if how == "flip":
        for _ in range(draw(st.integers(1, 3))):
            i = draw(st.integers(0, len(frame) - 1))
            frame[i] ^= draw(st.integers(1, 255))
    elif how == "cut":
        frame = frame[:draw(st.integers(0, len(frame) - 1))]
    elif how == "delete":
        del frame[draw(st.integers(1, len(frame) - 1))]
    elif how == "insert":
        i = draw(st.integers(1, len(frame) - 1))
        frame[i:i] = draw(st.binary(min_size=1, max_size=8))
    elif how == "length":
        frame[1] = draw(st.integers(0, 255).filter(lambda n: n != frame[1]))
    elif how == "flags":
        frame[2] = draw(st.integers(1, 255))
    elif how == "unknown_id":
        frame[7:10] = draw(st.sampled_from([(0x39, 0x30, 0x00), (0xFF, 0xFF, 0xFF), (0x10, 0x27, 0x01)]))
    else:  # the last (CRC) bytes
        frame[-1] ^= draw(st.integers(1, 255))
    return bytes(frame)


@st.composite
def foreign(draw) -> bytes:
    """A valid frame from a system that is neither this vehicle nor its ground station."""
    sysid = draw(st.integers(2, 254))
    codec = new_codec(sysid, draw(st.integers(0, 255)))
    frame = draw(st.sampled_from(real_frames()))
    msg = new_codec(1, 1).parse_buffer(frame)[0]
    return msg.pack(codec)


datagram = st.one_of(
    st.binary(min_size=0, max_size=300),
    st.builds(lambda m, b: bytes([m]) + b, st.sampled_from([0xFD, 0xFE]), st.binary(max_size=280)),
    mutated(),
    foreign(),
    st.lists(st.one_of(mutated(), foreign(), st.binary(max_size=40)), min_size=2, max_size=4).map(b"".join),
)


def wait_read(fleet: SimulatedFleet, probe: Probe, k: int, count: int) -> None:
    end = time.monotonic() + 10.0
    while fleet.links[k].stats["datagrams_in"] < count:
        assert time.monotonic() < end, "the vehicle did not read its datagrams"
        probe.pump(0.002)
    probe.pump(0.02)


@settings(max_examples=120, derandomize=True, database=None, deadline=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
@given(batch=st.lists(datagram, min_size=1, max_size=4))
def test_random_and_mutated_datagrams_at_the_socket_change_nothing_and_are_counted(rig, batch) -> None:
    fleet, probe, attacker = rig
    v = fleet.vehicles[0]
    before_state = fleet.vehicle_state(0)
    before = Counter(fleet.input_counts()[0])
    route = fleet.links[0].peers[255]
    read = fleet.links[0].stats["datagrams_in"]
    for data in batch:
        attacker.send_raw(data, (v.local_host, v.local_port))
    wait_read(fleet, probe, 0, read + len(batch))
    after = Counter(fleet.input_counts()[0])
    delta = after - before
    expected = expected_counts(batch)
    assert expected["from_the_gcs"] == 0                     # no mutation made a valid frame
    for key in ("bad", "truncated", "unknown", "unknown_message", "for_another_system", "foreign_system"):
        assert delta[key] == expected[key], (key, delta, expected)
    assert delta["datagrams"] == len(batch)
    assert set(delta) <= {"datagrams", "messages", "bad", "truncated", "unknown", "unknown_message",
                          "for_another_system", "foreign_system"}, delta
    assert state_equal(fleet.vehicle_state(0), before_state)
    assert fleet.links[0].peers[255] == route and fleet.running


def test_the_fuzzed_vehicle_still_flies_and_answers(rig) -> None:
    fleet, probe, _ = rig
    assert fleet.input_counts()[0].get("handler_error", 0) == 0 and not fleet.handler_errors
    assert fleet.vehicle_state(0)["mode"] == GUIDED and fleet.positions[0][2] < -4.5
    assert probe.command(1, R.MAV_CMD_REQUEST_MESSAGE, R.MAVLINK_MSG_ID_AUTOPILOT_VERSION) == ACCEPTED


# ====================================================================== a flood


FLOOD = 30_000
FLOOD_RATE = 15_000  # datagrams a second: two seconds of flood, eight simulated at 4x
SENDER = """
import socket, sys, time
sys.path.insert(0, {root!r})
from mavlink_bridge.dialect import MAV, new_codec
c = new_codec(77, 1)
good = MAV.MAVLink_command_long_message(1, 1, MAV.MAV_CMD_DO_SET_MODE, 0, 1, 9, 0, 0, 0, 0, 0).pack(c)
bad = bytearray(MAV.MAVLink_command_long_message(1, 1, 400, 0, 0, 21196, 0, 0, 0, 0, 0).pack(c)); bad[-1] ^= 0xFF
unknown = bytearray(MAV.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3).pack(c)); unknown[7:10] = (0x34, 0x12, 0x03)
junk = bytes(range(1, 51))
datagram = junk + good + bytes(bad) + bytes(unknown) + good[:15]
s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
t0 = time.perf_counter()
for i in range({n}):
    s.sendto(datagram, ({host!r}, {port}))
    if i % 250 == 0:  # paced at {rate} datagrams a second
        time.sleep(max(0.0, t0 + i / {rate} - time.perf_counter()))
print(time.perf_counter() - t0)
"""


def test_a_flood_at_one_vehicle_keeps_both_on_schedule_and_changes_nothing(rig) -> None:
    """30 000 datagrams in 2 s, each: 50 bytes of noise, a valid DO_SET_MODE LAND from system 77, a bad-CRC
    disarm, an unknown message id and a cut frame. The flooded vehicle counts per datagram it read
    2 bad, 1 unknown, 1 truncated and 1 foreign system; it and its neighbour send one heartbeat per
    simulated second and their position stream at 4 Hz throughout; nothing changes."""
    fleet, probe, _ = rig
    v = fleet.vehicles[0]
    state = fleet.vehicle_state(0)
    before = Counter(fleet.input_counts()[0])
    mark, sim0 = probe.mark(), fleet.sim_time()
    root = str(__import__("pathlib").Path(__file__).resolve().parents[1])
    sender = subprocess.Popen([sys.executable, "-c", SENDER.format(root=root, n=FLOOD, rate=FLOOD_RATE, host=v.local_host, port=v.local_port)],
                              stdout=subprocess.PIPE, text=True)
    try:
        while sender.poll() is None:
            probe.pump(0.05)
        seconds = float(sender.stdout.read())
    finally:
        sender.kill()
        sender.wait()
        sender.stdout.close()
    probe.run_for(1.0)
    sim1 = fleet.sim_time()
    delta = Counter(fleet.input_counts()[0]) - before
    n = delta["datagrams"]
    print(f"flood: {FLOOD} datagrams in {seconds:.2f} s ({FLOOD / seconds:.0f}/s); vehicle read {n}; "
          f"simulated {sim1 - sim0:.1f} s; counts {dict(delta)}")
    assert 0.02 * FLOOD < n <= FLOOD                          # the kernel drops what the socket cannot hold
    assert (delta["bad"], delta["unknown"], delta["truncated"], delta["foreign_system"]) == (2 * n, n, n, n)
    assert delta["messages"] == n and delta["unknown_message"] == n
    assert state_equal(fleet.vehicle_state(0), state) and fleet.running
    for s in (1, 2):
        beats = [r.sim for r in probe.messages(s, "HEARTBEAT", mark)]
        positions = probe.messages(s, "LOCAL_POSITION_NED", mark)
        boot = [r.msg.time_boot_ms / 1000.0 for r in positions]
        span = boot[-1] - boot[0]
        assert span > 0.8 * (sim1 - sim0) - 1.0                 # the stream kept coming
        assert len(positions) == pytest.approx(4 * span + 1, abs=2)   # at 4 Hz of the vehicle's clock
        assert np.max(np.diff(boot)) <= 0.25 + 0.02
        assert len(beats) == pytest.approx(sim1 - sim0, abs=2)   # one a simulated second
    assert probe.command(1, R.MAV_CMD_REQUEST_MESSAGE, R.MAVLINK_MSG_ID_AUTOPILOT_VERSION) == ACCEPTED
