"""``formation simulate``: a scenario flown end to end, checked from the files it writes.

The 9-UAV case (Tables 9-11) and the obstacle case each run once per module (fixtures); the
properties are recomputed from the CSV/JSON files, independently of the controller's own
bookkeeping: formation reached, D_safe <= every pairwise distance <= D_com (sampled and by the
exact closest approach of linear motion), inputs inside Table 11, inputs reproduce the
trajectory, the obstacle never entered.
"""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import numpy as np
import pytest
import typer
from matplotlib.image import imread
from typer.testing import CliRunner

from gcs.cli.simulate import simulate
from gcs.errors import UserError
from gcs.rhc import AttitudeModel
from gcs.scenario import ScenarioError, list_scenarios
from gcs.scenario import load_scenario, scenario_path
from gcs.simulate import apply_overrides, run_simulation
from gcs.simulation_report import FIGURES, write_results

NINE = "table10-line-to-circle-9"
OBSTACLE = "obstacle-crossing"
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
DEG = math.pi / 180

app = typer.Typer()
app.command()(simulate)
runner = CliRunner()


# ----------------------------------------------------------------------------- helpers
def read_csv(path: Path) -> list[dict[str, str]]:
    with open(path, newline="", encoding="utf-8") as fh:
        return list(csv.DictReader(fh))


def trajectory_from_csv(path: Path) -> np.ndarray:
    """``(steps + 1, N, 3)`` from the long-format trajectory.csv."""
    rows = read_csv(path)
    steps = max(int(r["step"]) for r in rows) + 1
    n = max(int(r["vehicle"]) for r in rows)
    out = np.full((steps, n, 3), np.nan)
    for r in rows:
        out[int(r["step"]), int(r["vehicle"]) - 1] = [float(r["x_m"]), float(r["y_m"]), float(r["z_m"])]
    assert not np.isnan(out).any(), "trajectory.csv misses a (step, vehicle) row"
    return out


def inputs_from_csv(path: Path, columns: list[str]) -> np.ndarray:
    rows = read_csv(path)
    steps = max(int(r["step"]) for r in rows) + 1
    n = max(int(r["vehicle"]) for r in rows)
    out = np.full((steps, n, len(columns)), np.nan)
    for r in rows:
        out[int(r["step"]), int(r["vehicle"]) - 1] = [float(r[c]) for c in columns]
    assert not np.isnan(out).any()
    return out


def exact_pair_extremes(traj: np.ndarray) -> tuple[float, float]:
    """Least and greatest pairwise distance along piecewise-linear motion, exactly.

    On a step the relative position is ``r(s) = r0 + s w``, ``s`` in [0, 1]: ``|r(s)|²`` is a
    quadratic whose minimum is at ``s* = clip(-r0·w / w·w, 0, 1)``; ``|r|`` is convex, so its
    maximum is at an endpoint.
    """
    n = traj.shape[1]
    iu = np.triu_indices(n, k=1)
    least, greatest = math.inf, 0.0
    for a, b in zip(traj[:-1], traj[1:]):
        r0 = (a[:, None, :] - a[None, :, :])[iu]
        w = ((b - a)[:, None, :] - (b - a)[None, :, :])[iu]
        ww = np.einsum("pk,pk->p", w, w)
        s = np.where(ww > 0, -np.einsum("pk,pk->p", r0, w) / np.where(ww > 0, ww, 1.0), 0.0)
        s = np.clip(s, 0.0, 1.0)
        least = min(least, float(np.linalg.norm(r0 + s[:, None] * w, axis=1).min()))
        greatest = max(greatest, float(np.linalg.norm(r0, axis=1).max()), float(np.linalg.norm(r0 + w, axis=1).max()))
    return least, greatest


def sampled_pair_distances(traj: np.ndarray, per_step: int = 20) -> np.ndarray:
    s = np.linspace(0.0, 1.0, per_step + 1)[:, None, None]
    pts = np.concatenate([a + s * (b - a) for a, b in zip(traj[:-1], traj[1:])])
    n = traj.shape[1]
    iu = np.triu_indices(n, k=1)
    return np.linalg.norm(pts[:, :, None, :] - pts[:, None, :, :], axis=-1)[:, iu[0], iu[1]]


def path_to_point_distance(traj: np.ndarray, centre: np.ndarray) -> float:
    """Least distance from ``centre`` to any vehicle's straight steps (exact segment-to-point)."""
    a, b = traj[:-1], traj[1:]
    w, c = b - a, centre - a
    ww = np.einsum("...k,...k->...", w, w)
    s = np.clip(np.where(ww > 0, np.einsum("...k,...k->...", c, w) / np.where(ww > 0, ww, 1.0), 0.0), 0.0, 1.0)
    return float(np.linalg.norm(c - s[..., None] * w, axis=-1).min())


# ----------------------------------------------------------------------------- fixtures
@pytest.fixture(scope="module")
def nine(tmp_path_factory):
    """The 9-UAV case, run once: (result, output folder)."""
    folder = tmp_path_factory.mktemp("nine")
    result = run_simulation(load_scenario(NINE))
    write_results(result, folder)
    return result, folder


@pytest.fixture(scope="module")
def obstacle(tmp_path_factory):
    folder = tmp_path_factory.mktemp("obstacle")
    result = run_simulation(load_scenario(OBSTACLE))
    write_results(result, folder)
    return result, folder


# ----------------------------------------------------------------------------- the 9-UAV case
def test_nine_reaches_the_formation(nine):
    result, folder = nine
    tol = result.scenario.controller.error_tolerance
    assert tol == pytest.approx(0.1)
    rows = read_csv(folder / "horizons.csv")
    assert len(rows) == len(result.rhc.horizons) <= result.scenario.controller.max_horizons
    assert [int(r["horizon"]) for r in rows] == list(range(1, len(rows) + 1))
    assert float(rows[-1]["error_rms_m"]) < 0.1
    assert result.converged and result.final_error_rms < 0.1
    assert float(rows[-1]["error_rms_m"]) == result.final_error_rms
    # independently: the final positions of trajectory.csv against the assigned slots of summary.json
    traj = trajectory_from_csv(folder / "trajectory.csv")
    summary = json.loads((folder / "summary.json").read_text())
    targets = np.asarray(result.scenario.slots)[np.array(summary["assignment"]["slots"]) - 1]
    assert math.sqrt(np.mean(np.sum((traj[-1] - targets) ** 2, axis=1))) < 0.1
    np.testing.assert_allclose(traj[0], result.scenario.starts)
    assert summary["totals"]["converged"] is True
    assert summary["totals"]["time_to_formation_s"] == pytest.approx((traj.shape[0] - 1) * 1.0)


def test_nine_never_breaks_d_safe_or_d_com(nine):
    result, folder = nine
    d_safe, d_com = result.scenario.controller.d_safe, result.scenario.controller.d_com
    assert (d_safe, d_com) == (2.0, 80.0)
    traj = trajectory_from_csv(folder / "trajectory.csv")
    sampled = sampled_pair_distances(traj)
    assert sampled.min() >= d_safe and sampled.max() <= d_com
    least, greatest = exact_pair_extremes(traj)
    assert d_safe <= least <= sampled.min() + 1e-9
    assert greatest <= d_com
    # the run's own exact bookkeeping agrees with the recomputation from the file
    assert result.rhc.least_separation == pytest.approx(least, abs=1e-9)
    assert result.rhc.greatest_separation == pytest.approx(greatest, abs=1e-9)


def test_nine_leader_ends_at_its_slot(nine):
    result, folder = nine
    traj = trajectory_from_csv(folder / "trajectory.csv")
    assert result.leader == 4  # UAV 5
    assert np.linalg.norm(traj[-1, 4] - [0.0, 0.0, 30.0]) < result.scenario.controller.error_tolerance


def test_nine_inputs_within_table11_and_reproduce_the_trajectory(nine):
    result, folder = nine
    columns = ["roll_rad", "pitch_rad", "yaw_rad", "v_B_mps"]
    U = inputs_from_csv(folder / "inputs.csv", columns)
    traj = trajectory_from_csv(folder / "trajectory.csv")
    assert U.shape == (traj.shape[0] - 1, 9, 4)
    eps = 1e-12
    assert np.all(np.abs(U[..., 0]) <= 45 * DEG + eps)
    assert np.all(np.abs(U[..., 1]) <= 45 * DEG + eps)
    assert np.all(np.abs(U[..., 2]) <= 90 * DEG + eps)
    assert np.all(np.abs(U[..., 3]) <= 15.0 + eps)
    # the inputs as written fly the trajectory as written (eq. (28), T = 1 s)
    np.testing.assert_allclose(traj[1:], traj[:-1] + 1.0 * AttitudeModel().velocity(U), atol=1e-9)


def test_nine_summary_assignment_is_a_permutation_with_the_leader_pinned(nine):
    result, folder = nine
    summary = json.loads((folder / "summary.json").read_text())
    slots = summary["assignment"]["slots"]
    assert sorted(slots) == list(range(1, 10))
    assert slots[4] == 9  # leader UAV 5 on slot 9, the centre
    sc = result.scenario
    straight = float(np.linalg.norm(np.asarray(sc.slots)[np.array(slots) - 1] - sc.starts, axis=1).sum())
    assert summary["assignment"]["total_distance_m"] == pytest.approx(straight)
    assert summary["totals"]["straight_line_distance_m"] == pytest.approx(straight)
    assert summary["totals"]["distance_flown_m"] >= straight - 1e-9
    assert summary["scenario"]["name"] == NINE and summary["seed"] == 10
    assert summary["versions"]["numpy"] == np.__version__


def test_nine_figures_are_real_pngs(nine):
    _, folder = nine
    assert set(FIGURES) == {"trajectories_3d.png", "inputs.png", "distances.png", "convergence.png"}
    for name in FIGURES:
        path = folder / name
        assert path.read_bytes()[:8] == PNG_MAGIC, name
        img = imread(path)
        assert img.shape[0] >= 300 and img.shape[1] >= 400, name
        flat = img[..., :3].reshape(-1, 3)
        assert flat.std() > 0.05, f"{name} looks blank"
        assert len(np.unique(np.round(flat[:: max(1, len(flat) // 20000)], 2), axis=0)) > 20, name
    assert not list(folder.glob("*.tmp")) and not list(folder.glob(".*.tmp"))


# ----------------------------------------------------------------------------- obstacle case
def test_obstacle_never_entered(obstacle):
    result, folder = obstacle
    assert len(result.scenario.obstacles) == 1
    ob = result.scenario.obstacles[0]
    traj = trajectory_from_csv(folder / "trajectory.csv")
    # the straight lines would cross it (the scenario's point), the flown paths do not
    straight = np.stack([np.asarray(result.scenario.starts), result.targets])
    assert path_to_point_distance(straight, np.asarray(ob.center)) < ob.radius
    clearance = path_to_point_distance(traj, np.asarray(ob.center))
    assert clearance >= ob.radius + result.scenario.controller.d_safe / 2 - 1e-9  # the keep-out
    assert result.converged
    summary = json.loads((folder / "summary.json").read_text())
    assert summary["totals"]["obstacles"][0]["least_distance_to_centre_m"] == pytest.approx(clearance)


# ----------------------------------------------------------------------------- command line
def test_same_seed_same_trajectory_and_other_files_kept(obstacle, tmp_path):
    _, folder = obstacle
    out = tmp_path / "out"
    out.mkdir()
    (out / "notes.txt").write_text("mine")
    res = runner.invoke(app, [OBSTACLE, "--out", str(out), "--quiet"])
    assert res.exit_code == 0, res.output
    assert (out / "trajectory.csv").read_bytes() == (folder / "trajectory.csv").read_bytes()
    assert (out / "inputs.csv").read_bytes() == (folder / "inputs.csv").read_bytes()
    assert (out / "notes.txt").read_text() == "mine"


def test_not_reached_exits_1(tmp_path):
    res = runner.invoke(app, [NINE, "--out", str(tmp_path), "--max-horizons", "1", "--quiet"])
    assert res.exit_code == 1
    assert "formation not reached within 1 horizon" in res.output
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["totals"]["converged"] is False and summary["overrides"] == {"max_horizons": 1}
    assert summary["totals"]["final_error_rms_m"] > 0.1
    assert len(read_csv(tmp_path / "horizons.csv")) == 1


def test_unknown_scenario_name_lists_the_shipped_ones():
    with pytest.raises(UserError) as info:
        scenario_path("no-such-scenario")
    message = str(info.value)
    assert "\n" not in message and "no-such-scenario" in message
    for path in list_scenarios():
        assert path.stem in message
    res = runner.invoke(app, ["no-such-scenario"])
    assert res.exit_code != 0 and isinstance(res.exception, UserError)


def test_bad_field_gives_the_scenarios_one_line_error(tmp_path):
    text = scenario_path(OBSTACLE).read_text().replace("pop_size = 100", "pop_size = 2")
    bad = tmp_path / "bad.toml"
    bad.write_text(text)
    with pytest.raises(ScenarioError) as info:
        load_scenario(str(bad))
    message = str(info.value)
    assert "\n" not in message and "controller.pop_size" in message and str(bad) in message
    res = runner.invoke(app, [str(bad), "--out", str(tmp_path / "out")])
    assert isinstance(res.exception, ScenarioError)
    assert not (tmp_path / "out").exists()  # nothing written for a bad file
    with pytest.raises(ScenarioError, match="file not found"):
        load_scenario(str(tmp_path / "missing.toml"))


def test_overrides_replace_values_and_reject_bad_ones():
    base = load_scenario(OBSTACLE)
    sc, changes = apply_overrides(base, seed=7, assignment="AHPSODE", optimizer="spso", max_horizons=5)
    assert changes == {"seed": 7, "assignment": "ahpsode", "optimizer": "spso", "max_horizons": 5}
    assert (sc.seed, sc.assignment, sc.controller.optimizer, sc.controller.max_horizons) == (7, "ahpsode", "spso", 5)
    assert dict(sc.controller.optimizer_params) == {}  # the file's F = 0.2 belongs to AHPSODE
    np.testing.assert_array_equal(sc.starts, base.starts)
    assert base.seed == 3 and base.controller.optimizer == "ahpsode"  # the original is untouched
    assert apply_overrides(base) == (base, {})
    for kwargs, word in (({"optimizer": "nope"}, "optimizer"), ({"assignment": "nope"}, "assignment"),
                         ({"max_horizons": 0}, "max-horizons"), ({"seed": -1}, "seed")):
        with pytest.raises(UserError, match=word):
            apply_overrides(base, **kwargs)


def run_formation(monkeypatch, capsys, *args: str) -> tuple[int, str, str]:
    """The console entry point (gcs.cli.main), as a user's shell runs it."""
    import sys

    from gcs.cli import main

    monkeypatch.setattr(sys, "argv", ["formation", *args])
    try:
        main()
        code = 0
    except SystemExit as exc:
        code = exc.code
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def test_the_command_exits_2_with_one_line_for_bad_input(monkeypatch, capsys, tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text(scenario_path(OBSTACLE).read_text().replace("pop_size = 100", "pop_size = 2"))
    for args in (["simulate", "no-such-scenario"], ["simulate", str(bad)], ["simulate", ""],
                 ["simulate", OBSTACLE, "--out", str(bad)]):
        code, out, err = run_formation(monkeypatch, capsys, *args)
        lines = err.strip().splitlines()
        assert code == 2 and len(lines) == 1 and lines[0].startswith("error: "), (args, err)
        assert "Traceback" not in err + out


def test_the_command_exits_1_when_the_formation_is_not_reached(monkeypatch, capsys, tmp_path):
    code, out, err = run_formation(monkeypatch, capsys, "simulate", NINE, "--max-horizons", "1", "--quiet",
                                   "--out", str(tmp_path))
    assert code == 1 and "formation not reached within 1 horizon" in err
    assert json.loads((tmp_path / "summary.json").read_text())["totals"]["converged"] is False


# ----------------------------------------------------------------------------- safety
CROSSING = """
name = "crossing-pair"
description = "two vehicles whose straight paths meet at the origin at the same moment"
seed = 5
leader = 1
leader_slot = 1
starts = [[-10.0, 0.0, 10.0], [0.0, -10.0, 10.0]]
targets = [[10.0, 0.0, 10.0], [0.0, 10.0, 10.0]]

[controller]
model = "velocity"
collisions = false          # no penalty: only the hard D_safe check keeps them apart
d_safe = 2.0
pop_size = 30
generations = 30
error_tolerance = 0.1
max_horizons = 12

[controller.input_bounds]
speed = [-8.0, 8.0]
"""


def crossing_file(tmp_path: Path) -> Path:
    path = tmp_path / "crossing.toml"
    path.write_text(CROSSING)
    return path


def test_a_breach_fails_the_run_even_when_the_formation_is_reached(monkeypatch, capsys, tmp_path):
    import dataclasses

    from gcs.safety import SafetyGate

    real = SafetyGate.check
    monkeypatch.setattr(SafetyGate, "check",  # the safety gate disabled
                        lambda self, *a, **k: dataclasses.replace(real(self, *a, **k), ok=True, no_worse=True))
    out = tmp_path / "out"
    code, stdout, err = run_formation(monkeypatch, capsys, "simulate", str(crossing_file(tmp_path)), "--out", str(out))
    summary = json.loads((out / "summary.json").read_text())
    assert summary["totals"]["converged"] is True  # it got there ...
    assert code == 1  # ... but it broke D_safe on the way
    lines = [ln for ln in err.splitlines() if ln.startswith("SAFETY BREACH")]
    assert lines and all("vehicles 1 and 2" in ln and "< D_safe 2 m" in ln for ln in lines), err
    least, _ = exact_pair_extremes(trajectory_from_csv(out / "trajectory.csv"))
    assert least < 2.0
    safety = summary["safety"]
    assert safety["ok"] is False and safety["breach_count"] == len(lines) == len(safety["breaches"])
    assert safety["least_separation_m"] == pytest.approx(least, abs=1e-9)
    b = safety["breaches"][0]
    assert b["vehicles"] == [1, 2] and b["distance_m"] == pytest.approx(least, abs=1e-9)
    assert b["start_s"] <= b["time_s"] <= b["end_s"] and b["limit_m"] == 2.0
    assert "SAFETY BREACH" in (out / "summary.md").read_text()


def test_with_the_check_the_crossing_run_is_safe(monkeypatch, capsys, tmp_path):
    out = tmp_path / "out"
    code, stdout, err = run_formation(monkeypatch, capsys, "simulate", str(crossing_file(tmp_path)), "--out", str(out))
    assert code == 0 and "SAFETY BREACH" not in err + stdout, err
    least, _ = exact_pair_extremes(trajectory_from_csv(out / "trajectory.csv"))
    assert least >= 2.0
    assert min(sampled_pair_distances(trajectory_from_csv(out / "trajectory.csv")).min(), least) >= 2.0
    safety = json.loads((out / "summary.json").read_text())["safety"]
    assert safety["ok"] is True and safety["breaches"] == [] and safety["plans_refused"] >= 1
    rows = read_csv(out / "horizons.csv")
    assert any(r["safety"] == "modified" and float(r["proposed_min_distance_m"]) < 2.0 for r in rows)
