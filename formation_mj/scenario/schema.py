"""Scenario files: TOML in, a frozen validated :class:`Scenario` out.

The minimum schema (``name``, ``duration``, ``[path] start/goal``,
``[leader] start``, ``[[followers]]``, ``[[obstacles]]``) is a public
contract; every other key is optional and defaults to the paper's value from
:mod:`formation_mj.scenario.params`. Unknown keys, wrong types, wrong lengths and
out-of-range values raise :class:`ScenarioError`, whose message names the
file, the key path (``followers[2].start``) and the problem, so that the CLI
can print one line and exit with status 2.

The optional ``[expect]`` table (CI expectations) is validated by
:func:`formation_mj.tools.expectations.parse_expect` with the same error type and
key paths (``expect.follower1.max_penetration_m``); see docs/ci-assertions.md.

Checks that need the compiled model (a start pose inside an obstacle, two
robots overlapping at the start, no collision-free path) are done by
:func:`formation_mj.simulation.prepare`, with the same error type.
"""

from __future__ import annotations

import math
import re
import stat
import tomllib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from formation_mj.scenario import library, registry
from formation_mj.scenario.expect import Expectations, parse_expect
from formation_mj.scenario.params import (
    CONTROL_PERIOD_RANGE_S,
    FOLLOWER_WHEEL_SPEED_MAX,
    LEADER_WHEEL_SPEED_MAX,
    MAX_ACCEL_M_S2,
    MAX_DURATION_S,
    MAX_FRICTION,
    MAX_HEADING_STD_RAD,
    MAX_LENGTH_M,
    MAX_NAME_LENGTH,
    MAX_OBSTACLES,
    MAX_PAYLOAD_KG,
    MAX_POSITION_STD_M,
    MAX_RECORD_CELLS,
    MAX_ROBOTS,
    MAX_SCAN_VALUES,
    MAX_SPEED_M_S,
    MAX_SUBSTEPS,
    MAX_WHEEL_SPEED_RAD_S,
    MAX_WHEEL_SPEED_STD_RAD_S,
    NO_FILTER,
    SCAN_REVIEW_PERIOD_S,
    SWITCH_TRIGGERS,
    TIMESTEP_RANGE_S,
    WORLD_EXTENT_M,
    ActuationConfig,
    CommsConfig,
    ControlConfig,
    NoiseConfig,
    PathConfig,
    PhysicsConfig,
    RobotVariation,
    SafetyConfig,
    SensingConfig,
    SwitchingConfig,
)
from formation_mj.scenario.sensing_schema import parse_actuation, parse_comms, parse_sensing
from formation_mj.scenario.validation import (
    Checker,
    Invalid,
    at_least,
    at_most,
    boolean,
    choice,
    in_world,
    integer,
    name,
    nonneg,
    number,
    points_in_world,
    positive,
    short_name,
    string,
    table,
    type_name,
    vector,
)

PLANTS: tuple[str, ...] = ("mujoco", "kinematic")


class ScenarioError(ValueError):
    """An invalid scenario: ``source``, ``key`` path and what is wrong."""

    def __init__(self, source: str, key: str, problem: str) -> None:
        self.source = source
        self.key = key
        self.problem = problem
        where = f"{source}: {key}" if key else source
        super().__init__(f"{where}: {problem}")


@dataclass(frozen=True)
class FollowerSpec:
    """One ``[[followers]]`` entry.

    Attributes
    ----------
    name : robot name (default ``follower<i>``, 1-based).
    start : initial pose (x [m], y [m], phi [rad]).
    p : arc length behind the leader along its driven path [m], eq. (2).
    q : normal offset, + = right of the leader [m], eq. (2).
    wheel_speed_max : its wheel speed limit ω_max^F [rad/s] (written into the
        model's actuator ctrlrange).
    """

    name: str
    start: tuple[float, float, float]
    p: float
    q: float
    wheel_speed_max: float = FOLLOWER_WHEEL_SPEED_MAX


@dataclass(frozen=True)
class ObstacleSpec:
    """One ``[[obstacles]]`` entry: a static cylinder.

    Attributes
    ----------
    name : ``obstacle<k>``, 1-based as in the paper (the name of its MJCF body).
    center : axis position (x, y) [m].
    radius : cylinder radius [m].
    """

    name: str
    center: tuple[float, float]
    radius: float


@dataclass(frozen=True)
class Scenario:
    """A validated scenario. Build with :func:`load_scenario` or :func:`parse_scenario`.

    Attributes
    ----------
    name : scenario name (output folder ``runs/<name>``).
    duration : simulated time [s].
    source : file the scenario came from (for messages).
    description : free text.
    seed : random seed (reserved for noise; recorded in metrics).
    plant : ``"mujoco"`` or ``"kinematic"``.
    leader_start : (x [m], y [m], phi [rad]).
    leader_wheel_speed_max : the leader's wheel speed limit ω_max^L [rad/s].
    followers, obstacles : entries in file order.
    path, control, physics, switching : configuration sections (``control``
        names the controller and holds its validated settings).
    noise : the optional ``[noise]`` table (:class:`formation_mj.scenario.params.NoiseConfig`).
    expect : the optional ``[expect]`` table (:mod:`formation_mj.tools.expectations`),
        None when the scenario has none.
    """

    name: str
    duration: float
    source: str
    description: str
    seed: int
    plant: str
    leader_start: tuple[float, float, float]
    followers: tuple[FollowerSpec, ...]
    obstacles: tuple[ObstacleSpec, ...]
    path: PathConfig
    control: ControlConfig
    physics: PhysicsConfig
    switching: SwitchingConfig
    expect: Expectations | None = None
    noise: NoiseConfig = field(default_factory=NoiseConfig)
    leader_wheel_speed_max: float = LEADER_WHEEL_SPEED_MAX
    safety: SafetyConfig = field(default_factory=SafetyConfig)
    sensing: SensingConfig = field(default_factory=SensingConfig)
    comms: CommsConfig = field(default_factory=CommsConfig)
    actuation: ActuationConfig = field(default_factory=ActuationConfig)

    @property
    def robot_names(self) -> tuple[str, ...]:
        return ("leader", *(f.name for f in self.followers))

    @property
    def wheel_speed_max(self) -> np.ndarray:
        """(robots,) wheel speed limits [rad/s], leader first."""
        return np.array([self.leader_wheel_speed_max,
                         *(f.wheel_speed_max for f in self.followers)], dtype=float)

    @property
    def n_substeps(self) -> int:
        """Physics steps per control period (a whole number, validated)."""
        return round(self.control.control_period / self.physics.timestep)

    @property
    def n_steps(self) -> int:
        """Control steps in the run."""
        return round(self.duration / self.control.control_period)


# --------------------------------------------------------------------------
# Value checkers: each takes (value, key) and returns the cleaned value or
# raises Invalid(problem). They are combined into per-section schemas below.


def _value_or_range(lower: float, upper: float) -> Checker:
    """A number in [lower, upper], or [lo, hi] with lower <= lo <= hi <= upper
    (drawn uniformly)."""

    def check(v: Any, key: str) -> float | tuple[float, float]:
        if isinstance(v, list):
            lo, hi = vector(2)(v, key)
            if lo < lower or hi < lo or hi > upper:
                raise Invalid(key, f"expected [lo, hi] with {lower:g} <= lo <= hi <= "
                              f"{upper:g}, got {v!r}")
            return (lo, hi)
        x = number(v, key)
        if not lower <= x <= upper:
            raise Invalid(key, f"must be in [{lower:g}, {upper:g}], got {v!r}")
        return x

    return check


def _heading_pose(v: Any, key: str) -> tuple[float, ...]:
    """x, y within the world's extent [m]; |φ| <= 1000 rad."""
    out = in_world(WORLD_EXTENT_M, 3)(v, key)
    if abs(out[2]) > 1000.0:
        raise Invalid(f"{key}[2]", f"must be within +-1000 rad, got {out[2]!r}")
    return out


def _offset(v: Any, key: str) -> float:
    x = number(v, key)
    if abs(x) > MAX_LENGTH_M:
        raise Invalid(key, f"must be within +-{MAX_LENGTH_M:g} m, got {v!r}")
    return x


_length = at_most(positive, MAX_LENGTH_M, " m")
_length0 = at_most(nonneg, MAX_LENGTH_M, " m")
_wheel_limit = at_most(positive, MAX_WHEEL_SPEED_RAD_S, " rad/s")
_point = in_world(WORLD_EXTENT_M, 2)
_robot_name = short_name(MAX_NAME_LENGTH)

_TOP = {
    "name": _robot_name, "duration": at_most(positive, MAX_DURATION_S, " s"),
    "description": string, "seed": integer,
    "plant": choice(PLANTS), "path": lambda v, k: v, "leader": lambda v, k: v,
    "followers": lambda v, k: v, "obstacles": lambda v, k: v, "control": lambda v, k: v,
    "physics": lambda v, k: v, "switching": lambda v, k: v, "expect": lambda v, k: v,
    "safety": lambda v, k: v,
    "noise": lambda v, k: v, "sensing": lambda v, k: v, "comms": lambda v, k: v,
    "actuation": lambda v, k: v,
}
_PATH = {
    "start": _point, "goal": _point, "waypoints": points_in_world(WORLD_EXTENT_M),
    "speed": at_most(positive, MAX_SPEED_M_S, " m/s"),
    "accel": at_most(positive, MAX_ACCEL_M_S2, " m/s²"), "clearance": _length0,
    "corner_radius": _length, "goal_tolerance": _length,
}
_LEADER = {"start": _heading_pose, "wheel_speed_max": _wheel_limit}
_FOLLOWER = {"name": _robot_name, "start": _heading_pose, "p": _length0, "q": _offset,
             "wheel_speed_max": _wheel_limit}
_OBSTACLE = {"center": _point, "radius": _length}
_PHYSICS = {"timestep": at_least(at_most(positive, TIMESTEP_RANGE_S[1], " s"),
                                 TIMESTEP_RANGE_S[0], " s")}
_SWITCHING = {
    "enabled": boolean, "convoy_spacing": _length, "ramp_distance": _length,
    "margin": _length0, "lookahead": _length0, "hold_distance": _length0,
    "trigger": choice(SWITCH_TRIGGERS),
}


_NOISE_ROBOT = {"friction": at_most(positive, MAX_FRICTION),
                "payload_mass": at_most(nonneg, MAX_PAYLOAD_KG, " kg")}


def _noise(raw: Any, robot_names: Sequence[str]) -> NoiseConfig:
    """``[noise]`` with optional ``[noise.<robot>]`` sub-tables."""
    if not isinstance(raw, dict):
        raise Invalid("noise", f"expected a table, got {type_name(raw)}")
    schema: dict[str, Checker] = {
        "position_std": at_most(nonneg, MAX_POSITION_STD_M, " m"),
        "heading_std": at_most(nonneg, MAX_HEADING_STD_RAD, " rad"),
        "wheel_speed_std": at_most(nonneg, MAX_WHEEL_SPEED_STD_RAD_S, " rad/s"),
        "friction": _value_or_range(1e-9, MAX_FRICTION),
        "payload_mass": _value_or_range(0.0, MAX_PAYLOAD_KG),
    }
    robots: list[tuple[str, RobotVariation]] = []
    flat = {}
    for k, v in raw.items():
        if isinstance(v, dict):
            if k not in robot_names:
                raise Invalid(f"noise.{k}", "unknown key or robot (robots: "
                           f"{', '.join(robot_names)}; keys: {', '.join(sorted(schema))})")
            robots.append((k, RobotVariation(**table(v, f"noise.{k}", _NOISE_ROBOT))))
        else:
            flat[k] = v
    return NoiseConfig(**table(flat, "noise", schema), robots=tuple(robots))


def _control(raw: Any) -> tuple[ControlConfig, dict[str, float]]:
    """``[control]``: the controller, its clock and every controller's own table.

    ``[control.<name>]`` is validated by the registered controller ``<name>``
    (:mod:`formation_mj.scenario.registry`), the selected one and any other
    whose settings the scenario carries. The keys the default controller
    declares as ``control_aliases`` (``preset``, ``saturation``, ``leader``,
    ``followers``) may stand in ``[control]`` itself, its older spelling; a
    key given both ways is an error. A ``wheel_speed_max`` in the older
    ``[control.leader]`` / ``[control.followers]`` tables is the robots'
    wheel limit (returned apart: ``{"leader": ..., "followers": ...}``).
    """
    if not isinstance(raw, dict):
        raise Invalid("control", f"expected a table, got {type_name(raw)}")
    raw = dict(raw)
    chosen = name(raw.pop("controller", registry.DEFAULT), "control.controller")
    period = at_least(at_most(positive, CONTROL_PERIOD_RANGE_S[1], " s"),
                      CONTROL_PERIOD_RANGE_S[0], " s")(
        raw.pop("control_period", ControlConfig.control_period), "control.control_period")
    default_cls = registry.load(registry.DEFAULT, "control.controller")
    aliases = tuple(getattr(default_cls, "control_aliases", ()))
    legacy = {k: raw.pop(k) for k in aliases if k in raw}
    wheel_limits: dict[str, float] = {}
    for role in ("leader", "followers"):
        sub = legacy.get(role)
        if isinstance(sub, dict) and "wheel_speed_max" in sub:
            sub = dict(sub)
            wheel_limits[role] = positive(sub.pop("wheel_speed_max"),
                                          f"control.{role}.wheel_speed_max")
            legacy[role] = sub
    builtin = registry.names(installed=False)
    for k, v in raw.items():
        if k not in builtin and k not in (known := registry.names()):
            raise Invalid(f"control.{k}", f"unknown key (known keys here: controller, "
                          f"control_period, {', '.join(aliases)}; controller tables: "
                          f"{', '.join(known)})")
        if not isinstance(v, dict):
            raise Invalid(f"control.{k}", f"expected the table of controller {k!r}, got "
                          f"{type_name(v)} {v!r}")
    tables: dict[str, Any] = {}
    for ctrl_name, tab in raw.items():
        key = f"control.{ctrl_name}"
        cls = registry.load(ctrl_name, key) if ctrl_name != registry.DEFAULT else default_cls
        if ctrl_name == registry.DEFAULT and legacy:
            both = sorted(set(legacy) & set(tab))
            if both:
                raise Invalid(f"control.{both[0]}", f"also given as {key}.{both[0]}; "
                              f"set it in one place")
            tables[ctrl_name] = _parse_merged(cls, tab, legacy, key)
        else:
            tables[ctrl_name] = registry.parse_config(cls, tab, key)
    if registry.DEFAULT not in tables and legacy:
        tables[registry.DEFAULT] = registry.parse_config(default_cls, legacy, "control")
    cls = registry.load(chosen, "control.controller")
    config = (tables[chosen] if chosen in tables
              else registry.parse_config(cls, {}, f"control.{chosen}"))
    return ControlConfig(chosen, period, config, tuple(tables.items())), wheel_limits


def _safety(raw: Any) -> SafetyConfig:
    """``[safety]``: ``filter`` and every filter's own ``[safety.<name>]`` table."""
    if not isinstance(raw, dict):
        raise Invalid("safety", f"expected a table, got {type_name(raw)}")
    raw = dict(raw)
    chosen = raw.pop("filter", NO_FILTER)
    chosen = NO_FILTER if chosen == NO_FILTER else name(chosen, "safety.filter")
    builtin = registry.names(registry.SAFETY, installed=False)
    tables: dict[str, Any] = {}
    for k, v in raw.items():
        key = f"safety.{k}"
        if k not in builtin and k not in (known := registry.names(registry.SAFETY)):
            raise Invalid(key, f"unknown key (known keys here: filter; filter tables: "
                          f"{', '.join(known)})")
        if not isinstance(v, dict):
            raise Invalid(key, f"expected the table of safety filter {k!r}, got "
                          f"{type_name(v)} {v!r}")
        cls = registry.load(k, key, registry.SAFETY)
        tables[k] = registry.parse_config(cls, v, key)
    if chosen == NO_FILTER:
        return SafetyConfig(NO_FILTER, None, tuple(tables.items()))
    cls = registry.load(chosen, "safety.filter", registry.SAFETY)
    config = (tables[chosen] if chosen in tables
              else registry.parse_config(cls, {}, f"safety.{chosen}"))
    return SafetyConfig(chosen, config, tuple(tables.items()))


def _parse_merged(cls: type, table_: dict[str, Any], legacy: dict[str, Any], key: str) -> Any:
    """A controller table with some keys given in their older place (``control.<key>``)."""
    try:
        return registry.parse_config(cls, {**table_, **legacy}, key)
    except Invalid as bad:
        head = bad.key[len(key) + 1:].split(".")[0] if bad.key.startswith(key + ".") else ""
        if head in legacy:
            raise Invalid("control." + bad.key[len(key) + 1:], bad.problem) from None
        raise


def _array_of_tables(raw: Any, key: str) -> list[dict[str, Any]]:
    if not isinstance(raw, list) or not all(isinstance(x, dict) for x in raw):
        raise Invalid(key, f"expected an array of tables ([[{key}]]), got {type_name(raw)}")
    return raw


def _build(raw: dict[str, Any], source: str, plant: str | None) -> Scenario:
    top = table(raw, "", _TOP, required=("name", "duration", "path", "leader"))
    path_raw = table(top["path"], "path", _PATH, required=("start", "goal"))
    leader = table(top["leader"], "leader", _LEADER, required=("start",))

    followers: list[FollowerSpec] = []
    follower_tables = _array_of_tables(top.get("followers", []), "followers")
    if len(follower_tables) + 1 > MAX_ROBOTS:
        raise Invalid("followers", f"at most {MAX_ROBOTS - 1} followers, got "
                      f"{len(follower_tables)}")
    obstacle_tables = _array_of_tables(top.get("obstacles", []), "obstacles")
    if len(obstacle_tables) > MAX_OBSTACLES:
        raise Invalid("obstacles", f"at most {MAX_OBSTACLES} obstacles, got "
                      f"{len(obstacle_tables)}")
    for i, fr in enumerate(follower_tables):
        f = table(fr, f"followers[{i + 1}]", _FOLLOWER, required=("start", "p", "q"))
        followers.append(FollowerSpec(f.get("name", f"follower{i + 1}"), f["start"],
                                      f["p"], f["q"], f.get("wheel_speed_max")))
    obstacles: list[ObstacleSpec] = []
    for i, orr in enumerate(obstacle_tables):
        o = table(orr, f"obstacles[{i + 1}]", _OBSTACLE, required=("center", "radius"))
        obstacles.append(ObstacleSpec(f"obstacle{i + 1}", o["center"], o["radius"]))

    seen: dict[str, str] = {"leader": "leader"}
    for i, f in enumerate(followers):
        key = f"followers[{i + 1}].name"
        if f.name.startswith("obstacle"):
            raise Invalid(key, f"robot names may not start with 'obstacle', got {f.name!r}")
        if f.name in seen:
            raise Invalid(key, f"duplicate robot name {f.name!r} (also {seen[f.name]})")
        seen[f.name] = key

    control, wheel_limits = _control(top.get("control", {}))
    leader_wmax = leader.get("wheel_speed_max")
    if "leader" in wheel_limits:
        if leader_wmax is not None:
            raise Invalid("control.leader.wheel_speed_max",
                          "also set as leader.wheel_speed_max; set it there only")
        leader_wmax = wheel_limits["leader"]
    if "followers" in wheel_limits:
        for i, f in enumerate(followers):
            if f.wheel_speed_max is not None:
                raise Invalid("control.followers.wheel_speed_max",
                              f"also set as followers[{i + 1}].wheel_speed_max; set it per "
                              f"follower only")
    followers = [replace(f, wheel_speed_max=f.wheel_speed_max if f.wheel_speed_max is not None
                         else wheel_limits.get("followers", FOLLOWER_WHEEL_SPEED_MAX))
                 for f in followers]
    physics = PhysicsConfig(**table(top.get("physics", {}), "physics", _PHYSICS))
    ratio = control.control_period / physics.timestep
    if ratio < 1.0 - 1e-9 or abs(ratio - round(ratio)) > 1e-9 * max(1.0, ratio):
        raise Invalid("control.control_period",
                   f"must be a whole multiple of physics.timestep = {physics.timestep} s, "
                   f"got {control.control_period} s ({ratio:.6g} timesteps)")
    if round(ratio) > MAX_SUBSTEPS:
        raise Invalid("physics.timestep", f"{round(ratio)} physics steps per control period "
                      f"(control.control_period / physics.timestep); at most {MAX_SUBSTEPS}")
    duration = top["duration"]
    if duration < control.control_period:
        raise Invalid("duration", f"must be at least one control period "
                   f"({control.control_period} s), got {duration}")
    cells = round(duration / control.control_period) * (len(followers) + 1)
    if cells > MAX_RECORD_CELLS:
        raise Invalid("duration", f"the run would record {cells:.3g} robot-steps "
                      f"({duration:g} s / {control.control_period:g} s x "
                      f"{len(followers) + 1} robots; at most {MAX_RECORD_CELLS:.0e}): shorten "
                      f"the duration or lengthen control.control_period")
    switching = SwitchingConfig(**table(top.get("switching", {}), "switching", _SWITCHING))

    path = PathConfig(**path_raw)
    noise = _noise(top.get("noise", {}), ("leader", *(f.name for f in followers)))
    sensing = parse_sensing(top.get("sensing", {}), noise, control.control_period)
    comms = parse_comms(top.get("comms", {}), control.control_period)
    actuation = parse_actuation(top.get("actuation", {}), control.control_period)
    if sensing.obstacles == "lidar":
        kept = ((math.floor(duration / SCAN_REVIEW_PERIOD_S) + 1) * (len(followers) + 1)
                * sensing.lidar.rays)
        if kept > MAX_SCAN_VALUES:
            raise Invalid("sensing.lidar.rays", f"the run would keep {kept:.3g} scan ranges "
                          f"(a scan of {len(followers) + 1} robots x {sensing.lidar.rays} rays "
                          f"every {SCAN_REVIEW_PERIOD_S:g} s for {duration:g} s; at most "
                          f"{MAX_SCAN_VALUES:.0e}): fewer rays or a shorter duration")
    if "comms" in top and sensing.neighbours != "comms":
        raise Invalid("comms", "the robots broadcast only with sensing.neighbours = \"comms\"")
    safety = _safety(top.get("safety", {}))
    expect = None
    if "expect" in top:
        names = ("leader", *(f.name for f in followers))
        expect = parse_expect(top["expect"], names, PLANTS)  # raises Invalid
    return Scenario(
        name=top["name"], duration=duration, source=source,
        description=top.get("description", ""), seed=top.get("seed", 0),
        plant=plant if plant is not None else top.get("plant", "mujoco"),
        leader_start=leader["start"], followers=tuple(followers),
        obstacles=tuple(obstacles), path=path, control=control, physics=physics,
        switching=switching, expect=expect, noise=noise, safety=safety,
        sensing=sensing, comms=comms, actuation=actuation,
        leader_wheel_speed_max=(LEADER_WHEEL_SPEED_MAX if leader_wmax is None
                                else leader_wmax),
    )


def parse_value(text: str) -> Any:
    """Parse a ``--set`` value as a TOML value; bare words become strings.

    Raises
    ------
    ScenarioError
        A value nested deeper than :data:`MAX_NESTING`.
    """
    if nesting_depth(text) > MAX_NESTING:
        raise ScenarioError("--set", "", f"value nested more than {MAX_NESTING} levels deep")
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text


#: ``name[N]`` in a dotted key: the N-th (1-based) entry of an array of tables.
_INDEXED = re.compile(r"([A-Za-z_][A-Za-z0-9_]*)\[(\d+)\]")


def apply_overrides(raw: dict[str, Any], overrides: Mapping[str, Any], source: str) -> None:
    """Set dotted keys (``control.leader.kp``) in the raw TOML tree, in place.

    A numeric component indexes an array of tables 1-based
    (``followers.2.p``, or ``followers[2].p`` as the key paths in error
    messages write it). A key of
    the default controller given under its other name (``control.preset``
    for ``control.cosic2013.preset`` or the reverse) goes where the
    scenario already has it, so the value is replaced, not set twice.
    """
    for dotted, value in overrides.items():
        parts = _where_given(raw, _INDEXED.sub(r"\1.\2", dotted).split("."))
        node: Any = raw
        for depth, part in enumerate(parts[:-1]):
            where = ".".join(parts[: depth + 1])
            if isinstance(node, list):
                if not part.isdigit() or not 1 <= int(part) <= len(node):
                    raise ScenarioError(source, dotted, f"{where}: no such entry")
                node = node[int(part) - 1]
            elif isinstance(node, dict):
                node = node.setdefault(part, {})
            else:
                raise ScenarioError(source, dotted, f"{where} is not a table")
        last = parts[-1]
        if isinstance(node, list):
            raise ScenarioError(source, dotted, "cannot replace a whole array entry")
        if not isinstance(node, dict):
            raise ScenarioError(source, dotted, "parent is not a table")
        node[last] = value


def _where_given(raw: dict[str, Any], parts: list[str]) -> list[str]:
    """``parts`` of an override, moved to the other name of an aliased key the tree uses."""
    control = raw.get("control")
    if parts[0] != "control" or len(parts) < 2 or not isinstance(control, dict):
        return parts
    aliases = getattr(registry.load(registry.DEFAULT), "control_aliases", ())
    own = control.get(registry.DEFAULT)
    if parts[1] in aliases and isinstance(own, dict) and parts[1] in own:
        return ["control", registry.DEFAULT, *parts[1:]]
    if (parts[1] == registry.DEFAULT and len(parts) > 2 and parts[2] in aliases
            and parts[2] in control):
        return ["control", *parts[2:]]
    return parts


def parse_scenario(raw: dict[str, Any], source: str = "<scenario>",
                   plant: str | None = None,
                   overrides: Mapping[str, Any] | None = None) -> Scenario:
    """Validate a raw TOML tree (as from ``tomllib``) into a :class:`Scenario`."""
    import copy

    tree = copy.deepcopy(raw)
    if overrides:
        apply_overrides(tree, overrides, source)
    try:
        return _build(tree, source, plant)
    except Invalid as bad:
        raise ScenarioError(source, bad.key, bad.problem) from None


def load_scenario(path: str | Path, plant: str | None = None,
                  overrides: Mapping[str, Any] | None = None) -> Scenario:
    """Read and validate a scenario file (or library scenario, by name).

    Raises
    ------
    ScenarioError
        On a missing/unreadable file, TOML syntax errors (with line and
        column) and every schema violation.
    """
    p = library.resolve(path)
    text = read_text_file(p, library.names() if len(p.parts) == 1 else ())
    return parse_scenario(parse_toml(text, str(p)), str(p), plant=plant, overrides=overrides)


#: The largest input file read [bytes]; a scenario is a few kB.
MAX_FILE_BYTES = 1 << 20


def read_text_file(p: Path, names: Sequence[str] = ()) -> str:
    """The UTF-8 text of a regular file of at most :data:`MAX_FILE_BYTES`.

    A FIFO, a device (``/dev/zero``), a folder or a huge file is refused
    without reading it; ``names`` (library scenarios) are suggested when a
    bare name is not found.

    Raises
    ------
    ScenarioError
        Naming the file and the problem.
    """
    try:
        st = p.stat()
    except OSError as exc:
        hint = ""
        if names:
            hint = f" (nor a library scenario: {', '.join(names)}; see `formation-mj scenarios`)"
        raise ScenarioError(str(p), "", f"cannot read file: {exc.strerror}{hint}") from None
    if not stat.S_ISREG(st.st_mode):
        what = "a folder" if stat.S_ISDIR(st.st_mode) else "not a regular file"
        raise ScenarioError(str(p), "", f"cannot read file: {what}")
    if st.st_size > MAX_FILE_BYTES:
        raise ScenarioError(str(p), "", f"file too large ({st.st_size} bytes; at most "
                                        f"{MAX_FILE_BYTES})")
    try:
        with open(p, "rb") as fh:
            data = fh.read(MAX_FILE_BYTES + 1)
    except OSError as exc:
        raise ScenarioError(str(p), "", f"cannot read file: {exc.strerror}") from None
    if len(data) > MAX_FILE_BYTES:
        raise ScenarioError(str(p), "", f"file too large (more than {MAX_FILE_BYTES} bytes)")
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError:
        raise ScenarioError(str(p), "", "not a UTF-8 text file") from None


#: Deepest nesting of arrays and tables accepted in an input file.
MAX_NESTING = 32


def nesting_depth(text: str) -> int:
    """The deepest nesting of TOML arrays and inline tables in ``text`` (strings and
    comments skipped): a bound checked before the recursive parser sees the text."""
    depth = deepest = 0
    i, n = 0, len(text)
    while i < n:
        ch = text[i]
        if ch == "#":
            j = text.find("\n", i)
            i = n if j < 0 else j
        elif ch in "\"'":
            quote = text[i:i + 3] if text[i:i + 3] in ('"""', "'''") else ch
            i += len(quote)
            while i < n and text[i:i + len(quote)] != quote:
                i += 2 if (text[i] == "\\" and quote[0] == '"') else 1
            i += len(quote) - 1
        elif ch in "[{":
            depth += 1
            deepest = max(deepest, depth)
        elif ch in "]}":
            depth -= 1
        i += 1
    return deepest


def parse_toml(text: str, source: str) -> dict[str, Any]:
    """``tomllib.loads`` with errors (syntax, absurd nesting) as one-line ScenarioErrors."""
    if nesting_depth(text) > MAX_NESTING:
        raise ScenarioError(source, "", f"arrays or tables nested more than {MAX_NESTING} "
                                        f"levels deep")
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(source, "", f"TOML syntax error: {exc}") from None
    except RecursionError:
        raise ScenarioError(source, "", "nested too deeply") from None
