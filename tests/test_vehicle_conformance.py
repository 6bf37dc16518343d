"""Every vehicle of a simulated fleet passes the project's conformance script, as ArduPilot Copter
SITL does: three vehicles in one ``python -m vehicle_sim`` process, each sending to its own port,
three conformance processes in parallel at --speedup 5.

The arm delay (65 simulated s = 13 wall s) outlasts the script's steps before arming, so each
vehicle refuses to arm at first and must explain why: all 17 steps run, as against SITL.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

from vehicle_sim.probe import consecutive_udp_sockets

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = ROOT / "tests" / "conformance" / "vehicle_conformance.py"
SPEEDUP = 5
ARM_DELAY = 65.0
COUNT = 3


def test_every_vehicle_of_a_fleet_passes_the_conformance_script() -> None:
    socks = consecutive_udp_sockets(COUNT)
    port = socks[0].getsockname()[1]
    for s in socks:  # free the ports for the conformance processes, which bind them at once
        s.close()
    checks: list[subprocess.Popen] = []
    fleet = None
    try:
        for k in range(COUNT):
            checks.append(subprocess.Popen(
                [sys.executable, str(SCRIPT), "--port", str(port + k), "--speedup", str(SPEEDUP), "--timeout", "90"],
                cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True))
        fleet = subprocess.Popen(
            [sys.executable, "-m", "vehicle_sim", "--count", str(COUNT), "--out", f"127.0.0.1:{port}",
             "--out-port-step", "1", "--speedup", str(SPEEDUP), "--arm-delay", str(ARM_DELAY)],
            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        outputs = [check.communicate(timeout=240)[0] for check in checks]
        fleet.terminate()
        _, fleet_err = fleet.communicate(timeout=10)
    finally:
        for p in checks + ([fleet] if fleet is not None else []):
            if p.poll() is None:
                p.kill()
                p.wait()
    for k, (check, out) in enumerate(zip(checks, outputs)):
        assert check.returncode == 0, f"vehicle {k + 1}:\n{out}"
        assert f"system {k + 1}:" in out
        assert "17/17 steps pass" in out, f"vehicle {k + 1}:\n{out}"
        assert "FAIL" not in out
    assert fleet.returncode == 0, fleet_err
