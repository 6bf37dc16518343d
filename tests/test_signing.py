"""MAVLink 2 signing: one secret for the ground station and the vehicles.

The key: a passphrase hashed as MAVProxy hashes it (so ``signing key PASSPHRASE`` in MAVProxy
interoperates) or 64 hex digits, from a file only its owner can read or from
FORMATION_SIGNING_KEY; never on a command line, in a log or a report.

Over loopback, vehicles that require signing refuse unsigned and wrongly signed commands and
setpoints (counted by reason, no ACK, the vehicle's true state unchanged), accept correctly
signed ones, refuse a captured signed frame replayed later (the per-stream timestamp rule) and a
new stream more than a minute old, let RADIO_STATUS through unsigned as ArduPilot does (but not
HEARTBEAT), and sign everything they send. End to end, ``formation run`` with a key flies signed.
"""

from __future__ import annotations

import hashlib
import json
import os
import socket
import struct
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from mavlink_bridge.dialect import GUIDED, LOITER, MASK_VELOCITY, MAV, new_codec
from mavlink_bridge.link import Link
from mavlink_bridge.signing import (EPOCH_2015, SIGNING_KEY_ENV, SigningConfig, load_secret, read_key_file,
                                    secret_from_text, signing_counts, signing_timestamp)
from mavlink_bridge.tlog import TlogWriter, read_tlog
from vehicle_sim.fleet import SimulatedFleet
from vehicle_sim.homes import homes_on_line
from vehicle_sim.probe import Probe

sys.path.insert(0, str(Path(__file__).parent))
from small_flight import small_scenario  # noqa: E402

PASSPHRASE = "correct horse battery staple"
SECRET = hashlib.sha256(PASSPHRASE.encode()).digest()
SIGNED = SigningConfig(SECRET, require=True)
WRONG = SigningConfig(hashlib.sha256(b"Tr0ub4dor&3").digest(), require=True)
CUSTOM = MAV.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
ARM = MAV.MAV_CMD_COMPONENT_ARM_DISARM


def key_needles() -> list[bytes]:
    """Every form the key could leak in."""
    return [PASSPHRASE.encode(), SECRET, SECRET.hex().encode(), SECRET.hex().upper().encode(), SECRET[:12]]


def assert_no_key(blob: bytes, where: str) -> None:
    for needle in key_needles():
        assert needle not in blob, f"the signing key appears in {where}"


# ---------------------------------------------------------------------- the key


def test_a_passphrase_is_hashed_as_mavproxy_does_and_64_hex_digits_are_the_secret() -> None:
    assert secret_from_text(PASSPHRASE) == SECRET                   # MAVProxy: sha256(passphrase)
    assert secret_from_text(f"  {PASSPHRASE}\n") == SECRET          # a file's newline is not part of it
    assert secret_from_text(SECRET.hex()) == SECRET
    assert secret_from_text(SECRET.hex().upper()) == SECRET
    assert secret_from_text(SECRET.hex()[:63]) == hashlib.sha256(SECRET.hex()[:63].encode()).digest()
    with pytest.raises(ValueError, match="empty"):
        secret_from_text("   ")


def test_the_key_comes_from_an_owner_only_file_or_the_environment_and_errors_never_quote_it(tmp_path) -> None:
    key_file = tmp_path / "key"
    key_file.write_text(PASSPHRASE + "\n")
    key_file.chmod(0o644)
    with pytest.raises(ValueError, match="chmod 600") as exc:
        read_key_file(key_file)
    assert PASSPHRASE not in str(exc.value)
    key_file.chmod(0o600)
    assert read_key_file(key_file) == SECRET
    other = SECRET.hex()[::-1]
    assert load_secret(key_file, environ={SIGNING_KEY_ENV: other}) == SECRET          # the file wins
    assert load_secret(None, environ={SIGNING_KEY_ENV: other}) == bytes.fromhex(other)
    assert load_secret(None, environ={}) is None
    with pytest.raises(ValueError, match="empty"):
        load_secret(None, environ={SIGNING_KEY_ENV: " "})
    with pytest.raises(ValueError, match="cannot read"):
        load_secret(tmp_path / "missing")
    assert "hidden" in repr(SIGNED) and SECRET.hex() not in repr(SIGNED) and str(SECRET) not in repr(SIGNED)


def test_the_simulator_refuses_a_readable_key_file_and_require_signing_without_a_key(tmp_path) -> None:
    key_file = tmp_path / "key"
    key_file.write_text(PASSPHRASE)
    key_file.chmod(0o640)
    env = {k: v for k, v in os.environ.items() if k != SIGNING_KEY_ENV}
    for args in (["--signing-key-file", str(key_file)], ["--require-signing"]):
        proc = subprocess.run([sys.executable, "-m", "vehicle_sim", *args], capture_output=True, text=True,
                              timeout=60, env=env)
        assert proc.returncode == 2 and proc.stderr.startswith("error: ") and len(proc.stderr.splitlines()) == 1
        assert PASSPHRASE not in proc.stderr + proc.stdout


# ---------------------------------------------------------------------- the codec


def mavproxy_codec(link_id: int, timestamp: int | None = None):
    """pymavlink set up the way MAVProxy's ``signing key PASSPHRASE`` sets it up (mavutil.setup_signing)."""
    codec = new_codec(255, 190)
    codec.signing.secret_key = hashlib.sha256(PASSPHRASE.encode()).digest()
    codec.signing.sign_outgoing = True
    codec.signing.link_id = link_id
    codec.signing.timestamp = signing_timestamp() if timestamp is None else timestamp
    return codec


def arm_frame(codec, target: int = 1) -> bytes:
    return MAV.MAVLink_command_long_message(target, 1, ARM, 0, 1, 0, 0, 0, 0, 0, 0).pack(codec)


def test_mavproxy_signed_frames_are_accepted_and_ours_verify_in_pymavlink() -> None:
    ours = new_codec(1, 1)
    SIGNED.apply(ours)
    theirs = mavproxy_codec(link_id=3)
    assert [m.get_type() for m in ours.parse_buffer(arm_frame(theirs))] == ["COMMAND_LONG"]
    frame = MAV.MAVLink_heartbeat_message(2, 3, 0, 0, 0, 3).pack(ours)
    assert frame[2] & MAV.MAVLINK_IFLAG_SIGNED
    stamp = int.from_bytes(frame[-12:-6], "little")
    assert abs(stamp / 1e5 + EPOCH_2015 - time.time()) < 5.0      # 10 µs units since 2015-01-01
    assert [m.get_type() for m in theirs.parse_buffer(frame)] == ["HEARTBEAT"]
    assert theirs.signing.goodsig_count == 1


def test_a_forged_frame_with_a_huge_timestamp_does_not_lock_out_the_genuine_stream() -> None:
    """pymavlink records a frame's timestamp before checking its signature; ArduPilot checks the
    signature first, and so do we: the forgery is refused and the next genuine frame accepted."""
    rx = new_codec(1, 1)
    SIGNED.apply(rx)
    tx = mavproxy_codec(link_id=0)
    genuine = arm_frame(tx)
    forged = bytearray(arm_frame(tx))
    forged[-12:-6] = struct.pack("<Q", 2 ** 47)[:6]            # far future
    assert [m.get_type() for m in rx.parse_buffer(bytes(forged))] == ["BAD_DATA"]
    assert [m.get_type() for m in rx.parse_buffer(genuine)] == ["COMMAND_LONG"]
    assert signing_counts(rx)["bad_signature"] == 1 and signing_counts(rx)["good"] == 1


def test_unknown_message_ids_and_mavlink1_frames_do_not_slip_past_signing() -> None:
    rx = new_codec(1, 1)
    SIGNED.apply(rx)
    unsigned = bytearray(arm_frame(new_codec(255, 190)))
    unsigned[7:10] = (0x55, 0x55, 0x05)                         # an id the dialect does not know
    v1 = MAV.MAVLink_command_long_message(1, 1, ARM, 0, 1, 0, 0, 0, 0, 0, 0).pack(new_codec(255, 190), force_mavlink1=True)
    for frame in (bytes(unsigned), v1):
        assert [m.get_type() for m in rx.parse_buffer(frame)] == ["BAD_DATA"]
    assert signing_counts(rx)["unsigned"] == 2


# ---------------------------------------------------------------------- vehicles over loopback


@pytest.fixture(scope="module")
def rig(tmp_path_factory):
    """Two vehicles requiring signing, a signed probe (ground station) logging a .tlog, and an
    attacker socket that talks to the vehicles directly."""
    folder = tmp_path_factory.mktemp("signing")
    tlog = TlogWriter(folder / "probe.tlog")
    probe = Probe(signing=SIGNED, tlog=tlog)
    fleet = SimulatedFleet(homes_on_line(2, spacing=10.0), out=("127.0.0.1", probe.port), speedup=8.0, arm_delay=1.0,
                           signing=SIGNED)
    probe.fleet = fleet
    attacker = Link("udpin:127.0.0.1:0")
    try:
        fleet.start()
        for s in (1, 2):
            assert probe.wait_msg(s, "HEARTBEAT", timeout=5) is not None
        probe.heartbeat_to = {1, 2}
        probe.run_until(1.2)
        yield fleet, probe, attacker, folder
    finally:
        fleet.stop()
        probe.close()
        attacker.close()
        tlog.close()


def to_vehicle(attacker: Link, fleet: SimulatedFleet, s: int, frame: bytes, times: int = 1) -> None:
    v = fleet.vehicles[s - 1]
    for _ in range(times):
        attacker.send_raw(frame, (v.local_host, v.local_port))


def settle(fleet: SimulatedFleet, probe: Probe, s: int, received_before: int, more: int) -> None:
    """Pump until vehicle ``s`` has read ``more`` datagrams beyond ``received_before`` (and a little longer)."""
    end = time.monotonic() + 5.0
    while fleet.links[s - 1].stats["datagrams_in"] < received_before + more and time.monotonic() < end:
        probe.pump(0.01)
    probe.run_for(0.3)


def test_vehicles_sign_everything_they_send(rig) -> None:
    fleet, probe, _, _ = rig
    heard = sum(1 for r in probe.log if r.msg.get_srcSystem() in (1, 2))
    counts = signing_counts(probe.link.codec)             # the probe requires signing: unsigned would be refused
    assert heard > 10 and counts["good"] >= heard and counts["unsigned"] == 0 and counts["bad_signature"] == 0


def test_unsigned_and_wrongly_signed_arm_commands_are_refused_counted_and_do_not_arm(rig) -> None:
    fleet, probe, attacker, _ = rig
    s = 1
    ap = fleet.autopilots[s - 1]
    before = dict(fleet.input_counts()[s - 1])
    got = fleet.links[s - 1].stats["datagrams_in"]
    mark = probe.mark()
    to_vehicle(attacker, fleet, s, arm_frame(new_codec(255, 190)), times=5)          # unsigned, from "the GCS"
    wrong = new_codec(255, 190)
    WRONG.apply(wrong)
    to_vehicle(attacker, fleet, s, arm_frame(wrong), times=5)                        # signed with another key
    settle(fleet, probe, s, got, 10)
    after = fleet.input_counts()[s - 1]
    assert after.get("unsigned", 0) - before.get("unsigned", 0) == 5
    assert after.get("bad_signature", 0) - before.get("bad_signature", 0) == 5
    assert not ap.armed and not probe.messages(s, "COMMAND_ACK", mark)               # refused: not even an ACK
    assert fleet.links[s - 1].peers[255] == probe.link.local_address                 # nor a new route to "255"
    assert probe.command(s, ARM, 1) == MAV.MAV_RESULT_ACCEPTED and ap.armed          # signed: accepted
    assert probe.command(s, ARM, 0) == MAV.MAV_RESULT_ACCEPTED and not ap.armed


def test_unsigned_and_wrongly_signed_setpoints_do_not_move_a_flying_vehicle(rig) -> None:
    fleet, probe, attacker, _ = rig
    s = 2
    assert probe.command(s, MAV.MAV_CMD_DO_SET_MODE, CUSTOM, GUIDED) == MAV.MAV_RESULT_ACCEPTED
    assert probe.command(s, ARM, 1) == MAV.MAV_RESULT_ACCEPTED
    assert probe.command(s, MAV.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 5) == MAV.MAV_RESULT_ACCEPTED
    probe.run_for(6.0)
    start = fleet.positions[s - 1].copy()
    assert start[2] == pytest.approx(-5.0, abs=0.3)

    def setpoint(codec) -> bytes:  # 5 m/s north
        return MAV.MAVLink_set_position_target_local_ned_message(
            0, s, 1, MAV.MAV_FRAME_LOCAL_NED, MASK_VELOCITY, 0, 0, 0, 5.0, 0, 0, 0, 0, 0, 0, 0).pack(codec)

    wrong = new_codec(255, 190)
    WRONG.apply(wrong)
    unsigned = new_codec(255, 190)
    before = dict(fleet.input_counts()[s - 1])
    for _ in range(20):                                   # 2 s of simulated time at 10 Hz, each kind
        to_vehicle(attacker, fleet, s, setpoint(unsigned))
        to_vehicle(attacker, fleet, s, setpoint(wrong))
        probe.run_for(0.1)
    moved = float(np.max(np.abs(fleet.positions[s - 1] - start)))
    assert moved < 0.2 and float(np.linalg.norm(fleet.velocities[s - 1])) < 0.2
    after = fleet.input_counts()[s - 1]
    assert after.get("unsigned", 0) - before.get("unsigned", 0) == 20
    assert after.get("bad_signature", 0) - before.get("bad_signature", 0) == 20
    for _ in range(20):                                   # the same setpoints, signed: it flies north
        probe.send(probe.link.mav.set_position_target_local_ned_encode(
            0, s, 1, MAV.MAV_FRAME_LOCAL_NED, MASK_VELOCITY, 0, 0, 0, 5.0, 0, 0, 0, 0, 0, 0, 0), s)
        probe.run_for(0.1)
    assert fleet.positions[s - 1][0] - start[0] > 2.0 and fleet.velocities[s - 1][0] > 1.0


def test_a_captured_signed_frame_replayed_later_is_refused(rig) -> None:
    fleet, probe, attacker, _ = rig
    s = 1
    ap = fleet.autopilots[s - 1]
    captured = MAV.MAVLink_command_long_message(s, 1, MAV.MAV_CMD_DO_SET_MODE, 0, CUSTOM, GUIDED, 0, 0, 0, 0, 0).pack(
        probe.link.codec)                                 # signed by the ground station, as it would send it
    probe.link.send_raw(captured, (fleet.vehicles[0].local_host, fleet.vehicles[0].local_port))
    probe.run_for(0.3)
    assert ap.mode == GUIDED
    assert probe.command(s, MAV.MAV_CMD_DO_SET_MODE, CUSTOM, LOITER) == MAV.MAV_RESULT_ACCEPTED
    before = fleet.input_counts()[s - 1].get("replay", 0)
    got = fleet.links[s - 1].stats["datagrams_in"]
    mark = probe.mark()
    to_vehicle(attacker, fleet, s, captured, times=3)    # replayed, from elsewhere
    settle(fleet, probe, s, got, 3)
    assert ap.mode == LOITER and not probe.messages(s, "COMMAND_ACK", mark)
    assert fleet.input_counts()[s - 1]["replay"] - before == 3


def test_a_new_stream_more_than_a_minute_old_is_refused_a_current_one_answered(rig) -> None:
    fleet, probe, attacker, _ = rig
    s = 1
    old = mavproxy_codec(link_id=9, timestamp=signing_timestamp(time.time() - 120.0))
    got = fleet.links[s - 1].stats["datagrams_in"]
    before = fleet.input_counts()[s - 1].get("stale", 0)
    to_vehicle(attacker, fleet, s, arm_frame(old))
    settle(fleet, probe, s, got, 1)
    assert fleet.input_counts()[s - 1]["stale"] - before == 1 and not fleet.autopilots[s - 1].armed
    fresh = mavproxy_codec(link_id=10)                    # MAVProxy with the same passphrase, now: answered
    to_vehicle(attacker, fleet, s, MAV.MAVLink_command_long_message(
        s, 1, MAV.MAV_CMD_REQUEST_MESSAGE, 0, MAV.MAVLINK_MSG_ID_AUTOPILOT_VERSION, 0, 0, 0, 0, 0, 0).pack(fresh))
    heard: list = []
    end = time.monotonic() + 5.0
    while not any(m.get_type() == "COMMAND_ACK" for m in heard) and time.monotonic() < end:
        probe.pump(0.01)
        heard += attacker.recv(0.0)
    ack = next(m for m in heard if m.get_type() == "COMMAND_ACK")
    assert ack.result == MAV.MAV_RESULT_ACCEPTED and ack.get_msgbuf()[2] & MAV.MAVLINK_IFLAG_SIGNED
    assert [m.get_type() for m in fresh.parse_buffer(ack.get_msgbuf())] == ["COMMAND_ACK"]   # MAVProxy verifies it


def test_radio_status_passes_unsigned_but_a_heartbeat_does_not(rig) -> None:
    """GCS_Signing.cpp accept_unsigned_callback: RADIO_STATUS and RADIO only (on every link but USB)."""
    fleet, probe, attacker, _ = rig
    s = 2
    radio = new_codec(51, 68)
    got = fleet.links[s - 1].stats["datagrams_in"]
    before = signing_counts(fleet.links[s - 1].codec)
    to_vehicle(attacker, fleet, s, MAV.MAVLink_radio_status_message(200, 190, 90, 40, 30, 0, 0).pack(radio))
    to_vehicle(attacker, fleet, s, MAV.MAVLink_heartbeat_message(MAV.MAV_TYPE_GCS, 8, 0, 0, 0, 3).pack(new_codec(255, 190)))
    settle(fleet, probe, s, got, 2)
    after = signing_counts(fleet.links[s - 1].codec)
    assert after["unsigned_allowed"] - before["unsigned_allowed"] == 1
    assert after["unsigned"] - before["unsigned"] == 1


def test_the_key_is_in_no_tlog(rig) -> None:
    fleet, probe, _, folder = rig
    probe.link.tlog.close()
    frames = list(read_tlog(folder / "probe.tlog"))
    assert len(frames) > 50 and all(m.get_msgbuf()[2] & MAV.MAVLINK_IFLAG_SIGNED for _, m in frames)
    assert_no_key((folder / "probe.tlog").read_bytes(), "the probe's .tlog")


# ---------------------------------------------------------------------- formation run


def test_formation_run_hands_the_key_to_its_simulator_through_a_pipe_only(tmp_path) -> None:
    from gcs.station.launch import SimulatedVehicles

    env_before = os.environ.get(SIGNING_KEY_ENV)
    os.environ[SIGNING_KEY_ENV] = PASSPHRASE              # even when the parent has it in its environment
    sink = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)   # where the vehicles send (nobody reads)
    sink.bind(("127.0.0.1", 0))
    vehicles = SimulatedVehicles(homes_on_line_dicts(2), sink.getsockname()[1], tmp_path, speedup=1.0, signing=SIGNED)
    try:
        vehicles.start()
        pid = vehicles.process.pid
        cmdline = Path(f"/proc/{pid}/cmdline").read_bytes()
        environ = Path(f"/proc/{pid}/environ").read_bytes()
        assert b"--signing-key-file\x00/dev/fd/" in cmdline and b"--require-signing" in cmdline
        assert_no_key(cmdline, "the simulator's command line")
        assert_no_key(environ, "the simulator's environment")
        ps = subprocess.run(["ps", "-ww", "-o", "args=", "-p", str(pid)], capture_output=True, timeout=10).stdout
        assert b"vehicle_sim" in ps
        assert_no_key(ps, "ps")
        assert_no_key(" ".join(vehicles.command).encode(), "SimulatedVehicles.command")
    finally:
        vehicles.stop()
        sink.close()
        if env_before is None:
            os.environ.pop(SIGNING_KEY_ENV, None)
        else:
            os.environ[SIGNING_KEY_ENV] = env_before
    for path in tmp_path.rglob("*"):
        if path.is_file():
            assert_no_key(path.read_bytes(), str(path))


def homes_on_line_dicts(n: int) -> list[dict[str, float]]:
    return [{"latitude": h.latitude, "longitude": h.longitude, "altitude": h.altitude} for h in homes_on_line(n)]


def test_a_signed_formation_run_flies_and_leaves_the_key_nowhere(tmp_path) -> None:
    scenario = small_scenario(tmp_path)
    out = tmp_path / "out"
    env = dict(os.environ, **{SIGNING_KEY_ENV: PASSPHRASE})
    cmd = [sys.executable, "-m", "gcs.cli", "run", str(scenario), "--out", str(out), "--speedup", "4", "--port", "0",
           "--arm-delay", "2", "--quiet"]
    proc = subprocess.run(cmd, capture_output=True, timeout=240, env=env)
    text = (proc.stdout + proc.stderr).decode(errors="replace")
    assert proc.returncode == 0, text[-3000:]
    assert "formation reached" in text
    report = json.loads((out / "report.json").read_text())
    assert report["ok"] and report["reached"]
    assert "required" in json.dumps(report)               # the report says signing was on (not the key)
    frames = list(read_tlog(out / "flight.tlog"))
    assert len(frames) > 500
    assert all(m.get_msgbuf()[2] & MAV.MAVLINK_IFLAG_SIGNED for _, m in frames)   # every frame, both ways
    assert {m.get_srcSystem() for _, m in frames} >= {1, 2, 3, 255}
    assert_no_key(text.encode(), "formation run's output")
    for path in out.rglob("*"):
        if path.is_file():
            assert_no_key(path.read_bytes(), str(path))


def test_setup_signing_keys_a_vehicle_as_mavproxy_signing_setup_does_and_only_while_disarmed() -> None:
    """GCS_Signing.cpp: SETUP_SIGNING (what MAVProxy's ``signing setup PASSPHRASE`` sends) gives an
    unsigned vehicle its key; from then on it signs and refuses unsigned input. Armed it answers
    "ERROR: Won't setup signing when armed"; disarmed, a signed all-zero key and timestamp turn
    signing off again."""
    probe = Probe()
    fleet = SimulatedFleet(homes_on_line(1), out=("127.0.0.1", probe.port), speedup=8.0, arm_delay=1.0)
    probe.fleet = fleet
    try:
        fleet.start()
        assert probe.wait_msg(1, "HEARTBEAT", timeout=5) is not None
        probe.run_until(1.2)
        probe.send(probe.link.mav.setup_signing_encode(1, 1, list(SECRET), signing_timestamp()), 1)  # unsigned, as MAVProxy
        mark = probe.mark()
        beat = probe.wait_msg(1, "HEARTBEAT", since=mark)
        assert beat.get_msgbuf()[2] & MAV.MAVLINK_IFLAG_SIGNED                      # it signs now
        assert probe.command(1, ARM, 1, timeout=1.0) is None and not fleet.autopilots[0].armed   # unsigned: refused
        SIGNED.apply(probe.link.codec)                                              # MAVProxy: signing key PASSPHRASE
        assert probe.command(1, ARM, 1) == MAV.MAV_RESULT_ACCEPTED
        mark = probe.mark()
        probe.send(probe.link.mav.setup_signing_encode(1, 1, [0] * 32, 0), 1)
        assert probe.wait_for(lambda r: r.msg.get_type() == "STATUSTEXT"
                              and r.msg.text == "ERROR: Won't setup signing when armed", since=mark) is not None
        assert probe.command(1, ARM, 0) == MAV.MAV_RESULT_ACCEPTED
        probe.send(probe.link.mav.setup_signing_encode(1, 1, [0] * 32, 0), 1)      # disarmed: signing off
        probe.run_for(0.5)
        plain = Probe()
        try:
            plain.link.send_raw(MAV.MAVLink_command_long_message(
                1, 1, MAV.MAV_CMD_REQUEST_MESSAGE, 0, MAV.MAVLINK_MSG_ID_AUTOPILOT_VERSION, 0, 0, 0, 0, 0, 0).pack(
                plain.link.codec), (fleet.vehicles[0].local_host, fleet.vehicles[0].local_port))
            ack = plain.wait_msg(1, "COMMAND_ACK", timeout=5)
            assert ack is not None and ack.result == MAV.MAV_RESULT_ACCEPTED
            assert not ack.get_msgbuf()[2] & MAV.MAVLINK_IFLAG_SIGNED
        finally:
            plain.close()
        assert fleet.input_counts()[0].get("unsigned", 0) >= 1
    finally:
        fleet.stop()
        probe.close()
