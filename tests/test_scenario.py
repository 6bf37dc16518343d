"""Scenario files: the shipped ones load and match the paper, the generators' geometry, and every bad-file error."""

from __future__ import annotations

import copy
import math
from pathlib import Path

import numpy as np

from mavlink_bridge.frames import Site
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import linear_sum_assignment
from scipy.spatial.distance import cdist, pdist

from gcs import formations
from gcs.errors import UserError
from gcs.scenario import ScenarioError, list_scenarios, load_scenario, scenario_from_dict

SCENARIOS = Path(__file__).resolve().parents[1] / "scenarios"

TABLE7_STARTS = [
    (-8.7, -5.3, 28.2), (15.7, 16.4, -19.6), (-23.2, -3.4, 18.7), (-24.3, -16.5, 6),
    (0.2, -27.9, -11), (2.2, -11.5, -27.6), (-4.8, -6.6, 28.9), (-0.1, 0.5, -30),
    (19.9, -7.9, 21), (2.5, 0.7, 29.9),
]
TABLE7_TARGETS = [
    (24.3, 17.6, 0), (9.3, 28.5, 0), (-9.3, 28.5, 0), (-24.3, 17.6, 0), (-30, 0, 0),
    (-24.3, -17.6, 0), (-9.3, -28.5, 0), (9.3, -28.5, 0), (24.3, -17.6, 0), (30, 0, 0),
]


# --------------------------------------------------------------------- shipped scenarios
def test_the_shipped_scenarios_are_there() -> None:
    names = {p.name for p in list_scenarios()}
    expected = {"table7-assignment-10.toml", "table10-line-to-circle-9.toml", "obstacle-crossing.toml"}
    expected |= {f"table13-scale-{n}.toml" for n in range(10, 101, 10)}
    assert expected <= names


@pytest.mark.parametrize("path", list_scenarios(), ids=lambda p: p.name)
def test_every_shipped_scenario_loads_consistently(path: Path) -> None:
    s = load_scenario(path)
    n = s.n_vehicles
    assert s.source == path and s.name == path.stem
    assert s.starts.shape == (n, 3) and s.slots.shape == (n, 3)
    assert 0 <= s.leader < n
    assert s.leader_slot is None or 0 <= s.leader_slot < n
    c = s.controller
    assert 1 <= c.m <= c.p and c.horizon > 0 and c.pop_size >= 4 and c.generations >= 1
    assert np.all(c.input_bounds.as_array()[:, 0] < c.input_bounds.as_array()[:, 1])
    if c.collisions:
        assert pdist(s.starts).min() >= c.d_safe and pdist(s.slots).min() >= c.d_safe
        assert pdist(s.starts).max() <= c.d_com and pdist(s.slots).max() <= c.d_com
    assert not s.starts.flags.writeable  # frozen all the way down


def test_table7_matches_the_paper_and_its_known_optimum() -> None:
    s = load_scenario(SCENARIOS / "table7-assignment-10.toml")
    np.testing.assert_array_equal(s.starts, np.array(TABLE7_STARTS, dtype=float))
    np.testing.assert_array_equal(s.slots, np.array(TABLE7_TARGETS, dtype=float))
    D = cdist(s.starts, s.slots)
    rows, cols = linear_sum_assignment(D)
    assert D[rows, cols].sum() == pytest.approx(282.016, abs=1e-3)
    np.testing.assert_array_equal(cols + 1, [4, 1, 5, 6, 8, 9, 7, 3, 10, 2])
    assert s.assignment == "optimal"


def test_table10_targets_are_the_intended_circle_plus_the_leader_centre() -> None:
    s = load_scenario(SCENARIOS / "table10-line-to-circle-9.toml")
    np.testing.assert_allclose(s.starts, [[x, 0, 0] for x in range(-20, 21, 5)])
    assert s.leader == 4  # UAV 5, 0-based
    np.testing.assert_allclose(s.slots[s.leader_slot], [0, 0, 30])
    ring = np.delete(s.slots, s.leader_slot, axis=0)
    assert ring.shape == (8, 3)
    np.testing.assert_allclose(ring[:, 2], 30.0)
    np.testing.assert_allclose(np.hypot(ring[:, 0], ring[:, 1]), 30.0)
    angles = np.sort(np.degrees(np.arctan2(ring[:, 1], ring[:, 0])) % 360)
    np.testing.assert_allclose(np.diff(np.r_[angles, angles[0] + 360]), 45.0)
    assert pdist(s.slots).min() > 20  # no duplicated target (Table 10's typos are gone)
    # Table 10's correct rows are among the slots (rounded to 0.1 m as printed)
    for row in [(21.2, 21.2, 30), (0, 30, 30), (-30, 0, 30), (-21.2, -21.2, 30), (0, -30, 30), (21.2, -21.2, 30)]:
        assert cdist([row], s.slots).min() < 0.05
    c = s.controller
    assert c.model == "attitude" and c.p == c.m == 1 and c.horizon == 1.0 and c.collisions
    assert c.optimizer == "ahpsode" and c.optimizer_params["F"] == 0.2
    assert c.pop_size == 100 and c.generations == 100
    np.testing.assert_allclose(c.state_bounds, [[-100, 100]] * 3)  # Table 11's x typo fixed
    assert np.all(s.starts >= np.asarray(c.state_bounds)[:, 0])


def test_table11_bounds_are_converted_from_degrees() -> None:
    b = load_scenario(SCENARIOS / "table10-line-to-circle-9.toml").controller.input_bounds
    assert b.roll == pytest.approx((-math.pi / 4, math.pi / 4))
    assert b.pitch == pytest.approx((-math.pi / 4, math.pi / 4))
    assert b.yaw == pytest.approx((-math.pi / 2, math.pi / 2))
    assert b.speed == (-15.0, 15.0)


@pytest.mark.parametrize("n", range(10, 101, 10))
def test_table13_scale_cases(n: int) -> None:
    s = load_scenario(SCENARIOS / f"table13-scale-{n}.toml")
    assert s.n_vehicles == n
    c = s.controller
    assert c.pop_size == 50 and c.generations == 50 and not c.collisions
    assert c.input_bounds.speed == (-15.0, 15.0)
    # equidistant in [-30, 30]: a planar grid spanning x = -30 .. 30, every vehicle's nearest
    # neighbour the same distance away
    assert np.all(np.abs(s.starts) <= 30 + 1e-9) and np.all(s.starts[:, 2] == 0)
    assert s.starts[:, 0].min() == -30 and s.starts[:, 0].max() == pytest.approx(30)
    d = cdist(s.starts, s.starts) + np.diag(np.full(n, np.inf))
    np.testing.assert_allclose(d.min(axis=1), d.min())
    np.testing.assert_allclose(np.linalg.norm(s.slots - [0, 0, 50], axis=1), 15.0)
    np.testing.assert_allclose(s.slots[:, 2], 50.0)
    assert s.leader_slot is None and not s.obstacles


def test_obstacle_lies_on_some_straight_paths_of_the_optimal_assignment() -> None:
    s = load_scenario(SCENARIOS / "obstacle-crossing.toml")
    (ob,) = s.obstacles
    rows, cols = linear_sum_assignment(cdist(s.starts, s.slots))
    a, b = s.starts[rows], s.slots[cols]
    t = np.clip(np.einsum("ij,ij->i", ob.center - a, b - a) / np.einsum("ij,ij->i", b - a, b - a), 0, 1)
    miss = np.linalg.norm(a + t[:, None] * (b - a) - ob.center, axis=1)
    assert (miss < ob.radius).sum() >= 2
    assert np.all(np.linalg.norm(s.starts - ob.center, axis=1) > ob.radius)
    assert np.all(np.linalg.norm(s.slots - ob.center, axis=1) > ob.radius)


# --------------------------------------------------------------------- generators
centers = st.tuples(*[st.floats(-100, 100)] * 3)


@settings(max_examples=40, deadline=None)
@given(centers, st.floats(0.5, 50), st.integers(1, 60), st.floats(-2 * math.pi, 2 * math.pi))
def test_circle_points_are_equally_spaced_on_the_circle(center, radius, n, a0) -> None:
    p = formations.circle(center, radius, n, a0)
    assert p.shape == (n, 3)
    d = p - np.asarray(center)
    np.testing.assert_allclose(np.hypot(d[:, 0], d[:, 1]), radius, rtol=1e-9)
    np.testing.assert_allclose(d[:, 2], 0.0, atol=1e-9)
    ang = np.arctan2(d[:, 1], d[:, 0])
    np.testing.assert_allclose(d[0, :2], radius * np.array([math.cos(a0), math.sin(a0)]), atol=1e-9 * radius)
    if n > 1:
        # consecutive points 2 pi / n apart, compared on the circle (n = 2 gives +-pi)
        step_error = np.mod(np.diff(ang) - 2 * math.pi / n + math.pi, 2 * math.pi) - math.pi
        np.testing.assert_allclose(step_error, 0.0, atol=1e-9)


@settings(max_examples=40, deadline=None)
@given(centers, centers, st.integers(2, 50))
def test_line_includes_both_ends_with_equal_steps(a, b, n) -> None:
    p = formations.line(a, b, n)
    assert p.shape == (n, 3)
    np.testing.assert_allclose(p[0], a)
    np.testing.assert_allclose(p[-1], b, atol=1e-9)
    steps = np.linalg.norm(np.diff(p, axis=0), axis=1)
    np.testing.assert_allclose(steps, np.linalg.norm(np.subtract(b, a)) / (n - 1), atol=1e-9)


@settings(max_examples=40, deadline=None)
@given(centers, st.floats(0.5, 20), st.integers(1, 8), st.integers(1, 8))
def test_grid_count_spacing_and_order(origin, spacing, rows, cols) -> None:
    p = formations.grid(origin, spacing, rows, cols)
    assert p.shape == (rows * cols, 3)
    np.testing.assert_allclose(p[0], origin)
    np.testing.assert_allclose(p[-1], np.add(origin, [spacing * (cols - 1), spacing * (rows - 1), 0]))
    if rows * cols > 1:
        assert pdist(p).min() == pytest.approx(spacing)


@settings(max_examples=40, deadline=None)
@given(centers, st.floats(0.5, 20), st.floats(5, 85), st.integers(1, 15), st.floats(-180, 180))
def test_v_shape_wings_trail_the_apex_symmetrically(apex, spacing, half_deg, n, heading_deg) -> None:
    h, half = math.radians(heading_deg), math.radians(half_deg)
    p = formations.v_shape(apex, spacing, half, n, h)
    assert p.shape == (n, 3)
    np.testing.assert_allclose(p[0], apex)
    d = p[1:] - np.asarray(apex)
    k = (np.arange(1, n) + 1) // 2
    np.testing.assert_allclose(np.linalg.norm(d, axis=1), spacing * k, rtol=1e-9)
    forward = np.array([math.cos(h), math.sin(h), 0.0])
    along = d @ forward
    np.testing.assert_allclose(along, -spacing * k * math.cos(half), atol=1e-7)  # behind the apex
    side = d @ np.array([-math.sin(h), math.cos(h), 0.0])  # + is left of the heading
    np.testing.assert_allclose(side[0::2], spacing * k[0::2] * math.sin(half), atol=1e-7)
    np.testing.assert_allclose(side[1::2], -spacing * k[1::2] * math.sin(half), atol=1e-7)


@settings(max_examples=20, deadline=None)
@given(centers, st.floats(1, 50), st.integers(1, 40), st.integers(0, 2**31))
def test_random_in_sphere_is_inside_and_reproducible(center, radius, n, seed) -> None:
    p = formations.random_in_sphere(center, radius, n, np.random.default_rng(seed))
    assert p.shape == (n, 3)
    assert np.all(np.linalg.norm(p - np.asarray(center), axis=1) <= radius * (1 + 1e-12))
    np.testing.assert_array_equal(p, formations.random_in_sphere(center, radius, n, np.random.default_rng(seed)))


def test_random_in_sphere_respects_min_separation_and_fails_when_crowded() -> None:
    p = formations.random_in_sphere((0, 0, 0), 30, 10, np.random.default_rng(1), min_separation=8)
    assert pdist(p).min() >= 8
    with pytest.raises(ValueError, match="could not place"):
        formations.random_in_sphere((0, 0, 0), 1, 10, np.random.default_rng(1), min_separation=5, max_draws=500)


def test_random_in_sphere_fills_the_ball_uniformly() -> None:
    p = formations.random_in_sphere((0, 0, 0), 1.0, 20000, np.random.default_rng(0))
    r = np.linalg.norm(p, axis=1)
    assert np.mean(r < 0.5) == pytest.approx(0.125, abs=0.01)  # volume fraction of the inner half-radius ball
    np.testing.assert_allclose(p.mean(axis=0), 0.0, atol=0.02)


# --------------------------------------------------------------------- loader conversions
BASE: dict = {
    "name": "base",
    "leader": 2,
    "starts": {"kind": "line", "start": [-10.0, 0.0, 0.0], "end": [10.0, 0.0, 0.0], "count": 3},
    "targets": [[0.0, 10.0, 10.0], [0.0, 0.0, 10.0], [0.0, -10.0, 10.0]],
    "controller": {
        "d_safe": 2.0, "d_com": 50.0, "penalty_weight": 1e4,
        "error_tolerance": 0.1, "max_horizons": 20,
    },
}


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, float):
        return "inf" if v == math.inf else ("-inf" if v == -math.inf else repr(v))
    if isinstance(v, int):
        return str(v)
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{k} = {_toml_value(x)}" for k, x in v.items()) + " }"
    raise TypeError(v)


def dump_toml(data: dict, prefix: str = "") -> str:
    """A small TOML writer for the tests (tables become [sections], lists of tables [[arrays]])."""
    simple = {k: v for k, v in data.items()
              if not isinstance(v, dict) and not (isinstance(v, list) and v and all(isinstance(x, dict) for x in v))}
    out = [f"{k} = {_toml_value(v)}" for k, v in simple.items()]
    for k, v in data.items():
        name = f"{prefix}{k}"
        if isinstance(v, dict):
            out += ["", f"[{name}]", dump_toml(v, name + ".")]
        elif isinstance(v, list) and v and all(isinstance(x, dict) for x in v):
            for x in v:
                out += ["", f"[[{name}]]", dump_toml(x, name + ".")]
    return "\n".join(out)


def write(tmp_path: Path, data: dict, name: str = "case.toml") -> Path:
    path = tmp_path / name
    path.write_text(dump_toml(data) + "\n")
    return path


def test_base_case_loads_with_the_paper_defaults(tmp_path: Path) -> None:
    s = load_scenario(write(tmp_path, BASE))
    c = s.controller
    assert (c.model, c.horizon, c.p, c.m, c.pop_size, c.generations) == ("attitude", 1.0, 1, 1, 100, 100)
    np.testing.assert_array_equal(c.Q, [1, 1, 1])
    assert c.optimizer == "ahpsode" and c.optimizer_params == {"F": 0.2}
    assert c.input_bounds.yaw == pytest.approx((-math.pi / 2, math.pi / 2))
    assert c.state_bounds is None and s.leader == 1 and s.leader_slot is None and s.seed == 0
    assert s.assignment == "optimal"
    same = scenario_from_dict(copy.deepcopy(BASE))
    np.testing.assert_array_equal(same.starts, s.starts)
    assert same.source is None


def test_site_places_the_frame_and_defaults_to_sitl_home(tmp_path: Path) -> None:
    assert load_scenario(write(tmp_path, BASE)).site == Site()
    data = copy.deepcopy(BASE)
    data["site"] = {"origin": [47.0, 8.0, 400.0], "z0_height": 20.0}
    site = load_scenario(write(tmp_path, data)).site
    assert (site.latitude, site.longitude, site.altitude, site.z0_height) == (47.0, 8.0, 400.0, 20.0)
    lat, lon, alt = site.to_geodetic(np.array([0.0, 0.0, 0.0]))
    assert (float(lat), float(lon)) == pytest.approx((47.0, 8.0)) and float(alt) == pytest.approx(420.0)


def test_angles_in_generators_are_degrees(tmp_path: Path) -> None:
    data = copy.deepcopy(BASE)
    data["targets"] = {"kind": "circle", "center": [0.0, 0.0, 5.0], "radius": 10.0, "count": 3, "start_angle": 90.0}
    data["controller"]["input_bounds"] = {"roll": [-30.0, 30.0], "yaw": [-180.0, 180.0]}
    s = load_scenario(write(tmp_path, data))
    np.testing.assert_allclose(s.slots[0], [0, 10, 5], atol=1e-12)
    assert s.controller.input_bounds.roll == pytest.approx((-math.pi / 6, math.pi / 6))
    assert s.controller.input_bounds.yaw == pytest.approx((-math.pi, math.pi))
    assert s.controller.input_bounds.pitch == pytest.approx((-math.pi / 4, math.pi / 4))  # Table 11 default kept


def test_composite_targets_and_random_starts_are_reproducible(tmp_path: Path) -> None:
    data = copy.deepcopy(BASE)
    data["seed"] = 5
    data["starts"] = {"kind": "random_sphere", "center": [0.0, 0.0, 0.0], "radius": 30.0, "count": 3, "min_separation": 3.0}
    data["targets"] = [
        {"kind": "explicit", "points": [[0.0, 0.0, 30.0]]},
        {"kind": "line", "start": [-10.0, 0.0, 30.0], "end": [10.0, 0.0, 30.0], "count": 2},
    ]
    data["leader_slot"] = 1
    a, b = load_scenario(write(tmp_path, data)), load_scenario(write(tmp_path, data, "again.toml"))
    np.testing.assert_array_equal(a.starts, b.starts)
    np.testing.assert_allclose(a.slots, [[0, 0, 30], [-10, 0, 30], [10, 0, 30]])
    assert a.leader_slot == 0
    data["starts"]["seed"] = 6  # its own seed overrides the scenario's
    assert not np.array_equal(load_scenario(write(tmp_path, data)).starts, a.starts)


def test_collisions_off_needs_no_distances_and_skips_spacing(tmp_path: Path) -> None:
    data = copy.deepcopy(BASE)
    data["controller"] = {"collisions": False, "error_tolerance": 0.1, "max_horizons": 5}
    data["targets"] = [[0.0, 0.0, 10.0], [0.5, 0.0, 10.0], [1.0, 0.0, 10.0]]  # 0.5 m apart
    c = load_scenario(write(tmp_path, data)).controller
    assert not c.collisions and c.d_com == math.inf and c.penalty_weight == 0.0


# --------------------------------------------------------------------- bad files
def _set(data: dict, dotted: str, value) -> None:
    keys = dotted.split(".")
    for k in keys[:-1]:
        data = data.setdefault(k, {})
    if value is _DELETE:
        del data[keys[-1]]
    else:
        data[keys[-1]] = value


_DELETE = object()

BAD_CASES = [
    # (id, {dotted key: value}, field named in the message, words in the message)
    ("site-origin-short", {"site": {"origin": [1.0, 2.0]}}, "site.origin", "[latitude, longitude, altitude]"),
    ("site-latitude", {"site": {"origin": [95.0, 2.0, 0.0]}}, "site.origin", "latitude"),
    ("site-unknown-key", {"site": {"height": 3.0}}, "site.height", "unknown key"),
    ("missing-leader", {"leader": _DELETE}, "leader", "missing"),
    ("missing-tolerance", {"controller.error_tolerance": _DELETE}, "controller.error_tolerance", "missing"),
    ("missing-d_safe", {"controller.d_safe": _DELETE}, "controller.d_safe", "required when collisions"),
    ("missing-controller", {"controller": _DELETE}, "controller", "missing"),
    ("string-for-number", {"controller.horizon": "1 s"}, "controller.horizon", "must be a number"),
    ("bool-for-number", {"controller.d_safe": True}, "controller.d_safe", "must be a number"),
    ("float-for-integer", {"controller.pop_size": 50.5}, "controller.pop_size", "must be an integer"),
    ("string-in-point", {"targets": [[0.0, 10.0, "ten"], [0.0, 0.0, 10.0], [0.0, -10.0, 10.0]]}, "targets[1][3]", "must be a number"),
    ("count-mismatch", {"targets": [[0.0, 10.0, 10.0], [0.0, -10.0, 10.0]]}, "targets", "2 slots but starts has 3"),
    ("point-of-two", {"targets": [[0.0, 10.0], [0.0, 0.0, 10.0], [0.0, -10.0, 10.0]]}, "targets[1]", "3 numbers"),
    ("generator-count-zero", {"starts.count": 0}, "starts.count", "at least 1"),
    ("slots-too-close", {"targets": [[0.0, 1.0, 10.0], [0.0, 0.0, 10.0], [0.0, -10.0, 10.0]]}, "targets", "slots 1 and 2"),
    ("starts-too-close", {"starts.end": [-9.0, 0.0, 0.0]}, "starts", "vehicles 1 and 2"),
    ("starts-beyond-d_com", {"controller.d_com": 15.0}, "starts", "vehicles 1 and 3"),
    ("duplicate-slots-even-without-collisions",
     {"targets": [[0.0, 1.0, 10.0], [0.0, 1.0, 10.0], [0.0, -10.0, 10.0]], "controller": {"collisions": False, "error_tolerance": 0.1, "max_horizons": 5}},
     "targets", "coincide"),
    ("leader-too-big", {"leader": 4}, "leader", "vehicle 4 does not exist"),
    ("leader-zero", {"leader": 0}, "leader", "does not exist"),
    ("leader-slot-too-big", {"leader_slot": 9}, "leader_slot", "slot 9 does not exist"),
    ("leader-slot-word", {"leader_slot": "centre"}, "leader_slot", "free"),
    ("bounds-min-gt-max", {"controller.input_bounds.roll": [45.0, -45.0]}, "controller.input_bounds.roll", "min must be less than max"),
    ("speed-min-gt-max", {"controller.input_bounds.speed": [15.0, -15.0]}, "controller.input_bounds.speed", "min must be less than max"),
    ("state-bounds-min-gt-max", {"controller.state_bounds": {"x": [100.0, 0.0], "y": [-1.0, 1.0], "z": [-1.0, 1.0]}}, "controller.state_bounds.x", "min must be less than max"),
    ("pitch-at-90", {"controller.input_bounds.pitch": [-90.0, 45.0]}, "controller.input_bounds.pitch", "(-90, 90) degrees"),
    ("roll-in-radians-by-mistake", {"controller.input_bounds.roll": [-100.0, 100.0]}, "controller.input_bounds.roll", "degrees"),
    ("start-outside-state-box", {"controller.state_bounds": {"x": [0.0, 100.0], "y": [-100.0, 100.0], "z": [-100.0, 100.0]}}, "controller.state_bounds.x", "vehicle 1"),
    ("p-less-than-m", {"controller.p": 1, "controller.m": 2}, "controller.m", "1 <= m <= p"),
    ("m-zero", {"controller.m": 0}, "controller.m", "at least 1"),
    ("unknown-model", {"controller.model": "quadrotor"}, "controller.model", "attitude, velocity"),
    ("unknown-optimizer", {"controller.optimizer": "gradient"}, "controller.optimizer", "ahpsode"),
    ("unknown-assignment", {"assignment": "greedy"}, "assignment", "optimal"),
    ("unknown-kind", {"starts.kind": "spiral"}, "starts.kind", "circle"),
    ("missing-kind-key", {"starts.count": _DELETE}, "starts.count", "missing"),
    ("zero-horizon", {"controller.horizon": 0.0}, "controller.horizon", "positive"),
    ("negative-horizon", {"controller.horizon": -1.0}, "controller.horizon", "positive"),
    ("zero-pop", {"controller.pop_size": 0}, "controller.pop_size", "at least 4"),
    ("zero-generations", {"controller.generations": 0}, "controller.generations", "at least 1"),
    ("zero-max-horizons", {"controller.max_horizons": 0}, "controller.max_horizons", "at least 1"),
    ("unknown-top-key", {"leeder": 2}, "leeder", "allowed keys: name, description"),
    ("unknown-controller-key", {"controller.dsafe": 2.0}, "controller.dsafe", "d_safe"),
    ("unknown-generator-key", {"starts.stop": [1.0, 0.0, 0.0]}, "starts.stop", "start, end, count"),
    ("unknown-bounds-key", {"controller.input_bounds.thrust": [0.0, 1.0]}, "controller.input_bounds.thrust", "roll, pitch, yaw, speed"),
    ("unknown-optimizer-param", {"controller.optimizer_params": {"Fx": 0.5}}, "controller.optimizer_params.Fx", "its parameters"),
    ("bad-optimizer-param-value", {"controller.optimizer_params": {"keep_fraction": 2.0}}, "controller.optimizer_params", "keep_fraction"),
    ("d_com-not-above-d_safe", {"controller.d_com": 1.0}, "controller.d_com", "must exceed"),
    ("non-positive-Q", {"controller.Q": [1.0, 0.0, 1.0]}, "controller.Q", "positive"),
    ("obstacle-on-a-slot", {"obstacles": [{"center": [0.0, 0.0, 10.0], "radius": 3.0}]}, "targets", "of obstacles[1] (radius + d_safe/2)"),
    ("obstacle-without-radius", {"obstacles": [{"center": [0.0, 5.0, 5.0]}]}, "obstacles[1].radius", "missing"),
    ("obstacle-with-collisions-off",
     {"obstacles": [{"center": [0.0, 5.0, 5.0], "radius": 1.0}], "controller": {"collisions": False, "error_tolerance": 0.1, "max_horizons": 5}},
     "obstacles", "collisions = false"),
]


@pytest.mark.parametrize("changes,field,words", [c[1:] for c in BAD_CASES], ids=[c[0] for c in BAD_CASES])
def test_a_bad_file_raises_one_line_naming_file_and_field(tmp_path: Path, changes, field, words) -> None:
    data = copy.deepcopy(BASE)
    for key, value in changes.items():
        _set(data, key, value)
    path = write(tmp_path, data, "bad-case.toml")
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    msg = str(info.value)
    assert "\n" not in msg
    assert msg.startswith(f"{path}: ")
    assert field in msg and words in msg, msg
    assert isinstance(info.value, UserError)


def test_toml_syntax_error_names_the_file_and_the_line(tmp_path: Path) -> None:
    path = tmp_path / "broken.toml"
    path.write_text("leader = 2\nstarts = = [[0, 0, 0]]\n")
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    msg = str(info.value)
    assert "\n" not in msg and msg.startswith(str(path)) and "TOML syntax error" in msg and "line" in msg


def test_missing_file(tmp_path: Path) -> None:
    path = tmp_path / "nowhere.toml"
    with pytest.raises(ScenarioError, match="nowhere.toml: file not found"):
        load_scenario(path)


def test_random_starts_that_break_d_safe_are_reported(tmp_path: Path) -> None:
    data = copy.deepcopy(BASE)
    data["starts"] = {"kind": "random_sphere", "center": [0.0, 0.0, 0.0], "radius": 1.0, "count": 3, "seed": 1}
    data["targets"] = [[0.0, 10.0, 10.0], [0.0, 0.0, 10.0], [0.0, -10.0, 10.0]]
    with pytest.raises(ScenarioError, match=r"case.toml: starts: vehicles \d and \d are .* closer than controller.d_safe"):
        load_scenario(write(tmp_path, data))


def test_dict_errors_name_the_source() -> None:
    data = copy.deepcopy(BASE)
    data["leader"] = "two"
    with pytest.raises(ScenarioError, match=r"^<dict>: leader: must be an integer"):
        scenario_from_dict(data)


def test_a_start_inside_the_obstacles_keep_out_margin_is_rejected(tmp_path) -> None:
    # the cost keeps vehicles radius + d_safe/2 from an obstacle's centre; a start at
    # radius + d_safe/4 is outside the sphere but inside that margin
    text = (SCENARIOS / "obstacle-crossing.toml").read_text()
    s = load_scenario(SCENARIOS / "obstacle-crossing.toml")
    (ob,) = s.obstacles
    start = np.asarray(s.starts[0])
    centre = start + np.array([0.0, 0.0, ob.radius + s.controller.d_safe / 4])
    bad = tmp_path / "margin.toml"
    bad.write_text(text.replace(f"center = {list(map(float, ob.center))}", f"center = {centre.tolist()}"))
    assert bad.read_text() != text
    with pytest.raises(ScenarioError, match="radius \\+ d_safe/2"):
        load_scenario(bad)
