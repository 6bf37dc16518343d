"""Scenario files: the data model of a formation-reconfiguration case, its TOML loader and validator.

A scenario gives the vehicles' initial positions (``starts``), the target formation's slots
(``targets`` in the file, :attr:`Scenario.slots` here), the leader of the leader-follower
structure (eq. (16)), the target-assignment method (eqs. (21)-(23)), static obstacles and the
receding-horizon controller's settings (eqs. (28)-(31) with the penalties of eqs. (17)-(20)).
The file format, its defaults and units are documented in ``scenarios/README.md``.

Inside the model everything is SI and radians, in the paper's frame (x, y, z in metres, z up);
the FILE gives angles in degrees and numbers vehicles and slots from 1, the model from 0.
Every mistake in a file raises :class:`ScenarioError`, one line ``<file>: <field>: <what>``.
"""

from __future__ import annotations

import inspect
import math
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

import numpy as np

from . import formations
from .errors import UserError
from .rhc import InputBounds, Obstacle, RHCConfig
from .rhc.controller import TABLE9_PARAMS
from mavlink_bridge.frames import SITL_HOME, Site

from .rhc.model import MODEL_NAMES  # attitude: the paper's u = [roll, pitch, yaw, v_B]; velocity

OPTIMAL_ASSIGNMENT = "optimal"
"""Assignment by the exact solver (``scipy.optimize.linear_sum_assignment``) instead of a heuristic."""

TABLE11_INPUT_BOUNDS_DEG = {"roll": (-45.0, 45.0), "pitch": (-45.0, 45.0), "yaw": (-90.0, 90.0)}
TABLE11_SPEED = (-15.0, 15.0)

LOST_SLOT_RULES = ("nearest", "assigned")
"""Rules for the slot a lost vehicle's formation drops (:attr:`Scenario.lost_slot`)."""

COINCIDENT = 1e-6
"""Two starts or two slots closer than this (m) are the same point: always an error."""


class ScenarioError(UserError):
    """A scenario file (or dict) is wrong; ``str()`` is one line naming the file and the field."""

    def __init__(self, file: str, field: str | None, message: str) -> None:
        self.file, self.field = file, field
        text = f"{file}: {field}: {message}" if field else f"{file}: {message}"
        super().__init__(" ".join(text.split()))


# ------------------------------------------------------------------------- data model
@dataclass(frozen=True, eq=False)
class Scenario:
    """One reconfiguration case. Vehicle ``i`` (0-based) starts at ``starts[i]``; slot ``j`` is ``slots[j]``."""

    name: str
    description: str
    source: Path | None
    starts: np.ndarray
    slots: np.ndarray
    leader: int
    leader_slot: int | None
    assignment: str
    obstacles: tuple[Obstacle, ...]
    controller: RHCConfig
    seed: int
    lost_slot: str = "nearest"
    """How the formation shrinks when a vehicle is lost in flight (the file's ``lost_slot``):
    ``nearest`` drops the slot nearest the lost vehicle's last position, ``assigned`` the slot it
    was flying to; the leader's slot is never dropped. A vehicle that joins later brings the
    most recently dropped slot back."""
    site: Site = Site()
    """Where the scenario's frame sits in the world (the file's ``[site]`` table): a geodetic
    origin and the height of z = 0 above the ground (``mavlink_bridge.frames``)."""

    @property
    def n_vehicles(self) -> int:
        return int(self.starts.shape[0])


SHIPPED_SCENARIOS = Path(__file__).resolve().parents[1] / "scenarios"
"""The scenarios that ship with the project (the repo's ``scenarios/`` folder)."""


# ------------------------------------------------------------------------- public API
def load_scenario(path: str | Path) -> Scenario:
    """Read, validate and convert a scenario TOML file, or a shipped one by name (see
    ``scenarios/README.md`` and :func:`scenario_path`)."""
    p = scenario_path(path)
    label = str(path)
    try:
        with p.open("rb") as fh:
            data = tomllib.load(fh)
    except FileNotFoundError:
        raise ScenarioError(label, None, "file not found") from None
    except IsADirectoryError:
        raise ScenarioError(label, None, "is a directory, not a scenario file") from None
    except PermissionError:
        raise ScenarioError(label, None, "permission denied") from None
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(label, None, f"TOML syntax error: {exc}") from None
    except UnicodeDecodeError as exc:
        raise ScenarioError(label, None, f"not UTF-8 text: {exc}") from None
    return _Builder(label).scenario(data, source=p, default_name=p.stem)


def scenario_from_dict(data: dict, source: str = "<dict>") -> Scenario:
    """Validate and convert an already-parsed scenario (same keys and units as the file)."""
    if not isinstance(data, dict):
        raise ScenarioError(source, None, f"a scenario must be a table, got {type(data).__name__}")
    path = None if source == "<dict>" else Path(source)
    return _Builder(source).scenario(data, source=path, default_name=path.stem if path else "scenario")


def list_scenarios(folder: str | Path | None = None) -> list[Path]:
    """The ``*.toml`` files of ``folder`` (default: the shipped ``scenarios/`` at the repo root), sorted."""
    base = Path(folder) if folder is not None else SHIPPED_SCENARIOS
    return sorted(base.glob("*.toml"))


def scenario_path(spec: str | Path) -> Path:
    """A scenario argument → a file path: an existing file, or anything that looks like a path
    (ends in ``.toml`` or contains a directory separator; a missing file then fails in the
    loader with ``file not found``), else the name of a shipped scenario."""
    text = str(spec)
    if not text.strip():
        raise ScenarioError("<empty>", None, "the scenario argument is empty; give a .toml file or a shipped scenario's name")
    path = Path(text)
    if path.is_file() or text.lower().endswith(".toml") or "/" in text or "\\" in text:
        return path
    shipped = {p.stem: p for p in list_scenarios()}
    if text in shipped:
        return shipped[text]
    names = ", ".join(shipped) or "(none found)"
    raise ScenarioError(text, None, f"not a file and not a shipped scenario; shipped: {names}")


# ------------------------------------------------------------------------- loader
_MISSING = object()


def _join(path: str, key: str) -> str:
    return f"{path}.{key}" if path else key


def _fmt(x: float) -> str:
    return f"{x:g}"


def _fmt_point(p: np.ndarray) -> str:
    return "(" + ", ".join(f"{v:g}" for v in p) + ")"


def _type_name(v: Any) -> str:
    return {str: "a string", bool: "a boolean", int: "an integer", float: "a number",
            list: "an array", dict: "a table"}.get(type(v), type(v).__name__)


class _Builder:
    """Turns parsed TOML into a :class:`Scenario`, raising one-line errors labelled with the file."""

    def __init__(self, label: str) -> None:
        self.label = label

    def fail(self, field: str | None, message: str) -> ScenarioError:
        return ScenarioError(self.label, field, message)

    # ----------------------------------------------------------------- primitives
    def keys(self, table: Any, path: str, allowed: tuple[str, ...], required: tuple[str, ...] = ()) -> dict:
        if not isinstance(table, dict):
            raise self.fail(path, f"must be a table, got {_type_name(table)}")
        unknown = [k for k in table if k not in allowed]
        if unknown:
            where = path or "top level"
            raise self.fail(
                _join(path, unknown[0]),
                f"unknown key in {where}; allowed keys: {', '.join(allowed)}",
            )
        for k in required:
            if k not in table:
                raise self.fail(_join(path, k), "missing (required)")
        return table

    def number(self, value: Any, field: str, *, positive: bool = False, nonneg: bool = False,
               allow_inf: bool = False) -> float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise self.fail(field, f"must be a number, got {_type_name(value)} {value!r}")
        x = float(value)
        if math.isnan(x) or (math.isinf(x) and not allow_inf):
            raise self.fail(field, f"must be a finite number, got {value!r}")
        if positive and not x > 0:
            raise self.fail(field, f"must be positive, got {_fmt(x)}")
        if nonneg and x < 0:
            raise self.fail(field, f"must not be negative, got {_fmt(x)}")
        return x

    def integer(self, value: Any, field: str, *, minimum: int | None = None) -> int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise self.fail(field, f"must be an integer, got {_type_name(value)} {value!r}")
        if minimum is not None and value < minimum:
            raise self.fail(field, f"must be at least {minimum}, got {value}")
        return int(value)

    def string(self, value: Any, field: str) -> str:
        if not isinstance(value, str):
            raise self.fail(field, f"must be a string, got {_type_name(value)} {value!r}")
        return value

    def boolean(self, value: Any, field: str) -> bool:
        if not isinstance(value, bool):
            raise self.fail(field, f"must be true or false, got {_type_name(value)} {value!r}")
        return value

    def point(self, value: Any, field: str) -> np.ndarray:
        if not isinstance(value, list) or len(value) != 3:
            got = f"{len(value)} values" if isinstance(value, list) else _type_name(value)
            raise self.fail(field, f"must be a point [x, y, z] of 3 numbers, got {got}")
        return np.array([self.number(v, f"{field}[{k + 1}]") for k, v in enumerate(value)])

    def interval(self, value: Any, field: str, *, allow_inf: bool = False) -> tuple[float, float]:
        if not isinstance(value, list) or len(value) != 2:
            got = f"{len(value)} values" if isinstance(value, list) else _type_name(value)
            raise self.fail(field, f"must be [min, max] (2 numbers), got {got}")
        lo, hi = (self.number(v, f"{field}[{k + 1}]", allow_inf=allow_inf) for k, v in enumerate(value))
        if not lo < hi:
            raise self.fail(field, f"min must be less than max, got [{_fmt(lo)}, {_fmt(hi)}]")
        return lo, hi

    def choice(self, value: Any, field: str, options: tuple[str, ...] | list[str]) -> str:
        s = self.string(value, field).lower()
        if s not in options:
            raise self.fail(field, f"unknown value {value!r}; choose from {', '.join(options)}")
        return s

    # ----------------------------------------------------------------- positions
    def positions(self, value: Any, path: str, seed: int) -> np.ndarray:
        """An explicit point list, one generator table, or an array of generator tables (concatenated)."""
        if isinstance(value, dict):
            return self.generator(value, path, seed)
        if isinstance(value, list):
            if not value:
                raise self.fail(path, "is empty; give at least one point")
            if all(isinstance(v, dict) for v in value):
                return np.vstack([self.generator(v, f"{path}[{k + 1}]", seed) for k, v in enumerate(value)])
            if any(isinstance(v, dict) for v in value):
                raise self.fail(path, "mixes points and generator tables; use one {kind = \"explicit\"} table for the points")
            return self.point_list(value, path)
        raise self.fail(path, f"must be a list of points or a generator table, got {_type_name(value)}")

    def point_list(self, value: Any, field: str) -> np.ndarray:
        if not isinstance(value, list) or not value:
            raise self.fail(field, "must be a non-empty list of points [x, y, z]")
        return np.vstack([self.point(v, f"{field}[{k + 1}]") for k, v in enumerate(value)])

    def generator(self, table: dict, path: str, seed: int) -> np.ndarray:
        if "kind" not in table:
            raise self.fail(_join(path, "kind"), f"missing (required); choose from {', '.join(_KINDS)}")
        kind = self.choice(table["kind"], _join(path, "kind"), tuple(_KINDS))
        allowed, required, build = _KINDS[kind]
        self.keys(table, path, ("kind",) + allowed, required)
        try:
            return build(self, table, path, seed)
        except ValueError as exc:
            if isinstance(exc, ScenarioError):
                raise
            raise self.fail(path, f"{kind}: {exc}") from None

    def count(self, table: dict, path: str, key: str = "count") -> int:
        return self.integer(table[key], _join(path, key), minimum=1)

    # ----------------------------------------------------------------- sections
    def scenario(self, data: dict, source: Path | None, default_name: str) -> Scenario:
        self.keys(data, "", _TOP_KEYS, ("leader", "starts", "targets", "controller"))
        name = self.string(data.get("name", default_name), "name")
        description = self.string(data.get("description", ""), "description")
        seed = self.integer(data.get("seed", 0), "seed", minimum=0)

        starts = self.positions(data["starts"], "starts", seed)
        slots = self.positions(data["targets"], "targets", seed)
        n = starts.shape[0]
        if slots.shape[0] != n:
            raise self.fail("targets", f"has {slots.shape[0]} slots but starts has {n} vehicles; give one slot per vehicle")

        leader = self.integer(data["leader"], "leader")
        if not 1 <= leader <= n:
            raise self.fail("leader", f"vehicle {leader} does not exist; vehicle ids are 1..{n}")
        leader_slot = self.leader_slot(data.get("leader_slot", "free"), n)

        controller = self.controller(data["controller"])
        assignment = self.choice(
            data.get("assignment", OPTIMAL_ASSIGNMENT), "assignment", (OPTIMAL_ASSIGNMENT, *_optimizer_names())
        )
        obstacles = self.obstacles(data.get("obstacles", []), controller)
        self.check_geometry(starts, slots, controller, obstacles)
        site = self.site(data.get("site", {}))
        lost_slot = self.choice(data.get("lost_slot", "nearest"), "lost_slot", LOST_SLOT_RULES)
        for a in (starts, slots):
            a.flags.writeable = False
        return Scenario(
            name=name, description=description, source=source, starts=starts, slots=slots,
            leader=leader - 1, leader_slot=leader_slot, assignment=assignment,
            obstacles=obstacles, controller=controller, seed=seed, site=site,
            lost_slot=lost_slot,
        )

    def site(self, table: Any) -> Site:
        path = "site"
        self.keys(table, path, ("origin", "z0_height"))
        origin = table.get("origin", list(SITL_HOME))
        if not isinstance(origin, list) or len(origin) != 3:
            raise self.fail(_join(path, "origin"), f"must be [latitude, longitude, altitude] (deg, deg, m AMSL), got {origin!r}")
        lat, lon, alt = (self.number(v, _join(path, "origin")) for v in origin)
        if not -90.0 < lat < 90.0:
            raise self.fail(_join(path, "origin"), f"latitude must be in (-90, 90) degrees, got {_fmt(lat)}")
        if not -180.0 <= lon <= 180.0:
            raise self.fail(_join(path, "origin"), f"longitude must be in [-180, 180] degrees, got {_fmt(lon)}")
        z0 = self.number(table.get("z0_height", 10.0), _join(path, "z0_height"))
        return Site(latitude=lat, longitude=lon, altitude=alt, z0_height=z0)

    def leader_slot(self, value: Any, n: int) -> int | None:
        if isinstance(value, str):
            if value.lower() == "free":
                return None
            raise self.fail("leader_slot", f"must be a slot id 1..{n} or \"free\", got {value!r}")
        slot = self.integer(value, "leader_slot")
        if not 1 <= slot <= n:
            raise self.fail("leader_slot", f"slot {slot} does not exist; slot ids are 1..{n}")
        return slot - 1

    def controller(self, table: Any) -> RHCConfig:
        path = "controller"
        self.keys(table, path, _CONTROLLER_KEYS, ("error_tolerance", "max_horizons"))
        f = lambda key: _join(path, key)  # noqa: E731
        model = self.choice(table.get("model", "attitude"), f("model"), MODEL_NAMES)
        horizon = self.number(table.get("horizon", 1.0), f("horizon"), positive=True)
        p = self.integer(table.get("p", 1), f("p"), minimum=1)
        m = self.integer(table.get("m", 1), f("m"), minimum=1)
        if p < m:
            raise self.fail(f("m"), f"control horizon m = {m} exceeds prediction horizon p = {p}; need 1 <= m <= p")
        Q = self.point(table.get("Q", [1.0, 1.0, 1.0]), f("Q"))
        if np.any(Q <= 0):
            raise self.fail(f("Q"), f"weights must be positive (Q positive definite, eq. (16)), got {_fmt_point(Q)}")
        collisions = self.boolean(table.get("collisions", True), f("collisions"))
        if collisions:
            for key in ("d_safe", "d_com", "penalty_weight"):
                if key not in table:
                    raise self.fail(f(key), "missing (required when collisions = true)")
        d_safe = self.number(table.get("d_safe", 0.0), f("d_safe"), nonneg=not collisions, positive=collisions)
        d_com = self.number(table.get("d_com", math.inf), f("d_com"), positive=True, allow_inf=True)
        if not d_com > d_safe:
            raise self.fail(f("d_com"), f"must exceed controller.d_safe = {_fmt(d_safe)}, got {_fmt(d_com)}")
        penalty = self.number(table.get("penalty_weight", 0.0), f("penalty_weight"),
                              positive=collisions, nonneg=True)
        input_bounds = self.input_bounds(table.get("input_bounds", {}), model)
        state_bounds = self.state_bounds(table["state_bounds"]) if "state_bounds" in table else None
        optimizer = self.choice(table.get("optimizer", "ahpsode"), f("optimizer"), _optimizer_names())
        pop_size = self.integer(table.get("pop_size", 100), f("pop_size"), minimum=4)
        generations = self.integer(table.get("generations", 100), f("generations"), minimum=1)
        params = self.optimizer_params(table.get("optimizer_params", {}), optimizer, pop_size)
        tol = self.number(table["error_tolerance"], f("error_tolerance"), positive=True)
        max_h = self.integer(table["max_horizons"], f("max_horizons"), minimum=1)
        warm_start = self.boolean(table.get("warm_start", True), f("warm_start"))
        return RHCConfig(
            model=model, horizon=horizon, p=p, m=m, Q=Q, penalty_weight=penalty, d_safe=d_safe,
            d_com=d_com, input_bounds=input_bounds, state_bounds=state_bounds, optimizer=optimizer,
            optimizer_params=params, pop_size=pop_size, generations=generations,
            error_tolerance=tol, max_horizons=max_h, collisions=collisions, warm_start=warm_start,
        )

    def input_bounds(self, table: Any, model: str) -> InputBounds:
        path = "controller.input_bounds"
        self.keys(table, path, ("roll", "pitch", "yaw", "speed"))
        limits = {"roll": 90.0, "pitch": 90.0, "yaw": 180.0}
        angles = {}
        for key, default in TABLE11_INPUT_BOUNDS_DEG.items():
            lo, hi = self.interval(table.get(key, list(default)), _join(path, key))
            tilt = key != "yaw"  # a tilt of +-90 degrees or more cannot hold a multirotor up
            if (lo <= -limits[key] or hi >= limits[key]) if tilt else (lo < -limits[key] or hi > limits[key]):
                span = f"(-{limits[key]:g}, {limits[key]:g})" if tilt else f"[-{limits[key]:g}, {limits[key]:g}]"
                raise self.fail(_join(path, key), f"must lie within {span} degrees, got [{lo:g}, {hi:g}]")
            angles[key] = (math.radians(lo), math.radians(hi))
        speed = self.interval(table.get("speed", list(TABLE11_SPEED)), _join(path, "speed"))
        if model == "velocity" and not speed[1] > 0:
            raise self.fail(_join(path, "speed"), f"max must be positive for the velocity model (|v| <= max), got {speed[1]:g}")
        return InputBounds(roll=angles["roll"], pitch=angles["pitch"], yaw=angles["yaw"], speed=speed)

    def state_bounds(self, table: Any) -> np.ndarray:
        path = "controller.state_bounds"
        self.keys(table, path, ("x", "y", "z"), ("x", "y", "z"))
        box = np.array([self.interval(table[k], _join(path, k), allow_inf=True) for k in ("x", "y", "z")])
        box.flags.writeable = False
        return box

    def optimizer_params(self, table: Any, optimizer: str, pop_size: int) -> dict:
        path = "controller.optimizer_params"
        if not isinstance(table, dict):
            raise self.fail(path, f"must be a table, got {_type_name(table)}")
        cls = _optimizer_class(optimizer)
        sig = inspect.signature(cls.__init__)
        takes_any = any(p.kind is inspect.Parameter.VAR_KEYWORD for p in sig.parameters.values())
        accepted = tuple(k for k in sig.parameters if k not in ("self", "pop_size")
                         and sig.parameters[k].kind is not inspect.Parameter.VAR_KEYWORD)
        for key, value in table.items():
            if key == "pop_size":
                raise self.fail(_join(path, key), "set the population size with controller.pop_size")
            if not takes_any and key not in accepted:
                raise self.fail(_join(path, key), f"{optimizer} has no parameter {key!r}; its parameters: {', '.join(accepted)}")
            if isinstance(value, (dict, list)):
                raise self.fail(_join(path, key), f"must be a number, string or boolean, got {_type_name(value)}")
        defaults = {k: v for k, v in TABLE9_PARAMS.get(optimizer, {}).items() if takes_any or k in accepted}
        params = {**defaults, **table}
        try:
            cls(pop_size=pop_size, **params)
        except (TypeError, ValueError) as exc:
            raise self.fail(path, f"{optimizer} rejects these settings (pop_size = {pop_size}, {params}): {exc}") from None
        return params

    def obstacles(self, value: Any, controller: RHCConfig) -> tuple[Obstacle, ...]:
        if not isinstance(value, list) or not all(isinstance(v, dict) for v in value):
            raise self.fail("obstacles", "must be an array of tables ([[obstacles]] with center and radius)")
        if value and not controller.collisions:
            raise self.fail("obstacles", "given but controller.collisions = false switches every avoidance penalty off; remove them or set collisions = true")
        out = []
        for k, table in enumerate(value):
            path = f"obstacles[{k + 1}]"
            self.keys(table, path, ("center", "radius"), ("center", "radius"))
            center = self.point(table["center"], _join(path, "center"))
            out.append(Obstacle(center=tuple(center), radius=self.number(table["radius"], _join(path, "radius"), positive=True)))
        return tuple(out)

    # ----------------------------------------------------------------- cross-field checks
    def check_geometry(self, starts: np.ndarray, slots: np.ndarray, c: RHCConfig,
                       obstacles: tuple[Obstacle, ...]) -> None:
        for field, pts, what in (("starts", starts, "vehicles"), ("targets", slots, "slots")):
            d, i, j = formations.min_pair_distance(pts)
            if d < COINCIDENT:
                raise self.fail(field, f"{what} {i + 1} and {j + 1} coincide at {_fmt_point(pts[i])}")
            if c.collisions and d < c.d_safe:
                raise self.fail(field, f"{what} {i + 1} and {j + 1} are {d:.3g} m apart, closer than controller.d_safe = {_fmt(c.d_safe)} m (eq. (18))")
            if c.collisions:
                d, i, j = formations.max_pair_distance(pts)
                if d > c.d_com:
                    raise self.fail(field, f"{what} {i + 1} and {j + 1} are {d:.3g} m apart, farther than controller.d_com = {_fmt(c.d_com)} m (eq. (19))")
            if c.state_bounds is not None:
                box = np.asarray(c.state_bounds)
                out = (pts < box[:, 0]) | (pts > box[:, 1])
                if out.any():
                    i, axis = (int(v) for v in np.argwhere(out)[0])
                    lo, hi = box[axis]
                    raise self.fail(field, f"{what[:-1]} {i + 1} at {_fmt_point(pts[i])} is outside controller.state_bounds.{'xyz'[axis]} = [{lo:g}, {hi:g}]")
            for k, ob in enumerate(obstacles):
                keep_out = ob.radius + c.d_safe / 2  # what the controller's cost keeps clear
                inside = np.linalg.norm(pts - np.asarray(ob.center), axis=1) < keep_out
                if inside.any():
                    i = int(np.argmax(inside))
                    raise self.fail(field, f"{what[:-1]} {i + 1} at {_fmt_point(pts[i])} is within {_fmt(keep_out)} m of obstacles[{k + 1}] (radius + d_safe/2)")


# ------------------------------------------------------------------------- generator kinds
def _explicit(b: _Builder, t: dict, path: str, seed: int) -> np.ndarray:
    return b.point_list(t["points"], _join(path, "points"))


def _line(b: _Builder, t: dict, path: str, seed: int) -> np.ndarray:
    return formations.line(b.point(t["start"], _join(path, "start")), b.point(t["end"], _join(path, "end")), b.count(t, path))


def _circle(b: _Builder, t: dict, path: str, seed: int) -> np.ndarray:
    return formations.circle(
        b.point(t["center"], _join(path, "center")),
        b.number(t["radius"], _join(path, "radius"), positive=True),
        b.count(t, path),
        math.radians(b.number(t.get("start_angle", 0.0), _join(path, "start_angle"))),
    )


def _v(b: _Builder, t: dict, path: str, seed: int) -> np.ndarray:
    angle = b.number(t["angle"], _join(path, "angle"))
    if not 0 < angle < 180:
        raise b.fail(_join(path, "angle"), f"half angle must be in (0, 180) degrees, got {angle:g}")
    return formations.v_shape(
        b.point(t["apex"], _join(path, "apex")),
        b.number(t["spacing"], _join(path, "spacing"), positive=True),
        math.radians(angle),
        b.count(t, path),
        math.radians(b.number(t.get("heading", 0.0), _join(path, "heading"))),
    )


def _grid(b: _Builder, t: dict, path: str, seed: int) -> np.ndarray:
    return formations.grid(
        b.point(t["origin"], _join(path, "origin")),
        b.number(t["spacing"], _join(path, "spacing"), positive=True),
        b.count(t, path, "rows"),
        b.count(t, path, "cols"),
    )


def _random_sphere(b: _Builder, t: dict, path: str, seed: int) -> np.ndarray:
    own_seed = b.integer(t.get("seed", seed), _join(path, "seed"), minimum=0)
    return formations.random_in_sphere(
        b.point(t["center"], _join(path, "center")),
        b.number(t["radius"], _join(path, "radius"), positive=True),
        b.count(t, path),
        np.random.default_rng(own_seed),
        min_separation=b.number(t.get("min_separation", 0.0), _join(path, "min_separation"), nonneg=True),
    )


_Build = Callable[[_Builder, dict, str, int], np.ndarray]
_KINDS: dict[str, tuple[tuple[str, ...], tuple[str, ...], _Build]] = {
    # kind: (allowed keys besides "kind", required keys, builder)
    "explicit": (("points",), ("points",), _explicit),
    "line": (("start", "end", "count"), ("start", "end", "count"), _line),
    "circle": (("center", "radius", "count", "start_angle"), ("center", "radius", "count"), _circle),
    "v": (("apex", "spacing", "angle", "count", "heading"), ("apex", "spacing", "angle", "count"), _v),
    "grid": (("origin", "spacing", "rows", "cols"), ("origin", "spacing", "rows", "cols"), _grid),
    "random_sphere": (("center", "radius", "count", "seed", "min_separation"), ("center", "radius", "count"), _random_sphere),
}

_TOP_KEYS = ("name", "description", "seed", "leader", "leader_slot", "assignment", "site", "lost_slot",
             "starts", "targets", "obstacles", "controller")
_CONTROLLER_KEYS = ("model", "horizon", "p", "m", "Q", "penalty_weight", "d_safe", "d_com",
                    "collisions", "input_bounds", "state_bounds", "optimizer", "optimizer_params",
                    "pop_size", "generations", "error_tolerance", "max_horizons", "warm_start")


def _optimizer_names() -> list[str]:
    from .optim import ALGORITHMS

    return list(ALGORITHMS)


def _optimizer_class(name: str) -> type:
    from .optim import ALGORITHMS

    return ALGORITHMS[name]
