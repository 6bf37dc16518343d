"""No data lost: ``formation run`` killed or interrupted mid-flight, end to end.

Three runs of a short 3-vehicle flight go at once, each in its own process group:

* **kill -9** in the middle of the reconfiguration. The run copies every frame it sends or
  receives to a watcher (``--forward``) at the moment it writes it to its .tlog, so the watcher
  is a witness of what the .tlog should hold: every frame the watcher had 0.1 s before the kill
  is in the .tlog (an 8 kB write buffer would lose ~0.4 s here), which replays (up to a cut, if the kill fell inside a write), and a
  copy cut inside a record replays every record before the cut.
* **Ctrl-C with --on-interrupt land**: exit code 130, the report written and saying so, and the
  .tlog shows LAND sent to every vehicle, no setpoint after it, and each vehicle in LAND,
  disarmed.
* **Ctrl-C with --on-interrupt hold** (the default): exit code 130, the report written, the last
  half second of setpoints to every vehicle zero velocity, then none; no LAND; the vehicles
  still armed in GUIDED, hovering.
"""

from __future__ import annotations

import json
import signal
import socket
import sys
import threading
import time
from collections import Counter
from pathlib import Path

import pytest

from gcs.flight_log import load_flight
from mavlink_bridge.dialect import GUIDED, LAND, MAV, new_codec
from mavlink_bridge.tlog import STAMP_SIZE, TlogStats, read_tlog

sys.path.insert(0, str(Path(__file__).parent))
from small_flight import FormationRun, small_scenario  # noqa: E402

SYSTEMS = (1, 2, 3)
MID_FLIGHT = "reconfigure k=2"  # moving towards the slots: setpoints are not zero


class Watcher:
    """A UDP socket that stamps every frame it is sent with the wall clock."""

    def __init__(self) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.1)
        self.port = self.sock.getsockname()[1]
        self.frames: list[tuple[float, bytes]] = []
        self._codec = new_codec(254, 0)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                data = self.sock.recv(65536)
            except OSError:
                continue
            now = time.time()
            for m in self._codec.parse_buffer(data) or []:
                if m.get_type() != "BAD_DATA":
                    self.frames.append((now, bytes(m.get_msgbuf())))

    def close(self) -> None:
        self._stop.set()
        self._thread.join(2.0)
        self.sock.close()


@pytest.fixture(scope="module")
def flights(tmp_path_factory):
    """The three runs, side by side; returns {name: (folder, exit code, kill time, watcher frames, output)}."""
    root = tmp_path_factory.mktemp("interrupt")
    scenario = small_scenario(root)
    watcher = Watcher()
    runs = {
        "kill": FormationRun(scenario, root / "kill", "--forward", f"udpout:127.0.0.1:{watcher.port}"),
        "land": FormationRun(scenario, root / "land", "--on-interrupt", "land"),
        "hold": FormationRun(scenario, root / "hold"),
    }
    results = {}
    try:
        def drive(name: str, run: FormationRun) -> None:
            run.wait_for(MID_FLIGHT)
            if name == "kill":
                time.sleep(0.5)
                killed_at = time.time()
                run.signal(signal.SIGKILL)
                results[name] = (run.out, run.wait(30.0), killed_at)
            else:
                run.signal(signal.SIGINT)
                results[name] = (run.out, run.wait(120.0), None)

        threads = [threading.Thread(target=drive, args=item) for item in runs.items()]
        for t in threads:
            t.start()
        for t in threads:
            t.join(200.0)
    finally:
        for run in runs.values():
            run.close()
        watcher.close()
    out = {}
    for name, run in runs.items():
        assert name in results, f"{name}: the run did not get mid-flight:\n{run.output[-3000:]}"
        folder, code, killed_at = results[name]
        out[name] = (folder, code, killed_at, watcher.frames if name == "kill" else None, run.output)
    return out


LOSS_WINDOW = 0.1
"""Wall seconds before a kill -9 whose frames may be missing from the .tlog."""


def test_kill_minus_nine_loses_at_most_the_last_tenth_of_a_second(flights) -> None:
    folder, code, killed_at, witnessed, output = flights["kill"]
    assert code == -signal.SIGKILL, output[-2000:]
    tlog = folder / "flight.tlog"
    stats = TlogStats()
    logged = Counter(bytes(m.get_msgbuf()) for _, m in read_tlog(tlog, stats))
    assert stats.bad_frames == 0  # at most a cut last record
    before = [f for t, f in witnessed if t <= killed_at - LOSS_WINDOW]
    assert len(before) > 500, "the watcher saw too little of the flight"
    missing = Counter(before) - logged
    assert not missing, (f"{sum(missing.values())} of {len(before)} frames witnessed {LOSS_WINDOW} s before the kill "
                         "are not in the tlog")
    # Flushed frame by frame: of all it witnessed, at most the datagram in hand at the kill is missing.
    assert sum((Counter(f for _, f in witnessed) - logged).values()) <= 3
    # And it replays: the flight up to the kill, with the vehicles' positions and the setpoints.
    flight = load_flight(tlog)
    assert set(SYSTEMS) <= set(flight.vehicles)
    assert all(flight.setpoint_times[s].size > 10 for s in SYSTEMS)


def test_a_tlog_cut_inside_a_record_replays_up_to_the_cut(flights, tmp_path) -> None:
    folder = flights["kill"][0]
    data = (folder / "flight.tlog").read_bytes()
    records = list(read_tlog(folder / "flight.tlog"))
    # Cut in the middle of the frame of a record two thirds of the way in.
    offset, k = 0, 0
    for k, (_, m) in enumerate(records):
        if offset > 2 * len(data) // 3:
            break
        offset += STAMP_SIZE + len(m.get_msgbuf())
    cut = tmp_path / "cut.tlog"
    cut.write_bytes(data[:offset + STAMP_SIZE + 5])
    stats = TlogStats()
    replayed = [bytes(m.get_msgbuf()) for _, m in read_tlog(cut, stats)]
    assert replayed == [bytes(m.get_msgbuf()) for _, m in records[:k]]
    assert stats.truncated and stats.truncated_bytes == STAMP_SIZE + 5 and stats.bad_frames == 0
    assert load_flight(cut).stats.truncated


def _after_interrupt(folder: Path):
    """The report, and the .tlog's messages from the first LAND command (or all of them)."""
    report = json.loads((folder / "report.json").read_text())
    msgs = [(t, m) for t, m in read_tlog(folder / "flight.tlog")]
    return report, msgs


def _is_land(m) -> bool:
    return (m.get_type() == "COMMAND_LONG" and m.command == MAV.MAV_CMD_DO_SET_MODE and int(m.param2) == LAND
            and m.get_srcSystem() == 255)


def test_ctrl_c_with_land_lands_every_vehicle_and_writes_the_report(flights) -> None:
    folder, code, _, _, output = flights["land"]
    assert code == 130, output[-2000:]
    report, msgs = _after_interrupt(folder)
    assert report["interrupted"] == {"signal": "SIGINT", "action": "land", "result": "landed"}
    assert not report["ok"] and "interrupted" in report["failure"]
    assert (folder / "report.md").exists() and "interrupted" in (folder / "report.md").read_text()
    lands = [(t, m.target_system) for t, m in msgs if _is_land(m)]
    assert {s for _, s in lands} == set(SYSTEMS)
    first_land = min(t for t, _ in lands)
    setpoints = [(t, m) for t, m in msgs if m.get_type() == "SET_POSITION_TARGET_LOCAL_NED"]
    assert any(abs(m.vx) + abs(m.vy) > 0.1 for t, m in setpoints if t < first_land)  # it was flying
    assert not [t for t, _ in setpoints if t > first_land]  # and streams nothing once landing
    for s in SYSTEMS:
        beats = [m for t, m in msgs if m.get_type() == "HEARTBEAT" and m.get_srcSystem() == s and t > first_land]
        assert any(m.custom_mode == LAND for m in beats), f"vehicle {s} never in LAND"
        assert not beats[-1].base_mode & MAV.MAV_MODE_FLAG_SAFETY_ARMED, f"vehicle {s} still armed"
        acks = [m for t, m in msgs if m.get_type() == "COMMAND_ACK" and m.get_srcSystem() == s and t > first_land
                and m.command == MAV.MAV_CMD_DO_SET_MODE]
        assert acks and acks[0].result == MAV.MAV_RESULT_ACCEPTED


def test_ctrl_c_with_hold_sends_zero_velocity_then_nothing_and_writes_the_report(flights) -> None:
    folder, code, _, _, output = flights["hold"]
    assert code == 130, output[-2000:]
    report, msgs = _after_interrupt(folder)
    assert report["interrupted"] == {"signal": "SIGINT", "action": "hold", "result": "held"}
    assert report["on_interrupt"] == "hold" and report["link"]["datagrams_in"] > 0
    assert report["setpoint_audit"]["ok"]
    assert not any(_is_land(m) for _, m in msgs)
    end = msgs[-1][0]
    for s in SYSTEMS:
        sent = [(t, m) for t, m in msgs if m.get_type() == "SET_POSITION_TARGET_LOCAL_NED" and m.target_system == s]
        assert any(abs(m.vx) + abs(m.vy) > 0.1 for _, m in sent)  # it was flying
        last = [m for t, m in sent if t >= end - 0.4]
        assert len(last) >= 3 and all((m.vx, m.vy, m.vz) == (0.0, 0.0, 0.0) for m in last), s
        # Zero from the interrupt on: after the last moving setpoint, only zeros, for ~0.5 s.
        t_moving = max(t for t, m in sent if (m.vx, m.vy, m.vz) != (0.0, 0.0, 0.0))
        zeros = [t for t, m in sent if t > t_moving]
        assert zeros and zeros[-1] - zeros[0] >= 0.3, (s, zeros)
        beats = [m for t, m in msgs if m.get_type() == "HEARTBEAT" and m.get_srcSystem() == s]
        assert beats[-1].custom_mode == GUIDED and beats[-1].base_mode & MAV.MAV_MODE_FLAG_SAFETY_ARMED


def test_a_bad_on_interrupt_is_one_error_line(tmp_path, monkeypatch, capsys) -> None:
    from gcs.cli import main

    for command in (["run", str(small_scenario(tmp_path))], ["connect", "udpin:127.0.0.1:0", "--scenario", str(small_scenario(tmp_path))]):
        monkeypatch.setattr(sys, "argv", ["formation", *command, "--out", str(tmp_path / "x"), "--on-interrupt", "fly"])
        with pytest.raises(SystemExit) as exc:
            main()
        assert exc.value.code == 2
        err = capsys.readouterr().err
        assert err.strip() == "error: --on-interrupt must be hold or land, got 'fly'"
