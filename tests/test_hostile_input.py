"""Hostile and broken input at the ground station, over a real loopback UDP socket.

A :class:`~gcs.station.mission.GroundStation` of three vehicles (systems 1-3, each heard from
its own address, positions, parameters and a command in flight) is the target. Hypothesis throws
datagrams at its :class:`~mavlink_bridge.link.Link` from another socket: random bytes, real
frames (from the .tlogs in ``tests/data/tlogs``, ArduPilot SITL's and the synthetic one) with
bits flipped, bytes changed, cut short, stretched, spliced or given an unknown message id, and
well-formed messages from systems outside the scenario. For every datagram:

* nothing raises, in the link or in the station's ``_receive``;
* the link's counters move exactly as a fresh pymavlink decoder of that datagram alone says
  (``bad``, ``truncated``, ``unknown`` by id, messages by sender), so a cut frame never spills
  into the next datagram;
* the fleet state (pickled), the routing of the scenario's systems, the outstanding commands
  and the station's events are what they were: nothing that is not a valid message from a
  scenario vehicle changes the station.

Valid messages from the scenario's own vehicles with arbitrary field values (NaN, infinities,
extreme integers) are taken without an exception. A flood of 50 000 datagrams from another
process leaves the station's 10 Hz setpoint stream and 1 Hz heartbeat going, and is counted.
(A foreign vehicle next to a whole ``formation run`` is in ``test_setpoint_audit.py``.)
"""

from __future__ import annotations

import pickle
import socket
import subprocess
import sys
import time
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from gcs.scenario import load_scenario
from gcs.station.mission import GroundStation
from gcs.station.report import link_report
from mavlink_bridge import commands
from mavlink_bridge.dialect import GUIDED, MAV, new_codec
from mavlink_bridge.link import Link
from mavlink_bridge.tlog import TlogWriter, read_tlog

DATA = Path(__file__).parent / "data" / "tlogs"
SCENARIO = load_scenario(DATA / "synthetic-3.toml")
MEMBERS = (1, 2, 3)
FOREIGN = [s for s in range(1, 256) if s not in MEMBERS]
FRAMES = [bytes(m.get_msgbuf()) for path in ("sitl-copter-2-vehicles-cut.tlog", "synthetic-3.tlog")
          for _, m in read_tlog(DATA / path)]
KNOWN_IDS = set(MAV.mavlink_map)
UNKNOWN_IDS = [i for i in (150_000, 200_000, 0xFFFFFF, 4000, 60_000, 9999) if i not in KNOWN_IDS]

# ----------------------------------------------------------------------------- the oracle


def reference(datagram: bytes) -> tuple[Counter, Counter, Counter]:
    """What a fresh decoder makes of one datagram alone: (counts, senders, unknown ids)."""
    codec = new_codec(255, 0)
    counts: Counter = Counter()
    senders: Counter = Counter()
    unknown: Counter = Counter()
    try:
        msgs = codec.parse_buffer(datagram) or []
    except Exception:
        counts["bad"] += 1
        return counts, senders, unknown
    if codec.buf_len():
        counts["truncated"] += 1
    for m in msgs:
        if m.get_type() == "BAD_DATA":
            counts["bad"] += 1
        elif m.get_msgId() == MAV.MAVLINK_MSG_ID_UNKNOWN:
            counts["unknown"] += 1
            buf = m.get_msgbuf()
            unknown[buf[7] | buf[8] << 8 | buf[9] << 16 if buf[0] == 0xFD else buf[5]] += 1
        else:
            senders[m.get_srcSystem()] += 1
    return counts, senders, unknown


# ----------------------------------------------------------------------------- strategies


def _crc_fixed(frame: bytearray) -> bytes:
    """``frame`` (MAVLink 2, known id) with its CRC recomputed."""
    from pymavlink.generator.mavcrc import x25crc

    msgid = frame[7] | frame[8] << 8 | frame[9] << 16
    n = frame[1]
    crc = x25crc(bytes(frame[1:10 + n]))
    crc.accumulate(bytes([MAV.mavlink_map[msgid].crc_extra]))
    frame[10 + n:12 + n] = crc.crc.to_bytes(2, "little")
    return bytes(frame)


@st.composite
def mutated_frames(draw) -> bytes:
    """A real frame, damaged the ways links and attackers damage them."""
    frame = bytearray(draw(st.sampled_from(FRAMES)))
    how = draw(st.sampled_from(["flip", "byte", "cut", "stretch", "delete", "splice", "length", "unknown_id"]))
    if how == "flip":
        for _ in range(draw(st.integers(1, 4))):
            i = draw(st.integers(0, len(frame) - 1))
            frame[i] ^= 1 << draw(st.integers(0, 7))
    elif how == "byte":
        frame[draw(st.integers(0, len(frame) - 1))] = draw(st.integers(0, 255))
    elif how == "cut":
        frame = frame[:draw(st.integers(1, len(frame) - 1))]
    elif how == "stretch":
        frame += draw(st.binary(min_size=1, max_size=40))
    elif how == "delete":
        i = draw(st.integers(0, len(frame) - 2))
        del frame[i:i + draw(st.integers(1, len(frame) - i - 1))]
    elif how == "splice":
        other = draw(st.sampled_from(FRAMES))
        frame = frame[:draw(st.integers(1, len(frame)))] + other[draw(st.integers(0, len(other) - 1)):]
    elif how == "length":
        frame[1] = draw(st.integers(0, 255).filter(lambda n: n != frame[1]))
    else:  # a well-framed message of an id the dialect does not know
        msgid = draw(st.sampled_from(UNKNOWN_IDS))
        frame[7:10] = msgid.to_bytes(3, "little")
    return bytes(frame)


@st.composite
def foreign_messages(draw) -> bytes:
    """A real message, re-sent well formed (good CRC) by a system outside the scenario."""
    (msg,) = new_codec(255, 0).parse_buffer(draw(st.sampled_from(FRAMES)))
    codec = new_codec(draw(st.sampled_from(FOREIGN)), draw(st.integers(0, 255)))
    return bytes(msg.pack(codec))


@st.composite
def heartbeat_from_strangers(draw) -> bytes:
    """A vehicle of another fleet (or another ground station) announcing itself."""
    codec = new_codec(draw(st.sampled_from(FOREIGN)), 1)
    kind = draw(st.sampled_from([MAV.MAV_TYPE_QUADROTOR, MAV.MAV_TYPE_GCS, MAV.MAV_TYPE_HEXAROTOR]))
    return bytes(codec.heartbeat_encode(kind, MAV.MAV_AUTOPILOT_ARDUPILOTMEGA, 217, GUIDED, 4).pack(codec))


single = st.one_of(st.binary(min_size=0, max_size=300), mutated_frames(), foreign_messages(), heartbeat_from_strangers())
datagrams = st.one_of(single, st.lists(single, min_size=2, max_size=4).map(b"".join))


# ----------------------------------------------------------------------------- the rig


class Rig:
    """A ground station of systems 1-3 with a known state, and an attacker's socket."""

    def __init__(self) -> None:
        self.link = Link("udpin:127.0.0.1:0")
        self.address = ("127.0.0.1", self.link.local_address[1])
        self.vehicles = [Link(f"udpout:127.0.0.1:{self.address[1]}", system=s, component=1) for s in MEMBERS]
        self.attacker = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.attacker.bind(("127.0.0.1", 0))
        self.station = GroundStation(self.link, SCENARIO, list(MEMBERS))
        site = SCENARIO.site
        for k, v in enumerate(self.vehicles):
            lat, lon, alt = (float(c) for c in site.to_geodetic(np.asarray(SCENARIO.starts[k], dtype=float)))
            mav = v.mav
            v.send(mav.heartbeat_encode(MAV.MAV_TYPE_QUADROTOR, MAV.MAV_AUTOPILOT_ARDUPILOTMEGA, 217, GUIDED, 4))
            v.send(mav.global_position_int_encode(1000 + k, int(lat * 1e7), int(lon * 1e7), int(alt * 1e3),
                                                  int(10e3), 10, -20, 0, 9000))
            v.send(mav.attitude_encode(1000 + k, 0.01, -0.02, 1.5, 0.0, 0.0, 0.0))
            v.send(mav.param_value_encode(b"WPNAV_SPEED", 800.0, MAV.MAV_PARAM_TYPE_REAL32, 5, 0))
            v.send(mav.statustext_encode(MAV.MAV_SEVERITY_INFO, b"EKF3 IMU0 origin set"))
        self.drain(len(self.vehicles) * 5, messages=True)
        assert all(self.station.fleet.vehicles[s].position is not None for s in MEMBERS)
        self.station.tracker.send(1, commands.arm(), self.station.clock.now())  # a command awaiting its ack
        self.drain_vehicles()

    def drain(self, n: int, messages: bool = False, timeout: float = 5.0) -> None:
        """Receive until ``n`` more datagrams (or messages) came in, through the station."""
        key = "messages_in" if messages else "datagrams_in"
        goal = self.link.stats[key] + n
        end = time.monotonic() + timeout
        while self.link.stats[key] < goal:
            assert time.monotonic() < end, f"only {self.link.stats[key]} of {goal} {key} arrived"
            self.station._receive(self.link.recv(0.05))

    def drain_vehicles(self) -> None:
        for v in self.vehicles:
            v.recv(0.0)

    def state(self) -> tuple:
        s = self.station
        return (pickle.dumps(s.fleet.vehicles), {k: self.link.peers.get(k) for k in MEMBERS},
                pickle.dumps(s.tracker.pending), list(s.outcome.events))

    def throw(self, datagrams: list[bytes]) -> None:
        for d in datagrams:
            self.attacker.sendto(d, self.address)
        self.drain(len(datagrams))

    def close(self) -> None:
        self.attacker.close()
        for link in (self.link, *self.vehicles):
            link.close()


@pytest.fixture(scope="module")
def rig():
    r = Rig()
    try:
        yield r
    finally:
        r.close()


def _counts(link: Link) -> tuple[Counter, Counter, Counter]:
    return Counter(link.stats), Counter(link.sources), Counter(link.unknown_ids)


def _check_one_batch(rig: Rig, batch: list[bytes], fuzzing: bool = True) -> None:
    expected_counts, expected_senders, expected_unknown = Counter(), Counter(), Counter()
    for d in batch:
        c, s, u = reference(d)
        harmless = not any(m in s for m in MEMBERS)  # a valid message from a vehicle is no attack
        if fuzzing:
            assume(harmless)
        assert harmless
        expected_counts.update(c)
        expected_senders.update(s)
        expected_unknown.update(u)
    before_state = rig.state()
    stats0, sources0, unknown0 = _counts(rig.link)
    ignored0 = dict(rig.station.fleet.ignored)
    rig.throw(batch)
    stats1, sources1, unknown1 = _counts(rig.link)
    assert rig.state() == before_state
    for key in ("bad", "truncated", "unknown"):
        assert stats1[key] - stats0[key] == expected_counts[key], key
    assert stats1["messages_in"] - stats0["messages_in"] == sum(expected_senders.values())
    assert sources1 - sources0 == expected_senders
    assert unknown1 - unknown0 == expected_unknown
    ignored = rig.station.fleet.ignored
    assert not set(ignored) & set(MEMBERS)
    assert all(ignored[k] >= ignored0.get(k, 0) for k in ignored)


FUZZ = settings(max_examples=600, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture,
                                                                        HealthCheck.too_slow])


@FUZZ
@given(batch=st.lists(datagrams, min_size=1, max_size=5))
def test_random_and_mutated_datagrams_are_counted_and_change_nothing(rig, batch) -> None:
    _check_one_batch(rig, batch)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(batch=st.lists(foreign_messages() | heartbeat_from_strangers(), min_size=1, max_size=5))
def test_messages_from_systems_outside_the_scenario_are_counted_by_sender_and_ignored(rig, batch) -> None:
    _check_one_batch(rig, batch)
    assert set(rig.link.sources) - set(MEMBERS)  # they are there to be reported


def test_each_kind_of_bad_input_lands_in_its_own_counter(rig) -> None:
    good = next(f for f in FRAMES if f[0] == 0xFD and (f[7] | f[8] << 8) == 0)  # a HEARTBEAT
    bad_crc = bytearray(good)
    bad_crc[-1] ^= 0xFF
    unknown = bytearray(good)
    unknown[7:10] = UNKNOWN_IDS[0].to_bytes(3, "little")
    stranger = new_codec(42, 1)
    cases = {
        "bad": [b"GET / HTTP/1.1\r\n\r\n", bytes(bad_crc)],
        "truncated": [good[:7], good[:-3]],
        "unknown": [bytes(unknown)],
    }
    for key, batch in cases.items():
        before = rig.link.stats[key]
        _check_one_batch(rig, batch, fuzzing=False)
        assert rig.link.stats[key] > before, key
    assert rig.link.unknown_ids[UNKNOWN_IDS[0]] >= 1
    before = rig.link.sources[42]
    _check_one_batch(rig, [bytes(stranger.heartbeat_encode(MAV.MAV_TYPE_QUADROTOR, 3, 217, GUIDED, 4).pack(stranger))],
                     fuzzing=False)
    assert rig.link.sources[42] == before + 1 and rig.station.fleet.ignored.get(42, 0) >= 1
    report = link_report(rig.link, list(MEMBERS), rig.station.fleet.ignored)
    assert report["bad"] >= 2 and report["truncated"] >= 2 and report["unknown"] >= 1
    assert report["foreign_systems"]["42"] >= 1 and "1" not in report["foreign_systems"]
    assert report["unknown_ids"][str(UNKNOWN_IDS[0])] >= 1


def test_a_cut_frame_does_not_swallow_the_next_datagram(rig) -> None:
    v = rig.vehicles[0]
    # Half a frame (a length byte promising 255 bytes), then a heartbeat from vehicle 1.
    rig.attacker.sendto(b"\xfd\xff\x00\x00", rig.address)
    rig.drain(1)
    v.send(v.mav.heartbeat_encode(MAV.MAV_TYPE_QUADROTOR, MAV.MAV_AUTOPILOT_ARDUPILOTMEGA, 217, GUIDED, 4))
    before = rig.station.fleet.vehicles[1].last_heartbeat
    rig.drain(1, messages=True)
    assert rig.station.fleet.vehicles[1].last_heartbeat > before


# ----------------------------------------------------------------------------- valid but strange

floats = st.floats(allow_nan=True, allow_infinity=True, width=32)
i32 = st.integers(-2**31, 2**31 - 1)
i16 = st.integers(-2**15, 2**15 - 1)


@st.composite
def strange_member_messages(draw):
    """Well-formed messages from a scenario vehicle with any values the wire can carry."""
    codec = new_codec(draw(st.sampled_from(MEMBERS)), draw(st.sampled_from([1, 1, 0, 100, 250])))
    kind = draw(st.sampled_from(["hb", "gpi", "att", "ack", "text", "param", "home"]))
    if kind == "hb":
        m = codec.heartbeat_encode(draw(st.integers(0, 255)), draw(st.integers(0, 255)), draw(st.integers(0, 255)),
                                   draw(st.integers(0, 2**32 - 1)), draw(st.integers(0, 255)))
    elif kind == "gpi":
        m = codec.global_position_int_encode(draw(st.integers(0, 2**32 - 1)), draw(i32), draw(i32), draw(i32),
                                             draw(i32), draw(i16), draw(i16), draw(i16), draw(st.integers(0, 65535)))
    elif kind == "att":
        m = codec.attitude_encode(draw(st.integers(0, 2**32 - 1)), *(draw(floats) for _ in range(6)))
    elif kind == "ack":
        m = codec.command_ack_encode(draw(st.integers(0, 65535)), draw(st.integers(0, 255)))
    elif kind == "text":
        m = codec.statustext_encode(draw(st.integers(0, 255)), draw(st.binary(max_size=50)))
    elif kind == "param":
        m = codec.param_value_encode(draw(st.sampled_from([b"WPNAV_SPEED", b"WPNAV_ACCEL", b"\xff\xfe", b""])),
                                     draw(floats), draw(st.integers(0, 255)), draw(st.integers(0, 65535)),
                                     draw(st.integers(0, 65535)))
    else:
        m = codec.home_position_encode(draw(i32), draw(i32), draw(i32), *(draw(floats) for _ in range(3)),
                                       [draw(floats) for _ in range(4)], *(draw(floats) for _ in range(3)))
    return bytes(m.pack(codec))


@settings(max_examples=200, deadline=None)
@given(batch=st.lists(strange_member_messages(), min_size=1, max_size=4))
def test_valid_messages_with_any_values_from_the_vehicles_never_raise(batch) -> None:
    with Link("udpin:127.0.0.1:0") as link, socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sender:
        station = GroundStation(link, SCENARIO, list(MEMBERS))
        for d in batch:
            sender.sendto(d, link.local_address)
        end = time.monotonic() + 5.0
        while link.stats["datagrams_in"] < len(batch):
            assert time.monotonic() < end
            station._receive(link.recv(0.05))
        assert link.stats["messages_in"] == len(batch) and not set(station.fleet.ignored) & set(MEMBERS)


# ----------------------------------------------------------------------------- a flood

FLOOD = 50_000
FLOODER = r"""
import random, socket, sys, time
sys.path.insert(0, sys.argv[3])
from mavlink_bridge.dialect import MAV, new_codec
rnd = random.Random(7)
host, port = "127.0.0.1", int(sys.argv[1])
count = int(sys.argv[2])
c = new_codec(42, 1)
hb = bytes(c.heartbeat_encode(MAV.MAV_TYPE_QUADROTOR, 3, 217, 4, 4).pack(c))
kinds = [hb, hb[:-1] + bytes([hb[-1] ^ 1]), hb[:9], bytes(rnd.randrange(256) for _ in range(200))]
s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
t = time.monotonic()
burst = count // 100
for i in range(count):  # in 100 bursts, one every 20 ms: about 2 s of flood
    s.sendto(kinds[i % 4], (host, port))
    if i % burst == burst - 1:
        time.sleep(max(0.0, t + 0.02 * (i // burst + 1) - time.monotonic()))
print(time.monotonic() - t, flush=True)
"""


def test_a_flood_from_another_process_is_counted_while_the_station_keeps_its_schedule(tmp_path) -> None:
    """50 000 datagrams (a foreign heartbeat, a bad CRC, a cut frame, 200 random bytes, in turn)
    as fast as another process can send them, while the station streams zero-velocity setpoints
    to three vehicles. Every vehicle keeps getting setpoints with no gap near ArduPilot's 3 s
    guided timeout, the heartbeat goes on, and what arrived of the flood is counted."""
    tlog = TlogWriter(tmp_path / "flood.tlog")
    link = Link("udpin:127.0.0.1:0", tlog=tlog)
    port = link.local_address[1]
    vehicles = [Link(f"udpout:127.0.0.1:{port}", system=s, component=1) for s in MEMBERS]
    flooder = None
    try:
        station = GroundStation(link, SCENARIO, list(MEMBERS))
        for v in vehicles:
            v.send(v.mav.heartbeat_encode(MAV.MAV_TYPE_QUADROTOR, MAV.MAV_AUTOPILOT_ARDUPILOTMEGA, 217, GUIDED, 4))
        station.wait_until(lambda: not station.fleet.missing(station.clock.now()), 5.0)
        station.stop_all()  # zero velocity to every vehicle, streamed from now on
        station.pump(0.5)
        flooder = subprocess.Popen([sys.executable, "-c", FLOODER, str(port), str(FLOOD), str(Path(__file__).parents[1])],
                                   stdout=subprocess.PIPE, text=True)
        t_start = station.clock.now()
        while flooder.poll() is None and station.clock.now() - t_start < 60.0:
            station.pump(0.2)
            for v in vehicles:
                v.recv(0.0)
        station.pump(1.0)  # and once it is over
        t_end = station.clock.now()
        assert flooder.wait(30.0) == 0
        send_time = float(flooder.stdout.read().strip())
    finally:
        if flooder is not None and flooder.poll() is None:
            flooder.kill()
            flooder.wait()
        for v in vehicles:
            v.close()
        link.close()
        tlog.close()
    stats = link.stats
    received = stats["datagrams_in"]
    flood_in = received - len(MEMBERS)
    assert flood_in > 1000  # the flood arrived (what the socket's buffer could not hold, the kernel dropped)
    # Each of the four kinds is counted where it belongs (1/4 of what arrived each, give or take
    # what the kernel dropped unevenly).
    assert link.sources[42] > 0 and stats["bad"] > 0 and stats["truncated"] > 0
    assert link.sources[42] + stats["truncated"] + stats["bad"] >= flood_in * 0.9
    report = link_report(link, list(MEMBERS), station.fleet.ignored)
    assert report["datagrams_in"] == received and report["foreign_systems"]["42"] == link.sources[42]
    sent = {s: [] for s in MEMBERS}
    beats = []
    for t, m in read_tlog(tmp_path / "flood.tlog"):
        if m.get_srcSystem() != 255 or not t_start <= t <= t_end:
            continue
        if m.get_type() == "SET_POSITION_TARGET_LOCAL_NED":
            assert (m.vx, m.vy, m.vz) == (0.0, 0.0, 0.0)
            sent[m.target_system].append(t)
        elif m.get_type() == "HEARTBEAT":
            beats.append(t)
    span = t_end - t_start
    for s, times in sent.items():
        gaps = np.diff([t_start, *times, t_end])
        assert gaps.max() < 1.0, f"vehicle {s}: {gaps.max():.2f} s without a setpoint during the flood"
        assert len(times) >= 0.5 * span * station.options.setpoint_rate, (s, len(times), span)
    assert np.diff([t_start, *beats, t_end]).max() < 2.0
    print(f"flood: {FLOOD} sent in {send_time:.2f} s ({FLOOD / send_time:.0f}/s), {flood_in} received, "
          f"{stats['bad']} bad, {stats['truncated']} cut, {link.sources[42]} foreign; setpoints "
          f"{[len(v) for v in sent.values()]} over {span:.2f} s")


def test_one_receive_reads_a_bounded_number_of_datagrams() -> None:
    """A flood cannot hold the caller inside one ``recv``: it returns after ``max_datagrams``
    and the rest wait, in order, for the next call."""
    with Link("udpin:127.0.0.1:0") as link, Link("udpin:127.0.0.1:0", system=42, component=1) as sender:
        for i in range(300):
            sender.send_raw(bytes(sender.mav.heartbeat_encode(6, 8, 0, i, 4).pack(sender.mav)), link.local_address)
        time.sleep(0.05)
        first = link.recv(0.5, max_datagrams=100)
        rest = link.recv(0.5, max_datagrams=1000)
        assert len(first) == 100 and len(rest) == 200
        assert [m.custom_mode for m in first + rest] == list(range(300))
