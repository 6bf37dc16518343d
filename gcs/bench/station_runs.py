"""Fault runs of the real ground station: ``formation connect`` in its own process against
simulated copters started in this process in groups (:class:`vehicle_sim.fleet.SimulatedFleet`,
one per group), so that one group can be stopped (a lost vehicle) or started late (a late
join), and the station killed and started again. Used by ``tests/test_station_faults.py`` and
``formation bench faults``."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any, Sequence

from vehicle_sim.fleet import SimulatedFleet

NINE = "table10-line-to-circle-9"
SPEEDUP = 3.0
"""The station plans in wall time: faster would starve it on a busy 2-core machine."""


def free_port() -> int:
    """A free UDP port on 127.0.0.1 (bound to port 0, then released)."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class ChildCommand:
    """A ``formation`` command in a child process, its stdout collected line by line.

    ``new_session``: the child leads its own process group (with whatever it starts, such as the
    simulator of ``formation run``), and :meth:`kill` ends that whole group."""

    def __init__(self, args: Sequence[str], out: Path, *, new_session: bool = False) -> None:
        self.out = Path(out)
        self.new_session = new_session
        self.proc = subprocess.Popen([sys.executable, "-m", "gcs.cli", *args], stdout=subprocess.PIPE,
                                     stderr=subprocess.STDOUT, text=True, start_new_session=new_session,
                                     env=dict(os.environ, PYTHONUNBUFFERED="1", COLUMNS="200"))
        self.pgid = os.getpgid(self.proc.pid) if new_session else None
        self.lines: list[str] = []
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            self.lines.append(line.rstrip("\n"))

    @property
    def output(self) -> str:
        return "\n".join(self.lines)

    def wait_for(self, text: str, timeout: float = 120.0) -> None:
        """Until a line of its output contains ``text``; AssertionError (with its last lines) if not."""
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if any(text in line for line in self.lines):
                return
            if self.proc.poll() is not None:
                break
            time.sleep(0.05)
        raise AssertionError(f"no {text!r} from {self.proc.args[3]}:\n" + "\n".join(self.lines[-40:]))

    def wait(self, timeout: float = 120.0) -> int:
        code = self.proc.wait(timeout)
        self._reader.join(5.0)
        return code

    def finish(self, timeout: float = 180.0) -> int:
        """Its exit code; killed if it has not ended within ``timeout``."""
        try:
            code = self.proc.wait(timeout)
        finally:
            self.kill()
        self._reader.join(5.0)
        return code

    def kill(self, sig: int = signal.SIGKILL) -> None:
        """End it (and, with ``new_session``, everything it started)."""
        try:
            if self.pgid is not None:
                os.killpg(self.pgid, sig)
            elif self.proc.poll() is None:
                self.proc.send_signal(sig)
        except ProcessLookupError:
            pass
        try:
            self.proc.wait(10.0)
        except subprocess.TimeoutExpired:
            pass

    close = kill

    def signal(self, sig: int) -> None:
        self.proc.send_signal(sig)
    # (defined after kill: in the class body, ``signal`` would hide the module in kill's default)

    def report(self) -> dict[str, Any]:
        return json.loads((self.out / "report.json").read_text())


class Station(ChildCommand):
    """``formation connect`` against vehicles sending to 127.0.0.1:``port``, writing into ``out``
    itself (``--overwrite``: a benchmark's case folder is its own, read back from there)."""

    def __init__(self, port: int, out: Path, *extra: str, scenario: str = NINE, speedup: float = SPEEDUP) -> None:
        super().__init__(["connect", f"udpin:127.0.0.1:{port}", "--scenario", scenario, "--out", str(out), "--overwrite",
                          "--speedup", str(speedup), "--ready-timeout", "60", "--max-horizons", "60", *extra], out)


class FleetGroups:
    """Starts groups of the scenario's vehicles on demand (system ids ``first..last``, each under
    its home); :meth:`stop_all` stops every one started."""

    def __init__(self, homes: Sequence[Any], speedup: float = SPEEDUP, arm_delay: float = 2.0, seed: int = 0) -> None:
        self.homes = list(homes)
        self.speedup, self.arm_delay, self.seed = speedup, arm_delay, seed
        self.started: list[SimulatedFleet] = []

    def start(self, first: int, last: int, port: int) -> SimulatedFleet:
        """Vehicles ``first..last`` (1-based, inclusive) sending to 127.0.0.1:``port``."""
        f = SimulatedFleet(self.homes[first - 1:last], sysid_base=first, out=("127.0.0.1", port),
                           speedup=self.speedup, arm_delay=self.arm_delay, seed=self.seed + first)
        self.started.append(f)
        return f.start()

    def stop_all(self) -> None:
        for f in self.started:
            f.stop()
        self.started.clear()


__all__ = ["NINE", "SPEEDUP", "FleetGroups", "Station", "free_port"]
