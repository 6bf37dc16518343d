"""GUIDED mode on the wire, as ArduPilot Copter does it: type_mask bits, frames, attitude targets,
movement only after a takeoff, the guided timeout (GUID_TIMEOUT 3 s) and the GCS failsafe
(FS_GCS_TIMEOUT 5 s). Times are measured on the vehicles' simulated clock.

One fleet for the module; the fixture takes vehicles 2..8 to 10 m together; each test uses its
own vehicle.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from mavlink_bridge.dialect import (BRAKE, GUIDED, LAND, LOITER, MASK_POSITION, MASK_VELOCITY, MASK_VELOCITY_YAW,
                                    MASK_VELOCITY_YAW_RATE, MAV, RTL)
from mavlink_bridge.frames import ned_offset_geodetic
from vehicle_sim.fleet import SimulatedFleet
from vehicle_sim.homes import homes_on_line
from vehicle_sim.probe import Probe
from vehicle_sim.setpoints import euler_to_quaternion

SPEEDUP = 5.0  # 10 vehicles at 10x made the fleet loop fall behind its clock on a busy 2-core machine
N = 10
FLYING = range(2, 9)        # airborne at 10 m when the tests start
GROUNDED, DISARMED, SILENT = 1, 9, 10   # armed on the ground / never armed / never heard a GCS heartbeat
CUSTOM = MAV.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED


@pytest.fixture(scope="module")
def rig():
    probe = Probe()
    fleet = SimulatedFleet(homes_on_line(N, spacing=20.0), out=("127.0.0.1", probe.port), speedup=SPEEDUP,
                           arm_delay=1.0)
    probe.fleet = fleet
    try:
        fleet.start()
        for s in range(1, N + 1):
            assert probe.wait_msg(s, "HEARTBEAT", timeout=5) is not None
        probe.heartbeat_to = set(range(1, N + 1)) - {SILENT}
        probe.run_until(1.2)
        for s in range(1, N + 1):
            probe.send(probe.link.mav.request_data_stream_encode(s, 1, MAV.MAV_DATA_STREAM_POSITION, 5, 1), s)
            assert probe.command(s, MAV.MAV_CMD_SET_MESSAGE_INTERVAL, MAV.MAVLINK_MSG_ID_ATTITUDE, 2e5) == 0
            assert probe.command(s, MAV.MAV_CMD_DO_SET_MODE, CUSTOM, GUIDED) == MAV.MAV_RESULT_ACCEPTED
        for s in [SILENT, *FLYING]:
            assert probe.command(s, MAV.MAV_CMD_COMPONENT_ARM_DISARM, 1) == MAV.MAV_RESULT_ACCEPTED
        for s in [SILENT, *FLYING]:
            assert probe.command(s, MAV.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 10) == MAV.MAV_RESULT_ACCEPTED
        probe.run_for(9.0)
        for s in FLYING:
            assert local(probe, s)[2] == pytest.approx(-10.0, abs=0.15)
        yield fleet, probe
    finally:
        fleet.stop()
        probe.close()


def local(probe: Probe, s: int) -> np.ndarray:
    m = probe.last(s, "LOCAL_POSITION_NED")
    return np.array([m.x, m.y, m.z, m.vx, m.vy, m.vz])


def yaw(probe: Probe, s: int) -> float:
    return probe.last(s, "ATTITUDE").yaw


def angle_diff(a: float, b: float) -> float:
    return abs(math.remainder(a - b, 2 * math.pi))


def local_target(probe: Probe, s: int, mask: int, frame: int = MAV.MAV_FRAME_LOCAL_NED, pos=(0, 0, 0), vel=(0, 0, 0),
                 yaw_angle: float = 0.0, yaw_rate: float = 0.0, target: int | None = None) -> None:
    probe.send(probe.link.mav.set_position_target_local_ned_encode(
        0, s if target is None else target, 1, frame, mask, *pos, *vel, 0, 0, 0, yaw_angle, yaw_rate), s)


def stream_setpoints(probe: Probe, seconds: float, send, hz: float = 5.0) -> float:
    """Call ``send()`` every 1/hz simulated seconds for ``seconds``; the simulated time of the last one."""
    end = probe.fleet.sim_time() + seconds
    last = probe.fleet.sim_time()
    while probe.fleet.sim_time() < end:
        send()
        last = probe.fleet.sim_time()
        probe.run_for(1.0 / hz)
    return last


def test_setpoints_move_nothing_until_a_takeoff(rig) -> None:
    fleet, probe = rig
    s = GROUNDED
    assert probe.command(s, MAV.MAV_CMD_COMPONENT_ARM_DISARM, 1) == MAV.MAV_RESULT_ACCEPTED
    stream_setpoints(probe, 2.0, lambda: local_target(probe, s, MASK_VELOCITY, vel=(2.0, 0.0, -1.0)))
    stream_setpoints(probe, 1.0, lambda: local_target(probe, s, MASK_POSITION, pos=(5.0, 0.0, -5.0)))
    assert np.allclose(fleet.positions[s - 1], 0.0) and np.allclose(local(probe, s)[:3], 0.0, atol=0.01)
    hb = probe.last(s, "HEARTBEAT")
    assert hb.system_status == MAV.MAV_STATE_STANDBY and hb.base_mode & MAV.MAV_MODE_FLAG_SAFETY_ARMED
    assert probe.command(s, MAV.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 4) == MAV.MAV_RESULT_ACCEPTED
    probe.run_for(6.0)
    assert local(probe, s)[2] == pytest.approx(-4.0, abs=0.15)
    assert probe.last(s, "GLOBAL_POSITION_INT").relative_alt == pytest.approx(4000, abs=150)


def test_position_only_flies_to_the_position_at_no_more_than_wpnav_speed(rig) -> None:
    fleet, probe = rig
    s = 2
    goal = np.array([30.0, -20.0, -15.0])
    local_target(probe, s, MASK_POSITION, pos=goal)      # once: position targets do not time out
    mark = probe.mark()
    probe.run_for(6.0)
    assert angle_diff(yaw(probe, s), math.atan2(-20.0, 30.0)) < math.radians(5)   # faces where it goes
    probe.run_for(12.0)
    assert np.linalg.norm(local(probe, s)[:3] - goal) < 0.3
    assert np.linalg.norm(fleet.positions[s - 1] - goal) < 0.3
    speeds = [math.hypot(r.msg.vx, r.msg.vy) for r in probe.messages(s, "LOCAL_POSITION_NED", mark)]
    assert max(speeds) <= 10.0 * 1.03
    # POSITION_TARGET_LOCAL_NED says what it flies to: a position, velocity ignored
    assert probe.command(s, MAV.MAV_CMD_REQUEST_MESSAGE, MAV.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED) == 0
    pt = probe.wait_msg(s, "POSITION_TARGET_LOCAL_NED", since=mark)
    assert np.allclose((pt.x, pt.y, pt.z), goal, atol=1e-3) and pt.type_mask & 0x38 == 0x38


def test_velocity_type_masks_face_travel_hold_a_yaw_or_turn_at_a_rate(rig) -> None:
    """Three vehicles at once: 3527 (velocity only), 2503 (velocity + yaw), 1479 (velocity + yaw rate)."""
    fleet, probe = rig
    start, t0 = yaw(probe, 5), fleet.sim_time()

    def send() -> None:
        local_target(probe, 3, MASK_VELOCITY, vel=(0.0, 3.0, 0.0))
        local_target(probe, 4, MASK_VELOCITY_YAW, vel=(0.0, 3.0, 0.0), yaw_angle=math.radians(-45))
        local_target(probe, 5, MASK_VELOCITY_YAW_RATE, yaw_rate=0.3)

    t_last = stream_setpoints(probe, 6.0, send)
    for s in (3, 4):
        assert local(probe, s)[3:6] == pytest.approx((0.0, 3.0, 0.0), abs=0.1)
    assert angle_diff(yaw(probe, 3), math.pi / 2) < math.radians(3)          # turned to face east
    assert angle_diff(yaw(probe, 4), math.radians(-45)) < math.radians(2)    # held the yaw it was given
    turned = math.remainder(yaw(probe, 5) - start, 2 * math.pi)
    assert turned == pytest.approx(0.3 * (fleet.sim_time() - t0), abs=0.2)    # at 0.3 rad/s all along
    assert np.linalg.norm(local(probe, 5)[3:6]) < 0.1                         # and stayed put
    probe.run_until(t_last + 3.5)                 # the guided timeout turns a yaw rate into a hold
    held = yaw(probe, 5)
    probe.run_for(2.0)
    assert angle_diff(yaw(probe, 5), held) < math.radians(1)


def test_offset_and_body_frames(rig) -> None:
    fleet, probe = rig
    s = 6
    stream_setpoints(probe, 2.5, lambda: local_target(probe, s, MASK_VELOCITY_YAW, yaw_angle=math.pi / 2))
    assert angle_diff(yaw(probe, s), math.pi / 2) < math.radians(2)
    # BODY_NED velocity: x forward, and the nose points east
    stream_setpoints(probe, 4.0, lambda: local_target(probe, s, MASK_VELOCITY, frame=MAV.MAV_FRAME_BODY_NED,
                                                      vel=(2.0, 0.0, 0.0)))
    assert local(probe, s)[3:5] == pytest.approx((0.0, 2.0), abs=0.1)
    stream_setpoints(probe, 3.0, lambda: local_target(probe, s, MASK_VELOCITY, vel=(0.0, 0.0, 0.0)))
    # LOCAL_OFFSET_NED position: relative to where it is, axes north/east/down
    here = local(probe, s)[:3]
    local_target(probe, s, MASK_POSITION, frame=MAV.MAV_FRAME_LOCAL_OFFSET_NED, pos=(4.0, 0.0, -3.0))
    probe.run_for(7.0)
    assert np.linalg.norm(local(probe, s)[:3] - (here + (4.0, 0.0, -3.0))) < 0.3
    # BODY_OFFSET_NED position: relative and rotated by the heading (it faced north on the last leg)
    heading = yaw(probe, s)
    here = local(probe, s)[:3]
    local_target(probe, s, MASK_POSITION, frame=MAV.MAV_FRAME_BODY_OFFSET_NED, pos=(0.0, 5.0, 0.0))
    probe.run_for(7.0)
    expect = here + (-5.0 * math.sin(heading), 5.0 * math.cos(heading), 0.0)
    assert np.linalg.norm(local(probe, s)[:3] - expect) < 0.3


def test_global_int_target_in_the_relative_altitude_frame(rig) -> None:
    fleet, probe = rig
    s = 7
    home = fleet.vehicles[s - 1].home
    lat, lon, _ = ned_offset_geodetic((20.0, 10.0, 0.0), home.latitude, home.longitude, home.altitude)
    probe.send(probe.link.mav.set_position_target_global_int_encode(
        0, s, 1, MAV.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, MASK_POSITION, int(round(lat * 1e7)), int(round(lon * 1e7)),
        12.0, 0, 0, 0, 0, 0, 0, 0, 0), s)
    probe.run_for(14.0)
    assert np.linalg.norm(local(probe, s)[:3] - (20.0, 10.0, -12.0)) < 0.3
    g = probe.last(s, "GLOBAL_POSITION_INT")
    assert g.relative_alt == pytest.approx(12000, abs=300)
    assert (g.lat * 1e-7, g.lon * 1e-7) == pytest.approx((lat, lon), abs=5e-7)


def test_attitude_target_thrust_is_a_climb_rate(rig) -> None:
    fleet, probe = rig
    s = 8

    def attitude(roll: float, pitch: float, thrust: float):
        q = euler_to_quaternion(roll, pitch, yaw(probe, s))
        return lambda: probe.send(probe.link.mav.set_attitude_target_encode(0, s, 1, 0b111, list(q), 0, 0, 0, thrust), s)

    z0 = local(probe, s)[2]
    stream_setpoints(probe, 3.0, attitude(0.0, 0.0, 0.5))            # 0.5: hold the altitude
    assert local(probe, s)[2] == pytest.approx(z0, abs=0.2)
    stream_setpoints(probe, 4.0, attitude(0.0, 0.0, 1.0))            # 1.0: climb at WPNAV_SPEED_UP
    assert -local(probe, s)[5] == pytest.approx(2.5, abs=0.15)
    stream_setpoints(probe, 4.0, attitude(0.0, 0.0, 0.25))           # 0.25: descend at half WPNAV_SPEED_DN
    assert local(probe, s)[5] == pytest.approx(0.75, abs=0.1)
    stream_setpoints(probe, 2.0, attitude(0.0, 0.0, 0.5))
    t_last = stream_setpoints(probe, 2.0, attitude(0.0, math.radians(-10), 0.5))   # nose down: goes forward
    att = probe.last(s, "ATTITUDE")
    assert att.pitch == pytest.approx(math.radians(-10), abs=math.radians(1))
    v = local(probe, s)[3:6]
    assert v[0] * math.cos(att.yaw) + v[1] * math.sin(att.yaw) > 2.0
    probe.run_until(t_last + 3.6)                                     # timed out: level again
    att = probe.last(s, "ATTITUDE")
    assert abs(att.pitch) < math.radians(1) and abs(att.roll) < math.radians(1)


def test_guided_timeout_stops_a_velocity_target_after_3_seconds(rig) -> None:
    fleet, probe = rig
    s = 3
    assert probe.command(s, MAV.MAV_CMD_SET_MESSAGE_INTERVAL, MAV.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED, 2e4) == 0
    t_last = stream_setpoints(probe, 4.0, lambda: local_target(probe, s, MASK_VELOCITY, vel=(2.0, 0.0, 0.0)), hz=10)
    mark = probe.mark()
    probe.run_until(t_last + 7.0)
    received = fleet.autopilots[s - 1].g_update          # the last setpoint, on the vehicle's clock
    assert received == pytest.approx(t_last, abs=0.1)
    targets = [r.msg for r in probe.messages(s, "POSITION_TARGET_LOCAL_NED", mark)]
    zeroed = next(m for m in targets if m.vx == 0.0)
    assert zeroed.time_boot_ms / 1000 - received == pytest.approx(3.0, abs=0.05)   # GUID_TIMEOUT
    before = [r.msg for r in probe.messages(s, "LOCAL_POSITION_NED", mark) if r.msg.time_boot_ms / 1000 < received + 2.9]
    assert all(abs(m.vx - 2.0) < 0.15 for m in before[5:])   # still flying the last setpoint until then
    assert math.hypot(*local(probe, s)[3:5]) < 0.2            # and stopped after it


def test_gcs_failsafe_after_5_seconds_without_a_heartbeat_lands_or_returns(rig) -> None:
    """FS_GCS_ENABLE 5 (land) on vehicle 2 and 1 (RTL) on vehicle 4, their heartbeats stopped together."""
    fleet, probe = rig
    actions = {2: (5, LAND), 4: (1, RTL)}
    for s, (action, _) in actions.items():
        probe.send(probe.link.mav.param_set_encode(s, 1, b"FS_GCS_ENABLE", float(action), MAV.MAV_PARAM_TYPE_INT8), s)
        assert probe.wait_msg(s, "PARAM_VALUE", where=lambda m: m.param_id == "FS_GCS_ENABLE").param_value == action
    probe.run_for(1.5)
    z0 = {s: local(probe, s)[2] for s in actions}
    probe.heartbeat_to -= set(actions)
    mark = probe.mark()
    t_fs = {}
    for s, (_, mode) in actions.items():
        fs = probe.wait_msg(s, "STATUSTEXT", timeout=10, since=mark, where=lambda m: m.text.startswith("GCS Failsafe"))
        assert fs is not None and fs.text == "GCS Failsafe" and fs.severity == MAV.MAV_SEVERITY_WARNING
        ap = fleet.autopilots[s - 1]             # on the vehicle's clock: its last GCS heartbeat, the failsafe
        t_fs[s] = next(t for t, _, text in reversed(ap.events) if text == "GCS Failsafe")
        assert t_fs[s] - ap.gcs_last_seen == pytest.approx(5.0, abs=0.05)   # FS_GCS_TIMEOUT
        hb = probe.wait_msg(s, "HEARTBEAT", since=mark, where=lambda m, mode=mode: m.custom_mode == mode)
        assert hb.system_status == MAV.MAV_STATE_CRITICAL
    probe.run_until(t_fs[2] + 3.5)
    assert local(probe, 2)[2] == pytest.approx(z0[2], abs=0.2)     # a failsafe LAND waits 4 s...
    probe.run_until(max(t_fs.values()) + 6.0)
    assert local(probe, 2)[5] > 0.3                                 # ...then descends
    assert local(probe, 4)[2] < z0[4] - 2.0                         # RTL climbs to RTL_ALT (15 m) first
    probe.heartbeat_to |= set(actions)
    mark = probe.mark()
    for s, (_, mode) in actions.items():
        assert probe.wait_msg(s, "STATUSTEXT", since=mark, where=lambda m: m.text == "GCS Failsafe Cleared")
        hb = probe.wait_msg(s, "HEARTBEAT", since=probe.mark())
        assert hb.custom_mode == mode and hb.system_status == MAV.MAV_STATE_ACTIVE   # the mode stays, as ArduPilot


def test_gcs_failsafe_needs_a_heartbeat_first_and_does_nothing_disarmed(rig) -> None:
    fleet, probe = rig
    for s in (SILENT, DISARMED):
        probe.send(probe.link.mav.param_set_encode(s, 1, b"FS_GCS_ENABLE", 5.0, MAV.MAV_PARAM_TYPE_INT8), s)
        assert probe.wait_msg(s, "PARAM_VALUE", where=lambda m: m.param_id == "FS_GCS_ENABLE") is not None
    probe.heartbeat_to.discard(DISARMED)
    mark = probe.mark()
    probe.run_for(7.0)
    silent = [r.msg.text for r in probe.messages(SILENT, "STATUSTEXT", mark)]
    assert not any(t.startswith("GCS Failsafe") for t in silent)   # never heard a GCS: no failsafe
    assert probe.last(SILENT, "HEARTBEAT").custom_mode == GUIDED
    disarmed = [r.msg.text for r in probe.messages(DISARMED, "STATUSTEXT", mark)]
    assert "GCS Failsafe" in disarmed                                # announced...
    assert probe.last(DISARMED, "HEARTBEAT").custom_mode == GUIDED   # ...but nothing done
    assert probe.last(DISARMED, "HEARTBEAT").system_status == MAV.MAV_STATE_CRITICAL


def test_rtl_land_loiter_and_brake_fly_as_copter(rig) -> None:
    """Four vehicles at once: RTL goes home and lands, LAND slows below LAND_ALT_LOW, LOITER with the
    throttle stick at its minimum (no RC, as SITL's default input) descends and lands, BRAKE stops and holds."""
    fleet, probe = rig
    rtl, land, loiter, brake = 7, 6, 8, 5
    for s, name, value in ((rtl, b"RTL_ALT", 1200), (rtl, b"RTL_LOIT_TIME", 1000), (rtl, b"LAND_ALT_LOW", 200),
                           (land, b"LAND_ALT_LOW", 300)):
        probe.send(probe.link.mav.param_set_encode(s, 1, name, float(value), MAV.MAV_PARAM_TYPE_INT32), s)
    away = np.array([20.0, 10.0, -12.0])
    local_target(probe, rtl, MASK_POSITION, pos=away)            # (already there if the global test ran)
    end = fleet.sim_time() + 15.0
    while np.linalg.norm(local(probe, rtl)[:3] - away) > 0.3 and fleet.sim_time() < end:
        probe.run_for(0.5)
    t_go = stream_setpoints(probe, 3.0, lambda: local_target(probe, brake, MASK_VELOCITY, vel=(5.0, 0.0, 0.0)))
    assert local(probe, brake)[3] == pytest.approx(5.0, abs=0.2)
    start = local(probe, rtl)[:3]
    assert np.linalg.norm(start - away) < 0.3
    mark = probe.mark()
    assert probe.command(brake, MAV.MAV_CMD_DO_SET_MODE, CUSTOM, BRAKE) == MAV.MAV_RESULT_ACCEPTED
    assert probe.command(rtl, MAV.MAV_CMD_NAV_RETURN_TO_LAUNCH) == MAV.MAV_RESULT_ACCEPTED
    assert probe.command(land, MAV.MAV_CMD_NAV_LAND) == MAV.MAV_RESULT_ACCEPTED
    assert probe.command(loiter, MAV.MAV_CMD_DO_SET_MODE, CUSTOM, LOITER) == MAV.MAV_RESULT_ACCEPTED
    probe.run_until(t_go + 6.0)
    vz_loiter = max(r.msg.vz for r in probe.messages(loiter, "LOCAL_POSITION_NED", mark))
    assert vz_loiter == pytest.approx(2.5, abs=0.15)             # PILOT_SPEED_UP, as PILOT_SPEED_DN is 0
    probe.run_for(18.0)
    lands = [r.msg for r in probe.messages(land, "LOCAL_POSITION_NED", mark)]
    high = [m.vz for m in lands if m.z < -6.0 and m.vz > 0.2]
    low = [m.vz for m in lands if -2.0 < m.z < -0.5]
    assert max(high) == pytest.approx(1.5, abs=0.1)              # WPNAV_SPEED_DN above LAND_ALT_LOW
    assert np.mean(low) == pytest.approx(0.5, abs=0.05)          # LAND_SPEED below it
    for s in (land, rtl):
        assert "Disarming motors" in [r.msg.text for r in probe.messages(s, "STATUSTEXT", mark)]
        hb = probe.last(s, "HEARTBEAT")
        assert not hb.base_mode & MAV.MAV_MODE_FLAG_SAFETY_ARMED and hb.system_status == MAV.MAV_STATE_STANDBY
    assert probe.last(rtl, "HEARTBEAT").custom_mode == RTL
    assert np.linalg.norm(local(probe, rtl)[:3]) < 0.5            # back on the ground at home
    route = [r.msg for r in probe.messages(rtl, "LOCAL_POSITION_NED", mark)]
    assert min(m.z for m in route) == pytest.approx(start[2], abs=0.3)   # RTL_ALT 12 m: no climb from 12 m
    assert probe.last(loiter, "HEARTBEAT").system_status == MAV.MAV_STATE_STANDBY   # landed in LOITER
    assert probe.last(brake, "HEARTBEAT").custom_mode == BRAKE
    assert np.linalg.norm(local(probe, brake)[3:6]) < 0.05                          # braked, and holds
