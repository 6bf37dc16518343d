"""Start simulated vehicles (``python -m vehicle_sim``) for ``formation run``, one process for
the whole fleet, each vehicle's home on the ground under its start in the scenario; and, between
them and the ground station, a lossy link (:class:`LossyLink`) when one is asked for."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from gcs.scenario import Scenario
from mavlink_bridge.signing import SIGNING_KEY_ENV, SigningConfig


def homes_under_starts(scenario: Scenario) -> list[dict[str, float]]:
    """Each vehicle's home: the ground point under its start (latitude, longitude, the site's
    ground altitude)."""
    lat, lon, _ = scenario.site.to_geodetic(np.asarray(scenario.starts, dtype=float))
    return [{"latitude": float(a), "longitude": float(b), "altitude": float(scenario.site.altitude)}
            for a, b in zip(np.atleast_1d(lat), np.atleast_1d(lon))]


def _key_pipe(signing: SigningConfig) -> int:
    """The read end of a pipe holding the secret (hex): a child reads it as /dev/fd/N; no file,
    command line or environment ever holds it."""
    read, write = os.pipe()
    try:
        os.write(write, (signing.secret_hex() + "\n").encode())
    finally:
        os.close(write)
    return read



def stop_child(p: "subprocess.Popen[bytes] | None") -> None:
    """SIGTERM a child process (it may write what it counted), SIGKILL it if it does not go in 5 s."""
    if p is None or p.poll() is not None:
        return
    p.terminate()
    try:
        p.wait(5.0)
    except subprocess.TimeoutExpired:
        p.kill()
        p.wait(5.0)

class SimulatedVehicles:
    """The vehicle simulator as a child process; a context manager that always stops it."""

    def __init__(self, homes: list[dict[str, float]], gcs_port: int, folder: Path, *, speedup: float = 1.0,
                 arm_delay: float | None = None, seed: int = 0, extra: list[str] | None = None,
                 signing: SigningConfig | None = None) -> None:
        self.folder = Path(folder)
        self.homes_file = self.folder / "homes.json"
        self.log_file = self.folder / "vehicles.log"
        self.homes_file.write_text(json.dumps(homes, indent=1) + "\n")
        self.args = [sys.executable, "-m", "vehicle_sim", "--count", str(len(homes)),
                     "--out", f"127.0.0.1:{gcs_port}", "--homes", str(self.homes_file),
                     "--speedup", repr(float(speedup)), "--seed", str(int(seed))]
        if arm_delay is not None:
            self.args += ["--arm-delay", repr(float(arm_delay))]
        self.args += list(extra or [])
        self.signing = signing
        self.command: list[str] = list(self.args)
        """The command line the simulator was started with (with signing: the key pipe's path only)."""
        self.process: subprocess.Popen[bytes] | None = None

    def start(self, timeout: float = 30.0) -> None:
        log = self.log_file.open("wb")
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        env.pop(SIGNING_KEY_ENV, None)  # with signing the key goes through a pipe; without, the child has none
        self.command, key_fd = list(self.args), None
        if self.signing is not None:
            key_fd = _key_pipe(self.signing)
            self.command += ["--signing-key-file", f"/dev/fd/{key_fd}"] + (["--require-signing"] if self.signing.require else [])
        try:
            self.process = subprocess.Popen(self.command, stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                            env=env, pass_fds=() if key_fd is None else (key_fd,))
        finally:
            log.close()
            if key_fd is not None:
                os.close(key_fd)
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if self.process.poll() is not None:
                raise RuntimeError(f"the vehicle simulator exited with code {self.process.returncode}: "
                                   f"{self.tail()}")
            if b"\nready" in b"\n" + self.log_file.read_bytes():
                return
            time.sleep(0.05)
        self.stop()
        raise RuntimeError(f"the vehicle simulator did not get ready within {timeout:g} s: {self.tail()}")

    def tail(self) -> str:
        lines = self.log_file.read_text(errors="replace").strip().splitlines()
        return lines[-1] if lines else "(no output)"

    def stop(self) -> None:
        p, self.process = self.process, None
        stop_child(p)

    def __enter__(self) -> "SimulatedVehicles":
        self.start()
        return self

    def __exit__(self, *exc: Any) -> None:
        self.stop()


class LossyLink:
    """The fault injector (``python -m mavlink_bridge.relay``) as a child process between the
    ground station's port and the vehicles; a context manager that always stops it. Its counts
    are in :attr:`stats` (and ``relay.json``) once it has stopped; every datagram it received,
    before any fault, in ``relay.tlog``."""

    def __init__(self, gcs_port: int, folder: Path, *, up: Any, down: Any, seed: int = 0,
                 time_scale: float = 1.0) -> None:
        from dataclasses import asdict

        self.folder = Path(folder)
        self.log_file = self.folder / "relay.log"
        self.stats_file = self.folder / "relay.json"
        self.tlog_file = self.folder / "relay.tlog"
        self.stats_file.unlink(missing_ok=True)
        spec = lambda imp: ",".join(f"{k}={v!r}" for k, v in asdict(imp).items())  # noqa: E731
        self.args = [sys.executable, "-m", "mavlink_bridge.relay", "--gcs", f"127.0.0.1:{gcs_port}",
                     "--up", spec(up), "--down", spec(down), "--seed", str(int(seed)),
                     "--time-scale", repr(float(time_scale)), "--stats", str(self.stats_file),
                     "--tlog", str(self.tlog_file)]
        self.process: subprocess.Popen[bytes] | None = None
        self.port: int | None = None
        """Where the vehicles must send (known once started)."""
        self.stats: dict[str, Any] | None = None

    def start(self, timeout: float = 15.0) -> int:
        log = self.log_file.open("wb")
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        self.process = subprocess.Popen(self.args, stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, env=env,
                                        start_new_session=True)  # a terminal's Ctrl-C is the station's to handle
        log.close()
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            text = self.log_file.read_text(errors="replace")
            if self.process.poll() is not None:
                raise RuntimeError(f"the lossy link exited with code {self.process.returncode}: {text.strip()[-300:]}")
            if "\nready" in "\n" + text:
                first = text.splitlines()[0].split()  # relay 127.0.0.1:PORT -> ...
                self.port = int(first[1].rpartition(":")[2])
                return self.port
            time.sleep(0.05)
        self.stop()
        raise RuntimeError(f"the lossy link did not get ready within {timeout:g} s")

    def stop(self) -> dict[str, Any] | None:
        """Stop it (SIGTERM: it writes its counts) and read the counts."""
        p, self.process = self.process, None
        stop_child(p)
        if self.stats is None and self.stats_file.exists():
            self.stats = json.loads(self.stats_file.read_text())
        return self.stats

    def __enter__(self) -> "LossyLink":
        self.start()
        return self

    def __exit__(self, *exc: Any) -> None:
        self.stop()
