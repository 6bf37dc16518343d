"""Property-based flights over MAVLink (issue 15): Hypothesis draws fleets nobody tuned for —
8 to 32 vehicles, from grids, lines, circles or random starts to lines, V's, circles, grids or
random slots across and through the start layout (paths cross), D_safe 2-5 m, speed bounds
3-15 m/s — on either setpoint encoder, a clean or a lossy link (20 % each way, 100 ms jitter),
calm or with wind and position noise in ``vehicle_sim``. Each case is flown by ``formation run``
(its own process, loopback UDP, at a speed-up) and judged from the .tlog by the code below,
which shares nothing with the station (pymavlink and pymap3d only): no pair of airborne vehicles
under D_safe. Whether the fleet also reaches its formation is not the property.

In CI it runs a few examples; a session runs more with, e.g.,
``FORMATION_FLIGHT_EXAMPLES=30 FORMATION_FLIGHT_SEED=7 pytest tests/test_safety_properties.py``.
A case that fails is kept in ``tests/scenarios/`` as a regression scenario (the test prints it).
"""

from __future__ import annotations

import math
import os
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pymap3d
from hypothesis import HealthCheck, Phase, given, seed, settings
from hypothesis import strategies as st
from pymavlink import mavutil

EXAMPLES = int(os.environ.get("FORMATION_FLIGHT_EXAMPLES", "2"))
SPEEDUP = float(os.environ.get("FORMATION_FLIGHT_SPEEDUP", "2"))
MAX_VEHICLES = int(os.environ.get("FORMATION_FLIGHT_MAX_VEHICLES", "32"))
AIRBORNE = 1.0  # m above home: both vehicles of a pair airborne

VARIANTS = {
    "velocity": (),
    "attitude": ("--encoder", "attitude"),
    "lossy": ("--loss", "0.2", "--jitter", "0.1"),
    "windy": ("--wind", "3,-2,0", "--noise", "0.3"),
}


# ----------------------------------------------------------------------------- the cases
def _line(n: int, spacing: float, heading: float) -> np.ndarray:
    u = np.array([math.cos(heading), math.sin(heading), 0.0])
    return (np.arange(n) - (n - 1) / 2)[:, None] * spacing * u


def _grid(n: int, spacing: float, heading: float) -> np.ndarray:
    cols = math.ceil(math.sqrt(n))
    k = np.arange(n)
    p = np.stack([k % cols - (cols - 1) / 2, k // cols - (math.ceil(n / cols) - 1) / 2, 0 * k], axis=1) * spacing
    c, s = math.cos(heading), math.sin(heading)
    return p @ np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]])


def _circle(n: int, spacing: float, heading: float) -> np.ndarray:
    r = max(spacing, spacing / (2 * math.sin(math.pi / n)))
    a = heading + 2 * math.pi * np.arange(n) / n
    return np.stack([r * np.cos(a), r * np.sin(a), 0 * a], axis=1)


def _v(n: int, spacing: float, heading: float) -> np.ndarray:
    k = np.arange(n)
    arm = (k + 1) // 2
    side = np.where(k % 2 == 1, 1.0, -1.0)
    back = heading + math.pi + side * math.radians(40.0)
    return np.stack([arm * spacing * np.cos(back), arm * spacing * np.sin(back), 0 * k], axis=1)


def _random(n: int, spacing: float, heading: float, rng: np.random.Generator) -> np.ndarray:
    half = 0.75 * spacing * math.sqrt(n)
    points: list[np.ndarray] = []
    while len(points) < n:
        q = np.append(rng.uniform(-half, half, 2), 0.0)
        if all(np.linalg.norm(q - p) >= spacing for p in points):
            points.append(q)
        else:
            half *= 1.002  # make room if the box is too tight
    return np.array(points)


LAYOUTS = {"line": _line, "grid": _grid, "circle": _circle, "v": _v}


def layout(kind: str, n: int, spacing: float, heading: float, rng: np.random.Generator) -> np.ndarray:
    if kind == "random":
        return _random(n, spacing, heading, rng)
    return LAYOUTS[kind](n, spacing, heading)


@dataclass(frozen=True)
class Case:
    n: int
    start_kind: str
    target_kind: str
    d_safe: float
    speed: float
    start_spacing: float
    target_spacing: float
    offset: tuple[float, float, float]
    heading: float
    seed: int
    variant: str

    def toml(self) -> str:
        rng = np.random.default_rng(self.seed)
        starts = layout(self.start_kind, self.n, self.start_spacing, 0.0, rng) + [0.0, 0.0, 10.0]
        targets = layout(self.target_kind, self.n, self.target_spacing, self.heading, rng) + [0.0, 0.0, 10.0]
        targets = targets + np.asarray(self.offset)

        def points(p: np.ndarray) -> str:
            return "[" + ", ".join(f"[{x:.2f}, {y:.2f}, {z:.2f}]" for x, y, z in p) + "]"

        return (f'name = "property-{self.seed}"\n'
                f'description = "{self}"\n'
                f"seed = {self.seed}\nassignment = \"optimal\"\nleader = 1\nleader_slot = 1\n"
                f'starts = {{ kind = "explicit", points = {points(starts)} }}\n'
                f'targets = {{ kind = "explicit", points = {points(targets)} }}\n\n'
                f"[controller]\nmodel = \"velocity\"\nd_safe = {self.d_safe}\nd_com = 1000.0\n"
                f"penalty_weight = 1e4\npop_size = 40\ngenerations = 40\nerror_tolerance = 0.5\n"
                f"max_horizons = 40\ninput_bounds = {{ speed = [0.0, {self.speed}] }}\n")


@st.composite
def cases(draw: st.DrawFn) -> Case:
    d_safe = draw(st.integers(20, 50)) / 10
    target_spacing = round(1.6 * d_safe + draw(st.floats(0.5, 4.0)), 1)
    return Case(
        n=draw(st.integers(8, MAX_VEHICLES)),
        start_kind=draw(st.sampled_from(["grid", "line", "circle", "random"])),
        target_kind=draw(st.sampled_from(["line", "v", "circle", "grid", "random"])),
        d_safe=d_safe,
        speed=draw(st.integers(6, 30)) / 2,
        start_spacing=round(max(2.0 * d_safe, 5.0) + draw(st.floats(0.0, 5.0)), 1),
        target_spacing=target_spacing,
        # the targets lie across the starts (their centre at most 25 m off, up to 10 m higher),
        # so that paths cross
        offset=(round(draw(st.floats(-25, 25)), 1), round(draw(st.floats(-25, 25)), 1), round(draw(st.floats(0, 10)), 1)),
        heading=round(draw(st.floats(0, 2 * math.pi)), 3),
        seed=draw(st.integers(0, 2**16)),
        variant=draw(st.sampled_from(sorted(VARIANTS))),
    )


# ----------------------------------------------------------------------------- the judge
def least_airborne_separation(tlog: Path, n: int) -> tuple[float, tuple[int, int], float]:
    """(least distance, pair, at wall time) between airborne vehicles 1..n, from the
    GLOBAL_POSITION_INT in the .tlog, in one east-north-up frame, linearly interpolated."""
    log = mavutil.mavlink_connection(str(tlog), dialect="ardupilotmega")
    tracks: dict[int, list[tuple[float, float, float, float, float]]] = {}
    while (msg := log.recv_match(type="GLOBAL_POSITION_INT")) is not None:
        s = msg.get_srcSystem()
        if 1 <= s <= n:
            tracks.setdefault(s, []).append((msg._timestamp, msg.lat / 1e7, msg.lon / 1e7, msg.alt / 1e3,
                                             msg.relative_alt / 1e3))
    assert sorted(tracks) == list(range(1, n + 1)), f"positions from {sorted(tracks)} only"
    lat0, lon0, alt0 = tracks[1][0][1:4]
    t_all = np.unique(np.concatenate([np.array(tr)[:, 0] for tr in tracks.values()]))
    pos, up = [], []
    for s in range(1, n + 1):
        a = np.array(tracks[s])
        e, nn, u = pymap3d.geodetic2enu(a[:, 1], a[:, 2], a[:, 3], lat0, lon0, alt0)
        inside = (t_all >= a[0, 0]) & (t_all <= a[-1, 0])
        pos.append(np.stack([np.interp(t_all, a[:, 0], c) for c in (e, nn, u)], axis=1))
        up.append(np.where(inside, np.interp(t_all, a[:, 0], a[:, 4]), -1.0))
    pos, airborne = np.array(pos), np.array(up) > AIRBORNE
    best = (math.inf, (0, 0), math.nan)
    for i in range(n):
        d = np.linalg.norm(pos[i + 1:] - pos[i], axis=2)
        d[~(airborne[i + 1:] & airborne[i])] = np.inf
        if d.size and d.min() < best[0]:
            j, k = np.unravel_index(np.argmin(d), d.shape)
            best = (float(d[j, k]), (i + 1, i + 2 + int(j)), float(t_all[k]))
    return best


def fly(case: Case, folder: Path) -> subprocess.CompletedProcess:
    scenario = folder / "case.toml"
    scenario.write_text(case.toml())
    cmd = [sys.executable, "-m", "gcs.cli", "run", str(scenario), "--out", str(folder / "out"), "--speedup",
           str(SPEEDUP), "--arm-delay", "3", "--quiet", "--max-horizons", "40", *VARIANTS[case.variant]]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=900, start_new_session=True)


@seed(int(os.environ.get("FORMATION_FLIGHT_SEED", "15")))
@settings(max_examples=EXAMPLES, deadline=None, database=None, derandomize=False,
          phases=(Phase.explicit, Phase.generate),  # no shrinking: each example is a flight
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
@given(case=cases())
def test_generated_fleets_never_fly_under_d_safe(tmp_path_factory, case: Case) -> None:
    folder = tmp_path_factory.mktemp("flight")
    proc = fly(case, folder)
    out = folder / "out"
    assert (out / "flight.tlog").exists(), proc.stdout[-2000:] + proc.stderr[-2000:]
    least, pair, _ = least_airborne_separation(out / "flight.tlog", case.n)
    print(f"{case}: least {least:.3f} m, exit {proc.returncode}")
    assert least >= case.d_safe, (f"pair {pair} at {least:.3f} m < D_safe {case.d_safe} m in {case}\n"
                                  f"{case.toml()}\n{proc.stdout[-3000:]}")
    # a run that did not finish says so: exit 1, never 0 and never a traceback
    assert proc.returncode in (0, 1), proc.stderr[-3000:]
    assert "Traceback" not in proc.stderr, proc.stderr[-3000:]
