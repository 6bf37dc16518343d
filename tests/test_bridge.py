"""mavlink_bridge: frames, routing by system id, command retry, setpoint encoders, telemetry."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mavlink_bridge import commands
from mavlink_bridge.dialect import MAV, MASK_VELOCITY_YAW, MASK_VELOCITY_YAW_RATE, new_codec
from mavlink_bridge.frames import SITL_HOME, Site, enu_to_ned, geodetic_offset_ned, ned_offset_geodetic, ned_to_enu
from mavlink_bridge.link import Link, parse_url
from mavlink_bridge.setpoints import attitude_setpoint, euler_to_quaternion, velocity_setpoint
from mavlink_bridge.telemetry import CommandAck, GlobalPosition, Heartbeat, decode

coords = st.floats(-1e4, 1e4, allow_nan=False)


# ------------------------------------------------------------------------------ frames
def test_enu_ned_axes() -> None:
    # x east, y north, z up  <->  north, east, down
    np.testing.assert_array_equal(enu_to_ned([1.0, 2.0, 3.0]), [2.0, 1.0, -3.0])
    np.testing.assert_array_equal(ned_to_enu([2.0, 1.0, -3.0]), [1.0, 2.0, 3.0])


@given(st.lists(st.tuples(coords, coords, coords), min_size=1, max_size=5))
def test_enu_ned_round_trip(points) -> None:
    p = np.array(points)
    np.testing.assert_array_equal(ned_to_enu(enu_to_ned(p)), p)


def test_site_places_scenario_axes_on_the_earth() -> None:
    site = Site()
    lat0, lon0, alt0 = site.to_geodetic(np.zeros(3))
    assert (float(lat0), float(lon0)) == pytest.approx(SITL_HOME[:2], abs=1e-12)
    assert float(alt0) == pytest.approx(SITL_HOME[2] + 10.0)  # z = 0 is z0_height above the ground
    lat, lon, _ = site.to_geodetic(np.array([0.0, 100.0, 0.0]))  # 100 m north
    assert float(lat) > SITL_HOME[0] and float(lon) == pytest.approx(SITL_HOME[1], abs=1e-9)
    assert (float(lat) - SITL_HOME[0]) * 111_000 == pytest.approx(100.0, rel=0.01)
    lat, lon, _ = site.to_geodetic(np.array([100.0, 0.0, 0.0]))  # 100 m east
    assert float(lon) > SITL_HOME[1] and float(lat) == pytest.approx(SITL_HOME[0], abs=1e-6)


@settings(max_examples=50)
@given(st.floats(-500, 500), st.floats(-500, 500), st.floats(-50, 200))
def test_site_round_trip_is_exact_to_a_millimetre(x, y, z) -> None:
    site = Site(47.4, 8.5, 400.0, 12.0)
    p = np.array([x, y, z])
    np.testing.assert_allclose(site.from_geodetic(*site.to_geodetic(p)), p, atol=1e-3)


def test_offsets_between_geodetic_points() -> None:
    lat, lon, alt = ned_offset_geodetic(np.array([30.0, -40.0, -5.0]), *SITL_HOME)
    np.testing.assert_allclose(geodetic_offset_ned(lat, lon, alt, *SITL_HOME), [30.0, -40.0, -5.0], atol=1e-6)


def test_a_bad_site_is_refused() -> None:
    with pytest.raises(ValueError, match="latitude"):
        Site(latitude=91.0)


# ------------------------------------------------------------------------------ link
def test_parse_url_errors_name_the_problem() -> None:
    assert parse_url("udpin:127.0.0.1:14550").port == 14550
    for bad, words in [("udp:1.2.3.4:5", "expected"), ("udpin:127.0.0.1:x", "not a number"),
                       ("udpout:127.0.0.1:0", "out of range"), ("tcp::5760", "no host")]:
        with pytest.raises(ValueError, match=words):
            parse_url(bad)


@pytest.fixture
def ground_and_vehicles():
    gcs = Link("udpin:127.0.0.1:0")
    port = gcs.local_address[1]
    vehicles = [Link(f"udpout:127.0.0.1:{port}", system=s, component=1) for s in (1, 2, 3)]
    try:
        yield gcs, vehicles
    finally:
        for link in (gcs, *vehicles):
            link.close()


def _heartbeat(link: Link) -> None:
    link.send(link.mav.heartbeat_encode(MAV.MAV_TYPE_QUADROTOR, MAV.MAV_AUTOPILOT_ARDUPILOTMEGA, 81, 0, 3))


def _drain(link: Link, seconds: float = 0.3) -> list:
    got = link.recv(seconds)
    got += link.recv(0.05)
    return got


def test_many_vehicles_on_one_socket_each_get_only_their_own_commands(ground_and_vehicles) -> None:
    gcs, vehicles = ground_and_vehicles
    for v in vehicles:
        _heartbeat(v)
    heard = _drain(gcs)
    assert sorted(m.get_srcSystem() for m in heard) == [1, 2, 3]
    assert set(gcs.peers) == {1, 2, 3} and len(set(gcs.peers.values())) == 3  # three addresses
    for target in (3, 1, 2):
        gcs.send(commands.arm().encode(gcs.mav, target), target)
    for v, sysid in zip(vehicles, (1, 2, 3)):
        got = _drain(v)
        assert [m.target_system for m in got] == [sysid], f"vehicle {sysid} got {got}"
        assert got[0].command == MAV.MAV_CMD_COMPONENT_ARM_DISARM and got[0].param1 == 1.0


def test_a_message_for_system_zero_reaches_every_vehicle(ground_and_vehicles) -> None:
    gcs, vehicles = ground_and_vehicles
    for v in vehicles:
        _heartbeat(v)
    _drain(gcs)
    gcs.send(gcs.mav.heartbeat_encode(MAV.MAV_TYPE_GCS, MAV.MAV_AUTOPILOT_INVALID, 0, 0, 4), 0)
    for v in vehicles:
        got = _drain(v)
        assert [m.get_type() for m in got] == ["HEARTBEAT"] and got[0].get_srcSystem() == 255


def test_frames_are_mavlink2_and_garbage_is_counted_not_raised(ground_and_vehicles) -> None:
    gcs, vehicles = ground_and_vehicles
    _heartbeat(vehicles[0])
    (m,) = _drain(gcs)
    assert m.get_msgbuf()[0] == 0xFD  # MAVLink 2 magic
    vehicles[0].send_raw(b"\x00not mavlink at all\xff" * 3, gcs.local_address)
    assert _drain(gcs) == [] and gcs.stats["bad"] >= 1


def test_forward_copies_traffic_to_a_watcher() -> None:
    watcher = Link("udpin:127.0.0.1:0")
    gcs = Link("udpin:127.0.0.1:0", forward=f"udpout:127.0.0.1:{watcher.local_address[1]}")
    vehicle = Link(f"udpout:127.0.0.1:{gcs.local_address[1]}", system=7, component=1)
    try:
        _heartbeat(vehicle)
        _drain(gcs)
        gcs.send(commands.arm().encode(gcs.mav, 7), 7)
        seen = _drain(watcher)
        assert [(m.get_type(), m.get_srcSystem()) for m in seen] == [("HEARTBEAT", 7), ("COMMAND_LONG", 255)]
    finally:
        for link in (watcher, gcs, vehicle):
            link.close()


# ------------------------------------------------------------------------------ commands
class _FakeWire:
    def __init__(self) -> None:
        self.sent: list = []

    def __call__(self, msg, target) -> int:
        self.sent.append((msg, target))
        return 1


def test_command_is_resent_until_acknowledged_then_left_alone() -> None:
    wire = _FakeWire()
    tracker = commands.CommandTracker(wire, new_codec(255, 190), timeout=1.0, attempts=5)
    entry = tracker.send(4, commands.set_mode(4), now=0.0)
    tracker.poll(0.5)
    assert len(wire.sent) == 1
    tracker.poll(1.1)
    assert len(wire.sent) == 2 and wire.sent[1][0].confirmation == 1  # a resend counts up
    tracker.on_ack(CommandAck(4, MAV.MAV_CMD_DO_SET_MODE, MAV.MAV_RESULT_ACCEPTED), 1.3)
    tracker.poll(5.0)
    assert len(wire.sent) == 2 and entry.state == commands.ACCEPTED


def test_command_without_ack_is_given_up_with_a_clear_message() -> None:
    wire = _FakeWire()
    tracker = commands.CommandTracker(wire, new_codec(255, 190), timeout=1.0, attempts=3)
    entry = tracker.send(2, commands.arm(), now=0.0)
    given_up = []
    for t in np.arange(0.0, 6.0, 0.25):
        given_up += tracker.poll(float(t))
    assert len(wire.sent) == 3 and given_up == [entry] and entry.state == commands.NO_ACK
    assert entry.describe() == "COMPONENT_ARM_DISARM to system 2: no acknowledgement after 3 attempts"


def test_a_refusal_is_not_taken_for_success_and_an_ack_from_another_system_is_ignored() -> None:
    tracker = commands.CommandTracker(_FakeWire(), new_codec(255, 190))
    entry = tracker.send(2, commands.arm(), now=0.0)
    tracker.on_ack(CommandAck(3, MAV.MAV_CMD_COMPONENT_ARM_DISARM, MAV.MAV_RESULT_ACCEPTED), 0.1)
    assert entry.state == commands.PENDING
    tracker.on_ack(CommandAck(2, MAV.MAV_CMD_COMPONENT_ARM_DISARM, MAV.MAV_RESULT_FAILED), 0.2)
    assert entry.state == commands.REJECTED and entry.describe().endswith("FAILED")


def test_command_builders_match_arducopter() -> None:
    codec = new_codec(255, 190)
    m = commands.set_mode(4).encode(codec, 2)
    assert (m.command, m.param1, m.param2, m.target_system, m.target_component) == (176, 1.0, 4.0, 2, 1)
    m = commands.takeoff(12.5).encode(codec, 2)
    assert (m.command, m.param7) == (22, 12.5)
    m = commands.message_interval(MAV.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, 10).encode(codec, 2)
    assert (m.command, m.param1, m.param2) == (511, 33.0, 100000.0)


# ------------------------------------------------------------------------------ setpoints
def _round_trip(msg, sender=None):
    """``msg`` packed by ``sender`` (default: a ground station's codec) and decoded again."""
    (decoded,) = new_codec(1, 1).parse_buffer(msg.pack(sender or new_codec(255, 190)))
    return decoded


def test_velocity_setpoint_fields_survive_the_wire() -> None:
    codec = new_codec(255, 190)
    m = _round_trip(velocity_setpoint(codec, 5, (1.5, -2.0, 0.25)))
    assert m.get_type() == "SET_POSITION_TARGET_LOCAL_NED"
    assert (m.target_system, m.target_component, m.coordinate_frame) == (5, 1, MAV.MAV_FRAME_LOCAL_NED)
    assert m.type_mask == MASK_VELOCITY_YAW_RATE and m.yaw_rate == 0.0  # holds heading
    assert (m.vx, m.vy, m.vz) == pytest.approx((1.5, -2.0, 0.25))
    m = _round_trip(velocity_setpoint(codec, 5, (0.0, 0.0, 0.0), yaw=1.0))
    assert m.type_mask == MASK_VELOCITY_YAW and m.yaw == pytest.approx(1.0)
    with pytest.raises(ValueError, match="finite"):
        velocity_setpoint(codec, 5, (math.nan, 0.0, 0.0))


def test_attitude_setpoint_quaternion_and_climb_rate_thrust() -> None:
    codec = new_codec(255, 190)
    m = _round_trip(attitude_setpoint(codec, 3, 0.1, -0.2, 0.7, 0.5))
    assert m.get_type() == "SET_ATTITUDE_TARGET" and m.target_system == 3 and m.thrust == pytest.approx(0.5)
    w, x, y, z = m.q
    # Back to Euler (ZYX): the angles that went in.
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = math.asin(2 * (w * y - z * x))
    yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    assert (roll, pitch, yaw) == pytest.approx((0.1, -0.2, 0.7), abs=1e-6)
    assert np.linalg.norm(euler_to_quaternion(0.3, 0.2, 0.1)) == pytest.approx(1.0)


# ------------------------------------------------------------------------------ telemetry
def test_global_position_is_decoded_into_si_units() -> None:
    codec = new_codec(4, 1)
    msg = codec.global_position_int_encode(12_345, -353632610, 1491652300, 594_000, 10_000, 150, -20, 5, 9000)
    rec = decode(_round_trip(msg, codec))
    assert isinstance(rec, GlobalPosition) and rec.system == 4
    assert (rec.latitude, rec.longitude) == pytest.approx((-35.363261, 149.16523))
    assert (rec.altitude, rec.relative_altitude, rec.time_boot) == pytest.approx((594.0, 10.0, 12.345))
    assert rec.velocity_ned == pytest.approx((1.5, -0.2, 0.05))
    assert rec.heading == pytest.approx(math.pi / 2)


def test_heartbeat_armed_flag() -> None:
    codec = new_codec(2, 1)
    hb = decode(_round_trip(codec.heartbeat_encode(2, 3, 217, 4, 4), codec))
    assert isinstance(hb, Heartbeat) and hb.armed and hb.custom_mode == 4 and not hb.is_gcs
    assert not decode(_round_trip(codec.heartbeat_encode(2, 3, 89, 4, 3), codec)).armed
