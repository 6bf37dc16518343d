"""Simulate a scenario without MAVLink: scenario → assignment (eqs. (21)-(23)) → RHC (eqs. (28)-(31)).

Pure orchestration, no printing and no files (``gcs.simulation_report`` writes the output
folder, ``gcs.plots`` draws the figures, ``gcs.cli.simulate`` is the command):

* :func:`apply_overrides` replaces the scenario's seed, assignment method, optimizer or
  horizon count (``dataclasses.replace``; the options are checked first, one-line errors).
* :func:`run_simulation` assigns the targets (the leader pinned to ``leader_slot`` when the
  scenario fixes it), flies the vehicles there with :func:`gcs.rhc.run_rhc` (perfect model)
  and returns a :class:`SimulationResult` with everything the outputs need.
* :attr:`SimulationResult.breaches` re-checks the flown path against the limits, exactly and
  from the positions alone (:func:`gcs.safety.find_breaches`), independently of the
  controller's own check: a run with a breach fails (``formation simulate`` exits 1) even when
  it reached the formation.

Between two applied steps every vehicle flies a straight segment at constant velocity
(eq. (28) with the input held, eq. (29)), so :func:`sample_positions` interpolates linearly and
:func:`obstacle_clearances` is exact.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, replace
from functools import cached_property
from typing import Any

import numpy as np

from .assignment import OPTIMAL, Assignment, assign_targets
from .errors import UserError
from .optim import ALGORITHMS, get_optimizer
from .rhc import RHCResult, VehicleModel, formation_errors, run_rhc
from .rhc.controller import TABLE9_PARAMS
from .safety import Breach, SafetyVerdict, check_trajectory, find_breaches
from .scenario import Scenario

SAMPLES_PER_STEP = 20
"""Points per applied step at which the figures sample the (linear) motion."""


def apply_overrides(
    scenario: Scenario,
    *,
    seed: int | None = None,
    assignment: str | None = None,
    optimizer: str | None = None,
    max_horizons: int | None = None,
) -> tuple[Scenario, dict[str, Any]]:
    """The scenario with the given values replaced, and ``{name: value}`` of what was replaced.

    ``seed`` is the seed of the run (assignment heuristic and RHC optimizer); positions that a
    ``random_sphere`` generator drew when the file was loaded stay as they are, so the case is
    the same for every seed. A new ``optimizer`` gets Table 9's settings for it (``F = 0.2``
    for AHPSODE and IDE), else its own defaults: the file's ``optimizer_params`` belong to the
    file's optimizer. ``None`` keeps the scenario's value.
    """
    changes: dict[str, Any] = {}
    controller = scenario.controller
    top: dict[str, Any] = {}
    if seed is not None:
        if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
            raise UserError(f"--seed must be a non-negative integer, got {seed!r}")
        top["seed"] = changes["seed"] = int(seed)
    if assignment is not None:
        method = str(assignment).lower()
        if method != OPTIMAL and method not in ALGORITHMS:
            raise UserError(
                f"unknown assignment method {assignment!r}; choose from {', '.join([OPTIMAL, *ALGORITHMS])}"
            )
        top["assignment"] = changes["assignment"] = method
    if optimizer is not None:
        name = str(optimizer).lower()
        if name not in ALGORITHMS:
            raise UserError(f"unknown optimizer {optimizer!r}; choose from {', '.join(ALGORITHMS)}")
        params = dict(controller.optimizer_params) if name == controller.optimizer else dict(TABLE9_PARAMS.get(name, {}))
        try:
            get_optimizer(name, pop_size=int(controller.pop_size), **params)
        except (TypeError, ValueError) as exc:
            raise UserError(f"optimizer {name} rejects the settings {params}: {exc}") from None
        controller = replace(controller, optimizer=name, optimizer_params=params)
        changes["optimizer"] = name
    if max_horizons is not None:
        if isinstance(max_horizons, bool) or not isinstance(max_horizons, (int, np.integer)) or max_horizons < 1:
            raise UserError(f"--max-horizons must be an integer >= 1, got {max_horizons!r}")
        controller = replace(controller, max_horizons=int(max_horizons))
        changes["max_horizons"] = int(max_horizons)
    if controller is not scenario.controller:
        top["controller"] = controller
    return (replace(scenario, **top) if top else scenario), changes


# ----------------------------------------------------------------------------- result
@dataclass(frozen=True)
class InputComponent:
    """One component of a vehicle's control input (a column of ``inputs.csv``, a subplot)."""

    name: str
    """``roll``, ``pitch``, ``yaw``, ``v_B`` (attitude model, eq. (29)) or ``vx``, ``vy``, ``vz``."""
    unit: str
    """SI unit: ``rad`` or ``m/s``."""
    bounds: tuple[float, float]
    """Box of the optimizer for this component (SI)."""

    @property
    def is_angle(self) -> bool:
        return self.unit == "rad"

    @property
    def column(self) -> str:
        """CSV column name with its unit, e.g. ``roll_rad``, ``v_B_mps``."""
        return f"{self.name}_{'rad' if self.is_angle else 'mps'}"


_COMPONENTS = {
    "attitude": (("roll", "rad"), ("pitch", "rad"), ("yaw", "rad"), ("v_B", "m/s")),
    "velocity": (("vx", "m/s"), ("vy", "m/s"), ("vz", "m/s")),
}


def input_components(model: VehicleModel) -> tuple[InputComponent, ...]:
    """The named components of ``model``'s input, with the optimizer's bounds."""
    names = _COMPONENTS.get(model.name, tuple((f"u{k + 1}", "") for k in range(model.input_dim)))
    box = np.asarray(model.bounds(), dtype=float)
    return tuple(InputComponent(n, u, (float(lo), float(hi))) for (n, u), (lo, hi) in zip(names, box))


@dataclass
class SimulationResult:
    """A simulated reconfiguration: the (overridden) scenario, its assignment and the RHC run."""

    scenario: Scenario
    assignment: Assignment
    targets: np.ndarray
    """``(N, 3)``: ``targets[i]`` = the slot assigned to vehicle ``i``."""
    rhc: RHCResult
    model: VehicleModel
    initial_error_max: float
    """max_i |x_i − target_i| at the start (m), horizon 0 of the convergence figure."""
    initial_error_rms: float
    """RMS of |x_i − target_i| at the start (m)."""
    wall_time: float
    """Seconds of the whole run (assignment + RHC), ``time.perf_counter``."""
    overrides: dict[str, Any] = field(default_factory=dict)
    """What the command line replaced in the scenario."""

    @property
    def n_vehicles(self) -> int:
        return self.scenario.n_vehicles

    @property
    def leader(self) -> int:
        return self.scenario.leader

    @property
    def converged(self) -> bool:
        return self.rhc.converged

    @property
    def step_duration(self) -> float:
        """Seconds per applied step (the horizon length T)."""
        return float(self.scenario.controller.horizon)

    @property
    def step_times(self) -> np.ndarray:
        """``(H + 1,)`` simulated time of every trajectory row (s)."""
        return np.arange(self.rhc.trajectory.shape[0]) * self.step_duration

    @property
    def final_error_rms(self) -> float:
        return self.rhc.final_error_rms if self.rhc.horizons else self.initial_error_rms

    @property
    def final_error_max(self) -> float:
        return self.rhc.horizons[-1].error_max if self.rhc.horizons else self.initial_error_max

    @property
    def distance_ratio(self) -> float:
        """Distance flown / straight-line lower bound (1 = straight lines; nan if no motion needed)."""
        lower = self.rhc.straight_line_distance
        return self.rhc.distance_flown / lower if lower > 0 else math.nan

    @property
    def input_components(self) -> tuple[InputComponent, ...]:
        return input_components(self.model)

    @property
    def applied_inputs(self) -> np.ndarray:
        """``(H, N, d)`` inputs as the vehicles flew them: the optimizer's decision for the
        attitude model; for the velocity model the velocity itself, i.e. the decision scaled
        down to ``|v| <= v_max`` (:class:`gcs.rhc.VelocityModel`; the box corners are not flown)."""
        U = self.rhc.inputs
        return self.model.velocity(U) if self.model.name == "velocity" else U

    def obstacle_clearances(self) -> np.ndarray:
        """Per obstacle, the least distance from any vehicle's path to its centre (m), exact."""
        return obstacle_clearances(self.rhc.trajectory, self.scenario.obstacles)

    @cached_property
    def safety(self) -> SafetyVerdict:
        """The flown path against D_safe and the keep-outs, recomputed from the trajectory."""
        c = self.scenario.controller
        return check_trajectory(self.rhc.trajectory, c.horizon, c.d_safe, self.scenario.obstacles)

    @cached_property
    def breaches(self) -> list[Breach]:
        """Every breach of D_safe or of a keep-out along the flown path (empty: safe)."""
        c = self.scenario.controller
        return find_breaches(self.rhc.trajectory, c.horizon, c.d_safe, self.scenario.obstacles)

    @property
    def safe(self) -> bool:
        return not self.breaches


# ----------------------------------------------------------------------------- geometry
def sample_positions(trajectory: np.ndarray, per_step: int = SAMPLES_PER_STEP) -> tuple[np.ndarray, np.ndarray]:
    """Positions along the straight steps: ``(fractions (K,), positions (K, N, 3))``.

    ``trajectory`` is ``(H + 1, N, 3)``; ``K = H * per_step + 1`` and ``fractions`` counts steps
    (multiply by T for seconds). Exact: the motion within a step is linear (eq. (28)).
    """
    traj = np.asarray(trajectory, dtype=float)
    h = traj.shape[0] - 1
    if h == 0:
        return np.zeros(1), traj.copy()
    s = np.linspace(0.0, float(h), h * int(per_step) + 1)
    k = np.minimum(np.floor(s).astype(int), h - 1)
    frac = (s - k)[:, None, None]
    return s, traj[k] + frac * (traj[k + 1] - traj[k])


def pairwise_distances(positions: np.ndarray) -> np.ndarray:
    """``(..., N, N)`` Euclidean distances between the vehicles of ``positions`` ``(..., N, 3)``."""
    diff = positions[..., :, None, :] - positions[..., None, :, :]
    return np.sqrt(np.einsum("...k,...k->...", diff, diff))


def segment_point_distances(trajectory: np.ndarray, point: np.ndarray) -> np.ndarray:
    """``(H, N)`` least distance from ``point`` to each vehicle's straight step, exact."""
    a = np.asarray(trajectory[:-1], dtype=float)
    w = np.asarray(trajectory[1:], dtype=float) - a
    c = np.asarray(point, dtype=float) - a
    ww = np.einsum("...k,...k->...", w, w)
    with np.errstate(divide="ignore", invalid="ignore"):
        s = np.where(ww > 0, np.einsum("...k,...k->...", c, w) / ww, 0.0)
    s = np.clip(s, 0.0, 1.0)
    return np.linalg.norm(c - s[..., None] * w, axis=-1)


def obstacle_clearances(trajectory: np.ndarray, obstacles: Any) -> np.ndarray:
    """Per obstacle, the least distance from any vehicle's path to its centre (m)."""
    traj = np.asarray(trajectory, dtype=float)
    out = []
    for ob in obstacles:
        if traj.shape[0] < 2:
            out.append(float(np.linalg.norm(traj[0] - np.asarray(ob.center), axis=1).min()))
        else:
            out.append(float(segment_point_distances(traj, np.asarray(ob.center)).min()))
    return np.array(out, dtype=float)


# ----------------------------------------------------------------------------- run
def assign_scenario_targets(scenario: Scenario) -> tuple[Assignment, np.ndarray]:
    """Eqs. (21)-(23) for a scenario: its assignment method, the leader pinned to ``leader_slot``
    when the scenario fixes it; returns the assignment and the targets (row i: vehicle i)."""
    fixed = {scenario.leader: scenario.leader_slot} if scenario.leader_slot is not None else None
    assignment = assign_targets(scenario.starts, scenario.slots, scenario.assignment, fixed=fixed, seed=scenario.seed)
    return assignment, np.asarray(scenario.slots)[assignment.slots]


def run_simulation(scenario: Scenario, overrides: dict[str, Any] | None = None) -> SimulationResult:
    """Assign the targets (eqs. (21)-(23)) and fly the RHC (eqs. (28)-(31)) with a perfect model.

    The leader is pinned to ``leader_slot`` when the scenario fixes it. The scenario's seed
    drives the assignment heuristic and the controller: the same scenario gives the same run.
    """
    t0 = time.perf_counter()
    assignment, targets = assign_scenario_targets(scenario)
    rhc = run_rhc(scenario.starts, targets, scenario.leader, scenario.controller,
                  seed=scenario.seed, obstacles=scenario.obstacles)
    emax, erms, _ = formation_errors(np.asarray(scenario.starts, dtype=float), targets, scenario.leader)
    return SimulationResult(
        scenario=scenario,
        assignment=assignment,
        targets=targets,
        rhc=rhc,
        model=scenario.controller.make_model(),
        initial_error_max=emax,
        initial_error_rms=erms,
        wall_time=time.perf_counter() - t0,
        overrides=dict(overrides or {}),
    )


def breach_lines(result: SimulationResult) -> list[str]:
    """One ``SAFETY BREACH ...`` line per breach of the flown path (the command's exit code 1)."""
    return [f"SAFETY BREACH: {b.describe()}" for b in result.breaches]


def not_reached_message(result: SimulationResult) -> str:
    """The one line that says the formation was not reached (the command's exit code 1)."""
    h = len(result.rhc.horizons)
    return (
        f"formation not reached within {h} horizon{'s' if h != 1 else ''}: RMS error "
        f"{result.final_error_rms:.4g} m > tolerance {result.scenario.controller.error_tolerance:g} m"
    )
