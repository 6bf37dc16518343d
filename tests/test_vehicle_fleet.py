"""A fleet as a whole: each vehicle's own origin and home, the command line, a hundred vehicles."""

from __future__ import annotations

import json
import math
import re
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from mavlink_bridge.dialect import GUIDED, MAV, new_codec
from mavlink_bridge.frames import SITL_HOME, geodetic_offset_ned, ned_offset_geodetic
from vehicle_sim.__main__ import main
from vehicle_sim.fleet import SimulatedFleet
from vehicle_sim.homes import Home, homes_on_line, load_homes
from vehicle_sim.probe import Probe, consecutive_udp_sockets

ROOT = Path(__file__).resolve().parents[1]
LINE = re.compile(r"^vehicle (\d+) udp 127\.0\.0\.1:(\d+) -> 127\.0\.0\.1:(\d+) home (\S+) (\S+) (\S+)$")


def test_local_position_is_relative_to_each_home_and_global_position_puts_them_apart() -> None:
    lat0, lon0, alt0 = SITL_HOME
    lat1, lon1, _ = ned_offset_geodetic((30.0, 40.0, 0.0), lat0, lon0, alt0)
    homes = [Home(lat0, lon0, alt0), Home(lat1, lon1, alt0 + 10.0, heading=90.0)]
    with Probe() as probe, SimulatedFleet(homes, out=("127.0.0.1", probe.port), speedup=10.0, arm_delay=1.0) as fleet:
        probe.fleet = fleet
        probe.heartbeat_to = {1, 2}
        probe.run_until(1.2)
        for s in (1, 2):
            probe.send(probe.link.mav.request_data_stream_encode(s, 1, MAV.MAV_DATA_STREAM_POSITION, 5, 1), s)
            probe.send(probe.link.mav.request_data_stream_encode(s, 1, MAV.MAV_DATA_STREAM_EXTRA1, 5, 1), s)
        probe.run_for(1.0)
        a, b = probe.last(1, "GLOBAL_POSITION_INT"), probe.last(2, "GLOBAL_POSITION_INT")
        for s in (1, 2):
            lp = probe.last(s, "LOCAL_POSITION_NED")
            assert (lp.x, lp.y, lp.z) == pytest.approx((0.0, 0.0, 0.0), abs=1e-3)   # its own EKF origin
            assert probe.last(s, "GLOBAL_POSITION_INT").relative_alt == 0
        ned = geodetic_offset_ned(b.lat * 1e-7, b.lon * 1e-7, b.alt * 1e-3, a.lat * 1e-7, a.lon * 1e-7, a.alt * 1e-3)
        np.testing.assert_allclose(ned, (30.0, 40.0, -10.0), atol=0.03)
        assert b.hdg == pytest.approx(9000, abs=10) and probe.last(2, "ATTITUDE").yaw == pytest.approx(math.pi / 2, abs=0.01)
        assert np.allclose(fleet.positions, 0.0)

        assert probe.command(1, MAV.MAV_CMD_DO_SET_MODE, MAV.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, GUIDED) == 0
        assert probe.command(1, MAV.MAV_CMD_COMPONENT_ARM_DISARM, 1) == 0
        assert probe.command(1, MAV.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 5) == 0
        probe.run_for(7.0)
        lp = probe.last(1, "LOCAL_POSITION_NED")
        assert lp.z == pytest.approx(-5.0, abs=0.1)
        assert probe.last(1, "GLOBAL_POSITION_INT").relative_alt == pytest.approx(5000, abs=100)
        assert fleet.positions[0, 2] == pytest.approx(-5.0, abs=0.1)
        lp = probe.last(2, "LOCAL_POSITION_NED")
        assert (lp.x, lp.y, lp.z) == pytest.approx((0.0, 0.0, 0.0), abs=1e-3)
        mark = probe.mark()
        assert probe.command(2, MAV.MAV_CMD_GET_HOME_POSITION) == 0
        home = probe.wait_msg(2, "HOME_POSITION", since=mark)
        assert (home.latitude * 1e-7, home.longitude * 1e-7, home.altitude * 1e-3) == pytest.approx(
            (lat1, lon1, alt0 + 10.0), abs=1e-6)


def test_the_command_line_prints_each_vehicle_then_ready_and_stops_cleanly() -> None:
    socks = consecutive_udp_sockets(3)
    port = socks[0].getsockname()[1]
    cmd = [sys.executable, "-m", "vehicle_sim", "--count", "3", "--sysid-base", "7", "--out", f"127.0.0.1:{port}",
           "--out-port-step", "1", "--speedup", "5", "--spacing", "10"]
    proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        lines = [proc.stdout.readline().rstrip("\n") for _ in range(4)]
        assert lines[3] == "ready"
        found = [LINE.match(line) for line in lines[:3]]
        assert all(found), lines
        homes = [tuple(float(g) for g in m.groups()[3:]) for m in found]
        for k, m in enumerate(found):
            sysid, local_port, out_port = (int(g) for g in m.groups()[:3])
            assert (sysid, out_port) == (7 + k, port + k)
            ned = geodetic_offset_ned(*homes[k], *homes[0])
            np.testing.assert_allclose(ned, (0.0, 10.0 * k, 0.0), atol=0.01)
            codec = new_codec(255, 190)
            socks[k].settimeout(5.0)
            data, addr = socks[k].recvfrom(65535)
            msgs = [x for x in codec.parse_buffer(data) or [] if x.get_type() == "HEARTBEAT"]
            assert addr == ("127.0.0.1", local_port) and msgs and msgs[0].get_srcSystem() == sysid
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=10) == 0
        assert proc.stderr.read() == ""
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        proc.stdout.close()
        proc.stderr.close()
        for s in socks:
            s.close()


@pytest.mark.parametrize("argv", [
    ["--count", "0"], ["--count", "101"], ["--home", "1,2"], ["--home", "95,0,0"], ["--gcs-failsafe", "explode"],
    ["--speedup", "0"], ["--out", "no-port"], ["--out", "127.0.0.1:70000"], ["--wind", "1,x,0"], ["--noise", "-1"],
    ["--arm-delay", "-3"], ["--homes", "/nonexistent/homes.json"], ["--count", "2", "--out-port-step", "-20000"],
])
def test_bad_arguments_are_one_error_line_and_exit_2(argv, capsys) -> None:
    assert main(argv) == 2
    out, err = capsys.readouterr()
    assert out == "" and err.startswith("error: ") and err.count("\n") == 1, err


def test_bad_arguments_from_a_real_process_exit_2_without_a_traceback() -> None:
    proc = subprocess.run([sys.executable, "-m", "vehicle_sim", "--count", "two"], cwd=ROOT, capture_output=True,
                          text=True, timeout=60)
    assert proc.returncode == 2 and proc.stdout == ""
    assert proc.stderr.startswith("error: ") and proc.stderr.count("\n") == 1 and "Traceback" not in proc.stderr


def test_homes_file(tmp_path: Path, capsys) -> None:
    good = tmp_path / "homes.json"
    good.write_text(json.dumps([{"latitude": 47.0, "longitude": 8.0, "altitude": 400.0, "heading": 45},
                                {"latitude": 47.0001, "longitude": 8.0, "altitude": 401.5}]))
    homes = load_homes(good)
    assert homes == [Home(47.0, 8.0, 400.0, 45.0), Home(47.0001, 8.0, 401.5, 0.0)]
    for text, why in (("[]", "non-empty"), ("{}", "non-empty"), ('[{"latitude": 1, "longitude": 2}]', "altitude"),
                      ('[{"latitude": 1, "longitude": 2, "altitude": 3, "colour": 1}]', "unknown"),
                      ('[{"latitude": "1", "longitude": 2, "altitude": 3}]', "number"), ("[", "JSON")):
        bad = tmp_path / "bad.json"
        bad.write_text(text)
        with pytest.raises(ValueError, match=why):
            load_homes(bad)
    assert main(["--count", "3", "--homes", str(good)]) == 2
    assert "lists 2 homes" in capsys.readouterr().err


def test_homes_on_a_line_are_spacing_metres_apart_going_east() -> None:
    homes = homes_on_line(4, SITL_HOME, 7.5)
    for k, h in enumerate(homes):
        ned = geodetic_offset_ned(h.latitude, h.longitude, h.altitude, *SITL_HOME)
        np.testing.assert_allclose(ned, (0.0, 7.5 * k, 0.0), atol=1e-3)


def test_a_hundred_vehicles_in_one_process_each_its_own_system_and_socket() -> None:
    with Probe() as probe, SimulatedFleet(homes_on_line(100), out=("127.0.0.1", probe.port), speedup=1.0) as fleet:
        probe.fleet = fleet
        seen: dict[int, tuple] = {}
        end = probe.wait_for(lambda r: (r.msg.get_type() == "HEARTBEAT" and seen.setdefault(r.msg.get_srcSystem(), 0) == 0
                                        and len(seen) == 100), timeout=20)
        assert end is not None
        assert sorted(seen) == list(range(1, 101))
        assert sorted(probe.link.peers) == list(range(1, 101))
        assert len(set(probe.link.peers.values())) == 100     # a socket (address) each
        assert {v.local_port for v in fleet.vehicles} == {a[1] for a in probe.link.peers.values()}
        assert fleet.positions.shape == (100, 3)
