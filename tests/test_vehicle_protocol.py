"""What simulated vehicles answer on the wire, as ArduPilot Copter SITL does: boot, heartbeats,
arming refusals and their reasons, every command's COMMAND_ACK, streams and intervals, params.

One fleet for the module (each test uses its own vehicle), at 10x real time; times are the
fleet's simulated seconds.
"""

from __future__ import annotations

import math

import pytest

from mavlink_bridge.dialect import BRAKE, GUIDED, LOITER, MAV, STABILIZE
from vehicle_sim.fleet import SimulatedFleet
from vehicle_sim.homes import homes_on_line
from vehicle_sim.probe import Probe

SPEEDUP = 10.0
ARM_DELAY = 30.0       # origin (home) at 13.5 s, position estimate at 30 s of simulated time
ACCEPTED, TEMP, DENIED, UNSUPPORTED, FAILED = (MAV.MAV_RESULT_ACCEPTED, MAV.MAV_RESULT_TEMPORARILY_REJECTED,
                                              MAV.MAV_RESULT_DENIED, MAV.MAV_RESULT_UNSUPPORTED, MAV.MAV_RESULT_FAILED)
CUSTOM = MAV.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED


@pytest.fixture(scope="module")
def rig():
    probe = Probe()
    fleet = SimulatedFleet(homes_on_line(6), out=("127.0.0.1", probe.port), speedup=SPEEDUP, arm_delay=ARM_DELAY)
    probe.fleet = fleet
    try:
        fleet.start()
        for v in fleet.vehicles:
            assert probe.wait_msg(v.sysid, "HEARTBEAT", timeout=5) is not None
        yield fleet, probe
    finally:
        fleet.stop()
        probe.close()


def set_mode(probe: Probe, sysid: int, mode: int) -> int | None:
    return probe.command(sysid, MAV.MAV_CMD_DO_SET_MODE, CUSTOM, mode)


def texts(probe: Probe, sysid: int, since: int = 0) -> list[tuple[int, str]]:
    return [(r.msg.severity, r.msg.text) for r in probe.messages(sysid, "STATUSTEXT", since)]


def test_boot_heartbeats_and_nothing_else_until_asked(rig) -> None:
    fleet, probe = rig
    probe.run_until(3.0)
    for v in fleet.vehicles:
        kinds = {r.msg.get_type() for r in probe.messages(v.sysid, "HEARTBEAT")} | \
                {r.msg.get_type() for r in probe.log if r.msg.get_srcSystem() == v.sysid}
        assert kinds <= {"HEARTBEAT", "STATUSTEXT"}, kinds
        beats = probe.messages(v.sysid, "HEARTBEAT")
        first, later = beats[0].msg, beats[-1].msg
        assert (first.type, first.autopilot, first.mavlink_version) == (MAV.MAV_TYPE_QUADROTOR,
                                                                        MAV.MAV_AUTOPILOT_ARDUPILOTMEGA, 3)
        assert (first.base_mode, first.custom_mode, first.system_status) == (89, STABILIZE, MAV.MAV_STATE_BOOT)
        assert (later.base_mode, later.custom_mode, later.system_status) == (81, STABILIZE, MAV.MAV_STATE_STANDBY)
        sims = [r.sim for r in beats]
        rate = (len(sims) - 1) / (sims[-1] - sims[0])
        assert 0.9 <= rate <= 1.1
        assert any("ArduCopter V4.7" in t for _, t in texts(probe, v.sysid))


def test_arming_is_refused_with_the_reason_until_the_ekf_is_ready(rig) -> None:
    fleet, probe = rig
    sysid = 1
    assert fleet.sim_time() < 0.45 * ARM_DELAY
    assert probe.command(sysid, MAV.MAV_CMD_GET_HOME_POSITION) == FAILED
    assert set_mode(probe, sysid, GUIDED) == ACCEPTED        # any mode while disarmed, as SITL
    mark = probe.mark()
    assert probe.command(sysid, MAV.MAV_CMD_COMPONENT_ARM_DISARM, 1) == FAILED
    assert (MAV.MAV_SEVERITY_CRITICAL, "Arm: AHRS: waiting for home") in texts(probe, sysid, mark)

    probe.run_until(0.45 * ARM_DELAY + 0.2)
    mark = probe.mark()
    assert probe.command(sysid, MAV.MAV_CMD_GET_HOME_POSITION) == ACCEPTED
    home = probe.wait_msg(sysid, "HOME_POSITION", since=mark)
    assert home is not None and abs(home.latitude * 1e-7 - fleet.vehicles[0].home.latitude) < 1e-7
    assert probe.command(sysid, MAV.MAV_CMD_COMPONENT_ARM_DISARM, 1) == FAILED
    assert (MAV.MAV_SEVERITY_CRITICAL, "Arm: Need Position Estimate") in texts(probe, sysid, mark)
    assert not probe.last(sysid, "HEARTBEAT").base_mode & MAV.MAV_MODE_FLAG_SAFETY_ARMED

    probe.run_until(ARM_DELAY + 0.1)
    mark = probe.mark()
    assert probe.command(sysid, MAV.MAV_CMD_COMPONENT_ARM_DISARM, 1) == ACCEPTED
    hb = probe.wait_msg(sysid, "HEARTBEAT", since=mark, where=lambda m: m.base_mode & MAV.MAV_MODE_FLAG_SAFETY_ARMED)
    assert (hb.base_mode, hb.custom_mode, hb.system_status) == (217, GUIDED, MAV.MAV_STATE_STANDBY)
    assert (MAV.MAV_SEVERITY_INFO, "Arming motors") in texts(probe, sysid, mark)
    assert probe.command(sysid, MAV.MAV_CMD_COMPONENT_ARM_DISARM, 1) == ACCEPTED   # already armed
    assert probe.command(sysid, MAV.MAV_CMD_COMPONENT_ARM_DISARM, 0) == ACCEPTED   # landed: disarm is fine
    assert probe.command(sysid, MAV.MAV_CMD_COMPONENT_ARM_DISARM, 0) == ACCEPTED   # already disarmed


def test_armed_on_the_ground_it_disarms_itself_after_disarm_delay(rig) -> None:
    fleet, probe = rig
    sysid = 2
    probe.run_until(ARM_DELAY + 0.1)
    assert set_mode(probe, sysid, GUIDED) == ACCEPTED
    mark = probe.mark()
    assert probe.command(sysid, MAV.MAV_CMD_COMPONENT_ARM_DISARM, 1) == ACCEPTED
    off = probe.wait_for(lambda r: r.msg.get_srcSystem() == sysid and r.msg.get_type() == "STATUSTEXT"
                         and r.msg.text == "Disarming motors", timeout=5, since=mark)
    assert off is not None
    assert not probe.wait_msg(sysid, "HEARTBEAT", since=probe.mark()).base_mode & MAV.MAV_MODE_FLAG_SAFETY_ARMED
    events = {text: t for t, _, text in fleet.autopilots[sysid - 1].events}   # the vehicle's own clock
    assert events["Disarming motors"] - events["Arming motors"] == pytest.approx(10.0, abs=0.05)   # DISARM_DELAY


def test_command_acks_match_arducopter(rig) -> None:
    fleet, probe = rig
    s = 3
    probe.run_until(ARM_DELAY + 0.1)
    cmd = probe.command
    assert cmd(s, 31999) == UNSUPPORTED                                           # unknown command
    assert cmd(s, MAV.MAV_CMD_COMPONENT_ARM_DISARM, 2) == UNSUPPORTED              # neither arm nor disarm
    assert cmd(s, MAV.MAV_CMD_DO_SET_MODE, 0, GUIDED) == DENIED                    # no custom-mode flag
    mark = probe.mark()
    assert cmd(s, MAV.MAV_CMD_DO_SET_MODE, CUSTOM, 3) == FAILED                    # AUTO: not in this vehicle
    assert (MAV.MAV_SEVERITY_WARNING, "No such mode 3") in texts(probe, s, mark)
    assert cmd(s, MAV.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 10) == FAILED         # disarmed
    assert probe.command_int(s, MAV.MAV_CMD_NAV_TAKEOFF, MAV.MAV_FRAME_GLOBAL, [], 0, 0, 10) == DENIED  # frame
    assert cmd(s, MAV.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, 0) == FAILED
    mark = probe.mark()
    assert cmd(s, MAV.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, 1) == ACCEPTED
    version = probe.wait_msg(s, "AUTOPILOT_VERSION", since=mark)
    assert version.flight_sw_version >> 16 == 0x0407 and version.capabilities & MAV.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    assert cmd(s, MAV.MAV_CMD_REQUEST_MESSAGE, 55555) == FAILED                    # no such message here
    assert cmd(s, MAV.MAV_CMD_SET_MESSAGE_INTERVAL, 55555, 1e5) == DENIED
    assert cmd(s, MAV.MAV_CMD_NAV_RETURN_TO_LAUNCH) == ACCEPTED                   # modes change while disarmed
    mark = probe.mark()
    assert cmd(s, MAV.MAV_CMD_COMPONENT_ARM_DISARM, 1) == FAILED
    assert (MAV.MAV_SEVERITY_CRITICAL, "Arm: RTL mode not armable") in texts(probe, s, mark)
    assert cmd(s, MAV.MAV_CMD_NAV_LAND) == ACCEPTED
    assert cmd(s, MAV.MAV_CMD_NAV_LOITER_UNLIM) == ACCEPTED
    assert probe.wait_msg(s, "HEARTBEAT", since=probe.mark(), where=lambda m: m.custom_mode == LOITER) is not None
    # SET_MODE (message 11) is acknowledged as command 11
    mark = probe.mark()
    probe.send(probe.link.mav.set_mode_encode(s, CUSTOM, BRAKE), s)
    ack = probe.wait_msg(s, "COMMAND_ACK", since=mark, where=lambda m: m.command == MAV.MAVLINK_MSG_ID_SET_MODE)
    assert ack.result == ACCEPTED
    assert probe.wait_msg(s, "HEARTBEAT", since=mark, where=lambda m: m.custom_mode == BRAKE) is not None
    assert set_mode(probe, s, GUIDED) == ACCEPTED
    assert cmd(s, MAV.MAV_CMD_COMPONENT_ARM_DISARM, 1) == ACCEPTED
    assert cmd(s, MAV.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 5) == ACCEPTED
    probe.wait_msg(s, "HEARTBEAT", since=probe.mark(), where=lambda m: m.system_status == MAV.MAV_STATE_ACTIVE)
    assert cmd(s, MAV.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 8) == FAILED          # flying: no second takeoff
    assert cmd(s, MAV.MAV_CMD_COMPONENT_ARM_DISARM, 0) == FAILED                   # not while flying...
    mark = probe.mark()
    assert cmd(s, MAV.MAV_CMD_COMPONENT_ARM_DISARM, 0, 21196) == ACCEPTED          # ...unless forced
    hb = probe.wait_msg(s, "HEARTBEAT", since=mark)
    assert not hb.base_mode & MAV.MAV_MODE_FLAG_SAFETY_ARMED


def test_streams_follow_request_data_stream_set_message_interval_and_request_message(rig) -> None:
    fleet, probe = rig
    s = 4
    probe.run_until(ARM_DELAY + 0.1)
    probe.send(probe.link.mav.request_data_stream_encode(s, 1, MAV.MAV_DATA_STREAM_ALL, 4, 1), s)
    probe.run_for(0.5)
    mark = probe.mark()
    probe.run_for(5.0)

    def rate(kind: str) -> float:
        """Messages per simulated second since ``mark`` (the vehicle's time_boot_ms where it has one)."""
        got = probe.messages(s, kind, mark)
        ts = [r.msg.time_boot_ms / 1000 if hasattr(r.msg, "time_boot_ms") else r.sim for r in got]
        return (len(ts) - 1) / (ts[-1] - ts[0]) if len(ts) > 2 else 0.0

    for kind in ("GLOBAL_POSITION_INT", "LOCAL_POSITION_NED", "ATTITUDE", "SYS_STATUS", "BATTERY_STATUS",
                 "EKF_STATUS_REPORT", "VFR_HUD", "GPS_RAW_INT"):
        assert rate(kind) == pytest.approx(4.0, rel=0.1), kind
    assert rate("HEARTBEAT") == pytest.approx(1.0, rel=0.15)
    assert not probe.messages(s, "EXTENDED_SYS_STATE", mark)         # not in any stream, as in SITL

    assert probe.command(s, MAV.MAV_CMD_SET_MESSAGE_INTERVAL, MAV.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, 1e5) == ACCEPTED
    assert probe.command(s, MAV.MAV_CMD_SET_MESSAGE_INTERVAL, MAV.MAVLINK_MSG_ID_EXTENDED_SYS_STATE, 5e5) == ACCEPTED
    assert probe.command(s, MAV.MAV_CMD_SET_MESSAGE_INTERVAL, MAV.MAVLINK_MSG_ID_ATTITUDE, -1) == ACCEPTED
    probe.run_for(0.3)
    mark = probe.mark()
    probe.run_for(4.0)
    assert rate("GLOBAL_POSITION_INT") == pytest.approx(10.0, rel=0.1)
    assert rate("EXTENDED_SYS_STATE") == pytest.approx(2.0, rel=0.15)
    assert probe.last(s, "EXTENDED_SYS_STATE").landed_state == MAV.MAV_LANDED_STATE_ON_GROUND
    assert len(probe.messages(s, "ATTITUDE", mark)) <= 1
    assert rate("SYS_STATUS") == pytest.approx(4.0, rel=0.1)        # the rest of its stream is untouched

    mark = probe.mark()
    assert probe.command(s, MAV.MAV_CMD_GET_MESSAGE_INTERVAL, MAV.MAVLINK_MSG_ID_GLOBAL_POSITION_INT) == ACCEPTED
    assert probe.wait_msg(s, "MESSAGE_INTERVAL", since=mark).interval_us == 100000
    assert probe.command(s, MAV.MAV_CMD_REQUEST_MESSAGE, MAV.MAVLINK_MSG_ID_HOME_POSITION) == ACCEPTED
    assert probe.wait_msg(s, "HOME_POSITION", since=mark) is not None
    probe.send(probe.link.mav.request_data_stream_encode(s, 1, MAV.MAV_DATA_STREAM_ALL, 0, 0), s)
    probe.run_for(0.3)
    mark = probe.mark()
    probe.run_for(2.0)
    left = {r.msg.get_type() for r in probe.log[mark:] if r.msg.get_srcSystem() == s}
    assert left <= {"HEARTBEAT", "STATUSTEXT", "EXTENDED_SYS_STATE"}, left


def test_parameters_answer_as_ardupilot(rig) -> None:
    fleet, probe = rig
    s = 5
    for name in ("MAV_SYSID", "SYSID_THISMAV"):
        mark = probe.mark()
        probe.send(probe.link.mav.param_request_read_encode(s, 1, name.encode(), -1), s)
        pv = probe.wait_msg(s, "PARAM_VALUE", since=mark)
        assert pv.param_id == name and pv.param_value == s and pv.param_type == MAV.MAV_PARAM_TYPE_INT16
    mark = probe.mark()
    probe.send(probe.link.mav.param_request_list_encode(s, 1), s)
    first = probe.wait_msg(s, "PARAM_VALUE", since=mark)
    count = first.param_count
    probe.run_for(count / 100.0 + 1.0)
    values = {r.msg.param_id: r.msg for r in probe.messages(s, "PARAM_VALUE", mark)}
    assert len(values) == count and sorted(m.param_index for m in values.values()) == list(range(count))
    for name, default in (("WPNAV_SPEED", 1000), ("WPNAV_ACCEL", 250), ("WPNAV_SPEED_UP", 250), ("WPNAV_SPEED_DN", 150),
                          ("ANGLE_MAX", 3000), ("LAND_SPEED", 50), ("DISARM_DELAY", 10), ("GUID_TIMEOUT", 3),
                          ("FS_GCS_TIMEOUT", 5), ("RTL_ALT", 1500)):
        assert values[name].param_value == pytest.approx(default), name
    mark = probe.mark()
    probe.send(probe.link.mav.param_set_encode(s, 1, b"WPNAV_SPEED", 500.0, MAV.MAV_PARAM_TYPE_REAL32), s)
    probe.send(probe.link.mav.param_set_encode(s, 1, b"NO_SUCH_PARAM", 1.0, MAV.MAV_PARAM_TYPE_REAL32), s)
    echo = probe.wait_msg(s, "PARAM_VALUE", since=mark)
    assert echo.param_id == "WPNAV_SPEED" and echo.param_value == 500.0
    probe.pump(0.3)
    assert {r.msg.param_id for r in probe.messages(s, "PARAM_VALUE", mark)} == {"WPNAV_SPEED"}


def test_messages_for_another_system_are_ignored(rig) -> None:
    fleet, probe = rig
    s = 6
    probe.run_until(ARM_DELAY + 0.1)
    # addressed to system 99 but delivered to vehicle 6's socket: no answer, no effect
    assert probe.command(s, MAV.MAV_CMD_DO_SET_MODE, CUSTOM, GUIDED, target=99, timeout=1.0) is None
    assert probe.last(s, "HEARTBEAT").custom_mode == STABILIZE
    # addressed to every system (0): answered
    assert probe.command(s, MAV.MAV_CMD_DO_SET_MODE, CUSTOM, GUIDED, target=0) == ACCEPTED
    assert probe.wait_msg(s, "HEARTBEAT", since=probe.mark(), where=lambda m: m.custom_mode == GUIDED) is not None
    assert math.isfinite(fleet.sim_time())
