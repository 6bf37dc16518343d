""".tlog writer and reader: round trips, pymavlink reads what we write (and we read what
MAVProxy wrote), links log every frame in and out, and garbage, corruption and cuts are counted
and skipped, never a crash or a hang."""

from __future__ import annotations

import struct
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from mavlink_bridge.dialect import MAV, new_codec
from mavlink_bridge.link import Link
from mavlink_bridge.tlog import CLOCK_WINDOW, STAMP_SIZE, TlogStats, TlogWriter, decode_tlog, read_tlog

DATA = Path(__file__).resolve().parent / "data" / "tlogs"
SITL_CUT = DATA / "sitl-copter-2-vehicles-cut.tlog"
T0 = 1_700_000_000.0


def sample_frames(n: int = 40) -> list[tuple[float, bytes]]:
    """``n`` distinct frames of a few kinds from two vehicles and a GCS, 0.05 s apart."""
    vehicles = {1: new_codec(1, 1), 2: new_codec(2, 1)}
    gcs = new_codec(255, 190)
    out = []
    for k in range(n):
        sysid = 1 + k % 2
        codec = vehicles[sysid]
        kind = k % 5
        if kind == 0:
            msg = codec.heartbeat_encode(MAV.MAV_TYPE_QUADROTOR, MAV.MAV_AUTOPILOT_ARDUPILOTMEGA, 89, 4, 3)
        elif kind == 1:
            msg = codec.global_position_int_encode(k * 100, -353632620 + k, 1491652370 - 3 * k, 584090 + k, 10 * k,
                                                   k, -k, 2 * k, 9000)
        elif kind == 2:
            msg = codec.statustext_encode(MAV.MAV_SEVERITY_CRITICAL, f"Arm: Need Position Estimate {k}".encode())
        elif kind == 3:
            codec = gcs
            msg = gcs.command_long_encode(sysid, 1, MAV.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, k, 0, 0, 0, 0, 0)
        else:
            msg = codec.command_ack_encode(MAV.MAV_CMD_COMPONENT_ARM_DISARM, k % 5)
        out.append((T0 + 0.05 * k + 1e-6 * (k % 7), bytes(msg.pack(codec))))
        codec.seq = (codec.seq + 1) % 256
    return out


def tlog_bytes(frames: list[tuple[float, bytes]]) -> bytes:
    return b"".join(struct.pack(">Q", int(round(t * 1e6))) + f for t, f in frames)


FRAMES = sample_frames()
GOOD = tlog_bytes(FRAMES)


def write_frames(path: Path, frames: list[tuple[float, bytes]]) -> None:
    with TlogWriter(path, append=False) as w:
        for t, f in frames:
            w.write(f, t)


# --------------------------------------------------------------------- writer and reader
def test_writer_output_is_stamp_then_frame_and_reads_back_exactly(tmp_path: Path) -> None:
    path = tmp_path / "a.tlog"
    write_frames(path, FRAMES)
    assert path.read_bytes() == GOOD
    stats = TlogStats()
    got = list(read_tlog(path, stats))
    assert [(t, bytes(m.get_msgbuf())) for t, m in got] == [(round(t * 1e6) * 1e-6, f) for t, f in FRAMES]
    assert all(m._timestamp == t for t, m in got)
    assert stats == TlogStats(messages=len(FRAMES))
    pos = next(m for _, m in got if m.get_type() == "GLOBAL_POSITION_INT")
    assert (pos.get_srcSystem(), pos.get_srcComponent(), pos.lat, pos.alt) == (2, 1, -353632619, 584091)
    ack = next(m for _, m in got if m.get_type() == "COMMAND_ACK")
    assert (ack.command, ack.result) == (400, 4)


def test_each_write_is_in_the_file_before_the_next(tmp_path: Path) -> None:
    path = tmp_path / "live.tlog"
    with TlogWriter(path) as w:
        for k, (t, f) in enumerate(FRAMES[:5]):
            w.write(f, t)
            assert [bytes(m.get_msgbuf()) for _, m in read_tlog(path)] == [g for _, g in FRAMES[:k + 1]]
        assert (w.frames, w.bytes) == (5, len(tlog_bytes(FRAMES[:5])))


def test_writer_appends_by_default_and_starts_afresh_when_asked(tmp_path: Path) -> None:
    path = tmp_path / "a.tlog"
    write_frames(path, FRAMES[:3])
    with TlogWriter(path) as w:
        w.write(FRAMES[3][1], FRAMES[3][0])
    assert path.read_bytes() == tlog_bytes(FRAMES[:4])
    write_frames(path, FRAMES[:1])
    assert path.read_bytes() == tlog_bytes(FRAMES[:1])


@pytest.mark.parametrize("t", [float("nan"), float("inf"), -1.0])
def test_writer_refuses_a_time_that_is_no_epoch_time(tmp_path: Path, t: float) -> None:
    with TlogWriter(tmp_path / "a.tlog") as w, pytest.raises(ValueError, match="finite seconds"):
        w.write(FRAMES[0][1], t)


def test_writer_refuses_writes_after_close(tmp_path: Path) -> None:
    w = TlogWriter(tmp_path / "a.tlog")
    w.close()
    assert w.closed
    with pytest.raises(ValueError, match="closed"):
        w.write(FRAMES[0][1], T0)


def test_reader_takes_mavlink1_and_signed_mavlink2_frames(tmp_path: Path) -> None:
    v1 = new_codec(3, 1)
    hb1 = bytes(v1.heartbeat_encode(2, 3, 81, 0, 3).pack(v1, force_mavlink1=True))
    signed = new_codec(4, 1)
    signed.signing.secret_key = bytes(range(32))
    signed.signing.sign_outgoing = True
    signed.signing.link_id = 1
    hb2 = bytes(signed.heartbeat_encode(2, 3, 217, 4, 4).pack(signed))
    assert hb1[0] == 0xFE and hb2[0] == 0xFD and hb2[2] & 1
    got = list(decode_tlog(tlog_bytes([(T0, hb1), (T0 + 1, hb2)])))
    assert [(m.get_srcSystem(), m.base_mode) for _, m in got] == [(3, 81), (4, 217)]


# --------------------------------------------------------------------- interoperability
def _pymavlink_read(path: Path) -> list[tuple[float, bytes]]:
    from pymavlink import mavutil  # after mavlink_bridge.dialect: MAVLink 2

    mlog = mavutil.mavlink_connection(str(path))
    out = []
    try:
        while (m := mlog.recv_match()) is not None:
            if m.get_type() != "BAD_DATA":
                out.append((m._timestamp, bytes(m.get_msgbuf())))
    finally:
        mlog.close()
    return out


def test_pymavlink_reads_what_tlogwriter_writes(tmp_path: Path) -> None:
    path = tmp_path / "ours.tlog"
    write_frames(path, FRAMES)
    theirs = _pymavlink_read(path)
    ours = [(t, bytes(m.get_msgbuf())) for t, m in read_tlog(path)]
    assert theirs == ours
    assert len(ours) == len(FRAMES)


def test_we_read_what_mavproxy_wrote_as_pymavlink_does() -> None:
    stats = TlogStats()
    ours = [(t, bytes(m.get_msgbuf())) for t, m in read_tlog(SITL_CUT, stats)]
    assert ours == _pymavlink_read(SITL_CUT)
    assert stats.messages == len(ours) > 2000 and stats.bad_frames == 0 and not stats.truncated


def test_a_link_logs_every_frame_in_and_out(tmp_path: Path) -> None:
    """The GCS's tlog holds the vehicle's heartbeat it received and the command it sent, each
    stamped by the link's clock; pymavlink reads the same."""
    path = tmp_path / "gcs.tlog"
    clock = iter([T0 + 1.0, T0 + 2.0]).__next__
    with TlogWriter(path) as tlog, Link("udpin:127.0.0.1:0", tlog=tlog, clock=clock) as gcs, \
            Link("udpin:127.0.0.1:0", system=1, component=1) as vehicle:
        vehicle.send_raw(bytes(vehicle.mav.heartbeat_encode(2, 3, 81, 0, 3).pack(vehicle.mav)), gcs.local_address)
        got = []
        for _ in range(50):
            got += gcs.recv(0.1)
            if got:
                break
        assert [m.get_type() for m in got] == ["HEARTBEAT"]
        gcs.send(gcs.mav.command_long_encode(1, 1, MAV.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0), 1)
    logged = [(t, m.get_srcSystem(), m.get_type()) for t, m in read_tlog(path)]
    assert logged == [(T0 + 1.0, 1, "HEARTBEAT"), (T0 + 2.0, 255, "COMMAND_LONG")]
    assert [t for t, _ in _pymavlink_read(path)] == [T0 + 1.0, T0 + 2.0]


# --------------------------------------------------------------------- cuts
def test_a_cut_anywhere_in_the_last_record_keeps_everything_before_it() -> None:
    last = len(GOOD) - (STAMP_SIZE + len(FRAMES[-1][1]))
    for cut in range(last + 1, len(GOOD)):
        stats = TlogStats()
        got = [bytes(m.get_msgbuf()) for _, m in decode_tlog(GOOD[:cut], stats)]
        assert got == [f for _, f in FRAMES[:-1]], cut
        assert stats.truncated and stats.truncated_bytes == cut - last and stats.bad_frames == 0


@given(st.integers(0, len(GOOD)))
def test_a_cut_anywhere_yields_exactly_the_whole_records_before_it(cut: int) -> None:
    ends, pos = [], 0
    for _, f in FRAMES:
        pos += STAMP_SIZE + len(f)
        ends.append(pos)
    stats = TlogStats()
    got = [bytes(m.get_msgbuf()) for _, m in decode_tlog(GOOD[:cut], stats)]
    whole = sum(e <= cut for e in ends)
    assert got == [f for _, f in FRAMES[:whole]]
    assert stats.truncated == (cut not in ends and cut > 0)
    assert stats.bad_frames == 0


def test_an_empty_file_is_no_messages(tmp_path: Path) -> None:
    path = tmp_path / "empty.tlog"
    path.write_bytes(b"")
    stats = TlogStats()
    assert list(read_tlog(path, stats)) == [] and stats == TlogStats()


# --------------------------------------------------------------------- garbage
@settings(max_examples=150, deadline=None)
@given(st.binary(max_size=3000))
def test_random_bytes_never_crash_and_are_all_accounted_for(data: bytes) -> None:
    stats = TlogStats()
    got = list(decode_tlog(data, stats))
    assert stats.messages == len(got)
    assert all(m.get_type() not in ("BAD_DATA",) and not m.get_type().startswith("UNKNOWN") for _, m in got)
    used = sum(STAMP_SIZE + len(m.get_msgbuf()) for _, m in got)
    assert used + stats.bad_bytes + stats.truncated_bytes <= len(data)
    if data and not got and not stats.unknown:
        assert stats.bad_bytes + stats.truncated_bytes == len(data)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(st.tuples(st.integers(0, len(FRAMES)), st.binary(min_size=1, max_size=60)), max_size=6))
def test_garbage_between_records_is_skipped_and_every_record_survives(junk: list[tuple[int, bytes]]) -> None:
    where: dict[int, bytes] = {}
    for k, blob in junk:
        where[k] = where.get(k, b"") + blob
    data = b"".join(where.get(k, b"") + tlog_bytes([FRAMES[k]]) for k in range(len(FRAMES))) + where.get(len(FRAMES), b"")
    stats = TlogStats()
    got = [(t, bytes(m.get_msgbuf())) for t, m in decode_tlog(data, stats)]
    assert got == [(round(t * 1e6) * 1e-6, f) for t, f in FRAMES]
    inside = [k for k in where if k < len(FRAMES)]
    assert stats.bad_frames + stats.unknown >= len(inside)
    assert stats.bad_bytes + stats.truncated_bytes + stats.unknown * 300 >= sum(len(where[k]) for k in inside)


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(st.tuples(st.integers(0, len(GOOD) - 1), st.integers(0, 255)), min_size=1, max_size=8))
def test_mutated_bytes_lose_at_most_the_records_they_touch(mutations: list[tuple[int, int]]) -> None:
    """No corrupted frame is ever yielded; a record whose timestamp is intact keeps it; each
    mutated byte costs its own record and, when it breaks a timestamp, at most one good record
    that had nothing yet to agree with (plus one at the end)."""
    data = bytearray(GOOD)
    for i, v in mutations:
        data[i] = v
    starts, pos = [], 0
    for _, f in FRAMES:
        starts.append(pos)
        pos += STAMP_SIZE + len(f)
    touched_stamp = {k for k, s in enumerate(starts) for i, v in mutations if s <= i < s + STAMP_SIZE and GOOD[i] != v}
    stats = TlogStats()
    got = list(decode_tlog(bytes(data), stats))
    index = {f: k for k, (_, f) in enumerate(FRAMES)}
    ks = [index.get(bytes(m.get_msgbuf())) for _, m in got]
    assert None not in ks, "a corrupted frame came through"
    assert ks == sorted(set(ks))
    changed = sum(GOOD[i] != v for i, v in dict(mutations).items())
    assert len(FRAMES) - len(ks) <= 2 * changed + 1
    for (t, _), k in zip(got, ks):
        if k not in touched_stamp:
            assert t == round(FRAMES[k][0] * 1e6) * 1e-6


def test_a_broken_timestamp_is_dropped_and_a_new_session_is_believed() -> None:
    frames = list(FRAMES[:10])
    broken = [(t + 40 * 365 * 86400.0 if k == 4 else t, f) for k, (t, f) in enumerate(frames)]
    stats = TlogStats()
    got = [bytes(m.get_msgbuf()) for _, m in decode_tlog(tlog_bytes(broken), stats)]
    assert got == [f for k, (_, f) in enumerate(frames) if k != 4] and stats.bad_frames == 1
    # A log appended to two days later: both sessions are believed.
    later = [(t + (2 * 86400.0 if k >= 5 else 0.0), f) for k, (t, f) in enumerate(frames)]
    stats = TlogStats()
    times = [t for t, _ in decode_tlog(tlog_bytes(later), stats)]
    assert times == [round(t * 1e6) * 1e-6 for t, _ in later] and stats.bad_frames == 0
    assert times[5] - times[4] > CLOCK_WINDOW


def test_a_first_record_with_a_broken_timestamp_does_not_poison_the_rest() -> None:
    broken = [(1.0 if k == 0 else t, f) for k, (t, f) in enumerate(FRAMES)]
    stats = TlogStats()
    got = [bytes(m.get_msgbuf()) for _, m in decode_tlog(tlog_bytes(broken), stats)]
    assert got == [f for _, f in FRAMES[1:]] and stats.bad_frames == 1


def test_an_unknown_message_between_good_records_is_counted_not_bad() -> None:
    # A well-formed MAVLink 2 frame of an id no dialect defines (0xABCDEF), as a newer dialect would send.
    payload = b"\x01\x02\x03"
    body = bytes([len(payload), 0, 0, 7, 1, 1, 0xEF, 0xCD, 0xAB]) + payload
    unknown = b"\xfd" + body + b"\x00\x00"
    data = tlog_bytes(FRAMES[:2]) + tlog_bytes([(T0 + 0.07, unknown)]) + tlog_bytes(FRAMES[2:4])
    stats = TlogStats()
    got = [bytes(m.get_msgbuf()) for _, m in decode_tlog(data, stats)]
    assert got == [f for _, f in FRAMES[:4]]
    assert (stats.unknown, stats.bad_frames) == (1, 0)
