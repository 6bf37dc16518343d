"""``python -m vehicle_sim``: run N simulated ArduPilot Copters until SIGINT/SIGTERM.

Prints one line per vehicle (``vehicle SYSID udp 127.0.0.1:LOCALPORT -> HOST:PORT home LAT LON ALT``),
then ``ready``; bad arguments print one ``error:`` line and exit 2. At exit, one line per vehicle
that refused or ignored anything: ``input SYSID: N datagrams, M messages; refused or ignored: reason n, ...``.

MAVLink 2 signing: the key comes from ``--signing-key-file F`` or the environment variable
``FORMATION_SIGNING_KEY`` (a passphrase, as MAVProxy's ``signing key``, or 64 hex digits), never
from the command line; with a key the vehicles sign what they send, and ``--require-signing``
makes them refuse unsigned and wrongly signed input as ArduPilot does.
"""

from __future__ import annotations

import argparse
import signal
import sys
import threading

from mavlink_bridge.frames import SITL_HOME
from mavlink_bridge.signing import SIGNING_KEY_ENV, SigningConfig, load_secret

from .fleet import DEFAULT_ARM_DELAY, SimulatedFleet
from .homes import homes_on_line, load_homes
from .params import GCS_FAILSAFE_ACTIONS


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # one line, exit 2
        raise _UsageError(message)


class _UsageError(Exception):
    pass


def _floats(text: str, count: int, what: str) -> tuple[float, ...]:
    parts = text.split(",")
    try:
        values = tuple(float(p) for p in parts)
    except ValueError:
        raise _UsageError(f"{what} must be {count} comma-separated numbers, got {text!r}") from None
    if len(values) != count:
        raise _UsageError(f"{what} must be {count} comma-separated numbers, got {text!r}")
    return values


def _host_port(text: str) -> tuple[str, int]:
    host, sep, port = text.rpartition(":")
    if not sep or not host:
        raise _UsageError(f"--out must be HOST:PORT, got {text!r}")
    try:
        number = int(port)
    except ValueError:
        raise _UsageError(f"--out port must be a number, got {port!r}") from None
    if not 1 <= number <= 65535:
        raise _UsageError(f"--out port must be 1..65535, got {number}")
    return host, number


def build_parser() -> argparse.ArgumentParser:
    ap = _Parser(prog="python -m vehicle_sim", description="Simulated ArduPilot Copter quadrotors speaking MAVLink 2 over UDP.")
    ap.add_argument("--count", type=int, help="number of vehicles, 1..100 (default: one per --homes entry, else 1)")
    ap.add_argument("--sysid-base", type=int, default=1, help="system id of the first vehicle (default 1)")
    ap.add_argument("--out", default="127.0.0.1:14550", help="ground station address HOST:PORT (default 127.0.0.1:14550)")
    ap.add_argument("--out-port-step", type=int, default=0,
                    help="vehicle i sends to PORT + i*STEP (like SITL -I instances); 0: all to PORT")
    ap.add_argument("--speedup", type=float, default=1.0, help="simulated seconds per wall second (default 1)")
    ap.add_argument("--arm-delay", type=float, default=DEFAULT_ARM_DELAY,
                    help=f"simulated seconds before the EKF lets a vehicle arm (default {DEFAULT_ARM_DELAY:g}; SITL ~40)")
    ap.add_argument("--home", default=None, help="LAT,LON,ALT of the first home (default ArduPilot SITL's CMAC)")
    ap.add_argument("--spacing", type=float, default=5.0, help="metres between homes on a line going east (default 5)")
    ap.add_argument("--homes", default=None, help="JSON file: a list of {latitude, longitude, altitude, heading?}")
    ap.add_argument("--seed", type=int, default=0, help="seed of wind gusts and sensor noise (default 0)")
    ap.add_argument("--wind", default="0,0,0", help="wind N,E,D in m/s (the air's velocity; default calm)")
    ap.add_argument("--noise", type=float, default=0.0, help="position estimate error, metres one sigma (default 0)")
    ap.add_argument("--gcs-failsafe", choices=sorted(GCS_FAILSAFE_ACTIONS), default="continue",
                    help="what a vehicle does when the ground station's heartbeat stops for FS_GCS_TIMEOUT "
                         "(5 s): land, rtl or continue (FS_GCS_ENABLE 5, 1, 0; default continue as ArduPilot)")
    ap.add_argument("--param", action="append", default=[], metavar="NAME=VALUE",
                    help="set an ArduPilot parameter on every vehicle (repeatable), e.g. FENCE_ENABLE=1 or SYSID_ENFORCE=1")
    ap.add_argument("--signing-key-file", default=None, metavar="F",
                    help=f"MAVLink 2 signing key: a file (mode 600) holding a passphrase or 64 hex digits; "
                         f"default: the {SIGNING_KEY_ENV} environment variable, if set")
    ap.add_argument("--require-signing", action="store_true",
                    help="refuse unsigned and wrongly signed input (RADIO_STATUS excepted, as ArduPilot); needs a key")
    return ap


def _params(items: list[str]) -> dict[str, float]:
    out: dict[str, float] = {}
    for item in items:
        name, sep, value = item.partition("=")
        try:
            if not sep or not name.strip():
                raise ValueError
            out[name.strip().upper()] = float(value)
        except ValueError:
            raise _UsageError(f"--param must be NAME=VALUE with a number, got {item!r}") from None
    return out


def _signing(key_file: str | None, require: bool) -> SigningConfig | None:
    secret = load_secret(key_file)
    if secret is None:
        if require:
            raise _UsageError(f"--require-signing needs a key: --signing-key-file F or {SIGNING_KEY_ENV}")
        return None
    return SigningConfig(secret, require=require)


def make_fleet(argv: list[str] | None = None) -> SimulatedFleet:
    """The fleet the command line describes (ValueError / _UsageError on bad input)."""
    a = build_parser().parse_args(argv)
    if a.homes is not None:
        if a.home is not None:
            raise _UsageError("give --home or --homes, not both")
        homes = load_homes(a.homes)
        if a.count is not None and a.count != len(homes):
            raise _UsageError(f"--count {a.count} but {a.homes} lists {len(homes)} homes")
    else:
        count = 1 if a.count is None else a.count
        if not 1 <= count <= 100:
            raise _UsageError(f"--count must be 1..100, got {count}")
        origin = SITL_HOME if a.home is None else _floats(a.home, 3, "--home")
        homes = homes_on_line(count, origin, a.spacing)
    if not 1 <= len(homes) <= 100:
        raise _UsageError(f"1..100 vehicles, got {len(homes)}")
    if not a.speedup > 0 or a.speedup == float("inf"):
        raise _UsageError(f"--speedup must be a positive number, got {a.speedup}")
    if not a.noise >= 0:
        raise _UsageError(f"--noise must be >= 0 metres, got {a.noise}")
    return SimulatedFleet(homes, sysid_base=a.sysid_base, out=_host_port(a.out), out_port_step=a.out_port_step,
                          speedup=a.speedup, arm_delay=a.arm_delay, seed=a.seed, wind=_floats(a.wind, 3, "--wind"),
                          noise=a.noise, gcs_failsafe=a.gcs_failsafe, params=_params(a.param) or None,
                          signing=_signing(a.signing_key_file, a.require_signing))


def input_report(fleet: SimulatedFleet) -> list[str]:
    """One line per vehicle that refused or ignored anything it received."""
    lines = []
    for v, counts in zip(fleet.vehicles, fleet.input_counts()):
        refused = {k: n for k, n in sorted(counts.items()) if k not in ("datagrams", "messages") and n}
        if refused:
            lines.append(f"input {v.sysid}: {counts.get('datagrams', 0)} datagrams, {counts.get('messages', 0)} messages; "
                         "refused or ignored: " + ", ".join(f"{k} {n}" for k, n in refused.items()))
    return lines


def main(argv: list[str] | None = None) -> int:
    try:
        fleet = make_fleet(argv)
    except (_UsageError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr, flush=True)
        return 2
    done = threading.Event()

    def on_signal(signum, frame) -> None:
        done.set()

    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
    try:
        fleet.start()
    except OSError as exc:
        print(f"error: cannot open the vehicles' sockets: {exc.strerror or exc}", file=sys.stderr, flush=True)
        return 2
    try:
        for v in fleet.vehicles:
            print(f"vehicle {v.sysid} udp {v.local_host}:{v.local_port} -> {v.out_host}:{v.out_port} "
                  f"home {v.home.latitude:.7f} {v.home.longitude:.7f} {v.home.altitude:.2f}")
        print("ready", flush=True)
        while not done.wait(0.2):
            if not fleet.running:
                print(f"error: the simulation stopped: {fleet.error!r}", file=sys.stderr, flush=True)
                return 1
    finally:
        fleet.stop()
        for line in input_report(fleet):
            print(line)
        for line in fleet.handler_errors:
            print(f"error: a received message raised: {line}", file=sys.stderr)
        sys.stdout.flush()
    return 0


if __name__ == "__main__":
    sys.exit(main())
