"""A short flight for the end-to-end tests of interrupts, foreign systems and the setpoint audit:
three simulated copters, 4 m up, to a triangle 6-10 m away, with a geofence; and
``formation run`` in its own process group (so that a test can kill it and everything it
started), its output read line by line."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

SMALL_TOML = """
name = "small-3"
description = "3 vehicles 5 m apart, 4 m up, to a triangle 6-10 m north: a short flight for the tests"
seed = 3
assignment = "optimal"
leader = 2
starts = [[-5.0, 0.0, 0.0], [0.0, 0.0, 0.0], [5.0, 0.0, 0.0]]
targets = [[-4.0, 6.0, 0.0], [0.0, 10.0, 0.0], [4.0, 6.0, 0.0]]

[site]
origin = [-35.363261, 149.165230, 584.0]
z0_height = 4.0

[controller]
model = "velocity"
horizon = 1.0
collisions = true
d_safe = 2.0
d_com = 50.0
penalty_weight = 1e4
pop_size = 20
generations = 20
error_tolerance = 0.3
max_horizons = 30

[controller.state_bounds]
x = [-30.0, 30.0]
y = [-30.0, 30.0]
z = [-10.0, 20.0]
"""
SPEEDUP = 4.0


def small_scenario(folder: Path) -> Path:
    path = Path(folder) / "small-3.toml"
    path.write_text(SMALL_TOML)
    return path


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class FormationRun:
    """``formation run`` as a child process (a new session: it and the simulator it starts form
    one process group), stdout collected; :meth:`close` kills whatever is left of that group."""

    def __init__(self, scenario: Path, out: Path, *extra: str, port: int = 0, speedup: float = SPEEDUP) -> None:
        cmd = [sys.executable, "-m", "gcs.cli", "run", str(scenario), "--out", str(out), "--speedup", str(speedup),
               "--port", str(port), "--arm-delay", "2", *extra]
        self.out = Path(out)
        self.proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                                     start_new_session=True, env=dict(os.environ, PYTHONUNBUFFERED="1", COLUMNS="200"))
        self.pgid = os.getpgid(self.proc.pid)
        self.lines: list[str] = []
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        for line in self.proc.stdout:
            self.lines.append(line.rstrip("\n"))

    @property
    def output(self) -> str:
        return "\n".join(self.lines)

    def wait_for(self, text: str, timeout: float = 90.0) -> None:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if any(text in line for line in self.lines):
                return
            if self.proc.poll() is not None:
                break
            time.sleep(0.02)
        raise AssertionError(f"no {text!r} from formation run:\n" + "\n".join(self.lines[-40:]))

    def signal(self, sig: int) -> None:
        self.proc.send_signal(sig)

    def wait(self, timeout: float = 120.0) -> int:
        code = self.proc.wait(timeout)
        self._reader.join(5.0)
        return code

    def close(self) -> None:
        """Kill the run and the simulator it started (its process group), if still there."""
        try:
            os.killpg(self.pgid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        try:
            self.proc.wait(10.0)
        except subprocess.TimeoutExpired:
            pass
        if self.proc.stdout is not None:
            self.proc.stdout.close()
