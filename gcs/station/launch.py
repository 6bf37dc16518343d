"""Start simulated vehicles (``python -m vehicle_sim``) for ``formation run``, one process for
the whole fleet, each vehicle's home on the ground under its start in the scenario."""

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
        if p is None or p.poll() is not None:
            return
        p.terminate()
        try:
            p.wait(5.0)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait(5.0)

    def __enter__(self) -> "SimulatedVehicles":
        self.start()
        return self

    def __exit__(self, *exc: Any) -> None:
        self.stop()
